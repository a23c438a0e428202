"""The fake vehicles' autopilot profiles against the facts measured on ArduCopter 4.7 SITL.

Every number checked here is the one the SITL returned (see `showc.mavlink.fake`'s docstring
and `bench/vehicle_facts.py`, which runs the same probe against both).
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
import pytest
from test_mavlink_fake_vehicle import command, ground_station, wait_for

from showc.compiled.mission import MissionItem
from showc.mavlink import mavlink
from showc.mavlink.fake import ARDUPILOT, Boot, FakeFleet
from showc.mavlink.fake.profiles import with_boot
from showc.mavlink.protocol import COPTER_MODES, item_message

pytestmark = pytest.mark.timeout(90)

LAT, LON = 473977420, 85455940
SENT = [  # what the SITL probe uploaded (bench/vehicle_facts.py)
    MissionItem(16, 0, x=LAT + 5, y=LON + 5, z=123.456),
    MissionItem(22, 3, x=LAT, y=LON, z=10.4374847),
    MissionItem(178, 3, 1.0, 2.5, -1.0, 0.0),
    MissionItem(16, 3, 1.5, 2.7, 3.2, 45.5, x=LAT + 1000, y=LON, z=10.4374847),
    MissionItem(21, 3, 5.0, 1.0, 7.0, 9.0, x=LAT + 20, y=LON + 20, z=0.0),
]


def send_item(conn, seq: int, system: int = 1) -> None:
    conn.mav.send(item_message(SENT[seq], seq, system, 1))


def drain(conn, seconds: float) -> list:
    out, deadline = [], time.monotonic() + seconds
    while time.monotonic() < deadline:
        msg = conn.recv_match(blocking=True, timeout=0.05)
        if msg is not None:
            out.append(msg)
    return out


def test_ardupilot_upload_as_measured_on_sitl() -> None:
    home_lla = (47.3977419, 8.5455941, 488.08)  # the SITL's home, as it returned it at seq 0
    with FakeFleet(1, 0, homes=[home_lla], boot_scale=0.0) as fleet:
        vehicle = fleet.vehicles[0]
        conn = ground_station(fleet.ports[0])
        wait_for(conn, "HEARTBEAT")
        conn.mav.mission_count_send(1, 1, len(SENT), 0)
        first = wait_for(conn, "MISSION_REQUEST")  # the legacy request, as ArduCopter
        assert first.seq == 0
        send_item(conn, 0)
        assert wait_for(conn, "MISSION_REQUEST").seq == 1
        send_item(conn, 0)  # a repeat
        assert wait_for(conn, "MISSION_ACK").type == mavlink.MAV_MISSION_INVALID_SEQUENCE
        send_item(conn, 2)  # out of sequence
        assert wait_for(conn, "MISSION_ACK").type == mavlink.MAV_MISSION_INVALID_SEQUENCE
        assert vehicle.upload is not None  # the transaction stays open
        for seq in range(1, len(SENT)):
            send_item(conn, seq)
        ack = wait_for(conn, "MISSION_ACK")
        assert ack.type == mavlink.MAV_MISSION_ACCEPTED
        assert not [m for m in drain(conn, 0.2) if m.get_type() == "MISSION_REQUEST_INT"]
        # the read-back, field by field as the SITL returned it
        got = []
        for seq in range(len(SENT)):
            conn.mav.mission_request_int_send(1, 1, seq, 0)
            got.append(wait_for(conn, "MISSION_ITEM_INT", condition=lambda m, s=seq: m.seq == s))
        home = got[0]
        assert (home.frame, home.command, home.x, home.y, home.z) == (
            0,
            16,
            473977419,
            85455941,
            488.0799865722656,
        )
        assert (got[1].frame, got[1].x, got[1].y, got[1].z) == (3, LAT, LON, 10.429999351501465)
        assert (got[2].frame, got[2].x, got[2].y, got[2].z) == (0, 0, 0, 0.0)
        assert (got[2].param1, got[2].param2, got[2].param3, got[2].param4) == (1, 2.5, -1, 0)
        assert (got[3].param1, got[3].param2, got[3].param3, got[3].param4) == (1, 0, 0, 0)
        assert got[3].z == 10.429999351501465
        assert (got[4].param1, got[4].param2, got[4].param3, got[4].param4) == (5, 0, 0, 1)
        assert (got[4].x, got[4].y) == (LAT + 20, LON + 20)
        # a legacy MISSION_REQUEST gets the float MISSION_ITEM
        conn.mav.mission_request_send(1, 1, 3, 0)
        legacy = wait_for(conn, "MISSION_ITEM")
        assert legacy.seq == 3 and legacy.x == pytest.approx((LAT + 1000) / 1e7, abs=1e-5)
        # beyond the mission: INVALID_SEQUENCE
        conn.mav.mission_request_int_send(1, 1, 50, 0)
        assert wait_for(conn, "MISSION_ACK").type == mavlink.MAV_MISSION_INVALID_SEQUENCE
        conn.close()


def test_ardupilot_upload_timers_and_a_cancel_it_ignores() -> None:
    # the measured 1 s request repeat; the 8 s cancel shortened to keep the test short
    profile = replace(ARDUPILOT, upload_timeout_s=2.5)
    with FakeFleet(1, 0, autopilot=profile, boot_scale=0.0) as fleet:
        vehicle = fleet.vehicles[0]
        old = [MissionItem(16, 3, x=LAT, y=LON, z=5.0)] * 3
        vehicle.missions[0] = list(old)
        conn = ground_station(fleet.ports[0])
        wait_for(conn, "HEARTBEAT")
        conn.mav.mission_count_send(1, 1, 4, 0)
        started = time.monotonic()
        wait_for(conn, "MISSION_REQUEST")
        conn.mav.mission_ack_send(1, 1, mavlink.MAV_MISSION_OPERATION_CANCELLED, 0)
        repeats, cancelled = [], None
        while cancelled is None and time.monotonic() - started < 4.0:
            msg = conn.recv_match(blocking=True, timeout=0.05)
            if msg is None:
                continue
            if msg.get_type() == "MISSION_REQUEST":
                repeats.append(time.monotonic() - started)
            elif msg.get_type() == "MISSION_ACK":
                cancelled = (msg.type, time.monotonic() - started)
        assert len(repeats) == 2 and 0.6 < repeats[0] < 1.6  # every 1 s (a busy machine lags)
        assert cancelled is not None and cancelled[0] == mavlink.MAV_MISSION_OPERATION_CANCELLED
        assert cancelled[1] == pytest.approx(2.5, abs=0.3)
        assert list(vehicle.mission_items()) == old
        conn.close()


def test_ardupilot_boot_no_space_no_home_and_arming_refused_until_ready() -> None:
    boot = Boot(mission_store_s=1.0, home_s=2.0, position_s=3.0)
    with FakeFleet(1, 0, autopilot=with_boot(ARDUPILOT, boot)) as fleet:
        created = fleet.vehicles[0].boot_time
        conn = ground_station(fleet.ports[0])
        wait_for(conn, "HEARTBEAT")
        conn.mav.mission_count_send(1, 1, 2, 0)
        assert wait_for(conn, "MISSION_ACK").type == mavlink.MAV_MISSION_NO_SPACE
        for msg_id in (
            mavlink.MAVLINK_MSG_ID_SYS_STATUS,
            mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT,
        ):
            assert command(conn, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 100_000) == 0
        status = wait_for(conn, "SYS_STATUS")
        assert not status.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_PREARM_CHECK
        assert wait_for(conn, "EKF_STATUS_REPORT").flags == 0xA7
        assert command(conn, 1, mavlink.MAV_CMD_DO_SET_MODE, 1, COPTER_MODES["GUIDED"]) == 0
        conn.mav.command_long_send(
            1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0
        )
        answers = drain(conn, 0.5)
        acks = [m for m in answers if m.get_type() == "COMMAND_ACK"]
        assert [a.result for a in acks] == [mavlink.MAV_RESULT_FAILED]  # result 4, as SITL
        texts = [m.text for m in answers if m.get_type() == "STATUSTEXT"]
        assert texts == ["Arm: Need Position Estimate"]
        hint = command(
            conn, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION
        )
        assert hint == 0 and not [m for m in drain(conn, 0.3) if m.get_type() == "HOME_POSITION"]
        assert time.monotonic() - created < boot.home_s  # all of that while booting
        # ready: MISSION_COUNT, HOME_POSITION and arming each when its time has come
        while time.monotonic() - created < boot.mission_store_s:
            time.sleep(0.05)
        conn.mav.mission_count_send(1, 1, 2, 0)
        assert wait_for(conn, "MISSION_REQUEST").seq == 0
        while time.monotonic() - created < boot.position_s + 0.05:
            time.sleep(0.05)
        command(conn, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION)
        wait_for(conn, "HOME_POSITION")
        assert command(conn, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
        status = wait_for(conn, "SYS_STATUS", condition=lambda m: m.onboard_control_sensors_health)
        wait_for(conn, "EKF_STATUS_REPORT", condition=lambda m: m.flags == 0x33F)
        assert status.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_PREARM_CHECK
        conn.close()


def test_ardupilot_streams_nothing_until_asked() -> None:
    with FakeFleet(1, 0, boot_scale=0.0) as fleet:
        vehicle = fleet.vehicles[0]
        conn = ground_station(fleet.ports[0])
        quiet = {m.get_type() for m in drain(conn, 1.5)}
        assert quiet == {"HEARTBEAT"}
        gpi = mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
        assert command(conn, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, gpi, 100_000) == 0
        drain(conn, 0.3)
        count = sum(m.get_type() == "GLOBAL_POSITION_INT" for m in drain(conn, 1.0))
        assert 7 <= count <= 13  # 10 Hz
        assert command(conn, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, gpi, -1) == 0
        drain(conn, 0.2)
        assert not [m for m in drain(conn, 0.5) if m.get_type() == "GLOBAL_POSITION_INT"]
        # the fallback: REQUEST_DATA_STREAM sets the MAV1_ stream-rate parameters
        conn.mav.request_data_stream_send(1, 1, mavlink.MAV_DATA_STREAM_POSITION, 4, 1)
        wait_for(conn, "LOCAL_POSITION_NED")
        assert vehicle.params["MAV1_POSITION"] == 4.0
        conn.mav.request_data_stream_send(1, 1, mavlink.MAV_DATA_STREAM_ALL, 0, 0)
        drain(conn, 0.4)
        assert {m.get_type() for m in drain(conn, 0.6)} <= {"HEARTBEAT"}
        conn.close()


def takeoff(conn, vehicle, altitude_m: float = 5.0) -> None:
    vehicle.params["WPNAV_SPEED_UP"] = 300.0
    assert command(conn, 1, mavlink.MAV_CMD_DO_SET_MODE, 1, COPTER_MODES["GUIDED"]) == 0
    assert command(conn, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
    assert command(conn, 1, mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, altitude_m) == 0
    deadline = time.monotonic() + 10
    while vehicle.position_ned_m[2] > -altitude_m + 0.02 and time.monotonic() < deadline:
        time.sleep(0.05)


def north(conn, speed_mps: float, t_s: float) -> None:
    conn.mav.set_position_target_local_ned_send(
        0,
        1,
        1,
        mavlink.MAV_FRAME_LOCAL_NED,
        0,
        speed_mps * t_s,
        0,
        -5,
        speed_mps,
        0,
        0,
        0,
        0,
        0,
        0,
        0,
    )


@pytest.mark.parametrize("autopilot", ["ardupilot", "generic"])
def test_brake_holds_where_it_stops_and_ignores_setpoints(autopilot: str) -> None:
    with FakeFleet(1, 0, autopilot=autopilot, boot_scale=0.0) as fleet:
        vehicle = fleet.vehicles[0]
        conn = ground_station(fleet.ports[0])
        wait_for(conn, "HEARTBEAT")
        takeoff(conn, vehicle)
        start = time.monotonic()
        while (t := time.monotonic() - start) < 2.0:
            north(conn, 3.0, t)
            time.sleep(0.05)
        assert vehicle.velocity_ned_mps[0] > 2.0
        assert command(conn, 1, mavlink.MAV_CMD_DO_SET_MODE, 1, COPTER_MODES["BRAKE"]) == 0
        braked_at = vehicle.position_ned_m.copy()
        for _ in range(30):  # the setpoints go on; BRAKE does not follow them
            north(conn, 3.0, time.monotonic() - start)
            time.sleep(0.05)
        assert float(np.linalg.norm(vehicle.velocity_ned_mps)) < 0.1
        stopping_m = 3.0**2 / (2 * vehicle.limits.max_accel_mps2)
        assert abs(vehicle.position_ned_m[0] - braked_at[0]) < stopping_m + 0.5
        assert vehicle.position_ned_m[2] == pytest.approx(-5.0, abs=0.1)
        assert vehicle.mode_name == "BRAKE"
        conn.close()


def test_loiter_without_rc_descends_on_ardupilot_and_holds_on_generic() -> None:
    for autopilot, landed in (("ardupilot", True), ("generic", False)):
        with FakeFleet(1, 0, autopilot=autopilot, boot_scale=0.0) as fleet:
            vehicle = fleet.vehicles[0]
            vehicle.params["LAND_SPEED"] = 300.0
            conn = ground_station(fleet.ports[0])
            wait_for(conn, "HEARTBEAT")
            takeoff(conn, vehicle, 3.0)
            assert command(conn, 1, mavlink.MAV_CMD_DO_SET_MODE, 1, COPTER_MODES["LOITER"]) == 0
            deadline = time.monotonic() + 6.0  # 3 m down at up to 2 m/s, jerk-limited
            while time.monotonic() < deadline and vehicle.armed:
                time.sleep(0.1)
            assert vehicle.on_ground == landed and vehicle.armed != landed, autopilot
            conn.close()


def test_auto_reports_reached_items_per_profile() -> None:
    items = [
        MissionItem(16, 0, x=LAT, y=LON, z=488.0),
        MissionItem(22, 3, x=LAT, y=LON, z=3.0),
        MissionItem(178, 2, 1.0, 4.0, -1.0),
        MissionItem(16, 3, x=LAT + 300, y=LON, z=3.0),
        MissionItem(178, 2, 1.0, 4.0, -1.0),
        MissionItem(16, 3, x=LAT + 300, y=LON + 300, z=3.0),
        MissionItem(21, 3, x=LAT + 300, y=LON + 300),
    ]
    # ArduCopter reports the last item completed: the DO item after takeoff and after the
    # first waypoint, the last waypoint (SITL: [2, 4, 5] for this mission)
    expected = {"ardupilot": ({2, 4, 5}, False), "generic": ({1, 3, 5}, True)}
    for autopilot, (reached_seqs, current_unasked) in expected.items():
        with FakeFleet(1, 0, autopilot=autopilot, boot_scale=0.0, speedup=4.0) as fleet:
            vehicle = fleet.vehicles[0]
            vehicle.missions[0] = list(items)
            vehicle.params["LAND_SPEED"] = 300.0
            conn = ground_station(fleet.ports[0])
            wait_for(conn, "HEARTBEAT")
            assert command(conn, 1, mavlink.MAV_CMD_DO_SET_MODE, 1, COPTER_MODES["GUIDED"]) == 0
            assert command(conn, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
            assert command(conn, 1, mavlink.MAV_CMD_MISSION_START) == 0
            seen = []
            deadline = time.monotonic() + 20
            while time.monotonic() < deadline and (vehicle.armed or not seen):
                seen += drain(conn, 0.2)
            reached = {m.seq for m in seen if m.get_type() == "MISSION_ITEM_REACHED"}
            current = [m for m in seen if m.get_type() == "MISSION_CURRENT"]
            assert reached == reached_seqs, autopilot
            assert bool(current) == current_unasked, autopilot
            assert not vehicle.armed and vehicle.on_ground
            conn.close()


def test_generic_stores_exactly_and_asks_with_mission_request_int() -> None:
    with FakeFleet(1, 0, autopilot="generic") as fleet:
        conn = ground_station(fleet.ports[0])
        wait_for(conn, "HEARTBEAT")
        conn.mav.mission_count_send(1, 1, len(SENT), 0)
        for seq in range(len(SENT)):
            request = wait_for(conn, "MISSION_REQUEST_INT", condition=lambda m, s=seq: m.seq == s)
            send_item(conn, request.seq)
        assert wait_for(conn, "MISSION_ACK").type == mavlink.MAV_MISSION_ACCEPTED
        assert list(fleet.vehicles[0].mission_items()) == SENT  # item 0 too, all exact
        conn.close()


def test_generic_px4_hold_mode_holds() -> None:
    from showc.mavlink.fake.profiles import PX4_HOLD_MODE

    with FakeFleet(1, 0, autopilot="generic") as fleet:
        vehicle = fleet.vehicles[0]
        conn = ground_station(fleet.ports[0])
        wait_for(conn, "HEARTBEAT")
        takeoff(conn, vehicle, 3.0)
        assert command(conn, 1, mavlink.MAV_CMD_DO_SET_MODE, 1, PX4_HOLD_MODE) == 0
        time.sleep(1.0)
        assert vehicle.mode_name == "HOLD" and vehicle.armed
        assert vehicle.position_ned_m[2] == pytest.approx(-3.0, abs=0.05)
        assert wait_for(conn, "HEARTBEAT").custom_mode == PX4_HOLD_MODE
        conn.close()


def test_cli_fake_vehicles_names_its_profile_and_boot() -> None:
    from typer.testing import CliRunner

    from showc.cli import app

    runner = CliRunner()
    result = runner.invoke(
        app, ["fake-vehicles", "--count", "2", "--base-port", "0", "--duration", "0.2"]
    )
    assert result.exit_code == 0, result.output
    assert "ardupilot" in result.output and "arming from 45 s" in result.output
    result = runner.invoke(
        app,
        [
            "fake-vehicles",
            "--count",
            "2",
            "--base-port",
            "0",
            "--duration",
            "0.2",
            "--autopilot",
            "generic",
        ],
    )
    assert result.exit_code == 0 and "generic" in result.output
    assert "booting" not in result.output
    result = runner.invoke(app, ["fake-vehicles", "--autopilot", "px5", "--duration", "0.1"])
    assert result.exit_code == 2 and "px5" in result.output
