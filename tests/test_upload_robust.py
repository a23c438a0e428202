"""The uploader against peers that misbehave as real ones do: ArduPilot's answers (as measured
on SITL), boot races, cancels, duplicated links, dropped TCP, hostile read-backs and forged
heartbeats. Peers: the fake fleet and tests/scripted_vehicle.py."""

from __future__ import annotations

import socket
import threading
import time
from dataclasses import replace
from pathlib import Path

import pytest
from scripted_vehicle import Script, ScriptedVehicle
from test_missions_fixtures import PAPER, compile_with_missions, endpoints_for
from typer.testing import CliRunner

from showc.cli import app
from showc.compiled.mission import (
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MAV_FRAME_MISSION,
    Mission,
    MissionItem,
    read_waypoints,
)
from showc.compiled.params import Parameter
from showc.mavlink import mavlink
from showc.mavlink.fake import FakeFleet, Faults
from showc.mavlink.link import open_link
from showc.mavlink.protocol import (
    ARDUPILOT,
    GENERIC,
    item_differences,
    item_message,
    mission_differences,
)
from showc.mavlink.upload import Endpoint, upload_fleet, upload_one
from showc.names import drone_name

pytestmark = pytest.mark.timeout(120)


@pytest.fixture(scope="module")
def compiled(tmp_path_factory) -> Path:
    return compile_with_missions(PAPER, tmp_path_factory.mktemp("paper") / "out")


def missions_of(compiled: Path, count: int) -> list[Mission]:
    return [
        read_waypoints(compiled / "drones" / f"{drone_name(i)}.waypoints") for i in range(count)
    ]


def endpoint(vehicle: ScriptedVehicle, index: int = 0) -> Endpoint:
    return Endpoint(index, drone_name(index), vehicle.connection, vehicle.system_id)


# --- how the read-back is compared -----------------------------------------------------------

WAYPOINT = MissionItem(MAV_CMD_NAV_WAYPOINT, MAV_FRAME_GLOBAL_RELATIVE_ALT, x=1, y=2, z=35.4374847)
SPEED = MissionItem(MAV_CMD_DO_CHANGE_SPEED, MAV_FRAME_MISSION, 1.0, 1.0813, -1.0)
LAND = MissionItem(MAV_CMD_NAV_LAND, MAV_FRAME_GLOBAL_RELATIVE_ALT, x=1, y=2)


@pytest.mark.parametrize(
    ("sent", "back"),
    [  # each pair measured on ArduCopter 4.7 SITL (see VehicleStorage's docstring)
        (WAYPOINT, replace(WAYPOINT, z=35.43)),
        (replace(WAYPOINT, z=-1.007), replace(WAYPOINT, z=-1.0)),
        (replace(WAYPOINT, param4=float("nan")), WAYPOINT),
        (SPEED, replace(SPEED, frame=0)),
        (LAND, replace(LAND, param4=1.0)),
        (replace(LAND, param4=float("nan")), replace(LAND, param4=1.0)),
        (replace(WAYPOINT, frame=6), WAYPOINT),
        (
            MissionItem(MAV_CMD_NAV_TAKEOFF, 3, param4=float("nan"), z=10.0),
            MissionItem(MAV_CMD_NAV_TAKEOFF, 3, z=10.0),
        ),
    ],
)
def test_ardupilot_rewrites_are_accepted_only_on_ardupilot(
    sent: MissionItem, back: MissionItem
) -> None:
    assert item_differences(sent, back, ARDUPILOT) == []
    assert item_differences(sent, back, GENERIC) != []


@pytest.mark.parametrize(
    ("sent", "back", "field"),
    [
        (WAYPOINT, replace(WAYPOINT, z=35.42), "z"),  # more than a centimetre
        (replace(WAYPOINT, param1=2.5), replace(WAYPOINT, param1=2.0), "param1"),  # hold cut
        (replace(WAYPOINT, param2=0.5), WAYPOINT, "param2"),  # acceptance radius not stored
        (replace(LAND, param4=45.0), replace(LAND, param4=1.0), "param4"),
        (WAYPOINT, replace(WAYPOINT, frame=0), "frame"),  # a position's frame matters
        (WAYPOINT, replace(WAYPOINT, x=2), "x"),
        (SPEED, replace(SPEED, param2=1.0), "param2"),
        (WAYPOINT, replace(WAYPOINT, z=float("nan")), "z"),
    ],
)
def test_anything_else_that_differs_fails_on_ardupilot(
    sent: MissionItem, back: MissionItem, field: str
) -> None:
    assert [d.split()[0] for d in item_differences(sent, back, ARDUPILOT)] == [field]


