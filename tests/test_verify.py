"""The independent verifier: exact continuous-time checks against planted faults."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from showc.script_file import load_show
from showc.show.model import CylinderZone, Show, zone_clearance
from showc.trajectory import Segment, ShowTrajectory, integrate_zoh
from showc.verify import TERMINAL_TOL_M, _zone_clearance_exact, squared_distance_min, verify

LIMITS = {
    "max_speed_xy_mps": 8.0,
    "max_speed_up_mps": 3.0,
    "max_speed_down_mps": 2.0,
    "max_accel_mps2": 6.0,
    "min_altitude_m": 2.0,
    "max_altitude_m": 60.0,
}


def make_show(
    tmp_path: Path,
    start_m: np.ndarray,
    end_m: np.ndarray,
    *,
    step_s: float,
    duration_s: float,
    safety_m: float = 3.0,
    limits: dict[str, float] | None = None,
    obstacles: dict[str, Any] | None = None,
    end_slots_m: np.ndarray | None = None,
    parking_m: np.ndarray | None = None,
) -> Show:
    """A show that starts at rest in formation 'a' (slots start_m) and flies to formation 'b'."""
    end_slots = end_m if end_slots_m is None else end_slots_m
    b: dict[str, Any] = {"name": "b", "shape": {"points_m": np.asarray(end_slots).tolist()}}
    if parking_m is not None:
        b["parking_m"] = np.asarray(parking_m).tolist()
    script = {
        "showc": 1,
        "show": {
            "name": "verify test",
            "origin": {"latitude_deg": 47.0, "longitude_deg": 8.0, "altitude_amsl_m": 400.0},
        },
        "fleet": {
            "drones": len(start_m),
            "homes": {"points_m": np.asarray(start_m)[:, :2].tolist()},
            "limits": {**LIMITS, **(limits or {})},
            "safety_distance_m": safety_m,
        },
        "obstacles": obstacles or {},
        "formations": [{"name": "a", "shape": {"points_m": np.asarray(start_m).tolist()}}, b],
        "timeline": {
            "step_s": step_s,
            "keyframes": [{"formation": "a"}, {"formation": "b", "transition_s": duration_s}],
        },
    }
    path = tmp_path / "show.yaml"
    path.write_text(yaml.safe_dump(script), encoding="utf-8")
    return load_show(path)


def trajectory(
    p0_m: np.ndarray,
    v0_mps: np.ndarray,
    accel_mps2: np.ndarray,
    dt_s: float,
    segments: tuple[Segment, ...] | None = None,
) -> ShowTrajectory:
    """ZOH trajectory from initial states (n, 3) and accelerations (n, N, 3)."""
    n, steps, _ = accel_mps2.shape
    positions, velocities = integrate_zoh(p0_m, v0_mps, accel_mps2, dt_s)
    times = np.arange(steps + 1) * dt_s
    if segments is None:
        segments = (Segment("transition", 0, steps, "a", "b"),)
    return ShowTrajectory(
        times, positions, velocities, accel_mps2, np.ones((n, steps + 1, 3)), segments
    )


def flown_show(tmp_path: Path, traj: ShowTrajectory, **show_options: Any) -> Show:
    """The show whose formations 'a' and 'b' are where the trajectory starts and ends."""
    return make_show(
        tmp_path,
        traj.positions_m[:, 0],
        traj.positions_m[:, -1],
        step_s=float(traj.times_s[1] - traj.times_s[0]),
        duration_s=traj.duration_s,
        **show_options,
    )


def rest_to_rest(start_m: np.ndarray, end_m: np.ndarray, steps: int, dt_s: float) -> np.ndarray:
    """Accelerations (n, steps, 3) of a straight, synchronized bang-bang move (steps even)."""
    duration = steps * dt_s
    peak = 4.0 * (end_m - start_m) / duration**2
    signs = np.where(np.arange(steps) < steps // 2, 1.0, -1.0)
    return peak[:, None, :] * signs[None, :, None]


def straight_show(
    tmp_path: Path,
    start_m: np.ndarray,
    end_m: np.ndarray,
    steps: int,
    dt_s: float,
    **show_options: Any,
) -> tuple[Show, ShowTrajectory]:
    show = make_show(tmp_path, start_m, end_m, step_s=dt_s, duration_s=steps * dt_s, **show_options)
    accel = rest_to_rest(start_m, end_m, steps, dt_s)
    return show, trajectory(start_m, np.zeros_like(start_m), accel, dt_s)


def kinds(result) -> list[str]:
    return [v.kind for v in result.violations]


# --- the quartic minimum ------------------------------------------------------------------------

coefficients = arrays(np.float64, (3,), elements=st.floats(-5.0, 5.0))


def _dense_minimum(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> tuple[float, float]:
    s = np.linspace(0.0, 1.0, 20001)[:, None]
    values = np.sum((a + b * s + c * s * s) ** 2, axis=1)
    return float(values.min()), float(np.abs(np.diff(values)).max())


@settings(max_examples=300, deadline=None)
@given(a=coefficients, b=coefficients, c=coefficients)
def test_quartic_minimum_matches_dense_sampling(
    a: np.ndarray, b: np.ndarray, c: np.ndarray
) -> None:
    value, s = squared_distance_min(a[None], b[None], c[None])
    dense, cell_variation = _dense_minimum(a, b, c)
    r = a + b * s[0] + c * s[0] ** 2
    assert 0.0 <= s[0] <= 1.0
    assert value[0] == pytest.approx(float(r @ r), abs=1e-12)
    assert value[0] <= dense + 1e-12  # exact is never above any sample
    assert value[0] >= dense - cell_variation - 1e-12  # and no lower than the sampling allows


@pytest.mark.parametrize(
    ("a", "b", "c", "expected"),
    [
        ([1.0, 2.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], 5.0),  # not moving
        (
            [-1.0, 1.0, 0.0],
            [2.0, 0.0, 0.0],
            [0.0, 0.0, 0.0],
            1.0,
        ),  # straight pass, closest at s = 0.5
        ([0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [0.0, 0.0, 0.0], 0.0),  # touching at the start
        (
            [1.0, 0.0, 0.0],
            [-4.0, 0.0, 0.0],
            [4.0, 0.0, 0.0],
            0.0,
        ),  # (1 - 2s)^2: a double root at 0.5
        ([0.0, 3.0, 0.0], [0.0, 0.0, 0.0], [1.0, 0.0, 0.0], 9.0),  # sideways acceleration only
    ],
)
def test_quartic_minimum_degenerate_cases(a, b, c, expected) -> None:
    value, _ = squared_distance_min(np.array([a]), np.array([b]), np.array([c]))
    assert value[0] == pytest.approx(expected, abs=1e-12)


# --- separation -------------------------------------------------------------------------------


def crossing(tmp_path: Path, lateral_m: float) -> tuple[Show, ShowTrajectory]:
    """Two drones pass head-on at 4 m/s each, closest half-way between the samples at 2.0 and 2.5 s."""
    dt, steps, speed = 0.5, 10, 4.0
    start = np.array([[-9.0, -lateral_m / 2, 10.0], [9.0, lateral_m / 2, 10.0]])
    v0 = np.array([[speed, 0.0, 0.0], [-speed, 0.0, 0.0]])
    traj = trajectory(start, v0, np.zeros((2, steps, 3)), dt)
    show = flown_show(tmp_path, traj)
    return show, traj


def test_between_sample_near_miss_is_found(tmp_path: Path) -> None:
    show, traj = crossing(tmp_path, lateral_m=2.5)
    at_samples = np.linalg.norm(traj.positions_m[0] - traj.positions_m[1], axis=1)
    assert at_samples.min() >= 3.0  # sampling alone sees a safe show

    result = verify(show, traj)

    assert not result.passed
    assert result.min_separation_m == pytest.approx(2.5, abs=1e-9)
    assert result.min_separation_drones == (0, 1)
    assert result.min_separation_t_s == pytest.approx(2.25, abs=1e-9)
    assert kinds(result) == ["separation"]
    violation = result.violations[0]
    assert violation.drones == (0, 1)
    assert "drone_001 and drone_002" in violation.message
    assert "2.500 m" in violation.message and "t = 2.25 s" in violation.message
    assert "lengthen the transition" in violation.message
    assert "separation 1" in result.failure_message()


def test_wide_crossing_passes(tmp_path: Path) -> None:
    show, traj = crossing(tmp_path, lateral_m=3.2)
    result = verify(show, traj)
    assert result.passed, result.failure_message()
    assert result.min_separation_m == pytest.approx(3.2, abs=1e-9)


# --- limits -----------------------------------------------------------------------------------


def _one_drone_case(kind: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float]:
    """Drone 1's start (3,), velocity (3,), accelerations (20, 3), and the expected time and value."""
    steps = 20
    accel = np.zeros((steps, 3))
    if kind == "speed_xy":  # speeds up to 10 m/s at the end
        return (
            np.array([0.0, 0.0, 10.0]),
            np.array([6.0, 0.0, 0.0]),
            accel + np.array([2.0, 0, 0]),
            2.0,
            10.0,
        )
    if kind == "speed_up":
        return (
            np.array([0.0, 0.0, 10.0]),
            np.array([0.0, 0.0, 2.0]),
            accel + np.array([0, 0, 0.75]),
            2.0,
            3.5,
        )
    if kind == "speed_down":
        return (
            np.array([0.0, 0.0, 20.0]),
            np.array([0.0, 0.0, -1.5]),
            accel + np.array([0, 0, -0.5]),
            2.0,
            2.5,
        )
    if kind == "accel":
        accel[7] = [6.5, 0.0, 0.0]
        return np.array([0.0, 0.0, 10.0]), np.zeros(3), accel, 0.7, 6.5
    if kind == "altitude_min":  # a dip whose bottom (t = 0.95 s) lies between samples
        return (
            np.array([0.0, 0.0, 2.5]),
            np.array([0.0, 0.0, -1.9]),
            accel + np.array([0, 0, 2.0]),
            0.95,
            1.5975,
        )
    if kind == "altitude_max":  # the top at t = 0.95 s, then a slow descent
        accel[:12] = [0.0, 0.0, -2.0]
        return np.array([0.0, 0.0, 59.5]), np.array([0.0, 0.0, 1.9]), accel, 0.95, 60.4025
    raise AssertionError(kind)


