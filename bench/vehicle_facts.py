"""What a vehicle does on the MAVLink facts the fake vehicles imitate: prints one line per fact.

Runs the same probe against ArduCopter SITL (`--sitl`, started here in its own folder) or
against one fake vehicle (`--fake ardupilot|generic`), so that the fake's `ardupilot` profile
can be compared line by line with the real autopilot it imitates. The SITL binds every
interface: run it only in a network namespace with loopback alone.

Run:
  unshare -rn sh -c 'ip link set lo up && .venv/bin/python bench/vehicle_facts.py --sitl'
  unshare -rn sh -c 'ip link set lo up && .venv/bin/python bench/vehicle_facts.py --fake ardupilot'
"""

from __future__ import annotations

import argparse
import math
import subprocess
import tempfile
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from showc.mavlink import mavlink, mavutil

SITL = Path(__file__).resolve().parent.parent.parent.parent / "shared" / "sitl"
HOME = (47.397742, 8.545594, 488.0)
GUIDED, AUTO, LOITER, BRAKE = 4, 3, 5, 17


class Probe:
    def __init__(self, connection: str, system: int) -> None:
        self.t0 = time.monotonic()
        self.system = system
        deadline = time.monotonic() + 30
        while True:
            try:
                self.conn = mavutil.mavlink_connection(
                    connection, source_system=255, source_component=190, autoreconnect=False
                )
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.2)
        self.t0 = time.monotonic()  # the SITL boots when we connect
        self.seen: Counter[str] = Counter()
        self.statustext: list[tuple[float, str]] = []
        self.next_beat = 0.0
        self.last: dict[str, Any] = {}
        self.alive = lambda: True
        self.reached: list[tuple[float, int]] = []
        self.current: list[int] = []

    def t(self) -> float:
        return time.monotonic() - self.t0

    def pump(self, seconds: float, want: str | None = None, cond=lambda m: True) -> Any:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            if time.monotonic() >= self.next_beat:
                self.next_beat = time.monotonic() + 1.0
                self.conn.mav.heartbeat_send(
                    mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0
                )
            msg = self.conn.recv_match(blocking=True, timeout=0.05)
            if msg is None:
                continue
            kind = msg.get_type()
            if kind == "BAD_DATA":
                continue
            self.seen[kind] += 1
            self.last[kind] = msg
            if kind == "STATUSTEXT":
                self.statustext.append((self.t(), msg.text))
            if kind == "MISSION_ITEM_REACHED":
                self.reached.append((round(self.t(), 1), msg.seq))
            if kind == "MISSION_CURRENT" and (not self.current or self.current[-1] != msg.seq):
                self.current.append(msg.seq)
            if want is not None and kind == want and cond(msg):
                return msg
        return None

    def command(self, cmd: int, *params: float, timeout_s: float = 2.0) -> int | None:
        p = [*params, 0, 0, 0, 0, 0, 0, 0][:7]
        self.conn.mav.command_long_send(self.system, 1, cmd, 0, *p)
        ack = self.pump(timeout_s, "COMMAND_ACK", lambda m: m.command == cmd)
        return None if ack is None else int(ack.result)


def fact(name: str, value: object) -> None:
    print(f"{name}: {value}", flush=True)


def item(seq: int, cmd: int, frame: int, p: tuple[float, ...], x: int, y: int, z: float) -> Any:
    return mavlink.MAVLink_mission_item_int_message(
        1, 1, seq, frame, cmd, 0, 1, p[0], p[1], p[2], p[3], x, y, z, 0
    )


def describe(m: Any) -> str:
    return (
        f"{m.get_type()} seq {m.seq} cmd {m.command} frame {m.frame} "
        f"p {m.param1:g},{m.param2:g},{m.param3:g},{m.param4:g} x {m.x} y {m.y} z {m.z!r}"
    )


def timeline(probe: Probe, seconds: float) -> list[tuple[float, str, int]]:
    """(time, kind, seq or ack type) of the mission messages within `seconds`."""
    start, out = probe.t(), []
    while probe.t() - start < seconds:
        probe.pump(0.05)
        for kind in ("MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"):
            m = probe.last.pop(kind, None)
            if m is not None:
                value = m.type if kind == "MISSION_ACK" else m.seq
                out.append((round(probe.t() - start, 1), kind, value))
    return out


