"""Planning some drones from a measured state over a window of steps.

The entry point that closed-loop re-planning (MPC) calls every control period: the drones
start where they were measured, follow the compiled plan as their reference, keep clear of
each other, of the predicted paths of the drones around them, of the no-fly zones and the
fence, within the fleet's limits, and rejoin the plan at the window's end (its position and
velocity there). The same SCP as the offline planner (`showc.plan.scp.solve_cluster`), on the
exact zero-order-hold double integrator.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from showc.plan.qp import QPBackend
from showc.plan.scp import (
    Cluster,
    ClusterResult,
    Iterate,
    SCPOptions,
    exact_from_accelerations,
    solve_cluster,
)
from showc.plan.show_plan import margins_for
from showc.show.model import Show


@dataclass(frozen=True)
class WindowPlan:
    positions_m: np.ndarray  # (c, H+1, 3) show frame, sample 0 = the measured state
    velocities_mps: np.ndarray  # (c, H+1, 3)
    accelerations_mps2: np.ndarray  # (c, H, 3), each held for one step (zero-order hold)
    result: ClusterResult  # the SCP's record: cost, iterations, solver statuses


def plan_window(
    show: Show,
    drones: np.ndarray,
    position_m: np.ndarray,
    velocity_mps: np.ndarray,
    reference_m: np.ndarray,
    reference_velocity_mps: np.ndarray,
    dt_s: float,
    others_m: np.ndarray | None = None,
    *,
    time_limit_s: float | None = None,
    backend: QPBackend | None = None,
) -> WindowPlan:
    """Plan `drones` from a measured state over the H steps of a reference window.

    drones: (c,) indices into the show's fleet (their tracking and control weights).
    position_m, velocity_mps: (c, 3) the measured state, show frame, m and m/s.
    reference_m, reference_velocity_mps: (c, H+1, 3) the plan over the window, sample 0 at
        the measurement's time, one sample every dt_s seconds; the window ends on the plan's
        sample H, position and velocity.
    others_m: (o, H+1, 3) predicted positions of the drones near them (fixed obstacles).
    time_limit_s: wall-clock limit; past it a SolverError (status "TimeLimit").

    Raises InfeasibleError when the SCP cannot separate the drones within the window (a
    caller falls back to braking and holding), SolverError when the QP solver fails.
    """
    drones = np.asarray(drones, dtype=int)
    c = len(drones)
    steps = reference_m.shape[1] - 1
    shapes = {
        "position_m": (position_m.shape, (c, 3)),
        "velocity_mps": (velocity_mps.shape, (c, 3)),
        "reference_velocity_mps": (reference_velocity_mps.shape, reference_m.shape),
    }
    for name, (got, want) in shapes.items():
        if got != want:
            raise ValueError(f"{name} has shape {got}, expected {want}")
    if reference_m.shape != (c, steps + 1, 3) or steps < 1:
        raise ValueError(f"reference_m has shape {reference_m.shape}, expected ({c}, H+1, 3)")
    others = np.zeros((0, steps + 1, 3)) if others_m is None else others_m
    if others.shape[1:] != (steps + 1, 3):
        raise ValueError(f"others_m has shape {others.shape}, expected (o, {steps + 1}, 3)")
    goal_m = reference_m[:, -1]
    goal_velocity = reference_velocity_mps[:, -1]
    cluster = Cluster(
        drones=drones,
        dt_s=dt_s,
        start_m=position_m,
        goal_m=goal_m,
        reference_m=reference_m,
        tracking_weight=show.tracking_weight[drones],
        control_weight=show.control_weight[drones],
        others_m=others,
        limits=show.limits,
        zones=show.zones,
        fence=show.fence,
        margins=margins_for(show, dt_s),
        start_velocity_mps=velocity_mps,
        goal_velocity_mps=goal_velocity,
    )
    # The plan's own accelerations (exact under zero-order hold), corrected by the least-norm
    # change that starts from the measured state and still ends on the plan.
    accel = np.diff(reference_velocity_mps, axis=1) / dt_s
    initial = exact_from_accelerations(position_m, goal_m, accel, dt_s, velocity_mps, goal_velocity)
    deadline = None if time_limit_s is None else time.time() + time_limit_s
    result = solve_cluster(
        cluster,
        Iterate(initial.positions_m, initial.velocities_mps, initial.accelerations_mps2),
        SCPOptions.of(show),
        deadline_s=deadline,
        time_limit_s=time_limit_s,
        backend=backend,
    )
    it = result.iterate
    return WindowPlan(it.positions_m, it.velocities_mps, it.accelerations_mps2, result)
