"""The leg model of a mission flown in AUTO: straight legs at a cruise speed, each speed change
an S-curve limited by acceleration, jerk and snap, as ArduCopter's waypoint navigation flies
it (its `SCurve`: raised-cosine jerk ramps of duration tj = pi J / (2 S), constant jerk, then
constant acceleration). The mission builder solves leg speeds with it, the fake vehicles fly
it, and the verifier checks the path it gives.

Every speed change of the S-curve is symmetric in time, so over its duration T the distance
covered is (v0 + v1) T / 2, exactly as for a constant acceleration (v1 - v0) / T. The model
therefore keeps the point mass's form: each change is a phase of that constant acceleration
whose duration is the S-curve's (`Kinematics.ramp_s`). Times of arrival and the distance of
every phase are the S-curve's; positions inside a phase differ from it by a few centimetres.
With an infinite jerk (the default) the model is the plain point mass at `accel_mps2`.

With `Kinematics.legs_from_rest` (ArduCopter's legs, measured on SITL) every leg is also
planned from rest to rest: a leg shorter than the distance to reach its speed and stop again
is flown at the top speed that fits (`rest_to_rest_peak_mps`), through pass-through waypoints
too, and a leg entered through one keeps the speed before it unless it has room to change
(`pass_through_cruise_mps`).

Units: metres, seconds; speeds along the leg.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

MIN_LEG_SPEED_MPS = 0.1
# ArduCopter 4.7 takes about this long to complete a leg that starts on its own target (within
# WPNAV_RADIUS): the first waypoint right above the takeoff was reported reached 0.42-0.68 s
# after NAV_TAKEOFF (ArduCopter SITL, bench/sitl_arrivals.py on sitl_tests/four_drones*.yaml;
# the S-curve alone gives 0.08 s). A leg that really moves has no such delay.
SETTLE_S = 0.5
# NAV_LAND in place (latitude and longitude 0, below the held last waypoint): ArduCopter 4.7
# begins the descent as the hold ends: with the descent of `shaped_start_lag_s`, the 16
# touchdowns on SITL (full_show_64's drones 2, 19, 29, 30, the paper show's 2, 6, 7, 10,
# sitl_tests/four_drones*.yaml; WPNAV_ACCEL_Z 2-5 m/s^2; bench/sitl_arrivals.py) came
# -0.04...+0.03 s from the hold's end plus the modelled descent. A NAV_LAND at a
# position first flies a leg to there at the current altitude (ModeAuto::do_land,
# shift_alt_to_current_alt), which copies current_loc's altitude in whole centimetres: the
# leg's length is the hover error truncated, 0 or 1-3 cm, and a 1 cm S-curve leg takes half a
# second. Over the same waypoint the descent so started at once or 0.8 s later, by the sign
# of a sub-centimetre error: an unpredictable second in the field.
LAND_SETTLE_S = 0.0
# ArduCopter's main loop, at which its position controller shapes a vertical speed demand
ARDUCOPTER_LOOP_S = 1.0 / 400.0
# ArduCopter 4.7 starts a leg from rest after a waypoint's hold about this late against its
# S-curve: the vehicle lags the accelerating target and the S-curve's clock is slowed to
# match (AC_WPNav's track scaler). On SITL the 12 legs after holds of shows/full_show_64.yaml
# (drones 2, 19, 29, 30) completed 0.12-0.36 s after the model without it, mean 0.22 s
# (bench/sitl_arrivals.py, WPNAV_RADIUS 50). This mean is used where the leg is not known yet.
START_LAG_S = 0.22
# The track scaler slows the S-curve only for the horizontal lag, so the start lag grows with
# a leg's horizontal share: over the 37 legs after holds of the recorded SITL runs (the four
# full_show_64 drones, the paper show's drones 2, 6, 7 and 10, sitl_tests/four_drones*.yaml)
# a least-squares line gives 0.135 s straight up or down and 0.29 s level; the legs' spread
# about it is 0.050 s (0.071 s about the single mean).
START_LAG_VERTICAL_S = 0.135
START_LAG_HORIZONTAL_S = 0.29
_BISECTIONS = 60


def start_lag_s(
    unit: np.ndarray,
    vertical_s: float = START_LAG_VERTICAL_S,
    horizontal_s: float = START_LAG_HORIZONTAL_S,
) -> float:
    """How late a leg from rest after a hold starts, along unit direction `unit` (3,): from
    `vertical_s` straight up or down to `horizontal_s` level, with the horizontal share."""
    horizontal = min(float(np.hypot(unit[0], unit[1])), 1.0)
    return vertical_s + (horizontal_s - vertical_s) * horizontal


@dataclass(frozen=True)
class Kinematics:
    """Limits of a speed change along a leg. With `legs_from_rest`, every leg is planned as
    ArduCopter's SCurve plans it, from rest to rest, whatever speed the vehicle carries into it
    (see `rest_to_rest_peak_mps`)."""

    accel_mps2: float
    jerk_mps3: float = math.inf
    snap_mps4: float = math.inf
    legs_from_rest: bool = False

    def ramp_s(self, dv_mps: float) -> float:
        """Duration (s) of an S-curve speed change by |dv_mps|, starting and ending at zero
        acceleration: raised-cosine jerk ramps, constant jerk, constant acceleration."""
        dv = abs(dv_mps)
        a, j, s = self.accel_mps2, self.jerk_mps3, self.snap_mps4
        if dv <= 0.0:
            return 0.0
        if not math.isfinite(j):
            return dv / a
        tj = j * math.pi / (2.0 * s) if math.isfinite(s) else 0.0
        if tj > 0.0 and a < j * tj:  # the ramps alone exceed the acceleration: shorter ramps
            tj = math.sqrt(a * math.pi / (2.0 * s))
            j = a / tj
        if dv >= a * (tj + a / j):  # reaches the acceleration limit
            return tj + a / j + dv / a
        if dv >= 2.0 * j * tj * tj:  # constant-jerk stretches t2 shorter than a / j - tj
            t2 = 0.5 * (-3.0 * tj + math.sqrt(tj * tj + 4.0 * dv / j))
            return 4.0 * tj + 2.0 * t2
        if tj == 0.0:
            return 2.0 * math.sqrt(dv / j)
        # a small change: the raised-cosine ramps alone, shortened to fit (snap-limited)
        return 4.0 * (dv * math.pi / (4.0 * s)) ** (1.0 / 3.0)


@dataclass(frozen=True)
class Phase:
    """A stretch of a leg at constant (equivalent) acceleration along it."""

    duration_s: float
    v_start_mps: float
    v_end_mps: float

    @property
    def length_m(self) -> float:
        return 0.5 * (self.v_start_mps + self.v_end_mps) * self.duration_s


@functools.lru_cache(maxsize=1024)
def shaped_start_lag_s(
    speed_mps: float, accel_mps2: float, jerk_mps3: float, dt_s: float = ARDUCOPTER_LOOP_S
) -> float:
    """How far behind a start at once at `speed_mps` a vertical speed demand from rest runs
    (s), as ArduCopter's position controller shapes it (NAV_LAND's descent: AC_PosControl's
    input_vel_accel_z, AP_Math's shape_vel_accel). Each loop of `dt_s` the acceleration is
    slewed at `jerk_mps3` toward a sqrt_controller of the speed error with gain
    jerk / accel, limited to `accel_mps2`. The approach is nearly exponential with time
    constant accel / jerk, so a larger acceleration limit lands later: from 10 m at 1 m/s
    ArduCopter SITL touched down 0.50 s later with WPNAV_ACCEL_Z 5 m/s^2 than with 2
    (bench/sitl_arrivals.py on the paper show), and this gives 0.50 s."""
    if speed_mps <= 0.0:
        return 0.0
    gain = jerk_mps3 / accel_mps2
    linear = jerk_mps3 / gain**2  # the speed error below which sqrt_controller is linear
    speed = accel = lag = 0.0
    for _ in range(int(60.0 / dt_s)):
        error = speed_mps - speed
        if error <= 1e-9 * speed_mps and abs(accel) <= 1e-9:
            break
        if error > linear:
            target = math.sqrt(2.0 * jerk_mps3 * (error - linear / 2.0))
        elif error < -linear:
            target = -math.sqrt(2.0 * jerk_mps3 * (-error - linear / 2.0))
        else:
            target = error * gain
        target = clamp(target, -abs(error) / dt_s, abs(error) / dt_s)
        target = clamp(target, -accel_mps2, accel_mps2)
        accel += clamp(target - accel, -jerk_mps3 * dt_s, jerk_mps3 * dt_s)
        speed += accel * dt_s
        lag += (1.0 - speed / speed_mps) * dt_s
    return lag


def shaped_start_kinematics(speed_mps: float, accel_mps2: float, jerk_mps3: float) -> Kinematics:
    """The kinematics of a start from rest to `speed_mps` whose constant-acceleration phase
    loses the time ArduCopter's shaped vertical speed demand does (`shaped_start_lag_s`): a
    phase of duration T from rest runs T / 2 behind, so arrivals beyond it are exact."""
    lag = shaped_start_lag_s(speed_mps, accel_mps2, jerk_mps3)
    return Kinematics(speed_mps / (2.0 * lag)) if lag > 0.0 else Kinematics(accel_mps2)


def clamp(value: float, low: float, high: float) -> float:
    """`value` limited to [low, high]."""
    return min(max(value, low), high)


@functools.lru_cache(maxsize=65536)
def rest_to_rest_peak_mps(length_m: float, kin: Kinematics) -> float:
    """The top speed of a speed change from rest and back to rest that just fills a leg of
    `length_m`: the fastest ArduCopter flies the leg, pass-through waypoints or not.

    ArduCopter's SCurve plans each leg on its own, accelerating from rest over at most half
    its length and braking to rest over the other half; at a pass-through waypoint the next
    leg's acceleration runs while this one brakes, so the speed through the corner is the
    legs' top speed, never more. A leg shorter than the distance to reach the cruise speed
    and stop again is flown slower than it: on SITL a chain of 1 m descending legs set to
    2 m/s was flown about 0.35 s late per leg, the time this speed gives."""
    if length_m <= 0.0:
        return 0.0
    lo, hi = 0.0, 1.0
    while 2.0 * _change(kin, 0.0, hi).length_m < length_m:
        hi *= 2.0
    for _ in range(_BISECTIONS):
        mid = 0.5 * (lo + hi)
        if 2.0 * _change(kin, 0.0, mid).length_m > length_m:
            hi = mid
        else:
            lo = mid
    return lo


def _kinematics(accel: float | Kinematics) -> Kinematics:
    return accel if isinstance(accel, Kinematics) else Kinematics(float(accel))


def _change(kin: Kinematics, v0: float, v1: float) -> Phase:
    return Phase(kin.ramp_s(v1 - v0), v0, v1)


def _reach(kin: Kinematics, v0: float, target: float, length: float) -> float:
    """End speed of a change from v0 toward target that covers exactly `length` (bisection;
    the distance grows monotonically as the end speed moves from v0 toward target)."""
    lo, hi = v0, target
    for _ in range(_BISECTIONS):
        mid = 0.5 * (lo + hi)
        if _change(kin, v0, mid).length_m > length:
            hi = mid
        else:
            lo = mid
    return 0.5 * (lo + hi)


def leg_phases(
    length_m: float,
    v_in_mps: float,
    cruise_mps: float,
    stop_at_end: bool,
    accel: float | Kinematics,
    end_mps: float | None = None,
) -> list[Phase]:
    """The phases of a straight leg flown from speed `v_in_mps` toward `cruise_mps` and, when
    `stop_at_end`, brought to rest at its end, or else slowed to `end_mps` (when given and
    below the cruise speed: the next leg is slower). Their lengths add up to the leg's
    (except a leg too short to slow down in, which is braked along its whole length and
    overshot)."""
    kin = _kinematics(accel)
    v0, v, length = max(v_in_mps, 0.0), max(cruise_mps, 1e-6), max(length_m, 0.0)
    if length <= 0.0:
        return []
    if kin.legs_from_rest:
        v = max(min(v, rest_to_rest_peak_mps(length, kin)), 1e-6)
    end = 0.0 if stop_at_end else (None if end_mps is None else max(end_mps, 0.0))
    if end is None or end >= v:
        change = _change(kin, v0, v)
        if change.length_m >= length:  # never reaches the cruise speed within the leg
            return [_change(kin, v0, _reach(kin, v0, v, length))]
        return [change, Phase((length - change.length_m) / v, v, v)]
    brake = _change(kin, v0, end)
    if brake.length_m >= length:  # cannot slow down in time: brake the whole leg (overshoot)
        return [_change(kin, v0, _reach(kin, v0, end, length))]

    def both(peak: float) -> tuple[Phase, Phase]:
        return _change(kin, v0, peak), _change(kin, peak, end)

    up, down = both(v)
    if up.length_m + down.length_m <= length:
        cruise = Phase((length - up.length_m - down.length_m) / v, v, v)
        return [p for p in (up, cruise, down) if p.duration_s > 0]
    # the peak speed that just fits: between v0 (or the end speed) and the cruise speed
    lo, hi = (max(v0, end), v) if v >= v0 else (v, v0)
    for _ in range(_BISECTIONS):
        mid = 0.5 * (lo + hi)
        a, b = both(mid)
        if a.length_m + b.length_m > length:
            hi = mid
        else:
            lo = mid
    return [p for p in both(0.5 * (lo + hi)) if p.duration_s > 0]


@dataclass(frozen=True)
class PassThroughPlan:
    """How ArduCopter flies a leg entered through a pass-through waypoint whose own
    DO_CHANGE_SPEED changes its speed (`pass_through_phases`)."""

    planned_mps: float  # along the leg, at the limits in force when it was planned
    change_after_s: float  # from the switch onto the leg until the speed change starts


def pass_through_plan(
    length_m: float,
    kin: Kinematics,
    planned_mps: float,
    previous_mps: float,
    previous_kin: Kinematics,
) -> PassThroughPlan:
    """When the speed of a leg entered through a pass-through waypoint starts to change.

    ArduCopter plans the leg from rest at `planned_mps` (its SCurve, capped by its
    `rest_to_rest_peak_mps`) and starts it while the previous leg, flown at `previous_mps`,
    still brakes: the two overlap for the shorter of the previous leg's braking and this leg's
    acceleration, and the waypoint is reached (the leg's DO items run) halfway through that
    overlap. SCurve::set_speed_max then changes the speed only after the leg's planned
    acceleration has ended. On SITL a 15.8 m descent planned at 1.05 m/s and set to 2.05 m/s
    kept about 1 m/s for 0.75 s after its waypoint before it sped up; timed as if it sped up
    at once it arrived 0.40 s late."""
    planned = min(planned_mps, rest_to_rest_peak_mps(length_m, kin))
    accelerating_s = kin.ramp_s(planned)
    braking_s = previous_kin.ramp_s(previous_mps)
    overlap_s = min(accelerating_s, braking_s)
    return PassThroughPlan(planned, max(accelerating_s - 0.5 * overlap_s, 0.0))


def pass_through_phases(
    length_m: float,
    v_in_mps: float,
    cruise_mps: float,
    stop_at_end: bool,
    kin: Kinematics,
    end_mps: float | None,
    plan: PassThroughPlan,
) -> list[Phase]:
    """The phases of a leg entered through a pass-through waypoint at `v_in_mps` whose cruise
    speed its DO items change from `plan.planned_mps` to `cruise_mps`: to the planned speed,
    held until `plan.change_after_s` after the switch, then on as `leg_phases` flies it."""
    planned = plan.planned_mps
    if abs(cruise_mps - planned) < 1e-6 or planned <= 0.0:
        return leg_phases(length_m, v_in_mps, cruise_mps, stop_at_end, kin, end_mps)
    first = [_change(kin, v_in_mps, planned)] if abs(v_in_mps - planned) > 1e-9 else []
    held_s = plan.change_after_s - sum(p.duration_s for p in first)
    if held_s > 0.0:
        first.append(Phase(held_s, planned, planned))
    covered = sum(p.length_m for p in first)
    no_room = covered >= length_m or rest_to_rest_peak_mps(length_m, kin) <= planned
    rest = (
        []
        if no_room
        else leg_phases(length_m - covered, planned, cruise_mps, stop_at_end, kin, end_mps)
    )
    if not rest:  # no room for the change: fly it as before
        return leg_phases(length_m, v_in_mps, cruise_mps, stop_at_end, kin, end_mps)
    return [p for p in first if p.duration_s > 0] + rest


def top_speed_mps(phases: list[Phase]) -> float:
    """The fastest a leg flown as `phases` goes (0 for no phases)."""
    return max((p.v_end_mps for p in phases), default=0.0)


def leg_motion(
    length_m: float,
    v_in_mps: float,
    cruise_mps: float,
    stop_at_end: bool,
    accel: float | Kinematics,
) -> tuple[float, float]:
    """Time to fly a straight leg and the speed at its end (see `leg_phases`); `accel` is an
    acceleration limit (a point mass) or the full `Kinematics`."""
    phases = leg_phases(length_m, v_in_mps, cruise_mps, stop_at_end, accel)
    if not phases:
        return 0.0, (0.0 if stop_at_end else max(v_in_mps, 0.0))
    return sum(p.duration_s for p in phases), phases[-1].v_end_mps


def solve_leg_speed(
    length_m: float,
    duration_s: float,
    v_in_mps: float,
    stop_at_end: bool,
    accel: float | Kinematics,
    max_speed_mps: float,
) -> float:
    """Cruise speed that makes `leg_motion` take `duration_s` (clamped to the speed limits)."""
    low, high = MIN_LEG_SPEED_MPS, max(max_speed_mps, MIN_LEG_SPEED_MPS)
    if duration_s <= 0:
        return high
    if leg_motion(length_m, v_in_mps, high, stop_at_end, accel)[0] >= duration_s:
        return high
    if leg_motion(length_m, v_in_mps, low, stop_at_end, accel)[0] <= duration_s:
        return low
    for _ in range(_BISECTIONS):  # the leg time falls monotonically with the cruise speed
        mid = 0.5 * (low + high)
        if leg_motion(length_m, v_in_mps, mid, stop_at_end, accel)[0] > duration_s:
            low = mid
        else:
            high = mid
    return 0.5 * (low + high)


def direction_speed_limit(
    direction: np.ndarray, max_xy_mps: float, max_up_mps: float, max_down_mps: float
) -> float:
    """Largest speed along a unit direction (show frame, z up) within the fleet's limits (the
    rule ArduCopter applies to WPNAV_SPEED, WPNAV_SPEED_UP and WPNAV_SPEED_DN)."""
    horizontal = float(np.hypot(direction[0], direction[1]))
    vertical = float(direction[2])
    limits = [
        max_xy_mps / horizontal if horizontal > 1e-9 else math.inf,
        (max_up_mps if vertical > 0 else max_down_mps) / abs(vertical)
        if abs(vertical) > 1e-9
        else math.inf,
    ]
    return min(limits)


def direction_accel_limit(
    direction: np.ndarray, accel_xy_mps2: float, accel_z_mps2: float
) -> float:
    """Largest acceleration along a unit direction from horizontal and vertical limits."""
    return direction_speed_limit(direction, accel_xy_mps2, accel_z_mps2, accel_z_mps2)


@dataclass(frozen=True)
class MissionLegs:
    """One drone's mission as the leg model flies it (show frame, z up): from `start_m` at show
    time `start_s`, straight to each target in turn at its cruise speed along the leg, stopping
    where `stop` says (and always before a hold), then holding `hold_s`. A leg with a
    `settle_s` waits that long at its start before it flies (ArduCopter's time to complete a
    leg it starts on its own target, `SETTLE_S`)."""

    start_s: float
    start_m: np.ndarray  # (3,)
    targets_m: np.ndarray  # (m, 3)
    cruise_mps: np.ndarray  # (m,) along each leg
    stop: np.ndarray  # (m,) bool
    hold_s: np.ndarray  # (m,) at each target, after arriving
    kinematics: tuple[Kinematics, ...]  # (m,) limits of each leg's speed changes
    seq: tuple[int, ...]  # (m,) the mission item (NAV command) each leg flies to
    settle_s: np.ndarray | None = None  # (m,) at rest before each leg flies; None: all 0
    # (m,) along each leg at the speed limits in force before its own DO items: what a leg
    # after a pass-through waypoint is planned at (`pass_through_cruise_mps`); None: the
    # cruise speed of the leg before
    planned_mps: np.ndarray | None = None


@dataclass(frozen=True)
class Motion:
    """Piecewise constant-acceleration motion: piece k starts at times_s[k] from positions_m[k]
    with velocities_mps[k] and accelerations_mps2[k]; the last time ends the motion."""

    times_s: np.ndarray  # (p+1,)
    positions_m: np.ndarray  # (p, 3)
    velocities_mps: np.ndarray  # (p, 3)
    accelerations_mps2: np.ndarray  # (p, 3)
    leg: np.ndarray  # (p,) index of the leg each piece belongs to
    arrivals_s: np.ndarray  # (m,) when each leg reaches its target

    def state_at(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions, velocities (len(t), 3) and the piece index (len(t),) at times t_s
        (before the start: the start; after the end: at rest at the end)."""
        k = np.clip(np.searchsorted(self.times_s, t_s, side="right") - 1, 0, len(self.leg) - 1)
        tau = np.clip(t_s - self.times_s[k], 0.0, self.times_s[k + 1] - self.times_s[k])[:, None]
        a = self.accelerations_mps2[k]
        p = self.positions_m[k] + self.velocities_mps[k] * tau + 0.5 * a * tau * tau
        v = self.velocities_mps[k] + a * tau
        v = np.where(((t_s < self.times_s[0]) | (t_s >= self.times_s[-1]))[:, None], 0.0, v)
        return p, v, k