def test_generic_vehicles_compare_item_zero_ardupilot_ones_keep_their_home() -> None:
    home = MissionItem(MAV_CMD_NAV_WAYPOINT, 0, x=473976988, y=85455304, z=488.0)
    sent = Mission((home, SPEED, WAYPOINT))
    back = Mission((replace(home, y=85455303, z=488.1), SPEED, WAYPOINT))
    assert mission_differences(sent, back, ARDUPILOT) == []
    assert mission_differences(sent, back, GENERIC) == [
        "item 0: y 85455304 != 85455303, z 488.0 != 488.1000061035156"
    ]


# --- transactions ----------------------------------------------------------------------------


def test_invalid_sequence_acks_are_not_final(compiled: Path) -> None:
    """ArduPilot answers a repeated item with MISSION_ACK(INVALID_SEQUENCE) and goes on."""
    mission = missions_of(compiled, 1)[0]
    # a slow vehicle that asks for each item twice: the second request comes after our gap
    # for duplicates, so the item is sent again and the vehicle answers INVALID_SEQUENCE
    script = Script(request_delay_s=0.2, repeat_requests_after_s=0.15)
    with ScriptedVehicle(script) as vehicle:
        result = upload_one(endpoint(vehicle), mission)
        assert vehicle.mission == list(mission.items)
        assert vehicle.invalid_sequence_acks > 0
    assert result.ok, result.message
    assert result.vehicle == "ArduPilot 4.7.0"


def test_no_space_while_booting_is_retried_until_ready(compiled: Path) -> None:
    mission = missions_of(compiled, 1)[0]
    with ScriptedVehicle(Script(no_space_counts=3)) as vehicle:
        result = upload_one(endpoint(vehicle), mission)
        assert vehicle.counts_seen == 4
    assert result.ok, result.message


def test_no_space_that_never_ends_says_so(compiled: Path) -> None:
    mission = missions_of(compiled, 1)[0]
    with ScriptedVehicle(Script(no_space_counts=10**6)) as vehicle:
        result = upload_one(endpoint(vehicle), mission, boot_timeout_s=1.5)
    assert not result.ok
    n = len(mission.items)
    assert f"NO_SPACE to MISSION_COUNT ({n} items) for 2 s" in result.message
    assert f"still booting, or cannot hold {n} items" in result.message


def test_a_cancelled_upload_is_retried_whole_a_bounded_number_of_times(compiled: Path) -> None:
    mission = missions_of(compiled, 1)[0]
    with ScriptedVehicle(Script(cancel_after_items=3, cancels=2)) as vehicle:
        once = upload_one(endpoint(vehicle), mission)
        assert vehicle.mission == list(mission.items)
    assert once.ok and once.attempts == 4, (once.message, once.attempts)  # 3 uploads + read-back
    with ScriptedVehicle(Script(cancel_after_items=3, cancels=99)) as vehicle:
        never = upload_one(endpoint(vehicle), mission)
    n = len(mission.items)
    assert not never.ok and f"cancelled the upload after 3 of {n} items (3 upload attempts)" in (
        never.message
    )


def test_a_lost_accepted_is_settled_by_the_read_back(compiled: Path) -> None:
    """ArduPilot answers the repeated last item with ERROR once it stored the mission."""
    mission = missions_of(compiled, 1)[0]
    with ScriptedVehicle(Script(lose_accepted=1)) as vehicle:
        result = upload_one(endpoint(vehicle), mission)
        assert vehicle.mission == list(mission.items)
    assert result.ok, result.message


def test_an_error_for_a_final_item_the_link_duplicated_is_settled_by_the_read_back(
    compiled: Path,
) -> None:
    """The link, not the uploader, repeated the last item: ACCEPTED lost, then ERROR."""
    mission = missions_of(compiled, 1)[0]
    with ScriptedVehicle(Script(lose_accepted=1, duplicate_last_item=True)) as vehicle:
        result = upload_one(endpoint(vehicle), mission)
        assert vehicle.mission == list(mission.items)
    assert result.ok, result.message


