"""The fake vehicles' side of MAVLink, driven by a plain pymavlink ground station."""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from test_missions_fixtures import PAPER, compile_with_missions, endpoints_for

from showc import geo
from showc.compiled.mission import MissionItem, read_waypoints
from showc.compiled.show import read_compiled
from showc.legs import (
    LAND_SETTLE_S,
    SETTLE_S,
    START_LAG_HORIZONTAL_S,
    START_LAG_VERTICAL_S,
)
from showc.mavlink import mavlink, mavutil
from showc.mavlink.fake import FakeFleet, homes_for_show
from showc.mavlink.fake.mission import ardupilot_stored, home_item
from showc.mavlink.fake.profiles import GENERIC
from showc.mavlink.protocol import COPTER_MODES
from showc.mavlink.upload import MissionLink, upload_fleet

pytestmark = pytest.mark.timeout(90)


@pytest.fixture(scope="module")
def compiled(tmp_path_factory) -> Path:
    return compile_with_missions(PAPER, tmp_path_factory.mktemp("paper") / "out")


def ground_station(port: int):
    conn = mavutil.mavlink_connection(
        f"udpout:127.0.0.1:{port}", source_system=255, source_component=190
    )
    conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    return conn


def wait_for(conn, kind: str, timeout_s: float = 3.0, condition=lambda m: True):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = conn.recv_match(type=kind, blocking=True, timeout=0.1)
        if msg is not None and condition(msg):
            return msg
    raise AssertionError(f"no {kind} within {timeout_s} s")


def command(conn, system: int, cmd: int, *params: float) -> int:
    p = [*params, 0, 0, 0, 0, 0, 0, 0][:7]
    conn.mav.command_long_send(system, 1, cmd, 0, *p)
    return wait_for(conn, "COMMAND_ACK", condition=lambda m: m.command == cmd).result


def test_identity_capabilities_home_and_params() -> None:
    with FakeFleet(2, 0, boot_scale=0.0) as fleet:
        conn = ground_station(fleet.ports[1])
        beat = wait_for(conn, "HEARTBEAT")
        assert (beat.get_srcSystem(), beat.get_srcComponent()) == (2, 1)
        assert (
            beat.type == mavlink.MAV_TYPE_QUADROTOR
            and beat.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
        )
        assert (
            command(
                conn, 2, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION
            )
            == 0
        )
        version = wait_for(conn, "AUTOPILOT_VERSION")
        assert version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
        # ArduCopter sends HOME_POSITION when asked (and streams nothing unasked)
        assert (
            command(conn, 2, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION)
            == 0
        )
        home = wait_for(conn, "HOME_POSITION")
        assert (home.latitude, home.longitude) == (
            round(fleet.vehicles[1].home[0] * 1e7),
            round(fleet.vehicles[1].home[1] * 1e7),
        )
        conn.mav.param_request_list_send(2, 1)
        names = {
            wait_for(conn, "PARAM_VALUE").param_id for _ in range(len(fleet.vehicles[1].params))
        }
        assert {"MAV_SYSID", "WPNAV_SPEED", "MAV1_POSITION"} <= names  # the 4.7 names
        conn.mav.param_set_send(2, 1, b"WPNAV_SPEED", 250.0, mavlink.MAV_PARAM_TYPE_REAL32)
        assert (
            wait_for(
                conn, "PARAM_VALUE", condition=lambda m: m.param_id == "WPNAV_SPEED"
            ).param_value
            == 250.0
        )
        conn.close()


def test_generic_identity_streams_telemetry_unasked() -> None:
    with FakeFleet(1, 0, autopilot="generic") as fleet:
        conn = ground_station(fleet.ports[0])
        assert wait_for(conn, "HEARTBEAT").autopilot == mavlink.MAV_AUTOPILOT_GENERIC
        for kind in (
            "GLOBAL_POSITION_INT",
            "LOCAL_POSITION_NED",
            "ATTITUDE",
            "SYS_STATUS",
            "HOME_POSITION",
        ):
            wait_for(conn, kind)
        assert "SYSID_THISMAV" in fleet.vehicles[0].params
        conn.close()


def small_mission(n: int, lat0: int = 473977420) -> tuple[MissionItem, ...]:
    return tuple(
        MissionItem(16, 3, float(k), x=lat0 + 100 * k, y=85455940, z=10.0) for k in range(n)
    )


