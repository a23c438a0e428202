"""showc against ArduCopter SITL (a real ArduPilot 4.7 build), 4 instances at the show's homes.

Skipped only where the binary is absent (ARDUPILOT_SITL, default ../shared/sitl/arducopter
beside the repository). The simulators bind every interface, so these tests must run in a
network namespace with only loopback: `python sitl_tests/run.py` (what CI runs) sees to it.
Anything else that goes wrong fails. See sitl_tests/README.md.

showc talks to each instance on serial0 (TCP 5760 + 10 k); the tests watch each vehicle on
its own link, serial1 (TCP 5762 + 10 k, a separate MAVLink channel with its own stream rates),
so what they read back does not depend on what showc asked for.
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
from link_proxy import Faults, LinkProxy

from showc import geo
from showc.compile import compile_show
from showc.compiled.mission import (
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    read_waypoints,
)
from showc.compiled.show import CompiledShow, read_compiled
from showc.errors import LinkError
from showc.mavlink import mavlink, mavutil
from showc.mavlink.fly import fly_show
from showc.mavlink.protocol import COPTER_MODE_NAMES, COPTER_MODES
from showc.mavlink.sitl import SitlFleet, homes_geodetic, instance_port, show_parameters
from showc.mavlink.upload import Endpoint, upload_fleet
from showc.names import drone_name

ROOT = Path(__file__).resolve().parent.parent
SHARED = ROOT.parent / "shared" / "sitl"
SITL = Path(os.environ.get("ARDUPILOT_SITL", SHARED / "arducopter"))
DEFAULTS = Path(os.environ.get("ARDUPILOT_DEFAULTS", SITL.parent / "copter.parm"))
SCRIPT = Path(__file__).with_name("four_drones_landing.yaml")
READY_TIMEOUT_S = 180.0  # 4 instances on 2 cores: about 45 s to arming accepted
SERIAL1_OFFSET = 2  # instance k's serial1: TCP 5762 + 10 k
HOLD_MODES = {COPTER_MODES["BRAKE"], COPTER_MODES["LOITER"]}
ARRIVAL_TOLERANCE_S = 1.0  # flown arrival within this of the report's prediction
LANDING_TOLERANCE_M = 1.0
GUIDED_DEVIATION_M = 0.5
SEPARATION_MARGIN_M = 0.3
PROXY_BASE_PORT = 24000

pytestmark = [
    pytest.mark.timeout(600),
    pytest.mark.skipif(not SITL.exists(), reason=f"no ArduCopter SITL binary at {SITL}"),
]


@pytest.fixture(scope="module")
def compiled(tmp_path_factory: pytest.TempPathFactory) -> CompiledShow:
    out = tmp_path_factory.mktemp("sitl") / "out"
    compile_show(SCRIPT, out)
    return read_compiled(out)


@pytest.fixture(scope="module")
def fleet(compiled: CompiledShow, tmp_path_factory: pytest.TempPathFactory) -> Iterator[SitlFleet]:
    defaults = [DEFAULTS, *show_parameters(compiled)]  # the WPNAV settings the missions expect
    with SitlFleet(SITL, defaults, homes_geodetic(compiled), tmp_path_factory.mktemp("sitl")) as f:
        states = f.wait_ready(READY_TIMEOUT_S, log=print)
        for s in states:
            print(
                f"{s.name}: HOME_POSITION {s.home_s:.1f} s, GPS {s.gps_s:.1f} s, "
                f"EKF {s.ekf_s:.1f} s, pre-arm {s.prearm_s:.1f} s after the first connection"
            )
        yield f


class Watch:
    """The test's own link to one vehicle (serial1): its mode, armed state and position."""

    def __init__(self, endpoint: Endpoint) -> None:
        self.system = endpoint.system_id
        self.name = endpoint.name
        port = instance_port(endpoint.index) + SERIAL1_OFFSET
        self.conn = mavutil.mavlink_connection(
            f"tcp:127.0.0.1:{port}", source_system=250, source_component=191
        )
        self.mode = -1
        self.armed = False
        self.position: np.ndarray | None = None  # latitude_deg, longitude_deg, altitude_amsl_m
        self.relative_alt_m = 0.0
        # the simulator's clock (it may run slower than the wall clock on a loaded machine):
        # time_boot_ms of the latest GLOBAL_POSITION_INT and when it came
        self._boot: tuple[float, float] | None = None  # (monotonic s, time_boot s)
        self.texts: list[tuple[float | None, str]] = []  # (simulator time s, STATUSTEXT)
        self.lock = threading.Lock()
        self._stop = threading.Event()
        self._last_position_s = -math.inf  # monotonic time of the latest GLOBAL_POSITION_INT
        self._requested_s = -math.inf  # when the streams were last asked for
        self._request_streams()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _request_streams(self) -> None:
        """Position and heartbeat at 20 Hz on this link (serial1 streams nothing unasked)."""
        self._requested_s = time.monotonic()
        for message_id in (
            mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
            mavlink.MAVLINK_MSG_ID_HEARTBEAT,
        ):
            self.send_command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, message_id, 50_000)

    def describe(self) -> str:
        age = time.monotonic() - self._last_position_s
        return (
            f"{self.name} {COPTER_MODE_NAMES.get(self.mode, self.mode)} "
            f"{'armed' if self.armed else 'disarmed'} {self.relative_alt_m:.1f} m "
            f"(position {age:.1f} s old)"
        )

    def send_command(self, command: int, *params: float) -> None:
        p = [*params, 0, 0, 0, 0, 0, 0, 0][:7]
        self.conn.mav.command_long_send(self.system, 1, command, 0, *p)

    def _run(self) -> None:
        while not self._stop.is_set():
            now = time.monotonic()
            if now - self._last_position_s > 1.0 and now - self._requested_s > 1.0:
                # a request sent as the link opened can be lost: ask again until it streams
                self._request_streams()
            msg = self.conn.recv_match(blocking=True, timeout=0.1)
            if msg is None or msg.get_srcSystem() != self.system or msg.get_srcComponent() != 1:
                continue
            kind = msg.get_type()
            with self.lock:
                if kind == "HEARTBEAT":
                    self.mode = int(msg.custom_mode)
                    self.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
                elif kind == "GLOBAL_POSITION_INT":
                    self._last_position_s = time.monotonic()
                    self._boot = (time.monotonic(), msg.time_boot_ms / 1000)
                    self.position = np.array([msg.lat / 1e7, msg.lon / 1e7, msg.alt / 1000])
                    self.relative_alt_m = msg.relative_alt / 1000
                elif kind == "STATUSTEXT":
                    self.texts.append((self.simulator_s(), str(msg.text)))

    def simulator_s(self) -> float | None:
        """Now in the simulator's clock, from its latest time_boot_ms (None before one)."""
        if self._boot is None:
            return None
        received, boot_s = self._boot
        return boot_s + (time.monotonic() - received)

    def command(self, command: int, *params: float, timeout_s: float = 3.0) -> int:
        """COMMAND_LONG on this link; the result of its COMMAND_ACK (-1: none)."""
        self._stop.set()
        self._thread.join()
        try:
            for _attempt in range(3):
                self.send_command(command, *params)
                deadline = time.monotonic() + timeout_s / 3
                while time.monotonic() < deadline:
                    ack = self.conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.1)
                    if ack is not None and ack.command == command:
                        return int(ack.result)
            return -1
        finally:
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, daemon=True)
            self._thread.start()

    def close(self) -> None:
        self._stop.set()
        self._thread.join()
        self.conn.close()