@pytest.mark.parametrize(
    "kind", ["speed_xy", "speed_up", "speed_down", "accel", "altitude_min", "altitude_max"]
)
def test_limit_violation_names_drone_time_and_value(tmp_path: Path, kind: str) -> None:
    dt = 0.1
    p1, v1, a1, t_expected, value_expected = _one_drone_case(kind)
    start = np.array([[-30.0, 0.0, 10.0], p1])
    accel = np.stack([np.zeros_like(a1), a1])
    traj = trajectory(start, np.stack([np.zeros(3), v1]), accel, dt)
    show = flown_show(tmp_path, traj)

    result = verify(show, traj)

    assert kinds(result) == [kind]
    violation = result.violations[0]
    assert violation.drones == (1,)
    assert violation.t_s == pytest.approx(t_expected, abs=1e-9)
    assert violation.value == pytest.approx(value_expected, abs=1e-9)
    assert "drone_002" in violation.message
    assert f"t = {t_expected:.2f} s" in violation.message


def test_exact_altitude_extreme_lies_between_samples(tmp_path: Path) -> None:
    dt = 0.1
    p1, v1, a1, _, bottom = _one_drone_case("altitude_min")
    start = np.array([[-30.0, 0.0, 10.0], p1])
    traj = trajectory(start, np.stack([np.zeros(3), v1]), np.stack([np.zeros_like(a1), a1]), dt)
    show = flown_show(tmp_path, traj)
    assert traj.positions_m[1, :, 2].min() > bottom + 1e-3
    assert verify(show, traj).min_altitude_m == pytest.approx(bottom, abs=1e-12)


