"""Checks of a resolved show that need no planner: what `showc validate` runs, and what
`showc compile` runs before assigning or planning anything.

Each check is a valid lower bound, so it never refuses a show the planner could fly:
- takeoff and descent: every drone flies the same vertical rest-to-rest line, so the
  planner's own profile test is exact (`choose_profile`);
- transitions: which drone flies to which slot is decided later, but every drone must reach
  some position of the next formation (a slot or a parking position) and every slot must be
  reached from some position of the previous one. The time to the nearest such position is
  a lower bound for that drone, whatever the assignment and whatever the path: at least
  2 sqrt(D / a_max) for a 3-D distance D, D_xy / v_xy (+ v_xy / a_max) horizontally and the
  same with the climb or descent speed vertically (rest to rest; each component's speed
  and acceleration are at most the fleet's limits). The largest of these over the fleet
  bounds the transition's duration from below.
Geometry checks (slots too close, homes in zones, takeoff columns across zones or above the
fence) are part of `showc.show.model.resolve`.
"""

from __future__ import annotations

import numpy as np

from showc.errors import InfeasibleError, Problem
from showc.plan.profile import choose_profile, min_duration_s
from showc.show.model import FormationTarget, Loc, Problems, Show
from showc.show.schema import Limits

# Durations are refused only below the bound by more than this share (the verifier's own
# tolerance on the limits is 1e-6).
BOUND_TOLERANCE = 1e-6
BOUND_TOLERANCE_S = 1e-6  # and by more than this (rounding in distances of ~0 m)


def rest_to_rest_s(distance_m: np.ndarray, speed_mps: float, accel_mps2: float) -> np.ndarray:
    """Shortest rest-to-rest time (n,) over distances (n,) with |v| <= speed, |a| <= accel."""
    d = np.asarray(distance_m, dtype=float)
    triangle = 2.0 * np.sqrt(d / accel_mps2)
    trapezoid = d / speed_mps + speed_mps / accel_mps2
    return np.where(d >= speed_mps * speed_mps / accel_mps2, trapezoid, triangle)


def _vertical_s(dz_m: np.ndarray, limits: Limits) -> np.ndarray:
    """Rest-to-rest time of a vertical displacement (n,), signed (+ up)."""
    up = rest_to_rest_s(np.clip(dz_m, 0.0, None), limits.max_speed_up_mps, limits.max_accel_mps2)
    down = rest_to_rest_s(
        np.clip(-dz_m, 0.0, None), limits.max_speed_down_mps, limits.max_accel_mps2
    )
    return np.where(dz_m >= 0, up, down)


def reach_bound_s(
    from_m: np.ndarray, candidates_m: np.ndarray, limits: Limits, *, towards: bool = True
) -> np.ndarray:
    """A lower bound (k,) on the time from each point of `from_m` (k, 3) to the nearest of
    `candidates_m` (c, 3) (towards=False: from the nearest candidate to each point), at rest at
    both ends. The largest of three bounds, each minimized over the candidates on its own: 3-D
    distance with the acceleration limit, horizontal and vertical distance with their speeds."""
    # Imported here, not with the module: a script refused while it is read (most hostile
    # input) is refused without scipy's import, a third of `showc validate`'s start-up CPU.
    from scipy.spatial import cKDTree

    a = limits.max_accel_mps2
    fast = {"balanced_tree": False, "compact_nodes": False}  # built once, queried once
    d3, _ = cKDTree(candidates_m, **fast).query(from_m, k=1)
    dxy, _ = cKDTree(candidates_m[:, :2], **fast).query(from_m[:, :2], k=1)
    bound = np.maximum(
        2.0 * np.sqrt(d3 / a), rest_to_rest_s(dxy, limits.max_speed_xy_mps, limits.max_accel_mps2)
    )
    # Vertically: the nearest candidate height above and below each point.
    heights = np.sort(candidates_m[:, 2])
    z = from_m[:, 2]
    above = np.searchsorted(heights, z, side="left")
    below = np.searchsorted(heights, z, side="right") - 1
    up = np.where(above < len(heights), heights[np.minimum(above, len(heights) - 1)] - z, np.inf)
    down = np.where(below >= 0, z - heights[np.maximum(below, 0)], np.inf)
    sign = 1.0 if towards else -1.0  # a candidate above a target is a drone descending to it
    rise = _vertical_s(sign * np.where(np.isfinite(up), up, 0.0), limits)
    fall = _vertical_s(-sign * np.where(np.isfinite(down), down, 0.0), limits)
    vertical = np.minimum(
        np.where(np.isfinite(up), rise, np.inf), np.where(np.isfinite(down), fall, np.inf)
    )
    return np.maximum(bound, vertical)


def _occupied(formation: FormationTarget, n: int) -> np.ndarray:
    """Positions surely occupied while the fleet holds a formation: every slot (the
    assignment fills them first), and the parking positions when all of them are needed."""
    spare = n - len(formation.slots_m)
    if spare > 0 and len(formation.parking_m) == spare:
        return np.vstack([formation.slots_m, formation.parking_m])
    return formation.slots_m


def _possible(formation: FormationTarget, n: int) -> np.ndarray:
    """Every position a drone may hold in a formation: slots, and parking when needed."""
    if n > len(formation.slots_m) and len(formation.parking_m):
        return np.vstack([formation.slots_m, formation.parking_m])
    return formation.slots_m