@pytest.fixture
def watches(fleet: SitlFleet) -> Iterator[list[Watch]]:
    ws = [Watch(e) for e in fleet.endpoints]
    try:
        yield ws
    finally:
        _land_all(ws)
        for w in ws:
            w.close()


def _wait_for(condition, timeout_s: float, what: str, ws: list[Watch]) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return
        time.sleep(0.1)
    pytest.fail(f"not {what} within {timeout_s:.0f} s: {', '.join(w.describe() for w in ws)}")


def _land_all(ws: list[Watch]) -> None:
    """Leave the fleet on the ground, disarmed, for the next test."""
    for w in ws:
        if w.armed:
            w.command(mavlink.MAV_CMD_DO_SET_MODE, 1, COPTER_MODES["LAND"])
    _wait_for(lambda: not any(w.armed for w in ws), 90, "landed and disarmed", ws)


def completions(texts: list[tuple[float | None, str]]) -> dict[int, float]:
    """seq -> when ArduCopter completed that mission item, from its STATUSTEXTs: "Reached
    command #N" (a waypoint, after its hold) or "Mission: N+1 ..." (the next item started).
    Not MISSION_ITEM_REACHED: ArduCopter keeps one per link, and the DO_CHANGE_SPEED that
    completes in the same loop overwrites a waypoint's (sitl_tests/README.md)."""
    done: dict[int, float] = {}
    for t, text in texts:
        match = re.match(r"Reached command #(\d+)|Mission: (\d+) ", text)
        if match and t is not None:
            seq = int(match[1]) if match[1] else int(match[2]) - 1
            done.setdefault(seq, t)
    return done