# --- terminal error ---------------------------------------------------------------------------

GRID_2X2 = np.array([[0.0, 0.0, 10.0], [4.0, 0.0, 10.0], [0.0, 4.0, 10.0], [4.0, 4.0, 10.0]])


def test_terminal_error_is_found_per_drone(tmp_path: Path) -> None:
    end = GRID_2X2 + np.array([0.0, 0.0, 5.0])
    short = end.copy()
    short[2, 2] -= 0.05  # drone_003 stops 5 cm below its slot
    show = make_show(tmp_path, GRID_2X2, short, step_s=0.1, duration_s=4.0, end_slots_m=end)
    traj = trajectory(GRID_2X2, np.zeros_like(end), rest_to_rest(GRID_2X2, short, 40, 0.1), 0.1)

    result = verify(show, traj)

    assert kinds(result) == ["terminal"]
    assert result.violations[0].drones == (2,)
    assert result.violations[0].t_s == pytest.approx(4.0)
    assert result.terminal_error_max_m == pytest.approx(0.05, abs=1e-9)
    assert result.keyframes[-1]["segment"] == "transition: a -> b"
    assert result.keyframes[-1]["terminal_error_max_m"] == pytest.approx(0.05, abs=1e-9)


def test_terminal_matching_is_independent_of_drone_order(tmp_path: Path) -> None:
    end = GRID_2X2 + np.array([0.0, 0.0, 5.0])
    shuffled_slots = end[[3, 0, 2, 1]]
    show, traj = straight_show(tmp_path, GRID_2X2, end, 40, 0.1, end_slots_m=shuffled_slots)
    result = verify(show, traj)
    assert result.passed, result.failure_message()
    assert result.terminal_error_max_m < 1e-9


def test_two_slots_sharing_a_nearest_drone_is_a_violation(tmp_path: Path) -> None:
    start = np.array([[0.0, 0.0, 10.0], [20.0, 0.0, 10.0]])
    slots = np.array([[0.0, 0.0, 10.0], [10.0, 0.0, 10.0]])
    end = np.array([[3.0, 0.0, 10.0], [20.0, 0.0, 10.0]])
    show, traj = straight_show(tmp_path, start, end, 20, 0.1, end_slots_m=slots)
    result = verify(show, traj)
    shared = [v for v in result.violations if "both have drone_001" in v.message]
    assert len(shared) == 1
    assert result.terminal_error_max_m > TERMINAL_TOL_M


@pytest.mark.parametrize(("parking_offset_m", "passes"), [(0.0, True), (0.2, False)])
def test_drones_without_a_slot_must_park(
    tmp_path: Path, parking_offset_m: float, passes: bool
) -> None:
    start = GRID_2X2[:3]
    slots = GRID_2X2[:2] + np.array([0.0, 0.0, 5.0])
    parking = np.array([[20.0, 0.0, 10.0], [24.0, 0.0, 10.0]])
    end = np.vstack([slots, parking[1] + np.array([parking_offset_m, 0.0, 0.0])])
    show, traj = straight_show(tmp_path, start, end, 80, 0.1, end_slots_m=slots, parking_m=parking)
    result = verify(show, traj)
    assert result.passed is passes
    assert result.terminal_error_max_m == pytest.approx(parking_offset_m, abs=1e-9)
    if not passes:
        assert [v.drones for v in result.violations] == [(2,)]
        assert "parking position" in result.violations[0].message


