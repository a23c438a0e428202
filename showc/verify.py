"""Independent continuous-time verification of a planned show.

Nothing here comes from the planner: the checks read only the resolved `Show` and the sampled
`ShowTrajectory`, and use the fact that under zero-order-hold acceleration every drone flies
p(tau) = p_k + v_k tau + a_k tau^2 / 2 over interval k, so the trajectory is known exactly
between samples:

- separation: a neighbour search per interval (never all pairs), then for every candidate pair
  the exact minimum of its squared distance, a quartic in tau, from the real roots of its cubic
  derivative;
- no-fly cylinders (the horizontal squared distance is a quartic too, the height band handled
  exactly), geofence edges and ceiling (quadratics);
- speed (velocity is linear in an interval: its extremes are at the samples), acceleration,
  altitude (z is a quadratic: its extreme is checked exactly), the ground in takeoff/descent;
- terminal formation error at the end of every segment, with its own nearest-neighbour matching;
- the samples themselves are consistent with ZOH integration.

Tolerances: limits are met when value <= limit * (1 + LIMIT_REL_TOL); clearances (zones,
fence, ground) when >= -CLEARANCE_TOL_M; terminal error when <= TERMINAL_TOL_M.
Each violating drone (pair, or drone and zone) is reported once per kind, at its worst moment;
terminal errors once per drone and keyframe.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from showc.legs import MissionLegs, Motion, mission_motion
from showc.names import drone_name
from showc.show.model import CylinderZone, Show, zone_clearance
from showc.trajectory import Segment, ShowTrajectory

LIMIT_REL_TOL = 1e-6  # relative tolerance on speed, acceleration, altitude and separation limits
CLEARANCE_TOL_M = 1e-6  # absolute tolerance on zone, fence and ground clearance
DYNAMICS_TOL_M = 1e-6  # sample position mismatch against ZOH integration
DYNAMICS_TOL_MPS = 1e-6  # sample velocity mismatch against ZOH integration
TERMINAL_TOL_M = 1e-3  # largest accepted distance to a formation slot at a keyframe
MAX_VIOLATIONS = 1000  # violations kept (all are counted)
CHUNK_ELEMENTS = 1_000_000  # drone-intervals (or pair-intervals) processed at once: bounds memory
_BISECTIONS = 52  # halvings of a [0, 1] bracket: the root to double precision

KIND_ORDER = (
    "dynamics",
    "separation",
    "no_fly_zone",
    "geofence",
    "speed_xy",
    "speed_up",
    "speed_down",
    "accel",
    "altitude_min",
    "altitude_max",
    "ground",
    "terminal",
)


def _drone(i: int | np.integer) -> str:
    return drone_name(int(i))


@dataclass(frozen=True)
class Violation:
    kind: str  # one of KIND_ORDER
    drones: tuple[int, ...]  # 0-based indices
    t_s: float
    value: float
    limit: float
    message: str

    def to_report(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "drones": [_drone(i) for i in self.drones],
            "t_s": _json(self.t_s),
            "value": _json(self.value),
            "limit": _json(self.limit),
            "message": self.message,
        }


@dataclass(frozen=True)
class Verification:
    passed: bool
    min_separation_m: float  # inf with fewer than two drones
    min_separation_drones: tuple[int, int]
    min_separation_t_s: float
    min_obstacle_clearance_m: float | None  # None when the show has no no-fly zones
    min_fence_clearance_m: float | None  # None when the show has no geofence
    max_speed_xy_mps: float
    max_speed_up_mps: float
    max_speed_down_mps: float
    max_accel_mps2: float
    min_altitude_m: float  # in flight: outside takeoff and descent segments
    max_altitude_m: float
    terminal_error_max_m: float
    terminal_error_mean_m: float
    keyframes: list[dict[str, Any]]
    violations: list[Violation]  # in time order, the first MAX_VIOLATIONS
    violation_count: int
    pairs_checked: int  # candidate pair-intervals whose exact minimum was computed
    violation_counts: dict[str, int] = field(default_factory=dict)  # per kind

    def to_report(self) -> dict[str, Any]:
        """JSON-ready figures (NaN and infinities become None)."""
        i, j = self.min_separation_drones
        return {
            "passed": self.passed,
            "min_separation_m": _json(self.min_separation_m),
            "min_separation_at": {
                "drones": [_drone(i), _drone(j)] if i != j else [],
                "t_s": _json(self.min_separation_t_s),
            },
            "min_obstacle_clearance_m": _json(self.min_obstacle_clearance_m),
            "min_fence_clearance_m": _json(self.min_fence_clearance_m),
            "max_speed_xy_mps": _json(self.max_speed_xy_mps),
            "max_speed_up_mps": _json(self.max_speed_up_mps),
            "max_speed_down_mps": _json(self.max_speed_down_mps),
            "max_accel_mps2": _json(self.max_accel_mps2),
            "min_altitude_m": _json(self.min_altitude_m),
            "max_altitude_m": _json(self.max_altitude_m),
            "terminal_error_max_m": _json(self.terminal_error_max_m),
            "terminal_error_mean_m": _json(self.terminal_error_mean_m),
            "keyframes": [
                {key: _json(value) for key, value in frame.items()} for frame in self.keyframes
            ],
            "pairs_checked": self.pairs_checked,
            "violation_count": self.violation_count,
            "violation_counts": dict(self.violation_counts),
            "violations": [v.to_report() for v in self.violations],
            "tolerances": {
                "limit_rel": LIMIT_REL_TOL,
                "clearance_m": CLEARANCE_TOL_M,
                "terminal_m": TERMINAL_TOL_M,
                "dynamics_m": DYNAMICS_TOL_M,
            },
        }

    def failure_message(self) -> str:
        """One line per violated kind: its count and its worst case (from the kept violations)."""
        if self.passed:
            return "verification passed"
        lines = [
            f"verification failed: {self.violation_count} violation(s) ("
            + ", ".join(f"{kind} {count}" for kind, count in self.violation_counts.items())
            + ")"
        ]
        for kind in KIND_ORDER:
            found = [v for v in self.violations if v.kind == kind]
            if found:
                worst = max(found, key=_severity)
                more = self.violation_counts.get(kind, len(found)) - 1
                lines.append(worst.message + (f" ({more} more like it)" if more > 0 else ""))
        return "\n".join(lines)


def _severity(v: Violation) -> float:
    if v.kind in ("no_fly_zone", "geofence", "ground"):
        return v.limit - v.value
    if v.kind in ("separation", "altitude_min"):
        return (v.limit - v.value) / max(abs(v.limit), 1e-9)
    return (v.value - v.limit) / max(abs(v.limit), 1e-9)


def _json(value: Any) -> Any:
    if value is None or isinstance(value, bool | int | str):
        return value
    number = float(value)
    return number if math.isfinite(number) else None


# ---------------------------------------------------------------------------------------------
# Exact extremes of |r(s)|^2 for r(s) = a + b s + c s^2, s in [0, 1], vectorized over rows.


def _quadratic_roots(q2: np.ndarray, q1: np.ndarray, q0: np.ndarray) -> np.ndarray:
    """Real roots of q2 s^2 + q1 s + q0 (any of the coefficients may vanish), (m, 2), NaN if absent."""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        disc = q1 * q1 - 4.0 * q2 * q0
        sq = np.sqrt(np.where(disc >= 0.0, disc, np.nan))
        # the stable form: no cancellation between q1 and the square root
        q = -0.5 * (q1 + np.where(q1 >= 0.0, sq, -sq))
        r1 = q / q2
        r2 = q0 / q
    roots = np.stack([r1, r2], axis=-1)
    return np.where(np.isfinite(roots), roots, np.nan)


def _in_unit(s: np.ndarray) -> np.ndarray:
    """s where it lies in [0, 1], else NaN."""
    return np.where((s >= 0.0) & (s <= 1.0), s, np.nan)


def _eval(a: np.ndarray, b: np.ndarray, c: np.ndarray, s: np.ndarray) -> np.ndarray:
    """r(s) for rows (m, d) and parameters s (m, p): (m, p, d)."""
    s = s[..., None]
    return a[:, None, :] + s * (b[:, None, :] + s * c[:, None, :])


def _dots(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, ...]:
    """Row-wise a.a, a.b, a.c, b.b, b.c, c.c, each (m,)."""
    return tuple(
        np.einsum("ij,ij->i", x, y) for x, y in ((a, a), (a, b), (a, c), (b, b), (b, c), (c, c))
    )


def _horner(coefficients: tuple[np.ndarray, ...], s: np.ndarray) -> np.ndarray:
    """sum_k coefficients[k] s^k for rows (m,) of coefficients and points s (m, p)."""
    value = np.broadcast_to(coefficients[-1][:, None], s.shape)
    for coefficient in coefficients[-2::-1]:
        value = value * s + coefficient[:, None]
    return value


def _squared_norm_minima(
    a: np.ndarray, b: np.ndarray, c: np.ndarray, dots: tuple[np.ndarray, ...] | None = None
) -> np.ndarray:
    """Points of [0, 1] that include every local minimum of f(s) = |a + b s + c s^2|^2.

    f' / 2 = g(s) = r(s) . r'(s) is a cubic; its critical points (roots of the quadratic g')
    cut [0, 1] into at most three monotone pieces, and a piece where g rises through zero holds
    one local minimum of f, found by bisection. Returns (m, 5): the two cut points and the three
    piece roots, NaN where absent. `dots`: _dots(a, b, c) when already computed.
    """
    m = a.shape[0]
    _, ab, ac, bb, bc, cc = dots if dots is not None else _dots(a, b, c)
    g = (ab, bb + 2.0 * ac, 3.0 * bc, 2.0 * cc)  # g(s) = g0 + g1 s + g2 s^2 + g3 s^3
    cuts = _in_unit(_quadratic_roots(3.0 * g[3], 2.0 * g[2], g[1]))
    edges = np.sort(
        np.concatenate(
            [np.zeros((m, 1)), np.where(np.isnan(cuts), 1.0, cuts), np.ones((m, 1))], axis=1
        ),
        axis=1,
    )
    g_edges = _horner(g, edges)  # (m, 4)
    roots = np.full((m, 3), np.nan)
    rising_row, piece = np.nonzero((g_edges[:, :3] < 0.0) & (g_edges[:, 1:] > 0.0))
    if len(rising_row):
        coefficients = tuple(x[rising_row] for x in g)
        left, right = edges[rising_row, piece], edges[rising_row, piece + 1]
        for _ in range(_BISECTIONS):
            mid = 0.5 * (left + right)
            below = _horner(coefficients, mid[:, None])[:, 0] < 0.0
            left = np.where(below, mid, left)
            right = np.where(below, right, mid)
        roots[rising_row, piece] = 0.5 * (left + right)
    return np.concatenate([cuts, roots], axis=1)


def squared_distance_min(
    a: np.ndarray, b: np.ndarray, c: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Exact minimum over s in [0, 1] of |a + b s + c s^2|^2 and where it is: (m,), (m,)."""
    m = len(a)
    dots = _dots(a, b, c)
    points = np.concatenate(
        [np.zeros((m, 1)), np.ones((m, 1)), _squared_norm_minima(a, b, c, dots)], axis=1
    )
    points = np.where(np.isnan(points), 0.0, points)
    aa, ab, ac, bb, bc, cc = dots
    values = _horner((aa, 2.0 * ab, bb + 2.0 * ac, 2.0 * bc, cc), points)
    s = points[np.arange(m), np.argmin(values, axis=1)]
    # the value itself from the vector form: no cancellation when the pair nearly touches
    r = a + s[:, None] * (b + s[:, None] * c)
    return np.einsum("ij,ij->i", r, r), s


# ---------------------------------------------------------------------------------------------
# Bookkeeping


def _chunks(total: int, per_item: int) -> Iterator[slice]:
    """Slices of range(total) with about CHUNK_ELEMENTS / per_item items each."""
    step = max(1, CHUNK_ELEMENTS // max(per_item, 1))
    for start in range(0, total, step):
        yield slice(start, min(total, start + step))


class _WorstPerDrone:
    """The worst value per drone (largest `value`) and the time it occurs."""

    def __init__(self, n: int) -> None:
        self.value = np.full(n, -np.inf)
        self.t_s = np.full(n, np.nan)

    def update(self, value: np.ndarray, t_s: np.ndarray, bad: np.ndarray) -> None:
        """value, t_s, bad: (n, c) for a chunk; only `bad` entries are candidates."""
        masked = np.where(bad, value, -np.inf)
        best = np.argmax(masked, axis=1)
        rows = np.arange(masked.shape[0])
        worst = masked[rows, best]
        better = worst > self.value
        self.value[better] = worst[better]
        self.t_s[better] = t_s[rows, best][better]

    def drones(self) -> np.ndarray:
        return np.flatnonzero(np.isfinite(self.value))


@dataclass
class _Context:
    show: Show
    traj: ShowTrajectory
    h_s: np.ndarray  # (K,) interval lengths
    segment_of_interval: np.ndarray  # (K,) index into traj.segments, -1 if none
    violations: list[Violation] = field(default_factory=list)

    def where(self, t_s: float) -> str:
        """The segment a time falls in, for messages."""
        times = self.traj.times_s
        k = int(
            np.clip(np.searchsorted(times, t_s, side="right") - 1, 0, max(len(self.h_s) - 1, 0))
        )
        if len(self.segment_of_interval) and self.segment_of_interval[k] >= 0:
            return f" ({self.traj.segments[self.segment_of_interval[k]].label})"
        return ""

    def add(
        self,
        kind: str,
        drones: tuple[int, ...],
        t_s: float,
        value: float,
        limit: float,
        message: str,
    ) -> None:
        self.violations.append(
            Violation(kind, drones, float(t_s), float(value), float(limit), message)
        )


# ---------------------------------------------------------------------------------------------
# The checks


def _check_dynamics(ctx: _Context) -> None:
    traj = ctx.traj
    n, samples = traj.positions_m.shape[:2]
    worst_p, worst_v = _WorstPerDrone(n), _WorstPerDrone(n)
    for part in _chunks(samples - 1, n):
        h = ctx.h_s[part][None, :, None]
        p0, v0 = traj.positions_m[:, part], traj.velocities_mps[:, part]
        a = traj.accelerations_mps2[:, part]
        stop = slice(part.start + 1, part.stop + 1)
        dp = np.linalg.norm(traj.positions_m[:, stop] - (p0 + v0 * h + 0.5 * a * h * h), axis=2)
        dv = np.linalg.norm(traj.velocities_mps[:, stop] - (v0 + a * h), axis=2)
        t = np.broadcast_to(traj.times_s[stop][None, :], dp.shape)
        worst_p.update(dp, t, dp > DYNAMICS_TOL_M)
        worst_v.update(dv, t, dv > DYNAMICS_TOL_MPS)
    for i in worst_p.drones():
        t = worst_p.t_s[i]
        ctx.add(
            "dynamics",
            (int(i),),
            t,
            worst_p.value[i],
            DYNAMICS_TOL_M,
            f"{_drone(i)}: the sample at t = {t:.2f} s{ctx.where(t)} is {worst_p.value[i]:.3g} m "
            "from where its previous state and acceleration put it; the trajectory is not a "
            "ZOH integration (a planner or file bug: re-plan the show)",
        )
    for i in worst_v.drones():
        if np.isfinite(worst_p.value[i]):
            continue  # one dynamics message per drone is enough
        t = worst_v.t_s[i]
        ctx.add(
            "dynamics",
            (int(i),),
            t,
            worst_v.value[i],
            DYNAMICS_TOL_MPS,
            f"{_drone(i)}: the velocity at t = {t:.2f} s{ctx.where(t)} is {worst_v.value[i]:.3g} m/s "
            "off its ZOH integration (a planner or file bug: re-plan the show)",
        )


@dataclass
class _Separation:
    min_m: float
    drones: tuple[int, int]
    t_s: float
    pairs_checked: int


def _nearest_pair(positions_m: np.ndarray) -> float:
    """Smallest centre distance among drones at one sample (inf for fewer than two)."""
    if len(positions_m) < 2:
        return math.inf
    distances, _ = cKDTree(positions_m).query(positions_m, k=2)
    return float(distances[:, 1].min())


def _candidate_pairs(
    p: np.ndarray, reach: np.ndarray, typical_reach_m: float, distance_m: float
) -> np.ndarray:
    """Pairs (m, 2), i < j, that may come within distance_m: |p_i - p_j| <= d + reach_i + reach_j.

    One fast drone must not widen the search for all: drones that can move much farther than
    the typical one get a ball query of their own, the rest share one radius.
    """
    slack = 1.0 + 1e-9  # never lose a pair exactly at the radius to rounding
    fast = reach > max(2.0 * typical_reach_m, 0.25 * distance_m)
    slow_reach = float(reach[~fast].max(initial=0.0))
    tree = cKDTree(p, balanced_tree=False, compact_nodes=False)  # faster to build, same answer
    pairs = tree.query_pairs((distance_m + 2.0 * slow_reach) * slack, output_type="ndarray")
    if not fast.any():
        return pairs
    fast_index = np.flatnonzero(fast)
    balls = tree.query_ball_point(
        p[fast_index], (distance_m + reach[fast_index] + reach.max()) * slack
    )
    sizes = np.fromiter((len(ball) for ball in balls), dtype=np.intp, count=len(balls))
    others = np.concatenate([np.asarray(ball, dtype=np.intp) for ball in balls])
    centres = np.repeat(fast_index, sizes)
    extra = np.stack([np.minimum(centres, others), np.maximum(centres, others)], axis=1)
    extra = extra[extra[:, 0] != extra[:, 1]]
    return np.unique(np.concatenate([pairs.reshape(-1, 2), extra]), axis=0)


def _check_separation(ctx: _Context) -> _Separation:
    """Exact continuous-time minimum distance over every pair-interval that can matter.

    A pair-interval can matter when its minimum could fall below max(safety, best so far): at
    sample k the pair is then within that plus both drones' largest displacement in the
    interval, |v| h + |a| h^2 / 2. Candidates are gathered over many intervals and solved
    together, so the quartic work is vectorized and the per-interval cost is the tree only.
    """
    traj, show = ctx.traj, ctx.show
    n = traj.n_drones
    safety = show.safety_distance_m
    result = _Separation(math.inf, (0, 0), math.nan, 0)
    if n < 2:
        return result
    intervals = len(ctx.h_s)
    # an upper bound on the minimum to start from: the closest pair at a few samples
    probes = {
        0,
        len(traj.times_s) - 1,
        *(s.stop for s in traj.segments if s.stop < len(traj.times_s)),
    }
    best = min(_nearest_pair(traj.positions_m[:, k]) for k in probes)
    worst_pairs: dict[tuple[int, int], tuple[float, float]] = {}
    # candidates waiting to be solved: drone i, drone j, interval k, and the relative motion
    # r(s) = d0 + d1 s + d2 s^2 over s in [0, 1], (m, 3) each
    pending: list[tuple[np.ndarray, ...]] = []
    pending_count = 0

    def solve() -> None:
        nonlocal best, pending_count
        if not pending:
            return
        i, j, k, d0, d1, d2 = (np.concatenate(column) for column in zip(*pending, strict=True))
        pending.clear()
        pending_count = 0
        squared, s = squared_distance_min(d0, d1, d2)
        result.pairs_checked += len(i)
        distance = np.sqrt(squared)
        t = traj.times_s[k] + s * ctx.h_s[k]
        at = int(np.argmin(distance))
        if distance[at] < result.min_m:
            result.min_m = float(distance[at])
            result.drones = (int(i[at]), int(j[at]))
            result.t_s = float(t[at])
        best = min(best, result.min_m)
        bad = np.flatnonzero(distance < safety * (1.0 - LIMIT_REL_TOL))
        bad = bad[np.argsort(distance[bad], kind="stable")]
        # the worst pair-interval of each pair in this chunk, then merged across chunks
        _, first = np.unique(i[bad] * n + j[bad], return_index=True)
        for b in bad[first]:
            key = (int(i[b]), int(j[b]))
            if key not in worst_pairs or distance[b] < worst_pairs[key][0]:
                worst_pairs[key] = (float(distance[b]), float(t[b]))

    previous_still: np.ndarray | None = None
    block = max(1, CHUNK_ELEMENTS // (8 * n))
    for k in range(intervals):
        if k % block == 0:
            # interval-major copies of the next block (c, n, 3): one strided read per drone,
            # and the gathers below read from a small contiguous array
            part = slice(k, min(intervals, k + block))
            p_block, v_block, a_block = (
                np.ascontiguousarray(x[:, part].transpose(1, 0, 2))
                for x in (traj.positions_m, traj.velocities_mps, traj.accelerations_mps2)
            )
            h_block = ctx.h_s[part][:, None]
            # how far each drone can get from its sample within the interval (c, n)
            reach_block = (
                np.linalg.norm(v_block, axis=2) * h_block
                + 0.5 * np.linalg.norm(a_block, axis=2) * h_block**2
            )
            median_block = np.median(reach_block, axis=1)
        h = float(ctx.h_s[k])
        p, v, a = p_block[k % block], v_block[k % block], a_block[k % block]
        reach = reach_block[k % block]
        still = not reach.any()
        if still and previous_still is not None and np.array_equal(previous_still, p):
            continue  # a hold repeats the interval just checked
        previous_still = p if still else None
        pairs = _candidate_pairs(p, reach, float(median_block[k % block]), max(safety, best))
        if len(pairs) == 0:
            continue
        i, j = pairs[:, 0], pairs[:, 1]
        d0 = p[j] - p[i]
        # the per-pair bound is tighter than the tree's radius when one drone is much faster
        gap = np.sqrt(np.einsum("ij,ij->i", d0, d0)) - reach[i] - reach[j]
        keep = np.flatnonzero(gap <= max(safety, best) * (1.0 + 1e-9))
        if len(keep) == 0:
            continue
        i, j, d0 = i[keep], j[keep], d0[keep]
        pending.append(
            (i, j, np.full(len(i), k), d0, (v[j] - v[i]) * h, (0.5 * h * h) * (a[j] - a[i]))
        )
        pending_count += len(i)
        if pending_count >= CHUNK_ELEMENTS // 8:
            solve()
    solve()
    for (first, second), (distance, t) in worst_pairs.items():
        ctx.add(
            "separation",
            (first, second),
            t,
            distance,
            safety,
            f"{_drone(first)} and {_drone(second)} come within {distance:.3f} m of each other at "
            f"t = {t:.2f} s{ctx.where(t)}; the safety distance is {safety:g} m: lengthen the "
            "transition or increase the formation spacing",
        )
    return result


def _interval_states(traj: ShowTrajectory, part: slice, h_s: np.ndarray):
    """Positions, velocities, accelerations (n, c, 3) at the start of intervals `part`, and h (1, c, 1)."""
    return (
        traj.positions_m[:, part],
        traj.velocities_mps[:, part],
        traj.accelerations_mps2[:, part],
        h_s[part][None, :, None],
    )


def _quadratic_min(q0: np.ndarray, q1: np.ndarray, q2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact minimum over s in [0, 1] of q0 + q1 s + q2 s^2 (elementwise) and where it is."""
    end = q0 + q1 + q2
    with np.errstate(divide="ignore", invalid="ignore"):
        vertex_s = np.where(q2 > 0.0, -q1 / (2.0 * q2), np.nan)
    vertex_s = np.where((vertex_s > 0.0) & (vertex_s < 1.0), vertex_s, np.nan)
    vertex = np.where(np.isnan(vertex_s), np.inf, q0 + vertex_s * (q1 + vertex_s * q2))
    value = np.minimum(np.minimum(q0, end), vertex)
    where = np.where(vertex <= np.minimum(q0, end), vertex_s, np.where(end < q0, 1.0, 0.0))
    return value, where


@dataclass
class _ExtremeFigures:
    """The fleet's extreme speeds, acceleration and altitudes as flown by the plan (the
    verifier's figures, compared with the show's `Limits`)."""

    max_speed_xy_mps: float = 0.0
    max_speed_up_mps: float = 0.0
    max_speed_down_mps: float = 0.0
    max_accel_mps2: float = 0.0
    min_altitude_m: float = math.inf
    max_altitude_m: float = -math.inf


def _over(value: np.ndarray, limit: float) -> np.ndarray:
    return value > limit * (1.0 + LIMIT_REL_TOL)


def _check_limits(ctx: _Context) -> _ExtremeFigures:
    """Speeds at the samples (exact: velocity is linear in an interval), acceleration per interval."""
    traj, limits = ctx.traj, ctx.show.limits
    n, samples = traj.velocities_mps.shape[:2]
    out = _ExtremeFigures()
    worst = {kind: _WorstPerDrone(n) for kind in ("speed_xy", "speed_up", "speed_down", "accel")}
    for part in _chunks(samples, n):
        v = traj.velocities_mps[:, part]
        t = np.broadcast_to(traj.times_s[part][None, :], v.shape[:2])
        speed_xy = np.linalg.norm(v[..., :2], axis=2)
        up, down = v[..., 2], -v[..., 2]
        out.max_speed_xy_mps = max(out.max_speed_xy_mps, float(speed_xy.max()))
        out.max_speed_up_mps = max(out.max_speed_up_mps, float(up.max()))
        out.max_speed_down_mps = max(out.max_speed_down_mps, float(down.max()))
        worst["speed_xy"].update(speed_xy, t, _over(speed_xy, limits.max_speed_xy_mps))
        worst["speed_up"].update(up, t, _over(up, limits.max_speed_up_mps))
        worst["speed_down"].update(down, t, _over(down, limits.max_speed_down_mps))
    for part in _chunks(samples - 1, n):
        accel = np.linalg.norm(traj.accelerations_mps2[:, part], axis=2)
        t = np.broadcast_to(traj.times_s[part][None, :], accel.shape)
        out.max_accel_mps2 = max(out.max_accel_mps2, float(accel.max(initial=0.0)))
        worst["accel"].update(accel, t, _over(accel, limits.max_accel_mps2))
    texts = {
        "speed_xy": ("flies {v:.2f} m/s horizontally", limits.max_speed_xy_mps, "max_speed_xy_mps"),
        "speed_up": ("climbs at {v:.2f} m/s", limits.max_speed_up_mps, "max_speed_up_mps"),
        "speed_down": ("descends at {v:.2f} m/s", limits.max_speed_down_mps, "max_speed_down_mps"),
        "accel": ("accelerates at {v:.2f} m/s²", limits.max_accel_mps2, "max_accel_mps2"),
    }
    for kind, (what, limit, name) in texts.items():
        w = worst[kind]
        for i in w.drones():
            at, value = float(w.t_s[i]), float(w.value[i])
            ctx.add(
                kind,
                (int(i),),
                at,
                value,
                limit,
                f"{_drone(i)} {what.format(v=value)} at t = {at:.2f} s{ctx.where(at)}, above "
                f"{name} {limit:g}: lengthen the transition or raise the limit if the vehicle allows",
            )
    return out


def _interval_z_range(traj: ShowTrajectory, part: slice, h_s: np.ndarray) -> tuple[np.ndarray, ...]:
    """Exact min and max of z over intervals `part` (n, c) and their times."""
    p, v, a, h = _interval_states(traj, part, h_s)
    z0, z1, z2 = p[..., 2], v[..., 2] * h[..., 0], 0.5 * a[..., 2] * h[..., 0] ** 2
    low, low_s = _quadratic_min(z0, z1, z2)
    high, high_s = _quadratic_min(-z0, -z1, -z2)
    start = traj.times_s[part][None, :]
    return low, start + low_s * h[..., 0], -high, start + high_s * h[..., 0]


def _check_altitude(ctx: _Context, out: _ExtremeFigures) -> None:
    """Altitude limits in flight (outside takeoff and descent), the ground in takeoff and descent."""
    traj, limits = ctx.traj, ctx.show.limits
    n, intervals = traj.n_drones, len(ctx.h_s)
    kinds = [traj.segments[s].kind if s >= 0 else "flight" for s in ctx.segment_of_interval]
    in_flight = np.array([kind not in ("takeoff", "descent") for kind in kinds], dtype=bool)
    worst_low, worst_high, worst_ground = _WorstPerDrone(n), _WorstPerDrone(n), _WorstPerDrone(n)
    for part in _chunks(intervals, n):
        low, low_t, high, high_t = _interval_z_range(traj, part, ctx.h_s)
        flight = in_flight[part][None, :]
        if flight.any():
            out.min_altitude_m = min(out.min_altitude_m, float(np.where(flight, low, np.inf).min()))
            out.max_altitude_m = max(
                out.max_altitude_m, float(np.where(flight, high, -np.inf).max())
            )
        floor = limits.min_altitude_m * (1.0 - LIMIT_REL_TOL)
        worst_low.update(-low, low_t, flight & (low < floor))
        worst_high.update(high, high_t, flight & _over(high, limits.max_altitude_m))
        worst_ground.update(-low, low_t, ~flight & (low < -CLEARANCE_TOL_M))
    for i in worst_low.drones():
        t, z = float(worst_low.t_s[i]), -float(worst_low.value[i])
        ctx.add(
            "altitude_min",
            (int(i),),
            t,
            z,
            limits.min_altitude_m,
            f"{_drone(i)} is down at z = {z:.2f} m at t = {t:.2f} s{ctx.where(t)}, below "
            f"min_altitude_m {limits.min_altitude_m:g} in flight: raise the formations or "
            "lengthen the transition",
        )
    for i in worst_high.drones():
        t, z = float(worst_high.t_s[i]), float(worst_high.value[i])
        ctx.add(
            "altitude_max",
            (int(i),),
            t,
            z,
            limits.max_altitude_m,
            f"{_drone(i)} climbs to z = {z:.2f} m at t = {t:.2f} s{ctx.where(t)}, above "
            f"max_altitude_m {limits.max_altitude_m:g}: lower the formations or lengthen the transition",
        )
    for i in worst_ground.drones():
        t, z = float(worst_ground.t_s[i]), -float(worst_ground.value[i])
        ctx.add(
            "ground",
            (int(i),),
            t,
            z,
            0.0,
            f"{_drone(i)} goes below the ground to z = {z:.3f} m at t = {t:.2f} s{ctx.where(t)}: "
            "lengthen the takeoff or the descent",
        )


def _sample_min(values_of, total: int, n: int) -> float:
    """Minimum over all samples of a per-point function, chunked."""
    best = math.inf
    for part in _chunks(total, n):
        values = values_of(part)
        finite = values[np.isfinite(values)]
        if finite.size:
            best = min(best, float(finite.min()))
    return best


def _zone_clearance_exact(
    zone: CylinderZone, p: np.ndarray, v: np.ndarray, a: np.ndarray, h: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Exact minimum over the interval of the zone clearance, rows (m, 3) each: (m,), s (m,).

    Clearance is the horizontal distance to the cylinder wall while z is in the zone's band,
    +inf outside it. The minimum over the part of [0, 1] in the band lies at a local minimum of
    the horizontal quartic or at an edge of that part: 0, 1, or where z crosses z_min or z_max.
    """
    m = len(p)
    rel = p[:, :2] - zone.center_xy_m
    b, c = v[:, :2] * h, 0.5 * a[:, :2] * h * h
    z0, z1, z2 = p[:, 2], v[:, 2] * h[:, 0], 0.5 * a[:, 2] * h[:, 0] ** 2
    points = [np.zeros((m, 1)), np.ones((m, 1)), _squared_norm_minima(rel, b, c)]
    for level in (zone.z_min_m, zone.z_max_m):
        if math.isfinite(level):
            points.append(_in_unit(_quadratic_roots(z2, z1, z0 - level)))
    s = np.concatenate(points, axis=1)
    s = np.where(np.isnan(s), 0.0, s)
    r = _eval(rel, b, c, s)
    horizontal = np.sqrt(np.einsum("ijk,ijk->ij", r, r)) - zone.radius_m
    z = z0[:, None] + s * (z1[:, None] + s * z2[:, None])
    band = 1e-9 * max(1.0, abs(z0).max(initial=0.0))  # a crossing point counts as in the band
    in_band = (z >= zone.z_min_m - band) & (z <= zone.z_max_m + band)
    clearance = np.where(in_band, horizontal, np.inf)
    best = np.argmin(clearance, axis=1)
    rows = np.arange(m)
    return clearance[rows, best], s[rows, best]


def _check_zones(ctx: _Context) -> float | None:
    """Exact no-fly-zone clearance; drone-intervals that cannot reach the minimum are skipped."""
    traj, show = ctx.traj, ctx.show
    if not show.zones:
        return None
    n, intervals = traj.n_drones, len(ctx.h_s)
    overall = math.inf
    for zone in show.zones:
        # the minimum is at most the least finite clearance seen at a sample (or 0 for violations)
        at_samples = _sample_min(
            lambda part, zone=zone: zone_clearance(zone, traj.positions_m[:, part].reshape(-1, 3)),
            len(traj.times_s),
            n,
        )
        threshold = max(0.0, at_samples)
        worst = _WorstPerDrone(n)
        for part in _chunks(intervals, n):
            p, v, a, h = _interval_states(traj, part, ctx.h_s)
            reach_xy = (
                np.linalg.norm(v[..., :2], axis=2) * h[..., 0]
                + 0.5 * np.linalg.norm(a[..., :2], axis=2) * h[..., 0] ** 2
            )
            reach_z = np.abs(v[..., 2]) * h[..., 0] + 0.5 * np.abs(a[..., 2]) * h[..., 0] ** 2
            lower = np.linalg.norm(p[..., :2] - zone.center_xy_m, axis=2) - zone.radius_m - reach_xy
            near = (
                (lower <= threshold)
                & (p[..., 2] + reach_z >= zone.z_min_m)
                & (p[..., 2] - reach_z <= zone.z_max_m)
            )
            drone, column = np.nonzero(near)
            if not len(drone):
                continue
            hh = np.broadcast_to(h[..., 0], near.shape)[drone, column][:, None]
            clearance, s = _zone_clearance_exact(
                zone, p[drone, column], v[drone, column], a[drone, column], hh
            )
            overall = min(overall, float(clearance.min()))
            threshold = max(0.0, min(threshold, float(clearance.min())))
            full = np.full(near.shape, np.inf)
            full[drone, column] = clearance
            when = np.zeros(near.shape)
            when[drone, column] = traj.times_s[part][column] + s * hh[:, 0]
            worst.update(-full, when, full < -CLEARANCE_TOL_M)
        overall = min(overall, at_samples)
        for i in worst.drones():
            t, depth = float(worst.t_s[i]), float(worst.value[i])
            ctx.add(
                "no_fly_zone",
                (int(i),),
                t,
                -depth,
                0.0,
                f"{_drone(i)} enters no-fly zone '{zone.name}' by {depth:.3f} m at t = {t:.2f} s"
                f"{ctx.where(t)}: lengthen the transition so it can route around the zone, or "
                "move the formations away from it",
            )
    return overall


def _check_fence(ctx: _Context) -> float | None:
    """Exact geofence clearance: each edge (and the ceiling) is a quadratic in time."""
    traj, fence = ctx.traj, ctx.show.fence
    if fence is None:
        return None
    # a repeated vertex (a polygon closed by repeating its first point) is an edge of length 0
    # with a zero normal: it bounds nothing, so it is left out
    real = np.linalg.norm(fence.normals_xy, axis=1) > 0.5
    normals = np.vstack(
        [np.hstack([fence.normals_xy[real], np.zeros((int(real.sum()), 1))]), [[0.0, 0.0, 1.0]]]
    )  # (e, 3): the edges, then the ceiling
    offsets = np.append(fence.offsets_m[real], fence.ceiling_m)
    n, intervals = traj.n_drones, len(ctx.h_s)
    worst = _WorstPerDrone(n)
    overall = math.inf
    for part in _chunks(intervals, n * len(offsets)):
        p, v, a, h = _interval_states(traj, part, ctx.h_s)
        q0 = offsets - p @ normals.T  # (n, c, e)
        q1 = -(v @ normals.T) * h
        q2 = -0.5 * (a @ normals.T) * h * h
        with np.errstate(invalid="ignore"):  # an unset ceiling is inf - z
            value, s = _quadratic_min(q0, q1, q2)
        edge = np.argmin(value, axis=2)
        clearance = np.take_along_axis(value, edge[..., None], axis=2)[..., 0]
        s_edge = np.take_along_axis(s, edge[..., None], axis=2)[..., 0]
        overall = min(overall, float(clearance.min()))
        t = traj.times_s[part][None, :] + s_edge * h[..., 0]
        worst.update(-clearance, t, clearance < -CLEARANCE_TOL_M)
    for i in worst.drones():
        t, depth = float(worst.t_s[i]), float(worst.value[i])
        ctx.add(
            "geofence",
            (int(i),),
            t,
            -depth,
            0.0,
            f"{_drone(i)} leaves the geofence by {depth:.3f} m at t = {t:.2f} s{ctx.where(t)}: "
            "keep the formations further inside the fence or lengthen the transition",
        )
    return overall


def _formation_errors(
    ctx: _Context, name: str, positions_m: np.ndarray, t_s: float, label: str
) -> tuple[np.ndarray, np.ndarray]:
    """Distance of every drone (n,) to its slot, matched by nearest neighbour, or to parking;
    and which drones (n,) were measured against parking (no slot has them as nearest)."""
    formation = ctx.show.formations[name]
    n, slots = len(positions_m), formation.slots_m
    errors = np.full(n, np.inf)
    distance, nearest = cKDTree(positions_m).query(slots, k=1)
    order = np.argsort(nearest, kind="stable")
    shared = np.flatnonzero(np.diff(nearest[order]) == 0)
    for index in shared:
        a, b = int(order[index]), int(order[index + 1])
        i = int(nearest[a])
        ctx.add(
            "terminal",
            (i,),
            t_s,
            float(max(distance[a], distance[b])),
            TERMINAL_TOL_M,
            f"slots {a} and {b} of formation '{name}' both have {_drone(i)} as their nearest drone "
            f"at t = {t_s:.2f} s ({label}): the formation is not reached; lengthen the transition",
        )
    np.minimum.at(errors, nearest, distance)
    unmatched = np.flatnonzero(~np.isfinite(errors))
    if len(unmatched):
        spots = formation.parking_m if len(formation.parking_m) else slots
        errors[unmatched] = cKDTree(spots).query(positions_m[unmatched], k=1)[0]
    parked = np.zeros(n, dtype=bool)
    parked[unmatched] = True
    return errors, parked


def _landing_spots(ctx: _Context, spots_m: np.ndarray, segment: Segment) -> np.ndarray:
    """Each drone's landing target (n, 3): its own home, or with landing homes "any" the
    nearest home spot, each spot claimed by one drone only."""
    landing = ctx.show.timeline.landing
    if landing is None or landing.homes == "own":
        return spots_m
    t = float(ctx.traj.times_s[segment.stop])
    _, nearest = cKDTree(spots_m).query(ctx.traj.positions_m[:, segment.stop], k=1)
    claimed = np.bincount(nearest, minlength=len(spots_m))
    for spot in np.flatnonzero(claimed > 1):
        drones = np.flatnonzero(nearest == spot)
        ctx.add(
            "terminal",
            tuple(int(i) for i in drones),
            t,
            float(claimed[spot]),
            1.0,
            f"{len(drones)} drones ({', '.join(_drone(int(i)) for i in drones[:4])}) end "
            f"'{segment.label}' at t = {t:.2f} s nearest the same home spot {int(spot)}: "
            "they would land on top of each other",
        )
    return spots_m[nearest]


def _keyframe_targets(ctx: _Context) -> list[tuple[str, int, str, np.ndarray | None]]:
    """(label, sample, formation name or "", fixed targets (n, 3) or None) per checked keyframe."""
    show, traj = ctx.show, ctx.traj
    timeline = show.timeline
    takeoff_alt = timeline.takeoff.altitude_m if timeline.takeoff is not None else None
    landing_alt = (
        timeline.landing.altitude_m if timeline.landing is not None else None
    ) or takeoff_alt
    above = show.homes_m.copy()
    targets: list[tuple[str, int, str, np.ndarray | None]] = []
    if timeline.takeoff is None and timeline.keyframes[0].formation in show.formations:
        targets.append(
            (f"start {timeline.keyframes[0].formation}", 0, timeline.keyframes[0].formation, None)
        )
    for segment in traj.segments:
        fixed: np.ndarray | None = None
        name = ""
        if segment.kind == "takeoff" and takeoff_alt is not None:
            fixed = above + np.array([0.0, 0.0, takeoff_alt])
        elif segment.kind == "landing" and landing_alt is not None:
            fixed = _landing_spots(ctx, above + np.array([0.0, 0.0, landing_alt]), segment)
        elif segment.kind == "descent":
            fixed = _landing_spots(ctx, show.homes_m, segment)
        elif segment.kind in ("transition", "hold") and segment.target in show.formations:
            name = segment.target
        else:
            continue
        targets.append((segment.label, segment.stop, name, fixed))
    return targets


def _check_terminal(ctx: _Context) -> tuple[list[dict[str, Any]], float, float]:
    """Terminal error at every keyframe, matched independently of the planner's assignment."""
    traj = ctx.traj
    frames: list[dict[str, Any]] = []
    all_errors: list[np.ndarray] = []
    for label, sample, name, fixed in _keyframe_targets(ctx):
        positions = traj.positions_m[:, sample]
        t = float(traj.times_s[sample])
        if fixed is not None:
            errors = np.linalg.norm(positions - fixed, axis=1)
            parked = np.zeros(len(errors), dtype=bool)
        else:
            errors, parked = _formation_errors(ctx, name, positions, t, label)
        all_errors.append(errors)
        frames.append(
            {
                "segment": label,
                "t_s": t,
                "terminal_error_max_m": float(errors.max()),
                "terminal_error_mean_m": float(errors.mean()),
            }
        )
        if fixed is not None:
            landing = ctx.show.timeline.landing
            spot = "its landing spot" if landing and landing.homes == "any" else "its home"
            where = [spot] * len(errors)
        else:
            slot, parking = (
                f"its slot in formation '{name}'",
                f"the nearest parking position of '{name}'",
            )
            where = [parking if p else slot for p in parked]
        for i in np.flatnonzero(errors > TERMINAL_TOL_M):
            ctx.add(
                "terminal",
                (int(i),),
                t,
                float(errors[i]),
                TERMINAL_TOL_M,
                f"{_drone(i)} ends '{label}' at t = {t:.2f} s {errors[i]:.3f} m from {where[i]} "
                f"(tolerance {TERMINAL_TOL_M:g} m): lengthen the transition or raise the "
                "planner's iteration limit",
            )
    if not all_errors:
        return frames, math.nan, math.nan
    stacked = np.concatenate(all_errors)
    return frames, float(stacked.max()), float(stacked.mean())


def _with_one_interval(traj: ShowTrajectory) -> ShowTrajectory:
    """A single-sample show as one zero-length interval, so every check has an interval to read."""
    if len(traj.times_s) > 1:
        return traj
    n = traj.n_drones
    return ShowTrajectory(
        np.repeat(traj.times_s, 2),
        np.repeat(traj.positions_m, 2, axis=1),
        np.repeat(traj.velocities_mps, 2, axis=1),
        np.zeros((n, 1, 3)),
        np.repeat(traj.colors_rgb, 2, axis=1),
        traj.segments,
    )


def _check_shapes(show: Show, traj: ShowTrajectory) -> None:
    n, samples = traj.positions_m.shape[:2]
    expected = {
        "positions_m": (n, samples, 3),
        "velocities_mps": (n, samples, 3),
        "accelerations_mps2": (n, samples - 1, 3),
    }
    for name, shape in expected.items():
        if getattr(traj, name).shape != shape:
            raise ValueError(
                f"trajectory {name} has shape {getattr(traj, name).shape}, expected {shape}"
            )
    if traj.times_s.shape != (samples,) or np.any(np.diff(traj.times_s) < 0):
        raise ValueError("trajectory times_s must be (K+1,) and non-decreasing")
    if n != show.n_drones:
        raise ValueError(f"the trajectory has {n} drones, the show {show.n_drones}")


def verify(show: Show, trajectory: ShowTrajectory) -> Verification:
    """Check the planned show in continuous time; every violation is collected, none raised."""
    _check_shapes(show, trajectory)
    traj = _with_one_interval(trajectory)
    intervals = len(traj.times_s) - 1
    segment_of_interval = np.full(intervals, -1)
    for index, segment in enumerate(traj.segments):
        segment_of_interval[segment.start : min(segment.stop, intervals)] = index
    ctx = _Context(show, traj, np.diff(traj.times_s), segment_of_interval)
    finite = (
        np.isfinite(traj.positions_m).all(axis=(1, 2))
        & np.isfinite(traj.velocities_mps).all(axis=(1, 2))
        & np.isfinite(traj.accelerations_mps2).all(axis=(1, 2))
    )
    if not finite.all():
        for i in np.flatnonzero(~finite):
            ctx.add(
                "dynamics",
                (int(i),),
                math.nan,
                math.nan,
                0.0,
                f"{_drone(i)} has non-finite positions, velocities or accelerations: re-plan the show",
            )
        return _result(
            ctx,
            _Separation(math.nan, (0, 0), math.nan, 0),
            None,
            None,
            _ExtremeFigures(*(math.nan,) * 6),
            ([], math.nan, math.nan),
        )
    _check_dynamics(ctx)
    separation = _check_separation(ctx)
    extremes = _check_limits(ctx)
    _check_altitude(ctx, extremes)
    zones = _check_zones(ctx)
    fence = _check_fence(ctx)
    terminal = _check_terminal(ctx)
    return _result(ctx, separation, zones, fence, extremes, terminal)


def _result(
    ctx: _Context,
    separation: _Separation,
    zones: float | None,
    fence: float | None,
    extremes: _ExtremeFigures,
    terminal: tuple[list[dict[str, Any]], float, float],
) -> Verification:
    rank = {kind: r for r, kind in enumerate(KIND_ORDER)}
    found = sorted(
        ctx.violations,
        key=lambda v: (v.t_s if math.isfinite(v.t_s) else -math.inf, rank[v.kind], v.drones),
    )
    counts: dict[str, int] = {}
    for v in found:
        counts[v.kind] = counts.get(v.kind, 0) + 1
    frames, terminal_max, terminal_mean = terminal
    return Verification(
        passed=not found,
        min_separation_m=separation.min_m,
        min_separation_drones=separation.drones,
        min_separation_t_s=separation.t_s,
        min_obstacle_clearance_m=zones,
        min_fence_clearance_m=fence,
        max_speed_xy_mps=extremes.max_speed_xy_mps,
        max_speed_up_mps=extremes.max_speed_up_mps,
        max_speed_down_mps=extremes.max_speed_down_mps,
        max_accel_mps2=extremes.max_accel_mps2,
        min_altitude_m=extremes.min_altitude_m,
        max_altitude_m=extremes.max_altitude_m,
        terminal_error_max_m=terminal_max,
        terminal_error_mean_m=terminal_mean,
        keyframes=frames,
        violations=found[:MAX_VIOLATIONS],
        violation_count=len(found),
        pairs_checked=separation.pairs_checked,
        violation_counts={kind: counts[kind] for kind in KIND_ORDER if kind in counts},
    )


# ---------------------------------------------------------------------------------------------
# The missions: what the stored mission files fly under the leg model


MISSION_CLEARANCE_TOL_M = 0.02  # zone and fence: the resolution of a mission's stored position
# (1e-7 degree of latitude and longitude, whole centimetres of altitude) plus the chord of one
# plan step where the legs follow the plan sample by sample


@dataclass(frozen=True)
class MissionVerification:
    """The mission check: separation, no-fly zones and geofence of the missions' own flown
    path model (`showc.legs.mission_motion` over the stored, quantised mission numbers), from
    the mission start through the landing."""

    passed: bool
    min_separation_m: float
    min_separation_drones: tuple[int, int]
    min_separation_t_s: float
    min_obstacle_clearance_m: float | None
    min_fence_clearance_m: float | None
    start_s: float
    end_s: float
    violations: list[Violation]
    violation_count: int

    def to_report(self) -> dict[str, Any]:
        i, j = self.min_separation_drones
        return {
            "passed": self.passed,
            "model": "straight legs at the missions' speeds (S-curve leg model), takeoff to "
            "touchdown, positions as stored (1e-7 degree, whole centimetres)",
            "start_s": _json(self.start_s),
            "end_s": _json(self.end_s),
            "min_separation_m": _json(self.min_separation_m),
            "min_separation_at": {
                "drones": [_drone(i), _drone(j)] if i != j else [],
                "t_s": _json(self.min_separation_t_s),
            },
            "min_obstacle_clearance_m": _json(self.min_obstacle_clearance_m),
            "min_fence_clearance_m": _json(self.min_fence_clearance_m),
            "clearance_tolerance_m": MISSION_CLEARANCE_TOL_M,
            "violation_count": self.violation_count,
            "violations": [v.to_report() for v in self.violations],
        }

    def failure_message(self) -> str:
        if self.passed:
            return "mission check passed"
        lines = [f"mission check failed: {self.violation_count} violation(s)"]
        for kind in KIND_ORDER:
            found = [v for v in self.violations if v.kind == kind]
            if found:
                worst = max(found, key=_severity)
                more = len(found) - 1
                lines.append(worst.message + (f" ({more} more like it)" if more > 0 else ""))
        return "\n".join(lines)


def _mission_window(motions: list[Motion], t: np.ndarray) -> tuple[ShowTrajectory, np.ndarray]:
    """The motions on the grid t as a ZOH trajectory (exact: no piece starts inside an
    interval), and each drone's leg index per interval (n, len(t) - 1)."""
    n = len(motions)
    positions = np.empty((n, len(t), 3))
    velocities = np.empty((n, len(t), 3))
    accelerations = np.zeros((n, max(len(t) - 1, 0), 3))
    legs = np.zeros((n, max(len(t) - 1, 0)), dtype=int)
    mid = 0.5 * (t[:-1] + t[1:])
    for i, motion in enumerate(motions):
        positions[i], velocities[i], _ = motion.state_at(t)
        _, _, piece = motion.state_at(mid)
        moving = (mid >= motion.times_s[0]) & (mid < motion.times_s[-1])
        accelerations[i] = np.where(moving[:, None], motion.accelerations_mps2[piece], 0.0)
        legs[i] = motion.leg[piece]
    colors = np.zeros_like(positions)
    return ShowTrajectory(t, positions, velocities, accelerations, colors, ()), legs


def verify_missions(
    show: Show, missions: list[MissionLegs], plan: ShowTrajectory | None = None
) -> MissionVerification:
    """Check what the missions fly, all drones together, in continuous time: the same exact
    separation, zone and fence checks as the plan's, on the leg model's motion (a piecewise
    constant acceleration, so exact on the grid of every drone's phase boundaries). With the
    `plan`, each separation failure also says how far apart the plan has the pair then."""
    if len(missions) != show.n_drones:
        raise ValueError(f"{len(missions)} missions for a show of {show.n_drones} drones")
    motions = [mission_motion(m) for m in missions]
    grid = np.unique(np.concatenate([m.times_s for m in motions]))
    grid = grid[np.concatenate([[True], np.diff(grid) > 1e-9])]
    if len(grid) < 2:
        grid = np.array([grid[0], grid[0]])
    n = len(motions)
    width = max(2, CHUNK_ELEMENTS // max(n, 1))
    separation = _Separation(math.inf, (0, 0), math.nan, 0)
    zones: float | None = None
    fence: float | None = None
    found: list[Violation] = []
    for start in range(0, len(grid) - 1, width):
        t = grid[start : start + width + 1]
        traj, legs = _mission_window(motions, t)
        ctx = _Context(show, traj, np.diff(t), np.full(len(t) - 1, -1))
        part = _check_separation(ctx)
        if part.min_m < separation.min_m:
            separation = part
        z, f = _check_zones(ctx), _check_fence(ctx)
        zones = z if zones is None else min(zones, z) if z is not None else zones
        fence = f if fence is None else min(fence, f) if f is not None else fence
        for v in ctx.violations:
            if v.kind in ("no_fly_zone", "geofence") and v.value >= -MISSION_CLEARANCE_TOL_M:
                continue
            k = int(np.clip(np.searchsorted(t, v.t_s, side="right") - 1, 0, len(t) - 2))
            where = ", ".join(
                f"{_drone(d)} on its leg to mission item {missions[d].seq[legs[d, k]]}"
                for d in v.drones
            )
            if v.kind == "separation" and plan is not None and len(v.drones) == 2:
                at = plan.state_at(float(np.clip(v.t_s, plan.times_s[0], plan.times_s[-1])))[0]
                apart = float(np.linalg.norm(at[v.drones[0]] - at[v.drones[1]]))
                where += f"; the plan has them {apart:.3f} m apart then"
            found.append(replace(v, message=f"mission: {v.message} ({where})"))
    found.sort(key=lambda v: (v.t_s, v.drones))
    return MissionVerification(
        passed=not found,
        min_separation_m=separation.min_m,
        min_separation_drones=separation.drones,
        min_separation_t_s=separation.t_s,
        min_obstacle_clearance_m=zones,
        min_fence_clearance_m=fence,
        start_s=float(grid[0]),
        end_s=float(grid[-1]),
        violations=found[:MAX_VIOLATIONS],
        violation_count=len(found),
    )
