"""Deviation from plan and flown separation: by construction and against brute force."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_mcap_support import paper_show, straight_trajectory

from showc.flown import (
    deviation_from_plan,
    min_flown_separation,
    min_separation,
    planned_positions,
)
from showc.telemetry import FlownTelemetry, TelemetrySample


def _sample(drone: int, t_s: float, position) -> TelemetrySample:
    return TelemetrySample(
        drone, t_s, np.asarray(position, dtype=float), np.zeros(3), np.zeros(3), "GUIDED", True, 1.0
    )


def _brute(points: np.ndarray) -> tuple[float, tuple[int, int]]:
    d = np.linalg.norm(points[:, None] - points[None], axis=2)
    np.fill_diagonal(d, np.inf)
    i, j = np.unravel_index(np.argmin(d), d.shape)
    return float(d[i, j]), (min(i, j), max(i, j))


def test_planned_positions_are_the_exact_zoh_state():
    trajectory = straight_trajectory(paper_show())
    times = np.array([-1.0, 0.0, 0.05, 1.234, 2.5, 4.99, 6.0, 9.0])
    for drone in (0, 7, 15):
        expected = np.array([trajectory.state_at(t)[0][drone] for t in times])
        assert np.allclose(
            planned_positions(trajectory, drone, times), expected, atol=1e-12, rtol=0
        )


def test_deviation_finds_the_planted_offset():
    trajectory = straight_trajectory(paper_show())
    telemetry = FlownTelemetry(start_epoch_s=0.0, drones=16)
    rng = np.random.default_rng(3)
    for t in np.arange(0.0, 6.0, 0.2):
        p, _ = trajectory.state_at(t)
        for i in range(16):
            telemetry.add(_sample(i, float(t), p[i] + rng.uniform(-0.05, 0.05, 3)))
    p, _ = trajectory.state_at(3.3)
    telemetry.add(_sample(11, 3.3, p[11] + [0.3, -0.4, 0.0]))  # 0.5 m off, between reports
    worst, drone, t_s = deviation_from_plan(trajectory, telemetry)
    assert (drone, t_s) == (11, 3.3)
    assert worst == pytest.approx(0.5, abs=1e-12)


def test_reports_without_a_position_are_left_out():
    trajectory = straight_trajectory(paper_show())
    telemetry = FlownTelemetry(start_epoch_s=0.0, drones=16)
    p, _ = trajectory.state_at(1.0)
    telemetry.add(_sample(2, 0.5, [np.nan, np.nan, np.nan]))
    telemetry.add(_sample(2, 1.0, p[2] + [0.0, 0.0, 0.25]))
    telemetry.add(_sample(3, 1.0, p[3]))
    assert deviation_from_plan(trajectory, telemetry) == (pytest.approx(0.25), 2, 1.0)
    distance, a, b, t_s = min_flown_separation(telemetry)
    assert (a, b, t_s) == (2, 3, 1.0) and math.isfinite(distance)


def test_deviation_without_telemetry_is_nan():
    trajectory = straight_trajectory(paper_show())
    worst, drone, t_s = deviation_from_plan(trajectory, FlownTelemetry(0.0, 16))
    assert math.isnan(worst) and drone == -1 and math.isnan(t_s)


@pytest.mark.parametrize("seed", range(5))
def test_min_separation_equals_brute_force(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 60))
    if seed % 2:  # grid rows and columns share coordinates: the sweep axis must cope
        side = math.ceil(math.sqrt(n))
        grid = np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2)[:n] * 3.0
        points = np.concatenate([grid, np.full((n, 1), 10.0)], axis=1)[None].repeat(8, axis=0)
        points += rng.normal(scale=1e-3, size=points.shape) * (np.arange(8) > 3)[:, None, None]
    else:
        points = rng.uniform(-30, 30, size=(8, n, 3))
    distances, pairs = min_separation(points)
    for t in range(len(points)):
        expected, pair = _brute(points[t])
        assert distances[t] == pytest.approx(expected, abs=1e-12)
        assert np.linalg.norm(points[t, pairs[t, 0]] - points[t, pairs[t, 1]]) == pytest.approx(
            expected
        )
        if seed % 2 == 0:
            assert tuple(pairs[t]) == pair


def test_min_separation_with_one_drone_is_infinite():
    distances, pairs = min_separation(np.zeros((3, 1, 3)))
    assert np.all(np.isinf(distances)) and np.all(pairs == -1)


def test_flown_separation_interpolates_asynchronous_reports():
    telemetry = FlownTelemetry(start_epoch_s=0.0, drones=3)
    # Drones 0 and 1 pass each other 1 m apart at t = 5.025 (closing at 4 m/s); drone 1 reports
    # 0.05 s after drone 0, so the closest approach lies between every drone's reports.
    for t in np.arange(0.0, 10.01, 0.1):
        telemetry.add(_sample(0, float(t), [2.0 * (t - 5.025), 0.0, 10.0]))
        t1 = float(t + 0.05)
        telemetry.add(_sample(1, t1, [-2.0 * (t1 - 5.025), 1.0, 10.0]))
        telemetry.add(_sample(2, float(t), [100.0, 100.0, 10.0]))
    distance, a, b, t_s = min_flown_separation(telemetry)
    assert (a, b) == (0, 1)
    assert distance == pytest.approx(1.0, abs=1e-9)  # exact between the reports
    assert t_s == pytest.approx(5.025, abs=1e-9)


def _piecewise_linear_brute_force(telemetry: FlownTelemetry, samples: int = 200_001) -> float:
    """The minimum over a dense grid of the straight lines between each drone's own reports."""
    tracks = [telemetry.track(d) for d in range(telemetry.drones)]
    lo = max(t[0] for t, _ in tracks)
    hi = min(t[-1] for t, _ in tracks)
    grid = np.linspace(lo, hi, samples)
    at = np.stack([[np.interp(grid, t, p[:, k]) for k in range(3)] for t, p in tracks])  # (n,3,G)
    best = math.inf
    for i in range(len(tracks)):
        for j in range(i + 1, len(tracks)):
            best = min(best, float(np.linalg.norm(at[i] - at[j], axis=0).min()))
    return best