def _missions(compiled: CompiledShow) -> list:
    return [
        read_waypoints(compiled.folder / "drones" / f"{drone_name(i)}.waypoints")
        for i in range(compiled.n_drones)
    ]


def test_each_instance_is_its_own_system(fleet: SitlFleet) -> None:
    for e in fleet.endpoints:
        w = Watch(e)
        try:
            w._stop.set()
            w._thread.join()
            w.conn.mav.param_request_read_send(e.system_id, 1, b"MAV_SYSID", -1)
            value = w.conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=5)
            assert value is not None, f"{e.name}: no PARAM_VALUE for MAV_SYSID"
            assert value.get_srcSystem() == e.system_id
            assert value.param_id == "MAV_SYSID" and int(value.param_value) == e.system_id
        finally:
            w.close()


def test_upload_verifies_on_four_drones(compiled: CompiledShow, fleet: SitlFleet) -> None:
    results = upload_fleet(fleet.endpoints, _missions(compiled))
    assert all(r.ok for r in results), [f"{r.endpoint.name}: {r.message}" for r in results]


def test_upload_verifies_through_loss_duplication_and_reordering(
    compiled: CompiledShow, fleet: SitlFleet
) -> None:
    faults = Faults(loss=0.2, duplicate=0.2, reorder=0.2)
    proxies = [
        LinkProxy(PROXY_BASE_PORT + e.index, instance_port(e.index), faults, seed=e.index)
        for e in fleet.endpoints
    ]
    endpoints = [
        Endpoint(e.index, e.name, p.connection, e.system_id)
        for e, p in zip(fleet.endpoints, proxies, strict=True)
    ]
    with proxies[0], proxies[1], proxies[2], proxies[3]:
        results = upload_fleet(endpoints, _missions(compiled))
    print({p.udp_port: p.frames for p in proxies})
    for fault in ("dropped", "duplicated", "reordered"):
        assert sum(p.frames[fault] for p in proxies) > 0, f"the proxies {fault} nothing"
    assert all(r.ok for r in results), [f"{r.endpoint.name}: {r.message}" for r in results]


