"""Hostile input never silences a fake fleet; an unsigned sender cannot steal a signed vehicle."""

from __future__ import annotations

import logging
import math
import time

import numpy as np
import pytest
from test_mavlink_fake_profiles import drain, takeoff
from test_mavlink_fake_vehicle import command, ground_station, wait_for

from showc.compiled.mission import MissionItem
from showc.mavlink import mavlink, mavutil
from showc.mavlink.fake import FakeFleet, Faults
from showc.mavlink.protocol import COPTER_MODES, item_message

pytestmark = pytest.mark.timeout(90)

NAN, INF = math.nan, math.inf


def alive(fleet: FakeFleet, conn, system: int) -> None:
    """The fleet thread runs and this vehicle still answers a command."""
    assert fleet._thread is not None and fleet._thread.is_alive()
    assert command(conn, system, mavlink.MAV_CMD_DO_SET_MODE, 1, COPTER_MODES["GUIDED"]) == 0


@pytest.mark.parametrize("bad", [NAN, INF])
def test_non_finite_commands_are_denied_and_the_fleet_goes_on(bad: float) -> None:
    with FakeFleet(3, 0, boot_scale=0.0) as fleet:
        conns = [ground_station(port) for port in fleet.ports]
        for conn in conns:
            wait_for(conn, "HEARTBEAT")
        conn, vehicle = conns[0], fleet.vehicles[0]
        takeoff(conn, vehicle, 3.0)  # armed in GUIDED: NAV_TAKEOFF would act on its altitude
        denied = mavlink.MAV_RESULT_DENIED
        assert command(conn, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, bad) == denied
        assert command(conn, 1, mavlink.MAV_CMD_DO_SET_MODE, 1, bad) == denied
        assert command(conn, 1, mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, bad) == denied
        assert command(conn, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, bad, 1e5) == denied
        assert command(conn, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, bad) == denied
        conn.mav.command_int_send(1, 1, 0, mavlink.MAV_CMD_DO_SET_MODE, 0, 0, 1, bad, 0, 0, 0, 0, 0)
        assert wait_for(conn, "COMMAND_ACK").result == denied
        # a setpoint with a non-finite field it uses is ignored; the last good one stands
        for field in range(3):
            position = [0.0, 0.0, -3.0]
            position[field] = bad
            conn.mav.set_position_target_local_ned_send(
                0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 0, *position, 0, 0, 0, 0, 0, 0, 0, 0
            )
        time.sleep(0.3)
        assert np.all(np.isfinite(vehicle.position_ned_m))
        assert vehicle.position_ned_m[2] == pytest.approx(-3.0, abs=0.1)
        assert vehicle.rejected >= 9 and vehicle.errors == 0 and fleet.errors == 0
        for system, c in enumerate(conns, start=1):
            alive(fleet, c, system)
        for c in conns:
            c.close()


def test_other_hostile_packets_change_nothing() -> None:
    with FakeFleet(2, 0, boot_scale=0.0) as fleet:
        vehicle = fleet.vehicles[0]
        conn = ground_station(fleet.ports[0])
        wait_for(conn, "HEARTBEAT")
        before = vehicle.params["WPNAV_SPEED"]
        conn.mav.param_set_send(1, 1, b"WPNAV_SPEED", NAN, mavlink.MAV_PARAM_TYPE_REAL32)
        conn.write(b"\xfd\xff\x00\x00garbage that is not MAVLink" * 20)  # noise on the link
        conn.mav.mission_count_send(1, 1, 2, 0)
        wait_for(conn, "MISSION_REQUEST")
        bad = MissionItem(16, 3, x=473977420, y=85455940, z=NAN)
        conn.mav.send(item_message(bad, 0, 1, 1))
        assert wait_for(conn, "MISSION_ACK").type == mavlink.MAV_MISSION_INVALID
        assert vehicle.upload is not None and vehicle.upload.items == []  # still open
        time.sleep(0.2)
        assert vehicle.params["WPNAV_SPEED"] == before
        alive(fleet, conn, 1)
        conn.close()


def test_an_exception_in_one_vehicle_is_logged_counted_and_contained(
    caplog: pytest.LogCaptureFixture,
) -> None:
    with FakeFleet(2, 0, boot_scale=0.0) as fleet:
        broken, sound = fleet.vehicles
        broken.handlers["PARAM_REQUEST_LIST"] = lambda msg, now: 1 / 0  # a handler that fails

        def broken_tick(*_args: object) -> None:
            raise RuntimeError("a vehicle's tick failed")

        conns = [ground_station(port) for port in fleet.ports]
        for conn in conns:
            wait_for(conn, "HEARTBEAT")
        with caplog.at_level(logging.ERROR, logger="showc.mavlink.fake"):
            conns[0].mav.param_request_list_send(1, 1)
            time.sleep(0.2)
            broken.tick = broken_tick  # type: ignore[method-assign]
            time.sleep(0.3)
        assert broken.errors >= 2 and fleet.errors >= 1
        assert "PARAM_REQUEST_LIST handler failed" in caplog.text
        assert "fake vehicle 1 failed; the fleet goes on" in caplog.text
        alive(fleet, conns[1], 2)  # the other vehicle is untouched
        assert wait_for(conns[1], "HEARTBEAT").get_srcSystem() == 2
        # the broken vehicle's messages are still handled (its tick is what failed)
        assert command(conns[0], 1, mavlink.MAV_CMD_DO_SET_MODE, 1, COPTER_MODES["GUIDED"]) == 0
        del sound
        for conn in conns:
            conn.close()


def signed_ground_station(port: int, key: bytes):
    conn = mavutil.mavlink_connection(
        f"udpout:127.0.0.1:{port}", source_system=255, source_component=190
    )
    conn.setup_signing(key, sign_outgoing=True, allow_unsigned_callback=lambda *_: False)
    conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    return conn


def test_an_unsigned_sender_does_not_redirect_signed_vehicles() -> None:
    key = bytes(range(32))
    with FakeFleet(16, 0, faults=Faults(signing_key=key), boot_scale=0.0) as fleet:
        signed = [signed_ground_station(port, key) for port in fleet.ports]
        for conn in signed:
            wait_for(conn, "HEARTBEAT")
        intruders = [ground_station(port) for port in fleet.ports]  # unsigned, other sockets
        for system, intruder in enumerate(intruders, start=1):
            for _ in range(3):
                intruder.mav.heartbeat_send(
                    mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0
                )
                intruder.mav.command_long_send(
                    system, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0
                )
        time.sleep(1.5)  # more than a heartbeat period: a redirected vehicle would have spoken
        heard = [drain(intruder, 0.05) for intruder in intruders]
        assert all(not got for got in heard), "an unsigned sender got replies"
        for conn in signed:  # every vehicle still answers its signed ground station
            wait_for(conn, "HEARTBEAT", timeout_s=2.5)
        assert not any(v.armed for v in fleet.vehicles)
        assert all(v.rejected >= 6 for v in fleet.vehicles)
        for conn in signed + intruders:
            conn.close()