# --- a clean show -----------------------------------------------------------------------------


def test_clean_straight_line_transition_passes(tmp_path: Path) -> None:
    end = GRID_2X2 * [1.5, 1.5, 1.0] + np.array([1.0, 2.0, 5.0])
    show, traj = straight_show(tmp_path, GRID_2X2, end, 40, 0.1)

    result = verify(show, traj)

    assert result.passed, result.failure_message()
    assert result.violations == [] and result.violation_count == 0
    assert result.min_separation_m == pytest.approx(4.0, abs=1e-9)
    assert result.terminal_error_max_m < 1e-9
    assert result.max_speed_xy_mps > 0 and result.max_accel_mps2 > 0
    report = result.to_report()
    json.dumps(report, allow_nan=False)
    assert report["min_separation_at"]["drones"][0].startswith("drone_")
    assert report["min_obstacle_clearance_m"] is None
    for key in (
        "min_separation_m",
        "min_separation_at",
        "min_obstacle_clearance_m",
        "max_speed_xy_mps",
        "max_speed_up_mps",
        "max_speed_down_mps",
        "max_accel_mps2",
        "terminal_error_max_m",
        "terminal_error_mean_m",
    ):
        assert key in report


def test_a_sample_off_its_integration_is_a_dynamics_violation(tmp_path: Path) -> None:
    end = GRID_2X2 + np.array([0.0, 0.0, 5.0])
    show, traj = straight_show(tmp_path, GRID_2X2, end, 40, 0.1)
    positions = traj.positions_m.copy()
    positions[1, 17, 0] += 1e-3
    result = verify(show, dataclasses.replace(traj, positions_m=positions))
    assert "dynamics" in kinds(result)
    dynamics = [v for v in result.violations if v.kind == "dynamics"]
    assert [v.drones for v in dynamics] == [(1,)]
    assert dynamics[0].t_s == pytest.approx(1.7)


# --- obstacles and the geofence ------------------------------------------------------------------


def past_the_pylon(tmp_path: Path, zone: dict[str, Any]) -> tuple[Show, ShowTrajectory]:
    """One drone at z = 10 m flies along y = 0.8 m past a pylon of radius 1 m at the origin, 2 m per
    step: its samples at x = -1 and x = 1 are outside, the path between them is inside."""
    dt, steps = 0.5, 10
    start = np.array([[-9.0, 0.8, 10.0], [-9.0, 20.0, 10.0]])
    v0 = np.array([[4.0, 0.0, 0.0], [4.0, 0.0, 0.0]])
    traj = trajectory(start, v0, np.zeros((2, steps, 3)), dt)
    obstacles = {
        "no_fly_zones": [{"name": "pylon", "center_m": [0.0, 0.0], "radius_m": 1.0, **zone}]
    }
    show = flown_show(tmp_path, traj, obstacles=obstacles)
    return show, traj


def test_obstacle_clipped_between_samples_is_found(tmp_path: Path) -> None:
    show, traj = past_the_pylon(tmp_path, {})
    at_samples = zone_clearance(show.zones[0], traj.positions_m[0])
    assert at_samples.min() > 0.0  # the samples alone look clear

    result = verify(show, traj)

    assert kinds(result) == ["no_fly_zone"]
    violation = result.violations[0]
    assert violation.drones == (0,)
    assert violation.t_s == pytest.approx(2.25, abs=1e-9)
    assert violation.value == pytest.approx(-0.2, abs=1e-9)
    assert "'pylon'" in violation.message and "drone_001" in violation.message
    assert result.min_obstacle_clearance_m == pytest.approx(-0.2, abs=1e-9)


@pytest.mark.parametrize(
    ("zone", "violated"),
    [
        ({"z_max_m": 8.0}, False),  # the drone flies over it
        ({"z_min_m": 12.0}, False),  # and under this one
        ({"z_min_m": 9.0}, True),
        ({"z_min_m": 5.0, "z_max_m": 10.0}, True),  # touching the top counts as inside
    ],
)
def test_obstacle_height_band(tmp_path: Path, zone: dict[str, float], violated: bool) -> None:
    show, traj = past_the_pylon(tmp_path, zone)
    result = verify(show, traj)
    assert (kinds(result) == ["no_fly_zone"]) is violated
    assert result.passed is not violated


