"""The planner's numerics: discretization, linearized constraints, and SCP on small cases."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from showc.plan.conflicts import chord_closest
from showc.plan.profile import choose_profile, straight_lines
from showc.plan.scp import Cluster, Iterate, Rows, _unit_normals, build_subproblem
from showc.plan.show_plan import TransitionStats, margins_for, plan_show, plan_transition
from showc.script_file import load_show
from showc.trajectory import integrate_zoh
from showc.verify import verify
from tests.conftest import base_script

finite = st.floats(-10, 10, allow_nan=False)


def test_zoh_integration_matches_the_analytic_solution() -> None:
    rng = np.random.default_rng(1)
    p0, v0 = rng.normal(size=(3, 3)), rng.normal(size=(3, 3))
    accel = rng.normal(size=(3, 7, 3))
    dt = 0.13
    positions, velocities = integrate_zoh(p0, v0, accel, dt)
    p, v = p0.copy(), v0.copy()
    for k in range(7):  # closed form per step: p + v t + a t^2 / 2
        p, v = p + v * dt + 0.5 * accel[:, k] * dt**2, v + accel[:, k] * dt
        assert np.allclose(positions[:, k + 1], p, atol=1e-12)
        assert np.allclose(velocities[:, k + 1], v, atol=1e-12)
    constant = integrate_zoh(p0, v0, np.repeat(accel[:, :1], 7, axis=1), dt)[0][:, -1]
    t = 7 * dt
    assert np.allclose(constant, p0 + v0 * t + 0.5 * accel[:, 0] * t * t, atol=1e-12)


@settings(max_examples=200, deadline=None)
@given(
    st.lists(finite, min_size=3, max_size=3),
    st.lists(finite, min_size=3, max_size=3),
    st.lists(st.floats(-1, 1), min_size=3, max_size=3),
    st.floats(0.05, 0.5),
)
def test_half_space_at_both_ends_keeps_the_continuous_path_safe(r0, w, unit_accel, h) -> None:
    """If n.r >= d + a_max h^2/4 at both ends of an interval (|delta a| <= 2 a_max), the
    quadratic path never comes closer than d in between: the planner's inner approximation."""
    d, a_max = 3.0, 4.0
    r0 = np.asarray(r0)
    delta_a = np.asarray(unit_accel)
    if np.linalg.norm(delta_a) > 0:
        delta_a = delta_a / max(1.0, np.linalg.norm(delta_a)) * 2 * a_max
    r1 = r0 + np.asarray(w) * h + 0.5 * delta_a * h * h
    normal = _unit_normals(chord_closest(r0[None], r1[None]), (r1 - r0)[None])[0]
    bound = d + a_max * h * h / 4
    if normal @ r0 >= bound and normal @ r1 >= bound:
        tau = np.linspace(0, h, 2001)[:, None]
        path = r0 + np.asarray(w) * tau + 0.5 * delta_a * tau * tau
        assert np.linalg.norm(path, axis=1).min() >= d - 1e-9


@settings(max_examples=100, deadline=None)
@given(st.lists(finite, min_size=3, max_size=3), st.lists(finite, min_size=3, max_size=3))
def test_chord_normal_keeps_a_feasible_chord_feasible(r0, r1) -> None:
    """The new normal bounds the chord by its distance to the origin: anything the old
    half-space accepted stays accepted (so feasible iterates stay feasible)."""
    r0, r1 = np.asarray(r0), np.asarray(r1)
    closest = chord_closest(r0[None], r1[None])[0]
    distance = np.linalg.norm(closest)
    if distance > 1e-3:
        normal = _unit_normals(closest[None], (r1 - r0)[None])[0]
        assert min(normal @ r0, normal @ r1) == pytest.approx(distance, rel=1e-9, abs=1e-9)


def _two_drone_cluster(show, start, goal, steps=40, dt=0.1):
    margins = margins_for(show, dt)
    ref = start[:, None] + np.linspace(0, 1, steps + 1)[None, :, None] * (goal - start)[:, None]
    return Cluster(
        np.arange(2),
        dt,
        start,
        goal,
        ref,
        np.ones(2),
        np.full(2, 0.1),
        np.zeros((0, steps + 1, 3)),
        show.limits,
        show.zones,
        show.fence,
        margins,
    ), ref


