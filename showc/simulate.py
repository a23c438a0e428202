"""Closed-loop flight of a compiled plan in simulation (numpy and scipy only).

Each drone is the multicopter of `showc.vehicle` in the wind of `showc.wind`, integrated at
`sim_dt_s`; a controller updates its command every `control_period_s` from the measured state
and holds it in between (zero-order hold, as an autopilot's loop does).

`track` is what an autopilot does with streamed setpoints (ArduCopter's position controller):
a velocity command v_ref + K_p (p_ref - p), then an acceleration command a_ref +
K_v (v_cmd - v) + K_i ∫(v_cmd - v), saturated by the model's thrust and tilt limits. Its
defaults are ArduCopter's PSC_POSXY_P 1, PSC_VELXY_P 2, PSC_VELXY_I 1 (vertical: PSC_POSZ_P 1,
PSC_VELZ_P 5).

Figures (`flight_figures`): the smallest separation flown is exact for the path that joins
consecutive samples by the quadratic through both positions with the starting velocity (its
distance to the integrated path is O(jerk dt³): micrometres at 100 Hz); zone and fence
clearances at every sample; tracking error against the plan; the formation error at the end
of every transition.

Frames and units: show frame (metres, z up), seconds.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from scipy.spatial import cKDTree

from showc import vehicle as vehicle_model
from showc.show.model import CylinderZone, Fence, fence_clearance, zone_clearance
from showc.trajectory import ShowTrajectory
from showc.verify import squared_distance_min
from showc.wind import WindField

GROUND_Z_M = 0.0


@dataclass(frozen=True)
class TrackGains:
    """The cascaded position-velocity controller (ArduCopter's defaults)."""

    position_xy_per_s: float = 1.0
    velocity_xy_per_s: float = 2.0
    velocity_xy_integral_per_s2: float = 1.0
    position_z_per_s: float = 1.0
    velocity_z_per_s: float = 5.0
    velocity_z_integral_per_s2: float = 0.0
    integral_limit_mps2: float = 10.0  # PSC_VELXY_IMAX 1000 cm/s²


@dataclass(frozen=True)
class SimulationOptions:
    sim_dt_s: float = 0.01
    control_period_s: float = 0.05
    gains: TrackGains = field(default_factory=TrackGains)


@dataclass(frozen=True)
class SimulatedFlight:
    """Every drone's state at every simulation step."""

    times_s: np.ndarray  # (m,) show time
    positions_m: np.ndarray  # (n, m, 3)
    velocities_mps: np.ndarray  # (n, m, 3)
    thrust_mps2: np.ndarray  # (n, m, 3) specific thrust (attitude follows it)
    wind_mps: np.ndarray  # (m, 3) mean wind (steady + gust) at each step
    planned_m: np.ndarray  # (n, m, 3) the plan at the same times

    @property
    def n_drones(self) -> int:
        return int(self.positions_m.shape[0])


def planned_state(
    trajectory: ShowTrajectory, t_s: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Planned positions, velocities and accelerations (n, 3) each at show time t_s (exact)."""
    p, v = trajectory.state_at(t_s)
    times = trajectory.times_s
    k = int(np.clip(np.searchsorted(times, t_s, side="right") - 1, 0, len(times) - 2))
    a = trajectory.accelerations_mps2[:, k] if t_s < times[-1] else np.zeros_like(p)
    return p, v, a


class TrackController:
    """`track`: cascaded P position / PI velocity loops with feed-forward (module docstring)."""

    def __init__(self, n_drones: int, gains: TrackGains) -> None:
        self.gains = gains
        self.integral = np.zeros((n_drones, 3))
        g = gains
        self._kp = np.array([g.position_xy_per_s] * 2 + [g.position_z_per_s])
        self._kv = np.array([g.velocity_xy_per_s] * 2 + [g.velocity_z_per_s])
        self._ki = np.array([g.velocity_xy_integral_per_s2] * 2 + [g.velocity_z_integral_per_s2])

    def command(
        self,
        states: np.ndarray,
        reference: tuple[np.ndarray, np.ndarray, np.ndarray],
        period_s: float,
    ) -> np.ndarray:
        """Acceleration commands (n, 3) from states (n, 9) and the reference (p, v, a)."""
        p_ref, v_ref, a_ref = reference
        v_cmd = v_ref + self._kp * (p_ref - states[:, 0:3])
        error = v_cmd - states[:, 3:6]
        limit = self.gains.integral_limit_mps2
        self.integral = np.clip(self.integral + self._ki * error * period_s, -limit, limit)
        return a_ref + self._kv * error + self.integral


class Controller(Protocol):
    def command(self, t_s: float, states: np.ndarray, period_s: float) -> np.ndarray:
        """Acceleration commands (n, 3) at show time t_s from the measured states (n, 9)."""
        ...


class PlanTracker:
    """The `track` controller on a plan: what an autopilot does with streamed setpoints."""

    def __init__(self, trajectory: ShowTrajectory, gains: TrackGains) -> None:
        self.trajectory = trajectory
        self._loop = TrackController(trajectory.n_drones, gains)

    def command(self, t_s: float, states: np.ndarray, period_s: float) -> np.ndarray:
        return self._loop.command(states, planned_state(self.trajectory, t_s), period_s)


def simulate_track(
    trajectory: ShowTrajectory,
    params: vehicle_model.VehicleParams,
    wind: WindField,
    options: SimulationOptions | None = None,
) -> SimulatedFlight:
    """Fly the plan with the `track` controller from its first state to its end."""
    options = options or SimulationOptions()
    return fly_closed_loop(
        trajectory, params, wind, PlanTracker(trajectory, options.gains), options
    )


def fly_closed_loop(
    trajectory: ShowTrajectory,
    params: vehicle_model.VehicleParams,
    wind: WindField,
    controller: Controller,
    options: SimulationOptions | None = None,
) -> SimulatedFlight:
    """Fly the plan's time span under `controller`, commands held over each control period."""
    options = options or SimulationOptions()
    dt = options.sim_dt_s
    per_control = max(1, round(options.control_period_s / dt))
    period = per_control * dt
    t0, t_end = float(trajectory.times_s[0]), float(trajectory.times_s[-1])
    steps = int(np.floor((t_end - t0) / dt + 1e-9))
    times = t0 + dt * np.arange(steps + 1)
    n = trajectory.n_drones
    p0, v0, a0 = planned_state(trajectory, t0)
    x = np.hstack([p0, v0, a0 + vehicle_model.GRAVITY_MPS2 * np.array([0.0, 0.0, 1.0])])
    positions = np.empty((n, steps + 1, 3))
    velocities = np.empty((n, steps + 1, 3))
    thrust = np.empty((n, steps + 1, 3))
    planned = np.empty((n, steps + 1, 3))
    mean_wind = np.empty((steps + 1, 3))
    u = np.zeros((n, 3))
    for k, t in enumerate(times):
        reference = planned_state(trajectory, float(t))
        positions[:, k], velocities[:, k], thrust[:, k] = x[:, 0:3], x[:, 3:6], x[:, 6:9]
        planned[:, k] = reference[0]
        mean_wind[k] = wind.mean_mps(float(t))
        if k == steps:
            break
        if k % per_control == 0:
            u = controller.command(float(t), x, period)
        x = vehicle_model.step(params, x, u, dt, wind.at(float(t)))
        x = _ground_contact(x)
        wind.advance(dt)
    return SimulatedFlight(times, positions, velocities, thrust, mean_wind, planned)


def _ground_contact(x: np.ndarray) -> np.ndarray:
    """Drones at or below the ground stand on it: no sinking, no sliding."""
    below = x[:, 2] <= GROUND_Z_M
    if below.any():
        x = x.copy()
        x[below, 2] = GROUND_Z_M
        x[below, 3:6] = 0.0
    return x


@dataclass(frozen=True)
class FlightFigures:
    min_separation_m: float  # +inf with fewer than two drones
    min_separation_pair: tuple[int, int]  # (-1, -1) with fewer than two drones
    min_separation_t_s: float
    min_zone_clearance_m: float | None  # None without zones
    min_fence_clearance_m: float | None  # None without a fence
    tracking_median_m: float
    tracking_p95_m: float
    tracking_max_m: float
    tracking_max_drone: int
    tracking_max_t_s: float
    keyframe_errors_m: tuple[tuple[str, float, float], ...]  # (formation, t_s, max error m)


def flight_figures(
    flight: SimulatedFlight,
    trajectory: ShowTrajectory,
    zones: tuple[CylinderZone, ...],
    fence: Fence | None,
) -> FlightFigures:
    separation, pair, t_sep = min_separation_continuous(
        flight.times_s, flight.positions_m, flight.velocities_mps
    )
    points = flight.positions_m.reshape(-1, 3)
    airborne = points[:, 2] > 0.05
    zone = (
        float(min(zone_clearance(z, points[airborne]).min(initial=np.inf) for z in zones))
        if zones
        else None
    )
    fence_m = (
        float(fence_clearance(fence, points[airborne]).min(initial=np.inf))
        if fence is not None
        else None
    )
    error = np.linalg.norm(flight.positions_m - flight.planned_m, axis=2)  # (n, m)
    worst = np.unravel_index(int(np.argmax(error)), error.shape)
    keyframes = []
    for segment in trajectory.segments:
        if segment.kind not in ("transition", "takeoff", "landing"):
            continue
        t_end = float(trajectory.times_s[segment.stop])
        k = int(np.argmin(np.abs(flight.times_s - t_end)))
        keyframes.append((str(segment.target), t_end, float(error[:, k].max())))
    return FlightFigures(
        min_separation_m=separation,
        min_separation_pair=pair,
        min_separation_t_s=t_sep,
        min_zone_clearance_m=zone,
        min_fence_clearance_m=fence_m,
        tracking_median_m=float(np.median(error)),
        tracking_p95_m=float(np.percentile(error, 95)),
        tracking_max_m=float(error[worst]),
        tracking_max_drone=int(worst[0]),
        tracking_max_t_s=float(flight.times_s[worst[1]]),
        keyframe_errors_m=tuple(keyframes),
    )


def min_separation_continuous(
    times_s: np.ndarray, positions_m: np.ndarray, velocities_mps: np.ndarray
) -> tuple[float, tuple[int, int], float]:
    """Smallest centre distance over the whole flight, exact for the per-interval quadratic
    through both samples with the starting velocity: (distance m, (i, j), t_s).

    Candidates per interval are the pairs within d* + s_max h at its start, d* the smallest
    distance at any sample and s_max the largest relative speed: no pair farther apart can
    come closer than d* within the interval.
    """
    n, m = positions_m.shape[0], positions_m.shape[1]
    if n < 2 or m < 2:
        return float("inf"), (-1, -1), float("nan")
    h = np.diff(times_s)
    speeds = np.linalg.norm(velocities_mps, axis=2)
    relative_speed = 2.0 * float(speeds.max())
    best, best_pair, best_t = np.inf, (-1, -1), float("nan")
    for k in range(m):  # the smallest distance at the samples first
        tree = cKDTree(positions_m[:, k])
        d, j = tree.query(positions_m[:, k], k=2)
        i = int(np.argmin(d[:, 1]))
        if d[i, 1] < best:
            best, best_pair, best_t = float(d[i, 1]), (i, int(j[i, 1])), float(times_s[k])
    for k in range(m - 1):
        radius = best + relative_speed * h[k]
        pairs = cKDTree(positions_m[:, k]).query_pairs(radius, output_type="ndarray")
        if len(pairs) == 0:
            continue
        a_idx, b_idx = pairs[:, 0], pairs[:, 1]
        p0 = positions_m[a_idx, k] - positions_m[b_idx, k]
        p1 = positions_m[a_idx, k + 1] - positions_m[b_idx, k + 1]
        v0 = velocities_mps[a_idx, k] - velocities_mps[b_idx, k]
        # r(s) = p0 + v0 h s + (p1 - p0 - v0 h) s^2 passes through both samples.
        linear = v0 * h[k]
        quadratic = p1 - p0 - linear
        d2, s = squared_distance_min(p0, linear, quadratic)
        q = int(np.argmin(d2))
        if np.sqrt(d2[q]) < best:
            best = float(np.sqrt(d2[q]))
            best_pair = (int(min(a_idx[q], b_idx[q])), int(max(a_idx[q], b_idx[q])))
            best_t = float(times_s[k] + s[q] * h[k])
    return best, best_pair, best_t
