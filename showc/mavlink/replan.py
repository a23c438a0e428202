"""`showc fly --replan`: the MPC of `showc.mpc` live over MAVLink.

Every control period (default 0.1 s) the fleet's state comes from telemetry: each drone's
latest LOCAL_POSITION_NED (position and velocity, asked at twice the control rate), carried
forward with the vehicle model from when the vehicle measured it (`time_boot_ms` through the
vehicle's `BootClock`) to the control instant, in the show frame. The specific thrust, which
no message reports, is the model's first-order response to the commands sent so far. The
`MPCController` is the one of `showc simulate --controller mpc`; how it is used differs
(below).

What the autopilot is sent, and where each re-plan starts: ArduCopter in GUIDED takes a
position + velocity + acceleration target, which it advances by itself and tracks with its own
position P / velocity PI loops (the acceleration as feed-forward): its velocity integrator
cancels the wind, and it shapes every jump of the target with its own acceleration and jerk
limits. So the MPC plans the target, and the autopilot tracks it. A drone in MPC is sent, at
the streaming rate, its MPC solution at that moment (`MPCController.plan_for`): position and
velocity there and the solution's acceleration of that step as the feed-forward; a drone the
MPC lets track gets the compiled plan's own setpoint (as plain `fly` sends it), and one braking
after a failed re-plan its hold point at rest. Each re-plan starts from the nominal state
(`LiveReplanner.nominal`): where the stream has the drone at that instant (the last solution's
state there, or the plan's for a drone that tracked), so the target continues smoothly and the
autopilot keeps its position error and its integrator. A re-plan that started from the
measured state moved the target onto the drone ten times a second: the autopilot's feedback
was thrown away at every re-plan, and the MPC's commands, which the drone does not fly (it
flies the autopilot's loops around the target), fed an observer that ran away (measured on
ArduCopter SITL under 14 m/s of wind: 2.4-4.7 m off the plan where plain `fly` was 0.6-0.9 m;
in-process on the fake vehicles' airframe in 8 m/s: 16 m against 0.63 m, tests/
test_replan_nominal.py). The measured state decides who needs re-planning (tracking error,
predicted conflicts); the separation and zone rows hold the solutions (the targets)
`SAFETY_MARGIN_M` above the safety distance, so that the autopilot's tracking error has room. Feeding the measured error back
into the solutions (their cost counting on it persisting, or the rows predicting each drone
as its target plus its present error) made ArduCopter SITL worse, not better (measured under
14 m/s: 1.2-3.6 m worst deviation, against 0.9 m without): the autopilot lags its target by
most of a second, so a target moved for an error the drone has not yet answered is moved
again at the next re-plan. The solutions are planned in calm air (`OBSERVER_GAIN`). A late
re-plan leaves the drone on the previous solution, which reaches a whole horizon ahead.

The re-planning runs in a thread of its own, so setpoints keep streaming at their rate while a
re-plan is computed, and the MPC itself in a process of its own (`_MPCProcess`), so that it
does not share an interpreter lock with the telemetry receivers. Deadline: a re-plan that takes longer than the control period is a
deadline miss (counted; its command is still used, and the instants it overran are skipped).
The MPC's solver time limit is `SOLVER_PERIODS` control periods; past it the MPC's fallback
brakes and holds the drones of that QP.

Frames: the plan and the MPC in the show frame (metres, z up); telemetry and setpoints in the
NED frame of each drone's home. The map between the two is affine (a rotation through ECEF
and an offset), computed once per drone with pymap3d (`showc.geo`).
"""

from __future__ import annotations

import math
import multiprocessing
import threading
import time
import traceback
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from showc import geo
from showc import vehicle as vehicle_model
from showc.compiled.show import CompiledShow
from showc.mavlink.vehicle import Vehicle
from showc.mpc import DronePlan, FleetLimits, MPCController, MPCOptions

Origin = tuple[float, float, float]
_UP = np.array([0.0, 0.0, 1.0])
OBSERVER_SPAN = 1.5  # control instants further apart (periods) are not compared by the observer
SOLVER_PERIODS = 3.0  # the MPC's solver time limit, in control periods
# In flight the autopilot's own loops cancel the wind (its velocity integrator) and the drone
# flies the autopilot's loops around the streamed solution, not the MPC's commands: an
# observer that compares the measured velocity with the model under those commands sees no
# error in a steady wind and integrates the autopilot's transients instead (measured
# in-process with re-plans from the measured state: 9.6 m/s² in an 8 m/s wind whose drag is
# 1.3 m/s²), an estimate that means nothing here and moves the commands the thrust and tilt
# limits are checked on. So the solutions are planned in calm air: the observer's gain is 0.
OBSERVER_GAIN = 0.0
SAFETY_MARGIN_M = 0.15  # MPCOptions.safety_margin_m in flight


