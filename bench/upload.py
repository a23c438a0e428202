"""Upload plus read-back to a fleet of fake vehicles: total time, per-drone spread, resends.

The fleet runs in its own process (`showc fake-vehicles --autopilot P`), the uploader here: one
thread per drone, each uploading its mission (synthetic: home, DO_CHANGE_SPEED + NAV_WAYPOINT
pairs, land; or a compiled show's) and reading it back. Each link condition runs on both fake
profiles (ArduPilot-like and generic). Targets: 100 drones x 100 items in 10 s or less; at 50 %
duplication at most 3 resends per item on average and no failure.
Run (in a private namespace, it binds loopback ports):
  unshare -rn sh -c 'ip link set lo up && .venv/bin/python bench/upload.py'
  ... bench/upload.py --show out/full64   (the compiled show's missions, its drone count)
  ... bench/upload.py --drones 64 --items 17 --duplicate 0.5 --profiles ardupilot
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

from showc.compiled.mission import (
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MAV_FRAME_MISSION,
    Mission,
    MissionItem,
    read_waypoints,
)
from showc.compiled.show import read_compiled
from showc.mavlink.upload import default_endpoints, upload_fleet
from showc.names import drone_name

SHOWC = Path(sys.executable).parent / "showc"


def mission(drone: int, items: int) -> Mission:
    lat, lon = 473977420 + 50 * drone, 85455940
    out = [
        MissionItem(MAV_CMD_NAV_WAYPOINT, MAV_FRAME_GLOBAL, x=lat, y=lon, z=488.0, current=1),
        MissionItem(MAV_CMD_NAV_TAKEOFF, MAV_FRAME_GLOBAL_RELATIVE_ALT, x=lat, y=lon, z=10.0),
    ]
    k = 0
    while len(out) < items - 1:
        out.append(
            MissionItem(MAV_CMD_DO_CHANGE_SPEED, MAV_FRAME_MISSION, 1.0, 2.0 + 0.01 * k, -1.0)
        )
        out.append(
            MissionItem(
                MAV_CMD_NAV_WAYPOINT,
                MAV_FRAME_GLOBAL_RELATIVE_ALT,
                x=lat + 90 * k,
                y=lon + 40 * k,
                z=10.0 + 0.1 * k,
            )
        )
        k += 1
    out.append(MissionItem(MAV_CMD_NAV_LAND, MAV_FRAME_GLOBAL_RELATIVE_ALT, x=lat, y=lon))
    return Mission(tuple(out[:items]))


@dataclass(frozen=True)
class Scenario:
    name: str
    drones: int
    items: int
    loss: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0


STANDARD = (
    Scenario("clean", 100, 100),
    Scenario("20 % loss + dup + reorder", 16, 20, 0.2, 0.2, 0.2),
    Scenario("64-drone show, 50 % dup", 64, 17, duplicate=0.5),
)


def run(scenario: Scenario, profile: str, base_port: int, show: Path | None) -> list[str]:
    if show is not None:
        folder = show / "drones"
        missions = [
            read_waypoints(folder / f"{drone_name(i)}.waypoints") for i in range(scenario.drones)
        ]
    else:
        missions = [mission(i, scenario.items) for i in range(scenario.drones)]
    fleet = subprocess.Popen(
        [
            str(SHOWC),
            "fake-vehicles",
            "--count",
            str(scenario.drones),
            "--base-port",
            str(base_port),
            "--loss",
            str(scenario.loss),
            "--duplicate",
            str(scenario.duplicate),
            "--reorder",
            str(scenario.reorder),
            "--autopilot",
            profile,
            "--boot-scale",
            "0",
            "--duration",
            "300",
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert fleet.stdout is not None
        ready = fleet.stdout.readline()  # "N fake vehicles on udp ..." once every socket is bound
        if "fake vehicles" not in ready:
            raise SystemExit(f"the fake fleet did not start: {ready!r}")
        started = time.perf_counter()
        results = upload_fleet(default_endpoints(scenario.drones, base_port), missions)
        total = time.perf_counter() - started
    finally:
        fleet.terminate()
        fleet.wait(timeout=10)
    seconds = sorted(r.seconds for r in results)
    failed = [r for r in results if not r.ok]
    items = sum(r.items for r in results)
    print(
        f"{profile:>9} {scenario.name:>26} {scenario.drones:>6} {items // scenario.drones:>5} "
        f"{total:>7.2f} {statistics.median(seconds):>8.2f} {seconds[-1]:>6.2f} "
        f"{sum(r.resent for r in results) / items:>11.2f} "
        f"{sum(r.duplicates for r in results) / items:>10.2f} {len(failed):>6}",
        flush=True,
    )
    return [f"  {profile} {scenario.name}: {r.endpoint.name}: {r.message}" for r in failed[:3]]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--profiles", default="ardupilot,generic", help="fake vehicle profiles")
    parser.add_argument("--drones", type=int, help="one scenario of this many drones ...")
    parser.add_argument("--items", type=int, default=100, help="... with this many items")
    parser.add_argument("--loss", type=float, default=0.0, help="fake link loss, each way")
    parser.add_argument("--duplicate", type=float, default=0.0)
    parser.add_argument("--reorder", type=float, default=0.0)
    parser.add_argument("--show", type=Path, help="upload this compiled show's missions")
    parser.add_argument("--base-port", type=int, default=25000)
    args = parser.parse_args()
    scenarios = STANDARD
    if args.show is not None:
        count = read_compiled(args.show).n_drones
        scenarios = tuple(replace(s, drones=count) for s in STANDARD[1:])
    if args.drones is not None:
        scenarios = (
            Scenario("custom", args.drones, args.items, args.loss, args.duplicate, args.reorder),
        )
    print(
        f"{'profile':>9} {'link':>26} {'drones':>6} {'items':>5} {'total s':>7} {'median s':>8} "
        f"{'max s':>6} {'resent/item':>11} {'dups/item':>10} {'failed':>6}"
    )
    failures: list[str] = []
    for scenario in scenarios:
        for profile in args.profiles.split(","):
            failures += run(scenario, profile, args.base_port, args.show)
    print("\n".join(failures))


if __name__ == "__main__":
    main()