def test_auto_flight_arrives_as_predicted_and_lands_on_the_planned_spot(
    compiled: CompiledShow, fleet: SitlFleet, watches: list[Watch]
) -> None:
    results = upload_fleet(fleet.endpoints, _missions(compiled))
    assert all(r.ok for r in results), [f"{r.endpoint.name}: {r.message}" for r in results]
    for w in watches:
        assert w.command(mavlink.MAV_CMD_DO_SET_MODE, 1, COPTER_MODES["GUIDED"]) == 0
        assert w.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0, w.texts[-3:]
    for w in watches:
        assert w.command(mavlink.MAV_CMD_DO_SET_MODE, 1, COPTER_MODES["AUTO"]) == 0
        assert w.command(mavlink.MAV_CMD_MISSION_START) == 0  # also sets ArduCopter's auto-armed
    _wait_for(lambda: all(w.relative_alt_m > 1.0 for w in watches), 30, "airborne", watches)
    duration = float(compiled.trajectory.times_s[-1])
    _wait_for(
        lambda: not any(w.armed for w in watches), duration + 90, "landed and disarmed", watches
    )
    report = json.loads(compiled.report_json_text)["missions"]["drones"]
    failures = []
    for k, w in enumerate(watches):
        # (seq, predicted completion): when the report expects ArduCopter to report each
        # takeoff and waypoint done (a waypoint after its hold)
        arrivals = report[k].get("arrivals")
        assert arrivals, f"report.json has no predicted arrivals for {w.name}"
        predicted = [
            (int(a["seq"]), float(a["reached_s"]))
            for a in arrivals
            if int(a["command"]) in (MAV_CMD_NAV_TAKEOFF, MAV_CMD_NAV_WAYPOINT)
        ]
        done = completions(w.texts)
        missing = [seq for seq, _t in predicted if seq not in done]
        assert not missing, f"{w.name}: never completed items {missing}: {w.texts}"
        # Timed from the first waypoint after the takeoff: when ArduCopter reports NAV_TAKEOFF
        # done varied between runs on one instance of four by -0.7 s to +2.6 s against the
        # others (spool-up and its takeoff-altitude test, not the legs), which shifted every
        # later item alike and failed CI once. The takeoff's own offset is printed, not judged.
        assert len(predicted) >= 3, f"{w.name}: too few waypoints to time: {predicted}"
        (takeoff_seq, takeoff_t), (first_seq, first_t) = predicted[0], predicted[1]
        takeoff_offset = (done[first_seq] - done[takeoff_seq]) - (first_t - takeoff_t)
        print(f"{w.name} takeoff item {takeoff_seq} to item {first_seq}: {takeoff_offset:+.2f} s")
        for seq, t_predicted in predicted[2:]:
            error = (done[seq] - done[first_seq]) - (t_predicted - first_t)
            line = (
                f"{w.name} item {seq}: {error:+.2f} s from the report's prediction "
                f"(allowed ±{ARRIVAL_TOLERANCE_S} s)"
            )
            print(line)
            if abs(error) > ARRIVAL_TOLERANCE_S:
                failures.append(line)
        spot = np.array([*compiled.landing_spots_m[k], 0.0])
        spot_geo = geo.show_to_geodetic(spot, compiled.origin, compiled.heading_deg)
        assert w.position is not None
        offset = geo.geodetic_to_ned(w.position, tuple(spot_geo))
        miss = float(np.hypot(offset[0], offset[1]))
        line = (
            f"{w.name} landed {miss:.2f} m from its planned spot (allowed {LANDING_TOLERANCE_M} m)"
        )
        print(line)
        if miss > LANDING_TOLERANCE_M:
            failures.append(line)
    assert not failures, "; ".join(failures)


def test_showc_fly_in_guided_follows_the_plan(
    compiled: CompiledShow, fleet: SitlFleet, watches: list[Watch]
) -> None:
    result = fly_show(compiled, fleet.endpoints, log=print)
    deviation, drone, t_s = result.deviation
    separation, a, b, t_sep = result.separation
    safety = compiled.safety_distance_m
    print(
        f"worst deviation {deviation:.3f} m ({drone_name(drone)} at {t_s:.1f} s); smallest "
        f"separation {separation:.3f} m ({drone_name(a)}, {drone_name(b)} at {t_sep:.1f} s)"
    )
    assert deviation <= GUIDED_DEVIATION_M
    assert separation >= safety - SEPARATION_MARGIN_M
    assert result.landed


class _FlyLog:
    """fly's log, printed; `started` is set once fly says the show starts (every drone on
    its first setpoint, in the air)."""

    def __init__(self) -> None:
        self.started = threading.Event()

    def __call__(self, line: str) -> None:
        print(line)
        if "the show starts" in line:
            self.started.set()


