"""Interoperation with MAVLink implementations no one here wrote: MAVSDK and MAVProxy.

A test skips only when its peer is not installed (no `mavsdk` package, no mavproxy.py); an
installed peer that cannot start, finds nothing or misbehaves is a failure.
"""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import pytest
from test_missions_fixtures import PAPER, compile_with_missions

from showc.compiled.mission import Mission, MissionItem, read_waypoints
from showc.mavlink.fake import FakeFleet
from showc.mavlink.protocol import item_differences
from showc.mavlink.upload import Endpoint, upload_one

pytestmark = pytest.mark.timeout(60)

MAVPROXY = Path(sys.executable).parent / "mavproxy.py"


@pytest.fixture(scope="module")
def compiled(tmp_path_factory) -> Path:
    return compile_with_missions(PAPER, tmp_path_factory.mktemp("paper") / "out")


def mavsdk_modules():
    try:
        import mavsdk  # noqa: F401
    except ModuleNotFoundError as exc:
        pytest.skip(f"MAVSDK is not installed: {exc}")
    try:
        from mavsdk import ComponentType, Configuration, Mavsdk
        from mavsdk.plugins.mission_raw import MissionItem as RawItem
        from mavsdk.plugins.mission_raw import MissionRaw
        from mavsdk.plugins.mission_raw_server import MissionRawServer
    except Exception as exc:  # installed, but its native library does not load
        pytest.fail(f"MAVSDK is installed but cannot be loaded: {exc}")
    return ComponentType, Configuration, Mavsdk, MissionRaw, RawItem, MissionRawServer


def mavsdk_ground_station(port: int):
    ComponentType, Configuration, Mavsdk, MissionRaw, _, _ = mavsdk_modules()
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    sdk.add_any_connection(f"udpout://127.0.0.1:{port}")
    system = sdk.first_autopilot(5.0)
    if system is None:
        sdk.destroy()
        pytest.fail("MAVSDK found no autopilot on the fake vehicle within 5 s")
    return sdk, MissionRaw(system)


def from_raw(raw) -> MissionItem:
    return MissionItem(
        raw.command,
        raw.frame,
        raw.param1,
        raw.param2,
        raw.param3,
        raw.param4,
        raw.x,
        raw.y,
        raw.z,
        raw.current,
        raw.autocontinue,
    )


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_mavsdk_mission_raw_uploads_to_and_downloads_from_our_vehicle(compiled: Path) -> None:
    *_, RawItem, _ = mavsdk_modules()
    mission = read_waypoints(compiled / "drones" / "drone_003.waypoints")
    # generic: compares exact storage (the ArduPilot profile rewrites what it stores)
    with FakeFleet(1, 0, autopilot="generic", boot_scale=0.0) as fleet:
        sdk, mission_raw = mavsdk_ground_station(fleet.ports[0])
        try:
            raw = [
                RawItem(
                    seq=k,
                    frame=it.frame,
                    command=it.command,
                    current=it.current,
                    autocontinue=it.autocontinue,
                    param1=it.param1,
                    param2=it.param2,
                    param3=it.param3,
                    param4=it.param4,
                    x=it.x,
                    y=it.y,
                    z=it.z,
                    mission_type=0,
                )
                for k, it in enumerate(mission.items)
            ]
            mission_raw.upload_mission(raw)
            assert fleet.vehicles[0].mission_items() == mission.items
            back = mission_raw.download_mission()
        finally:
            sdk.destroy()
    assert len(back) == len(mission.items)
    for got, want in zip(back, mission.items, strict=True):
        assert item_differences(want, from_raw(got)) == []


