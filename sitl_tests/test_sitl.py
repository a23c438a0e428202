"""Against ArduCopter SITL: upload the missions, fly them in AUTO, then fly by `showc fly` in GUIDED.

Skipped unless ARDUPILOT_SITL names an ArduCopter SITL binary (and ARDUPILOT_DEFAULTS its
copter.parm). The simulators bind every interface, so the test also requires a network
namespace with only loopback; see sitl_tests/README.md for the exact command.
"""

from __future__ import annotations

import os
import socket
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from showc import geo
from showc.compile import compile_show
from showc.compiled.mission import MAV_CMD_NAV_WAYPOINT, read_waypoints
from showc.compiled.show import CompiledShow, read_compiled
from showc.emit.missions import build_mission
from showc.mavlink import mavlink, mavutil
from showc.mavlink.fly import FlyOptions, fly_show
from showc.mavlink.protocol import COPTER_MODES
from showc.mavlink.upload import Endpoint, upload_fleet
from showc.names import drone_name
from showc.script_file import load_show

SCRIPT = Path(__file__).with_name("four_drones.yaml")
SITL = os.environ.get("ARDUPILOT_SITL")
DEFAULTS = os.environ.get("ARDUPILOT_DEFAULTS")
BASE_TCP_PORT = 5760  # instance K's serial0 listens on TCP 5760 + 10 K by default
ARRIVAL_TOLERANCE_S = 3.0  # ArduCopter's jerk-limited speed controller is not our point mass
ARRIVAL_POSITION_TOLERANCE_M = 1.5
GUIDED_TOLERANCE_M = 1.5

pytestmark = [
    pytest.mark.timeout(900),
    pytest.mark.skipif(
        not SITL,
        reason="set ARDUPILOT_SITL to an ArduCopter SITL binary (see sitl_tests/README.md)",
    ),
]


def only_loopback() -> bool:
    return {name for _index, name in socket.if_nameindex()} == {"lo"}


@pytest.fixture(scope="module")
def compiled(tmp_path_factory) -> CompiledShow:
    out = tmp_path_factory.mktemp("sitl") / "out"
    compile_show(SCRIPT, out)  # writes the missions and setpoints too
    return read_compiled(out)


@pytest.fixture(scope="module")
def simulators(compiled: CompiledShow, tmp_path_factory):
    if not Path(str(SITL)).exists():
        pytest.skip(f"ARDUPILOT_SITL={SITL} does not exist")
    if not DEFAULTS or not Path(DEFAULTS).exists():
        pytest.skip("set ARDUPILOT_DEFAULTS to ArduCopter's copter.parm")
    if not only_loopback():
        pytest.skip(
            "SITL binds every interface: run inside a network namespace with only loopback "
            "(unshare -rn, see sitl_tests/README.md)"
        )
    n = compiled.n_drones
    homes = geo.show_to_geodetic(compiled.homes_m, compiled.origin, compiled.heading_deg)
    procs = []
    for k in range(n):
        folder = tmp_path_factory.mktemp(f"instance{k}")
        extra = folder / "showc.parm"
        # distinct system ids; a tight waypoint radius so arrivals are measured where they are planned
        extra.write_text(
            f"SYSID_THISMAV {k + 1}\nWPNAV_RADIUS 50\nWPNAV_ACCEL 200\nLAND_SPEED 100\n"
        )
        lat, lon, alt = homes[k]
        command = [
            str(SITL),
            "--model",
            "+",
            "--speedup",
            "1",
            "-I",
            str(k),
            "--defaults",
            f"{DEFAULTS},{extra}",
            "--home",
            f"{lat:.8f},{lon:.8f},{alt:.2f},0",
        ]
        log = (folder / "sitl.log").open("w")
        procs.append(subprocess.Popen(command, cwd=folder, stdout=log, stderr=subprocess.STDOUT))
    endpoints = [
        Endpoint(k, drone_name(k), f"tcp:127.0.0.1:{BASE_TCP_PORT + 10 * k}", k + 1)
        for k in range(n)
    ]
    try:
        _wait_ready(endpoints)
        yield endpoints
    finally:
        for proc in procs:
            proc.terminate()
        for proc in procs:
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()


def _connect(endpoint: Endpoint, timeout_s: float = 60.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            conn = mavutil.mavlink_connection(
                endpoint.connection, source_system=255, source_component=190
            )
        except OSError:
            time.sleep(1.0)
            continue
        beat = conn.wait_heartbeat(timeout=5)
        if beat is not None and beat.get_srcSystem() == endpoint.system_id:
            return conn
        conn.close()
    pytest.fail(
        f"{endpoint.name}: no HEARTBEAT from system {endpoint.system_id} on {endpoint.connection}"
    )


def _wait_ready(endpoints: list[Endpoint]) -> None:
    for endpoint in endpoints:
        _connect(endpoint, 120.0).close()


def _command(conn, system: int, command: int, *params: float, timeout_s: float = 3.0) -> int:
    p = [*params, 0, 0, 0, 0, 0, 0, 0][:7]
    conn.mav.command_long_send(system, 1, command, 0, *p)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.2)
        if ack is not None and ack.command == command:
            return int(ack.result)
    return -1