def test_separation_row_is_the_gradient_of_the_distance(write_script) -> None:
    """The linearized row's coefficients equal the finite-difference gradient of |p_a - p_b|."""
    show = load_show(write_script(base_script()))
    rng = np.random.default_rng(3)
    start = np.array([[0.0, 0.0, 10.0], [5.0, 1.0, 11.0]])
    goal = start + rng.normal(size=(2, 3))
    cluster, ref = _two_drone_cluster(show, start, goal)
    positions = ref + rng.normal(scale=0.3, size=ref.shape)
    positions[:, 7] = positions[:, 8]  # a stationary chord: its closest point is the sample itself
    it = Iterate(positions, np.zeros_like(positions), np.zeros((2, 40, 3)))
    empty = np.empty(0, dtype=int)
    rows = Rows(
        np.array([0]), np.array([1]), np.array([7]), empty, empty, empty, empty, empty, empty
    )
    problem, lay = build_subproblem(cluster, it, rows, 1.0, 1e3)
    slack_col = lay.slack0
    A = problem.A.tocsr()
    row = next(r for r in range(A.shape[0]) if A[r, slack_col] != 0)
    coeffs = A[row].toarray().ravel()

    def distance(x_a: np.ndarray) -> float:
        return float(np.linalg.norm(x_a - positions[1, 7]))

    eps = 1e-6
    numeric = np.array(
        [
            (distance(positions[0, 7] + eps * e) - distance(positions[0, 7] - eps * e)) / (2 * eps)
            for e in np.eye(3)
        ]
    )
    # Rows read A x <= b, i.e. -n . (p_a - p_b) - s <= -D.
    assert np.allclose(-coeffs[lay.p(0, 7, np.arange(3))], numeric, atol=1e-6)
    assert np.allclose(coeffs[lay.p(1, 7, np.arange(3))], numeric, atol=1e-6)


def test_dynamics_rows_hold_for_an_exact_trajectory(write_script) -> None:
    show = load_show(write_script(base_script()))
    start = np.array([[0.0, 0.0, 10.0], [6.0, 0.0, 10.0]])
    goal = start + np.array([[1.0, 2.0, 0.5], [-1.0, 0.0, 1.0]])
    cluster, _ = _two_drone_cluster(show, start, goal)
    rng = np.random.default_rng(0)
    accel = rng.normal(size=(2, 40, 3))
    p, v = integrate_zoh(start, np.zeros((2, 3)), accel, 0.1)
    empty = np.empty(0, dtype=int)
    rows = Rows(*(empty,) * 9)
    problem, _lay = build_subproblem(cluster, Iterate(p, v, accel), rows, 1.0, 1e3)
    x = np.concatenate([p.ravel(), v.ravel(), accel.ravel()])
    residual = problem.A[: problem.zero_rows] @ x - problem.b[: problem.zero_rows]
    # Rows: start positions and velocities (12), goal positions and velocities (12), then the
    # dynamics. The random trajectory starts right but does not reach the goal.
    assert np.abs(residual[:12]).max() < 1e-12
    assert np.abs(residual[12:24]).max() > 1e-3
    assert np.abs(residual[24:]).max() < 1e-12


def _swap_show(write_script, duration: float = 6.0):
    data = base_script()
    data["fleet"]["drones"] = 2
    data["fleet"]["homes"] = {"points_m": [[0.0, 0.0], [10.0, 0.0]]}
    data["fleet"]["safety_distance_m"] = 3.0
    data["formations"] = [
        {"name": "left-right", "shape": {"points_m": [[0.0, 0.0, 10.0], [10.0, 0.0, 10.0]]}},
        {"name": "right-left", "shape": {"points_m": [[10.0, 0.0, 10.0], [0.0, 0.0, 10.0]]}},
    ]
    data["timeline"] = {"keyframes": [{"formation": "left-right"}]}
    return load_show(write_script(data))


def test_a_head_on_pair_is_split_apart_before_any_scp(write_script) -> None:
    show = _swap_show(write_script)
    start = np.array([[0.0, 0.0, 10.0], [10.0, 0.0, 10.0]])
    goal = start[::-1].copy()
    stats = TransitionStats("a", "b", 6.0, 60, 0.1)
    leg = plan_transition(show, start, goal, 60, 0.1, stats)
    assert stats.initial_guess.startswith("straight lines, 1 symmetric pair(s) split")
    gaps = np.linalg.norm(leg.positions_m[0] - leg.positions_m[1], axis=1)
    assert gaps.min() >= 3.0
    # One up, one down, by the same amount: the split is symmetric, the choice is not random.
    lift = leg.positions_m[:, :, 2] - 10.0
    np.testing.assert_allclose(lift[0], -lift[1], atol=1e-9)
    assert lift[0, 30] > 0.0


