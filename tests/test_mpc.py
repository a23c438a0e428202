"""MPC re-planning with SCP in closed loop: the disturbance observer, the plan reproduced in
calm air, separation held where the autopilot-like tracker loses it, and the fallback."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from showc import mpc, vehicle, wind
from showc import simulate as sim
from showc.compiled.show import read_compiled
from showc.errors import SolverError

PAPER = Path(__file__).resolve().parents[1] / "shows" / "paper_grid_to_circle.yaml"
PARAMS = vehicle.VehicleParams()


@pytest.fixture(scope="module")
def paper(tmp_path_factory):
    from showc.compile import compile_show

    out = tmp_path_factory.mktemp("mpc") / "out"
    compile_show(PAPER, out)
    return read_compiled(out)


def _controller(compiled, **options) -> mpc.MPCController:
    return mpc.MPCController(
        compiled.trajectory,
        PARAMS,
        mpc.FleetLimits.of(compiled.limits),
        compiled.safety_distance_m,
        compiled.zones,
        compiled.fence,
        mpc.MPCOptions(**options),
    )


def _fly(
    compiled, spec: wind.WindSpec, controller
) -> tuple[sim.SimulatedFlight, sim.FlightFigures]:
    flight = sim.fly_closed_loop(
        compiled.trajectory,
        PARAMS,
        wind.WindField(spec, compiled.n_drones, compiled.heading_deg),
        controller,
        sim.SimulationOptions(control_period_s=0.1),
    )
    return flight, sim.flight_figures(flight, compiled.trajectory, compiled.zones, compiled.fence)


def test_observer_learns_a_constant_wind_as_the_drag_it_causes() -> None:
    # A drone released from hover in a steady 5 m/s wind, period after period: the additive
    # acceleration that explains its motion is the drag k_d |w| w (the observer's model has
    # no wind), to within the drag's change over the 0.1 s the drone drifts.
    wind_mps = np.array([[5.0, -2.0, 0.0]])
    observer = mpc.DisturbanceObserver(1, PARAMS, gain=0.3)
    hover = PARAMS.hover_state(np.zeros((1, 3)), np.zeros((1, 3)))
    u = np.zeros((1, 3))
    for _ in range(60):
        observer.applied(hover, u, 0.1)
        observer.update(vehicle.step(PARAMS, hover, u, 0.1, wind_mps))
    k_d = PARAMS.drag_per_mass_per_m
    expected = k_d * np.linalg.norm(wind_mps) * wind_mps[0]
    np.testing.assert_allclose(observer.estimate_mps2[0], expected, rtol=0.03, atol=1e-3)
    # and the estimate explains the motion: the model with it predicts the measured velocity
    predicted = vehicle.step(PARAMS, hover, u, 0.1, None, observer.estimate_mps2)
    measured = vehicle.step(PARAMS, hover, u, 0.1, wind_mps)
    np.testing.assert_allclose(predicted[:, 3:6], measured[:, 3:6], atol=1e-6)


def test_mpc_in_calm_air_reproduces_the_plan_within_a_centimetre(paper) -> None:
    _, figures = _fly(paper, wind.WindSpec(), _controller(paper, replan_all=True))
    assert figures.tracking_max_m < 0.01
    assert figures.min_separation_m >= paper.safety_distance_m - 0.01


def test_mpc_holds_separation_where_track_loses_it(paper) -> None:
    # Seeded, uncorrelated turbulence on a steady wind: each drone pushed its own way.
    spec = wind.WindSpec(speed_mps=6.0, from_deg=0.0, turbulence=wind.Turbulence(3.0, 10.0, 0.0, 0))
    _, tracked = _fly(paper, spec, sim.PlanTracker(paper.trajectory, sim.TrackGains()))
    controller = _controller(paper)
    _, replanned = _fly(paper, spec, controller)
    assert tracked.min_separation_m < paper.safety_distance_m - 0.2
    assert replanned.min_separation_m >= paper.safety_distance_m
    assert replanned.min_zone_clearance_m is not None and replanned.min_zone_clearance_m >= 0.0
    assert replanned.keyframe_errors_m[-1][2] < tracked.keyframe_errors_m[-1][2]
    assert controller.stats.fallbacks == 0


def test_a_failed_replan_brakes_and_holds(paper, monkeypatch) -> None:
    def failing(*_args, **_kwargs):
        raise SolverError("planted failure", status="NumericalError")

    monkeypatch.setattr(mpc, "solve", failing)
    controller = _controller(paper, replan_all=True)
    flight, _ = _fly(paper, wind.WindSpec(), controller)
    assert controller.stats.fallbacks >= 1
    # Every drone braked where the fallback caught it and stays there, at rest.
    speeds = np.linalg.norm(flight.velocities_mps[:, -1], axis=1)
    assert speeds.max() < 0.05
    drift = np.linalg.norm(flight.positions_m[:, -1] - flight.positions_m[:, 0], axis=1)
    assert drift.max() < 0.2
