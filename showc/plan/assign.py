"""Drone-to-slot assignment: minimum total squared distance.

For a square problem, centring both point sets leaves the optimum unchanged
(sum_i a_i . c_b and sum_i c_a . b_pi(i) do not depend on the permutation) and makes
the solver much faster on formations far apart. Large fleets use a sparse k-nearest
candidate graph; it falls back to more neighbours, then to the dense solver, when the
sparse graph has no perfect matching.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import min_weight_full_bipartite_matching
from scipy.spatial import cKDTree

# Dense (exact) below this. The k-nearest graph is not always optimal and was measured slow
# on a carpet-to-sphere transition of 5,000 drones (issue 5).
SPARSE_FROM_DRONES = 20_000
SPARSE_NEIGHBOURS = 32


def _dense(cost: np.ndarray) -> np.ndarray:
    rows, cols = linear_sum_assignment(cost)
    perm = np.empty(cost.shape[0], dtype=int)
    perm[rows] = cols
    return perm


def squared_distances(a_m: np.ndarray, b_m: np.ndarray) -> np.ndarray:
    """(n, 3), (m, 3) -> (n, m) squared distances."""
    return ((a_m[:, None, :] - b_m[None, :, :]) ** 2).sum(axis=-1)


def assign_dense(start_m: np.ndarray, goal_m: np.ndarray) -> np.ndarray:
    """perm such that drone i goes to goal perm[i]; square problems only; centred first."""
    a = start_m - start_m.mean(axis=0)
    b = goal_m - goal_m.mean(axis=0)
    return _dense(squared_distances(a, b))


def assign_sparse(
    start_m: np.ndarray, goal_m: np.ndarray, neighbours: int = SPARSE_NEIGHBOURS
) -> np.ndarray:
    """Centred k-nearest-slot matching; exact when the optimum uses only candidate edges."""
    n = len(start_m)
    a = start_m - start_m.mean(axis=0)
    b = goal_m - goal_m.mean(axis=0)
    tree = cKDTree(b)
    k = min(neighbours, n)
    while True:
        distances, cols = tree.query(a, k=k)
        distances, cols = np.atleast_2d(distances.T).T, np.atleast_2d(cols.T).T
        # +1 keeps zero-cost edges as stored entries (a zero would be read as "no edge").
        weights = distances.ravel() ** 2 + 1.0
        graph = csr_matrix((weights, (np.repeat(np.arange(n), k), cols.ravel())), shape=(n, n))
        try:
            rows, matched = min_weight_full_bipartite_matching(graph)
        except ValueError:
            if k >= n:
                return assign_dense(start_m, goal_m)
            k = min(2 * k, n)
            continue
        perm = np.empty(n, dtype=int)
        perm[rows] = matched
        return perm


def assign(
    start_m: np.ndarray, slots_m: np.ndarray, parking_m: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Assign n drones to all m slots (m <= n) and the rest to parking positions.

    Returns (goals_m (n, 3), in_slot (n,) bool): each drone's goal, and whether that goal is a
    formation slot (False: a parking position, lights off).
    """
    n, m = len(start_m), len(slots_m)
    if m == n:
        perm = (
            assign_sparse(start_m, slots_m)
            if n >= SPARSE_FROM_DRONES
            else assign_dense(start_m, slots_m)
        )
        return slots_m[perm], np.ones(n, dtype=bool)
    if parking_m is None or len(parking_m) < n - m:
        raise ValueError(
            f"{n - m} drones need parking positions, {0 if parking_m is None else len(parking_m)} given"
        )
    targets = np.vstack([slots_m, parking_m])
    cost = squared_distances(start_m, targets)
    # Every slot must be filled: a bonus larger than any cost difference makes the
    # optimum use all m slot columns, then minimizes distance as usual.
    cost[:, :m] -= 2.0 * cost.max() + 1.0
    perm = _dense(cost)
    return targets[perm], perm < m