def corner_speed_mps(next_length_m: float, next_kinematics: Kinematics) -> float | None:
    """The speed a leg may carry through a pass-through waypoint into the next leg when legs
    are flown `legs_from_rest`: the next leg's own top speed (`rest_to_rest_peak_mps`), as
    ArduCopter starts the next leg only once the speed at the turn is below it. The next
    leg's DO_CHANGE_SPEED does not slow the turn: ArduCopter plans that leg at the speed in
    force and changes it once the leg has begun. None: no such limit."""
    if not next_kinematics.legs_from_rest:
        return None
    return rest_to_rest_peak_mps(next_length_m, next_kinematics)


def pass_through_cruise_mps(
    length_m: float, kin: Kinematics, set_mps: float, planned_mps: float
) -> float:
    """The cruise speed of a leg entered through a pass-through waypoint, flown
    `legs_from_rest`. ArduCopter plans that leg before it begins, at the speed limits in force
    then (`planned_mps` along it), and applies the leg's own DO_CHANGE_SPEED (`set_mps`) once
    it has begun, within the constant-speed stretch of that plan (SCurve::set_speed_max): a
    slower speed only where the stretch lasts twelve jerk times, a faster one at most the
    stretch over twelve jerk times. The jerk time is the S-curve's jerk ramp, jerk * pi /
    (2 * snap), as ArduCopter 4.7 flew it: SCurve's source takes the smaller of that and a
    snap-limited time written as powf(x, 1/3), whose integer 1/3 makes it 1 s, so the ramp
    wins below 1 s. On SITL an 8.51 m descent planned at 1.38 m/s and set to 2.03 m/s was
    flown at 1.82 m/s (the ramp's 0.33 s gives 1.81; a true cube root, 0.18 s, the full
    2.03), while a 15.8 m one from 1.05 m/s reached its 2.05 m/s. A 1.65 m leg set to
    1.0 m/s after a 2.9 m/s one was flown 0.47 s faster than set."""
    if not kin.legs_from_rest:
        return set_mps
    peak = rest_to_rest_peak_mps(length_m, kin)
    planned = min(planned_mps, peak)
    if not math.isfinite(kin.snap_mps4) or planned <= 0.0 or set_mps == planned:
        return min(set_mps, peak)
    # the constant-speed stretch of the leg as planned, and SCurve's time for a speed change
    stretch_m = max(length_m - 2.0 * _change(kin, 0.0, planned).length_m, 0.0)
    jerk_time_s = kin.jerk_mps3 * math.pi / (2.0 * kin.snap_mps4)
    if set_mps < planned:
        return set_mps if stretch_m / planned > 12.0 * jerk_time_s else planned
    reachable = stretch_m / (12.0 * jerk_time_s)
    return min(set_mps, reachable, peak) if reachable > planned else planned


