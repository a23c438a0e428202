"""Flying a compiled show by streaming setpoints (`showc fly`).

Before anything is armed: every drone's HEARTBEAT, the telemetry streams fly needs (asked
with SET_MESSAGE_INTERVAL, REQUEST_DATA_STREAM as fallback) arriving at the rate asked, and
each vehicle's own readiness (HOME_POSITION, EKF flags, GPS and pre-arm bits in SYS_STATUS)
within `ready_timeout_s` (a freshly started ArduPilot takes about a minute); then each
drone's reported home within `home_tolerance_m` of its planned one. See `showc.mavlink.vehicle`.

Every drone: GUIDED (confirmed by HEARTBEAT), armed (retried, with the vehicle's STATUSTEXT
as the reason when it refuses), NAV_TAKEOFF to its first setpoint's altitude, then position
targets to its first setpoint until the whole fleet is there. ArduCopter follows no position
target before a takeoff, so a show that starts on the ground is flown from the first sample
where every drone is airborne and at rest (`show_start_s`: the end of its takeoff). Then one
clock for all: at `rate_hz` each drone gets SET_POSITION_TARGET_LOCAL_NED (position + velocity
+ acceleration, exact zero-order-hold state from drone_NNN.setpoints.csv, in the NED frame of
its home). Each of these setpoints carries the flight clock in its time_boot_ms field: (show
time + FLIGHT_CLOCK_OFFSET_S) in milliseconds, so a vehicle that records (the fake fleet's
`--record`) stamps its log on the same clock.

Ctrl-C, a drone not heard for `link_timeout_s`, or a drone that does not reach its takeoff
altitude or first setpoint in time ends the flight: every reachable drone is switched to a
holding mode (ArduCopter: BRAKE, else LOITER; other autopilots: position-hold setpoints until
echoed), each hold confirmed by the vehicle, and a FlightAbortedError names the drones that did
not confirm and carries what was flown until then. At the end the drones land vertically where
they are when the final formation leaves them the safety distance apart horizontally;
otherwise they hold and the operator decides.

With `replan` (`showc fly --replan`) the setpoints come from the MPC instead, re-planned every
control period from the fleet's telemetry (`showc.mavlink.replan`, which says how the MPC's
commands become setpoints); LOCAL_POSITION_NED is then asked at twice the control rate at
least. Before t = 0 the plan's own setpoints are streamed; from t = 0 to END_S past the end
(the final formation held) the MPC's.

Telemetry (LOCAL_POSITION_NED, ATTITUDE, HEARTBEAT) is collected for the show's span into a
`FlownTelemetry` in the show frame, each report at the time the vehicle stamped it
(time_boot_ms mapped onto the flight clock, `vehicle.BootClock`), not when it arrived. LOCAL_NED
is taken as the NED frame of the drone's planned home: true for the fake vehicles; ArduPilot's
local origin is its EKF origin, which is where it got its first GPS fix, so power the drones up
on their homes.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from showc import geo
from showc import vehicle as vm
from showc.compiled.mission import read_setpoints
from showc.compiled.show import CompiledShow
from showc.errors import FlightAbortedError, LinkError
from showc.mavlink import mavlink
from showc.mavlink.protocol import COPTER_MODE_NAMES
from showc.mavlink.replan import LiveReplanner, ReplanFigures
from showc.mavlink.tilt import hover_thrust_ne
from showc.mavlink.upload import Endpoint
from showc.mavlink.vehicle import (
    HoldResult,
    Vehicle,
    arm_all,
    connect,
    describe_hold,
    disarm_all,
    fly_streams,
    hold_all,
    open_fleet,
    parallel,
    set_mode_all,
    wait_ready,
)
from showc.names import drone_name
from showc.telemetry import FlownTelemetry, TelemetrySample

# type_mask: use position, velocity, acceleration and yaw; ignore yaw rate (bit 11).
TYPE_MASK_PVA_YAW = 0b100000000000
MIN_TAKEOFF_M = 1.0  # lowest NAV_TAKEOFF altitude
REST_SPEED_MPS = 0.05  # planned speed below this counts as at rest
FLIGHT_CLOCK_OFFSET_S = 1000.0  # setpoint time_boot_ms = (show time + this) * 1000
END_S = 1.0  # setpoints streamed this long past the show's end (the final formation held)


@dataclass(frozen=True)
class FlyOptions:
    rate_hz: float = 20.0  # setpoint rate, per drone
    telemetry_hz: float = 10.0  # LOCAL_POSITION_NED (and ATTITUDE) asked of every drone
    connect_timeout_s: float = 15.0  # first HEARTBEAT
    ready_timeout_s: float = 120.0  # home, EKF, GPS, pre-arm and telemetry streams
    arm_timeout_s: float = 30.0
    ready_tolerance_m: float = 0.5  # how close to its first setpoint each drone must get
    # then, before t = 0, every drone at rest on it: this close and this slow, all at once
    # (a drone still climbing out of its takeoff carried 0.3 m into the show on SITL)
    settle_tolerance_m: float = 0.15
    settle_speed_mps: float = 0.15
    settle_timeout_s: float = 10.0  # past it the show starts, the drones not settled named
    # Each drone's wind, from its tilt while it hovers at rest before t = 0, and the drag its
    # planned velocity adds to that at rest, as acceleration feed-forward: ArduCopter's
    # integrator cancels the drag at rest only, and in a 14 m/s SITL wind the drones lagged
    # the plan by 0.15 s x their speed along the wind (0.9 m at 3.3 m/s).
    drag_feed_forward: bool = True
    wind_sample_s: float = 1.0  # the hover tilt averaged over this long
    approach_timeout_s: float = 60.0  # takeoff altitude, then the first setpoint
    link_timeout_s: float = 3.0  # not heard for this long: lost (ArduPilot GCS failsafe: 5 s)
    hold_timeout_s: float = 5.0  # to confirm a hold
    lead_s: float = 0.5  # between "all ready" and t = 0
    land: bool = True
    land_timeout_s: float = 120.0
    home_tolerance_m: float = 1.0  # a drone's reported home this far from its planned home: refuse
    replan: bool = False  # MPC re-planning from telemetry (showc.mavlink.replan)
    control_period_s: float = 0.1  # re-plan period
    horizon_s: float = 2.0  # re-plan horizon

    @property
    def position_hz(self) -> float:
        """LOCAL_POSITION_NED rate asked: telemetry_hz, at least twice the re-plan rate."""
        return (
            max(self.telemetry_hz, 2.0 / self.control_period_s)
            if self.replan
            else (self.telemetry_hz)
        )


@dataclass
class FlightResult:
    telemetry: FlownTelemetry
    deviation: tuple[float, int, float]  # (max_m, drone, t_s) from showc.flown
    separation: tuple[float, int, int, float]  # (min_m, drone_a, drone_b, t_s)
    setpoint_rate_hz: float  # achieved, per drone
    landed: bool
    notes: list[str] = field(default_factory=list)
    holds: list[HoldResult] = field(default_factory=list)  # after an abort
    aborted: str | None = None  # why the flight was cut short
    replan: ReplanFigures | None = None  # with --replan: what the MPC did


class _Abort(Exception):
    """Inside a flight: stop, hold every drone, raise FlightAbortedError(reason)."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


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


