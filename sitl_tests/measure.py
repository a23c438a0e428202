"""Measure on the ArduCopter SITL binary what a fake vehicle must imitate (sitl_tests/README.md).

    unshare -rn sh -c 'ip link set lo up && .venv/bin/python sitl_tests/measure.py'
    unshare -rn sh -c 'ip link set lo up && .venv/bin/python sitl_tests/measure.py --boot 4'

One instance (system id 7, to show which parameter name sets it), started at
sitl_tests/four_drones_landing.yaml's origin; prints, with times in seconds since the first
connection to its serial0: the system id parameter's name, what streams unasked, the
answers to MISSION_COUNT while it boots, the time to HOME_POSITION / EKF / GPS / pre-arm bit /
arming accepted and the STATUSTEXTs on the way, the mission protocol (which request, what an
out-of-sequence and a repeated item get, what is stored), and the holding modes in flight.
"""

from __future__ import annotations

import os
import sys
import time
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from showc.mavlink import mavlink  # noqa: E402
from showc.mavlink.protocol import COPTER_MODES  # noqa: E402
from showc.mavlink.sitl import EKF_ERRORS, EKF_REQUIRED, SitlFleet, open_tcp  # noqa: E402
from showc.mavlink.upload import Endpoint  # noqa: E402

SHARED = ROOT.parent / "shared" / "sitl"
SITL = Path(os.environ.get("ARDUPILOT_SITL", SHARED / "arducopter"))
DEFAULTS = Path(os.environ.get("ARDUPILOT_DEFAULTS", SITL.parent / "copter.parm"))
HOME = (-35.363262, 149.165237, 584.0)
SYSID = 7
GLOBAL_REL = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


def say(t0: float, text: str) -> None:
    print(f"{time.monotonic() - t0:7.2f} s  {text}", flush=True)


def command(conn, cmd: int, *params: float, timeout_s: float = 2.0) -> tuple[int, float]:
    p = [*params, 0, 0, 0, 0, 0, 0, 0][:7]
    sent = time.monotonic()
    conn.mav.command_long_send(SYSID, 1, cmd, 0, *p)
    while time.monotonic() < sent + timeout_s:
        m = conn.recv_match(type=["COMMAND_ACK", "STATUSTEXT"], blocking=True, timeout=0.2)
        if m is None:
            continue
        if m.get_type() == "STATUSTEXT":
            print(f"            STATUSTEXT {m.text!r}")
        elif m.command == cmd:
            return int(m.result), time.monotonic() - sent
    return -1, timeout_s