@dataclass
class ReplanFigures:
    """What the live MPC did: one entry per control instant it ran."""

    period_s: float
    replan_s: list[float] = field(default_factory=list)  # wall time of each re-plan
    show_t_s: list[float] = field(default_factory=list)  # the show time each re-plan was for
    # CPU time of the MPC's process in each re-plan: the wall time less what other processes
    # took of the cores meanwhile (and the pipe's transfer)
    replan_cpu_s: list[float] = field(default_factory=list)
    # the largest horizontal disturbance estimate (m/s²) over the fleet after each re-plan
    disturbance_mps2: list[float] = field(default_factory=list)
    skipped: int = 0  # control instants lost because a re-plan overran them
    replanned: list[int] = field(default_factory=list)  # drones in MPC per instant
    fallbacks: int = 0  # cluster QPs that failed and braked

    @property
    def misses(self) -> int:
        """Re-plans that took longer than the control period (wall clock)."""
        return int(sum(1 for s in self.replan_s if s > self.period_s))

    @property
    def cpu_misses(self) -> int:
        """Re-plans whose CPU time alone was longer than the control period."""
        return int(sum(1 for s in self.replan_cpu_s if s > self.period_s))

    def summary_ms(self, cpu: bool = False) -> tuple[float, float, float]:
        """(median, p99, max) re-plan time in ms, wall clock or (`cpu`) the thread's CPU
        time; NaN without any re-plan."""
        seconds = self.replan_cpu_s if cpu else self.replan_s
        if not seconds:
            return math.nan, math.nan, math.nan
        ms = np.array(seconds) * 1000
        return float(np.median(ms)), float(np.percentile(ms, 99)), float(ms.max())


class HomeFrames:
    """Each drone's home NED <-> the show frame: show = ned @ rotation[i] + offset[i]."""

    def __init__(self, compiled: CompiledShow, homes: Sequence[Origin]) -> None:
        self.rotation = np.stack(
            [
                geo.home_ned_vectors_to_show(np.eye(3), compiled.origin, compiled.heading_deg, h)
                for h in homes
            ]
        )  # (n, 3, 3), orthonormal
        self.offset = np.stack(
            [
                geo.home_ned_to_show(np.zeros(3), compiled.origin, compiled.heading_deg, h)
                for h in homes
            ]
        )  # (n, 3)

    def to_show(self, ned_m: np.ndarray, vel_ned_mps: np.ndarray) -> tuple[np.ndarray, ...]:
        """(n, 3) NED positions and velocities -> show frame."""
        p = np.einsum("ni,nij->nj", ned_m, self.rotation) + self.offset
        v = np.einsum("ni,nij->nj", vel_ned_mps, self.rotation)
        return p, v

    def to_ned(self, points_m: np.ndarray) -> np.ndarray:
        return np.einsum("nj,nij->ni", points_m - self.offset, self.rotation)

    def vectors_to_ned(self, vectors: np.ndarray) -> np.ndarray:
        return np.einsum("nj,nij->ni", vectors, self.rotation)


def controller_for(compiled: CompiledShow, period_s: float, horizon_s: float) -> MPCController:
    """The MPC of `showc simulate --controller mpc` for this show, its solver bounded by
    SOLVER_PERIODS control periods (past that it brakes and holds: a late solution is still
    better than a brake in the middle of a show, an hung one is not)."""
    return MPCController(
        compiled.trajectory,
        compiled.vehicle,
        FleetLimits.of(compiled.limits),
        compiled.safety_distance_m,
        compiled.zones,
        compiled.fence,
        MPCOptions(
            horizon_s=horizon_s,
            step_s=period_s,
            solver_time_limit_s=SOLVER_PERIODS * period_s,
            observer_gain=OBSERVER_GAIN,
            safety_margin_m=SAFETY_MARGIN_M,
        ),
    )