def _most_s(points_m: np.ndarray, limits: Limits) -> float:
    """An upper bound on `reach_bound_s` between any of these points (k, 3): each of its
    three parts at the extent of their bounding box (so checks below it can be skipped)."""
    extent = points_m.max(axis=0) - points_m.min(axis=0)
    a = limits.max_accel_mps2
    slowest_z = min(limits.max_speed_up_mps, limits.max_speed_down_mps)
    return float(
        max(
            2.0 * np.sqrt(np.linalg.norm(extent) / a),
            rest_to_rest_s(np.array([np.linalg.norm(extent[:2])]), limits.max_speed_xy_mps, a)[0],
            rest_to_rest_s(np.array([extent[2]]), slowest_z, a)[0],
        )
    )


def transition_bound_s(
    start_occupied_m: np.ndarray,
    start_possible_m: np.ndarray,
    goal_required_m: np.ndarray,
    goal_possible_m: np.ndarray,
    limits: Limits,
    duration_s: float = 0.0,
) -> tuple[float, np.ndarray]:
    """A lower bound on a transition's duration whatever the assignment: (seconds, the point
    that needs it, (3,)). Work is skipped once the answer cannot exceed `duration_s`: below
    the bounding-box bound, or after a first direction that already exceeds it."""
    every = np.vstack([start_possible_m, goal_possible_m])
    if _most_s(every, limits) <= duration_s:
        return 0.0, every[0]
    forward = reach_bound_s(start_occupied_m, goal_possible_m, limits, towards=True)
    i = int(np.argmax(forward))
    if forward[i] > duration_s:
        return float(forward[i]), start_occupied_m[i]
    backward = reach_bound_s(goal_required_m, start_possible_m, limits, towards=False)
    j = int(np.argmax(backward))
    if forward[i] >= backward[j]:
        return float(forward[i]), start_occupied_m[i]
    return float(backward[j]), goal_required_m[j]


def _check_vertical(
    show: Show, found: Problems, loc: Loc, what: str, dz_m: float, duration_s: float
) -> None:
    """Takeoff and descent: the planner's own profile test, exact for a vertical line."""
    step = show.timeline.step_s
    displacement = np.array([[0.0, 0.0, dz_m]])
    if choose_profile(displacement, round(duration_s / step), step, show.limits) is None:
        need = min_duration_s(displacement[0], show.limits)
        found.add(
            loc,
            f"{what} of {duration_s:g} s is too short: {'climbing' if dz_m > 0 else 'descending'} "
            f"{abs(dz_m):g} m takes at least {need:.1f} s at the fleet's climb/descent and "
            f"acceleration limits; set it to {np.ceil(need * 1.1):.0f} s or more",
        )


def _check_transition(
    limits: Limits,
    found: Problems,
    loc: Loc,
    label: str,
    duration_s: float | str,
    start: tuple[np.ndarray, np.ndarray],
    goal: tuple[np.ndarray, np.ndarray],
) -> None:
    if isinstance(duration_s, str):  # "auto": planning searches upward from the bound itself
        return
    need, where = transition_bound_s(start[0], start[1], goal[0], goal[1], limits, duration_s)
    if duration_s < need * (1.0 - BOUND_TOLERANCE) - BOUND_TOLERANCE_S:
        found.add(
            loc,
            f"transition {label} lasts {duration_s:g} s, but some drone (the one at "
            f"({where[0]:.2f}, {where[1]:.2f}, {where[2]:.2f})) takes at least {need:.2f} s at "
            "the fleet's limits whatever the assignment; make the transition at least "
            f"{np.ceil(need * 1.1):.0f} s long, move the formations closer, or raise the "
            "speed and acceleration limits",
        )


def preflight_problems(show: Show) -> list[Problem]:
    """Every duration the fleet's limits cannot meet, each at its script field and line."""
    found = Problems(show.locate)
    timeline = show.timeline
    n = show.n_drones
    takeoff, landing = timeline.takeoff, timeline.landing
    if takeoff is not None:
        _check_vertical(
            show,
            found,
            ("timeline", "takeoff", "duration_s"),
            "takeoff",
            takeoff.altitude_m,
            takeoff.duration_s,
        )
        lifted = show.homes_m + np.array([0.0, 0.0, takeoff.altitude_m])
        current, name = (lifted, lifted), "takeoff"
        keys = list(enumerate(timeline.keyframes))
    else:
        first = show.formations[timeline.keyframes[0].formation]
        current, name = (_occupied(first, n), _possible(first, n)), first.name
        keys = list(enumerate(timeline.keyframes))[1:]
    for k, key in keys:
        target = show.formations[key.formation]
        goal = (target.slots_m, _possible(target, n))
        loc: Loc = ("timeline", "keyframes", k, "transition_s")
        _check_transition(
            show.limits, found, loc, f"{name} -> {target.name}", key.transition_s, current, goal
        )
        current, name = (_occupied(target, n), _possible(target, n)), target.name
    if landing is not None:
        altitude = landing.altitude_m or (takeoff.altitude_m if takeoff else 0.0)
        above = show.homes_m + np.array([0.0, 0.0, altitude])
        _check_transition(
            show.limits,
            found,
            ("timeline", "landing", "transition_s"),
            f"{name} -> homes",
            landing.transition_s,
            current,
            (above, above),
        )
        _check_vertical(
            show,
            found,
            ("timeline", "landing", "descent_s"),
            "landing descent",
            -altitude,
            landing.descent_s,
        )
    return found.found


def preflight(show: Show) -> None:
    """Raise InfeasibleError naming every duration the limits cannot meet (file, line, field)."""
    problems = preflight_problems(show)
    if not problems:
        return
    file = show.script_path or "show script"
    lines = [p.render(file) for p in problems]
    if len(lines) == 1:
        raise InfeasibleError(lines[0])
    raise InfeasibleError(
        f"{file}: {len(lines)} problem(s)\n" + "\n".join(f"  {line}" for line in lines)
    )