def _arm_when_ready(conn, system: int, timeout_s: float = 90.0) -> None:
    """ArduCopter needs 10-25 s after boot (EKF, GPS) before it arms in GUIDED."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        _command(
            conn,
            system,
            mavlink.MAV_CMD_DO_SET_MODE,
            mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            COPTER_MODES["GUIDED"],
        )
        if _command(conn, system, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0:
            return
        time.sleep(2.0)
    pytest.fail(f"system {system} would not arm within {timeout_s:.0f} s")


def _planned_arrivals(compiled: CompiledShow, drone: int) -> dict[int, float]:
    """seq -> planned arrival time (s) of each NAV_WAYPOINT along the show."""
    script = load_show(compiled.folder / "show.yaml")
    mission = build_mission(script, compiled.trajectory, drone)
    return {
        seq: t
        for seq, t in mission.arrivals
        if mission.mission.items[seq].command == MAV_CMD_NAV_WAYPOINT
    }


def test_upload_to_sitl_reads_back(compiled: CompiledShow, simulators) -> None:
    n = compiled.n_drones
    missions = [
        read_waypoints(compiled.folder / "drones" / f"{drone_name(i)}.waypoints") for i in range(n)
    ]
    results = upload_fleet(simulators, missions)  # ArduPilot: legacy MISSION_REQUEST, home at seq 0
    assert all(r.ok for r in results), [
        f"{r.endpoint.name}: {r.message}" for r in results if not r.ok
    ]


def test_auto_flight_follows_the_plan_and_lands_home(compiled: CompiledShow, simulators) -> None:
    conns = [_connect(e) for e in simulators]
    try:
        for e, conn in zip(simulators, conns, strict=True):
            conn.mav.request_data_stream_send(e.system_id, 1, mavlink.MAV_DATA_STREAM_ALL, 10, 1)
            _arm_when_ready(conn, e.system_id)
        for e, conn in zip(simulators, conns, strict=True):
            assert (
                _command(
                    conn,
                    e.system_id,
                    mavlink.MAV_CMD_DO_SET_MODE,
                    mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                    COPTER_MODES["AUTO"],
                )
                == 0
            )
            # MISSION_START also sets ArduCopter's auto-armed flag: no throttle needed to begin
            assert _command(conn, e.system_id, mavlink.MAV_CMD_MISSION_START) == 0
        reached: list[dict[int, tuple[float, np.ndarray]]] = [{} for _ in simulators]
        positions: list[np.ndarray] = [np.zeros(3) for _ in simulators]
        armed = [True] * len(simulators)
        deadline = time.monotonic() + 300
        while any(armed) and time.monotonic() < deadline:
            for k, conn in enumerate(conns):
                msg = conn.recv_match(blocking=False)
                while msg is not None:
                    kind = msg.get_type()
                    if kind == "GLOBAL_POSITION_INT":
                        positions[k] = np.array([msg.lat / 1e7, msg.lon / 1e7, msg.alt / 1000])
                    elif kind == "MISSION_ITEM_REACHED":
                        reached[k].setdefault(int(msg.seq), (time.monotonic(), positions[k].copy()))
                    elif kind == "HEARTBEAT" and msg.get_srcSystem() == k + 1:
                        armed[k] = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
                    msg = conn.recv_match(blocking=False)
            time.sleep(0.02)
        assert not any(armed), "not every drone landed within 300 s"
        homes = geo.show_to_geodetic(compiled.homes_m, compiled.origin, compiled.heading_deg)
        for k in range(len(simulators)):
            landed = geo.geodetic_to_ned(positions[k], tuple(homes[k]))
            assert np.hypot(landed[0], landed[1]) < 1.0, (
                f"{drone_name(k)} landed {landed} from its home"
            )
            planned = _planned_arrivals(compiled, k)
            first = min(planned)
            assert first in reached[k], f"{drone_name(k)} never reported reaching seq {first}"
            t0_flown, t0_plan = reached[k][first][0], planned[first]
            for seq, t_plan in planned.items():
                assert seq in reached[k], f"{drone_name(k)} skipped waypoint {seq}"
                t_flown, where = reached[k][seq]
                error_s = (t_flown - t0_flown) - (t_plan - t0_plan)
                print(f"{drone_name(k)} seq {seq}: arrival error {error_s:+.2f} s")
                assert abs(error_s) < ARRIVAL_TOLERANCE_S
                item = read_waypoints(
                    compiled.folder / "drones" / f"{drone_name(k)}.waypoints"
                ).items[seq]
                target = np.array([item.latitude_deg, item.longitude_deg, homes[k][2] + item.z])
                miss = geo.geodetic_to_ned(where, tuple(target))
                assert float(np.linalg.norm(miss)) < ARRIVAL_POSITION_TOLERANCE_M
    finally:
        for conn in conns:
            conn.close()


def test_guided_flight_by_showc_fly(compiled: CompiledShow, simulators) -> None:
    for e in simulators:  # wait until each is ready to arm again after the AUTO landing
        conn = _connect(e)
        _arm_when_ready(conn, e.system_id)
        _command(conn, e.system_id, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)
        conn.close()
    result = fly_show(compiled, simulators, options=FlyOptions(rate_hz=20.0, ready_timeout_s=120.0))
    deviation, drone, t_s = result.deviation
    separation, a, b, _t = result.separation
    print(
        f"worst deviation {deviation:.2f} m (drone {drone + 1} at {t_s:.1f} s); "
        f"smallest separation {separation:.2f} m (drones {a + 1}, {b + 1})"
    )
    assert deviation < GUIDED_TOLERANCE_M
    assert separation > compiled.safety_distance_m - GUIDED_TOLERANCE_M
    assert result.landed
