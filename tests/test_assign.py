"""Assignment: optimal against brute force, sparse equals dense, and the CAPT separation property."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from showc.plan.assign import assign, assign_dense, assign_sparse, squared_distances
from showc.plan.profile import choose_profile, straight_lines
from showc.show.formations import min_spacing
from showc.show.schema import Limits

LIMITS = Limits(
    max_speed_xy_mps=50,
    max_speed_up_mps=50,
    max_speed_down_mps=50,
    max_accel_mps2=50,
    min_altitude_m=0,
    max_altitude_m=1000,
)


def brute_force_cost(a: np.ndarray, b: np.ndarray) -> float:
    cost = squared_distances(a, b)
    return min(
        sum(cost[i, p[i]] for i in range(len(a))) for p in itertools.permutations(range(len(b)))
    )


@pytest.mark.parametrize("seed", range(8))
def test_dense_assignment_is_optimal_against_brute_force(seed: int) -> None:
    rng = np.random.default_rng(seed)
    a = rng.uniform(-20, 20, (6, 3))
    b = rng.uniform(-20, 20, (6, 3)) + rng.uniform(
        -100, 100, 3
    )  # far apart: centring must not change the optimum
    perm = assign_dense(a, b)
    assert sorted(perm) == list(range(6))
    assert squared_distances(a, b)[np.arange(6), perm].sum() == pytest.approx(
        brute_force_cost(a, b)
    )


@pytest.mark.parametrize("seed", range(4))
def test_parking_fills_every_slot_and_is_optimal(seed: int) -> None:
    rng = np.random.default_rng(seed)
    drones = rng.uniform(-10, 10, (5, 3))
    slots = rng.uniform(-10, 10, (3, 3))
    parking = rng.uniform(-10, 10, (3, 3))
    goals, in_slot = assign(drones, slots, parking)
    assert in_slot.sum() == 3
    assert {tuple(g) for g in goals[in_slot]} == {tuple(s) for s in slots}
    targets = np.vstack([slots, parking])
    best = np.inf
    for chosen in itertools.permutations(range(6), 5):
        if set(range(3)) <= set(chosen):
            best = min(
                best, sum(squared_distances(drones, targets)[i, c] for i, c in enumerate(chosen))
            )
    assert ((drones - goals) ** 2).sum() == pytest.approx(best)


@pytest.mark.parametrize("n", [50, 400])
def test_sparse_assignment_equals_dense(n: int) -> None:
    rng = np.random.default_rng(n)
    side = int(np.ceil(np.sqrt(n)))
    grid = np.array([(i % side, i // side, 0.0) for i in range(n)]) * 3.0
    angle = rng.uniform(0, 2 * np.pi)
    sphere = rng.normal(size=(n, 3))
    sphere = sphere / np.linalg.norm(sphere, axis=1, keepdims=True) * 3.0 * np.sqrt(n / 4)
    sphere = sphere + np.array([np.cos(angle), np.sin(angle), 2.0]) * 40.0
    dense = assign_dense(grid, sphere)
    sparse = assign_sparse(grid, sphere)
    cost = squared_distances(grid, sphere)
    assert cost[np.arange(n), sparse].sum() == pytest.approx(
        cost[np.arange(n), dense].sum(), rel=1e-12
    )


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(4, 24))
def test_assigned_straight_lines_keep_spacing_over_sqrt2(seed: int, n: int) -> None:
    """CAPT: with the optimal assignment and one shared profile, no pair comes closer than
    1/sqrt(2) of the smaller formation spacing."""
    rng = np.random.default_rng(seed)
    start = rng.uniform(-15, 15, (n, 3))
    goal = rng.uniform(-15, 15, (n, 3)) + rng.uniform(-10, 10, 3)
    spacing = min(min_spacing(start), min_spacing(goal))
    goals = goal[assign_dense(start, goal)]
    profile = choose_profile(goals - start, 40, 0.1, LIMITS)
    assert profile is not None
    positions, _, _ = straight_lines(start, goals, profile)
    s = np.linspace(0, 1, 201)[:, None, None]
    path = (1 - s) * start[None] + s * goals[None]  # the same geometric path, densely
    gaps = np.linalg.norm(path[:, :, None] - path[:, None, :], axis=-1)
    gaps[:, np.arange(n), np.arange(n)] = np.inf
    assert gaps.min() >= spacing / np.sqrt(2) - 1e-9
    # and the timed trajectory runs exactly along that path
    direction = goals - start
    frac = (
        np.einsum("nkx,nx->nk", positions - start[:, None], direction)
        / np.einsum("nx,nx->n", direction, direction)[:, None]
    )
    assert np.allclose(frac, frac[0][None, :], atol=1e-9)
