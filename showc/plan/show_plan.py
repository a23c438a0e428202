"""Planning a whole show: takeoff, transitions between keyframes, holds, landing.

Per transition: assign drones to slots, fly synchronized straight lines as the initial
guess, find conflicts in continuous time, and run SCP only on the clusters of drones that
conflict (drones outside a cluster are fixed moving obstacles for it). Repeat until the
whole transition is clean.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from showc.errors import InfeasibleError, SolverError
from showc.names import drone_name
from showc.plan.assign import assign
from showc.plan.conflicts import chord_closest, close_pairs, close_zones, clusters
from showc.plan.duration import (
    RESOLUTION,
    DurationSearch,
    Outcome,
    bounds_s,
    failure_reason,
    first_steps,
    shortest,
)
from showc.plan.profile import (
    Profile,
    choose_profile,
    layered_lines,
    min_duration_s,
    straight_lines,
    within_limits,
)
from showc.plan.scp import (
    Cluster,
    ClusterResult,
    Iterate,
    Margins,
    SCPOptions,
    solve_cluster,
)
from showc.plan.turn import fit_turn, turn_profiles, turned_lines
from showc.show import lights
from showc.show.model import (
    MAX_DRONE_STEPS,
    FormationTarget,
    Loc,
    Show,
    fence_clearance,
    field_path,
)
from showc.show.schema import Keyframe
from showc.trajectory import Segment, SegmentKind, ShowTrajectory
from showc.verify import verify

MAX_REPAIR_ROUNDS = 8
DEFAULT_TIME_LIMIT_S = 3600.0  # for a whole show, unless --time-limit says otherwise
# Clusters above JOINT_MAX_DRONES drones (or JOINT_DRONE_STEPS drone-steps) are planned by
# priority in batches of that size. A joint QP's factorization grows with the cube of the
# drones it couples at each step; measured on bench/hard.py's dense exchange (60 steps): a
# 22-drone QP took 3.5 s and its cluster 7 s, its 64 drones in batches of 4 took 7.5 s in all
# (both transitions, verify included) against 22 s jointly (clusters of up to 22).
JOINT_MAX_DRONES = 4
JOINT_DRONE_STEPS = 4000
ProgressFn = Callable[[str, int, int], None]  # (transition label, clusters done, clusters total)


@dataclass
class TransitionStats:
    source: str
    target: str
    duration_s: float
    steps: int
    dt_s: float
    conflicting_pairs: int = 0  # pair-intervals of the straight-line guess closer than required
    zone_conflicts: int = 0
    clusters: list[ClusterResult] = field(default_factory=list)
    assign_s: float = 0.0
    plan_s: float = 0.0
    reference_cost: float = 0.0
    initial_guess: str = "straight lines"
    straight_line_pairs: int | None = None  # conflicts of the straight lines, when not used
    duration_search: DurationSearch | None = None  # transition_s: auto (plan/duration.py)

    def to_report(self) -> dict[str, Any]:
        iterations = max((len(c.cost) - 1 for c in self.clusters), default=0)

        def per_iteration(
            values: Callable[[ClusterResult], list[float]], pad_last: bool
        ) -> list[float]:
            out = []
            for k in range(iterations):
                total = 0.0
                for c in self.clusters:
                    series = values(c)
                    if k < len(series):
                        total += series[k]
                    elif pad_last and series:
                        total += series[-1]
                out.append(total)
            return out

        # Whole-transition figures: drones outside the clusters keep their reference cost.
        outside = self.reference_cost - sum(c.objective[0] for c in self.clusters)
        cost = [
            outside + sum(c.cost[min(k, len(c.cost) - 1)] for c in self.clusters)
            for k in range(iterations + 1)
        ]
        objective = [
            outside + sum(c.objective[min(k, len(c.objective) - 1)] for c in self.clusters)
            for k in range(iterations + 1)
        ]
        statuses = sorted({s for c in self.clusters for s in c.status})
        largest = max(self.clusters, key=lambda c: len(c.drones), default=None)
        return {
            "from": self.source,
            "to": self.target,
            "duration_s": self.duration_s,
            "steps": self.steps,
            "dt_s": self.dt_s,
            "initial_guess": self.initial_guess,
            "conflicting_pairs": self.conflicting_pairs,
            "straight_line_conflicting_pairs": self.conflicting_pairs
            if self.straight_line_pairs is None
            else self.straight_line_pairs,
            "zone_conflicts": self.zone_conflicts,
            "clusters": len(self.clusters),
            "largest_cluster": 0 if largest is None else len(largest.drones),
            "scp_iterations": iterations,
            "cost": cost,
            "objective": objective,
            "solve_s": per_iteration(lambda c: c.solve_s, pad_last=False),
            "build_s": per_iteration(lambda c: c.build_s, pad_last=False),
            "ip_iterations": per_iteration(
                lambda c: [float(x) for x in c.ip_iterations], pad_last=False
            ),
            "trust_radius_m": [] if largest is None else list(largest.trust_radius_m),
            "qp_rows_max": max((max(c.rows, default=0) for c in self.clusters), default=0),
            "rejected_steps": sum(c.rejected for c in self.clusters),
            "solver_status": "+".join(statuses)
            if statuses
            else "not needed (straight lines are clear)",
            "assign_s": self.assign_s,
            "plan_s": self.plan_s,
            **(
                {}
                if self.duration_search is None
                else {"duration_search": self.duration_search.to_report()}
            ),
        }


@dataclass(frozen=True)
class TimeLimit:
    """Wall-clock limits on planning (s): the whole show's, and each transition's (None: the
    show's only). Checked between SCP iterations and repair rounds, and handed to the QP
    solver, which checks it between its own iterations."""

    show_s: float = DEFAULT_TIME_LIMIT_S
    transition_s: float | None = None
    started_s: float = field(default_factory=time.time)  # time.time() when planning began

    def show_exhausted(self) -> bool:
        return time.time() >= self.started_s + self.show_s

    def deadline(self) -> tuple[float, float]:
        """(time.time() deadline, the limit it comes from) for a transition starting now."""
        show_end = self.started_s + self.show_s
        if self.transition_s is not None and time.time() + self.transition_s < show_end:
            return time.time() + self.transition_s, self.transition_s
        return show_end, self.show_s


def _round_timeout(
    label: str, found: Conflicts, margins: Margins, rounds: int, limit_s: float
) -> SolverError:
    if found.pair_count:
        reached = (
            f"{found.pair_count} pair-intervals still closer than required, the closest "
            f"{found.closest_m:.3f} m apart against {margins.separation_check_m:.3f} m"
        )
    else:
        reached = f"{len(found.flagged)} drone(s) still too close to a no-fly zone or the fence"
    return SolverError(
        f"transition {label}: the planning time limit ({limit_s:.1f} s) was reached after "
        f"{rounds} repair round(s): {reached}",
        status="TimeLimit",
        hint="raise --time-limit or planner.transition_time_limit_s, lengthen the transition, "
        "or increase formation spacing",
    )


@dataclass
class PlanResult:
    trajectory: ShowTrajectory
    transitions: list[TransitionStats]
    assign_s: float
    plan_s: float


def margins_for(show: Show, dt_s: float) -> Margins:
    a_max = show.limits.max_accel_mps2
    buffer = show.planner.solver_buffer_m
    separation_check = show.safety_distance_m + a_max * dt_s * dt_s / 4.0
    zone_check = a_max * dt_s * dt_s / 8.0
    return Margins(
        separation_m=separation_check + buffer,
        separation_check_m=separation_check,
        zone_m=zone_check + buffer,
        zone_check_m=zone_check,
        altitude_m=a_max * dt_s * dt_s / 8.0,
        neighbour_m=show.planner.neighbour_margin_m,
    )


@dataclass(frozen=True)
class Conflicts:
    """What breaks the planner's clearance in a candidate trajectory."""

    pair_i: np.ndarray  # (p,) drone indices of pair-intervals closer than required
    pair_j: np.ndarray  # (p,)
    pair_k: np.ndarray  # (p,) their intervals
    flagged: np.ndarray  # drones too close to a no-fly zone or the fence
    zone_count: int
    flag_drone: np.ndarray  # (f,) each zone or fence event: drone
    flag_k: np.ndarray  # (f,) and interval
    closest_m: float = float("inf")  # smallest chord distance among the pairs

    @property
    def pair_count(self) -> int:
        return len(self.pair_i)

    @property
    def clean(self) -> bool:
        return not len(self.pair_i) and not len(self.flagged)


def _conflicts(show: Show, positions_m: np.ndarray, margins: Margins) -> Conflicts:
    """Pairs (i, j) and flagged drones whose chords break the planner's clearance."""
    pairs = close_pairs(positions_m, margins.separation_check_m)
    zones = close_zones(positions_m, show.zones, margins.zone_check_m)
    flag_drone, flag_k = [zones.drone], [zones.k]
    if show.fence is not None:
        n, samples = positions_m.shape[:2]
        clearance = fence_clearance(show.fence, positions_m.reshape(-1, 3)).reshape(n, -1)
        drone, sample = np.nonzero(clearance < margins.altitude_m)
        flag_drone.append(drone)
        flag_k.append(np.minimum(sample, samples - 2))  # the interval ending at a last sample
    drones, intervals = np.concatenate(flag_drone).astype(int), np.concatenate(flag_k).astype(int)
    flagged = np.unique(drones)
    closest = float(pairs.distance_m.min(initial=np.inf))
    return Conflicts(pairs.i, pairs.j, pairs.k, flagged, len(zones), drones, intervals, closest)


# Straight lines with conflicts for more than this share of the fleet are compared with a
# layered guess (below), which is kept when it has less than half their conflicts.
LAYERED_FROM_SHARE = 0.05
MAX_LAYERS = 4
LAYER_EXTRA_GAP_M = 0.5  # above the planner's separation, between layers


def _layer_colours(n: int, pair_i: np.ndarray, pair_j: np.ndarray, layers: int) -> np.ndarray:
    """Layer (n,) per drone: a greedy colouring of the conflict graph, most-conflicted first,
    so that drones whose straight lines meet fly on different layers where colours allow."""
    edges = np.unique(np.column_stack([pair_i, pair_j]), axis=0)
    neighbours: list[list[int]] = [[] for _ in range(n)]
    for i, j in edges.tolist():
        neighbours[i].append(j)
        neighbours[j].append(i)
    colour = np.full(n, -1)
    for drone in sorted(range(n), key=lambda d: -len(neighbours[d])):
        if not neighbours[drone]:
            colour[drone] = 0
            continue
        used = np.bincount(
            [colour[o] for o in neighbours[drone] if colour[o] >= 0], minlength=layers
        )
        colour[drone] = int(np.argmin(used))  # a free layer, else the least shared one
    return colour


def _layered_guess(
    show: Show,
    start_m: np.ndarray,
    goal_m: np.ndarray,
    profile: Profile,
    straight: Conflicts,
    margins: Margins,
) -> tuple[Iterate, int, float] | None:
    """Straight lines lifted onto layers through the conflicts' time window, or None when no
    layering fits the ceiling, the floor and the limits. Returns (guess, layers, gap_m)."""
    gap = margins.separation_m + LAYER_EXTRA_GAP_M
    ramp = _lift_ramp(profile.steps, straight.pair_k)
    n = len(start_m)
    sym_i, sym_j = symmetric_pairs(
        start_m,
        goal_m,
        straight.pair_i,
        straight.pair_j,
        SYMMETRIC_MISS_SHARE * margins.separation_m,
    )
    for layers in range(MAX_LAYERS, 1, -1):
        colour = _layer_colours(n, straight.pair_i, straight.pair_j, layers)
        # Symmetric pairs left on one layer are split within it (a quarter gap each way).
        same = colour[sym_i] == colour[sym_j]
        split = split_offsets(n, sym_i[same], sym_j[same], 0.5 * gap)
        for sign in (1.0, -1.0):
            offsets = sign * gap * colour.astype(float) + split
            p, v, a = layered_lines(start_m, goal_m, profile, offsets, ramp)
            if _fits(show, margins, p, v, a):
                return Iterate(p, v, a), layers, gap
    return None


# Pairs whose straight lines pass closer than this share of the separation to each other's
# centre are (nearly) symmetric: exactly head-on, or meeting on one line. Linearized there,
# every separation normal but one points along the pair's own path, which no step of the
# trust region can satisfy ("still 1.4 m short after 28 iterations"). Their guess is split
# apart vertically first, by a deterministic rule, so the normals point up and down.
SYMMETRIC_MISS_SHARE = 0.25
SPLIT_SCALES = (1.0, 0.5, 0.25, 0.125)  # of the full split, tried in order within the limits


def symmetric_pairs(
    start_m: np.ndarray, goal_m: np.ndarray, pair_i: np.ndarray, pair_j: np.ndarray, miss_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """The pairs among (pair_i, pair_j) whose synchronized straight lines miss by less than
    miss_m: under one shared profile s(t), a pair's relative position moves on the straight
    chord from start_i - start_j to goal_i - goal_j, so its miss is that chord's distance to
    the origin. start_m, goal_m: (n, 3) m. Returns (p,), (p,) with i < j, sorted."""
    if not len(pair_i):
        return np.empty(0, dtype=int), np.empty(0, dtype=int)
    pairs = np.unique(np.sort(np.column_stack([pair_i, pair_j]), axis=1), axis=0)
    i, j = pairs[:, 0], pairs[:, 1]
    miss = np.linalg.norm(chord_closest(start_m[i] - start_m[j], goal_m[i] - goal_m[j]), axis=1)
    keep = miss < miss_m
    return i[keep], j[keep]


def split_offsets(n: int, sym_i: np.ndarray, sym_j: np.ndarray, split_m: float) -> np.ndarray:
    """Vertical offsets (n,) m that split symmetric pairs: a two-colouring of their graph
    (most-paired drone first, ties by index, so always the same answer), one colour up by
    split_m / 2, the other down; drones in no such pair stay at 0."""
    offsets = np.zeros(n)
    if not len(sym_i):
        return offsets
    colour = _layer_colours(n, sym_i, sym_j, 2)
    involved = np.unique(np.concatenate([sym_i, sym_j]))
    offsets[involved] = np.where(colour[involved] == 0, 0.5, -0.5) * split_m
    return offsets


def _split_guess(
    show: Show,
    start_m: np.ndarray,
    goal_m: np.ndarray,
    profile: Profile,
    straight: Conflicts,
    margins: Margins,
) -> tuple[Iterate, int, float] | None:
    """Straight lines with the drones of symmetric pairs lifted apart (`split_offsets`) through
    the conflicts' time window, as far as the limits allow: the full split (one separation
    plus the layer gap), else a share of it (any split gives the linearization its
    direction; SCP widens it). None when no pair is symmetric or no split fits.
    Returns (guess, pairs split, split_m)."""
    sym_i, sym_j = symmetric_pairs(
        start_m,
        goal_m,
        straight.pair_i,
        straight.pair_j,
        SYMMETRIC_MISS_SHARE * margins.separation_m,
    )
    if not len(sym_i):
        return None
    full = margins.separation_m + LAYER_EXTRA_GAP_M
    # A smooth bump over the whole transition (gentlest), else lifted through the window.
    ramps = dict.fromkeys((max(profile.steps // 2, 1), _lift_ramp(profile.steps, straight.pair_k)))
    for scale in SPLIT_SCALES:
        offsets = split_offsets(len(start_m), sym_i, sym_j, scale * full)
        for ramp in ramps:
            p, v, a = layered_lines(start_m, goal_m, profile, offsets, ramp)
            if _fits(show, margins, p, v, a):
                return Iterate(p, v, a), len(sym_i), scale * full
    return None


# A turn of the whole formation is tried once this many drones conflict: for a few, split
# symmetric pairs and SCP repair cost little and fly shorter paths than the turn's arcs.
TURN_FROM_DRONES = 8
TURN_PROBE_DRONES = 16


def _turn_guess(
    show: Show,
    start_m: np.ndarray,
    goal_m: np.ndarray,
    steps: int,
    dt_s: float,
    margins: Margins,
) -> tuple[Iterate, float] | None:
    """The formation turned rigidly about a vertical axis onto the goal (`showc.plan.turn`),
    under the gentlest profile within the limits, or None when the goal is no turn of the
    start (a residual of a separation or more) or no profile fits. Returns (guess, angle_rad)."""
    turn = fit_turn(start_m, goal_m)
    if turn is None or turn.worst_residual_m >= margins.separation_m:
        return None
    # Profiles are tried on the drones that work hardest first (cheap for a large fleet),
    # and one that fits them on the whole fleet.
    probe = turn.hardest(start_m, goal_m, TURN_PROBE_DRONES)
    probe_turn = replace(turn, residual_m=turn.residual_m[probe])
    for profile in turn_profiles(steps, dt_s):
        p, v, a = turned_lines(start_m[probe], goal_m[probe], probe_turn, profile)
        if not _fits(show, margins, p, v, a):
            continue
        p, v, a = turned_lines(start_m, goal_m, turn, profile)
        if _fits(show, margins, p, v, a):
            return Iterate(p, v, a), turn.angle_rad
    return None


def _crowded_guesses(
    show: Show,
    start_m: np.ndarray,
    goal_m: np.ndarray,
    steps: int,
    dt_s: float,
    profile: Profile,
    straight: Conflicts,
    margins: Margins,
) -> Iterator[tuple[Iterate, str]]:
    """Initial guesses to compare with straight lines that crowd: the formation's turn, then
    the lines on layers. Each (guess, its name for the report), computed only when asked."""
    conflicted = len(np.unique(np.concatenate([straight.pair_i, straight.pair_j])))
    turned = (
        _turn_guess(show, start_m, goal_m, steps, dt_s, margins)
        if conflicted >= TURN_FROM_DRONES
        else None
    )
    if turned is not None:
        guess, angle = turned
        yield guess, f"turn of the formation ({np.rad2deg(angle):.0f} deg about a vertical axis)"
    layered = _layered_guess(show, start_m, goal_m, profile, straight, margins)
    if layered is not None:
        guess, layers, gap = layered
        yield guess, f"layered lines ({layers} layers {gap:.2f} m apart)"


def _lift_ramp(steps: int, conflict_k: np.ndarray) -> int:
    """Ramp steps of a lift: fully lifted over the conflicts' window, ramps outside it;
    never ramps shorter than 1/8 of the way."""
    first, last = int(conflict_k.min()), int(conflict_k.max())
    return max(min(first, steps - 1 - last, steps // 2), max(steps // 8, 1))


def _fits(show: Show, margins: Margins, p: np.ndarray, v: np.ndarray, a: np.ndarray) -> bool:
    """Positions (n, N+1, 3) between the floor and the ceiling, speeds and accelerations
    within the fleet's limits."""
    limits = show.limits
    z = p[..., 2]
    return bool(
        z.max() <= limits.max_altitude_m - margins.altitude_m
        and z.min() >= limits.min_altitude_m + margins.altitude_m
        and within_limits(v, a, limits)
    )


@dataclass(frozen=True)
class ClusterJob:
    """One independent piece of work: a cluster, planned against fixed surroundings.

    Clusters larger than `joint_max` are planned by priority in batches: each batch jointly,
    against the surroundings and the batches planned before it (the rest of the cluster is
    not yet placed and is ignored), longest paths first.
    """

    cluster: Cluster
    initial: Iterate
    options: SCPOptions
    joint_max: int
    first_step: int = 0  # where the cluster's time window starts in its transition
    strict: bool = True  # False for a window: an unresolved result is re-checked, not an error
    deadline_s: float | None = None  # time.time() by which the transition must be planned
    time_limit_s: float | None = None  # the limit that deadline comes from, for its message


@dataclass(frozen=True)
class ClusterFailure:
    """Why a cluster job failed, as plain data returned from a worker process, so that the
    round can name the transition in the error it raises (`error`)."""

    kind: Literal["infeasible", "solver"]
    message: str
    hint: str | None
    status: str = ""
    iterations: int | None = None

    @staticmethod
    def of(exc: InfeasibleError | SolverError) -> ClusterFailure:
        if isinstance(exc, SolverError):
            return ClusterFailure("solver", exc.message, exc.hint, exc.status, exc.iterations)
        return ClusterFailure("infeasible", exc.message, exc.hint)

    def error(self, label: str) -> InfeasibleError | SolverError:
        """The error again, naming the transition."""
        message = f"transition {label}: {self.message}"
        if self.kind == "solver":
            return SolverError(
                message, status=self.status, iterations=self.iterations, hint=self.hint
            )
        return InfeasibleError(message, hint=self.hint)


@dataclass(frozen=True)
class ClusterOutcome:
    drones: np.ndarray
    iterate: Iterate
    results: list[ClusterResult]
    first_step: int = 0
    failure: ClusterFailure | None = None


# A cluster is planned over the time window of its conflicts, widened by this much on both
# sides for the drones to step aside and back (doubled each repair round); its ends stay on
# the current trajectory, position and velocity. Windows covering most of the transition
# take all of it, and only a whole-transition cluster left unresolved is an error.
WINDOW_PAD_S = 2.5
WHOLE_FROM_SHARE = 0.7


def _conflict_spans(n: int, steps: int, found: Conflicts) -> tuple[np.ndarray, np.ndarray]:
    """First and last conflicting interval per drone (n,), (n,): pairs too close, and drones
    too close to a no-fly zone or the fence. Drones without any: first > last."""
    first = np.full(n, steps, dtype=int)
    last = np.full(n, -1, dtype=int)
    for drones, intervals in (
        (found.pair_i, found.pair_k),
        (found.pair_j, found.pair_k),
        (found.flag_drone, found.flag_k),
    ):
        np.minimum.at(first, drones, intervals)
        np.maximum.at(last, drones, intervals)
    return first, last


def _window(first_interval: int, last_interval: int, pad: int, steps: int) -> tuple[int, int]:
    """Sample range [k0, k1] planned for conflicts in intervals first..last."""
    if last_interval < first_interval:  # no conflict of its own: a merged, repaired cluster
        return 0, steps
    k0, k1 = max(0, first_interval - pad), min(steps, last_interval + 1 + pad)
    if k1 - k0 >= WHOLE_FROM_SHARE * steps:
        return 0, steps
    return k0, k1


def _solve(job: ClusterJob, cluster: Cluster, initial: Iterate) -> ClusterResult:
    return solve_cluster(
        cluster,
        initial,
        job.options,
        strict=job.strict,
        deadline_s=job.deadline_s,
        time_limit_s=job.time_limit_s,
    )


def run_cluster_job(job: ClusterJob) -> ClusterOutcome:
    """Plan one cluster. A pure function of its job, so any worker gives the same result
    (unless its deadline is reached). A failure comes back as data (`ClusterFailure`)."""
    try:
        return _run_cluster_job(job)
    except (InfeasibleError, SolverError) as exc:
        return ClusterOutcome(
            job.cluster.drones, job.initial, [], job.first_step, ClusterFailure.of(exc)
        )


def _run_cluster_job(job: ClusterJob) -> ClusterOutcome:
    cluster, initial = job.cluster, job.initial
    c = len(cluster.drones)
    if c <= job.joint_max:
        result = _solve(job, cluster, initial)
        return ClusterOutcome(cluster.drones, result.iterate, [result], job.first_step)
    length = np.linalg.norm(cluster.goal_m - cluster.start_m, axis=1)
    order = np.argsort(-length, kind="stable")
    positions = initial.positions_m.copy()
    velocities = initial.velocities_mps.copy()
    accel = initial.accelerations_mps2.copy()
    results = []
    placed = np.zeros(c, dtype=bool)
    start_velocity, goal_velocity = cluster.end_velocities()
    for first in range(0, c, job.joint_max):
        batch = order[first : first + job.joint_max]
        others = np.concatenate([cluster.others_m, positions[placed]], axis=0)
        sub = replace(
            cluster,
            drones=cluster.drones[batch],
            start_m=cluster.start_m[batch],
            goal_m=cluster.goal_m[batch],
            start_velocity_mps=start_velocity[batch],
            goal_velocity_mps=goal_velocity[batch],
            reference_m=cluster.reference_m[batch],
            tracking_weight=cluster.tracking_weight[batch],
            control_weight=cluster.control_weight[batch],
            others_m=others,
        )
        result = _solve(job, sub, Iterate(positions[batch], velocities[batch], accel[batch]))
        positions[batch] = result.iterate.positions_m
        velocities[batch] = result.iterate.velocities_mps
        accel[batch] = result.iterate.accelerations_mps2
        placed[batch] = True
        results.append(result)
    return ClusterOutcome(
        cluster.drones, Iterate(positions, velocities, accel), results, job.first_step
    )


# Runs every job and yields the outcomes as they finish, in any order (clusters are disjoint).
MapFn = Callable[
    [Callable[[ClusterJob], ClusterOutcome], list[ClusterJob]], Iterator[ClusterOutcome]
]


def serial_map(
    fn: Callable[[ClusterJob], ClusterOutcome], jobs: list[ClusterJob]
) -> Iterator[ClusterOutcome]:
    for job in jobs:
        yield fn(job)


def joint_limit(steps: int) -> int:
    """Largest cluster solved as one QP: JOINT_MAX_DRONES, fewer over long windows (about
    JOINT_DRONE_STEPS drone-steps)."""
    return max(1, min(JOINT_MAX_DRONES, JOINT_DRONE_STEPS // max(steps, 1)))


def plan_transition(
    show: Show,
    start_m: np.ndarray,
    goal_m: np.ndarray,
    steps: int,
    dt_s: float,
    stats: TransitionStats,
    progress: ProgressFn | None = None,
    map_fn: MapFn = serial_map,
    time_limit: TimeLimit | None = None,
) -> Iterate:
    """Plan every drone from start to goal (both (n, 3), at rest) in `steps` steps of dt_s.

    Each round plans every cluster against the same snapshot of the others, so the clusters
    of a round are independent work items (`map_fn` may run them anywhere); a re-check then
    merges clusters whose repairs now conflict, and the next round plans those again.
    """
    t0 = time.perf_counter()
    limits = show.limits
    displacement = goal_m - start_m
    profile = choose_profile(displacement, steps, dt_s, limits)
    if profile is None:
        needs = np.array([min_duration_s(d, limits) for d in displacement])
        worst = int(np.argmax(needs))
        raise InfeasibleError(
            f"transition {stats.source} -> {stats.target}: {drone_name(worst)} must fly "
            f"{np.linalg.norm(displacement[worst]):.1f} m, which takes at least {needs[worst]:.1f} s at the fleet's "
            f"limits, but the transition lasts {steps * dt_s:.1f} s",
            hint=f"make the transition at least {np.ceil(needs.max() * 1.1):.0f} s long, move the formations "
            "closer, or raise the speed and acceleration limits",
        )
    positions, velocities, accel = straight_lines(start_m, goal_m, profile)
    margins = margins_for(show, dt_s)
    options = SCPOptions.of(show)
    n = len(start_m)
    # Drones near a cluster when it starts: those it could meet within two first trust-region
    # steps. Others that a repair brings close are caught by the re-check and merged.
    reach = margins.separation_m + margins.neighbour_m + 2.0 * options.trust_radius_m
    label = f"{stats.source} -> {stats.target}"

    found = _conflicts(show, positions, margins)
    stats.conflicting_pairs, stats.zone_conflicts = found.pair_count, found.zone_count
    conflicted = len(np.unique(np.concatenate([found.pair_i, found.pair_j])))
    if conflicted > LAYERED_FROM_SHARE * n:
        straight = found
        for made in _crowded_guesses(show, start_m, goal_m, steps, dt_s, profile, found, margins):
            guess, name = made
            checked = _conflicts(show, guess.positions_m, margins)
            # Kept with less than half the straight lines' conflicts, and fewer than a
            # guess kept before it.
            if checked.pair_count < straight.pair_count / 2 and (
                stats.straight_line_pairs is None or checked.pair_count < found.pair_count
            ):
                positions, velocities, accel = (
                    guess.positions_m,
                    guess.velocities_mps,
                    guess.accelerations_mps2,
                )
                stats.initial_guess = name
                stats.straight_line_pairs = straight.pair_count
                found = checked
                stats.conflicting_pairs = found.pair_count
            if found.clean:
                break
    if stats.straight_line_pairs is None:  # straight lines kept: split their symmetric pairs
        split = _split_guess(show, start_m, goal_m, profile, found, margins)
        if split is not None:
            guess, pairs, split_m = split
            positions, velocities, accel = (
                guess.positions_m,
                guess.velocities_mps,
                guess.accelerations_mps2,
            )
            stats.initial_guess = (
                f"straight lines, {pairs} symmetric pair(s) split +-{split_m / 2:.2f} m"
            )
            stats.straight_line_pairs = found.pair_count
            found = _conflicts(show, positions, margins)
            stats.conflicting_pairs = found.pair_count
    reference = positions.copy()
    # The initial guess tracks itself exactly: only its control term counts.
    stats.reference_cost = float(dt_s * (show.control_weight @ (accel**2).sum(axis=(1, 2))))
    pair_i, pair_j, flagged = found.pair_i, found.pair_j, found.flagged
    groups = clusters(n, pair_i, pair_j, flagged)
    if not groups and progress is not None:
        progress(label, 0, 0)  # a clean transition is reported too (one line per transition)
    deadline_s, limit_s = (None, None) if time_limit is None else time_limit.deadline()
    for repair_round in range(MAX_REPAIR_ROUNDS):
        pad = round(WINDOW_PAD_S * 2**repair_round / dt_s)
        if not groups:
            break
        if deadline_s is not None and limit_s is not None and time.time() >= deadline_s:
            raise _round_timeout(label, found, margins, repair_round, limit_s)
        round_label = label if repair_round == 0 else f"{label} (repair round {repair_round + 1})"
        if progress is not None:
            progress(round_label, 0, len(groups))
        neighbourhood = _Neighbourhood(positions, reach)
        first_k, last_k = _conflict_spans(n, steps, found)
        jobs = []
        for drones in groups:
            outside = neighbourhood.around(positions, drones)
            k0, k1 = _window(first_k[drones].min(), last_k[drones].max(), pad, steps)
            window = slice(k0, k1 + 1)
            cluster = Cluster(
                drones=drones,
                dt_s=dt_s,
                start_m=positions[drones, k0],
                goal_m=positions[drones, k1],
                reference_m=reference[drones, window],
                tracking_weight=show.tracking_weight[drones],
                control_weight=show.control_weight[drones],
                others_m=positions[outside, window],
                limits=limits,
                zones=show.zones,
                fence=show.fence,
                margins=margins,
                start_velocity_mps=velocities[drones, k0],
                goal_velocity_mps=velocities[drones, k1],
            )
            initial = Iterate(
                positions[drones, window], velocities[drones, window], accel[drones, k0:k1]
            )
            whole = k0 == 0 and k1 == steps
            jobs.append(
                ClusterJob(
                    cluster,
                    initial,
                    options,
                    joint_limit(k1 - k0),
                    k0,
                    whole,
                    deadline_s,
                    limit_s,
                )
            )
        for done, outcome in enumerate(map_fn(run_cluster_job, jobs), start=1):
            if outcome.failure is not None:
                raise outcome.failure.error(label)
            k0 = outcome.first_step
            window = slice(k0, k0 + outcome.iterate.accelerations_mps2.shape[1] + 1)
            positions[outcome.drones, window] = outcome.iterate.positions_m
            velocities[outcome.drones, window] = outcome.iterate.velocities_mps
            accel[outcome.drones, k0 : window.stop - 1] = outcome.iterate.accelerations_mps2
            stats.clusters.extend(outcome.results)
            if progress is not None:
                progress(round_label, done, len(groups))
        found = _conflicts(show, positions, margins)
        pair_i, pair_j, flagged = found.pair_i, found.pair_j, found.flagged
        if found.clean:
            groups = []
            break
        # Merge the new conflicts with the clusters they touch, and plan those again.
        edges_i = [pair_i] + [g[:-1] for g in groups if len(g) > 1]
        edges_j = [pair_j] + [g[1:] for g in groups if len(g) > 1]
        ei, ej = np.concatenate(edges_i), np.concatenate(edges_j)
        _, labels = connected_components(
            coo_matrix((np.ones(len(ei)), (ei, ej)), shape=(n, n)), directed=False
        )
        involved = np.unique(np.concatenate([pair_i, pair_j, flagged]))
        groups = [np.nonzero(labels == lab)[0] for lab in np.unique(labels[involved])]
    if groups:
        raise InfeasibleError(
            f"transition {stats.source} -> {stats.target}: conflicts remain after {MAX_REPAIR_ROUNDS} repair rounds",
            hint="lengthen the transition or increase formation spacing",
        )
    stats.plan_s = time.perf_counter() - t0
    return Iterate(positions, velocities, accel)


class _Neighbourhood:
    """Which drones come near a set of drones at the same instant, over a whole transition.

    One KD-tree over (x, y, z, sample index x a spacing larger than any radius): in the
    Chebyshev norm, points of different samples are never within the radius.
    """

    def __init__(self, positions_m: np.ndarray, radius_m: float) -> None:
        samples = positions_m.shape[1]
        self.samples = samples
        self.radius_m = radius_m
        self._separation = 10.0 * radius_m + 1.0
        self._points = self._stamp(positions_m)
        self._tree = cKDTree(self._points)

    def _stamp(self, positions_m: np.ndarray) -> np.ndarray:
        count, samples, _ = positions_m.shape
        stamp = np.broadcast_to(
            np.arange(samples, dtype=float)[None, :, None] * self._separation, (count, samples, 1)
        )
        return np.concatenate([positions_m, stamp], axis=2).reshape(-1, 4)

    def around(self, positions_m: np.ndarray, members: np.ndarray) -> np.ndarray:
        """Drones (not in members) within radius of a member at some sample."""
        hits = self._tree.query_ball_point(
            self._stamp(positions_m[members]), self.radius_m, p=np.inf, return_sorted=False
        )
        found = np.unique(np.concatenate([np.asarray(h, dtype=int) for h in hits])) // self.samples
        return np.setdiff1d(np.unique(found), members)


@contextmanager
def _located(show: Show, loc: Loc) -> Iterator[None]:
    """Name the script field (and line) that an infeasibility comes from."""
    try:
        yield
    except InfeasibleError as exc:
        raise exc.located(show.script_path, field_path(loc), show.locate(loc)) from exc


@dataclass
class _Piece:
    positions_m: np.ndarray  # (n, M+1, 3)
    velocities_mps: np.ndarray
    accelerations_mps2: np.ndarray  # (n, M, 3)
    colors_rgb: np.ndarray  # (n, M+1, 3)
    dt_s: float
    kind: str
    source: str
    target: str


def _hold(
    positions_m: np.ndarray, colours: np.ndarray, duration_s: float, dt_s: float, name: str
) -> _Piece:
    steps = round(duration_s / dt_s)
    n = len(positions_m)
    return _Piece(
        np.repeat(positions_m[:, None], steps + 1, axis=1),
        np.zeros((n, steps + 1, 3)),
        np.zeros((n, steps, 3)),
        np.repeat(colours[:, None], steps + 1, axis=1),
        dt_s,
        "hold",
        name,
        name,
    )


def _blend(start_rgb: np.ndarray, end_rgb: np.ndarray, steps: int) -> np.ndarray:
    w = np.linspace(0.0, 1.0, steps + 1)[None, :, None]
    return (1.0 - w) * start_rgb[:, None, :] + w * end_rgb[:, None, :]


def _looks(target: FormationTarget, goals_m: np.ndarray, in_slot: np.ndarray) -> lights.Look:
    """Each drone's light settings (n,) in `target`, after the assignment to goals_m (n, 3)."""
    m = len(target.slots_m)
    program = target.lights or lights.solid(target.color_rgb, m)
    return lights.drone_looks(program, lights.slot_indices(goals_m, in_slot, target.slots_m))


def _lit(
    looks: lights.Look, previous: np.ndarray, transition_s: float, t0_s: float, piece: _Piece
) -> np.ndarray:
    """The colours (n, M+1, 3) of a piece that starts t0_s after the transition into the
    formation began, from the colours (n, 3) the drones showed before it."""
    times = t0_s + piece.dt_s * np.arange(piece.positions_m.shape[1])
    return lights.evaluate(looks, previous, transition_s, times)


def _vertical(
    show: Show, start_m: np.ndarray, goal_m: np.ndarray, duration_s: float, dt_s: float, what: str
) -> Iterate:
    steps = round(duration_s / dt_s)
    profile = choose_profile(goal_m - start_m, steps, dt_s, show.limits)
    if profile is None:
        need = max(min_duration_s(d, show.limits) for d in goal_m - start_m)
        raise InfeasibleError(
            f"{what} of {duration_s} s is too short: it needs at least {need:.1f} s at the "
            "fleet's climb/descent and acceleration limits",
            hint=f"set the {what} duration to {np.ceil(need * 1.1):.0f} s or more",
        )
    p, v, a = straight_lines(start_m, goal_m, profile)
    return Iterate(p, v, a)


def plan_show(
    show: Show,
    progress: ProgressFn | None = None,
    map_fn: MapFn = serial_map,
    time_limit_s: float | None = None,
) -> PlanResult:
    """The whole show as one exact ZOH trajectory, with per-transition statistics. Planning
    stops with a SolverError (status "TimeLimit") past time_limit_s for the whole show
    (DEFAULT_TIME_LIMIT_S when None) or planner.transition_time_limit_s for one transition."""
    limit = TimeLimit(
        DEFAULT_TIME_LIMIT_S if time_limit_s is None else time_limit_s,
        show.planner.transition_time_limit_s,
    )
    timeline = show.timeline
    n = show.n_drones
    off = np.zeros((n, 3))
    pieces: list[_Piece] = []
    transitions: list[TransitionStats] = []
    assign_s = 0.0
    t_plan = time.perf_counter()

    if timeline.takeoff is not None:
        lifted = show.homes_m + np.array([0.0, 0.0, timeline.takeoff.altitude_m])
        leg = _vertical(
            show, show.homes_m, lifted, timeline.takeoff.duration_s, timeline.step_s, "takeoff"
        )
        steps = leg.accelerations_mps2.shape[1]
        pieces.append(
            _Piece(
                leg.positions_m,
                leg.velocities_mps,
                leg.accelerations_mps2,
                np.zeros((n, steps + 1, 3)),
                timeline.step_s,
                "takeoff",
                "homes",
                "takeoff",
            )
        )
        current, current_name, colours = lifted, "takeoff", off
        remaining = timeline.keyframes
    else:
        first = timeline.keyframes[0]
        target = show.formations[first.formation]
        t0 = time.perf_counter()
        current, in_slot = assign(show.homes_m, target.slots_m, target.parking_m)
        assign_s += time.perf_counter() - t0
        looks = _looks(target, current, in_slot)
        current_name = first.formation
        hold = _hold(current, off, first.hold_s, timeline.step_s, current_name)
        hold.colors_rgb = _lit(looks, off, 0.0, 0.0, hold)
        colours = hold.colors_rgb[:, -1]
        if first.hold_s > 0:
            pieces.append(hold)
        remaining = timeline.keyframes[1:]

    first_index = len(timeline.keyframes) - len(remaining)
    for index, key in enumerate(remaining, start=first_index):
        target = show.formations[key.formation]
        dt = key.step_s or timeline.step_s
        t0 = time.perf_counter()
        goals, in_slot = assign(current, target.slots_m, target.parking_m)
        elapsed = time.perf_counter() - t0
        assign_s += elapsed
        with _located(show, ("timeline", "keyframes", index, "transition_s")):
            if isinstance(key.transition_s, str):  # AUTO
                stats, leg = _shortest_transition(
                    show,
                    current,
                    goals,
                    dt,
                    (current_name, key.formation),
                    "transition",
                    elapsed,
                    progress,
                    map_fn,
                    limit,
                )
            else:
                steps = round(key.transition_s / dt)
                stats = TransitionStats(
                    current_name, key.formation, key.transition_s, steps, dt, assign_s=elapsed
                )
                leg = plan_transition(
                    show, current, goals, steps, dt, stats, progress, map_fn, limit
                )
        steps = stats.steps
        transitions.append(stats)
        looks = _looks(target, goals, in_slot)
        piece = _Piece(
            leg.positions_m,
            leg.velocities_mps,
            leg.accelerations_mps2,
            np.empty(0),
            dt,
            "transition",
            current_name,
            key.formation,
        )
        flown_s = steps * dt  # the transition's duration, as planned
        piece.colors_rgb = _lit(looks, colours, flown_s, 0.0, piece)
        pieces.append(piece)
        hold = _hold(goals, colours, key.hold_s, timeline.step_s, key.formation)
        hold.colors_rgb = _lit(looks, colours, flown_s, flown_s, hold)
        current, current_name, colours = goals, key.formation, hold.colors_rgb[:, -1]
        if key.hold_s > 0:
            pieces.append(hold)

    if timeline.landing is not None:
        landing = timeline.landing
        altitude = landing.altitude_m or (timeline.takeoff.altitude_m if timeline.takeoff else 0.0)
        lift = np.array([0.0, 0.0, altitude])
        above, elapsed = show.homes_m + lift, 0.0
        if landing.homes == "any":
            t0 = time.perf_counter()
            above, _ = assign(current, above)
            elapsed = time.perf_counter() - t0
            assign_s += elapsed
        # else every drone returns to its own home: a fixed assignment, so paths may cross.
        spots = above - lift
        with _located(show, ("timeline", "landing", "transition_s")):
            try:
                if isinstance(landing.transition_s, str):  # AUTO
                    stats, leg = _shortest_transition(
                        show,
                        current,
                        above,
                        timeline.step_s,
                        (current_name, "homes"),
                        "landing",
                        elapsed,
                        progress,
                        map_fn,
                        limit,
                    )
                else:
                    steps = round(landing.transition_s / timeline.step_s)
                    stats = TransitionStats(
                        current_name,
                        "homes",
                        landing.transition_s,
                        steps,
                        timeline.step_s,
                        assign_s=elapsed,
                    )
                    leg = plan_transition(
                        show,
                        current,
                        above,
                        steps,
                        timeline.step_s,
                        stats,
                        progress,
                        map_fn,
                        limit,
                    )
            except InfeasibleError as exc:
                if landing.homes == "any":
                    raise
                # Own homes fix the assignment; the minimum-distance one crosses far less.
                also = "or let the fleet land on any home spot (timeline.landing.homes: any)"
                hint = f"{exc.hint}, {also}" if exc.hint else also
                raise InfeasibleError(exc.message, hint=hint) from exc
        transitions.append(stats)
        steps = stats.steps
        pieces.append(
            _Piece(
                leg.positions_m,
                leg.velocities_mps,
                leg.accelerations_mps2,
                _blend(colours, off, steps),
                timeline.step_s,
                "landing",
                current_name,
                "above homes",
            )
        )
        down = _vertical(show, above, spots, landing.descent_s, timeline.step_s, "landing descent")
        d_steps = down.accelerations_mps2.shape[1]
        pieces.append(
            _Piece(
                down.positions_m,
                down.velocities_mps,
                down.accelerations_mps2,
                np.zeros((n, d_steps + 1, 3)),
                timeline.step_s,
                "descent",
                "above homes",
                "homes",
            )
        )

    if not pieces:
        pieces.append(_hold(current, colours, 0.0, timeline.step_s, current_name))
    trajectory = _assemble(pieces)
    return PlanResult(trajectory, transitions, assign_s, time.perf_counter() - t_plan - assign_s)


def _piece_violation(
    show: Show, leg: Iterate, dt_s: float, kind: SegmentKind, source: str, target: str
) -> str | None:
    """The verifier's first violation in one planned transition on its own, or None."""
    steps = leg.accelerations_mps2.shape[1]
    n = show.n_drones
    timeline = show.timeline
    if timeline.takeoff is None and source in show.formations:
        # The piece starts in `source`, not in the show's first formation.
        timeline = timeline.model_copy(update={"keyframes": [Keyframe(formation=source)]})
    piece = ShowTrajectory(
        times_s=dt_s * np.arange(steps + 1),
        positions_m=leg.positions_m,
        velocities_mps=leg.velocities_mps,
        accelerations_mps2=leg.accelerations_mps2,
        colors_rgb=np.zeros((n, steps + 1, 3)),
        segments=(Segment(kind, 0, steps, source, target),),
    )
    found = verify(replace(show, timeline=timeline), piece)
    if found.passed:
        return None
    return "verification failed: " + found.failure_message().splitlines()[-1]


def _shortest_transition(
    show: Show,
    start_m: np.ndarray,
    goal_m: np.ndarray,
    dt_s: float,
    names: tuple[str, str],
    kind: SegmentKind,
    assign_s: float,
    progress: ProgressFn | None,
    map_fn: MapFn,
    limit: TimeLimit,
) -> tuple[TransitionStats, Iterate]:
    """`transition_s: auto`: the shortest duration on the step grid that plans and verifies
    (showc.plan.duration), its statistics (with the search) and its plan."""
    source, target = names
    displacement = goal_m - start_m
    bound, any_path, worst = bounds_s(displacement, show.limits)
    first = first_steps(displacement, bound, dt_s, show.limits)
    search = DurationSearch(bound, any_path, worst, first * dt_s, RESOLUTION * bound)

    def attempt(steps: int) -> Outcome[tuple[TransitionStats, Iterate]]:
        stats = TransitionStats(
            source, target, round(steps * dt_s, 9), steps, dt_s, assign_s=assign_s
        )
        try:
            leg = plan_transition(
                show, start_m, goal_m, steps, dt_s, stats, progress, map_fn, limit
            )
        except (InfeasibleError, SolverError) as exc:
            if limit.show_exhausted():
                raise
            return Outcome(None, failure_reason(exc))
        problem = _piece_violation(show, leg, dt_s, kind, source, target)
        return Outcome(None, problem) if problem else Outcome((stats, leg))

    max_steps = MAX_DRONE_STEPS // max(show.n_drones, 1)
    _, (stats, leg) = shortest(search, first, dt_s, attempt, f"{source} -> {target}", max_steps)
    stats.duration_search = search
    return stats, leg


def _assemble(pieces: list[_Piece]) -> ShowTrajectory:
    """One trajectory from consecutive pieces. Consumes the list: each piece is released
    once copied, so a large show is not held twice."""
    n = pieces[0].positions_m.shape[0]
    total = sum(piece.accelerations_mps2.shape[1] for piece in pieces)
    times = np.zeros(total + 1)
    positions = np.empty((n, total + 1, 3))
    velocities = np.empty((n, total + 1, 3))
    colours = np.empty((n, total + 1, 3))
    accels = np.empty((n, total, 3))
    positions[:, 0] = pieces[0].positions_m[:, 0]
    velocities[:, 0] = pieces[0].velocities_mps[:, 0]
    colours[:, 0] = pieces[0].colors_rgb[:, 0]
    segments = []
    sample = 0
    t = 0.0
    while pieces:
        piece = pieces.pop(0)
        steps = piece.accelerations_mps2.shape[1]
        part = slice(sample + 1, sample + steps + 1)
        times[part] = t + piece.dt_s * np.arange(1, steps + 1)
        positions[:, part] = piece.positions_m[:, 1:]
        velocities[:, part] = piece.velocities_mps[:, 1:]
        colours[:, part] = piece.colors_rgb[:, 1:]
        accels[:, sample : sample + steps] = piece.accelerations_mps2
        segments.append(Segment(piece.kind, sample, sample + steps, piece.source, piece.target))  # type: ignore[arg-type]
        sample += steps
        t += steps * piece.dt_s
    return ShowTrajectory(
        times_s=times,
        positions_m=positions,
        velocities_mps=velocities,
        accelerations_mps2=accels,
        colors_rgb=colours,
        segments=tuple(segments),
    )