@pytest.mark.parametrize("seed", range(4))
def test_flown_separation_is_exact_for_irregular_reports(seed):
    """Random walks reported at each drone's own irregular times: the exact minimum is never
    above a dense brute force of the same piecewise-linear tracks, and within its grid error."""
    rng = np.random.default_rng(seed)
    n = 6
    telemetry = FlownTelemetry(start_epoch_s=0.0, drones=n)
    for drone in range(n):
        times = np.sort(rng.uniform(0.0, 10.0, 60))
        times[0], times[-1] = 0.0, 10.0
        start = rng.uniform(-6, 6, 3)
        walk = start + np.cumsum(rng.normal(scale=0.6, size=(60, 3)), axis=0)
        for t, p in zip(times, walk, strict=True):
            telemetry.add(_sample(drone, float(t), p))
    distance, a, b, t_s = min_flown_separation(telemetry)
    brute = _piecewise_linear_brute_force(telemetry)
    assert distance <= brute + 1e-12
    assert distance == pytest.approx(brute, abs=2e-3)
    ta, pa = telemetry.track(a)
    tb, pb = telemetry.track(b)
    at_a = np.array([np.interp(t_s, ta, pa[:, k]) for k in range(3)])
    at_b = np.array([np.interp(t_s, tb, pb[:, k]) for k in range(3)])
    assert float(np.linalg.norm(at_a - at_b)) == pytest.approx(distance, abs=1e-9)


def test_a_minimum_between_reports_is_not_missed():
    """Two drones cross 3.0009 m apart between their reports, which land at 3.5 m and more:
    the figure is the crossing, not the closest report."""
    telemetry = FlownTelemetry(start_epoch_s=0.0, drones=2)
    for t in np.arange(0.0, 4.01, 0.2):
        telemetry.add(_sample(0, float(t), [5.0 * (t - 2.1), 0.0, 10.0]))
        telemetry.add(_sample(1, float(t), [-5.0 * (t - 2.1), 3.0009, 10.0]))
    distance, a, b, t_s = min_flown_separation(telemetry)
    assert (a, b) == (0, 1)
    assert distance == pytest.approx(3.0009, abs=1e-9)
    assert t_s == pytest.approx(2.1, abs=1e-9)


def test_a_drone_counts_only_while_it_reports():
    telemetry = FlownTelemetry(start_epoch_s=0.0, drones=3)
    for t in np.arange(0.0, 5.01, 0.5):
        telemetry.add(_sample(0, float(t), [0.0, 0.0, 10.0]))
        telemetry.add(_sample(1, float(t), [10.0, 0.0, 10.0]))
    telemetry.add(_sample(2, 6.0, [0.5, 0.0, 10.0]))  # after the others stopped reporting
    telemetry.add(_sample(2, 7.0, [0.5, 0.0, 10.0]))
    assert min_flown_separation(telemetry)[:3] == (pytest.approx(10.0), 0, 1)


def test_flown_separation_needs_two_reporting_drones():
    telemetry = FlownTelemetry(start_epoch_s=0.0, drones=2)
    telemetry.add(_sample(0, 0.0, [0.0, 0.0, 0.0]))
    distance, a, b, _ = min_flown_separation(telemetry)
    assert math.isinf(distance) and (a, b) == (-1, -1)