def test_obstacle_band_crossed_between_samples(tmp_path: Path) -> None:
    """A drone climbs past a 7 m tall mast: it reaches the mast's wall just as it clears the top."""
    dt, steps = 0.5, 10
    start = np.array([[-9.0, 0.0, 5.0], [-9.0, 20.0, 5.0]])
    v0 = np.array([[4.0, 0.0, 1.0], [4.0, 0.0, 1.0]])
    traj = trajectory(start, v0, np.zeros((2, steps, 3)), dt)
    zone = {"name": "mast", "center_m": [0.0, 0.0], "radius_m": 1.0, "z_max_m": 7.0}
    show = flown_show(tmp_path, traj, obstacles={"no_fly_zones": [zone]})
    # x(t) = -9 + 4 t, z(t) = 5 + t: z = 7 m at t = 2 s (x = -1, on the wall); inside would need
    # x in (-1, 1), i.e. t in (2, 2.5), where z > 7: the drone just clears the top
    result = verify(show, traj)
    assert result.passed, result.failure_message()
    assert result.min_obstacle_clearance_m == pytest.approx(0.0, abs=1e-9)


def test_geofence_overshoot_between_samples(tmp_path: Path) -> None:
    """A drone brakes toward the fence's east edge; its turning point (t = 0.95 s) lies beyond it."""
    dt = 0.1
    accel = np.zeros((2, 20, 3))
    accel[1, :10, 0] = -2.0
    start = np.array([[0.0, 0.0, 10.0], [9.0, 0.0, 10.0]])
    v0 = np.array([[0.0, 0.0, 0.0], [1.9, 0.0, 0.0]])
    traj = trajectory(start, v0, accel, dt)
    fence = {
        "geofence": {"box_m": {"min_m": [-20.0, -20.0], "max_m": [9.901, 20.0]}, "ceiling_m": 50.0}
    }
    show = flown_show(tmp_path, traj, obstacles=fence)
    assert traj.positions_m[1, :, 0].max() < 9.901

    result = verify(show, traj)

    assert kinds(result) == ["geofence"]
    violation = result.violations[0]
    assert violation.drones == (1,)
    assert violation.t_s == pytest.approx(0.95, abs=1e-9)
    assert violation.value == pytest.approx(9.901 - 9.9025, abs=1e-9)
    assert result.min_fence_clearance_m == pytest.approx(9.901 - 9.9025, abs=1e-9)


def test_geofence_ceiling(tmp_path: Path) -> None:
    dt = 0.1
    accel = np.zeros((2, 20, 3))
    accel[1, :12, 2] = -2.0
    start = np.array([[0.0, 0.0, 10.0], [5.0, 0.0, 29.5]])
    v0 = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 1.9]])
    traj = trajectory(start, v0, accel, dt)
    fence = {"geofence": {"polygon_m": [[-20, -20], [20, -20], [0, 20]], "ceiling_m": 30.0}}
    show = flown_show(tmp_path, traj, obstacles=fence)
    result = verify(show, traj)
    assert kinds(result) == ["geofence"]
    assert result.violations[0].value == pytest.approx(30.0 - 30.4025, abs=1e-9)


# --- a whole show: takeoff, transitions, hold, landing, descent -----------------------------------

HOMES_2X2 = GRID_2X2 * np.array([1.0, 1.0, 0.0])


def whole_show(tmp_path: Path, hold_steps: int = 20) -> tuple[Show, ShowTrajectory]:
    dt = 0.1
    a = GRID_2X2
    b = GRID_2X2 * np.array([1.5, 1.5, 1.5]) + np.array([2.0, 0.0, 0.0])
    script = {
        "showc": 1,
        "show": {
            "name": "whole",
            "origin": {"latitude_deg": 47.0, "longitude_deg": 8.0, "altitude_amsl_m": 400.0},
        },
        "fleet": {
            "drones": 4,
            "homes": {"points_m": HOMES_2X2[:, :2].tolist()},
            "limits": LIMITS,
            "safety_distance_m": 3.0,
        },
        "formations": [
            {"name": "a", "shape": {"points_m": a.tolist()}},
            {"name": "b", "shape": {"points_m": b.tolist()}},
        ],
        "timeline": {
            "step_s": dt,
            "takeoff": {"altitude_m": 5.0, "duration_s": 4.0},
            "keyframes": [
                {"formation": "a", "transition_s": 4.0, "hold_s": hold_steps * dt},
                {"formation": "b", "transition_s": 4.0},
            ],
            "landing": {"transition_s": 10.0, "descent_s": 6.0},
        },
    }
    path = tmp_path / "whole.yaml"
    path.write_text(yaml.safe_dump(script), encoding="utf-8")
    show = load_show(path)
    lifted = HOMES_2X2 + np.array([0.0, 0.0, 5.0])
    legs = [
        ("takeoff", HOMES_2X2, lifted, 40, "homes", "takeoff"),
        ("transition", lifted, a, 40, "takeoff", "a"),
        ("hold", a, a, hold_steps, "a", "a"),
        ("transition", a, b, 40, "a", "b"),
        ("landing", b, lifted, 100, "b", "homes"),
        ("descent", lifted, HOMES_2X2, 60, "homes", "homes"),
    ]
    pieces, segments, sample = [], [], 0
    for kind, start, end, steps, source, target in legs:
        pieces.append(rest_to_rest(start, end, steps, dt))
        segments.append(Segment(kind, sample, sample + steps, source, target))
        sample += steps
    accel = np.concatenate(pieces, axis=1)
    return show, trajectory(HOMES_2X2, np.zeros((4, 3)), accel, dt, tuple(segments))


