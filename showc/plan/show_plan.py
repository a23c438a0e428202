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
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from showc.errors import InfeasibleError
from showc.plan.assign import assign
from showc.plan.conflicts import close_pairs, close_zones, clusters, nearby
from showc.plan.profile import choose_profile, min_duration_s, straight_lines
from showc.plan.qp import SolverSettings
from showc.plan.scp import Cluster, ClusterResult, Iterate, Margins, solve_cluster
from showc.show.model import Loc, Show, fence_clearance, field_path
from showc.trajectory import Segment, ShowTrajectory

MAX_REPAIR_ROUNDS = 8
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
            "conflicting_pairs": self.conflicting_pairs,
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
        }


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


def _conflicts(
    show: Show, positions_m: np.ndarray, margins: Margins
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int, int]:
    """Pairs (i, j) and flagged drones whose chords break the planner's clearance."""
    pairs = close_pairs(positions_m, margins.separation_check_m)
    zones = close_zones(positions_m, show.zones, margins.zone_check_m)
    flagged = [zones.drone]
    if show.fence is not None:
        n = positions_m.shape[0]
        clearance = fence_clearance(show.fence, positions_m.reshape(-1, 3)).reshape(n, -1)
        flagged.append(np.nonzero((clearance < margins.altitude_m).any(axis=1))[0])
    return pairs.i, pairs.j, np.unique(np.concatenate(flagged)).astype(int), len(pairs), len(zones)


def plan_transition(
    show: Show,
    start_m: np.ndarray,
    goal_m: np.ndarray,
    steps: int,
    dt_s: float,
    stats: TransitionStats,
    progress: ProgressFn | None = None,
) -> Iterate:
    """Plan every drone from start to goal (both (n, 3), at rest) in `steps` steps of dt_s."""
    t0 = time.perf_counter()
    limits = show.limits
    displacement = goal_m - start_m
    profile = choose_profile(displacement, steps, dt_s, limits)
    if profile is None:
        needs = np.array([min_duration_s(d, limits) for d in displacement])
        worst = int(np.argmax(needs))
        raise InfeasibleError(
            f"transition {stats.source} -> {stats.target}: drone_{worst + 1:03d} must fly "
            f"{np.linalg.norm(displacement[worst]):.1f} m, which takes at least {needs[worst]:.1f} s at the fleet's "
            f"limits, but the transition lasts {steps * dt_s:.1f} s",
            hint=f"make the transition at least {np.ceil(needs.max() * 1.1):.0f} s long, move the formations "
            "closer, or raise the speed and acceleration limits",
        )
    positions, velocities, accel = straight_lines(start_m, goal_m, profile)
    reference = positions.copy()
    margins = margins_for(show, dt_s)
    settings = SolverSettings(
        tolerance=show.planner.ip_tolerance, regularization=show.planner.regularization
    )
    planner = show.planner
    n = len(start_m)
    # The straight-line guess tracks itself exactly: only its control term counts.
    stats.reference_cost = float(dt_s * (show.control_weight @ (accel**2).sum(axis=(1, 2))))

    pair_i, pair_j, flagged, n_pairs, n_zone = _conflicts(show, positions, margins)
    stats.conflicting_pairs, stats.zone_conflicts = n_pairs, n_zone
    groups = clusters(n, pair_i, pair_j, flagged)
    previous_groups: list[np.ndarray] = []
    for _round in range(MAX_REPAIR_ROUNDS):
        if not groups:
            break
        for done, drones in enumerate(groups):
            if progress is not None:
                progress(f"{stats.source} -> {stats.target}", done, len(groups))
            # Drones that could reach the cluster within the trust region's largest moves.
            reach = margins.separation_m + margins.neighbour_m + 2.0 * planner.trust_region_max_m
            outside = nearby(positions, drones, np.setdiff1d(np.arange(n), drones), reach)
            cluster = Cluster(
                drones=drones,
                dt_s=dt_s,
                start_m=start_m[drones],
                goal_m=goal_m[drones],
                reference_m=reference[drones],
                tracking_weight=show.tracking_weight[drones],
                control_weight=show.control_weight[drones],
                others_m=positions[outside],
                limits=limits,
                zones=show.zones,
                fence=show.fence,
                margins=margins,
            )
            initial = Iterate(positions[drones], velocities[drones], accel[drones])
            result = solve_cluster(
                cluster,
                initial,
                trust_radius_m=planner.trust_region_m,
                trust_min_m=planner.trust_region_min_m,
                trust_max_m=planner.trust_region_max_m,
                max_iterations=planner.max_iterations,
                tolerance=planner.convergence_tolerance,
                slack_penalty=planner.slack_penalty,
                solver=settings,
            )
            positions[drones] = result.iterate.positions_m
            velocities[drones] = result.iterate.velocities_mps
            accel[drones] = result.iterate.accelerations_mps2
            stats.clusters.append(result)
        if progress is not None:
            progress(f"{stats.source} -> {stats.target}", len(groups), len(groups))
        pair_i, pair_j, flagged, _, _ = _conflicts(show, positions, margins)
        if not len(pair_i) and not len(flagged):
            groups = []
            break
        # Merge the new conflicts with the clusters they touch, and plan those again.
        previous_groups = groups
        edges_i = [pair_i] + [g[:-1] for g in previous_groups if len(g) > 1]
        edges_j = [pair_j] + [g[1:] for g in previous_groups if len(g) > 1]
        ei, ej = np.concatenate(edges_i), np.concatenate(edges_j)
        _, labels = connected_components(
            coo_matrix((np.ones(len(ei)), (ei, ej)), shape=(n, n)), directed=False
        )
        involved = np.unique(np.concatenate([pair_i, pair_j, flagged]))
        groups = [np.nonzero(labels == label)[0] for label in np.unique(labels[involved])]
    if groups:
        raise InfeasibleError(
            f"transition {stats.source} -> {stats.target}: conflicts remain after {MAX_REPAIR_ROUNDS} repair rounds",
            hint="lengthen the transition or increase formation spacing",
        )
    stats.plan_s = time.perf_counter() - t0
    return Iterate(positions, velocities, accel)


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


