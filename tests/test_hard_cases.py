"""Scaled-down versions of bench/hard.py's cases that were slow or unsolved: each verifies.

- own-home landing of 16 drones from the reversed order (every straight line through the
  middle at one instant): planned as a turn of the formation;
- a dense exchange of 27 drones between a 3x3x3 grid and a sphere at 1.025 x the safety
  distance: clusters larger than the joint limit, planned by priority in batches;
- the same landing with the turn disabled: the layered guess and batched SCP still separate it.

Timing lives in bench/hard.py; these assert only that the plans verify.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from scipy.spatial.distance import pdist

import showc.plan.show_plan as show_plan
from showc.compile import plan_and_verify
from showc.plan.profile import trapezoid
from showc.plan.turn import fit_turn, turned_lines
from showc.script_file import load_show
from showc.show.formations import sphere_slots
from showc.show.schema import SphereShape

BENCH_SHOWS = Path(__file__).resolve().parent.parent / "bench" / "shows"


def _bench(name: str) -> dict[str, Any]:
    data: dict[str, Any] = yaml.safe_load((BENCH_SHOWS / name).read_text(encoding="utf-8"))
    return data


def _reversed_landing_16() -> dict[str, Any]:
    data = _bench("reversed_landing_100.yaml")
    data["fleet"]["drones"] = 16
    data["fleet"]["homes"] = {
        "grid": {"rows": 4, "columns": 4, "spacing_m": 3.0, "origin_m": [-4.5, -4.5]}
    }
    for formation in data["formations"]:
        formation["shape"]["grid"].update(rows=4, columns=4)
    return data


def _dense_exchange_27() -> dict[str, Any]:
    data = _bench("dense_exchange_64.yaml")
    spacing = 2.05  # 1.025 x the safety distance of 2.0 m
    unit = sphere_slots(SphereShape(count=27, radius_m=1.0))
    data["fleet"]["drones"] = 27
    data["fleet"]["homes"] = {
        "grid": {"rows": 3, "columns": 9, "spacing_m": 3.0, "origin_m": [-12.0, -3.0]}
    }
    data["formations"][0]["shape"] = {
        "grid": {"rows": 3, "columns": 3, "layers": 3, "spacing_m": spacing}
    }
    radius = float(np.ceil(spacing / pdist(unit).min() * 1e4) / 1e4)
    data["formations"][1]["shape"] = {"sphere": {"count": 27, "radius_m": radius}}
    data["timeline"]["keyframes"] = data["timeline"]["keyframes"][:2]
    return data


def _landing(plan: show_plan.PlanResult) -> show_plan.TransitionStats:
    return next(t for t in plan.transitions if t.target == "homes")


def test_reversed_own_home_landing_verifies_as_a_turn(write_script) -> None:
    show = load_show(write_script(_reversed_landing_16()))
    plan, verification, _ = plan_and_verify(show)
    assert verification.passed
    assert verification.min_separation_m >= show.safety_distance_m
    landing = _landing(plan)
    # The straight lines all crowd through the middle; the turn has none of their conflicts.
    assert landing.straight_line_pairs is not None and landing.straight_line_pairs > 100
    assert landing.initial_guess.startswith("turn of the formation (180 deg")
    assert landing.conflicting_pairs == 0


def test_reversed_own_home_landing_verifies_without_the_turn(write_script, monkeypatch) -> None:
    monkeypatch.setattr(show_plan, "_turn_guess", lambda *args, **kwargs: None)
    show = load_show(write_script(_reversed_landing_16()))
    plan, verification, _ = plan_and_verify(show)
    assert verification.passed
    landing = _landing(plan)
    assert landing.initial_guess.startswith("layered lines")
    # Planned in batches no larger than the joint limit.
    assert max(len(c.drones) for c in landing.clusters) <= show_plan.JOINT_MAX_DRONES


def test_dense_exchange_verifies_in_batches(write_script) -> None:
    show = load_show(write_script(_dense_exchange_27()))
    plan, verification, _ = plan_and_verify(show)
    assert verification.passed
    assert verification.min_separation_m >= show.safety_distance_m
    exchange = plan.transitions[0]
    assert exchange.conflicting_pairs > 0
    assert max(len(c.drones) for c in exchange.clusters) <= show_plan.JOINT_MAX_DRONES


def test_fit_turn_finds_the_angle_and_no_residual() -> None:
    rng = np.random.default_rng(3)
    start = np.column_stack([rng.uniform(-10, 10, (12, 2)), np.full(12, 20.0)])
    angle = np.deg2rad(130.0)
    rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    goal = start.copy()
    goal[:, :2] = (start[:, :2] - start[:, :2].mean(axis=0)) @ rot.T + [5.0, -2.0]
    goal[:, 2] = 12.0
    turn = fit_turn(start, goal)
    assert turn is not None
    assert turn.angle_rad == pytest.approx(angle)
    assert turn.worst_residual_m < 1e-9
    # A turn of less than 10 degrees is no turn: the straight lines are that already.
    assert fit_turn(start, start + np.array([1.0, 0.0, 0.0])) is None


def test_turned_lines_keep_the_formation_rigid_and_end_at_rest() -> None:
    side = np.arange(3) * 3.0
    xy = np.array([(x, y) for x in side for y in side]) - 3.0
    start = np.column_stack([xy, np.full(9, 25.0)])
    goal = np.column_stack([-xy, np.full(9, 10.0)])  # the point reflection: a half turn
    turn = fit_turn(start, goal)
    assert turn is not None and abs(turn.angle_rad) == pytest.approx(np.pi)
    p, v, a = turned_lines(start, goal, turn, trapezoid(200, 0.1, 60))
    np.testing.assert_allclose(p[:, -1], goal, atol=1e-9)
    np.testing.assert_allclose(v[:, -1], 0.0, atol=1e-9)
    # Every pair keeps its start distance (to the ZOH integration's rounding).
    gaps = np.stack([pdist(p[:, k]) for k in range(p.shape[1])])
    np.testing.assert_allclose(gaps, np.broadcast_to(pdist(start), gaps.shape), atol=2e-3)
    # Exact under zero-order hold: each position is the previous one flown for one step.
    dt = 0.1
    np.testing.assert_allclose(p[:, 1:], p[:, :-1] + v[:, :-1] * dt + 0.5 * a * dt * dt, atol=1e-9)