def test_whole_show_passes_with_every_keyframe_checked(tmp_path: Path) -> None:
    show, traj = whole_show(tmp_path)
    result = verify(show, traj)
    assert result.passed, result.failure_message()
    assert [frame["segment"] for frame in result.keyframes] == [
        "takeoff: homes -> takeoff",
        "transition: takeoff -> a",
        "hold a",
        "transition: a -> b",
        "landing: b -> homes",
        "descent: homes -> homes",
    ]
    assert result.terminal_error_max_m < 1e-9
    assert result.min_altitude_m == pytest.approx(5.0)  # takeoff and descent are not "in flight"
    assert result.max_altitude_m == pytest.approx(15.0)


def test_holds_are_checked_once(tmp_path: Path) -> None:
    short = verify(*whole_show(tmp_path, hold_steps=10))
    long = verify(*whole_show(tmp_path, hold_steps=300))
    assert long.passed and short.passed
    assert long.pairs_checked == short.pairs_checked


def test_landing_misses_home_and_descent_goes_underground(tmp_path: Path) -> None:
    show, traj = whole_show(tmp_path)
    descent = traj.segments[-1]
    accel = traj.accelerations_mps2.copy()
    accel[3, descent.start + 5, 2] -= 1.0  # drone_004 dips 1 m/s² harder once in its descent
    positions, velocities = integrate_zoh(
        traj.positions_m[:, 0], traj.velocities_mps[:, 0], accel, 0.1
    )
    bad = dataclasses.replace(
        traj, positions_m=positions, velocities_mps=velocities, accelerations_mps2=accel
    )
    result = verify(show, bad)
    assert set(kinds(result)) == {"ground", "terminal"}
    assert {v.drones for v in result.violations} == {(3,)}
    terminal = next(v for v in result.violations if v.kind == "terminal")
    assert terminal.t_s == pytest.approx(traj.times_s[-1])
    assert "its home" in terminal.message


# --- against brute force, and at scale ------------------------------------------------------------


def _dense_pair_minima(traj: ShowTrajectory, per_interval: int = 200) -> np.ndarray:
    """Minimum distance (n, n) of every pair over the show, sampled densely between the samples."""
    tau = np.linspace(0.0, 1.0, per_interval + 1)[None, None, :, None]
    h = np.diff(traj.times_s)[None, :, None, None]
    p = traj.positions_m[:, :-1, None]
    v = traj.velocities_mps[:, :-1, None]
    a = traj.accelerations_mps2[:, :, None]
    dense = (p + v * tau * h + 0.5 * a * (tau * h) ** 2).reshape(traj.n_drones, -1, 3)
    gaps = np.linalg.norm(dense[:, None] - dense[None, :], axis=-1).min(axis=-1)
    return gaps + np.diag(np.full(traj.n_drones, np.inf))


@pytest.mark.parametrize("seed", range(6))
def test_random_show_agrees_with_brute_force(tmp_path: Path, seed: int) -> None:
    """Erratic random flights: every pair the dense sampling sees too close is reported, and the
    exact minimum is never above what the sampling saw, nor much below it."""
    rng = np.random.default_rng(seed)
    n, steps, dt = 10, 12, 0.25
    grid = np.stack(np.meshgrid(np.arange(5), np.arange(2), indexing="ij"), axis=-1).reshape(-1, 2)
    start = np.hstack([grid * 5.0 + rng.uniform(-1, 1, (n, 2)), np.full((n, 1), 100.0)])
    accel = rng.normal(0.0, 6.0, (n, steps, 3))
    v0 = rng.normal(0.0, 3.0, (n, 3))
    traj = trajectory(start, v0, accel, dt)
    limits = {
        "max_speed_xy_mps": 1e3,
        "max_speed_up_mps": 1e3,
        "max_speed_down_mps": 1e3,
        "max_accel_mps2": 1e3,
        "min_altitude_m": 0.0,
        "max_altitude_m": 1e3,
    }
    loaded = make_show(
        tmp_path,
        start,
        traj.positions_m[:, -1],
        step_s=dt,
        duration_s=steps * dt,
        safety_m=1e-3,
        limits=limits,
    )
    show = dataclasses.replace(loaded, safety_distance_m=3.0)

    result = verify(show, traj)

    dense = _dense_pair_minima(traj)
    assert result.min_separation_m <= dense.min() + 1e-9
    assert result.min_separation_m >= dense.min() - 1e-3
    i, j = result.min_separation_drones
    assert dense[i, j] == pytest.approx(dense.min(), abs=1e-3)
    reported = {v.drones for v in result.violations if v.kind == "separation"}
    too_close = {
        (int(a), int(b)) for a, b in zip(*np.nonzero(dense < 3.0 - 1e-3), strict=True) if a < b
    }
    assert too_close <= reported
    assert all(dense[pair] < 3.0 + 1e-3 for pair in reported)


