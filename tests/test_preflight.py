"""Issue 13: `validate` runs every check that needs no planner, and `compile` runs them first;
each error names the file, line and field. The bounds are valid: never above what a drone
flying straight at the limits needs. And the one- and two-drone shows compile."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from typer.testing import CliRunner

from showc.cli import app
from showc.plan.profile import min_duration_s
from showc.preflight import BOUND_TOLERANCE, BOUND_TOLERANCE_S, reach_bound_s
from showc.show.schema import Limits
from tests.conftest import base_script

runner = CliRunner()


def _line(script: Path, text: str) -> int:
    """1-based line of the first line of the script containing `text`."""
    return next(i for i, li in enumerate(script.read_text().splitlines(), 1) if text in li)


def _validate(script: Path) -> tuple[int, str]:
    result = runner.invoke(app, ["validate", str(script)])
    assert "Traceback" not in result.output
    return result.exit_code, result.output


def test_validate_refuses_a_takeoff_too_short(write_script) -> None:
    data = base_script()
    data["timeline"]["takeoff"]["duration_s"] = 1.0  # 5 m at 3 m/s and 4 m/s^2: >= 2.4 s
    script = write_script(data)
    code, output = _validate(script)
    assert code == 3, output
    line = _line(script, "duration_s: 1.0")
    assert f"show.yaml:{line}: timeline.takeoff.duration_s: takeoff of 1 s is too short" in output


def test_validate_refuses_a_descent_too_short(write_script) -> None:
    data = base_script()
    data["timeline"]["landing"]["descent_s"] = 1.0
    script = write_script(data)
    code, output = _validate(script)
    assert code == 3 and "timeline.landing.descent_s" in output and "descending 5 m" in output
    assert f"show.yaml:{_line(script, 'descent_s: 1.0')}:" in output


def test_validate_refuses_a_transition_no_assignment_can_fly(write_script) -> None:
    data = base_script()
    data["formations"][1]["offset_m"] = [400.0, 2.0, 10.0]  # 400 m at 5 m/s: >= 81 s
    data["timeline"]["keyframes"][1]["transition_s"] = 60.0
    data["timeline"]["landing"]["transition_s"] = 120.0
    script = write_script(data)
    code, output = _validate(script)
    assert code == 3, output
    assert "timeline.keyframes[1].transition_s" in output and "square -> line" in output
    assert f"show.yaml:{_line(script, 'transition_s: 60.0')}:" in output
    assert "line -> homes" not in output  # 120 s is enough for the way back


def test_validate_accepts_the_durations_the_planner_flies(write_script) -> None:
    code, output = _validate(write_script(base_script()))
    assert code == 0 and "valid" in output


def _zone(**fields: Any) -> dict[str, Any]:
    return {"no_fly_zones": [{"name": "mast", **fields}]}


def test_a_zone_over_a_home_is_reported_as_such(tmp_path: Path, write_script) -> None:
    data = base_script()
    data["fleet"]["homes"] = {"points_m": [[0, 0], [4, 0], [0, 4], [4, 4]]}
    data["obstacles"] = _zone(center_m=[4.0, 4.0], radius_m=0.5, z_max_m=3.0)
    script = write_script(data)
    code, output = _validate(script)
    assert code == 2, output
    assert "fleet.homes.points_m[3]" in output
    assert "home of drone_004 at (4.00, 4.00) lies inside no-fly zone 'mast'" in output
    result = runner.invoke(app, ["compile", str(script), "-o", str(tmp_path / "o")])
    assert result.exit_code == 2 and "lies inside no-fly zone 'mast'" in result.output
    assert "route around" not in result.output and "separation" not in result.output


def test_a_zone_across_a_takeoff_column_is_reported_as_such(tmp_path: Path, write_script) -> None:
    data = base_script()
    # 3 m to 4 m above home 0 (at the origin): under the takeoff's 5 m, above the ground.
    data["obstacles"] = _zone(center_m=[0.5, 0.0], radius_m=1.0, z_min_m=3.0, z_max_m=4.0)
    script = write_script(data)
    code, output = _validate(script)
    assert code == 2, output
    assert f"show.yaml:{_line(script, 'altitude_m: 5.0')}: timeline.takeoff.altitude_m" in output
    assert "the takeoff column of drone_001" in output and "crosses no-fly zone 'mast'" in output
    assert "the landing descent column of drone_001" in output  # lands the same way
    result = runner.invoke(app, ["compile", str(script), "-o", str(tmp_path / "o")])
    assert result.exit_code == 2 and "takeoff column" in result.output
    assert "route around" not in result.output


def test_a_zone_above_the_columns_is_fine(write_script) -> None:
    data = base_script()
    data["obstacles"] = _zone(center_m=[0.0, 0.0], radius_m=1.0, z_min_m=20.0, z_max_m=30.0)
    code, output = _validate(write_script(data))
    assert code == 0, output


def test_a_takeoff_above_the_fence_ceiling_is_refused(write_script) -> None:
    data = base_script()
    data["obstacles"] = {
        "geofence": {"box_m": {"min_m": [-20, -20], "max_m": [30, 30]}, "ceiling_m": 4.0}
    }
    data["formations"][0]["offset_m"] = [2.0, 2.0, 3.0]
    data["formations"][1]["offset_m"] = [2.0, 2.0, 3.0]
    code, output = _validate(write_script(data))
    assert code == 2 and "takeoff altitude 5 m is above the geofence ceiling 4 m" in output


def test_compile_refuses_an_impossible_transition_of_a_large_fleet_at_once(
    tmp_path: Path, write_script
) -> None:
    """Before: 10 minutes of assignment on 100,000 drones. Now refused before assigning."""
    data = base_script()
    data["fleet"]["drones"] = 10_000
    data["fleet"]["homes"] = {"grid": {"rows": 100, "columns": 100, "spacing_m": 3.0}}
    grid = {"grid": {"rows": 100, "columns": 100, "spacing_m": 3.0}}
    data["formations"] = [
        {"name": "carpet", "shape": grid, "offset_m": [148.5, 148.5, 10.0]},
        {"name": "far", "shape": grid, "offset_m": [3000.0, 148.5, 10.0]},
    ]
    data["timeline"]["keyframes"] = [
        {"formation": "carpet", "transition_s": 10.0},
        {"formation": "far", "transition_s": 10.0},
    ]
    data["timeline"]["landing"]["transition_s"] = 300.0
    script = write_script(data)
    result = runner.invoke(app, ["compile", str(script), "-o", str(tmp_path / "o")])
    assert result.exit_code == 3, result.output
    assert "timeline.keyframes[1].transition_s" in result.output
    assert "carpet -> far lasts 10 s" in result.output and "planning" not in result.output


LIMITS = Limits(
    max_speed_xy_mps=5.0,
    max_speed_up_mps=3.0,
    max_speed_down_mps=2.0,
    max_accel_mps2=4.0,
    min_altitude_m=0.0,
    max_altitude_m=100.0,
)


@settings(max_examples=300, deadline=None)
@given(
    start=arrays(np.float64, (3,), elements=st.floats(-50.0, 50.0)),
    move=arrays(np.float64, (3,), elements=st.floats(-60.0, 60.0)),
    others=arrays(np.float64, (4, 3), elements=st.floats(-80.0, 80.0)),
)
def test_the_bound_never_exceeds_the_straight_line_time(start, move, others) -> None:
    """Whichever candidate a drone is assigned, the bound is at most the time the planner's
    own straight rest-to-rest line takes to it: a valid lower bound never refuses a show."""
    candidates = np.vstack([start + move, others])
    forward = reach_bound_s(start[None], candidates, LIMITS, towards=True)[0]
    backward = reach_bound_s(
        (start + move)[None], np.vstack([start, others]), LIMITS, towards=False
    )[0]
    straight = min_duration_s(move, LIMITS)
    # Within the tolerances preflight grants (rounding of distances near 0 m).
    assert forward <= straight * (1 + BOUND_TOLERANCE) + BOUND_TOLERANCE_S
    assert backward <= straight * (1 + BOUND_TOLERANCE) + BOUND_TOLERANCE_S


def test_the_bound_is_tight_for_a_single_vertical_or_horizontal_move() -> None:
    up = reach_bound_s(np.zeros((1, 3)), np.array([[0.0, 0.0, 30.0]]), LIMITS)[0]
    assert up == pytest.approx(min_duration_s(np.array([0.0, 0.0, 30.0]), LIMITS))
    down = reach_bound_s(np.array([[0.0, 0.0, 30.0]]), np.zeros((1, 3)), LIMITS)[0]
    assert down == pytest.approx(min_duration_s(np.array([0.0, 0.0, -30.0]), LIMITS))
    side = reach_bound_s(np.zeros((1, 3)), np.array([[40.0, 0.0, 0.0]]), LIMITS)[0]
    assert side == pytest.approx(min_duration_s(np.array([40.0, 0.0, 0.0]), LIMITS))


def _small_fleet(points: list[list[float]]) -> dict[str, Any]:
    data = base_script()
    data["fleet"]["drones"] = len(points)
    data["fleet"]["homes"] = {"points_m": points}
    data["formations"] = [
        {
            "name": "up",
            "shape": {"points_m": [[x, y, 0.0] for x, y in points]},
            "offset_m": [0, 0, 10],
        },
        {
            "name": "swap",
            "shape": {"points_m": [[x, y + 4.0, 0.0] for x, y in points]},
            "offset_m": [0, 0, 10],
        },
    ]
    data["timeline"]["keyframes"] = [
        {"formation": "up", "transition_s": 4.0, "hold_s": 1.0},
        {"formation": "swap", "transition_s": 4.0, "hold_s": 1.0},
    ]
    return data


@pytest.mark.parametrize("points", [[[0.0, 0.0]], [[0.0, 0.0], [4.0, 0.0]]], ids=["one", "two"])
def test_one_and_two_drone_shows_compile(tmp_path: Path, write_script, points) -> None:
    """Before: the one-drone show wrote a verified OUT, then a TypeError in the summary."""
    script = write_script(_small_fleet(points))
    out = tmp_path / "out"
    result = runner.invoke(app, ["compile", str(script), "-o", str(out), "--workers", "1"])
    assert result.exit_code == 0, result.output
    assert "Traceback" not in result.output and "verified" in result.output
    report = json.loads((out / "report.json").read_text())
    assert report["passed"] and report["drones"] == len(points)
    if len(points) == 1:
        assert "no pairs" in result.output and report["verification"]["min_separation_m"] is None
    else:
        assert report["verification"]["min_separation_m"] >= 2.0
    assert yaml.safe_load((out / "show.yaml").read_text())["fleet"]["drones"] == len(points)