def mission_motion(legs: MissionLegs) -> Motion:
    """The motion the leg model gives a mission (a hold is a piece at rest)."""
    t = float(legs.start_s)
    position = np.asarray(legs.start_m, dtype=float)
    speed = 0.0
    times: list[float] = [t]
    rows: list[tuple[np.ndarray, np.ndarray, np.ndarray, int]] = []
    arrivals = np.zeros(len(legs.targets_m))
    lengths = np.linalg.norm(
        np.diff(np.vstack([legs.start_m[None], legs.targets_m]), axis=0), axis=1
    )
    # legs ending in a pass-through waypoint of ArduCopter's kind
    through = [
        not (bool(legs.stop[k]) or legs.hold_s[k] > 0)
        and k + 1 < len(legs.targets_m)
        and legs.kinematics[k].legs_from_rest
        for k in range(len(legs.targets_m))
    ]
    previous_cruise = 0.0  # the top speed of the leg before
    for k, target in enumerate(legs.targets_m):
        delta = target - position
        length = float(np.linalg.norm(delta))
        unit = delta / length if length > 0 else np.zeros(3)
        stop = bool(legs.stop[k]) or legs.hold_s[k] > 0
        end = (
            corner_speed_mps(float(lengths[k + 1]), legs.kinematics[k + 1]) if through[k] else None
        )
        settle = 0.0 if legs.settle_s is None else float(legs.settle_s[k])
        if settle > 0:
            rows.append((position, np.zeros(3), np.zeros(3), k))
            t += settle
            times.append(t)
            speed = 0.0
        at = position
        cruise = float(legs.cruise_mps[k])
        kin = legs.kinematics[k]
        phases = None
        if k > 0 and through[k - 1]:
            planned = legs.cruise_mps[k - 1] if legs.planned_mps is None else legs.planned_mps[k]
            cruise = pass_through_cruise_mps(length, kin, cruise, float(planned))
            plan = pass_through_plan(
                length, kin, float(planned), previous_cruise, legs.kinematics[k - 1]
            )
            phases = pass_through_phases(length, speed, cruise, stop, kin, end, plan)
        if phases is None:
            phases = leg_phases(length, speed, cruise, stop, kin, end)
        previous_cruise = top_speed_mps(phases)
        for phase in phases:
            if phase.duration_s <= 0:
                continue
            accel = (phase.v_end_mps - phase.v_start_mps) / phase.duration_s
            rows.append((at, unit * phase.v_start_mps, unit * accel, k))
            at = at + unit * phase.length_m
            t += phase.duration_s
            times.append(t)
            speed = phase.v_end_mps
        if stop:
            speed = 0.0
        position = np.asarray(target, dtype=float)
        arrivals[k] = t
        if legs.hold_s[k] > 0:
            rows.append((position, np.zeros(3), np.zeros(3), k))
            t += float(legs.hold_s[k])
            times.append(t)
    if not rows:  # nothing to fly: at rest at the start for no time
        rows.append((position, np.zeros(3), np.zeros(3), max(len(legs.targets_m) - 1, 0)))
        times.append(t)
    p, v, a, leg = zip(*rows, strict=True)
    return Motion(np.array(times), np.array(p), np.array(v), np.array(a), np.array(leg), arrivals)
