"""The point-mass leg model of a mission flown in AUTO: straight legs at a cruise speed, speed
changed at a constant acceleration. The mission builder solves leg speeds with it, the fake
vehicles fly it, and the verifier checks the path it gives.
"""

from __future__ import annotations

import math

import numpy as np

MIN_LEG_SPEED_MPS = 0.1


def leg_motion(
    length_m: float, v_in_mps: float, cruise_mps: float, stop_at_end: bool, accel_mps2: float
) -> tuple[float, float]:
    """Time to fly a straight leg and the speed at its end, for a point mass that changes speed
    at `accel_mps2` toward `cruise_mps` and, when `stop_at_end`, arrives at rest.

    The speed carried into the leg is `v_in_mps` (the previous leg's end speed).
    """
    a, v0, v, length = accel_mps2, max(v_in_mps, 0.0), max(cruise_mps, 1e-6), max(length_m, 0.0)
    if length <= 0.0:
        return 0.0, (0.0 if stop_at_end else v0)
    if not stop_at_end:
        change_m = abs(v * v - v0 * v0) / (2 * a)
        if change_m >= length:  # never reaches the cruise speed within the leg
            v_end = math.sqrt(max(v0 * v0 + (2 * a * length if v > v0 else -2 * a * length), 0.0))
            return abs(v_end - v0) / a, v_end
        return abs(v - v0) / a + (length - change_m) / v, v
    braking_m = v0 * v0 / (2 * a)
    if braking_m >= length:  # cannot stop in time: brake the whole leg (and overshoot)
        v_end = math.sqrt(max(v0 * v0 - 2 * a * length, 0.0))
        return (v0 - v_end) / a, v_end
    peak = math.sqrt(a * length + v0 * v0 / 2)
    if peak <= v:  # triangular profile
        return (peak - v0) / a + peak / a, 0.0
    change_m = abs(v * v - v0 * v0) / (2 * a)
    stop_m = v * v / (2 * a)
    return abs(v - v0) / a + (length - change_m - stop_m) / v + v / a, 0.0


def solve_leg_speed(
    length_m: float,
    duration_s: float,
    v_in_mps: float,
    stop_at_end: bool,
    accel_mps2: float,
    max_speed_mps: float,
) -> float:
    """Cruise speed that makes `leg_motion` take `duration_s` (clamped to the speed limits)."""
    low, high = MIN_LEG_SPEED_MPS, max(max_speed_mps, MIN_LEG_SPEED_MPS)
    if duration_s <= 0:
        return high
    if leg_motion(length_m, v_in_mps, high, stop_at_end, accel_mps2)[0] >= duration_s:
        return high
    if leg_motion(length_m, v_in_mps, low, stop_at_end, accel_mps2)[0] <= duration_s:
        return low
    for _ in range(60):  # the leg time falls monotonically with the cruise speed
        mid = 0.5 * (low + high)
        if leg_motion(length_m, v_in_mps, mid, stop_at_end, accel_mps2)[0] > duration_s:
            low = mid
        else:
            high = mid
    return 0.5 * (low + high)


def direction_speed_limit(
    direction: np.ndarray, max_xy_mps: float, max_up_mps: float, max_down_mps: float
) -> float:
    """Largest speed along a unit direction (show frame, z up) within the fleet's limits."""
    horizontal = float(np.hypot(direction[0], direction[1]))
    vertical = float(direction[2])
    limits = [
        max_xy_mps / horizontal if horizontal > 1e-9 else math.inf,
        (max_up_mps if vertical > 0 else max_down_mps) / abs(vertical)
        if abs(vertical) > 1e-9
        else math.inf,
    ]
    return min(limits)
