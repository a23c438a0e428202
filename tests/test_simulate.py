"""Closed-loop simulation: the wind model's conventions and statistics, the track controller
against the plan, and `showc simulate` writing a log that `showc inspect` reads."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from showc import simulate as sim
from showc import vehicle, wind
from showc.cli import app
from showc.compiled.show import read_compiled


def test_wind_directions_are_where_it_blows_from() -> None:
    # Show heading 90: the show frame is east-north-up.
    np.testing.assert_allclose(wind.blowing_toward_show(270.0, 90.0), [1.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(wind.blowing_toward_show(0.0, 90.0), [0.0, -1.0, 0.0], atol=1e-12)
    # Heading 0: the show's +x points north, +y west.
    np.testing.assert_allclose(wind.blowing_toward_show(90.0, 0.0), [0.0, 1.0, 0.0], atol=1e-12)


def test_gust_ramps_holds_and_ends() -> None:
    gust = wind.Gust(6.0, 270.0, onset_s=1.5, rise_s=0.5, duration_s=2.0)
    assert gust.factor(1.0) == 0.0
    assert gust.factor(1.75) == pytest.approx(0.5)
    assert gust.factor(3.0) == 1.0
    assert gust.factor(4.25) == pytest.approx(0.5)
    assert gust.factor(5.0) == 0.0


def test_turbulence_is_seeded_stationary_and_correlated_as_asked() -> None:
    def samples(correlation: float, seed: int) -> np.ndarray:
        spec = wind.WindSpec(turbulence=wind.Turbulence(1.5, 20.0, correlation, seed))
        field = wind.WindField(spec, 40, 90.0)
        out = []
        for _ in range(3000):
            out.append(field.at(field.t_s))
            field.advance(0.05)
        return np.array(out)  # (T, n, 3)

    independent = samples(0.0, 7)
    np.testing.assert_array_equal(independent, samples(0.0, 7))
    assert not np.array_equal(independent, samples(0.0, 8))
    # Horizontal sigma 1.5 m/s, vertical half of it (statistics over 40 drones x 3000 steps).
    assert independent[:, :, 0].std() == pytest.approx(1.5, rel=0.1)
    assert independent[:, :, 2].std() == pytest.approx(0.75, rel=0.1)
    drone_corr = np.corrcoef(independent[:, 0, 0], independent[:, 1, 0])[0, 1]
    assert abs(drone_corr) < 0.2
    shared = samples(1.0, 7)
    np.testing.assert_allclose(shared[:, 0], shared[:, 1])


PAPER = Path(__file__).resolve().parents[1] / "shows" / "paper_grid_to_circle.yaml"


@pytest.fixture(scope="module")
def paper(tmp_path_factory):
    from showc.compile import compile_show

    out = tmp_path_factory.mktemp("sim") / "out"
    compile_show(PAPER, out)
    return read_compiled(out)


def _fly(compiled, spec: wind.WindSpec) -> sim.FlightFigures:
    flight = sim.simulate_track(
        compiled.trajectory,
        vehicle.VehicleParams(),
        wind.WindField(spec, compiled.n_drones, compiled.heading_deg),
    )
    return sim.flight_figures(flight, compiled.trajectory, compiled.zones, compiled.fence)


def test_track_follows_the_plan_in_calm_air_and_drifts_in_a_gust(paper) -> None:
    calm = _fly(paper, wind.WindSpec())
    assert calm.tracking_max_m < 0.15
    assert calm.keyframe_errors_m[-1][2] < 0.05
    assert calm.min_separation_m > paper.safety_distance_m - 0.05
    gusty = _fly(paper, wind.WindSpec(gust=wind.Gust(6.0, 270.0, 1.5, 0.5)))
    assert gusty.tracking_max_m > 2 * calm.tracking_max_m
    assert gusty.keyframe_errors_m[-1][2] > calm.keyframe_errors_m[-1][2]


def test_continuous_separation_finds_a_minimum_between_samples() -> None:
    # Two drones passing each other: closest at t = 0.05, between the samples 0 and 0.1.
    times = np.array([0.0, 0.1])
    positions = np.array(
        [[[-0.5, 0.0, 10.0], [0.5, 0.0, 10.0]], [[0.5, 3.0, 10.0], [-0.5, 3.0, 10.0]]]
    )
    velocities = np.array([[[10.0, 0, 0], [10.0, 0, 0]], [[-10.0, 0, 0], [-10.0, 0, 0]]])
    d, pair, t = sim.min_separation_continuous(times, positions, velocities)
    assert d == pytest.approx(3.0, abs=1e-9)
    assert pair == (0, 1)
    assert t == pytest.approx(0.05, abs=1e-9)


def test_simulate_writes_a_log_that_inspect_reads(paper, tmp_path) -> None:
    log = tmp_path / "sim.mcap"
    result = CliRunner().invoke(
        app, ["simulate", str(paper.folder), "--gust", "6:270:1.5:0.5", "--record", str(log)]
    )
    assert result.exit_code == 0, result.output
    assert "smallest separation" in result.output
    inspected = CliRunner().invoke(app, ["inspect", str(log)])
    assert inspected.exit_code == 0, inspected.output
    # 5 s of show at 10 reports a second per drone, the first and the last included.
    assert "816 reports from 16 drones" in inspected.output


def test_simulate_refuses_a_bad_wind_file(paper, tmp_path) -> None:
    bad = tmp_path / "wind.yaml"
    bad.write_text("steady:\n  speed_mps: fast\n  from_deg: 90\n", encoding="utf-8")
    result = CliRunner().invoke(app, ["simulate", str(paper.folder), "--wind", str(bad)])
    assert result.exit_code == 2
    assert "wind.yaml" in result.output and "speed_mps" in result.output


def test_the_vehicle_model_comes_from_the_fleet_section(write_script, tmp_path) -> None:
    from conftest import base_script

    data = base_script()
    data["fleet"]["vehicle"] = {"mass_kg": 2.0, "max_tilt_deg": 25.0, "response_time_s": 0.2}
    out = tmp_path / "out"
    result = CliRunner().invoke(app, ["compile", str(write_script(data)), "-o", str(out)])
    assert result.exit_code == 0, result.output
    params = read_compiled(out).vehicle
    assert (params.mass_kg, params.max_tilt_deg, params.response_time_s) == (2.0, 25.0, 0.2)
    assert params.max_thrust_to_weight == vehicle.VehicleParams().max_thrust_to_weight
    data["fleet"]["vehicle"] = {"max_thrust_to_weight": 0.9}  # could not hover
    bad = CliRunner().invoke(app, ["validate", str(write_script(data, "bad.yaml"))])
    assert bad.exit_code == 2
    assert "bad.yaml" in bad.output and "fleet.vehicle.max_thrust_to_weight" in bad.output