def test_a_late_mission_count_during_the_read_back_means_upload_again(compiled: Path) -> None:
    mission = missions_of(compiled, 1)[0]
    with ScriptedVehicle(Script(recount_on_read_back=1)) as vehicle:
        result = upload_one(endpoint(vehicle), mission)
        assert vehicle.counts_seen == 2 and vehicle.mission == list(mission.items)
    assert result.ok, result.message
    with ScriptedVehicle(Script(recount_on_read_back=99)) as vehicle:
        never = upload_one(endpoint(vehicle), mission)
    assert not never.ok
    assert "answered DENIED to MISSION_REQUEST_LIST (it is receiving a mission) (3 uploads)" in (
        never.message
    )


def test_a_vehicle_that_closes_tcp_mid_upload_is_a_per_drone_failure(compiled: Path) -> None:
    mission = missions_of(compiled, 1)[0]
    with ScriptedVehicle(Script(close_after_items=3), tcp=True) as vehicle:
        result = upload_one(endpoint(vehicle), mission)
    assert not result.ok
    assert "link lost: the vehicle closed the TCP connection" in result.message


def test_cli_reports_a_dropped_vehicle_in_the_table_with_exit_7(
    compiled: Path, tmp_path: Path
) -> None:
    with (
        FakeFleet(15, 0, boot_scale=0.0) as fleet,
        ScriptedVehicle(Script(close_after_items=3), system_id=16, tcp=True) as dropper,
    ):
        links = [f"udpout:127.0.0.1:{p}" for p in fleet.ports] + [dropper.connection]
        lines = ["showc_fleet: 1", "drones:"] + [
            f"  - {{connection: '{link}', system_id: {i + 1}}}" for i, link in enumerate(links)
        ]
        fleet_file = tmp_path / "fleet.yaml"
        fleet_file.write_text("\n".join(lines) + "\n")
        result = CliRunner().invoke(app, ["upload", str(compiled), "--fleet", str(fleet_file)])
    assert result.exit_code == 7, result.output
    assert "1 of 16 drones failed: drone_016: link lost" in result.output
    assert "upload to 16 drones" in result.output and "drone_015" in result.output  # the table
    assert result.exception is None or isinstance(result.exception, SystemExit)


@pytest.mark.parametrize(
    "bad",
    [float("nan"), float("inf"), -float("inf")],
)
def test_non_finite_read_back_is_a_per_drone_failure(compiled: Path, bad: float) -> None:
    mission = missions_of(compiled, 1)[0]

    def hostile(seq: int, item: MissionItem):
        if seq != 2:
            return item_message(item, seq, 255, 190)
        return mavlink.MAVLink_mission_item_message(
            255, 190, seq, item.frame, item.command, 0, 1, 0, 0, 0, 0, bad, bad, item.z, 0
        )

    with ScriptedVehicle(Script(read_back=hostile)) as vehicle:
        result = upload_one(endpoint(vehicle), mission)
    assert not result.ok
    assert "read-back: the vehicle sent an impossible item: item 2 has latitude" in result.message


def test_non_finite_altitude_in_read_back_is_a_difference(compiled: Path) -> None:
    mission = missions_of(compiled, 1)[0]

    def hostile(seq: int, item: MissionItem):
        return item_message(replace(item, z=float("nan")) if seq == 4 else item, seq, 255, 190)

    with ScriptedVehicle(Script(read_back=hostile)) as vehicle:
        result = upload_one(endpoint(vehicle), mission)
    assert not result.ok and "item 4: z" in result.message and "!= nan" in result.message