def fly_show(
    compiled: CompiledShow,
    endpoints: Sequence[Endpoint],
    *,
    signing_key: bytes | None = None,
    options: FlyOptions | None = None,
    log: Callable[[str], None] = lambda _m: None,
) -> FlightResult:
    """Fly the show. Raises LinkError before anything is armed (nothing moved), and
    FlightAbortedError (after every reachable drone confirmed a hold, or was named) once it has."""
    options = options or FlyOptions()
    n = compiled.n_drones
    if len(endpoints) != n:
        raise LinkError(f"{len(endpoints)} endpoints for {n} drones")
    tables = [
        read_setpoints(compiled.folder / "drones" / f"{drone_name(i)}.setpoints.csv")
        for i in range(n)
    ]
    homes_lla = geo.show_to_geodetic(compiled.homes_m, compiled.origin, compiled.heading_deg)
    homes = [(float(h[0]), float(h[1]), float(h[2])) for h in homes_lla]
    vehicles = open_fleet(endpoints, signing_key)
    try:
        connect(vehicles, options.connect_timeout_s)
        log(
            f"{n} drones answering; waiting for each to be ready (home, EKF, GPS, pre-arm, "
            f"telemetry at {options.position_hz:g} Hz), at most {options.ready_timeout_s:.0f} s"
        )
        ready = wait_ready(vehicles, fly_streams(options.position_hz), options.ready_timeout_s, log)
        slowest = max((t for t in ready.ready_s.values() if t is not None), default=0.0)
        _check_homes(vehicles, homes, options)
        log(f"every drone ready after {slowest:.1f} s, each on its home; GUIDED, arm, take off")
        flight = _Flight(vehicles, homes, tables, compiled, options, log)
        return flight.run()
    finally:
        for v in vehicles:
            v.close()


