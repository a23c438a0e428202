"""Planning at scale: planted conflicts are repaired by clusters, whatever runs the clusters."""

from __future__ import annotations

import numpy as np
import pytest

from showc.parallel import cluster_runner
from showc.plan.show_plan import TransitionStats, plan_transition
from showc.script_file import load_show
from showc.show.model import Show
from showc.trajectory import Segment, ShowTrajectory
from tests.conftest import base_script

ROWS, COLUMNS, SPACING = 10, 20, 4.0


@pytest.fixture(scope="module")
def grid_show(tmp_path_factory) -> Show:
    data = base_script()
    data["fleet"]["drones"] = ROWS * COLUMNS
    data["fleet"]["homes"] = {"grid": {"rows": ROWS, "columns": COLUMNS, "spacing_m": SPACING}}
    data["fleet"]["safety_distance_m"] = 2.5
    data["fleet"]["limits"]["max_accel_mps2"] = 3.0
    data["formations"] = [
        {
            "name": "grid",
            "shape": {"grid": {"rows": ROWS, "columns": COLUMNS, "spacing_m": SPACING}},
            "offset_m": [38.0, 18.0, 15.0],
        }
    ]
    data["timeline"] = {"keyframes": [{"formation": "grid"}]}
    path = tmp_path_factory.mktemp("scale") / "grid.yaml"
    import yaml

    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return load_show(path)


def planted_swaps(
    show: Show, count: int, seed: int = 7
) -> tuple[np.ndarray, np.ndarray, list[tuple[int, int]]]:
    """The grid as start; as goal the same grid with `count` neighbour pairs swapped (head-on)."""
    start = show.formations["grid"].slots_m.copy()
    goal = start.copy()
    rng = np.random.default_rng(seed)
    used: set[int] = set()
    swaps: list[tuple[int, int]] = []
    while len(swaps) < count:
        i = int(rng.integers(len(start)))
        distances = np.linalg.norm(start - start[i], axis=1)
        j = int(np.argsort(distances)[1])
        if i in used or j in used:
            continue
        used |= {i, j}
        goal[[i, j]] = goal[[j, i]]
        swaps.append((i, j))
    return start, goal, swaps


def as_trajectory(
    positions: np.ndarray, velocities: np.ndarray, accel: np.ndarray, dt: float
) -> ShowTrajectory:
    steps = accel.shape[1]
    n = positions.shape[0]
    return ShowTrajectory(
        np.arange(steps + 1) * dt,
        positions,
        velocities,
        accel,
        np.zeros((n, steps + 1, 3)),
        (Segment("transition", 0, steps, "grid", "grid"),),
    )


def test_cluster_repair_resolves_planted_conflicts_in_a_200_drone_show(
    grid_show: Show, monkeypatch
) -> None:
    import showc.plan.show_plan as show_plan
    from showc.verify import verify

    # Planted swaps are exactly head-on: the split guess alone would clear them.
    monkeypatch.setattr(show_plan, "SYMMETRIC_MISS_SHARE", 0.0)

    start, goal, swaps = planted_swaps(grid_show, 12)
    stats = TransitionStats("grid", "grid", 8.0, 80, 0.1)
    leg = plan_transition(grid_show, start, goal, 80, 0.1, stats)
    assert stats.conflicting_pairs > 0
    repaired = {int(d) for c in stats.clusters for d in c.drones}
    assert {d for pair in swaps for d in pair} <= repaired
    assert len(repaired) < len(start) // 2  # only the conflicting drones were optimized
    untouched = np.setdiff1d(np.arange(len(start)), sorted(repaired))
    assert np.allclose(leg.positions_m[untouched, -1], goal[untouched])
    result = verify(
        grid_show, as_trajectory(leg.positions_m, leg.velocities_mps, leg.accelerations_mps2, 0.1)
    )
    assert result.min_separation_m >= grid_show.safety_distance_m
    assert result.violation_count == 0, result.failure_message()


def test_runners_give_identical_trajectories(grid_show: Show, monkeypatch) -> None:
    import showc.plan.show_plan as show_plan

    monkeypatch.setattr(show_plan, "SYMMETRIC_MISS_SHARE", 0.0)  # clusters, not the split
    start, goal, _ = planted_swaps(grid_show, 6, seed=3)

    def plan(**runner) -> np.ndarray:
        with cluster_runner(min_pool_work=0, **runner) as map_fn:
            stats = TransitionStats("grid", "grid", 8.0, 80, 0.1)
            return plan_transition(
                grid_show, start, goal, 80, 0.1, stats, map_fn=map_fn
            ).positions_m

    serial = plan(workers=1)
    pooled = plan(workers=2)
    assert np.array_equal(serial, pooled)
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as local:
        on_dask = plan(scheduler=local.scheduler_address)
    assert np.array_equal(serial, on_dask)