def silent_uploads(probe: Probe) -> None:
    """Request repeats and the cancel timeout: COUNT then silence; item 0 twice then silence
    (INVALID_SEQUENCE on the repeat); a cancel from us; COUNT twice; COUNT 0; a bad seq."""
    mav = probe.conn.mav
    first = item(0, 16, 3, (0, 0, 0, 0), round(HOME[0] * 1e7), round(HOME[1] * 1e7), 10.0)
    for k in ("MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"):
        probe.last.pop(k, None)
    mav.mission_count_send(probe.system, 1, 3, 0)
    fact("COUNT then silence", timeline(probe, 10.0))
    mav.mission_count_send(probe.system, 1, 3, 0)
    probe.pump(0.4)
    mav.send(first)
    probe.pump(0.3)
    mav.send(first)
    fact("COUNT, item 0 twice, then silence (from the COUNT)", timeline(probe, 10.0))
    mav.mission_count_send(probe.system, 1, 3, 0)
    probe.pump(0.3)
    mav.mission_ack_send(probe.system, 1, mavlink.MAV_MISSION_OPERATION_CANCELLED, 0)
    fact("COUNT, then our MISSION_ACK(CANCELLED)", timeline(probe, 2.5))
    mav.mission_count_send(probe.system, 1, 3, 0)
    fact("... then COUNT again", timeline(probe, 0.5))
    mav.mission_count_send(probe.system, 1, 0, 0)
    fact("COUNT 0", timeline(probe, 0.5))
    mav.mission_request_int_send(probe.system, 1, 50, 0)
    fact("MISSION_REQUEST_INT seq 50", timeline(probe, 0.5))
    probe.pump(9.0)  # let the open upload time out