def test_our_uploader_against_mavsdk_mission_raw_server(compiled: Path) -> None:
    _, Configuration, Mavsdk, _, _, MissionRawServer = mavsdk_modules()
    mission = read_waypoints(compiled / "drones" / "drone_007.waypoints")
    port = free_udp_port()
    sdk = Mavsdk(
        Configuration.create_manual(1, 1, True)
    )  # a vehicle: system 1, autopilot component
    try:
        sdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        component = sdk.server_component(0)
        if component is None:
            pytest.fail("MAVSDK gave no server component")
        server = MissionRawServer(component)
        received: list = []
        server.subscribe_incoming_mission(lambda result, plan, _ud: received.append((result, plan)))
        result = upload_one(Endpoint(0, "drone_007", f"udpout:127.0.0.1:{port}", 1), mission)
        deadline = time.monotonic() + 2
        while not received and time.monotonic() < deadline:
            time.sleep(0.02)
    finally:
        sdk.destroy()
    assert result.ok, result.message  # uploaded and read back identical from MAVSDK's vehicle side
    assert not result.vehicle.startswith("ArduPilot")  # so item 0 was compared too
    assert received and len(received[0][1].mission_items) == len(mission.items)
    for got, want in zip(received[0][1].mission_items, mission.items, strict=True):
        assert item_differences(want, from_raw(got)) == []


def test_mavproxy_loads_our_waypoints_into_our_vehicle(compiled: Path, tmp_path: Path) -> None:
    if not MAVPROXY.exists():
        pytest.skip(f"MAVProxy is not installed ({MAVPROXY} missing)")
    path = compiled / "drones" / "drone_010.waypoints"
    mission = read_waypoints(path)
    # generic: compares exact storage (the ArduPilot profile rewrites what it stores)
    with FakeFleet(10, 0, autopilot="generic", boot_scale=0.0) as fleet:
        proc = subprocess.Popen(
            [
                sys.executable,
                str(MAVPROXY),
                f"--master=udpout:127.0.0.1:{fleet.ports[9]}",
                "--target-system=10",
                "--non-interactive",
                f"--cmd=wp load {path}",
                f"--state-basedir={tmp_path}",
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            stdin=subprocess.DEVNULL,
            cwd=tmp_path,
        )
        lines: list[str] = []
        try:
            deadline = time.monotonic() + 30
            assert proc.stdout is not None
            while time.monotonic() < deadline:
                line = proc.stdout.readline()
                if not line:
                    break
                lines.append(line.strip())
                if "MISSION_ACK" in line:
                    break
        finally:
            proc.terminate()
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=5)
        stored = fleet.vehicles[9].mission_items()
    ack = [line for line in lines if "MISSION_ACK" in line]
    if not ack and not any("Loaded" in line for line in lines):
        pytest.fail("MAVProxy did not load the mission: " + " | ".join(lines[-5:]))
    assert ack and "ACCEPTED" in ack[0], lines[-10:]
    assert len(stored) == len(mission.items)
    for got, want in zip(stored, mission.items, strict=True):
        # MAVProxy reads degrees as floats and truncates degrees * 1e7: one unit (1 cm) off
        assert abs(got.x - want.x) <= 1 and abs(got.y - want.y) <= 1
        assert item_differences(want, replace(got, x=want.x, y=want.y)) == []


def test_mavsdk_qgc_importer_reads_our_plan_as_our_waypoints(compiled: Path) -> None:
    with FakeFleet(1, 0, boot_scale=0.0) as fleet:  # an ArduPilot vehicle: MAVSDK adds home
        sdk, mission_raw = mavsdk_ground_station(fleet.ports[0])
        try:
            for drone in ("drone_001", "drone_016"):
                plan = compiled / "drones" / f"{drone}.plan"
                assert json.loads(plan.read_text())["fileType"] == "Plan"
                imported = mission_raw.import_qgroundcontrol_mission(str(plan)).mission_items
                mission = read_waypoints(compiled / "drones" / f"{drone}.waypoints")
                assert len(imported) == len(mission.items)
                # For ArduPilot plans MAVSDK puts plannedHomePosition at seq 0 in MAV_FRAME_GLOBAL_INT
                # and marks item 1 current; everything else must be the same item.
                home = from_raw(imported[0])
                assert home.frame in (0, 5) and (home.x, home.y, home.z) == (
                    mission.home.x,
                    mission.home.y,
                    mission.home.z,
                )
                for got, want in zip(imported[1:], mission.items[1:], strict=True):
                    assert item_differences(want, from_raw(got)) == []
        finally:
            sdk.destroy()
    assert isinstance(mission, Mission)
