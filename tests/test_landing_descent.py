"""NAV_LAND's descent as ArduCopter flies it: in place below the held last waypoint, starting
as the hold ends, the speed demand from the hover shaped by the position controller
(`showc.legs.shaped_start_lag_s`). On SITL the paper show's drones touched down from 10 m at
1 m/s 10.54-10.60 s after the hold with WPNAV_ACCEL_Z 2 m/s^2 and 11.04-11.10 s with 5 m/s^2
(bench/sitl_arrivals.py, the same missions with only that parameter changed)."""

from __future__ import annotations

import pytest

from showc.legs import leg_motion, shaped_start_kinematics, shaped_start_lag_s

LAND_SPEED_MPS = 1.0
PSC_JERK_D_MPS3 = 5.0  # ArduCopter's default vertical jerk


def test_a_larger_vertical_acceleration_limit_lands_later_as_sitl_did() -> None:
    low = shaped_start_lag_s(LAND_SPEED_MPS, 2.0, PSC_JERK_D_MPS3)
    high = shaped_start_lag_s(LAND_SPEED_MPS, 5.0, PSC_JERK_D_MPS3)
    # SITL: 0.50 s between the two settings (medians 10.57 s and 11.07 s)
    assert high - low == pytest.approx(0.50, abs=0.05)
    # 10 m at 1 m/s plus the lag: the flown touchdowns less the start at the hold's end
    assert 10.0 + low == pytest.approx(10.57, abs=0.06)
    assert 10.0 + high == pytest.approx(11.07, abs=0.06)
    # from the accelerations where the demand is approached linearly (accel^2 / jerk above
    # the speed error) the larger the limit, the later
    lags = [shaped_start_lag_s(LAND_SPEED_MPS, a, PSC_JERK_D_MPS3) for a in (2.5, 3, 4, 5)]
    assert lags == sorted(lags) and lags[0] < lags[-1] - 0.3


def test_the_shaped_lag_is_the_controllers_not_the_loop_rates() -> None:
    at_400_hz = shaped_start_lag_s(LAND_SPEED_MPS, 5.0, PSC_JERK_D_MPS3)
    at_4000_hz = shaped_start_lag_s(LAND_SPEED_MPS, 5.0, PSC_JERK_D_MPS3, dt_s=1.0 / 4000.0)
    assert at_4000_hz == pytest.approx(at_400_hz, abs=0.01)
    # with a low acceleration limit the shaping is nearly the jerk-limited constant-
    # acceleration ramp: 0.2 s of jerk, 0.8 s at 1 m/s^2, 0.2 s of jerk, half of it lost
    assert shaped_start_lag_s(LAND_SPEED_MPS, 1.0, PSC_JERK_D_MPS3) == pytest.approx(0.6, abs=0.03)
    assert shaped_start_lag_s(0.0, 5.0, PSC_JERK_D_MPS3) == 0.0


def test_the_landing_leg_arrives_the_shaped_lag_after_a_start_at_once() -> None:
    for accel in (2.0, 3.0, 5.0):
        kinematics = shaped_start_kinematics(LAND_SPEED_MPS, accel, PSC_JERK_D_MPS3)
        lag = shaped_start_lag_s(LAND_SPEED_MPS, accel, PSC_JERK_D_MPS3)
        for height_m in (5.0, 10.0, 12.0):
            duration, speed = leg_motion(height_m, 0.0, LAND_SPEED_MPS, False, kinematics)
            assert duration == pytest.approx(height_m / LAND_SPEED_MPS + lag, abs=1e-6)
            assert speed == pytest.approx(LAND_SPEED_MPS)  # touches down without braking
