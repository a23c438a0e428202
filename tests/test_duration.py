"""Shortest transitions: `transition_s: auto`, `showc compile --min-duration`, the search."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from showc.cli import app
from showc.errors import InfeasibleError
from showc.plan.duration import (
    MAX_TRIES,
    DurationSearch,
    Outcome,
    bounds_s,
    first_steps,
    shortest,
)
from showc.show.schema import Limits
from tests.conftest import SHOWS, base_script

runner = CliRunner()
LIMITS = Limits(
    max_speed_xy_mps=5.0,
    max_speed_up_mps=3.0,
    max_speed_down_mps=2.0,
    max_accel_mps2=4.0,
    min_altitude_m=2.0,
    max_altitude_m=50.0,
)


def test_bounds_follow_the_rest_to_rest_formulas():
    # 4 m horizontally: below v^2/a = 6.25 m, a triangle: 2 sqrt(4 / 4) = 2 s.
    # 20 m horizontally: a trapezoid at 5 m/s: 20/5 + 5/4 = 5.25 s.
    # 6 m down at 2 m/s: 6/2 + 2/4 = 3.5 s.
    displacement = np.array([[4.0, 0.0, 0.0], [0.0, 20.0, 0.0], [0.0, 0.0, -6.0]])
    straight, any_path, worst = bounds_s(displacement, LIMITS)
    assert straight == pytest.approx(5.25) and worst == 1
    assert any_path == pytest.approx(5.25)
    # A slanted climb: along the line the climb cone caps the speed (3 m/s / sin 45 deg),
    # whatever the path only the components bound it, so the second bound is lower.
    slant = np.array([[20.0, 0.0, 20.0]])
    straight, any_path, _ = bounds_s(slant, LIMITS)
    along = np.hypot(20.0, 20.0)
    v = 3.0 / np.sin(np.pi / 4)
    assert straight == pytest.approx(along / v + v / 4.0)
    assert any_path == pytest.approx(20.0 / 3.0 + 3.0 / 4.0) and any_path < straight


def test_the_first_try_is_the_shortest_straight_profile_on_the_grid():
    displacement = np.array([[4.0, 0.0, 0.0]])
    steps = first_steps(displacement, 2.0, 0.1, LIMITS)
    assert steps * 0.1 >= 2.0 - 1e-9
    assert steps <= 22  # a step or two above the continuous bound


def _search(bound_s: float = 2.0, dt_s: float = 0.1) -> DurationSearch:
    return DurationSearch(bound_s, bound_s, 0, bound_s, 0.02 * bound_s)


def test_growth_then_bisection_finds_the_shortest_verified_steps():
    calls: list[int] = []

    def attempt(steps: int) -> Outcome[str]:
        calls.append(steps)
        return Outcome(f"plan {steps}") if steps >= 37 else Outcome(None, "conflicts remain")

    search = _search()
    steps, plan = shortest(search, 20, 0.1, attempt, "a -> b")
    assert (steps, plan) == (37, "plan 37")
    assert calls[:4] == [20, 25, 32, 40]  # growth by 1.25 until a try verifies
    assert calls[4:] == [36, 38, 37]  # then bisection between 32 and 40 to one step
    assert search.chosen_s == pytest.approx(3.7)
    assert [t.verified for t in search.tries] == [c >= 37 for c in calls]
    assert search.tries[0].reason == "conflicts remain"
    assert search.to_report()["ratio_to_bound"] == pytest.approx(3.7 / 2.0)


def test_a_search_that_never_verifies_is_infeasible_and_bounded():
    calls: list[int] = []

    def attempt(steps: int) -> Outcome[str]:
        calls.append(steps)
        return Outcome(None, "SCP subproblem infeasible")

    with pytest.raises(InfeasibleError, match=r"a -> b: no duration .* verified in 14 tries"):
        shortest(_search(), 20, 0.1, attempt, "a -> b")
    assert len(calls) == MAX_TRIES
    with pytest.raises(InfeasibleError, match="the last: SCP subproblem infeasible"):
        shortest(_search(), 20, 0.1, attempt, "a -> b", max_steps=60)


def _compile(tmp_path: Path, script: Path, *extra: str) -> dict:
    out = tmp_path / "out"
    result = runner.invoke(app, ["compile", str(script), "-o", str(out), *extra])
    assert result.exit_code == 0, result.output
    assert "shortest transitions" in result.stdout
    return json.loads((out / "report.json").read_text())


def test_auto_transitions_are_searched_reported_and_verified(tmp_path, write_script):
    data = base_script()
    data["timeline"]["keyframes"][1]["transition_s"] = "auto"
    data["timeline"]["landing"]["transition_s"] = "auto"
    report = _compile(tmp_path, write_script(data))
    assert report["passed"]
    fixed, auto, landing = report["transitions"]
    assert "duration_search" not in fixed and fixed["duration_s"] == 4.0
    for t in (auto, landing):
        d = t["duration_search"]
        assert d["bound_s"] > 0 and d["chosen_s"] >= d["bound_s"] - 1e-9
        assert d["chosen_s"] == pytest.approx(t["duration_s"]) == pytest.approx(t["steps"] * 0.1)
        assert any(x["verified"] for x in d["tries"])
        assert d["ratio_to_bound"] <= 1.1  # nothing binds in this small show
    # The trajectory is as long as the chosen durations make it.
    expected = 4.0 + 4.0 + 1.0 + auto["duration_s"] + 1.0 + landing["duration_s"] + 4.0
    assert report["duration_s"] == pytest.approx(expected)


def test_min_duration_makes_every_transition_auto(tmp_path):
    report = _compile(tmp_path, SHOWS / "paper_grid_to_circle.yaml", "--min-duration")
    (transition,) = report["transitions"]
    d = transition["duration_search"]
    assert d["chosen_s"] < 5.0  # the script says 5 s; the limits allow much less
    assert d["chosen_s"] <= 1.1 * d["bound_s"]
    assert report["verification"]["min_separation_m"] >= 3.0


@pytest.mark.parametrize(
    ("where", "value", "message"),
    [
        (("keyframes", 1), "fast", "a valid number; or 'auto'"),
        (("keyframes", 1), -1.0, "greater than or equal to 0; or 'auto'"),
        (("landing",), 0.0, "greater than 0; or 'auto'"),
    ],
)
def test_bad_transition_durations_name_the_field(write_script, where, value, message):
    data = base_script()
    node = data["timeline"]
    for part in where:
        node = node[part]
    node["transition_s"] = value
    result = runner.invoke(app, ["validate", str(write_script(data))])
    assert result.exit_code == 2
    assert "transition_s" in result.output and message in result.output


def test_the_first_keyframe_without_takeoff_has_no_transition_to_search(write_script):
    data = base_script()
    del data["timeline"]["takeoff"]
    data["timeline"]["keyframes"][0]["transition_s"] = "auto"
    result = runner.invoke(app, ["validate", str(write_script(data))])
    assert result.exit_code == 2
    assert "first keyframe has no transition" in result.output