def main() -> None:
    fleet = SitlFleet(SITL, [DEFAULTS], [HOME], params={"MAV_SYSID": SYSID, "SYSID_THISMAV": 3})
    with fleet:
        endpoint = Endpoint(0, "sitl", "tcp:127.0.0.1:5760", SYSID)
        conn = open_tcp(endpoint, 30)
        t0 = time.monotonic()
        print(f"SITL {SITL} with {DEFAULTS}; showc.parm: MAV_SYSID {SYSID}, SYSID_THISMAV 3")
        beat = conn.wait_heartbeat(timeout=60)
        say(t0, f"first HEARTBEAT from system {beat.get_srcSystem()} (autopilot {beat.autopilot})")
        for name in ("MAV_SYSID", "SYSID_THISMAV"):
            conn.mav.param_request_read_send(beat.get_srcSystem(), 1, name.encode(), -1)
            m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=3)
            say(
                t0,
                f"PARAM_REQUEST_READ {name}: "
                + (f"{m.param_id}={m.param_value:g}" if m and m.param_id == name else "no answer"),
            )

        # unasked streams, and MISSION_COUNT answers while booting
        seen: Counter[str] = Counter()
        answers: list[tuple[float, str]] = []
        state = {"home": None, "ekf": None, "gps": None, "prearm": None, "arm": None}
        texts: list[tuple[float, str]] = []
        quiet_until = time.monotonic() + 5.0
        next_poll = 0.0
        ekf_flags = -1
        while time.monotonic() < t0 + 150 and (state["arm"] is None or state["ekf"] is None):
            now = time.monotonic()
            if now >= next_poll:
                conn.mav.heartbeat_send(
                    mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0
                )
                if not any(a[1].startswith("MISSION_REQUEST") for a in answers):
                    conn.mav.mission_count_send(SYSID, 1, 2, 0)
                if now > quiet_until:
                    for mid in (
                        mavlink.MAVLINK_MSG_ID_HOME_POSITION,
                        mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT,
                        mavlink.MAVLINK_MSG_ID_SYS_STATUS,
                    ):
                        conn.mav.command_long_send(
                            SYSID, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, mid, 0, 0, 0, 0, 0, 0
                        )
                    if state["prearm"] is not None and state["arm"] is None:
                        conn.mav.command_long_send(
                            SYSID,
                            1,
                            mavlink.MAV_CMD_DO_SET_MODE,
                            0,
                            1,
                            COPTER_MODES["GUIDED"],
                            0,
                            0,
                            0,
                            0,
                            0,
                        )
                        conn.mav.command_long_send(
                            SYSID, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0
                        )
                next_poll = now + 0.5
                if now > quiet_until and not seen.get("_reported"):
                    seen["_reported"] = 1
                    print(
                        f"            unasked in the first 5 s: {dict((k, v) for k, v in seen.items() if k != '_reported')}"
                    )
            m = conn.recv_match(blocking=True, timeout=0.1)
            if m is None or m.get_srcSystem() != SYSID:
                continue
            t = time.monotonic() - t0
            kind = m.get_type()
            if not seen.get("_reported"):
                seen[kind] += 1
            if kind == "MISSION_ACK":
                name = mavlink.enums["MAV_MISSION_RESULT"][m.type].name
                if not answers or answers[-1][1] != name:
                    answers.append((t, name))
                    say(t0, f"MISSION_COUNT answered MISSION_ACK {name}")
            elif kind in ("MISSION_REQUEST", "MISSION_REQUEST_INT"):
                if not answers or answers[-1][1] != kind:
                    answers.append((t, kind))
                    say(t0, f"MISSION_COUNT answered {kind} seq {m.seq}")
            elif kind == "HOME_POSITION" and state["home"] is None:
                state["home"] = t
                say(
                    t0,
                    f"HOME_POSITION {m.latitude / 1e7:.7f} {m.longitude / 1e7:.7f} {m.altitude / 1000:.2f}",
                )
            elif kind == "EKF_STATUS_REPORT" and state["ekf"] is None:
                if m.flags != ekf_flags:
                    ekf_flags = m.flags
                    say(t0, f"EKF_STATUS_REPORT flags 0x{m.flags:x}")
                if (m.flags & EKF_REQUIRED) == EKF_REQUIRED and not m.flags & EKF_ERRORS:
                    state["ekf"] = t
                    say(t0, f"EKF_STATUS_REPORT good, flags 0x{m.flags:x}")
            elif kind == "SYS_STATUS":
                if (
                    state["gps"] is None
                    and m.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_SENSOR_GPS
                ):
                    state["gps"] = t
                    say(t0, "SYS_STATUS GPS healthy")
                if (
                    state["prearm"] is None
                    and m.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_PREARM_CHECK
                ):
                    state["prearm"] = t
                    say(t0, "SYS_STATUS pre-arm bit set")
            elif kind == "STATUSTEXT":
                texts.append((t, m.text))
                say(t0, f"STATUSTEXT {m.text!r}")
            elif (
                kind == "COMMAND_ACK"
                and m.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM
                and state["arm"] is None
            ):
                if m.result == 0:
                    state["arm"] = t
                    say(t0, "arming accepted")
                else:
                    say(t0, f"arming refused: result {m.result}")
                    continue
                command(conn, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196)
        print("times:", {k: None if v is None else round(v, 1) for k, v in state.items()})

        # the mission protocol
        items = [
            (
                mavlink.MAV_CMD_NAV_WAYPOINT,
                mavlink.MAV_FRAME_GLOBAL_INT,
                (0, 0, 0, 0),
                HOME[0],
                HOME[1],
                HOME[2],
            ),
            (mavlink.MAV_CMD_NAV_TAKEOFF, GLOBAL_REL, (0, 0, 0, 0), HOME[0], HOME[1], 10.1234567),
            (mavlink.MAV_CMD_DO_CHANGE_SPEED, GLOBAL_REL, (1, 3.4567891, -1, 0), 0, 0, 0),
            (
                mavlink.MAV_CMD_NAV_WAYPOINT,
                GLOBAL_REL,
                (2.5, 0, 0, 0),
                HOME[0] + 1.23456789e-4,
                HOME[1] + 9.87654321e-5,
                12.3456789,
            ),
            (mavlink.MAV_CMD_NAV_LAND, GLOBAL_REL, (0, 0, 0, 0), HOME[0], HOME[1], 0),
        ]

        def send_item(seq: int) -> None:
            cmd, frame, p, lat, lon, z = items[seq]
            conn.mav.mission_item_int_send(
                SYSID, 1, seq, frame, cmd, 0, 1, *p, round(lat * 1e7), round(lon * 1e7), z, 0
            )

        conn.mav.mission_count_send(SYSID, 1, len(items), 0)
        stray_done = dup_done = False
        while True:
            m = conn.recv_match(
                type=["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"],
                blocking=True,
                timeout=3,
            )
            if m is None:
                print("mission upload: no answer")
                break
            if m.get_type() == "MISSION_ACK":
                print(
                    f"mission upload: final MISSION_ACK {mavlink.enums['MAV_MISSION_RESULT'][m.type].name}"
                )
                break
            print(f"mission upload: {m.get_type()} seq {m.seq}")
            if m.seq == 2 and not stray_done:
                stray_done = True
                send_item(4)  # out of sequence
                a = conn.recv_match(
                    type=["MISSION_ACK", "MISSION_REQUEST", "MISSION_REQUEST_INT"],
                    blocking=True,
                    timeout=2,
                )
                print(
                    f"  item 4 sent while 2 was requested -> {a.get_type()} {getattr(a, 'type', getattr(a, 'seq', ''))}"
                )
            if m.seq == 3 and not dup_done:
                dup_done = True
                send_item(1)  # repeated
                a = conn.recv_match(
                    type=["MISSION_ACK", "MISSION_REQUEST", "MISSION_REQUEST_INT"],
                    blocking=True,
                    timeout=2,
                )
                print(
                    f"  item 1 repeated while 3 was requested -> {a.get_type()} {getattr(a, 'type', getattr(a, 'seq', ''))}"
                )
            send_item(m.seq)
        conn.mav.mission_request_list_send(SYSID, 1, 0)
        count = conn.recv_match(type="MISSION_COUNT", blocking=True, timeout=3)
        print(f"read-back: MISSION_COUNT {count.count}")
        for seq in range(count.count):
            conn.mav.mission_request_int_send(SYSID, 1, seq, 0)
            m = conn.recv_match(type="MISSION_ITEM_INT", blocking=True, timeout=3)
            print(
                f"  {seq}: cmd {m.command} frame {m.frame} params {m.param1!r} {m.param2!r} {m.param3!r} {m.param4!r} "
                f"x {m.x} y {m.y} z {m.z!r}   sent: {items[seq]}"
            )
        conn.mav.mission_ack_send(SYSID, 1, 0, 0)

        # holding modes in flight
        print("GUIDED:", command(conn, mavlink.MAV_CMD_DO_SET_MODE, 1, COPTER_MODES["GUIDED"]))
        print("arm:", command(conn, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1))
        print("takeoff 5 m:", command(conn, mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5))
        conn.mav.command_long_send(
            SYSID,
            1,
            mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
            0,
            mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
            100000,
            0,
            0,
            0,
            0,
            0,
        )
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            m = conn.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=1)
            if m is not None and m.relative_alt > 4700:
                break
        say(t0, f"at {m.relative_alt / 1000:.2f} m")
        for name in ("BRAKE", "LOITER", "BRAKE"):
            sent = time.monotonic()
            result, ack_s = command(conn, mavlink.MAV_CMD_DO_SET_MODE, 1, COPTER_MODES[name])
            while time.monotonic() < sent + 5:
                b = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=1)
                if (
                    b is not None
                    and b.get_srcSystem() == SYSID
                    and b.custom_mode == COPTER_MODES[name]
                ):
                    break
            print(
                f"{name}: COMMAND_ACK result {result} after {ack_s * 1000:.0f} ms; HEARTBEAT shows it after {(time.monotonic() - sent) * 1000:.0f} ms"
            )
        print("LAND:", command(conn, mavlink.MAV_CMD_DO_SET_MODE, 1, COPTER_MODES["LAND"]))
        conn.close()


