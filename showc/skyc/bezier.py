"""Piecewise Bézier trajectories, the form a `.skyc` gives a drone's path.

Frame: whatever frame the control points are in (the `.skyc` show frame, NWU rotated by its
orientation, which is showc's show frame with heading = that orientation; see
`showc.skyc.convert`). Segment i runs from times_s[i] to times_s[i + 1] as a cubic Bézier
curve with control points controls_m[i] (4, 3); linear and quadratic segments are stored
degree-elevated to cubic, which is exact. Before the first breakpoint the drone is at the
first point, after the last at the last point.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from showc.trajectory import ShowTrajectory


@dataclass(frozen=True)
class BezierTrajectory:
    times_s: np.ndarray  # (S+1,) non-decreasing breakpoints, seconds from show start
    controls_m: np.ndarray  # (S, 4, 3) cubic control points per segment, metres

    @property
    def start_s(self) -> float:
        return float(self.times_s[0])

    @property
    def end_s(self) -> float:
        return float(self.times_s[-1])

    def _locate(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Segment index, parameter u in [0, 1] and segment duration for each time."""
        t = np.asarray(t_s, dtype=float)
        segments = len(self.controls_m)
        k = np.clip(np.searchsorted(self.times_s, t, side="right") - 1, 0, segments - 1)
        t0, t1 = self.times_s[k], self.times_s[k + 1]
        h = t1 - t0
        u = np.where(h > 0, (t - t0) / np.where(h > 0, h, 1.0), 1.0)
        return k, np.clip(u, 0.0, 1.0), h

    def position(self, t_s: np.ndarray) -> np.ndarray:
        """Positions (len(t), 3) at times t_s (clamped to the trajectory's span)."""
        k, u, _ = self._locate(t_s)
        c = self.controls_m[k]
        u1 = (1.0 - u)[:, None]
        uu = u[:, None]
        return (
            u1**3 * c[:, 0]
            + 3.0 * u1**2 * uu * c[:, 1]
            + 3.0 * u1 * uu**2 * c[:, 2]
            + uu**3 * c[:, 3]
        )

    def velocity(self, t_s: np.ndarray) -> np.ndarray:
        """Velocities (len(t), 3), from the right at breakpoints; zero outside the span."""
        t = np.asarray(t_s, dtype=float)
        k, u, h = self._locate(t)
        c = self.controls_m[k]
        d = np.diff(c, axis=1)  # (m, 3, 3)
        u1 = (1.0 - u)[:, None]
        uu = u[:, None]
        du = 3.0 * (u1**2 * d[:, 0] + 2.0 * u1 * uu * d[:, 1] + uu**2 * d[:, 2])
        rate = np.where(h > 0, 1.0 / np.where(h > 0, h, 1.0), 0.0)[:, None]
        inside = ((t >= self.times_s[0]) & (t < self.times_s[-1]))[:, None]
        return np.where(inside, du * rate, 0.0)

    def max_second_derivative(self) -> np.ndarray:
        """An upper bound on |p''| per segment (S,): a cubic Bézier's second derivative is
        the linear Bézier of 6 Δ²P / h², so its norm is at most the larger end's."""
        d2 = self.controls_m[:, 2:] - 2.0 * self.controls_m[:, 1:-1] + self.controls_m[:, :-2]
        h = np.diff(self.times_s)
        norms = np.linalg.norm(d2, axis=2).max(axis=1)
        return np.where(h > 0, 6.0 * norms / np.where(h > 0, h, 1.0) ** 2, 0.0)


def elevate(points_m: list[np.ndarray]) -> np.ndarray:
    """Control points of a linear (2), quadratic (3) or cubic (4) Bézier as a cubic (4, 3)."""
    if len(points_m) == 2:
        p0, p1 = points_m
        return np.array([p0, p0 + (p1 - p0) / 3.0, p0 + 2.0 * (p1 - p0) / 3.0, p1])
    if len(points_m) == 3:
        q0, q1, q2 = points_m
        return np.array([q0, q0 + 2.0 * (q1 - q0) / 3.0, q2 + 2.0 * (q1 - q2) / 3.0, q2])
    if len(points_m) == 4:
        return np.array(points_m, dtype=float)
    raise ValueError(f"a Bézier segment of {len(points_m)} control points")