@pytest.mark.parametrize("profile", ["ardupilot", "generic"])
def test_duplicating_links_cause_no_resend_storm(compiled: Path, profile: str) -> None:
    """64 drones at 50 % duplication each way: every mission verifies, <= 3 resends per item."""
    missions = missions_of(compiled, 16) * 4
    faults = Faults(duplicate=0.5, seed=5)
    with FakeFleet(64, 0, faults=faults, autopilot=profile, boot_scale=0.0) as fleet:
        results = upload_fleet(endpoints_for(fleet), missions)
        stored = [v.mission_items() for v in fleet.vehicles]
    assert all(r.ok for r in results), [r.message for r in results if not r.ok][:5]
    storage = ARDUPILOT if profile == "ardupilot" else GENERIC
    assert all(
        mission_differences(m, Mission(s), storage) == []
        for s, m in zip(stored, missions, strict=True)
    )
    items = sum(r.items for r in results)
    assert sum(r.resent for r in results) / items <= 3.0
    assert sum(r.duplicates for r in results) > 0  # duplicates were seen, and ignored


# --- parameters -------------------------------------------------------------------------------


def test_parameters_are_set_and_confirmed_on_ardupilot_vehicles(compiled: Path) -> None:
    missions = missions_of(compiled, 4)
    parameters = (Parameter("WPNAV_SPEED", 500.0, 3), Parameter("WPNAV_SPEED_UP", 250.0, 4))
    with FakeFleet(4, 0, faults=Faults(loss=0.2, seed=3), boot_scale=0.0) as fleet:
        results = upload_fleet(endpoints_for(fleet), missions, parameters=parameters)
        held = [(v.params["WPNAV_SPEED"], v.params["WPNAV_SPEED_UP"]) for v in fleet.vehicles]
    assert all(r.ok and r.parameters == 2 for r in results), [r.message for r in results]
    assert held == [(500.0, 250.0)] * 4
    assert all("2 parameters set" in r.message for r in results)


def test_an_unknown_parameter_fails_that_drone(compiled: Path) -> None:
    mission = missions_of(compiled, 1)
    with FakeFleet(1, 0, boot_scale=0.0) as fleet:
        result = upload_fleet(
            endpoints_for(fleet), mission, parameters=(Parameter("NO_SUCH_PARAM", 1.0, 7),)
        )[0]
    assert not result.ok
    assert "parameter NO_SUCH_PARAM (line 7): no PARAM_VALUE" in result.message


def test_generic_vehicles_skip_the_parameters_with_a_note(compiled: Path) -> None:
    missions = missions_of(compiled, 2)
    with FakeFleet(2, 0, autopilot="generic", boot_scale=0.0) as fleet:
        before = [v.params["WPNAV_SPEED"] for v in fleet.vehicles]
        results = upload_fleet(
            endpoints_for(fleet), missions, parameters=(Parameter("WPNAV_SPEED", 123.0, 1),)
        )
        after = [v.params["WPNAV_SPEED"] for v in fleet.vehicles]
    assert all(r.ok for r in results), [r.message for r in results]
    assert after == before != [123.0, 123.0]
    assert all("parameters not set (generic 4.7.0 is not ArduPilot)" in r.message for r in results)


def test_cli_sets_the_parameter_file_of_the_show(compiled: Path, tmp_path: Path) -> None:
    import shutil

    out = tmp_path / "out"
    shutil.copytree(compiled, out)
    (out / "ardupilot.parm").write_text("# the arrival model's limits\nWPNAV_SPEED 400\n")
    with FakeFleet(16, 0, boot_scale=0.0) as fleet:
        lines = ["showc_fleet: 1", "drones:"] + [
            f"  - {{connection: 'udpout:127.0.0.1:{p}', system_id: {i + 1}}}"
            for i, p in enumerate(fleet.ports)
        ]
        (tmp_path / "fleet.yaml").write_text("\n".join(lines) + "\n")
        result = CliRunner().invoke(
            app, ["upload", str(out), "--fleet", str(tmp_path / "fleet.yaml")]
        )
        speeds = {v.params["WPNAV_SPEED"] for v in fleet.vehicles}
    assert result.exit_code == 0, result.output
    assert "1 parameters set and confirmed on 16 ArduPilot vehicles" in result.output
    assert speeds == {400.0}


# --- who may talk to us -------------------------------------------------------------------------


