"""Shortest transitions: `transition_s: auto` and `showc compile --min-duration`.

A transition between two assigned sets of positions, at rest at both ends, is searched on its
planning step grid for the shortest duration at which the planner finds a plan that the
independent verifier accepts:

1. Lower bounds, per drone from its displacement d_i (3,) and the fleet's limits:
   - `bound_s`: rest to rest along the straight line (`profile.min_duration_s`): the
     2 sqrt(D / a_max) triangle, or the trapezoid at the speed the horizontal, climb and
     descent cones allow along that line; the fleet's largest. Every straight-line plan
     (the planner's initial guess) needs at least this.
   - `any_path_bound_s`: whatever the path: the largest of 2 sqrt(D / a_max), the horizontal
     rest-to-rest time at max_speed_xy and the vertical one at the climb or descent speed.
2. The first try is the shortest step count whose synchronized straight-line profile fits
   every drone's limits (`profile_s`, at most a few steps above `bound_s`).
3. Failing that, the duration grows by GROWTH per try until a try verifies, then bisects
   between the longest failure and the shortest success down to RESOLUTION of the bound
   (at least one step). At most MAX_TRIES plans in all.

A try fails when the planner raises (conflicts left, infeasible subproblem, solver failure,
its transition time limit) or the verifier finds a violation in the planned transition.
Feasibility need not be monotone in the duration: the result is the shortest verified
duration the search met, never one that was not verified.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any, Generic, TypeVar

import numpy as np

from showc.errors import InfeasibleError, SolverError
from showc.plan.profile import choose_profile, min_duration_s
from showc.show.model import Show
from showc.show.schema import AUTO, Limits

GROWTH = 1.25  # duration factor per failed try while no try has verified
RESOLUTION = 0.02  # bisection stops when the bracket is this share of the bound (or 1 step)
MAX_TRIES = 14  # plans per transition, growth and bisection together
MAX_PROFILE_SCAN = 200  # steps above the bound scanned for a straight-line profile that fits

T = TypeVar("T")


def bounds_s(displacement_m: np.ndarray, limits: Limits) -> tuple[float, float, int]:
    """(straight-line bound, any-path bound, the drone that sets the first) for displacements
    (n, 3) in metres, in seconds."""
    if len(displacement_m) == 0:
        return 0.0, 0.0, 0
    straight = np.array([min_duration_s(d, limits) for d in displacement_m])
    a = limits.max_accel_mps2
    flat = displacement_m * np.array([1.0, 1.0, 0.0])
    upright = displacement_m * np.array([0.0, 0.0, 1.0])
    any_path = np.maximum.reduce(
        [
            2.0 * np.sqrt(np.linalg.norm(displacement_m, axis=1) / a),
            np.array([min_duration_s(d, limits) for d in flat]),
            np.array([min_duration_s(d, limits) for d in upright]),
        ]
    )
    worst = int(np.argmax(straight))
    return float(straight[worst]), float(any_path.max()), worst


def first_steps(displacement_m: np.ndarray, bound_s: float, dt_s: float, limits: Limits) -> int:
    """The fewest steps of dt_s (at least 1) whose synchronized straight-line profile fits
    every drone's limits."""
    steps = max(1, math.ceil(bound_s / dt_s - 1e-9))
    for candidate in range(steps, steps + MAX_PROFILE_SCAN):
        if choose_profile(displacement_m, candidate, dt_s, limits) is not None:
            return candidate
    return steps + MAX_PROFILE_SCAN  # the search grows from here; planning reports the rest


@dataclass(frozen=True)
class Try:
    duration_s: float
    steps: int
    verified: bool
    reason: str  # "verified", or why the try failed
    time_s: float  # wall clock of planning and verifying it

    def to_report(self) -> dict[str, Any]:
        return {
            "duration_s": self.duration_s,
            "verified": self.verified,
            "reason": self.reason,
            "time_s": self.time_s,
        }