def from_zoh(trajectory: ShowTrajectory, drone: int) -> tuple[BezierTrajectory, np.ndarray]:
    """One drone of a ZOH plan exactly as Bézier segments: each run of steps with one
    acceleration is one quadratic in time, hence one quadratic Bézier (Q0 = p_i,
    Q1 = p_i + v_i H / 2, Q2 = p_j), stored degree-elevated. Returns the trajectory and the
    quadratic control points (S, 3, 3), which is what a `.skyc` stores."""
    t = trajectory.times_s
    p = trajectory.positions_m[drone]
    v = trajectory.velocities_mps[drone]
    a = trajectory.accelerations_mps2[drone]
    steps = len(t) - 1
    # a run ends where the acceleration changes (bit for bit: the plan holds it exactly)
    if steps:
        change = np.flatnonzero(np.any(a[1:] != a[:-1], axis=1)) + 1
        bounds = np.concatenate([[0], change, [steps]])
    else:
        bounds = np.array([0, 0])
    i, j = bounds[:-1], bounds[1:]
    span = (t[j] - t[i])[:, None]
    quadratic = np.stack([p[i], p[i] + v[i] * span / 2.0, p[j]], axis=1)
    cubic = (
        np.stack([elevate(list(q)) for q in quadratic]) if len(quadratic) else np.zeros((0, 4, 3))
    )
    return BezierTrajectory(t[bounds].astype(float), cubic), quadratic


@dataclass(frozen=True)
class ZohFit:
    positions_m: np.ndarray  # (n, K+1, 3)
    velocities_mps: np.ndarray  # (n, K+1, 3)
    accelerations_mps2: np.ndarray  # (n, K, 3)
    deviation_bound_m: np.ndarray  # (n,) sup over the show of |ZOH path - Bézier path|


def fit_zoh(curves: list[BezierTrajectory], times_s: np.ndarray, subdivisions: int = 8) -> ZohFit:
    """The zero-order-hold double-integrator path that follows each Bézier trajectory on the
    sample grid times_s (K+1,), and a bound on how far it strays between samples.

    Per step the one acceleration minimises |p_{k+1} - P(t_{k+1})|² + |h (v_{k+1} - P'(t_{k+1}))|²
    (position and velocity error weighted alike); it is exact wherever the curve is itself a
    quadratic over the step (a showc export), and the error does not accumulate (the
    error map has eigenvalues 0 and 0.6).

    The bound: |e| is measured at `subdivisions` points per step and at every breakpoint of
    the curve, and between two such points a function with |e''| <= M strays at most
    M δ² / 8 from the chord of its end values, M = max |P''| + max |a|.
    """
    t = np.asarray(times_s, dtype=float)
    n, samples = len(curves), len(t)
    target_p = np.stack([c.position(t) for c in curves])  # (n, K+1, 3)
    target_v = np.stack([c.velocity(t) for c in curves])
    p = np.empty_like(target_p)
    v = np.empty_like(target_v)
    a = np.zeros((n, max(samples - 1, 0), 3))
    p[:, 0], v[:, 0] = target_p[:, 0], target_v[:, 0]
    h_all = np.diff(t)
    for k in range(samples - 1):
        h = h_all[k]
        if h <= 0:
            p[:, k + 1], v[:, k + 1] = p[:, k], v[:, k]
            continue
        rp = p[:, k] + v[:, k] * h - target_p[:, k + 1]
        rv = h * (v[:, k] - target_v[:, k + 1])
        u = -(rp + 2.0 * rv) / 5.0  # u = a h² / 2, the minimiser with equal weights
        a[:, k] = 2.0 * u / (h * h)
        p[:, k + 1] = p[:, k] + v[:, k] * h + u
        v[:, k + 1] = v[:, k] + a[:, k] * h
    bounds = np.zeros(n)
    if samples > 1:
        fractions = np.arange(subdivisions + 1) / subdivisions
        for i, curve in enumerate(curves):
            dense = (t[:-1, None] + h_all[:, None] * fractions[None, :]).ravel()
            inner = curve.times_s[(curve.times_s > t[0]) & (curve.times_s < t[-1])]
            probe = np.unique(np.concatenate([dense, inner]))
            step = np.clip(np.searchsorted(t, probe, side="right") - 1, 0, samples - 2)
            tau = (probe - t[step])[:, None]
            zoh = p[i, step] + v[i, step] * tau + 0.5 * a[i, step] * tau * tau
            error = np.linalg.norm(zoh - curve.position(probe), axis=1)
            gap = float(np.diff(probe).max(initial=0.0))
            curvature = float(curve.max_second_derivative().max(initial=0.0))
            accel = float(np.linalg.norm(a[i], axis=1).max(initial=0.0))
            bounds[i] = float(error.max()) + (curvature + accel) * gap * gap / 8.0
    return ZohFit(p, v, a, bounds)