class _Forger:
    """Learns where the uploader sends (by being the silent target) and answers from another
    socket with HEARTBEATs of system 1."""

    def __init__(self) -> None:
        self.target = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.target.bind(("127.0.0.1", 0))
        self.target.settimeout(0.05)
        self.forger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.forger.bind(("127.0.0.1", 0))
        self.mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.sent = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    @property
    def port(self) -> int:
        return int(self.target.getsockname()[1])

    def _run(self) -> None:
        victim = None
        while not self._stop.is_set():
            try:
                _, victim = self.target.recvfrom(65535)
            except TimeoutError:
                pass
            if victim is not None:
                heartbeat = self.mav.heartbeat_encode(
                    mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 3
                )
                self.forger.sendto(heartbeat.pack(self.mav), victim)
                self.sent += 1

    def __enter__(self) -> _Forger:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self.target.close()
        self.forger.close()


def test_forged_heartbeats_from_another_socket_do_not_make_a_vehicle_present(
    compiled: Path,
) -> None:
    mission = missions_of(compiled, 1)[0]
    with _Forger() as forger:
        result = upload_one(
            Endpoint(0, "drone_001", f"udpout:127.0.0.1:{forger.port}", 1),
            mission,
            heartbeat_timeout_s=1.5,
        )
        assert forger.sent > 0
    assert not result.ok and "no valid HEARTBEAT from system 1" in result.message


def test_udpout_links_bind_to_the_targets_interface() -> None:
    conn = open_link("udpout:127.0.0.1:9", system_id=1)
    try:
        conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        assert conn.port.getsockname()[0] == "127.0.0.1"
    finally:
        conn.close()


def test_udpin_locks_onto_the_first_vehicle_and_ignores_others(compiled: Path) -> None:
    listen = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    listen.bind(("127.0.0.1", 0))
    port = int(listen.getsockname()[1])
    listen.close()
    conn = open_link(f"udpin:127.0.0.1:{port}", system_id=1)
    forger = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        with ScriptedVehicle(Script(), talk_to=("127.0.0.1", port)) as vehicle:
            seen: set[int] = set()
            deadline = time.monotonic() + 3
            while time.monotonic() < deadline and len(seen) < 1:
                msg = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2)
                if msg is not None:
                    seen.add(msg.type)
            assert conn.peer == ("127.0.0.1", vehicle.port)
            forged = forger.heartbeat_encode(13, mavlink.MAV_AUTOPILOT_GENERIC, 0, 0, 3)
            for _ in range(20):
                other.sendto(forged.pack(forger), ("127.0.0.1", port))
            deadline = time.monotonic() + 1.5
            while time.monotonic() < deadline:
                msg = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2)
                if msg is not None:
                    seen.add(msg.type)
        assert seen == {mavlink.MAV_TYPE_QUADROTOR}  # nothing of the forger's type 13 came in
        assert conn.dropped >= 20
    finally:
        other.close()
        conn.close()


def test_udpin_with_signing_locks_onto_a_correctly_signed_peer_only() -> None:
    """Signatures are checked before the peer is chosen: an unsigned sender that speaks first
    is not locked onto."""
    key = bytes(range(32))
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = int(probe.getsockname()[1])
    probe.close()
    conn = open_link(f"udpin:127.0.0.1:{port}", system_id=1, signing_key=key)
    unsigned = open_link(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
    signed = open_link(
        f"udpout:127.0.0.1:{port}", source_system=1, source_component=1, signing_key=key
    )
    try:
        for sender in (unsigned, signed):
            for _ in range(3):
                sender.mav.heartbeat_send(13, mavlink.MAV_AUTOPILOT_GENERIC, 0, 0, 3)
            deadline = time.monotonic() + 0.5
            while time.monotonic() < deadline:
                conn.recv_match(blocking=True, timeout=0.05)
            if sender is unsigned:
                assert conn.peer is None  # three unsigned heartbeats: BAD_DATA, no peer
        assert conn.peer == signed.port.getsockname()
    finally:
        for link in (conn, unsigned, signed):
            link.close()


def test_a_vehicle_without_home_yet_is_noted(compiled: Path) -> None:
    """ArduCopter reads home back as 0, 0, 0 until it has a position (SITL, first seconds)."""
    mission = missions_of(compiled, 1)[0]

    def no_home(seq: int, item: MissionItem):
        return item_message(replace(item, x=0, y=0, z=0.0) if seq == 0 else item, seq, 255, 190)

    with ScriptedVehicle(Script(read_back=no_home)) as vehicle:
        result = upload_one(endpoint(vehicle), mission)
    assert result.ok, result.message
    assert "it has no home yet" in result.message