def plan_show(show: Show, progress: ProgressFn | None = None) -> PlanResult:
    """The whole show as one exact ZOH trajectory, with per-transition statistics."""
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
        colours = np.where(in_slot[:, None], target.color_rgb[None, :], 0.0)
        current_name = first.formation
        if first.hold_s > 0:
            pieces.append(_hold(current, colours, first.hold_s, timeline.step_s, current_name))
        remaining = timeline.keyframes[1:]

    first_index = len(timeline.keyframes) - len(remaining)
    for index, key in enumerate(remaining, start=first_index):
        target = show.formations[key.formation]
        dt = key.step_s or timeline.step_s
        steps = round(key.transition_s / dt)
        t0 = time.perf_counter()
        goals, in_slot = assign(current, target.slots_m, target.parking_m)
        elapsed = time.perf_counter() - t0
        assign_s += elapsed
        stats = TransitionStats(
            current_name, key.formation, key.transition_s, steps, dt, assign_s=elapsed
        )
        with _located(show, ("timeline", "keyframes", index, "transition_s")):
            leg = plan_transition(show, current, goals, steps, dt, stats, progress)
        transitions.append(stats)
        new_colours = np.where(in_slot[:, None], target.color_rgb[None, :], 0.0)
        pieces.append(
            _Piece(
                leg.positions_m,
                leg.velocities_mps,
                leg.accelerations_mps2,
                _blend(colours, new_colours, steps),
                dt,
                "transition",
                current_name,
                key.formation,
            )
        )
        current, current_name, colours = goals, key.formation, new_colours
        if key.hold_s > 0:
            pieces.append(_hold(current, colours, key.hold_s, timeline.step_s, current_name))

    if timeline.landing is not None:
        landing = timeline.landing
        altitude = landing.altitude_m or (timeline.takeoff.altitude_m if timeline.takeoff else 0.0)
        above = show.homes_m + np.array([0.0, 0.0, altitude])
        steps = round(landing.transition_s / timeline.step_s)
        # Every drone returns to its own home: a fixed assignment, so paths may cross.
        stats = TransitionStats(current_name, "homes", landing.transition_s, steps, timeline.step_s)
        with _located(show, ("timeline", "landing", "transition_s")):
            leg = plan_transition(show, current, above, steps, timeline.step_s, stats, progress)
        transitions.append(stats)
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
        down = _vertical(
            show, above, show.homes_m, landing.descent_s, timeline.step_s, "landing descent"
        )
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


def _assemble(pieces: list[_Piece]) -> ShowTrajectory:
    times = [np.zeros(1)]
    positions = [pieces[0].positions_m[:, :1]]
    velocities = [pieces[0].velocities_mps[:, :1]]
    colours = [pieces[0].colors_rgb[:, :1]]
    accels = []
    segments = []
    sample = 0
    t = 0.0
    for piece in pieces:
        steps = piece.accelerations_mps2.shape[1]
        times.append(t + piece.dt_s * np.arange(1, steps + 1))
        positions.append(piece.positions_m[:, 1:])
        velocities.append(piece.velocities_mps[:, 1:])
        colours.append(piece.colors_rgb[:, 1:])
        accels.append(piece.accelerations_mps2)
        segments.append(Segment(piece.kind, sample, sample + steps, piece.source, piece.target))  # type: ignore[arg-type]
        sample += steps
        t += steps * piece.dt_s
    n = pieces[0].positions_m.shape[0]
    return ShowTrajectory(
        times_s=np.concatenate(times),
        positions_m=np.concatenate(positions, axis=1),
        velocities_mps=np.concatenate(velocities, axis=1),
        accelerations_mps2=np.concatenate(accels, axis=1) if accels else np.zeros((n, 0, 3)),
        colors_rgb=np.concatenate(colours, axis=1),
        segments=tuple(segments),
    )