class _Flight:
    """One flight from GUIDED to landing; any abort holds the fleet and keeps what was flown."""

    def __init__(
        self,
        vehicles: Sequence[Vehicle],
        homes: Sequence[tuple[float, float, float]],
        tables: Sequence[np.ndarray],
        compiled: CompiledShow,
        options: FlyOptions,
        log: Callable[[str], None],
    ) -> None:
        self.vehicles = vehicles
        self.homes = homes
        self.tables = tables
        self.compiled = compiled
        self.options = options
        self.log = log
        self.t_first = show_start_s(tables)
        self.duration = float(tables[0][-1, 0]) - self.t_first
        self.t0: float | None = None  # monotonic time of show time t_first
        self.ended: float | None = None  # monotonic end of the recorded span
        self.ticks = 0
        self.notes: list[str] = []
        self.winds_ned_mps: np.ndarray | None = None  # (n, 3) from the hover tilt before t = 0
        self.replanner = (
            LiveReplanner(compiled, vehicles, homes, options.control_period_s, options.horizon_s)
            if options.replan
            else None
        )
        if self.t_first > float(tables[0][0, 0]):
            self.notes.append(
                f"the show starts on the ground: flown from t = {self.t_first:.1f} s, when "
                f"every drone's plan is {MIN_TAKEOFF_M:.0f} m up (ArduCopter takes off first)"
            )

    def run(self) -> FlightResult:
        vehicles, options = self.vehicles, self.options
        set_mode_all(vehicles, "GUIDED", timeout_s=5.0)  # nothing armed yet: a plain LinkError
        try:
            arm_all(vehicles, options.arm_timeout_s)
        except LinkError:
            disarm_all(vehicles)
            raise
        except KeyboardInterrupt:
            disarm_all(vehicles)
            raise LinkError("interrupted while arming: every drone was disarmed") from None
        try:
            self._take_off_and_start()
            self._stream()
            landed = False
            if options.land:
                landed, note = self._land()
                self.notes.append(note)
            return self.result(landed)
        except KeyboardInterrupt:
            reason = "interrupted" + (
                f" at t = {self._now_s():.1f} s" if self.t0 is not None else " before the show"
            )
            raise self._aborted(reason) from None
        except _Abort as abort:
            raise self._aborted(abort.reason) from None
        except LinkError as exc:
            raise self._aborted(exc.message) from None

    def _now_s(self) -> float:
        assert self.t0 is not None
        return self.t_first + time.monotonic() - self.t0

    def _aborted(self, reason: str) -> FlightAbortedError:
        if self.t0 is not None and self.ended is None:
            self.ended = time.monotonic()
        holds = hold_all(self.vehicles, self.options.hold_timeout_s, self.options.link_timeout_s)
        result = self.result(False)
        result.holds = holds
        result.aborted = reason
        return FlightAbortedError(
            f"{reason}; {describe_hold(holds)}",
            result=result,
            hint="each drone that confirmed holds where it was; land them (or take over)",
        )

    def _take_off_and_start(self) -> None:
        starts = [state_at(table, self.t_first) for table in self.tables]
        altitudes = [max(-float(start[0][2]), MIN_TAKEOFF_M) for start in starts]
        results = parallel(
            len(self.vehicles),
            lambda i: self.vehicles[i].command(
                mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, altitudes[i]
            ),
        )
        bad = [
            f"{v.name} ({'no answer' if r < 0 else f'result {r}'})"
            for v, r in zip(self.vehicles, results, strict=True)
            if r != mavlink.MAV_RESULT_ACCEPTED
        ]
        if bad:
            raise _Abort(f"these drones refused to take off: {', '.join(bad)}")
        self._wait(
            lambda i, v: -v.ned_m[2] >= altitudes[i] - 0.3,
            "reach takeoff altitude",
            send=None,
        )

        def send_start() -> None:
            for v, (position, _v, _a, yaw) in zip(self.vehicles, starts, strict=True):
                v.setpoint(position, np.zeros(3), np.zeros(3), yaw, TYPE_MASK_PVA_YAW)

        self._wait(
            lambda i, v: (
                float(np.linalg.norm(v.ned_m - starts[i][0])) <= self.options.ready_tolerance_m
            ),
            "reach their first setpoint",
            send=send_start,
        )
        unsettled = self._settle([start[0] for start in starts], send_start)
        if self.options.drag_feed_forward:
            self._estimate_winds(send_start)
        if unsettled:
            note = (
                f"not at rest on the first setpoint after {self.options.settle_timeout_s:.0f} s "
                f"(within {self.options.settle_tolerance_m:g} m and "
                f"{self.options.settle_speed_mps:g} m/s), the show started anyway: "
                + ", ".join(unsettled)
            )
            self.notes.append(note)
            self.log(note)
        self.log(f"every drone on its setpoint for t = {self.t_first:.1f} s; the show starts")

    def _estimate_winds(self, send: Callable[[], None]) -> None:
        """Each drone's wind (NED, m/s) from its mean hover tilt over `wind_sample_s`."""
        thrusts: list[list[np.ndarray]] = [[] for _ in self.vehicles]
        deadline = time.monotonic() + self.options.wind_sample_s
        while time.monotonic() < deadline:
            for i, v in enumerate(self.vehicles):
                thrusts[i].append(hover_thrust_ne(v.attitude))
            send()
            time.sleep(0.05)
        mean = np.array([np.mean(t, axis=0) for t in thrusts])  # (n, 2) north, east
        winds = vm.wind_from_hover_thrust(self.compiled.vehicle, mean)
        self.winds_ned_mps = np.column_stack([winds, np.zeros(len(winds))])
        fleet = winds.mean(axis=0)
        speed = float(np.linalg.norm(fleet))
        if speed > 0.5:
            bearing = float(np.degrees(np.arctan2(-fleet[1], -fleet[0]))) % 360.0
            self.log(
                f"wind from the drones' hover tilt: {speed:.1f} m/s from {bearing:.0f}°; "
                "its drag change with the planned velocity goes into the feed-forward"
            )

    def _send_planned(self, drone: int, show_t: float, stamp_ms: int) -> None:
        """Stream the compiled plan's setpoint at show_t, with the drag feed-forward."""
        position, velocity, accel, yaw = state_at(self.tables[drone], show_t)
        accel = self._feed_forward(drone, velocity, accel)
        self.vehicles[drone].setpoint(
            position, velocity, accel, yaw, TYPE_MASK_PVA_YAW, stamp_ms=stamp_ms
        )

    def _feed_forward(
        self, drone: int, velocity_ned_mps: np.ndarray, accel_ned_mps2: np.ndarray
    ) -> np.ndarray:
        """The acceleration setpoint: the planned one plus the drag change its velocity makes
        in the drone's wind (`showc.vehicle.drag_change`; calm: the drag itself)."""
        if self.winds_ned_mps is None:
            return accel_ned_mps2
        change = vm.drag_change(self.compiled.vehicle, velocity_ned_mps, self.winds_ned_mps[drone])
        return accel_ned_mps2 + change[0]

    def _settle(self, starts_ned_m: list[np.ndarray], send: Callable[[], None]) -> list[str]:
        """Hold the first setpoints until every drone is at rest on its own (all at once),
        at most `settle_timeout_s`; the drones not at rest at the last check (none: settled)."""
        options = self.options

        def at_rest(i: int, v: Vehicle) -> bool:
            return (
                float(np.linalg.norm(v.ned_m - starts_ned_m[i])) <= options.settle_tolerance_m
                and float(np.linalg.norm(v.velocity_mps)) <= options.settle_speed_mps
            )

        deadline = time.monotonic() + options.settle_timeout_s
        while True:
            restless = [v.name for i, v in enumerate(self.vehicles) if not at_rest(i, v)]
            if not restless or time.monotonic() >= deadline:
                return restless
            lost = self._lost()
            if lost:
                raise _Abort(f"lost link with {', '.join(lost)} before the show started")
            send()
            time.sleep(0.05)

    def _lost(self) -> list[str]:
        now = time.monotonic()
        return [v.name for v in self.vehicles if now - v.last_heard > self.options.link_timeout_s]

    def _wait(
        self, done: Callable[[int, Vehicle], bool], what: str, send: Callable[[], None] | None
    ) -> None:
        deadline = time.monotonic() + self.options.approach_timeout_s
        while time.monotonic() < deadline:
            if all(done(i, v) for i, v in enumerate(self.vehicles)):
                return
            lost = self._lost()
            if lost:
                raise _Abort(f"lost link with {', '.join(lost)} before the show started")
            if send is not None:
                send()
            time.sleep(0.05)
        late = [v.name for i, v in enumerate(self.vehicles) if not done(i, v)]
        raise _Abort(
            f"these drones did not {what} within {self.options.approach_timeout_s:.0f} s: "
            f"{', '.join(late)}"
        )

    def _stream(self) -> None:
        """Stream setpoints on one clock until the end (+1 s of the last one)."""
        options = self.options
        period = 1.0 / options.rate_hz
        self.t0 = time.monotonic() + options.lead_s
        for v in self.vehicles:
            v.recording = True
        if self.replanner is not None:
            self.replanner.start(self.t0, self.t_first, self.duration + END_S)
        try:
            self._stream_loop(period)
        finally:
            if self.replanner is not None:
                self.replanner.stop()

    def _stream_loop(self, period: float) -> None:
        assert self.t0 is not None
        next_tick = time.monotonic()
        while True:
            now = time.monotonic()
            t = now - self.t0
            lost = self._lost()
            if lost:
                raise _Abort(f"lost link at t = {self.t_first + t:.1f} s with {', '.join(lost)}")
            show_t = self.t_first + max(t, 0.0)
            stamp = round((self.t_first + t + FLIGHT_CLOCK_OFFSET_S) * 1000)
            if not (
                self.replanner is not None and t >= 0.0 and self._replanned_setpoints(show_t, stamp)
            ):
                for i in range(len(self.vehicles)):
                    self._send_planned(i, show_t, stamp)
            if 0.0 <= t <= self.duration:
                self.ticks += 1
            if t > self.duration + END_S:
                self.ended = self.t0 + self.duration
                return
            next_tick += period
            time.sleep(max(0.0, next_tick - time.monotonic()))

    def _replanned_setpoints(self, show_t: float, stamp: int) -> bool:
        """Stream the MPC's prediction; False before its first re-plan."""
        replanner = self.replanner
        assert replanner is not None
        if replanner.error is not None:
            raise _Abort(f"at t = {show_t:.1f} s {replanner.error}")
        predicted = replanner.setpoints(show_t)
        if predicted is None:
            return False
        positions, velocities, accelerations, mine = predicted
        for i, (v, table) in enumerate(zip(self.vehicles, self.tables, strict=True)):
            if not mine[i]:
                self._send_planned(i, show_t, stamp)
                continue
            v.setpoint(
                positions[i],
                velocities[i],
                self._feed_forward(i, velocities[i], accelerations[i]),
                state_at(table, show_t)[3],
                TYPE_MASK_PVA_YAW,
                stamp_ms=stamp,
            )
        return True

    def _land(self) -> tuple[bool, str]:
        vehicles, compiled, options = self.vehicles, self.compiled, self.options
        final = np.stack(
            [
                geo.home_ned_to_show(t[-1, 1:4], compiled.origin, compiled.heading_deg, home)
                for home, t in zip(self.homes, self.tables, strict=True)
            ]
        )
        xy = final[:, :2]
        gaps = np.linalg.norm(xy[:, None] - xy[None], axis=2) + np.eye(len(xy)) * 1e9
        safety = compiled.safety_distance_m
        if len(xy) > 1 and float(gaps.min()) < safety:
            holds = hold_all(vehicles, options.hold_timeout_s, options.link_timeout_s)
            return False, (
                f"not landed: in the final formation two drones are {gaps.min():.2f} m apart "
                f"horizontally (< {safety} m), so a vertical descent is unsafe; "
                f"{describe_hold(holds)}"
            )
        set_mode_all(vehicles, "LAND", timeout_s=5.0)
        deadline = time.monotonic() + options.land_timeout_s
        while time.monotonic() < deadline:
            if all(not v.armed for v in vehicles):
                return True, "landed vertically below the final formation"
            time.sleep(0.1)
        flying = [v.name for v in vehicles if v.armed]
        return False, f"still armed after {options.land_timeout_s:.0f} s: {', '.join(flying)}"

    def result(self, landed: bool) -> FlightResult:
        from showc.flown import deviation_from_plan, min_flown_separation

        telemetry = self.telemetry()
        flown_s = (
            max(0.0, min(self.ended, time.monotonic()) - self.t0)
            if self.t0 is not None and self.ended is not None
            else 0.0
        )
        return FlightResult(
            telemetry,
            deviation_from_plan(self.compiled.trajectory, telemetry),
            min_flown_separation(telemetry),
            self.ticks / flown_s if flown_s > 0 else 0.0,
            landed,
            list(self.notes),
            replan=self.replanner.figures if self.replanner is not None else None,
        )

    def telemetry(self) -> FlownTelemetry:
        """The show-span reports of every drone, each at its vehicle's own timestamp mapped to
        the flight clock, converted to the show frame in one batch per drone."""
        compiled = self.compiled
        if self.t0 is None:
            return FlownTelemetry(start_epoch_s=time.time(), drones=len(self.vehicles))
        start_epoch = time.time() - (time.monotonic() - self.t0) - self.t_first
        telemetry = FlownTelemetry(start_epoch_s=start_epoch, drones=len(self.vehicles))
        end = self.ended if self.ended is not None else time.monotonic()
        for index, (v, home) in enumerate(zip(self.vehicles, self.homes, strict=True)):
            reports = {r.boot_ms: r for r in list(v.reports)}  # a duplicated datagram once
            if not reports or v.clock.mapping() is None:
                continue
            rows = [reports[k] for k in sorted(reports)]
            local = v.clock.to_local(np.array([r.boot_ms for r in rows]))
            keep = (local >= self.t0) & (local <= end)
            if not keep.any():
                continue
            rows = [r for r, k in zip(rows, keep, strict=True) if k]
            local = local[keep]
            positions = geo.home_ned_to_show(
                np.stack([r.ned_m for r in rows]), compiled.origin, compiled.heading_deg, home
            )
            velocities = geo.home_ned_vectors_to_show(
                np.stack([r.velocity_mps for r in rows]),
                compiled.origin,
                compiled.heading_deg,
                home,
            )
            for r, t_local, p, vel in zip(rows, local, positions, velocities, strict=True):
                telemetry.add(
                    TelemetrySample(
                        index,
                        self.t_first + float(t_local) - self.t0,
                        p,
                        vel,
                        r.attitude_rpy_rad,
                        COPTER_MODE_NAMES.get(r.mode, str(r.mode)),
                        r.armed,
                        r.link_quality,
                    )
                )
        return telemetry


def _check_homes(
    vehicles: Sequence[Vehicle], homes: Sequence[tuple[float, float, float]], options: FlyOptions
) -> None:
    """Setpoints are in each drone's local frame, so a drone powered up away from its planned
    home would fly the whole show shifted by that much: refuse before arming anything."""
    away = []
    for v, home in zip(vehicles, homes, strict=True):
        assert v.reported_home is not None  # wait_ready waited for it
        offset = geo.geodetic_to_ned(np.array(v.reported_home), home)
        distance = float(np.hypot(offset[0], offset[1]))
        standing = float(np.hypot(v.ned_m[0], v.ned_m[1]))  # from the local origin: the home
        if distance > options.home_tolerance_m:
            away.append(f"{v.name} ({distance:.1f} m)")
        elif not standing <= options.home_tolerance_m:
            away.append(f"{v.name} (home right, but standing {standing:.1f} m from it)")
    if away:
        raise LinkError(
            f"these drones are not on their planned homes: {', '.join(away)}; each would "
            "fly the show shifted by that distance",
            hint=f"nothing was armed; place each drone within {options.home_tolerance_m} m "
            "of its home and power it up there",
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