def boot_answers(count: int) -> None:
    """`--boot N`: N instances at once; on each, MISSION_COUNT every 0.1 s from the moment
    serial0 accepts until a MISSION_REQUEST comes; every distinct answer, with its time."""
    homes = [(HOME[0] + 5e-5 * k, HOME[1], HOME[2]) for k in range(count)]
    with SitlFleet(SITL, [DEFAULTS], homes) as fleet:
        conns = [open_tcp(e, 30) for e in fleet.endpoints]
        t0 = time.monotonic()
        answers: list[list[str]] = [[] for _ in conns]
        done = [False] * count
        next_send = 0.0
        while not all(done) and time.monotonic() < t0 + 120:
            if time.monotonic() >= next_send:
                for k, conn in enumerate(conns):
                    if not done[k]:
                        conn.mav.mission_count_send(k + 1, 1, 11, 0)
                next_send = time.monotonic() + 0.1
            for k, conn in enumerate(conns):
                m = conn.recv_match(
                    type=["MISSION_ACK", "MISSION_REQUEST", "MISSION_REQUEST_INT"], blocking=False
                )
                while m is not None and not done[k]:
                    kind = m.get_type()
                    name = (
                        mavlink.enums["MAV_MISSION_RESULT"][m.type].name
                        if kind == "MISSION_ACK"
                        else kind
                    )
                    if not answers[k] or not answers[k][-1].endswith(name):
                        answers[k].append(f"{time.monotonic() - t0:.2f} s {name}")
                    done[k] = kind != "MISSION_ACK"
                    m = conn.recv_match(
                        type=["MISSION_ACK", "MISSION_REQUEST", "MISSION_REQUEST_INT"],
                        blocking=False,
                    )
            time.sleep(0.01)
        for k, a in enumerate(answers):
            print(f"instance {k}: MISSION_COUNT (11 items) answered: {'; '.join(a) or 'never'}")
        for conn in conns:
            conn.close()


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "--boot":
        boot_answers(int(sys.argv[2]))
    else:
        main()