class LiveReplanner:
    """Runs the MPC on telemetry in a thread of its own, one control instant per period, and
    gives the setpoints to stream at any moment (module docstring)."""

    def __init__(
        self,
        compiled: CompiledShow,
        vehicles: Sequence[Vehicle],
        homes: Sequence[Origin],
        period_s: float,
        horizon_s: float,
    ) -> None:
        self.vehicles = vehicles
        self.params = compiled.vehicle
        self.trajectory = compiled.trajectory
        self.frames = HomeFrames(compiled, homes)
        self.period_s = period_s
        self.figures = ReplanFigures(period_s)
        n = len(vehicles)
        self._mpc = _MPCProcess(compiled, period_s, horizon_s)
        self.disturbance = np.zeros((n, 3))  # (n, 3) the MPC's last disturbance estimate
        self.thrust = np.tile(vehicle_model.GRAVITY_MPS2 * _UP, (n, 1))  # (n, 3) estimate
        self.commands = np.zeros((n, 3))  # (n, 3) the MPC's last commands
        self.error: str | None = None  # an unexpected failure of the re-planning thread
        # published for the streaming loop: what the MPC intends for each drone (its
        # solution, a hold point, or None: the compiled plan)
        self._published: list[DronePlan | np.ndarray | None] | None = None
        self._last: tuple[np.ndarray, np.ndarray, float] | None = None  # state, commands, time
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # --- the re-planning thread ------------------------------------------------------------
    def start(self, t0_local: float, t_first_s: float, duration_s: float) -> None:
        """Re-plan at t0_local + k period (show time t_first_s + k period) until the end."""
        self._mpc.wait_ready()
        self._thread = threading.Thread(
            target=self._run, args=(t0_local, t_first_s, duration_s), name="replan", daemon=True
        )
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10.0)
            self._thread = None
        self._mpc.close()

    def _run(self, t0_local: float, t_first_s: float, duration_s: float) -> None:
        k = 0
        try:
            while not self._stop.is_set():
                due = t0_local + k * self.period_s
                if k * self.period_s > duration_s + 1e-9:
                    return
                wait = due - time.monotonic()
                if wait > 0 and self._stop.wait(wait):
                    return
                now = time.monotonic()
                self.replan(t_first_s + now - t0_local, now)
                behind = math.floor((time.monotonic() - t0_local) / self.period_s) - k
                self.figures.skipped += max(0, behind)  # instants a late re-plan overran
                k += 1 + max(0, behind)
        except Exception as exc:  # the flight must hold, not fly on with stale setpoints
            frame = traceback.extract_tb(exc.__traceback__)[-1]
            self.error = (
                f"the re-planning failed: {type(exc).__name__}: {exc} "
                f"(in {Path(frame.filename).name}:{frame.lineno}, {frame.name})"
            )

    def measured(self, local_now: float) -> np.ndarray:
        """The fleet's state (n, 9) at local_now, show frame: each drone's latest position
        report carried forward from when it was measured under the commands since then."""
        n = len(self.vehicles)
        ned, vel, age = np.empty((n, 3)), np.empty((n, 3)), np.zeros(n)
        for i, v in enumerate(self.vehicles):
            reports = v.reports  # appended by the receiver thread: take one whole report
            if reports and v.clock.mapping() is not None:
                report = reports[-1]
                ned[i], vel[i] = report.ned_m, report.velocity_mps
                measured_at = float(v.clock.to_local(np.array([report.boot_ms]))[0])
                age[i] = min(max(local_now - measured_at, 0.0), self.period_s)
            else:
                ned[i], vel[i] = v.ned_m, v.velocity_mps
        p, vs = self.frames.to_show(ned, vel)
        x = np.hstack([p, vs, self.thrust])
        disturbance = self.disturbance
        for d in (int(k) for k in np.flatnonzero(age > 1e-3)):
            x[d] = vehicle_model.step(
                self.params,
                x[d : d + 1],
                self.commands[d : d + 1],
                float(age[d]),
                None,
                disturbance[d : d + 1],
            )[0]
        x[:, 6:9] = self.thrust  # the thrust estimate is already at local_now
        return x

    def nominal(self, show_t: float, measured: np.ndarray) -> np.ndarray:
        """The states (n, 9) the re-plan starts from: where each drone's setpoint stream has
        it at show_t, so that a new solution continues the one being streamed. A drone in
        MPC: its solution's state there; one that tracks: the compiled plan's state (its
        setpoints) with the thrust estimate; one braking to a hold point: its measured state
        (the measured states, (n, 9), decide everything else, `MPCController.command`)."""
        with self._lock:
            intents = self._published
        start = measured.copy()
        p_plan, v_plan = self.trajectory.state_at(show_t)
        for d in range(len(start)):
            intent = None if intents is None else intents[d]
            if isinstance(intent, DronePlan):
                if _covers(intent, show_t):
                    start[d] = _state_along(intent, show_t)
                    continue
                intent = None  # past its horizon: streamed the plan's setpoint
            if intent is None:
                start[d, 0:3], start[d, 3:6] = p_plan[d], v_plan[d]
        return start

    def replan(self, show_t: float, local_now: float) -> None:
        """One control instant: the state, the MPC, the commands (published for streaming).
        The MPC does not raise from its numerics: its own fallback brakes and holds."""
        state = self.measured(local_now)
        effective = local_now
        observed: _Observed = None
        if self._last is not None:
            # the observer compares this state with its prediction from the last instant over
            # the period it was told; a late instant tells it the time that really passed, and
            # one much later than a period is not compared at all (the drones flew a whole
            # solution since, not one held command)
            last_state, last_commands, last_local = self._last
            if effective - last_local <= OBSERVER_SPAN * self.period_s:
                observed = (last_state, last_commands, effective - last_local)
            else:
                observed = "forget"
        start = self.nominal(show_t, state)
        started = time.perf_counter()
        step = self._mpc.step(show_t, state, observed, start)
        self.figures.replan_s.append(time.perf_counter() - started)
        self.figures.show_t_s.append(show_t)
        self.figures.replan_cpu_s.append(step.cpu_s)
        self.disturbance = step.disturbance_mps2
        estimate = step.disturbance_mps2
        self.figures.disturbance_mps2.append(float(np.hypot(estimate[:, 0], estimate[:, 1]).max()))
        self.figures.replanned.append(step.replanned)
        self.figures.fallbacks += step.fallbacks
        self.commands = np.where(np.isfinite(step.commands), step.commands, 0.0)
        self._last = (state, self.commands.copy(), effective)
        intents = step.intents
        with self._lock:
            self._published = intents
        # the thrust the vehicles reach over the next period (first-order response)
        asked = vehicle_model.saturate_thrust(
            self.params, self.commands + vehicle_model.GRAVITY_MPS2 * _UP
        )
        share = 1.0 - math.exp(-self.period_s / self.params.response_time_s)
        self.thrust = self.thrust + share * (asked - self.thrust)

    # --- the streaming loop's side -----------------------------------------------------------
    def setpoints(
        self, show_t: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
        """(position, velocity, acceleration) (n, 3) each in home NED at show time show_t, and
        which drones they are for (n,) bool: a drone in MPC gets its solution's state there
        (interpolated between the prediction steps) with the solution's command as the
        acceleration feed-forward; a drone braking after a failed re-plan its hold point at
        rest; the others (False) fly the compiled plan's own setpoints. None before the first
        re-plan. A re-plan that comes late leaves the drones on the previous solution, which
        reaches a whole horizon ahead; past it (re-plans later still) a drone gets the plan's
        setpoint again rather than the solution's last state, where it would stop."""
        with self._lock:
            intents = self._published
        if intents is None:
            return None
        n = len(intents)
        p, v, a = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
        mine = np.zeros(n, dtype=bool)
        for d, intent in enumerate(intents):
            if intent is None:
                continue
            if isinstance(intent, DronePlan):
                if not _covers(intent, show_t):
                    continue  # past its horizon (re-plans came late): the plan's setpoint
                p[d], v[d], a[d] = _along(intent, show_t)
            else:
                p[d] = intent
            mine[d] = True
        return (
            self.frames.to_ned(p),
            self.frames.vectors_to_ned(v),
            self.frames.vectors_to_ned(a),
            mine,
        )


# what the observer is told before a re-plan: (state, commands, dt_s) applied since the last
# one, "forget" (too long ago to compare), or None (the first)
_Observed = tuple[np.ndarray, np.ndarray, float] | str | None


@dataclass(frozen=True)
class _Step:
    """One re-plan's outcome, from the MPC's process."""

    commands: np.ndarray  # (n, 3)
    intents: list[DronePlan | np.ndarray | None]  # MPCController.plan_for of every drone
    replanned: int  # drones in MPC
    fallbacks: int  # cluster QPs that failed in this re-plan
    cpu_s: float  # the MPC process's CPU time for it
    disturbance_mps2: np.ndarray  # (n, 3) the observer's estimate


class _MPCProcess:
    """The MPC in a process of its own. In the flight's process it shares one interpreter
    lock with the telemetry receivers (a thread per drone) and the streaming loop: measured
    on 16 SITL drones, its re-plans took 2-3 times their CPU time there. Spawned (not forked:
    the flight's process has threads), it builds the controller from the pickled show."""

    def __init__(self, compiled: CompiledShow, period_s: float, horizon_s: float) -> None:
        context = multiprocessing.get_context("spawn")
        self._conn, child = context.Pipe()
        self._process = context.Process(
            target=_serve,
            args=(child, compiled, period_s, horizon_s),
            name="showc-replan",
            daemon=True,
        )
        self._process.start()
        child.close()
        self._ready = False

    def _receive(self) -> object:
        try:
            reply = self._conn.recv()
        except EOFError:
            raise RuntimeError("the MPC's process ended") from None
        if isinstance(reply, BaseException):
            raise reply
        return reply

    def wait_ready(self) -> None:
        if not self._ready:
            self._receive()  # the controller is built
            self._ready = True

    def step(
        self, show_t: float, state: np.ndarray, observed: _Observed, start: np.ndarray
    ) -> _Step:
        self.wait_ready()
        self._conn.send((show_t, state, observed, start))
        reply = self._receive()
        assert isinstance(reply, _Step)
        return reply

    def close(self) -> None:
        if self._process.is_alive():
            try:
                self._conn.send(None)
            except OSError:
                pass
            self._process.join(timeout=5.0)
            if self._process.is_alive():
                self._process.terminate()
                self._process.join(timeout=5.0)
        self._conn.close()


def _serve(conn, compiled: CompiledShow, period_s: float, horizon_s: float) -> None:
    """The MPC's process: one re-plan per request until None (or the flight's end of the
    pipe closes). A failure goes back as the exception, the process ends."""
    try:
        controller = controller_for(compiled, period_s, horizon_s)
        _warm_up(compiled, controller)
        conn.send("ready")
        while True:
            try:
                request = conn.recv()
            except EOFError:
                return
            if request is None:
                return
            show_t, state, observed, start = request
            if isinstance(observed, tuple):
                controller.observer.applied(*observed)
            elif observed == "forget":
                controller.observer.forget()
            fallbacks = controller.stats.fallbacks
            started = time.process_time()
            commands = controller.command(show_t, state, period_s, start)
            cpu_s = time.process_time() - started
            stats = controller.stats
            conn.send(
                _Step(
                    commands,
                    [controller.plan_for(d) for d in range(len(state))],
                    stats.replanned[-1] if stats.replanned else 0,
                    stats.fallbacks - fallbacks,
                    cpu_s,
                    controller.observer.estimate_mps2.copy(),
                )
            )
    except Exception as exc:
        frame = traceback.extract_tb(exc.__traceback__)[-1]
        conn.send(
            RuntimeError(
                f"{type(exc).__name__}: {exc} (in {Path(frame.filename).name}:{frame.lineno})"
            )
        )
    finally:
        conn.close()


def _warm_up(compiled: CompiledShow, controller: MPCController) -> None:
    """One re-plan of every drone on a copy of the controller, at the plan's first state: the
    first one pays one-time costs (measured: a first re-plan of 16 SITL drones took 2.5 s of
    wall clock for 0.1 s of CPU), better paid before the show than at its start."""
    trial = MPCController(
        controller.trajectory,
        controller.params,
        controller.limits,
        controller.safety_m,
        controller.zones,
        controller.fence,
        replace(controller.options, replan_all=True),
    )
    t0 = float(compiled.trajectory.times_s[0])
    p, v = compiled.trajectory.state_at(t0)
    trial.command(t0, compiled.vehicle.hover_state(p, v), controller.options.step_s)


def _covers(plan: DronePlan, t_s: float) -> bool:
    """Whether t_s lies within the solution's horizon (the streamed solution still holds)."""
    return t_s <= plan.t_s + len(plan.commands) * plan.step_s


def _state_along(plan: DronePlan, t_s: float) -> np.ndarray:
    """The solution's state (9,) at t_s within its horizon, linear between the steps."""
    s = (t_s - plan.t_s) / plan.step_s
    k = int(np.clip(math.floor(s), 0, len(plan.commands) - 1))
    frac = float(np.clip(s - k, 0.0, 1.0))
    return plan.states[k] + frac * (plan.states[k + 1] - plan.states[k])


def _along(plan: DronePlan, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position and velocity (linear between the steps) at t_s (within the horizon) and the
    acceleration of the step under way, (v_{k+1} - v_k) / step: what the drone is predicted
    to do, disturbance included (the autopilot's integrator cancels the wind itself; the
    MPC's command, which cancels the estimated one too, sent as the feed-forward would cancel
    it twice)."""
    x = _state_along(plan, t_s)
    k = int(np.clip(math.floor((t_s - plan.t_s) / plan.step_s), 0, len(plan.commands) - 1))
    accel = (plan.states[k + 1, 3:6] - plan.states[k, 3:6]) / plan.step_s
    return x[0:3], x[3:6], accel