def grid_show(
    tmp_path: Path, columns: int, rows: int, *, swap: tuple[int, int] | None = None
) -> tuple[Show, ShowTrajectory]:
    """A 3 m grid at 10 m expands to 4.5 m spacing at 20 m in 10 s, straight and synchronized."""
    xy = np.stack(np.meshgrid(np.arange(columns), np.arange(rows), indexing="ij"), axis=-1)
    xy = xy.reshape(-1, 2) * 3.0
    start = np.hstack([xy, np.full((len(xy), 1), 10.0)])
    centre = start.mean(axis=0)
    end = centre + (start - centre) * np.array([1.5, 1.5, 0.0]) + np.array([0.0, 0.0, 10.0])
    targets = end.copy()
    if swap is not None:
        targets[list(swap)] = targets[list(swap[::-1])]
    show = make_show(tmp_path, start, end, step_s=0.1, duration_s=10.0)
    accel = rest_to_rest(start, targets, 100, 0.1)
    return show, trajectory(start, np.zeros_like(start), accel, 0.1)


def test_thousand_drone_show_verifies(tmp_path: Path) -> None:
    show, traj = grid_show(tmp_path, 40, 25)
    result = verify(show, traj)
    assert result.passed, result.failure_message()
    assert result.min_separation_m == pytest.approx(3.0, abs=1e-9)
    assert result.min_separation_t_s == pytest.approx(0.0, abs=1e-9)
    assert 0 < result.pairs_checked < 100 * 4 * 1000  # a few neighbours per drone, never all pairs


def test_thousand_drone_show_with_two_drones_swapped(tmp_path: Path) -> None:
    # drones 500 and 501 are neighbours in a column: swapping their targets makes them meet
    show, traj = grid_show(tmp_path, 40, 25, swap=(500, 501))
    result = verify(show, traj)
    separation = [v for v in result.violations if v.kind == "separation"]
    assert [v.drones for v in separation] == [(500, 501)]
    assert separation[0].value < 1.0
    assert result.min_separation_drones == (500, 501)


# --- edges of the API ---------------------------------------------------------------------------


def test_obstacle_clearance_is_exact_between_samples_when_clear(tmp_path: Path) -> None:
    show, traj = past_the_pylon(tmp_path, {})
    narrow = dataclasses.replace(show.zones[0], radius_m=0.5)
    result = verify(dataclasses.replace(show, zones=(narrow,)), traj)
    assert result.passed, result.failure_message()
    assert result.min_obstacle_clearance_m == pytest.approx(0.3, abs=1e-12)


def test_start_is_checked_against_the_first_formation(tmp_path: Path) -> None:
    end = GRID_2X2 + np.array([0.0, 0.0, 5.0])
    show, traj = straight_show(tmp_path, GRID_2X2, end, 40, 0.1)
    moved = dataclasses.replace(
        show.formations["a"], slots_m=show.formations["a"].slots_m + np.array([0.1, 0.0, 0.0])
    )
    result = verify(dataclasses.replace(show, formations={**show.formations, "a": moved}), traj)
    assert kinds(result) == ["terminal"] * 4
    assert all(v.t_s == 0.0 for v in result.violations)
    assert result.keyframes[0]["segment"] == "start a"
    assert result.keyframes[0]["terminal_error_max_m"] == pytest.approx(0.1)


def test_non_finite_states_fail_without_crashing(tmp_path: Path) -> None:
    end = GRID_2X2 + np.array([0.0, 0.0, 5.0])
    show, traj = straight_show(tmp_path, GRID_2X2, end, 40, 0.1)
    positions = traj.positions_m.copy()
    positions[2, 10, 1] = np.nan
    result = verify(show, dataclasses.replace(traj, positions_m=positions))
    assert not result.passed
    assert [(v.kind, v.drones) for v in result.violations] == [("dynamics", (2,))]
    json.dumps(result.to_report(), allow_nan=False)


def test_a_single_sample_show(tmp_path: Path) -> None:
    show = make_show(tmp_path, GRID_2X2, GRID_2X2, step_s=0.1, duration_s=1.0)
    n = len(GRID_2X2)
    traj = ShowTrajectory(
        np.zeros(1),
        GRID_2X2[:, None, :].copy(),
        np.zeros((n, 1, 3)),
        np.zeros((n, 0, 3)),
        np.ones((n, 1, 3)),
        (),
    )
    result = verify(show, traj)
    assert result.passed, result.failure_message()
    assert result.min_separation_m == pytest.approx(4.0)


