"""Fly compiled missions in AUTO on ArduCopter SITL and print predicted vs flown arrival times.

    unshare -rn sh -c 'ip link set lo up && .venv/bin/python bench/sitl_arrivals.py \
        sitl_tests/four_drones.yaml [--sitl ../shared/sitl/arducopter] [--out DIR]'

Compiles the script (missions and OUT/ardupilot.parm), starts one SITL per drone at its home
(each in its own temporary folder, with copter.parm, OUT/ardupilot.parm and its MAV_SYSID),
uploads every mission with the plain mission protocol, arms, flies AUTO and records every
MISSION_ITEM_REACHED in the simulator's own clock (time_boot_ms of the latest
GLOBAL_POSITION_INT). Prints, per drone and waypoint, the arrival time the report predicts,
the time flown (both from the first show waypoint) and their difference, and where each
drone landed against its report landing_spot_m. Run it only inside a network namespace
that has loopback alone: the simulator binds every interface.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from showc import geo
from showc.compile import compile_show
from showc.compiled.mission import read_waypoints
from showc.compiled.show import read_compiled
from showc.mavlink import mavlink, mavutil
from showc.names import drone_name

ROOT = Path(__file__).resolve().parents[1]
SITL = ROOT.parent.parent / "shared" / "sitl" / "arducopter"
if not SITL.exists():
    SITL = Path("/work/shared/sitl/arducopter")
BASE_PORT = 5760
ARRIVAL_WINDOW_S = 3.0  # a waypoint's arrival is sought this near its predicted time
TOUCHDOWN_M = 0.05  # on the ground: this near the altitude the drone ends at


def wait_heartbeat(conn, system: int, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=1.0)
        if msg is not None and msg.get_srcSystem() == system:
            return
    raise SystemExit(f"system {system}: no heartbeat within {timeout_s:.0f} s")


def command(conn, system: int, cmd: int, *params: float, timeout_s: float = 3.0) -> int:
    p = [*params, 0, 0, 0, 0, 0, 0, 0][:7]
    conn.mav.command_long_send(system, 1, cmd, 0, *p)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.2)
        if ack is not None and ack.command == cmd:
            return int(ack.result)
    return -1


def upload(conn, system: int, mission, timeout_s: float = 120.0) -> None:
    """The plain mission protocol; NO_SPACE while booting is retried."""
    items = mission.items
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        conn.mav.mission_count_send(system, 1, len(items), 0)
        last = time.monotonic()
        while time.monotonic() - last < 3.0:
            msg = conn.recv_match(
                type=["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"],
                blocking=True,
                timeout=0.5,
            )
            if msg is None:
                continue
            last = time.monotonic()
            if msg.get_type() == "MISSION_ACK":
                if msg.type == 0:
                    return
                break  # NO_SPACE while booting, or another refusal: start over
            it = items[msg.seq]
            conn.mav.mission_item_int_send(
                system, 1, msg.seq, it.frame, it.command, it.current, it.autocontinue,
                it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z, 0,
            )  # fmt: skip
        time.sleep(2.0)
    raise SystemExit(f"system {system}: mission upload did not complete")


def set_param(conn, system: int, name: str, value: float) -> None:
    conn.mav.param_set_send(system, 1, name.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32)


def _chosen_drones(spec: str | None, entries: list[dict]) -> list[int]:
    """Indices of the drones to fly: all, a list of numbers from 1, or 'legs:N'."""
    if spec is None:
        return list(range(len(entries)))
    if spec.startswith("legs:"):
        most = sorted(range(len(entries)), key=lambda d: -entries[d]["waypoints"])
        return sorted(most[: int(spec[5:])])
    chosen = [int(x) - 1 for x in spec.split(",")]
    if any(not 0 <= d < len(entries) for d in chosen):
        raise SystemExit(f"--drones {spec}: the show has drones 1..{len(entries)}")
    return chosen


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("script", type=Path)
    parser.add_argument("--sitl", type=Path, default=SITL)
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--json", type=Path, default=None, help="write the measurements here")
    parser.add_argument(
        "--drones",
        default=None,
        help="fly only these drones of the show (numbers from 1, comma-separated; the others "
        "are not simulated), or 'legs:N' for the N drones whose missions have the most legs",
    )
    parser.add_argument(
        "--compiled", type=Path, default=None, help="an OUT folder compiled already (no compile)"
    )
    args = parser.parse_args()
    if {name for _i, name in socket.if_nameindex()} != {"lo"}:
        raise SystemExit("run inside a network namespace with only loopback (unshare -rn)")
    work = Path(tempfile.mkdtemp(prefix="sitl_arrivals_"))
    out = args.compiled or args.out or work / "out"
    if args.compiled is None:
        compile_show(args.script, out)
    compiled = read_compiled(out)
    report = json.loads((out / "report.json").read_text())
    parm = (out / "ardupilot.parm").read_text() if (out / "ardupilot.parm").exists() else ""
    chosen = _chosen_drones(args.drones, report["missions"]["drones"])
    entries = [report["missions"]["drones"][d] for d in chosen]
    names = [drone_name(d) for d in chosen]
    n = len(chosen)
    homes = geo.show_to_geodetic(compiled.homes_m[chosen], compiled.origin, compiled.heading_deg)
    defaults = args.sitl.parent / "copter.parm"
    procs = []
    try:
        for k in range(n):
            folder = work / f"i{k}"
            folder.mkdir()
            (folder / "extra.parm").write_text(parm + f"\nMAV_SYSID {k + 1}\n")
            lat, lon, alt = homes[k]
            cmd = [
                str(args.sitl), "--model", "+", "--speedup", "1", "-I", str(k),
                "--defaults", f"{defaults},{folder / 'extra.parm'}",
                "--home", f"{lat:.8f},{lon:.8f},{alt:.2f},0",
            ]  # fmt: skip
            log = (folder / "sitl.log").open("w")
            procs.append(subprocess.Popen(cmd, cwd=folder, stdout=log, stderr=subprocess.STDOUT))
        time.sleep(1.0)
        conns = []
        for k in range(n):
            for _ in range(30):
                try:
                    conn = mavutil.mavlink_connection(
                        f"tcp:127.0.0.1:{BASE_PORT + 10 * k}", source_system=255
                    )
                    break
                except OSError:
                    time.sleep(1.0)
            conns.append(conn)
        for k, conn in enumerate(conns):
            wait_heartbeat(conn, k + 1, 120.0)
        for k, conn in enumerate(conns):
            for msg_id, rate_hz in ((33, 50.0), (32, 50.0), (24, 2.0), (1, 2.0)):
                command(conn, k + 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / rate_hz)
        missions = [read_waypoints(out / "drones" / f"{name}.waypoints") for name in names]
        for k, conn in enumerate(conns):
            upload(conn, k + 1, missions[k])
        print(f"uploaded {n} missions", file=sys.stderr)
        for k, conn in enumerate(conns):
            deadline = time.monotonic() + 180
            while True:
                command(conn, k + 1, mavlink.MAV_CMD_DO_SET_MODE, 1, 4)
                if command(conn, k + 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0:
                    break
                if time.monotonic() > deadline:
                    raise SystemExit(f"system {k + 1} would not arm")
                time.sleep(2.0)
        print("armed", file=sys.stderr)
        for k, conn in enumerate(conns):
            command(conn, k + 1, mavlink.MAV_CMD_DO_SET_MODE, 1, 3)
            command(conn, k + 1, mavlink.MAV_CMD_MISSION_START)
        reached: list[dict[int, float]] = [{} for _ in range(n)]
        clock = [0.0] * n
        where = [np.zeros(3)] * n
        track: list[list[tuple[float, float, float, float]]] = [[] for _ in range(n)]
        armed = [True] * n
        deadline = time.monotonic() + 400
        while any(armed) and time.monotonic() < deadline:
            for k, conn in enumerate(conns):
                msg = conn.recv_match(blocking=False)
                while msg is not None:
                    kind = msg.get_type()
                    if kind == "GLOBAL_POSITION_INT" and msg.get_srcSystem() == k + 1:
                        clock[k] = msg.time_boot_ms / 1000.0
                        where[k] = np.array([msg.lat / 1e7, msg.lon / 1e7, msg.alt / 1000.0])
                        ned = geo.geodetic_to_ned(where[k], tuple(homes[k]))
                        track[k].append((clock[k], float(ned[0]), float(ned[1]), float(ned[2])))
                    elif kind == "MISSION_ITEM_REACHED":
                        reached[k].setdefault(int(msg.seq), clock[k])
                    elif kind == "HEARTBEAT" and msg.get_srcSystem() == k + 1:
                        armed[k] = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
                    elif kind == "STATUSTEXT":
                        print(f"{names[k]}: {msg.text}", file=sys.stderr)
                    msg = conn.recv_match(blocking=False)
            time.sleep(0.005)
        results = []
        origin = compiled.origin
        for k in range(n):
            entry = entries[k]
            items = missions[k].items
            landed = geo.geodetic_to_show(where[k], origin, compiled.heading_deg)
            spot = entry["landing_spot_m"]
            miss = math.hypot(landed[0] - spot[0], landed[1] - spot[1])
            print(f"{names[k]}: landed {miss:.2f} m from landing_spot_m {spot}")
            tr = np.array(track[k])
            rows = []
            arrivals = entry["arrivals"]
            for a, after in zip(arrivals, [*arrivals[1:], None], strict=True):
                seq = a["seq"]
                # ArduCopter completes the DO items after a NAV item at once: the last one
                # reported before the next NAV item is the NAV item's MISSION_ITEM_REACHED
                stop = after["seq"] if after is not None else len(items)
                seen = [reached[k][s] for s in range(seq, stop) if s in reached[k]]
                # NAV_LAND in place (latitude and longitude 0) lands below the item before
                placed = items[seq] if items[seq].x or items[seq].y else items[rows[-1][0]["seq"]]
                target = geo.geodetic_to_ned(
                    np.array([placed.latitude_deg, placed.longitude_deg,
                              homes[k][2] + items[seq].z]), tuple(homes[k]))  # fmt: skip
                # arrival: the closest approach to the item's position within ARRIVAL_WINDOW_S
                # of its predicted time (the flown clock is anchored at the takeoff's reached)
                rows.append((a, max(seen) if seen else math.nan, target))
            anchor = rows[0]
            for r, (a, seen, target) in enumerate(rows):
                due = anchor[1] + a["predicted_s"] - anchor[0]["reached_s"]
                window = np.abs(tr[:, 0] - due) <= ARRIVAL_WINDOW_S
                gap = np.linalg.norm(tr[:, 1:] - target, axis=1)
                gap = np.where(window, gap, np.inf)
                arrived = float(tr[np.argmin(gap), 0]) if np.isfinite(gap).any() else math.nan
                if a["command"] == mavlink.MAV_CMD_NAV_LAND and len(tr):
                    # touchdown: the first moment on the ground (the closest approach to the
                    # spot can come later, while the landed drone settles)
                    aloft = np.flatnonzero(tr[:, 3] < tr[-1, 3] - 1.0)
                    after = tr[aloft[-1] if len(aloft) else 0 :]
                    ground = after[:, 3] >= tr[-1, 3] - TOUCHDOWN_M
                    arrived = float(after[np.argmax(ground), 0]) if ground.any() else math.nan
                rows[r] = (a, seen, arrived, float(gap.min()))
            first = rows[0]  # NAV_TAKEOFF: both clocks from its completion
            errors = []
            for a, seen, arrived, gap in rows:
                pred = a["predicted_s"] - first[0]["reached_s"]
                reach = a["reached_s"] - first[0]["reached_s"]
                flown = arrived - first[1]
                if a is not first[0]:
                    # a held waypoint settles onto its point during the hold, so its closest
                    # approach says nothing of its timing: its completion does
                    held = a["reached_s"] - a["predicted_s"] > 0.05
                    errors.append(seen - first[1] - reach if held else flown - pred)
                print(
                    f"  seq {a['seq']:2d} cmd {a['command']:3d}: arrival predicted {pred:7.2f} s "
                    f"flown {flown:7.2f} s ({flown - pred:+.2f}, closest {gap:.2f} m); "
                    f"reached predicted {reach:7.2f} s flown {seen - first[1]:7.2f} s "
                    f"({seen - first[1] - reach:+.2f})"
                )
            worst = max(errors, key=abs, default=math.nan)
            print(f"  worst timing error after the takeoff (completion where held): {worst:+.2f} s")
            results.append(
                {"drone": names[k], "reached": reached[k], "landed_miss_m": miss,
                 "track": track[k]}
            )  # fmt: skip
        if args.json:
            args.json.write_text(json.dumps(results))
    finally:
        for proc in procs:
            proc.terminate()
        for proc in procs:
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