def test_scp_separates_a_head_on_swap(write_script, monkeypatch) -> None:
    import showc.plan.show_plan as show_plan

    monkeypatch.setattr(show_plan, "SYMMETRIC_MISS_SHARE", 0.0)  # straight lines, then SCP
    show = _swap_show(write_script)
    start = np.array([[0.0, 0.0, 10.0], [10.0, 0.0, 10.0]])
    goal = start[::-1].copy()
    stats = TransitionStats("a", "b", 6.0, 60, 0.1)
    leg = plan_transition(show, start, goal, 60, 0.1, stats)
    gaps = np.linalg.norm(leg.positions_m[0] - leg.positions_m[1], axis=1)
    assert gaps.min() >= 3.0
    assert np.allclose(leg.positions_m[:, -1], goal, atol=1e-9)
    assert len(stats.clusters) == 1
    cost = stats.clusters[0].cost
    assert all(later <= earlier for earlier, later in itertools.pairwise(cost))


def test_planned_show_with_landing_to_own_homes_verifies(write_script) -> None:
    data = base_script()
    # The line formation crosses the homes' order, so landing paths cross and must be repaired.
    data["formations"][1]["rotation_deg"] = 90.0
    show = load_show(write_script(data))
    plan = plan_show(show)
    result = verify(show, plan.trajectory)
    assert result.passed, result.failure_message()
    assert result.min_separation_m >= show.safety_distance_m
    kinds = [s.kind for s in plan.trajectory.segments]
    assert kinds[0] == "takeoff" and kinds[-2:] == ["landing", "descent"]
    assert np.allclose(plan.trajectory.positions_m[:, -1], show.homes_m, atol=1e-9)
    for t in plan.transitions:
        costs = t.to_report()["cost"]
        assert all(b <= a + 1e-9 for a, b in itertools.pairwise(costs))


def test_landing_on_any_home_lands_on_the_assigned_spots_and_verifies(write_script) -> None:
    data = base_script()
    data["formations"][1]["rotation_deg"] = 90.0
    data["timeline"]["landing"]["homes"] = "any"
    show = load_show(write_script(data))
    plan = plan_show(show)
    result = verify(show, plan.trajectory)
    assert result.passed, result.failure_message()
    final = plan.trajectory.positions_m[:, -1]
    # Every home spot is used exactly once, by the drone the assignment sent there.
    landed = sorted(map(tuple, final.round(9)))
    assert landed == sorted(map(tuple, show.homes_m.round(9)))
    last = plan.trajectory.segments[-3].stop  # end of the last formation hold
    above = final + np.array([0.0, 0.0, data["timeline"]["takeoff"]["altitude_m"]])
    cost_any = ((plan.trajectory.positions_m[:, last] - above) ** 2).sum()
    own_above = show.homes_m + (above - final)
    assert cost_any <= ((plan.trajectory.positions_m[:, last] - own_above) ** 2).sum() + 1e-9


def test_verifier_refuses_two_drones_landing_on_one_spot(write_script) -> None:
    data = base_script()
    data["timeline"]["landing"]["homes"] = "any"
    show = load_show(write_script(data))
    traj = plan_show(show).trajectory
    descent = traj.segments[-1]
    positions = traj.positions_m.copy()
    # Drone 1 ends its landing beside drone 0's spot instead of its own.
    positions[1, descent.start :] = positions[0, descent.start :] + [0.2, 0.0, 0.0]
    bad = dataclasses.replace(traj, positions_m=positions)
    result = verify(show, bad)
    messages = [v.message for v in result.violations if v.kind == "terminal"]
    assert any("same home spot" in m for m in messages), messages