def test_partial_and_cancelled_uploads_keep_the_old_mission() -> None:
    with FakeFleet(1, 0, autopilot="generic") as fleet:  # the generic timeouts and cancel
        vehicle = fleet.vehicles[0]
        old = small_mission(4)
        vehicle.missions[0] = list(old)
        conn = ground_station(fleet.ports[0])
        wait_for(conn, "HEARTBEAT")
        # Partial: two items, then silence; the vehicle gives up after its retries.
        conn.mav.mission_count_send(1, 1, 6, 0)
        for seq in range(2):
            request = wait_for(conn, "MISSION_REQUEST_INT", condition=lambda m, s=seq: m.seq == s)
            assert request.mission_type == 0
            conn.mav.send(_item(small_mission(6, 470000000)[seq], seq))
        ack = wait_for(conn, "MISSION_ACK", timeout_s=4.0)
        assert ack.type == mavlink.MAV_MISSION_OPERATION_CANCELLED
        assert vehicle.mission_items() == old
        # Cancelled by the sender.
        conn.mav.mission_count_send(1, 1, 6, 0)
        wait_for(conn, "MISSION_REQUEST_INT")
        conn.mav.mission_ack_send(1, 1, mavlink.MAV_MISSION_OPERATION_CANCELLED, 0)
        time.sleep(0.1)
        assert vehicle.upload is None and vehicle.mission_items() == old
        conn.close()


def _item(item: MissionItem, seq: int, mission_type: int = 0):
    from showc.mavlink.protocol import item_message

    return item_message(item, seq, 1, 1, mission_type)


def test_mission_types_clear_and_download() -> None:
    from showc.compiled.mission import Mission

    # generic: until upload compares at ArduPilot storage (its download is the rewritten one)
    with FakeFleet(1, 0, autopilot="generic") as fleet:
        link = MissionLink(endpoints_for(fleet)[0])
        link.open()
        link.wait_heartbeat()
        mission = Mission(small_mission(5))
        fence = Mission(
            tuple(MissionItem(5003, 0, 4.0, x=473977420 + k, y=85455940) for k in range(4))
        )
        link.upload(mission)
        link.upload(fence, mission_type=mavlink.MAV_MISSION_TYPE_FENCE)
        assert link.download() == Mission(
            tuple(
                MissionItem(**{**it.__dict__, "current": 1 if k == 0 else 0})
                for k, it in enumerate(mission.items)
            )
        )
        assert link.download(mission_type=mavlink.MAV_MISSION_TYPE_FENCE).items == fence.items
        link.conn.mav.mission_clear_all_send(1, 1, mavlink.MAV_MISSION_TYPE_MISSION)
        assert wait_for(link.conn, "MISSION_ACK").type == mavlink.MAV_MISSION_ACCEPTED
        assert fleet.vehicles[0].mission_items() == ()
        assert fleet.vehicles[0].mission_items(mavlink.MAV_MISSION_TYPE_FENCE) == fence.items
        link.close()


