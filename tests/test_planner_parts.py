"""The planner's parts on their own: each constraint-kind builder, the window planner from a
measured state, the time limit, symmetric conflicts, and the solver seam."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import yaml

from showc.errors import SolverError
from showc.plan import qp
from showc.plan.profile import choose_profile, straight_lines
from showc.plan.scp import (
    Cluster,
    Iterate,
    Layout,
    LimitMask,
    RowBlock,
    Rows,
    SCPOptions,
    add_altitude_limits,
    add_climb_limits,
    add_dynamics,
    add_fence,
    add_separation,
    add_trust_region,
    add_zone_rows,
    build_subproblem,
    cone_rows,
    cost_terms,
    every_limit,
    pack,
    solve_cluster,
    weighted_cost,
)
from showc.plan.show_plan import (
    TransitionStats,
    margins_for,
    plan_show,
    plan_transition,
    split_offsets,
    symmetric_pairs,
)
from showc.plan.window import plan_window
from showc.script_file import load_show
from showc.trajectory import integrate_zoh
from showc.verify import verify
from tests.conftest import ROOT, base_script

STEPS, DT = 20, 0.1
EMPTY = np.empty(0, dtype=int)


def _show(write_script, **obstacles):
    data = base_script()
    if obstacles:
        data["obstacles"] = obstacles
    return load_show(write_script(data))


def _cluster(show, c: int = 2, seed: int = 0) -> tuple[Cluster, Iterate]:
    rng = np.random.default_rng(seed)
    start = np.array([[0.0, 0.0, 10.0], [5.0, 1.0, 11.0], [2.0, 6.0, 12.0]])[:c]
    goal = start + rng.normal(size=(c, 3))
    ref = start[:, None] + np.linspace(0, 1, STEPS + 1)[None, :, None] * (goal - start)[:, None]
    cluster = Cluster(
        np.arange(c),
        DT,
        start,
        goal,
        ref,
        np.ones(c),
        np.full(c, 0.1),
        np.zeros((0, STEPS + 1, 3)),
        show.limits,
        show.zones,
        show.fence,
        margins_for(show, DT),
    )
    positions = ref + rng.normal(scale=0.3, size=ref.shape)
    velocities = rng.normal(size=ref.shape)
    accel = rng.normal(size=(c, STEPS, 3))
    return cluster, Iterate(positions, velocities, accel)


def _vector(it: Iterate, lay: Layout) -> np.ndarray:
    return pack(it, lay)


def _rows(block: RowBlock, lay: Layout) -> tuple[np.ndarray, np.ndarray]:
    A, b = block.matrix(lay.size)
    return A.toarray(), b


def test_cost_terms_are_the_weighted_cost_up_to_a_constant(write_script) -> None:
    show = _show(write_script)
    cluster, it = _cluster(show)
    lay = Layout(2, STEPS, 0)
    P, q = cost_terms(cluster, lay, 1e3)
    other = dataclasses.replace(it, accelerations_mps2=it.accelerations_mps2 * 0.5)
    other = dataclasses.replace(other, positions_m=it.positions_m + 0.2)
    # Same ends (the cost leaves the fixed ends out): compare differences.
    other.positions_m[:, [0, -1]] = it.positions_m[:, [0, -1]]

    def quadratic(x_it: Iterate) -> float:
        x = _vector(x_it, lay)
        return float(0.5 * x @ (P @ x) + q @ x)

    expected = weighted_cost(cluster, other) - weighted_cost(cluster, it)
    assert quadratic(other) - quadratic(it) == pytest.approx(expected, rel=1e-9)


def test_dynamics_rows_are_the_exact_zoh_integrator(write_script) -> None:
    show = _show(write_script)
    cluster, it = _cluster(show)
    lay = Layout(2, STEPS, 0)
    eq = RowBlock()
    add_dynamics(eq, cluster, lay)
    A, b = _rows(eq, lay)
    p, v = integrate_zoh(cluster.start_m, np.zeros((2, 3)), it.accelerations_mps2, DT)
    x = _vector(Iterate(p, v, it.accelerations_mps2), lay)
    residual = A @ x - b
    assert np.abs(residual[:6]).max() < 1e-12  # start positions, at rest
    assert np.abs(residual[24:]).max() < 1e-12  # the dynamics
    assert np.abs(residual[12:18]).max() > 1e-3  # random accelerations miss the goal


def test_climb_rows_bound_the_vertical_speed_at_interior_samples(write_script) -> None:
    show = _show(write_script)
    cluster, it = _cluster(show)
    lay = Layout(2, STEPS, 0)
    le = RowBlock()
    mask = np.zeros((2, STEPS + 1), dtype=bool)
    mask[1, [0, 5]] = True  # sample 0 is a fixed end: no row
    add_climb_limits(le, cluster, lay, mask)
    A, b = _rows(le, lay)
    assert A.shape[0] == 2
    for vz, ok in (
        (show.limits.max_speed_up_mps, True),
        (show.limits.max_speed_up_mps + 0.1, False),
        (-show.limits.max_speed_down_mps - 0.1, False),
    ):
        x = _vector(it, lay)
        x[lay.v(1, 5, 2)] = vz
        assert bool(np.all(A @ x <= b + 1e-12)) is ok


def test_altitude_rows_keep_the_floor_and_ceiling_with_the_sample_margin(write_script) -> None:
    show = _show(write_script)
    cluster, it = _cluster(show)
    lay = Layout(2, STEPS, 0)
    le = RowBlock()
    add_altitude_limits(le, cluster, lay, every_limit(2, STEPS).altitude)
    A, b = _rows(le, lay)
    margin = cluster.margins.altitude_m
    floor = show.limits.min_altitude_m + margin
    for z, ok in ((floor + 1e-6, True), (floor - 1e-3, False), (show.limits.max_altitude_m, False)):
        x = _vector(it, lay)
        x[lay.p(0, 7, 2)] = z
        assert bool(np.all(A @ x <= b + 1e-12)) is ok, z


def test_trust_region_is_a_box_around_the_iterate(write_script) -> None:
    show = _show(write_script)
    _, it = _cluster(show)
    lay = Layout(2, STEPS, 0)
    le = RowBlock()
    add_trust_region(le, lay, it.positions_m, 0.5)
    A, b = _rows(le, lay)
    x = _vector(it, lay)
    assert np.all(A @ x <= b)
    x[lay.p(1, 3, 0)] += 0.49
    assert np.all(A @ x <= b)
    x[lay.p(1, 3, 0)] += 0.02
    assert not np.all(A @ x <= b)


def test_fence_rows_are_the_fence_clearance_less_the_margin(write_script) -> None:
    from showc.show.model import fence_clearance

    show = _show(write_script, geofence={"box_m": {"min_m": [-20.0, -20.0], "max_m": [20.0, 20.0]}})
    assert show.fence is not None
    cluster, it = _cluster(show)
    lay = Layout(2, STEPS, 0)
    le = RowBlock()
    add_fence(le, cluster, lay, every_limit(2, STEPS).fence)
    A, b = _rows(le, lay)
    rng = np.random.default_rng(5)
    for _ in range(20):
        point = np.append(rng.uniform(-25, 25, size=2), 10.0)
        x = _vector(it, lay)
        x[lay.p(0, 4, np.arange(3))] = point
        rows = np.flatnonzero(np.abs(A[:, lay.p(0, 4, 0)]) + np.abs(A[:, lay.p(0, 4, 1)]))
        inside = bool(np.all(A[rows] @ x <= b[rows]))
        clearance = float(fence_clearance(show.fence, point[None])[0])
        assert inside == (clearance >= cluster.margins.altitude_m)


@pytest.mark.parametrize("seed", range(5))
def test_separation_rows_are_the_distance_gradient_at_random_points(write_script, seed) -> None:
    """Against a fixed partner at a stationary chord, the row is the linearization of
    |p_a - p_o| >= D: coefficients equal its finite-difference gradient."""
    show = _show(write_script)
    cluster, it = _cluster(show, seed=seed)
    rng = np.random.default_rng(seed)
    k = 6
    own = it.positions_m[:1].copy()
    own[0, k + 1] = own[0, k]
    partner = own + rng.normal(scale=1.5, size=own.shape)
    partner[0, k + 1] = partner[0, k]
    lay = Layout(2, STEPS, 1)
    le = RowBlock()
    sep = cluster.margins.separation_m
    add_separation(le, lay, np.array([0]), np.array([k]), own, partner, lay.slack0, sep, None)
    A, b = _rows(le, lay)
    coeffs = A[0, lay.p(0, k, np.arange(3))]

    def distance(p: np.ndarray) -> float:
        return float(np.linalg.norm(p - partner[0, k]))

    eps = 1e-6
    numeric = np.array(
        [
            (distance(own[0, k] + eps * e) - distance(own[0, k] - eps * e)) / (2 * eps)
            for e in np.eye(3)
        ]
    )
    np.testing.assert_allclose(-coeffs, numeric, atol=1e-6)
    assert A[0, lay.slack0] == -1.0
    # The row's value at the linearization point: -(n . r) + (n . p_o) offsets to -|r|.
    x = _vector(dataclasses.replace(it, positions_m=np.concatenate([own, own])), lay)
    assert A[0] @ x - b[0] == pytest.approx(sep - distance(own[0, k]), abs=1e-9)


@pytest.mark.parametrize("seed", range(5))
def test_zone_rows_are_the_horizontal_clearance_gradient_at_random_points(
    write_script, seed
) -> None:
    show = _show(
        write_script, no_fly_zones=[{"name": "mast", "center_m": [30.0, 30.0], "radius_m": 2.0}]
    )
    cluster, it = _cluster(show, seed=seed)
    rng = np.random.default_rng(seed)
    k = 9
    angle = rng.uniform(0, 2 * np.pi)
    point = np.array([30.0, 30.0]) + rng.uniform(2.5, 5.0) * np.array(
        [np.cos(angle), np.sin(angle)]
    )
    positions = it.positions_m.copy()
    positions[0, k, :2] = positions[0, k + 1, :2] = point
    lay = Layout(2, STEPS, 1)
    le = RowBlock()
    rows = Rows(
        EMPTY, EMPTY, EMPTY, EMPTY, EMPTY, EMPTY, np.array([0]), np.array([0]), np.array([k])
    )
    add_zone_rows(le, cluster, lay, positions, rows, lay.slack0)
    A, _ = _rows(le, lay)
    coeffs = A[0, lay.p(0, k, np.arange(3))]

    def clearance(p: np.ndarray) -> float:
        return float(np.linalg.norm(p[:2] - [30.0, 30.0]))

    base = positions[0, k]
    eps = 1e-6
    numeric = np.array(
        [(clearance(base + eps * e) - clearance(base - eps * e)) / (2 * eps) for e in np.eye(3)]
    )
    np.testing.assert_allclose(-coeffs, numeric, atol=1e-6)


def test_cone_rows_give_speed_and_acceleration_cones(write_script) -> None:
    show = _show(write_script)
    cluster, it = _cluster(show)
    lay = Layout(2, STEPS, 0)
    none = np.zeros((2, STEPS + 1), dtype=bool)
    speed = none.copy()
    speed[0, 3] = True
    accel = np.zeros((2, STEPS), dtype=bool)
    accel[1, 4] = True
    A, b, sizes = cone_rows(cluster, lay, LimitMask(speed, none, none, none, accel))
    assert sizes == (3, 4)
    s = b - A @ _vector(it, lay)
    np.testing.assert_allclose(s[:3], [show.limits.max_speed_xy_mps, *it.velocities_mps[0, 3, :2]])
    np.testing.assert_allclose(s[3:], [show.limits.max_accel_mps2, *it.accelerations_mps2[1, 4]])


def test_build_subproblem_stacks_every_builder(write_script) -> None:
    show = _show(write_script)
    cluster, it = _cluster(show)
    rows = Rows(np.array([0]), np.array([1]), np.array([3]), *(EMPTY,) * 6)
    problem, lay = build_subproblem(cluster, it, rows, 1.0, 1e3)
    eq = RowBlock()
    add_dynamics(eq, cluster, lay)
    assert problem.zero_rows == eq.count
    assert problem.A.shape[1] == lay.size and lay.slacks == 1


class _CountingBackend:
    """A backend that counts its calls and hands them to Clarabel."""

    name = "counting"

    def __init__(self) -> None:
        self.calls = 0

    def solve(self, problem, settings, x0=None):
        self.calls += 1
        return qp.ClarabelBackend().solve(problem, settings, x0)


def _head_on_show(write_script, **planner):
    data = yaml.safe_load((ROOT / "bench" / "shows" / "head_on_16.yaml").read_text())
    data["planner"] = planner
    return load_show(write_script(data))


def _lines(show) -> tuple[np.ndarray, np.ndarray]:
    start = show.homes_m + np.array([0.0, 0.0, 10.0])
    goal = start.copy()
    goal[:8], goal[8:] = start[8:], start[:8]  # exactly head-on: drone i meets drone i + 8
    return start, goal


def test_a_head_on_swap_of_two_lines_of_eight_verifies_near_the_bound(write_script) -> None:
    """The shortest duration the limits allow is 3.25 s (10 m at 5 m/s, 4 m/s^2); the swap
    plans and verifies at 3.3 s, the first planning step past it."""
    from showc.plan.profile import min_duration_s

    show = _head_on_show(write_script)
    start, goal = _lines(show)
    bound = max(min_duration_s(g - s, show.limits) for s, g in zip(start, goal, strict=True))
    assert bound == pytest.approx(3.25)
    plan = plan_show(_swap_script(write_script, 3.3))
    result = verify(_swap_script(write_script, 3.3), plan.trajectory)
    assert result.passed, result.failure_message()
    assert result.min_separation_m >= show.safety_distance_m
    landing = plan.transitions[-1].to_report()
    assert "symmetric pair(s) split" in landing["initial_guess"]


def _swap_script(write_script, landing_s: float):
    data = yaml.safe_load((ROOT / "bench" / "shows" / "head_on_16.yaml").read_text())
    data["timeline"]["landing"]["transition_s"] = landing_s
    return load_show(write_script(data, f"swap_{landing_s}.yaml"))


def test_symmetric_conflicts_are_split_the_same_way_every_time(write_script) -> None:
    show = _head_on_show(write_script)
    start, goal = _lines(show)
    steps = 33
    runs = []
    for _ in range(2):
        stats = TransitionStats("a", "b", steps * 0.1, steps, 0.1)
        runs.append(plan_transition(show, start, goal, steps, 0.1, stats))
    np.testing.assert_array_equal(runs[0].positions_m, runs[1].positions_m)
    # The split: pairs i, i + 8 found symmetric; one line goes up, the facing one down.
    i, j = symmetric_pairs(start, goal, np.arange(8), np.arange(8, 16), 0.5)
    np.testing.assert_array_equal(i, np.arange(8))
    offsets = split_offsets(16, i, j, 2.0)
    np.testing.assert_array_equal(offsets, np.repeat([1.0, -1.0], 8))


def test_a_case_that_cannot_converge_stops_at_the_time_limit(write_script, monkeypatch) -> None:
    """Head-on lines without the split never converge (every normal along the path); with a
    transition limit the planner stops by it with an error naming the transition and the
    clearance it reached, instead of iterating on."""
    import showc.plan.show_plan as show_plan

    monkeypatch.setattr(show_plan, "SYMMETRIC_MISS_SHARE", 0.0)
    monkeypatch.setattr(show_plan, "LAYERED_FROM_SHARE", 1.0)
    data = yaml.safe_load((ROOT / "bench" / "shows" / "head_on_16.yaml").read_text())
    data["timeline"]["landing"]["transition_s"] = 3.3
    # far below the time the trust region takes to collapse (58 iterations, under 0.5 s on the
    # team machine; 8 iterations fit in 0.1 s), so that the limit ends the planning, not the
    # collapse: at 0.5 s the collapse came first in one CI run
    data["planner"] = {"max_iterations": 10_000, "transition_time_limit_s": 0.1}
    show = load_show(write_script(data))
    with pytest.raises(
        SolverError, match=r"transition swapped -> homes: the planning time limit \(0\.1 s\)"
    ) as caught:
        plan_show(show)
    assert caught.value.status == "TimeLimit"
    assert "short of the required clearance" in caught.value.message
    assert "--time-limit" in (caught.value.hint or "")


def test_solve_cluster_goes_through_the_backend_it_is_given(write_script) -> None:
    show = _head_on_show(write_script)
    start, goal = _lines(show)
    start, goal = start[[0, 8]], goal[[0, 8]]
    profile = choose_profile(goal - start, 40, 0.1, show.limits)
    assert profile is not None
    p, v, a = straight_lines(start, goal, profile)
    cluster = Cluster(
        np.arange(2),
        0.1,
        start,
        goal,
        p.copy(),
        np.ones(2),
        np.full(2, 0.1),
        np.zeros((0, 41, 3)),
        show.limits,
        show.zones,
        show.fence,
        margins_for(show, 0.1),
    )
    backend = _CountingBackend()
    result = solve_cluster(cluster, Iterate(p, v, a), SCPOptions.of(show), backend=backend)
    assert backend.calls >= len(result.cost) - 1 > 0


def test_plan_window_from_the_plans_own_state_returns_the_plan(write_script) -> None:
    show = load_show(ROOT / "shows" / "paper_grid_to_circle.yaml")
    traj = plan_show(show).trajectory
    drones = np.array([3, 7])
    k, h = 10, 20
    ref = traj.positions_m[drones, k : k + h + 1]
    ref_v = traj.velocities_mps[drones, k : k + h + 1]
    others = np.delete(np.arange(show.n_drones), drones)
    window = plan_window(
        show,
        drones,
        ref[:, 0],
        ref_v[:, 0],
        ref,
        ref_v,
        0.1,
        traj.positions_m[others, k : k + h + 1],
    )
    # Same ends, same dynamics; the SCP may only improve on the plan's cost (it tracks the
    # plan and trades off acceleration), so it stays within centimetres of it.
    np.testing.assert_allclose(window.positions_m[:, [0, -1]], ref[:, [0, -1]], atol=1e-6)
    assert window.result.cost[-1] <= window.result.cost[0]
    assert np.abs(window.positions_m - ref).max() < 0.1
    assert window.result.converged


def test_plan_window_from_a_disturbed_state_rejoins_the_plan_safely(write_script) -> None:
    """Two neighbours measured flying 0.7 m/s towards each other (0.2 m of spare separation): the window starts on the
    measured state, ends on the plan (position and velocity), integrates exactly and keeps
    the separation from everyone."""
    show = load_show(ROOT / "shows" / "paper_grid_to_circle.yaml")
    traj = plan_show(show).trajectory
    k, h = 0, 25
    drones = np.array([0, 1])
    ref = traj.positions_m[drones, k : k + h + 1]
    ref_v = traj.velocities_mps[drones, k : k + h + 1]
    towards = (ref[1, 0] - ref[0, 0]) / np.linalg.norm(ref[1, 0] - ref[0, 0])
    measured = ref[:, 0]
    measured_v = ref_v[:, 0] + 0.7 * np.stack([towards, -towards])
    others_idx = np.arange(2, show.n_drones)
    others = traj.positions_m[others_idx, k : k + h + 1]
    window = plan_window(show, drones, measured, measured_v, ref, ref_v, 0.1, others)
    np.testing.assert_allclose(window.positions_m[:, 0], measured, atol=1e-9)
    np.testing.assert_allclose(window.positions_m[:, -1], ref[:, -1], atol=1e-6)
    np.testing.assert_allclose(window.velocities_mps[:, -1], ref_v[:, -1], atol=1e-6)
    p, v = integrate_zoh(measured, measured_v, window.accelerations_mps2, 0.1)
    np.testing.assert_allclose(v, window.velocities_mps, atol=1e-6)
    np.testing.assert_allclose(p, window.positions_m, atol=1e-6)
    everyone = np.concatenate([window.positions_m, others])
    gaps = np.linalg.norm(everyone[:, None] - everyone[None], axis=-1)
    gaps[np.arange(len(everyone)), np.arange(len(everyone))] = np.inf
    assert gaps.min() >= show.safety_distance_m
    assert np.linalg.norm(
        window.accelerations_mps2, axis=-1
    ).max() <= show.limits.max_accel_mps2 * (1 + 1e-6)


def test_plan_window_refuses_wrong_shapes(write_script) -> None:
    show = _show(write_script)
    ref = np.zeros((2, 11, 3))
    with pytest.raises(ValueError, match=r"velocity_mps has shape \(3, 3\), expected \(2, 3\)"):
        plan_window(show, np.arange(2), np.zeros((2, 3)), np.zeros((3, 3)), ref, ref, 0.1)