def test_a_brief_conflict_is_repaired_inside_its_time_window(write_script, monkeypatch) -> None:
    """Two drones cross paths once, halfway through a long transition: only the window around
    the crossing is planned; before and after it they keep their straight lines exactly."""
    import showc.plan.show_plan as show_plan

    monkeypatch.setattr(show_plan, "LAYERED_FROM_SHARE", 1.0)  # straight lines, then SCP
    monkeypatch.setattr(show_plan, "SYMMETRIC_MISS_SHARE", 0.0)  # not split first
    show = _swap_show(write_script)
    start = np.array([[0.0, 0.0, 10.0], [20.0, 10.0, 10.0]])
    goal = np.array([[40.0, 0.0, 10.0], [20.0, -10.0, 10.0]])  # both at (20, 0) halfway
    steps, dt = 300, 0.1
    stats = TransitionStats("a", "b", steps * dt, steps, dt)
    leg = plan_transition(show, start, goal, steps, dt, stats)
    profile = choose_profile(goal - start, steps, dt, show.limits)
    assert profile is not None
    straight, _, _ = straight_lines(start, goal, profile)
    gaps = np.linalg.norm(straight[0] - straight[1], axis=1)
    assert gaps.min() < 3.0  # the straight lines do conflict
    moved = np.flatnonzero(np.abs(leg.positions_m - straight).max(axis=(0, 2)) > 1e-9)
    assert len(moved) > 0 and len(stats.clusters) == 1
    assert stats.clusters[0].iterate.positions_m.shape[1] < 0.7 * steps  # a window, not all
    assert moved.min() > 0 and moved.max() < steps
    planned = np.linalg.norm(leg.positions_m[0] - leg.positions_m[1], axis=1)
    assert planned.min() >= 3.0
    # Exact ZOH across the window's seams.
    again, _ = integrate_zoh(start, np.zeros_like(start), leg.accelerations_mps2, dt)
    np.testing.assert_allclose(again, leg.positions_m, atol=1e-6)


def test_an_unresolved_window_is_returned_not_raised_when_not_strict(write_script) -> None:
    """A windowed cluster left unresolved goes back to the repair loop (which widens its
    window); a whole-transition one is an error naming its drones."""
    from showc.errors import InfeasibleError
    from showc.plan.scp import solve_cluster
    from showc.plan.show_plan import SCPOptions

    show = _swap_show(write_script)
    start = np.array([[0.0, 0.0, 10.0], [10.0, 0.0, 10.0]])
    goal = start[::-1].copy()
    profile = choose_profile(goal - start, 60, 0.1, show.limits)
    assert profile is not None
    p, v, a = straight_lines(start, goal, profile)
    cluster, _ = _two_drone_cluster(show, start, goal, steps=60)
    cluster = dataclasses.replace(cluster, reference_m=p.copy())
    initial = Iterate(p, v, a)
    options = dataclasses.replace(
        SCPOptions.of(show),
        trust_radius_m=0.05,  # far too small a step to get around each other in one go
        trust_max_m=0.05,
        max_iterations=1,
    )
    with pytest.raises(InfeasibleError, match="drone_001, drone_002"):
        solve_cluster(cluster, initial, options)
    result = solve_cluster(cluster, initial, options, strict=False)
    assert len(result.cost) == 2 and result.cost[1] < result.cost[0]


def test_zone_row_is_the_gradient_of_the_horizontal_clearance(write_script) -> None:
    """Outside a no-fly cylinder, the zone row's coefficients equal the finite-difference
    gradient of the horizontal distance to its axis."""
    data = base_script()
    data["obstacles"] = {
        "no_fly_zones": [{"name": "mast", "center_m": [30.0, 30.0], "radius_m": 2.0}]
    }
    show = load_show(write_script(data))
    start = np.array([[25.0, 25.0, 10.0], [40.0, 25.0, 10.0]])
    goal = start + np.array([[1.0, 0.5, 0.0], [0.0, 1.0, 0.0]])
    cluster, ref = _two_drone_cluster(show, start, goal)
    positions = ref.copy()
    positions[0, 9] = positions[0, 10] = [27.0, 28.5, 10.0]  # stationary chord outside the zone
    it = Iterate(positions, np.zeros_like(positions), np.zeros((2, 40, 3)))
    empty = np.empty(0, dtype=int)
    rows = Rows(
        empty, empty, empty, empty, empty, empty, np.array([0]), np.array([0]), np.array([9])
    )
    problem, lay = build_subproblem(cluster, it, rows, 1.0, 1e3)
    A = problem.A.tocsr()
    row = next(r for r in range(A.shape[0]) if A[r, lay.slack0] != 0)
    coeffs = A[row].toarray().ravel()[lay.p(0, 9, np.arange(3))]
    centre = np.array([30.0, 30.0])

    def clearance(p: np.ndarray) -> float:
        return float(np.linalg.norm(p[:2] - centre))

    eps = 1e-6
    numeric = np.array(
        [
            (clearance(positions[0, 9] + eps * e) - clearance(positions[0, 9] - eps * e))
            / (2 * eps)
            for e in np.eye(3)
        ]
    )
    assert np.allclose(-coeffs, numeric, atol=1e-6)
