"""The MPC's parts that its speed rests on: the plan sampled over the horizon in one pass,
the growing move blocks, the sensitivities of the linearization at every step, and the trust
region added only where a solution reaches it."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from showc import mpc, vehicle, wind
from showc import simulate as sim
from tests import test_mpc

PARAMS = vehicle.VehicleParams()
paper = test_mpc.paper  # the compiled paper show (a module fixture)
_controller = test_mpc._controller


@pytest.mark.parametrize("t_s", [-0.3, 0.0, 1.234, 3.95, 4.9, 7.0])
def test_the_horizon_is_the_plan_at_every_step(paper, t_s) -> None:
    controller = _controller(paper)
    p, v, a = controller._reference(t_s)
    o = controller.options
    for k in range(o.steps + 1):
        p_k, v_k, a_k = sim.planned_state(paper.trajectory, t_s + k * o.step_s)
        np.testing.assert_allclose(p[:, k], p_k, atol=1e-12)
        np.testing.assert_allclose(v[:, k], v_k, atol=1e-12)
        np.testing.assert_allclose(a[:, k], a_k, atol=1e-12)


def test_move_blocks_grow() -> None:
    options = mpc.MPCOptions(single_steps=2, block_steps=3, block_growth_steps=2)
    expand = options.expansion().reshape(options.steps, 3, -1)
    block = np.argmax(expand[:, 0] != 0, axis=1) // 3
    assert np.bincount(block).tolist() == [1, 1, 3, 5, 7, 3]
    # every step's command is exactly one block's variables
    np.testing.assert_array_equal(expand.sum(axis=2), np.ones((options.steps, 3)))
    flat = mpc.MPCOptions(single_steps=5, block_steps=3, block_growth_steps=0).expansion()
    assert flat.shape == (60, 3 * (5 + 5))


def test_sensitivities_match_the_model_flown(paper) -> None:
    # G (the model linearized at every step) against the nonlinear rollout:
    # x(w + δ) - x(w) = G δ to within the drag Jacobian's change over a step.
    controller = _controller(paper)
    rng = np.random.default_rng(3)
    n = paper.n_drones
    horizon = controller._reference(1.0)
    # drones pushed off the plan (its state at t = 1 s): half a metre, a metre per second
    off_p = horizon[0][:, 0] + rng.normal(0, 0.5, (n, 3))
    states = PARAMS.hover_state(off_p, horizon[1][:, 0] + rng.normal(0, 1.0, (n, 3)))
    disturbance = rng.normal(0, 0.5, (n, 3))
    drones = np.arange(n)
    lin = controller._linearize(drones, 1.0, states, horizon, disturbance)
    o = controller.options

    def flown(w: np.ndarray) -> np.ndarray:
        u = (w @ lin.expand.T).reshape(n, o.steps, 3)
        x = [states]
        for k in range(o.steps):
            x.append(vehicle.step(PARAMS, x[-1], u[:, k], o.step_s, None, disturbance, False))
        return np.stack(x, axis=1)

    np.testing.assert_allclose(flown(lin.w_bar), lin.x_bar, atol=1e-12)
    delta = rng.normal(0, 0.3, lin.w_bar.shape)
    moved = flown(lin.w_bar + delta) - lin.x_bar
    predicted = np.einsum("mkij,mj->mki", lin.g, delta)
    assert np.abs(moved).max() > 0.1  # the perturbation moves the drones
    assert np.abs(moved - predicted).max() < 0.02 * np.abs(moved).max()


def test_the_trust_region_holds_where_a_solution_reaches_it(paper, monkeypatch) -> None:
    # A small trust radius under a gust: the first pass (no trust rows, the warm start is at
    # the region's centre) moves farther; the second keeps every block end within it.
    solved: list[tuple[mpc._Linearization, np.ndarray]] = []
    original = mpc.MPCController._solve_cluster

    def recording(self, cluster, lin, predicted, horizon):
        x, u = original(self, cluster, lin, predicted, horizon)
        solved.append((lin, x))
        return x, u

    monkeypatch.setattr(mpc.MPCController, "_solve_cluster", recording)
    radius = 0.05
    controller = _controller(paper, trust_radius_m=radius)
    spec = wind.WindSpec(gust=wind.Gust(8.0, 270.0, 0.2, 0.3))
    field = wind.WindField(spec, paper.n_drones, paper.heading_deg)
    plan = paper.trajectory
    stop = int(np.searchsorted(plan.times_s, 1.5)) + 1  # the first 1.5 s
    first = replace(
        plan,
        times_s=plan.times_s[:stop],
        positions_m=plan.positions_m[:, :stop],
        velocities_mps=plan.velocities_mps[:, :stop],
        accelerations_mps2=plan.accelerations_mps2[:, : stop - 1],
        colors_rgb=plan.colors_rgb[:, :stop],
        segments=(),
    )
    sim.fly_closed_loop(
        first, PARAMS, field, controller, sim.SimulationOptions(control_period_s=0.1)
    )
    steps = controller._trust_steps
    moved = [np.abs(x[:, steps, 0:3] - lin.x_bar[:, steps, 0:3]).max() for lin, x in solved]
    assert len(controller.stats.qp_iterations) > len(solved)  # some QPs took a second pass
    assert max(moved) > 0.9 * radius  # where the region binds
    assert max(moved) <= radius + 1e-4
    assert controller.stats.fallbacks == 0