def test_guided_takeoff_and_setpoint_tracking() -> None:
    with FakeFleet(1, 0, boot_scale=0.0) as fleet:
        vehicle = fleet.vehicles[0]
        conn = ground_station(fleet.ports[0])
        wait_for(conn, "HEARTBEAT")
        conn.mav.param_set_send(1, 1, b"WPNAV_SPEED_UP", 300.0, mavlink.MAV_PARAM_TYPE_REAL32)
        wait_for(conn, "PARAM_VALUE", condition=lambda m: m.param_id == "WPNAV_SPEED_UP")
        assert command(conn, 1, mavlink.MAV_CMD_DO_SET_MODE, 1, COPTER_MODES["GUIDED"]) == 0
        assert command(conn, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
        assert command(conn, 1, mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5.0) == 0
        deadline = time.monotonic() + 10
        while vehicle.position_ned_m[2] > -4.99 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert vehicle.position_ned_m[2] == pytest.approx(-5.0, abs=0.02)
        # A target moving north at 2 m/s, streamed at 10 Hz, starting where the vehicle is.
        errors = []
        start = time.monotonic()
        while (t := time.monotonic() - start) < 3.0:
            conn.mav.set_position_target_local_ned_send(
                0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 0, 2.0 * t, 0, -5, 2.0, 0, 0, 0, 0, 0, 0, 0
            )
            time.sleep(0.1)
            if t > 1.5:  # after the first second the loop has caught the ramp
                errors.append(abs(vehicle.position_ned_m[0] - 2.0 * (time.monotonic() - start)))
        assert max(errors) < 0.3
        conn.close()


def upload_and_arm(fleet: FakeFleet, missions: list) -> list:
    """Upload the missions, then GUIDED and arm every vehicle; the ground-station links.

    The ArduPilot profile stores what ArduCopter stores (home at 0, cm altitudes, ...):
    check that, not the uploader's read-back (which compares exactly until upload knows it).
    """
    results = upload_fleet(endpoints_for(fleet), missions)
    if fleet.profile.name == "generic":
        assert all(r.ok for r in results), [r.message for r in results]
    for vehicle, mission in zip(fleet.vehicles, missions, strict=True):
        expected = list(mission.items)
        if fleet.profile.name == "ardupilot":
            expected = [home_item(vehicle.home)] + [ardupilot_stored(it) for it in expected[1:]]
        assert list(vehicle.mission_items()) == expected
    conns = [ground_station(port) for port in fleet.ports]
    for i, conn in enumerate(conns):
        wait_for(conn, "HEARTBEAT")
        assert command(conn, i + 1, mavlink.MAV_CMD_DO_SET_MODE, 1, COPTER_MODES["GUIDED"]) == 0
        assert command(conn, i + 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
    return conns


def test_auto_flight_lands_every_drone_on_its_landing_spot(compiled: Path) -> None:
    show = read_compiled(compiled)
    homes = homes_for_show(show.origin, show.heading_deg, show.homes_m)
    limits = show.limits
    missions = [
        read_waypoints(compiled / "drones" / f"drone_{i + 1:03d}.waypoints") for i in range(16)
    ]
    with FakeFleet(
        16, 0, homes=homes, limits=limits, speedup=8.0, telemetry_hz=2.0, boot_scale=0.0
    ) as fleet:
        conns = upload_and_arm(fleet, missions)
        for i, conn in enumerate(conns):
            assert command(conn, i + 1, mavlink.MAV_CMD_MISSION_START) == 0
        highest = np.zeros(16)
        reached: set[int] = set()
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            highest = np.maximum(highest, [-v.position_ned_m[2] for v in fleet.vehicles])
            msg = conns[0].recv_match(type="MISSION_ITEM_REACHED", blocking=False)
            if msg is not None:
                reached.add(int(msg.seq))
            if all(not v.armed for v in fleet.vehicles):
                break
            time.sleep(0.02)
        landed = [v.position_ned_m.copy() for v in fleet.vehicles]
        armed = [v.armed for v in fleet.vehicles]
        for conn in conns:
            conn.close()
    assert not any(armed), "some drones are still flying"
    # ArduCopter reports each completed waypoint, or the DO item completed right after it
    items = missions[0].items
    for k, it in enumerate(items):
        if k > 0 and it.command == 16:
            reported = k
            while reported + 1 < len(items) and items[reported + 1].command == 178:
                reported += 1  # the last of the DO items that complete with it
            assert reported in reached, f"no MISSION_ITEM_REACHED for seq {k} (or {reported})"
    assert np.all(highest > 9.5)  # they flew the show at its 10 m altitude
    # The paper show has no landing: each drone lands in place, at its report's landing spot
    # (NED of its own home), on the ground.
    for i, position in enumerate(landed):
        spot = np.append(show.landing_spots_m[i], 0.0)
        spot_ned = geo.geodetic_to_ned(
            geo.show_to_geodetic(spot, show.origin, show.heading_deg), homes[i]
        )
        assert np.linalg.norm(position - spot_ned) < 0.05


def takeoff_landing_script(tmp_path: Path) -> Path:
    """sitl_tests/four_drones.yaml with a planned takeoff and landing."""
    text = (Path(__file__).resolve().parent.parent / "sitl_tests" / "four_drones.yaml").read_text()
    text = text.replace(
        "  keyframes:\n", "  takeoff: {altitude_m: 6.0, duration_s: 4.0}\n  keyframes:\n"
    )
    text = text.replace(
        "{formation: square, hold_s: 3.0}", "{formation: square, transition_s: 4.0, hold_s: 2.5}"
    )
    text += "  landing: {altitude_m: 6.0, transition_s: 6.0, descent_s: 6.0}\n"
    path = tmp_path / "takeoff_landing.yaml"
    path.write_text(text)
    return path


def test_auto_arrivals_follow_the_planned_times(tmp_path: Path) -> None:
    from showc.emit.missions import build_mission
    from showc.script_file import load_show

    out = compile_with_missions(takeoff_landing_script(tmp_path), tmp_path / "out")
    show = read_compiled(out)
    script = load_show(out / "show.yaml")
    # The fake flies the missions' own leg model: compare with the arrival times that model
    # predicts (how far those are from the plan is the report's max_arrival_error_s).
    built = [build_mission(script, show.trajectory, i) for i in range(4)]
    planned = [
        {row["seq"]: row["predicted_s"] for row in b.arrival_table if row["planned_s"] is not None}
        for b in built
    ]
    missions = [read_waypoints(out / "drones" / f"drone_{i + 1:03d}.waypoints") for i in range(4)]
    speedup = 4.0
    homes = homes_for_show(show.origin, show.heading_deg, show.homes_m)
    # generic: one MISSION_ITEM_REACHED per waypoint on arrival (ArduCopter reports an item
    # when it completes, after its hold, and only the last of a waypoint and its DO items),
    # with ArduCopter's settle over a spot it is already at, its legs planned from rest and
    # their late start after a hold, which the model predicts
    profile = replace(
        GENERIC,
        settle_s=SETTLE_S,
        land_settle_s=LAND_SETTLE_S,
        legs_from_rest=True,
        start_lag_horizontal_s=START_LAG_HORIZONTAL_S,
        start_lag_vertical_s=START_LAG_VERTICAL_S,
    )
    with FakeFleet(
        4, 0, homes=homes, limits=show.limits, speedup=speedup, autopilot=profile
    ) as fleet:
        for vehicle in fleet.vehicles:  # OUT/ardupilot.parm: what the missions are timed for
            for line in (out / "ardupilot.parm").read_text().splitlines():
                fields = line.split("#")[0].split()
                if len(fields) == 2 and fields[0] in vehicle.params:
                    vehicle.params[fields[0]] = float(fields[1])
        conns = upload_and_arm(fleet, missions)
        started = time.monotonic()
        for i, conn in enumerate(conns):
            conn.mav.command_long_send(
                i + 1, 1, mavlink.MAV_CMD_MISSION_START, 0, 0, 0, 0, 0, 0, 0, 0
            )
        reached: list[dict[int, float]] = [{} for _ in conns]
        touchdown: list[float | None] = [None] * 4
        deadline = started + 1.5 * show.trajectory.duration_s / speedup
        while time.monotonic() < deadline and None in touchdown:
            for k, conn in enumerate(conns):
                while (
                    msg := conn.recv_match(type="MISSION_ITEM_REACHED", blocking=False)
                ) is not None:
                    reached[k].setdefault(int(msg.seq), (time.monotonic() - started) * speedup)
                if touchdown[k] is None and not fleet.vehicles[k].armed:
                    touchdown[k] = (time.monotonic() - started) * speedup
            time.sleep(0.002)
        landed = [v.position_ned_m.copy() for v in fleet.vehicles]
        for conn in conns:
            conn.close()
    # one fleet tick is 0.08 s of simulated time at this speedup
    for k in range(4):
        land_seq = len(missions[k].items) - 1
        for seq, t_plan in planned[k].items():
            flown = touchdown[k] if seq == land_seq else reached[k].get(seq)
            assert flown is not None, f"drone {k + 1} never reached seq {seq}"
            assert abs(flown - t_plan) < 0.25, (
                f"drone {k + 1} seq {seq}: {flown:.2f} s, planned {t_plan:.2f} s"
            )
        assert np.linalg.norm(landed[k]) < 0.05


AUTO_SPEEDUP = 4.0


def _reached_in_auto(conn, last_seq: int, timeout_s: float) -> dict[int, float]:
    """Start the mission and collect MISSION_ITEM_REACHED (simulated seconds from the start,
    at AUTO_SPEEDUP) until `last_seq` is reached or `timeout_s` of simulated time passed."""
    conn.mav.command_long_send(1, 1, mavlink.MAV_CMD_MISSION_START, 0, 0, 0, 0, 0, 0, 0, 0)
    started = time.monotonic()
    reached: dict[int, float] = {}
    while last_seq not in reached and time.monotonic() < started + timeout_s / AUTO_SPEEDUP:
        msg = conn.recv_match(type="MISSION_ITEM_REACHED", blocking=True, timeout=0.05)
        if msg is not None:
            reached.setdefault(int(msg.seq), (time.monotonic() - started) * AUTO_SPEEDUP)
    conn.close()
    return reached


def _climb_behind_a_second_do_item(profile) -> float:
    """Seconds from NAV_TAKEOFF's arrival to the waypoint 4 m straight above it, when the
    climb speed of 0.5 m/s is the second of the two DO items before that waypoint."""
    from showc.compiled.mission import Mission, deg_to_int

    home = (47.3977, 8.5456, 488.0)
    lat, lon = deg_to_int(home[0]), deg_to_int(home[1])
    rel = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT
    speed = mavlink.MAV_CMD_DO_CHANGE_SPEED
    mission = Mission(
        (
            MissionItem(mavlink.MAV_CMD_NAV_WAYPOINT, 0, x=lat, y=lon, z=home[2], current=1),
            MissionItem(speed, 2, 2, 2.5, -1),  # climb 2.5 m/s for the takeoff
            MissionItem(mavlink.MAV_CMD_NAV_TAKEOFF, rel, x=lat, y=lon, z=5.0),
            MissionItem(speed, 2, 1, 5.0, -1),  # ground speed first
            MissionItem(speed, 2, 2, 0.5, -1),  # then the climb speed the next leg needs
            MissionItem(mavlink.MAV_CMD_NAV_WAYPOINT, rel, x=lat, y=lon, z=9.0),
            MissionItem(mavlink.MAV_CMD_NAV_LAND, rel, x=lat, y=lon),
        )
    )
    with FakeFleet(1, 0, homes=[home], speedup=AUTO_SPEEDUP, autopilot=profile) as fleet:
        (conn,) = upload_and_arm(fleet, [mission])
        reached = _reached_in_auto(conn, 5, 30.0)
    assert 2 in reached and 5 in reached, reached
    return reached[5] - reached[2]


def test_a_climb_speed_after_the_first_do_item_reaches_only_the_next_leg() -> None:
    # ArduCopter (measured, sitl_tests/README.md "DO_CHANGE_SPEED order"): the leg flies at
    # the climb speed in force before it, 2.5 m/s (with the S-curve's ramps, 5-6 s here); a
    # vehicle that runs every DO item first flies it at 0.5 m/s (8 s and more)
    late = _climb_behind_a_second_do_item(replace(GENERIC, late_vertical_speeds=True))
    at_once = _climb_behind_a_second_do_item(GENERIC)
    print(f"climb behind a second DO item: {late:.2f} s late-vertical, {at_once:.2f} s at once")
    assert late < 6.5, late
    assert at_once > 8.0, at_once


def _through_a_chain_of_short_legs(profile):
    """Seconds from the first to the seventh of eight waypoints 1 m apart (east), flown
    through at a ground speed set to 2 m/s (WPNAV_JERK 20, as OUT/ardupilot.parm sets it),
    and the vehicle's Kinematics of those legs."""
    from showc.compiled.mission import Mission, deg_to_int

    home = (47.3977, 8.5456, 488.0)
    lat = deg_to_int(home[0])
    lon0 = deg_to_int(home[1])
    per_metre = 1e7 / (111_320.0 * np.cos(np.radians(home[0])))  # 1e-7 degree of longitude
    rel = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT
    items = [
        MissionItem(mavlink.MAV_CMD_NAV_WAYPOINT, 0, x=lat, y=lon0, z=home[2], current=1),
        MissionItem(mavlink.MAV_CMD_NAV_TAKEOFF, rel, x=lat, y=lon0, z=5.0),
        MissionItem(mavlink.MAV_CMD_DO_CHANGE_SPEED, 2, 1, 2.0, -1),
    ]
    for k in range(1, 9):
        east = lon0 + round(k * per_metre)
        items.append(MissionItem(mavlink.MAV_CMD_NAV_WAYPOINT, rel, x=lat, y=east, z=5.0))
    items.append(MissionItem(mavlink.MAV_CMD_NAV_LAND, rel, x=lat, y=lon0 + round(8 * per_metre)))
    with FakeFleet(1, 0, homes=[home], speedup=AUTO_SPEEDUP, autopilot=profile) as fleet:
        fleet.vehicles[0].params["WPNAV_JERK"] = 20.0
        kinematics = fleet.vehicles[0].auto.leg_kinematics(np.array([0.0, 1.0, 0.0]))
        (conn,) = upload_and_arm(fleet, [Mission(tuple(items))])
        reached = _reached_in_auto(conn, 10, 40.0)
    assert 3 in reached and 9 in reached, reached
    return reached[9] - reached[3], kinematics


def test_the_ardupilot_profile_flies_short_legs_from_rest_to_rest() -> None:
    from showc.legs import rest_to_rest_peak_mps

    # ArduCopter plans each leg from rest to rest (measured on SITL, see showc/legs.py): a
    # 1 m leg is flown at its top speed, not at the 2 m/s the mission sets
    from_rest, kinematics = _through_a_chain_of_short_legs(replace(GENERIC, legs_from_rest=True))
    carried, _ = _through_a_chain_of_short_legs(GENERIC)
    assert kinematics.legs_from_rest
    peak = rest_to_rest_peak_mps(1.0, kinematics)
    assert peak < 1.8
    # six legs between the two waypoints; one fleet tick is 0.08 s here
    assert from_rest == pytest.approx(6.0 / peak, abs=0.2)
    assert carried == pytest.approx(6.0 / 2.0, abs=0.2)