def test_violations_are_capped_but_all_counted(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr("showc.verify.MAX_VIOLATIONS", 3)
    show, traj = grid_show(tmp_path, 4, 4)
    fast = dataclasses.replace(
        show, limits=show.limits.model_copy(update={"max_speed_xy_mps": 0.5})
    )
    result = verify(fast, traj)
    assert len(result.violations) == 3
    assert result.violation_count == result.violation_counts["speed_xy"] > 3
    message = result.failure_message()
    assert f"{result.violation_count} violation(s)" in message
    assert "more like it" in message and "max_speed_xy_mps" in message


def test_one_fast_drone_through_a_hovering_grid(tmp_path: Path) -> None:
    """A drone at 100 m/s crosses a 10 x 10 grid at 5 m spacing between its first two rows:
    the search around it must widen, not for everyone."""
    dt, steps = 0.1, 10
    xy = np.stack(np.meshgrid(np.arange(10), np.arange(10), indexing="ij"), axis=-1).reshape(-1, 2)
    grid = np.hstack([xy * 5.0, np.full((100, 1), 10.0)])
    start = np.vstack([grid, [[-50.0, 2.4, 10.0]]])
    v0 = np.zeros_like(start)
    v0[-1] = [100.0, 0.0, 0.0]
    traj = trajectory(start, v0, np.zeros((101, steps, 3)), dt)
    fast_limits = {"max_speed_xy_mps": 200.0}
    show = flown_show(tmp_path, traj, limits=fast_limits)

    result = verify(show, traj)

    dense = _dense_pair_minima(traj, per_interval=20)
    expected = {(int(a), int(b)) for a, b in zip(*np.nonzero(dense < 3.0), strict=True) if a < b}
    assert len(expected) == 20  # rows y = 0 (2.4 m) and y = 5 (2.6 m)
    assert {v.drones for v in result.violations} == expected
    assert result.min_separation_m == pytest.approx(2.4, abs=1e-9)
    assert result.pairs_checked < 101 * steps * 4


def test_dip_into_a_zone_from_above_between_samples(tmp_path: Path) -> None:
    """A drone hovering over a 10 m tall zone sags to 9.999 m at t = 0.95 s; samples stay above."""
    dt, steps = 0.1, 10
    start = np.array([[0.0, 0.0, 10.9015], [20.0, 0.0, 10.0]])
    v0 = np.array([[0.0, 0.0, -1.9], [0.0, 0.0, 0.0]])
    accel = np.zeros((2, steps, 3))
    accel[0, :, 2] = 2.0
    traj = trajectory(start, v0, accel, dt)
    zone = {"name": "roof", "center_m": [0.0, 0.0], "radius_m": 2.0, "z_max_m": 10.0}
    show = flown_show(tmp_path, traj, obstacles={"no_fly_zones": [zone]})
    assert traj.positions_m[0, :, 2].min() > 10.0

    result = verify(show, traj)

    assert kinds(result) == ["no_fly_zone"]
    violation = result.violations[0]
    assert violation.value == pytest.approx(-2.0)
    assert 0.9 < violation.t_s < 1.0


@settings(max_examples=200, deadline=None)
@given(
    p=arrays(np.float64, (3,), elements=st.floats(-4.0, 4.0)),
    v=arrays(np.float64, (3,), elements=st.floats(-6.0, 6.0)),
    a=arrays(np.float64, (3,), elements=st.floats(-10.0, 10.0)),
    band=st.tuples(st.floats(-3.0, 3.0), st.floats(0.1, 4.0)),
)
def test_zone_clearance_matches_dense_sampling(p, v, a, band) -> None:
    z_min, height = band
    zone = CylinderZone("z", np.array([0.5, -0.5]), 1.5, z_min, z_min + height)
    h = np.array([[0.5]])
    exact, s = _zone_clearance_exact(zone, p[None], v[None], a[None], h)
    tau = np.linspace(0.0, 0.5, 20001)[:, None]
    dense_points = p + v * tau + 0.5 * a * tau * tau
    dense = zone_clearance(zone, dense_points)
    assert exact[0] <= dense.min() + 1e-9  # exact is never above any sample
    if np.isfinite(exact[0]):  # and it is the clearance where it says it is
        at = p + v * s[0] * 0.5 + 0.5 * a * (s[0] * 0.5) ** 2
        assert np.hypot(*(at[:2] - zone.center_xy_m)) - 1.5 == pytest.approx(exact[0], abs=1e-9)
    finite = np.isfinite(dense)
    if finite.all():  # no band edge inside: the sampling bound holds
        variation = np.abs(np.diff(dense)).max()
        assert exact[0] >= dense.min() - variation - 1e-9


def test_fence_polygon_closed_by_repeating_its_first_vertex(tmp_path: Path) -> None:
    end = GRID_2X2 + np.array([0.0, 0.0, 5.0])
    polygon = [[-10.0, -10.0], [20.0, -10.0], [20.0, 20.0], [-10.0, 20.0], [-10.0, -10.0]]
    show, traj = straight_show(
        tmp_path, GRID_2X2, end, 40, 0.1, obstacles={"geofence": {"polygon_m": polygon}}
    )
    result = verify(show, traj)
    assert result.passed, result.failure_message()
    assert result.min_fence_clearance_m == pytest.approx(10.0)
