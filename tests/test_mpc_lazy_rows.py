"""Separation rows only where the warm start comes near: every other candidate pair-step is
checked in the solution, and a second pass adds the rows the solution comes near."""

from __future__ import annotations

import numpy as np

from showc import mpc, wind
from tests import test_mpc

paper = test_mpc.paper  # the compiled paper show (a module fixture)


def test_a_pair_the_first_pass_left_without_rows_is_held_by_the_second(paper, monkeypatch) -> None:
    # With no margin the first pass has rows only where the warm start is already too
    # close; under the turbulence of test_mpc's separation test its solutions bring other
    # pairs under the distance, which the second pass must hold.
    closest: list[float] = []
    original = mpc.MPCController._solve_cluster

    def recording(self, cluster, lin, predicted, horizon):
        x, u = original(self, cluster, lin, predicted, horizon)
        pairs = self._cluster_pairs(cluster, predicted)
        gaps = self._pair_gaps(pairs, x, predicted)
        closest.append(float(np.linalg.norm(gaps, axis=-1).min(initial=np.inf)))
        return x, u

    monkeypatch.setattr(mpc.MPCController, "_solve_cluster", recording)
    spec = wind.WindSpec(speed_mps=6.0, from_deg=0.0, turbulence=wind.Turbulence(3.0, 10.0, 0.0, 0))
    controller = test_mpc._controller(paper, separation_row_margin_m=0.0)
    _, replanned = test_mpc._fly(paper, spec, controller)
    separation_missed = [missed[8] for missed in controller.stats.missed_rows]
    assert sum(separation_missed) >= 1  # the first pass did leave such pairs
    # every solution used keeps every candidate pair at the required distance
    assert min(closest) >= controller._required_m - 1e-3
    assert replanned.min_separation_m >= paper.safety_distance_m
    assert controller.stats.fallbacks == 0
