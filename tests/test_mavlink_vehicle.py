"""The vehicle verbs' judgement: readiness from the vehicle's own reports, and its clock."""

from __future__ import annotations

import numpy as np
import pytest

from showc.mavlink import mavlink
from showc.mavlink.upload import Endpoint
from showc.mavlink.vehicle import (
    EKF_REQUIRED,
    GPS_SENSOR,
    PREARM_BIT,
    BootClock,
    HoldResult,
    Vehicle,
    describe_hold,
    fly_streams,
)


@pytest.fixture
def vehicle():
    v = Vehicle(Endpoint(0, "drone_001", "udpout:127.0.0.1:9", 1))  # nothing listens: fed by hand
    yield v
    v.close()


def _heartbeat(armed: bool = False, mode: int = 0) -> object:
    base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if armed:
        base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    return mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, base, mode, 3, 3
    )


def _sys_status(present: int, health: int) -> object:
    return mavlink.MAVLink_sys_status_message(
        present, present, health, 100, 12600, 500, 90, 0, 0, 0, 0, 0, 0
    )


def _ekf(flags: int) -> object:
    return mavlink.MAVLink_ekf_status_report_message(flags, 0.1, 0.1, 0.1, 0.1, 0.1)


def _home() -> object:
    return mavlink.MAVLink_home_position_message(
        -353632620, 1491652370, 584000, 0, 0, 0, [1, 0, 0, 0], 0, 0, 0, 0
    )


def test_readiness_names_what_the_vehicle_still_lacks(vehicle):
    now = 100.0
    assert vehicle.readiness_problems() == ["no HEARTBEAT"]
    vehicle._on_message(_heartbeat(), now)
    assert vehicle.readiness_problems() == ["no HOME_POSITION", "no SYS_STATUS"]
    present = GPS_SENSOR | PREARM_BIT
    vehicle._on_message(_sys_status(present, 0), now)
    vehicle._on_message(_ekf(mavlink.EKF_ATTITUDE | mavlink.EKF_CONST_POS_MODE), now)
    vehicle._on_message(
        mavlink.MAVLink_statustext_message(3, b"PreArm: Need Position Estimate"), now
    )
    assert vehicle.readiness_problems() == [
        "no HOME_POSITION",
        f"EKF not ready (flags 0x{mavlink.EKF_ATTITUDE | mavlink.EKF_CONST_POS_MODE:x})",
        "GPS not healthy (SYS_STATUS)",
        "pre-arm checks failing: PreArm: Need Position Estimate",
    ]
    vehicle._on_message(_home(), now)
    vehicle._on_message(_ekf(EKF_REQUIRED), now)
    vehicle._on_message(_sys_status(present, GPS_SENSOR), now)
    assert vehicle.readiness_problems() == [
        "pre-arm checks failing: PreArm: Need Position Estimate"
    ]
    vehicle._on_message(_sys_status(present, present), now)
    assert vehicle.readiness_problems() == []


def test_checks_apply_where_the_vehicle_reports_them(vehicle):
    """A vehicle without EKF_STATUS_REPORT or a pre-arm bit (not ArduPilot) is judged on the rest."""
    vehicle._on_message(_heartbeat(), 1.0)
    vehicle._on_message(_home(), 1.0)
    vehicle._on_message(_sys_status(GPS_SENSOR, GPS_SENSOR), 1.0)
    assert vehicle.readiness_problems() == []


def test_stream_rates_are_measured_against_the_rate_asked(vehicle):
    import time

    streams = fly_streams(10.0)
    now = time.monotonic()
    for k in range(20):  # 10 Hz over the last 2 s
        vehicle._on_message(
            mavlink.MAVLink_local_position_ned_message(k * 100, 0, 0, 0, 0, 0, 0),
            now - 2.0 + k * 0.1 + 0.05,
        )
    for k in range(4):
        vehicle._on_message(_sys_status(0, 0), now - 2.0 + k * 0.5 + 0.1)
    problems = vehicle.stream_problems(streams)
    assert problems == ["HEARTBEAT at 0.0 Hz (asked 1 Hz)"]


def test_boot_clock_takes_the_least_delayed_reports_and_follows_drift():
    rng = np.random.default_rng(1)
    clock = BootClock()
    boot_ms = np.arange(0, 60_000, 100)
    rate = 0.97  # a loaded simulator: its clock runs 3 % slow against ours
    true_local = 500.0 + boot_ms / 1000 / rate
    delay = 0.002 + rng.exponential(0.03, len(boot_ms))  # jitter up to tens of ms
    for b, t in zip(boot_ms, true_local + delay, strict=True):
        clock.add(int(b), float(t))
    mapped = clock.to_local(boot_ms)
    error = mapped - true_local
    assert np.abs(error).max() < 0.01  # within the smallest delays, not the jitter
    assert np.abs((true_local + delay) - true_local).max() > 0.1  # receive stamps would not be


def test_boot_clock_starts_over_after_a_reboot():
    clock = BootClock()
    for k in range(100):
        clock.add(50_000 + k * 100, 10.0 + k * 0.1)
    for k in range(30):
        clock.add(k * 100, 40.0 + k * 0.1)  # booted again at local 40 s
    offset, rate = clock.mapping() or (0.0, 0.0)
    assert clock.resets == 1 and offset == pytest.approx(40.0) and rate == 1.0


def test_position_reports_keep_the_vehicles_time(vehicle):
    vehicle.recording = True
    for k, arrival in enumerate([10.00, 10.16, 10.20, 10.35]):  # late, early, late
        vehicle._on_message(
            mavlink.MAVLink_local_position_ned_message(5000 + k * 100, k, 0, -5, 1, 0, 0), arrival
        )
    assert [r.boot_ms for r in vehicle.reports] == [5000, 5100, 5200, 5300]
    local = vehicle.clock.to_local(np.array([r.boot_ms for r in vehicle.reports]))
    assert np.allclose(np.diff(local), 0.1)  # evenly spaced, as the vehicle measured them


def test_describe_hold_names_who_did_not_confirm():
    held = [HoldResult("drone_001", True, "BRAKE"), HoldResult("drone_002", True, "BRAKE")]
    assert describe_hold(held) == "every drone confirmed a hold (BRAKE)"
    lost = [*held, HoldResult("drone_003", False, "no HEARTBEAT for 2.0 s")]
    assert describe_hold(lost) == (
        "these drones did not confirm a hold: drone_003 (no HEARTBEAT for 2.0 s); "
        "the others confirmed (BRAKE)"
    )


def test_unanswered_message_intervals_fall_back_to_request_data_stream(vehicle, monkeypatch):
    """Nothing answers SET_MESSAGE_INTERVAL: each stream's group is asked for with
    REQUEST_DATA_STREAM instead, once per group, at the highest rate any of its messages needs."""
    sent = []
    monkeypatch.setattr(
        vehicle.conn.mav, "request_data_stream_send", lambda *args: sent.append(args)
    )
    streams = [
        s
        for s in fly_streams(10.0)
        if s.name in ("LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "HEARTBEAT")
    ]
    how = vehicle.request_streams(streams)
    assert how == {
        "LOCAL_POSITION_NED": "REQUEST_DATA_STREAM (SET_MESSAGE_INTERVAL unanswered)",
        "HEARTBEAT": "not requestable",
        "GLOBAL_POSITION_INT": "REQUEST_DATA_STREAM (SET_MESSAGE_INTERVAL unanswered)",
    }
    assert sent == [(1, 1, mavlink.MAV_DATA_STREAM_POSITION, 10, 1)]
