"""Flying a compiled show by streaming setpoints (`showc fly`).

Every drone: GUIDED, arm, NAV_TAKEOFF to its first setpoint's altitude, then position
targets to its first setpoint until the whole fleet is there. ArduCopter follows no position
target before a takeoff, so a show that starts on the ground is flown from the first sample
where every drone is airborne and at rest (`show_start_s`: the end of its takeoff). Then one clock for all: at
`rate_hz` each drone gets SET_POSITION_TARGET_LOCAL_NED (position + velocity + acceleration,
exact zero-order-hold state from drone_NNN.setpoints.csv, in the NED frame of its home).
Ctrl-C, or a drone not heard for `link_timeout_s`, makes every drone hold where it is and
ends the flight with a LinkError naming the drones. At the end the drones land vertically
where they are when the final formation leaves them the safety distance apart horizontally;
otherwise they hold and the operator decides.

Telemetry (LOCAL_POSITION_NED, ATTITUDE, HEARTBEAT) is collected for the show's span into a
`FlownTelemetry` in the show frame. LOCAL_NED is taken as the NED frame of the drone's planned
home: true for the fake vehicles; ArduPilot's local origin is its EKF origin, which is where it
got its first GPS fix, so power the drones up on their homes.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from showc import geo
from showc.compiled.mission import read_setpoints
from showc.compiled.show import CompiledShow
from showc.errors import LinkError
from showc.mavlink import mavlink
from showc.mavlink.link import open_link
from showc.mavlink.protocol import COPTER_MODE_NAMES, COPTER_MODES
from showc.mavlink.upload import Endpoint
from showc.names import drone_name
from showc.telemetry import FlownTelemetry, TelemetrySample

# type_mask: use position, velocity, acceleration and yaw; ignore yaw rate (bit 11).
TYPE_MASK_PVA_YAW = 0b100000000000
COMMAND_TIMEOUT_S = 1.0
COMMAND_RETRIES = 3
MIN_TAKEOFF_M = 1.0  # lowest NAV_TAKEOFF altitude
REST_SPEED_MPS = 0.05  # planned speed below this counts as at rest


@dataclass(frozen=True)
class FlyOptions:
    rate_hz: float = 20.0  # setpoint rate, per drone
    ready_tolerance_m: float = 0.5  # how close to its first setpoint each drone must get
    ready_timeout_s: float = 60.0
    link_timeout_s: float = 1.5  # not heard for this long: lost
    lead_s: float = 0.5  # between "all ready" and t = 0
    land: bool = True
    land_timeout_s: float = 120.0
    home_tolerance_m: float = 1.0  # a drone's reported home this far from its planned home: refuse


@dataclass
class FlightResult:
    telemetry: FlownTelemetry
    deviation: tuple[float, int, float]  # (max_m, drone, t_s) from showc.flown
    separation: tuple[float, int, int, float]  # (min_m, drone_a, drone_b, t_s)
    setpoint_rate_hz: float  # achieved, per drone
    landed: bool
    notes: list[str] = field(default_factory=list)


class _Drone:
    """One vehicle's link: a receiver thread keeps its latest state and raw telemetry."""

    def __init__(
        self, endpoint: Endpoint, home: tuple[float, float, float], signing_key: bytes | None
    ) -> None:
        self.endpoint = endpoint
        self.home = home
        try:
            self.conn = open_link(
                endpoint.connection,
                system_id=endpoint.system_id,
                baud=endpoint.baud,
                signing_key=signing_key,
            )
        except Exception as exc:  # mavutil raises OSError, SerialException, ValueError...
            raise LinkError(f"{endpoint.name}: cannot open {endpoint.connection}: {exc}") from exc
        self.send_lock = threading.Lock()
        self.acks: deque[Any] = deque(maxlen=32)
        self.last_heard = 0.0
        self.mode = -1
        self.armed = False
        self.ned_m = np.full(3, np.nan)
        self.attitude = np.zeros(3)
        self.reported_home: tuple[float, float, float] | None = None  # from HOME_POSITION
        self.recording_since: float | None = None
        self.raw: list[tuple[float, np.ndarray, np.ndarray, np.ndarray, int, bool, float]] = []
        self._arrivals: deque[float] = deque(maxlen=64)
        self._stop = threading.Event()
        self._thread = threading.Thread(
            target=self._receive, name=f"fly-{endpoint.name}", daemon=True
        )
        self._thread.start()

    def _receive(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self.conn.recv_match(blocking=True, timeout=0.1)
            except OSError:
                time.sleep(0.05)
                continue
            if msg is None or msg.get_type() == "BAD_DATA":
                continue
            if (
                msg.get_srcSystem() != self.endpoint.system_id
                or msg.get_srcComponent() != self.endpoint.component_id
            ):
                continue
            now = time.monotonic()
            self.last_heard = now
            kind = msg.get_type()
            if kind == "HEARTBEAT":
                self.mode = int(msg.custom_mode)
                self.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            elif kind == "COMMAND_ACK":
                self.acks.append(msg)
            elif kind == "ATTITUDE":
                self.attitude = np.array([msg.roll, msg.pitch, msg.yaw])
            elif kind == "HOME_POSITION":
                self.reported_home = (msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1000)
            elif kind == "LOCAL_POSITION_NED":
                self.ned_m = np.array([msg.x, msg.y, msg.z])
                self._arrivals.append(now)
                if self.recording_since is not None:
                    recent = sum(1 for t in self._arrivals if now - t <= 1.0)
                    self.raw.append(
                        (
                            now,
                            self.ned_m,
                            np.array([msg.vx, msg.vy, msg.vz]),
                            self.attitude.copy(),
                            self.mode,
                            self.armed,
                            min(1.0, recent / 10.0),
                        )
                    )

    def heartbeat(self) -> None:
        with self.send_lock:
            self.conn.mav.heartbeat_send(
                mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0
            )

    def command(self, command: int, *params: float) -> int:
        """COMMAND_LONG with retries; the MAV_RESULT, or -1 when never acknowledged."""
        p = [*params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][:7]
        for confirmation in range(COMMAND_RETRIES):
            self.acks.clear()
            with self.send_lock:
                self.conn.mav.command_long_send(
                    self.endpoint.system_id, self.endpoint.component_id, command, confirmation, *p
                )
            deadline = time.monotonic() + COMMAND_TIMEOUT_S
            while time.monotonic() < deadline:
                for ack in list(self.acks):
                    if ack.command == command:
                        return int(ack.result)
                time.sleep(0.005)
        return -1

    def setpoint(
        self, ned_m: np.ndarray, vel_mps: np.ndarray, acc_mps2: np.ndarray, yaw_rad: float
    ) -> None:
        with self.send_lock:
            self.conn.mav.set_position_target_local_ned_send(
                0,
                self.endpoint.system_id,
                self.endpoint.component_id,
                mavlink.MAV_FRAME_LOCAL_NED,
                TYPE_MASK_PVA_YAW,
                *ned_m,
                *vel_mps,
                *acc_mps2,
                yaw_rad,
                0.0,
            )

    def hold(self) -> None:
        """Hold where it is now (a position target with zero velocity)."""
        if np.all(np.isfinite(self.ned_m)):
            self.setpoint(self.ned_m, np.zeros(3), np.zeros(3), float(self.attitude[2]))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        try:
            self.conn.close()
        except OSError:
            pass


def state_at(table: np.ndarray, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Exact ZOH setpoint (position, velocity, acceleration, yaw_rad) of a setpoints table at t_s."""
    times = table[:, 0]
    t = float(np.clip(t_s, times[0], times[-1]))
    k = int(np.clip(np.searchsorted(times, t, side="right") - 1, 0, max(len(times) - 2, 0)))
    tau = t - times[k]
    a = table[k, 7:10] if t < times[-1] else np.zeros(3)
    p = table[k, 1:4] + table[k, 4:7] * tau + 0.5 * a * tau * tau
    v = table[k, 4:7] + a * tau
    return p, v, a, float(np.radians(table[k, 10]))


def _parallel(count: int, action: Callable[[int], Any]) -> list[Any]:
    with ThreadPoolExecutor(max_workers=max(1, min(count, 64))) as pool:
        return list(pool.map(action, range(count)))


def _command_all(
    drones: Sequence[_Drone], refusal: str, command: int, params: Callable[[int], Sequence[float]]
) -> None:
    """Send one command to every drone at once; a LinkError names those that did not accept."""
    results = _parallel(len(drones), lambda i: drones[i].command(command, *params(i)))
    bad = [
        f"{d.endpoint.name} ({'no answer' if r < 0 else f'result {r}'})"
        for d, r in zip(drones, results, strict=True)
        if r != 0
    ]
    if bad:
        _hold_all(drones)
        raise LinkError(f"these drones {refusal}: {', '.join(bad)}; the others were told to hold")


def fly_show(
    compiled: CompiledShow,
    endpoints: Sequence[Endpoint],
    *,
    signing_key: bytes | None = None,
    options: FlyOptions | None = None,
    log: Callable[[str], None] = lambda _m: None,
) -> FlightResult:
    """Fly the show; raises LinkError (after telling every drone to hold) on a lost link or Ctrl-C."""
    options = options or FlyOptions()
    n = compiled.n_drones
    if len(endpoints) != n:
        raise LinkError(f"{len(endpoints)} endpoints for {n} drones")
    tables = [
        read_setpoints(compiled.folder / "drones" / f"{drone_name(i)}.setpoints.csv")
        for i in range(n)
    ]
    origin = compiled.origin
    homes_lla = geo.show_to_geodetic(compiled.homes_m, origin, compiled.heading_deg)
    homes = [(float(h[0]), float(h[1]), float(h[2])) for h in homes_lla]
    drones: list[_Drone] = []
    try:
        for i, endpoint in enumerate(endpoints):
            drones.append(_Drone(endpoint, homes[i], signing_key))
        _connect(drones)
        _check_homes(drones, options)
        log(f"{n} drones answering, each on its home; GUIDED, arm, take off")
        return _fly(drones, tables, compiled, options, log)
    except KeyboardInterrupt:
        _hold_all(drones)
        raise LinkError("interrupted: every drone was told to hold its position") from None
    finally:
        for d in drones:
            d.close()


def _fly(
    drones: Sequence[_Drone],
    tables: Sequence[np.ndarray],
    compiled: CompiledShow,
    options: FlyOptions,
    log: Callable[[str], None],
) -> FlightResult:
    from showc.flown import deviation_from_plan, min_flown_separation

    guided = (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, COPTER_MODES["GUIDED"])
    _command_all(drones, "refused GUIDED", mavlink.MAV_CMD_DO_SET_MODE, lambda _i: guided)
    _command_all(drones, "refused to arm", mavlink.MAV_CMD_COMPONENT_ARM_DISARM, lambda _i: (1,))
    t_first = show_start_s(tables)
    starts = [state_at(table, t_first) for table in tables]
    altitudes = [max(-float(start[0][2]), MIN_TAKEOFF_M) for start in starts]
    _command_all(
        drones,
        "refused to take off",
        mavlink.MAV_CMD_NAV_TAKEOFF,
        lambda i: (0, 0, 0, 0, 0, 0, altitudes[i]),
    )
    _wait(
        drones,
        lambda i, d: -d.ned_m[2] >= altitudes[i] - 0.3,
        options.ready_timeout_s,
        "reach takeoff altitude",
        hold=None,
        link_timeout_s=options.link_timeout_s,
    )
    _go_to_start(drones, starts, options)
    log(f"every drone on its setpoint for t = {t_first:.1f} s; the show starts")
    duration = float(tables[0][-1, 0]) - t_first
    t0 = time.monotonic() + options.lead_s
    start_epoch = time.time() + options.lead_s - t_first
    for d in drones:
        d.recording_since = t0
    sent = _stream(drones, tables, t0, t_first, duration, options)
    rate = sent / max(duration, 1e-9)
    landed = False
    notes: list[str] = []
    if t_first > float(tables[0][0, 0]):
        notes.append(
            f"the show starts on the ground: flown from t = {t_first:.1f} s, when every "
            f"drone's plan is {MIN_TAKEOFF_M:.0f} m up (ArduCopter takes off first)"
        )
    if options.land:
        landed, note = _land(drones, tables, compiled, options)
        notes.append(note)
    telemetry = _telemetry(
        drones, t0, t_first, duration, start_epoch, compiled.origin, compiled.heading_deg
    )
    return FlightResult(
        telemetry,
        deviation_from_plan(compiled.trajectory, telemetry),
        min_flown_separation(telemetry),
        rate,
        landed,
        notes,
    )


def _connect(drones: Sequence[_Drone], timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for d in drones:
            d.heartbeat()
        if all(d.mode >= 0 for d in drones):
            return
        time.sleep(0.1)
    silent = [d.endpoint.name for d in drones if d.mode < 0]
    raise LinkError(
        f"no HEARTBEAT within {timeout_s:.0f} s from: {', '.join(silent)}",
        hint="nothing was armed; check the fleet file or --base-port (and --signing-key-file)",
    )


def _check_homes(drones: Sequence[_Drone], options: FlyOptions, timeout_s: float = 5.0) -> None:
    """Setpoints are in each drone's local frame, so a drone powered up away from its planned
    home would fly the whole show shifted by that much: refuse before arming anything."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and any(d.reported_home is None for d in drones):
        for d in drones:
            if d.reported_home is None:
                with d.send_lock:
                    d.conn.mav.command_long_send(
                        d.endpoint.system_id,
                        d.endpoint.component_id,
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
        time.sleep(0.2)
    unknown = [d.endpoint.name for d in drones if d.reported_home is None]
    if unknown:
        raise LinkError(
            f"no HOME_POSITION within {timeout_s:.0f} s from: {', '.join(unknown)}",
            hint="nothing was armed; wait for a GPS fix (home is set then)",
        )
    away = []
    for d in drones:
        assert d.reported_home is not None
        offset = geo.geodetic_to_ned(np.array(d.reported_home), d.home)
        distance = float(np.hypot(offset[0], offset[1]))
        if distance > options.home_tolerance_m:
            away.append(f"{d.endpoint.name} ({distance:.1f} m)")
    if away:
        raise LinkError(
            f"these drones are not on their planned homes: {', '.join(away)}; each would "
            "fly the show shifted by that distance",
            hint=f"nothing was armed; place each drone within {options.home_tolerance_m} m "
            "of its home and power it up there",
        )


def _hold_all(drones: Sequence[_Drone]) -> None:
    for d in drones:
        d.hold()


def _lost(drones: Sequence[_Drone], timeout_s: float) -> list[str]:
    now = time.monotonic()
    return [d.endpoint.name for d in drones if now - d.last_heard > timeout_s]


def _wait(
    drones: Sequence[_Drone],
    done: Callable[[int, _Drone], bool],
    timeout_s: float,
    what: str,
    hold: Callable[[], None] | None,
    link_timeout_s: float = 3.0,
) -> None:
    deadline = time.monotonic() + timeout_s
    beats = 0
    while time.monotonic() < deadline:
        if all(done(i, d) for i, d in enumerate(drones)):
            return
        lost = _lost(drones, link_timeout_s)
        if lost:
            _hold_all(drones)
            raise LinkError(
                f"lost link with {', '.join(lost)} before the show started; every drone "
                "was told to hold its position"
            )
        if hold is not None:
            hold()
        beats += 1
        if beats % 20 == 0:
            for d in drones:
                d.heartbeat()
        time.sleep(0.05)
    late = [d.endpoint.name for i, d in enumerate(drones) if not done(i, d)]
    _hold_all(drones)
    raise LinkError(
        f"these drones did not {what} within {timeout_s:.0f} s: {', '.join(late)}; "
        "every drone was told to hold"
    )


def show_start_s(tables: Sequence[np.ndarray]) -> float:
    """Show time the flight starts at: the first sample when every drone is airborne at rest
    there; for a show that starts on the ground, the first later sample with every drone at
    least MIN_TAKEOFF_M up and at rest (the end of a vertical takeoff, which NAV_TAKEOFF flies).
    Starting at rest matters: a drone cannot join a plan already moving at the acceleration limit."""
    times = tables[0][:, 0]
    altitude = np.stack([-t[:, 3] for t in tables])  # (n, K+1)
    speed = np.stack([np.linalg.norm(t[:, 4:7], axis=1) for t in tables])
    ready = np.all((altitude >= MIN_TAKEOFF_M) & (speed < REST_SPEED_MPS), axis=0)
    candidates = np.flatnonzero(ready)
    if len(candidates):
        return float(times[candidates[0]])
    up = np.all(altitude >= MIN_TAKEOFF_M, axis=0)
    return float(times[np.flatnonzero(up)[0]]) if up.any() else float(times[0])


def _go_to_start(
    drones: Sequence[_Drone],
    starts: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray, float]],
    options: FlyOptions,
) -> None:
    """Position targets to each drone's first setpoint (at rest) until the fleet is there."""
    starts_ned_m = [start[0] for start in starts]

    def send_start() -> None:
        for d, (position, _v, _a, yaw) in zip(drones, starts, strict=True):
            d.setpoint(position, np.zeros(3), np.zeros(3), yaw)

    _wait(
        drones,
        lambda i, d: float(np.linalg.norm(d.ned_m - starts_ned_m[i])) <= options.ready_tolerance_m,
        options.ready_timeout_s,
        "reach their first setpoint",
        hold=send_start,
        link_timeout_s=options.link_timeout_s,
    )


def _stream(
    drones: Sequence[_Drone],
    tables: Sequence[np.ndarray],
    t0: float,
    t_first: float,
    duration: float,
    options: FlyOptions,
) -> int:
    """Stream setpoints on one clock until the end (+1 s of the last one); returns ticks sent."""
    period = 1.0 / options.rate_hz
    ticks = 0
    next_tick = time.monotonic()
    next_heartbeat = next_tick
    while True:
        now = time.monotonic()
        t = now - t0
        lost = _lost(drones, options.link_timeout_s)
        if lost:
            _hold_all(drones)
            raise LinkError(
                f"lost link at t = {t:.1f} s with {', '.join(lost)}; every drone was told "
                "to hold its position"
            )
        if now >= next_heartbeat:  # ArduPilot's GCS failsafe wants our heartbeat
            next_heartbeat = now + 1.0
            for d in drones:
                d.heartbeat()
        for d, table in zip(drones, tables, strict=True):
            d.setpoint(*state_at(table, t_first + max(t, 0.0)))
        if 0.0 <= t <= duration:
            ticks += 1
        if t > duration + 1.0:
            return ticks
        next_tick += period
        time.sleep(max(0.0, next_tick - time.monotonic()))


def _land(
    drones: Sequence[_Drone],
    tables: Sequence[np.ndarray],
    compiled: CompiledShow,
    options: FlyOptions,
) -> tuple[bool, str]:
    final = np.stack(
        [
            geo.home_ned_to_show(t[-1, 1:4], compiled.origin, compiled.heading_deg, d.home)
            for d, t in zip(drones, tables, strict=True)
        ]
    )
    xy = final[:, :2]
    gaps = np.linalg.norm(xy[:, None] - xy[None], axis=2) + np.eye(len(xy)) * 1e9
    safety = compiled.safety_distance_m
    if len(xy) > 1 and float(gaps.min()) < safety:
        _hold_all(drones)
        return False, (
            f"not landed: in the final formation two drones are {gaps.min():.2f} m apart "
            f"horizontally (< {safety} m), so a vertical descent is unsafe; they hold"
        )
    land = (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, COPTER_MODES["LAND"])
    _command_all(drones, "refused LAND", mavlink.MAV_CMD_DO_SET_MODE, lambda _i: land)
    deadline = time.monotonic() + options.land_timeout_s
    while time.monotonic() < deadline:
        if all(not d.armed for d in drones):
            return True, "landed vertically below the final formation"
        time.sleep(0.1)
    flying = [d.endpoint.name for d in drones if d.armed]
    return False, f"still armed after {options.land_timeout_s:.0f} s: {', '.join(flying)}"


def _telemetry(
    drones: Sequence[_Drone],
    t0: float,
    t_first: float,
    duration: float,
    start_epoch: float,
    origin: tuple[float, float, float],
    heading_deg: float,
) -> FlownTelemetry:
    """The show-span samples of every drone, converted to the show frame in one batch per drone."""
    telemetry = FlownTelemetry(start_epoch_s=start_epoch, drones=len(drones))
    for index, d in enumerate(drones):
        rows = [r for r in d.raw if 0.0 <= r[0] - t0 <= duration]
        if not rows:
            continue
        positions = geo.home_ned_to_show(
            np.stack([r[1] for r in rows]), origin, heading_deg, d.home
        )
        velocities = geo.home_ned_vectors_to_show(
            np.stack([r[2] for r in rows]), origin, heading_deg, d.home
        )
        for r, p, v in zip(rows, positions, velocities, strict=True):
            telemetry.add(
                TelemetrySample(
                    index,
                    t_first + r[0] - t0,
                    p,
                    v,
                    r[3],
                    COPTER_MODE_NAMES.get(r[4], str(r[4])),
                    r[5],
                    r[6],
                )
            )
    return telemetry