@dataclass
class DurationSearch:
    """What the search for one transition's shortest duration found (for report.json)."""

    bound_s: float  # straight-line rest-to-rest bound (module docstring)
    any_path_bound_s: float
    bound_drone: int  # the drone whose displacement sets bound_s
    profile_s: float  # first try: the shortest straight-line profile on the step grid
    resolution_s: float
    chosen_s: float = math.nan
    tries: list[Try] = field(default_factory=list)
    time_s: float = 0.0

    def to_report(self) -> dict[str, Any]:
        return {
            "bound_s": self.bound_s,
            "any_path_bound_s": self.any_path_bound_s,
            "bound_drone": self.bound_drone,
            "profile_s": self.profile_s,
            "chosen_s": self.chosen_s,
            "ratio_to_bound": self.chosen_s / self.bound_s if self.bound_s > 0 else None,
            "resolution_s": self.resolution_s,
            "tries": [t.to_report() for t in self.tries],
            "time_s": self.time_s,
        }


@dataclass(frozen=True)
class Outcome(Generic[T]):
    """One try's result: the plan when it verified, else why not."""

    plan: T | None
    reason: str = "verified"


Attempt = Callable[[int], Outcome[T]]  # steps -> outcome


def shortest(
    search: DurationSearch,
    start_steps: int,
    dt_s: float,
    attempt: Attempt[T],
    label: str,
    max_steps: int | None = None,
) -> tuple[int, T]:
    """The fewest steps (from start_steps up) for which `attempt` verifies, and its plan.
    Records every try in `search`; InfeasibleError naming `label` when no try verifies
    within MAX_TRIES (or past max_steps)."""
    t0 = time.perf_counter()
    resolution = max(1, math.ceil(search.resolution_s / dt_s - 1e-9))
    best: tuple[int, T] | None = None
    failed = start_steps - 1  # below the first try no straight-line profile fits
    steps = start_steps

    def run(count: int) -> bool:
        nonlocal best, failed
        t = time.perf_counter()
        outcome = attempt(count)
        ok = outcome.plan is not None
        search.tries.append(Try(count * dt_s, count, ok, outcome.reason, time.perf_counter() - t))
        if outcome.plan is not None:
            best = (count, outcome.plan)
        else:
            failed = max(failed, count)
        return ok

    while len(search.tries) < MAX_TRIES and (max_steps is None or steps <= max_steps):
        if run(steps):
            break
        steps = max(steps + 1, math.ceil(steps * GROWTH))
    while best is not None and len(search.tries) < MAX_TRIES and best[0] - failed > resolution:
        run((failed + best[0]) // 2)
    search.time_s = time.perf_counter() - t0
    if best is None:
        last = search.tries[-1] if search.tries else None
        raise InfeasibleError(
            f"transition {label}: no duration from {start_steps * dt_s:.2f} s (the limits' "
            f"bound {search.bound_s:.2f} s) to {(steps if last is None else last.steps) * dt_s:.2f} s "
            f"verified in {len(search.tries)} tries"
            + ("" if last is None else f"; the last: {last.reason}"),
            hint="give transition_s in seconds, increase formation spacing, or relax the limits",
        )
    search.chosen_s = round(best[0] * dt_s, 9)
    return best


def failure_reason(exc: InfeasibleError | SolverError) -> str:
    """One line for a failed try."""
    return exc.message.splitlines()[0]


def every_transition_auto(show: Show) -> Show:
    """The show with every transition's duration left to the search (`--min-duration`): each
    keyframe reached by a transition, and the landing's."""
    timeline = show.timeline
    keys = [
        key
        if k == 0 and timeline.takeoff is None
        else key.model_copy(update={"transition_s": AUTO})
        for k, key in enumerate(timeline.keyframes)
    ]
    landing = (
        None
        if timeline.landing is None
        else timeline.landing.model_copy(update={"transition_s": AUTO})
    )
    return replace(
        show, timeline=timeline.model_copy(update={"keyframes": keys, "landing": landing})
    )