def run(probe: Probe) -> None:
    """One linear script of measurements."""
    mav = probe.conn.mav
    # 1. What arrives before anything is requested.
    probe.pump(0.3)
    # 2. Mission store and home while booting.
    no_space_until = None
    first_home = None
    while probe.t() < 120:
        mav.mission_count_send(probe.system, 1, 2, 0)
        reply = probe.pump(0.5, "MISSION_ACK")
        if reply is None:
            req = probe.last.get("MISSION_REQUEST") or probe.last.get("MISSION_REQUEST_INT")
            if req is not None:
                fact("first MISSION_COUNT answered with a request at (s)", round(probe.t(), 2))
                probe.pump(0.5)  # late answers to the earlier COUNTs
                silent_uploads(probe)
                break
        elif reply.type == mavlink.MAV_MISSION_NO_SPACE:
            no_space_until = probe.t()
        if first_home is None:
            mav.command_long_send(
                probe.system,
                1,
                mavlink.MAV_CMD_REQUEST_MESSAGE,
                0,
                mavlink.MAVLINK_MSG_ID_HOME_POSITION,
                0,
                0,
                0,
                0,
                0,
                0,
            )
            if probe.pump(0.5, "HOME_POSITION") is not None:
                first_home = probe.t()
    fact("MISSION_COUNT answered NO_SPACE until (s after connect)", no_space_until)
    fact("messages in the first seconds, before any stream request", dict(probe.seen))
    probe.last.pop("HOME_POSITION", None)
    while first_home is None and probe.t() < 120:
        ack = probe.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION)
        if probe.pump(0.5, "HOME_POSITION") is not None:
            first_home = probe.t()
        else:
            fact(f"  REQUEST_MESSAGE(HOME_POSITION) at {probe.t():.1f} s ack", ack)
    fact("first HOME_POSITION (s after connect)", first_home)
    home = probe.last.get("HOME_POSITION")
    if home is not None:
        fact("HOME_POSITION", f"lat {home.latitude} lon {home.longitude} alt_mm {home.altitude}")
    # 3. Telemetry on request: SET_MESSAGE_INTERVAL per message.
    for msg_id in (
        mavlink.MAVLINK_MSG_ID_SYS_STATUS,
        mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT,
        mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    ):
        fact(
            f"SET_MESSAGE_INTERVAL({msg_id}, 0.2 s) ack",
            probe.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 200_000),
        )
    before = Counter(probe.seen)
    probe.pump(2.0)
    fact("2 s after SET_MESSAGE_INTERVAL", dict(probe.seen - before))
    # 4. Arming while not ready: result, reasons, sensor health, EKF flags over time.
    fact("DO_SET_MODE GUIDED", probe.command(mavlink.MAV_CMD_DO_SET_MODE, 1, GUIDED))
    armed_at = None
    while probe.t() < 150:
        sys_status = probe.last.get("SYS_STATUS")
        ekf = probe.last.get("EKF_STATUS_REPORT")
        texts = len(probe.statustext)
        result = probe.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        probe.pump(0.5)
        reasons = [t for _, t in probe.statustext[texts:]]
        fact(
            f"  arm at {probe.t():.1f} s",
            f"result {result} texts {reasons} "
            + (
                f"present {sys_status.onboard_control_sensors_present:#x} "
                f"enabled {sys_status.onboard_control_sensors_enabled:#x} "
                f"health {sys_status.onboard_control_sensors_health:#x}"
                if sys_status
                else "no SYS_STATUS"
            )
            + (f" ekf flags {ekf.flags:#x}" if ekf else " no EKF_STATUS_REPORT"),
        )
        if result == 0:
            armed_at = probe.t()
            break
        probe.pump(4.0)
    fact("arming accepted (s after connect)", armed_at)
    if armed_at is not None:
        fact("disarm", probe.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0))
    # 5. Mission upload: request kind, repeated and out-of-sequence items.
    lat, lon = round(HOME[0] * 1e7), round(HOME[1] * 1e7)
    items = [
        item(0, 16, 0, (0, 0, 0, 0), lat + 5, lon + 5, 123.456),
        item(1, 22, 3, (0, 0, 0, 0), lat, lon, 10.4374847),
        item(2, 178, 3, (1, 2.5, -1, 0), 0, 0, 0),
        item(3, 16, 3, (1.5, 2.7, 3.2, 45.5), lat + 1000, lon, 10.4374847),
        item(4, 178, 0, (1, 3.0, -1, 0), 0, 0, 0),
        item(5, 16, 3, (0, 0, 0, 0), lat + 1000, lon + 1000, 12.123456),
        item(6, 21, 3, (1, 2, 3, 0), lat + 20, lon + 20, 0.0),
    ]
    mav.mission_count_send(probe.system, 1, len(items), 0)
    request = probe.pump(2.0, "MISSION_REQUEST") or probe.last.get("MISSION_REQUEST_INT")
    fact("MISSION_COUNT answered with", request.get_type() if request else None)
    if request is not None:
        fact("first request seq", request.seq)
    mav.send(items[0])
    r = probe.pump(1.0, "MISSION_REQUEST", lambda m: m.seq == 1)
    mav.send(items[0])  # a repeat
    ack = probe.pump(1.0, "MISSION_ACK")
    fact("repeated item 0 answered", f"MISSION_ACK {ack.type}" if ack else "nothing")
    mav.send(items[2])  # out of sequence
    ack = probe.pump(1.0, "MISSION_ACK")
    fact("out-of-sequence item 2 answered", f"MISSION_ACK {ack.type}" if ack else "nothing")
    fact("request for 1 seen before", r is not None)
    done = None
    for it in items[1:]:
        mav.send(it)
        done = probe.pump(1.0, "MISSION_ACK")
    fact("upload final ack", done.type if done else None)
    # 6. Download: what is stored.
    mav.mission_request_list_send(probe.system, 1, 0)
    count = probe.pump(2.0, "MISSION_COUNT")
    fact("downloaded count", count.count if count else None)
    for seq in range(count.count if count else 0):
        mav.mission_request_int_send(probe.system, 1, seq, 0)
        m = probe.pump(1.0, "MISSION_ITEM_INT", lambda m, s=seq: m.seq == s)
        fact(f"  stored {seq}", describe(m) if m else None)
        if m is not None and m.command == 16 and seq == 3:  # 10.4374847 m sent
            cm = int(np.float32(10.4374847) * np.float32(100))  # truncated, as int32
            fact(
                f"  stored {seq} z is whole cm times 0.01f",
                m.z == float(np.float32(cm) * np.float32(0.01)),
            )
    mav.mission_request_send(probe.system, 1, 1, 0)
    legacy = probe.pump(1.0, "MISSION_ITEM") or probe.last.get("MISSION_ITEM_INT")
    fact("legacy MISSION_REQUEST answered with", legacy.get_type() if legacy else None)
    mav.mission_ack_send(probe.system, 1, 0, 0)
    probe.pump(1.0)
    fact("alive after the download's ACK", probe.alive())
    # NAV_LAND variants: which parameters are rewritten?
    lands = [(0, 0, 0, 0), (5, 1, 7, 9), (0, 2, 0, 45), (0, 0, 0, math.nan)]
    mav.mission_count_send(probe.system, 1, 1 + len(lands), 0)
    probe.pump(1.0, "MISSION_REQUEST")
    mav.send(items[0])
    for k, p in enumerate(lands):
        probe.pump(1.0, "MISSION_REQUEST", lambda m, s=k + 1: m.seq == s)
        mav.send(item(k + 1, 21, 3, p, lat, lon, 3.0))
    done = probe.pump(1.0, "MISSION_ACK")
    fact("land upload ack", done.type if done else None)
    for k, p in enumerate(lands):
        mav.mission_request_int_send(probe.system, 1, k + 1, 0)
        m = probe.pump(1.0, "MISSION_ITEM_INT", lambda m, s=k + 1: m.seq == s)
        fact(f"  NAV_LAND sent p {p}", describe(m) if m else None)
    mav.mission_ack_send(probe.system, 1, 0, 0)
    # 8. Fly: GUIDED takeoff, AUTO mission (reached / current), BRAKE and LOITER.
    if armed_at is None:
        return
    fact("DO_SET_MODE GUIDED", probe.command(mavlink.MAV_CMD_DO_SET_MODE, 1, GUIDED))
    fact("arm", probe.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1))
    fact("NAV_TAKEOFF 10 m", probe.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10))
    probe.pump(1.0)
    fact(
        "NAV_TAKEOFF while flying", probe.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10)
    )
    up = probe.pump(30.0, "GLOBAL_POSITION_INT", lambda m: m.relative_alt > 9500)
    fact("climbed to 9.5 m at (s after connect)", None if up is None else round(probe.t(), 1))
    # GUIDED setpoint: 10 m north.
    mav.set_position_target_local_ned_send(
        0, probe.system, 1, mavlink.MAV_FRAME_LOCAL_NED, 0xDF8, 10, 0, -10, 0, 0, 0, 0, 0, 0, 0, 0
    )
    probe.pump(3.0)
    g = probe.last["GLOBAL_POSITION_INT"]
    fact("  3 s after a setpoint 10 m north", f"lat {g.lat} rel alt {g.relative_alt} mm")
    for mode in (BRAKE, LOITER):
        fact(f"DO_SET_MODE {mode}", probe.command(mavlink.MAV_CMD_DO_SET_MODE, 1, mode))
        probe.pump(5.0)
        g = probe.last["GLOBAL_POSITION_INT"]
        fact(
            f"  after 5 s in {mode}",
            f"rel alt {g.relative_alt} mm, v {g.vx},{g.vy},{g.vz} cm/s, mode {probe.last['HEARTBEAT'].custom_mode}",
        )
    mav.mission_count_send(probe.system, 1, len(items), 0)
    for k, it in enumerate(items):
        probe.pump(1.0, "MISSION_REQUEST", lambda m, s=k: m.seq == s)
        mav.send(it)
    done = probe.pump(1.0, "MISSION_ACK")
    fact("flight mission upload ack", done.type if done else None)
    fact("MISSION_START", probe.command(mavlink.MAV_CMD_MISSION_START, 0, 0))
    start = probe.t()
    probe.reached.clear()
    probe.current.clear()
    while probe.t() - start < 60:
        probe.pump(0.5)
        hb = probe.last.get("HEARTBEAT")
        armed = hb is not None and hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        if not armed and probe.t() - start > 5:
            break
    fact("MISSION_ITEM_REACHED (t, seq)", [(round(t - start, 1), q) for t, q in probe.reached])
    fact("MISSION_CURRENT sequence (unrequested)", probe.current)
    fact("messages seen in all", dict(probe.seen))
    fact("STATUSTEXT", probe.statustext[-15:])
    hostile(probe)
    if probe.alive():
        probe.conn.mav.set_position_target_local_ned_send(
            0,
            probe.system,
            1,
            mavlink.MAV_FRAME_LOCAL_NED,
            0xDF8,
            math.nan,
            0,
            -10,
            0,
            0,
            0,
            0,
            0,
            0,
            0,
            0,
        )
        before = Counter(probe.seen)
        probe.pump(3.0)
        fact("3 s after a NaN setpoint: messages", dict(probe.seen - before))
        fact("  alive", probe.alive())


