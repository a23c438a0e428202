"""Upload plus read-back to a fleet of fake vehicles: total time and the per-drone spread.

The fleet runs in its own process (`showc fake-vehicles`), the uploader here: one thread per
drone, each uploading ~100 items (home, 49 x DO_CHANGE_SPEED + NAV_WAYPOINT, land) and reading
them back. Target: 100 drones in 10 s or less.
Run: .venv/bin/python bench/upload.py [--drones 100] [--items 100] [--base-port 25000] [--loss 0]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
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
)
from showc.mavlink.upload import default_endpoints, upload_fleet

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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drones", type=int, default=100)
    parser.add_argument("--items", type=int, default=100)
    parser.add_argument("--base-port", type=int, default=25000)
    parser.add_argument("--loss", type=float, default=0.0, help="fake link loss, each way")
    parser.add_argument(
        "--autopilot",
        choices=("ardupilot", "generic"),
        default="generic",  # until upload compares at ArduPilot storage
        help="the fake vehicles' profile",
    )
    args = parser.parse_args()
    missions = [mission(i, args.items) for i in range(args.drones)]
    fleet = subprocess.Popen(
        [
            str(SHOWC),
            "fake-vehicles",
            "--count",
            str(args.drones),
            "--base-port",
            str(args.base_port),
            "--loss",
            str(args.loss),
            "--autopilot",
            args.autopilot,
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
        results = upload_fleet(default_endpoints(args.drones, args.base_port), missions)
        total = time.perf_counter() - started
    finally:
        fleet.terminate()
        fleet.wait(timeout=10)
    seconds = sorted(r.seconds for r in results)
    failed = [r for r in results if not r.ok]
    print(
        f"{'drones':>7} {'items':>6} {'loss':>5} {'total s':>8} {'min s':>6} {'median s':>9} {'max s':>6} "
        f"{'resent':>7} {'failed':>7}"
    )
    print(
        f"{args.drones:>7} {args.items:>6} {args.loss:>5.2f} {total:>8.2f} {seconds[0]:>6.2f} "
        f"{statistics.median(seconds):>9.2f} {seconds[-1]:>6.2f} {sum(r.resent for r in results):>7} "
        f"{len(failed):>7}"
    )
    for r in failed[:5]:
        print(f"  {r.endpoint.name}: {r.message}")


if __name__ == "__main__":
    main()