@contextmanager
def _in_flight(
    ws: list[Watch],
    action,
    fly_log: _FlyLog,
    airborne_m: float = 3.0,
    after_s: float = 4.0,
) -> Iterator[threading.Event]:
    """Within the block: once every drone is `airborne_m` up and in GUIDED (as the test's own
    links see it, or as fly says when the show starts), wait `after_s` and run `action`
    (never after the block); the event tells whether it ran."""
    fired = threading.Event()
    over = threading.Event()
    firing = threading.Lock()  # the block's end and a firing never overlap

    def run() -> None:
        deadline = time.monotonic() + 240
        while not over.is_set() and time.monotonic() < deadline:
            if fly_log.started.is_set() or all(
                w.armed and w.mode == COPTER_MODES["GUIDED"] and w.relative_alt_m > airborne_m
                for w in ws
            ):
                if over.wait(after_s):
                    return
                with firing:
                    if not over.is_set():
                        fired.set()
                        action()
                return
            over.wait(0.1)

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    try:
        yield fired
    finally:
        with firing:
            over.set()
        thread.join(timeout=2)


def _assert_holding(ws: list[Watch], names: list[str] | None = None) -> None:
    """Every watched drone (or those named) armed, in BRAKE or LOITER, as its HEARTBEAT says;
    still so 3 s later."""
    chosen = [w for w in ws if names is None or w.name in names]
    for _check in range(2):
        _wait_for(
            lambda: all(w.armed and w.mode in HOLD_MODES for w in chosen),
            5,
            "holding in BRAKE or LOITER",
            chosen,
        )
        time.sleep(3.0)


def test_ctrl_c_leaves_every_drone_in_a_confirmed_hold(
    compiled: CompiledShow, fleet: SitlFleet, watches: list[Watch], request
) -> None:
    fly_log = _FlyLog()
    # A process started in the background without job control inherits SIGINT ignored, and
    # Python then installs no KeyboardInterrupt handler: fly flew on after three SIGINTs in
    # CI runs launched that way. Ctrl-C at a terminal is what this test stands for.
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    request.addfinalizer(lambda: signal.signal(signal.SIGINT, previous))
    with _in_flight(watches, lambda: os.kill(os.getpid(), signal.SIGINT), fly_log) as fired:
        try:
            fly_show(compiled, fleet.endpoints, log=fly_log)
        except (LinkError, KeyboardInterrupt) as exc:
            raised: BaseException = exc
        else:
            pytest.fail(
                "fly ended without being interrupted ("
                + ("the interrupt was sent" if fired.is_set() else "no interrupt was sent")
                + "): "
                + ", ".join(w.describe() for w in watches)
            )
    print(f"fly: {raised}")
    assert fired.is_set(), f"fly ended before every drone was airborne: {raised}"
    _assert_holding(watches)


def test_a_lost_link_leaves_every_drone_in_a_confirmed_hold(
    compiled: CompiledShow, fleet: SitlFleet, watches: list[Watch]
) -> None:
    proxies = [
        LinkProxy(PROXY_BASE_PORT + 10 + e.index, instance_port(e.index), Faults())
        for e in fleet.endpoints
    ]
    endpoints = [
        Endpoint(e.index, e.name, p.connection, e.system_id)
        for e, p in zip(fleet.endpoints, proxies, strict=True)
    ]
    lost = endpoints[0].name

    def cut() -> None:
        proxies[0].faults.blackout = True

    fly_log = _FlyLog()
    with proxies[0], proxies[1], proxies[2], proxies[3]:
        with _in_flight(watches, cut, fly_log) as fired, pytest.raises(LinkError) as raised:
            fly_show(compiled, endpoints, log=fly_log)
    assert fired.is_set(), f"fly ended before every drone was airborne: {raised.value}"
    message = str(raised.value)
    print(f"fly: {message}")
    assert lost in message, "the error must name the drone whose link was lost"
    _assert_holding(watches, [w.name for w in watches if w.name != lost])