def hostile(probe: Probe) -> None:
    """Hostile COMMAND_LONG parameters, each followed by a liveness check."""
    nan = math.nan
    for name, cmd, params in (
        ("SET_MESSAGE_INTERVAL(NaN)", mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, (nan, 1e5)),
        ("DO_SET_MODE(1, NaN)", mavlink.MAV_CMD_DO_SET_MODE, (1, nan)),
        ("NAV_TAKEOFF(alt NaN)", mavlink.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, 0, 0, 0, nan)),
        ("REQUEST_MESSAGE(NaN)", mavlink.MAV_CMD_REQUEST_MESSAGE, (nan,)),
    ):
        fact(name, probe.command(cmd, *params))
        probe.pump(1.0)
        fact("  alive", probe.alive())
        if not probe.alive():
            return


def wait_mission_store(probe: Probe, timeout_s: float = 120.0) -> None:
    """Until MISSION_COUNT is answered with a request (the store is ready), then cancel."""
    while probe.t() < timeout_s:
        probe.conn.mav.mission_count_send(probe.system, 1, 1, 0)
        if probe.pump(0.5, "MISSION_REQUEST") or probe.last.pop("MISSION_REQUEST_INT", None):
            probe.conn.mav.mission_ack_send(
                probe.system, 1, mavlink.MAV_MISSION_OPERATION_CANCELLED, 0
            )
            probe.pump(1.0)
            return
    raise SystemExit("the mission store never became ready")


