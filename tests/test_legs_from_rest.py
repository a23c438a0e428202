"""ArduCopter plans every AUTO leg from rest to rest (its SCurve), so a chain of short legs
between pass-through waypoints is flown below the speed its DO_CHANGE_SPEED sets, and a
leg carries into the next no more than that leg's own top speed. On SITL a landing chain of
1 m legs set to 2 m/s was flown about 0.35 s late per leg (bench/sitl_arrivals.py on
shows/full_show_64.yaml); the leg model now gives that time."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from showc.legs import (
    Kinematics,
    MissionLegs,
    leg_motion,
    leg_phases,
    mission_motion,
    rest_to_rest_peak_mps,
)

# WPNAV_ACCEL_Z 3 m/s², WPNAV_JERK 20 m/s³ and the snap the mission builder derives
ARDUCOPTER = Kinematics(3.0, 20.0, 94.0, legs_from_rest=True)
POINT_MASS_SCURVE = Kinematics(3.0, 20.0, 94.0)


def _chain(lengths_m: list[float], cruise_mps: list[float], kin: Kinematics) -> MissionLegs:
    """Collinear legs along z (down), through pass-through waypoints, stopping at the end."""
    ends = -np.cumsum(lengths_m)
    n = len(lengths_m)
    return MissionLegs(
        start_s=0.0,
        start_m=np.zeros(3),
        targets_m=np.c_[np.zeros(n), np.zeros(n), ends],
        cruise_mps=np.array(cruise_mps, dtype=float),
        stop=np.array([False] * (n - 1) + [True]),
        hold_s=np.zeros(n),
        kinematics=(kin,) * n,
        seq=tuple(range(1, n + 1)),
    )


def test_the_rest_to_rest_peak_just_fills_the_leg() -> None:
    for length in (0.3, 1.0, 1.36, 5.0, 40.0):
        peak = rest_to_rest_peak_mps(length, ARDUCOPTER)
        phases = leg_phases(length, 0.0, 100.0, True, ARDUCOPTER)
        assert phases[0].v_end_mps == pytest.approx(peak, rel=1e-6)
        assert sum(p.length_m for p in phases) == pytest.approx(length, rel=1e-6)
        assert sum(p.duration_s for p in phases[1:-1]) < 1e-6  # no cruise to speak of
    # a 1 m leg cannot be flown at 2 m/s: its top speed is about 1.2 m/s
    assert 1.1 < rest_to_rest_peak_mps(1.0, ARDUCOPTER) < 1.3


def test_a_chain_of_short_legs_is_flown_at_their_top_speed_not_the_set_one() -> None:
    lengths = [1.0] * 10
    arducopter = mission_motion(_chain(lengths, [2.0] * 10, ARDUCOPTER))
    carried = mission_motion(_chain(lengths, [2.0] * 10, POINT_MASS_SCURVE))
    peak = rest_to_rest_peak_mps(1.0, ARDUCOPTER)
    # every leg after the first in about length / peak; the speed never above the peak
    per_leg = np.diff(arducopter.arrivals_s[:-1])
    assert per_leg == pytest.approx(1.0 / peak, rel=0.02)
    assert np.abs(arducopter.velocities_mps).max() <= peak + 1e-9
    # the model that carries the speed through flies the legs at 2 m/s: 0.5 s each
    assert np.diff(carried.arrivals_s[1:-1]) == pytest.approx(0.5, rel=0.02)
    late = arducopter.arrivals_s[-1] - carried.arrivals_s[-1]
    assert late > 8 * (1.0 / peak - 0.5)  # at least the eight legs between the ends


def test_a_leg_slows_to_the_top_speed_of_a_short_next_leg_before_the_waypoint() -> None:
    legs = _chain([20.0, 0.5, 20.0], [3.0, 3.0, 3.0], ARDUCOPTER)
    motion = mission_motion(legs)
    short_peak = rest_to_rest_peak_mps(0.5, ARDUCOPTER)
    _, velocity, _ = motion.state_at(np.array([motion.arrivals_s[0] - 1e-6]))
    assert np.linalg.norm(velocity) == pytest.approx(short_peak, abs=1e-4)
    # and the slowing covers the leg exactly: the corner is where the waypoint is
    positions, _, _ = motion.state_at(np.array([motion.arrivals_s[0]]))
    assert positions[0] == pytest.approx(legs.targets_m[0], abs=1e-6)
    # a long next leg, even a slower one, does not slow the turn: ArduCopter plans it at
    # the speed in force and changes its speed once it has begun
    slower = mission_motion(_chain([20.0, 20.0], [3.0, 1.0], ARDUCOPTER))
    _, velocity, _ = slower.state_at(np.array([slower.arrivals_s[0] - 1e-6]))
    assert np.linalg.norm(velocity) == pytest.approx(3.0, abs=1e-4)
    # without legs_from_rest the speed is carried through the short leg too
    carried = mission_motion(_chain([20.0, 0.5, 20.0], [3.0, 3.0, 3.0], POINT_MASS_SCURVE))
    _, velocity, _ = carried.state_at(np.array([carried.arrivals_s[0] - 1e-6]))
    assert np.linalg.norm(velocity) == pytest.approx(3.0, abs=1e-4)


def test_an_end_speed_above_the_cruise_changes_nothing() -> None:
    plain = leg_phases(10.0, 1.0, 2.0, False, ARDUCOPTER)
    faster_next = leg_phases(10.0, 1.0, 2.0, False, ARDUCOPTER, end_mps=5.0)
    assert plain == faster_next
    assert leg_motion(10.0, 1.0, 2.0, False, ARDUCOPTER)[1] == pytest.approx(2.0)


def test_a_leg_after_a_pass_through_waypoint_changes_speed_only_where_it_has_room() -> None:
    from showc.legs import pass_through_cruise_mps

    # a short leg keeps the speed it was planned at (the one in force before it) ...
    short = pass_through_cruise_mps(1.65, ARDUCOPTER, set_mps=1.0, planned_mps=2.9)
    assert short == pytest.approx(rest_to_rest_peak_mps(1.65, ARDUCOPTER))
    assert short > 1.3
    # ... a long one slows to its own set speed
    assert pass_through_cruise_mps(40.0, ARDUCOPTER, set_mps=1.0, planned_mps=2.9) == 1.0
    # a faster set speed is reached at most at the stretch over twelve jerk times
    capped = pass_through_cruise_mps(6.0, ARDUCOPTER, set_mps=6.0, planned_mps=1.0)
    assert 1.0 < capped < 6.0
    assert pass_through_cruise_mps(200.0, ARDUCOPTER, set_mps=6.0, planned_mps=1.0) == 6.0
    # legs not planned from rest simply fly their set speed
    assert pass_through_cruise_mps(1.65, POINT_MASS_SCURVE, set_mps=1.0, planned_mps=2.9) == 1.0


def test_a_faster_speed_after_a_pass_through_waypoint_is_capped_as_sitl_flew_it() -> None:
    from showc.legs import pass_through_cruise_mps

    # full_show_64's drone_019 on ArduCopter 4.7 SITL: an 8.51 m descent planned at 1.38 m/s
    # and set to 2.03 m/s was flown at 1.82 m/s (a snap-limited jerk time would give 2.03)
    capped = pass_through_cruise_mps(8.51, ARDUCOPTER, set_mps=2.03, planned_mps=1.376)
    assert capped == pytest.approx(1.82, abs=0.03)
    # drone_002's 15.8 m descent from 1.05 m/s reached its 2.05 m/s
    assert pass_through_cruise_mps(15.77, ARDUCOPTER, set_mps=2.05, planned_mps=1.047) == 2.05


def test_a_speed_change_after_a_pass_through_waits_for_the_planned_acceleration() -> None:
    from showc.legs import pass_through_phases, pass_through_plan

    # full_show_64's drone_002 on ArduCopter 4.7 SITL: after a 1.21 m leg at 1.35 m/s, a
    # 15.76 m descent planned at 1.05 m/s and set to 2.05 m/s kept about 1 m/s for 0.75 s
    # before it sped up, and arrived 0.40 s later than a model speeding up at the waypoint
    plan = pass_through_plan(15.76, ARDUCOPTER, 1.047, 1.35, ARDUCOPTER)
    assert plan.planned_mps == pytest.approx(1.047)
    # SCurve starts the leg halfway through the overlap with the braking of the one before
    # and changes its speed only once the planned acceleration from rest is over
    accelerating_s = ARDUCOPTER.ramp_s(1.047)
    assert plan.change_after_s == pytest.approx(0.5 * accelerating_s, rel=1e-6)
    phases = pass_through_phases(15.76, 1.32, 2.05, True, ARDUCOPTER, None, plan)
    at_once = leg_phases(15.76, 1.32, 2.05, True, ARDUCOPTER)
    assert sum(p.length_m for p in phases) == pytest.approx(15.76, abs=1e-6)
    late_s = sum(p.duration_s for p in phases) - sum(p.duration_s for p in at_once)
    assert 0.2 < late_s < 0.4
    assert max(p.v_end_mps for p in phases) == pytest.approx(2.05)
    # no speed above the planned one until the change starts
    elapsed = 0.0
    for phase in phases:
        if elapsed + phase.duration_s <= plan.change_after_s:
            assert max(phase.v_start_mps, phase.v_end_mps) <= 1.32 + 1e-9
        elapsed += phase.duration_s
    # a leg whose DO items leave its speed alone flies as before
    same = pass_through_phases(15.76, 1.32, 1.047, True, ARDUCOPTER, None, plan)
    assert same == leg_phases(15.76, 1.32, 1.047, True, ARDUCOPTER)
    # the mission's motion: the long leg after the pass-through arrives that much later than
    # a leg that had been planned at its set speed
    legs = _chain([1.21, 15.76], [2.0, 2.05], ARDUCOPTER)
    late = mission_motion(dataclasses.replace(legs, planned_mps=np.array([2.0, 1.047])))
    prompt = mission_motion(dataclasses.replace(legs, planned_mps=np.array([2.0, 2.05])))
    assert 0.2 < late.arrivals_s[1] - prompt.arrivals_s[1] < 0.6
    assert late.arrivals_s[0] == pytest.approx(prompt.arrivals_s[0])


def test_the_fake_ardupilot_flies_the_pass_through_speed_change_as_the_model() -> None:
    from showc.legs import pass_through_phases, pass_through_plan
    from showc.mavlink.fake.physics import LegMotion

    plan = pass_through_plan(15.76, ARDUCOPTER, 1.047, 1.35, ARDUCOPTER)
    leg = LegMotion(
        np.zeros(3), np.array([0.0, 0.0, 15.76]), 2.05, True, 1.32, ARDUCOPTER, None, 0.0, plan
    )
    model = pass_through_phases(15.76, 1.32, 2.05, True, ARDUCOPTER, None, plan)
    assert leg.duration_s == pytest.approx(sum(p.duration_s for p in model))
    assert leg.top_speed_mps == pytest.approx(2.05)


def test_a_leg_after_a_hold_starts_later_the_more_level_it_is() -> None:
    from showc.legs import START_LAG_HORIZONTAL_S, START_LAG_VERTICAL_S, start_lag_s

    # SITL: 37 legs after holds; AC_WPNav's track scaler slows the S-curve for the horizontal
    # lag only, so straight descents started about 0.15 s late and level legs about 0.3 s
    down = start_lag_s(np.array([0.0, 0.0, -1.0]))
    level = start_lag_s(np.array([0.6, 0.8, 0.0]))
    slope = start_lag_s(np.array([0.6, 0.0, 0.8]))
    assert down == pytest.approx(START_LAG_VERTICAL_S)
    assert level == pytest.approx(START_LAG_HORIZONTAL_S)
    assert 0.1 < down < 0.2 < 0.25 < level < 0.35
    assert down < slope < level
    assert slope == pytest.approx(down + 0.6 * (level - down))