def upload_items(probe: Probe, items: list[Any]) -> int | None:
    """Upload items (seq 0 home first) with the plain protocol; the final ack type."""
    probe.conn.mav.mission_count_send(probe.system, 1, len(items), 0)
    for k, it in enumerate(items):
        if probe.pump(2.0, "MISSION_REQUEST", lambda m, s=k: m.seq == s) is None:
            return None
        probe.conn.mav.send(it)
    done = probe.pump(2.0, "MISSION_ACK")
    return None if done is None else int(done.type)


def download_item(probe: Probe, seq: int) -> Any:
    probe.conn.mav.mission_request_int_send(probe.system, 1, seq, 0)
    return probe.pump(1.0, "MISSION_ITEM_INT", lambda m: m.seq == seq)


def mission_facts(probe: Probe) -> None:
    """What ArduCopter keeps of a NAV_WAYPOINT hold time (param1), and how it flies legs
    behind slow DO_CHANGE_SPEED items (ground 0.1 m/s horizontally, descent 0.1 m/s straight
    down): the times between their `Mission: N WP` and `Reached command #N` texts."""
    wait_mission_store(probe)
    lat, lon = round(HOME[0] * 1e7), round(HOME[1] * 1e7)
    holds = (2.5, 255.0, 256.0, 300.0, 301.0, 1000.0, 65535.0, 65536.0, 100000.0)
    items = [item(0, 16, 0, (0, 0, 0, 0), lat, lon, 0.0)]
    items += [item(k + 1, 16, 3, (h, 0, 0, 0), lat, lon, 5.0) for k, h in enumerate(holds)]
    fact("hold upload ack", upload_items(probe, items))
    for k, h in enumerate(holds):
        m = download_item(probe, k + 1)
        fact(f"  NAV_WAYPOINT hold {h:g} s stored as", None if m is None else m.param1)
    mav = probe.conn.mav
    for msg_id in (
        mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
        mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT,
    ):
        probe.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 100_000)
    north = round(1.5 / 111_320 * 1e7)  # 1.5 m north in 1e-7 degree
    flight = [
        item(0, 16, 0, (0, 0, 0, 0), lat, lon, 0.0),
        item(1, 22, 3, (0, 0, 0, 0), lat, lon, 5.0),
        item(2, 178, 2, (1, 0.1, -1, 0), 0, 0, 0),
        item(3, 16, 3, (0, 0, 0, 0), lat + north, lon, 5.0),
        item(4, 178, 2, (3, 0.1, -1, 0), 0, 0, 0),
        item(5, 16, 3, (0, 0, 0, 0), lat + north, lon, 4.0),
        item(6, 178, 2, (1, 0.05, -1, 0), 0, 0, 0),
        item(7, 16, 3, (0, 0, 0, 0), lat, lon, 4.0),
        item(8, 21, 3, (0, 0, 0, 0), lat, lon, 0.0),
    ]
    fact("flight upload ack", upload_items(probe, flight))
    fact("DO_SET_MODE GUIDED", probe.command(mavlink.MAV_CMD_DO_SET_MODE, 1, GUIDED))
    while probe.t() < 150 and probe.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) != 0:
        probe.pump(2.0)
    fact("armed at (s after connect)", round(probe.t(), 1))
    fact("DO_SET_MODE AUTO", probe.command(mavlink.MAV_CMD_DO_SET_MODE, 1, AUTO))
    texts = len(probe.statustext)
    fact("MISSION_START", probe.command(mavlink.MAV_CMD_MISSION_START, 0, 0))
    start = probe.t()
    while probe.t() - start < 120:
        probe.pump(0.5)
        hb = probe.last.get("HEARTBEAT")
        if hb is not None and not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED:
            break
    fact("texts", [(round(t - start, 1), x) for t, x in probe.statustext[texts:]])
    mav.mission_clear_all_send(probe.system, 1, 0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sitl", action="store_true", help="start ArduCopter SITL here")
    parser.add_argument("--fake", choices=("ardupilot", "generic"), help="one fake vehicle")
    parser.add_argument(
        "--missions", action="store_true", help="with --sitl: hold times and slow legs only"
    )
    parser.add_argument("--boot-scale", type=float, default=1.0, help="the fake's boot timings x")
    args = parser.parse_args()
    if args.sitl:
        with tempfile.TemporaryDirectory() as folder:
            (Path(folder) / "extra.parm").write_text("SIM_SPEEDUP 1\n")
            proc = subprocess.Popen(
                [
                    str(SITL / "arducopter"),
                    "--model",
                    "+",
                    "--speedup",
                    "1",
                    "-I",
                    "0",
                    "--defaults",
                    f"{SITL / 'copter.parm'},{Path(folder) / 'extra.parm'}",
                    "--home",
                    f"{HOME[0]},{HOME[1]},{HOME[2]},0",
                ],
                cwd=folder,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
            try:
                probe = Probe("tcp:127.0.0.1:5760", 1)
                probe.alive = lambda: proc.poll() is None
                mission_facts(probe) if args.missions else run(probe)
            finally:
                proc.terminate()
                proc.wait(10)
    elif args.fake:
        from showc.mavlink.fake import FakeFleet

        with FakeFleet(1, 0, autopilot=args.fake, boot_scale=args.boot_scale) as fleet:
            run(Probe(f"udpout:127.0.0.1:{fleet.ports[0]}", 1))
    else:
        parser.error("--sitl or --fake")


if __name__ == "__main__":
    main()
