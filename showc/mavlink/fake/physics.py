"""The fake vehicles' flight: a point mass in the NED frame of the vehicle's home.

AUTO flies each leg straight with the leg model of `showc.legs` (each speed change as long as
ArduCopter's S-curve for the leg's acceleration, jerk and snap, stopping where the mission
stops); GUIDED
tracks position + velocity + acceleration setpoints with a PD law on top of the acceleration
feed-forward; holding modes brake to a point and stay there. No MAVLink here: the vehicle
turns messages into calls of `PointMass`.

In wind (a fleet given a `WindSpec`), GUIDED and the holds fly `Airframe`: the multicopter of
`showc.vehicle` (thrust and tilt limits, drag against the air, thrust lag) in the fleet's wind,
commanded by the autopilot's cascaded position P / velocity PI loops with feed-forward
(`showc.simulate.TrackController`, ArduCopter's default gains: simulate's `track`). Legs
(takeoff, AUTO, landing) stay the exact leg model, the airframe meanwhile kept trimmed against
the wind (thrust and integrator), so that the hand-over to GUIDED is bumpless.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from showc import vehicle as vehicle_model
from showc.geo import enu_to_ned, ned_to_enu
from showc.legs import (
    Kinematics,
    PassThroughPlan,
    direction_speed_limit,
    leg_phases,
    pass_through_phases,
    top_speed_mps,
)
from showc.show.schema import Limits
from showc.simulate import TrackController, TrackGains

POSITION_GAIN = 4.0  # 1/s^2: with the velocity gain, a critically damped 2 rad/s loop
VELOCITY_GAIN = 4.0  # 1/s
GUIDED_STALE_S = 0.5  # a setpoint older than this is held, not extrapolated
MIN_CRUISE_MPS = 0.05

# The paper scenario's fleet: what a fake vehicle flies like when no show gives its limits.
DEFAULT_LIMITS = Limits(
    max_speed_xy_mps=8.0,
    max_speed_up_mps=3.0,
    max_speed_down_mps=2.0,
    max_accel_mps2=6.0,
    min_altitude_m=0.0,
    max_altitude_m=120.0,
)


@dataclass
class Setpoint:
    """A GUIDED target (SET_POSITION_TARGET_LOCAL_NED), NED, with what its type mask ignores."""

    position_m: np.ndarray  # (3,)
    velocity_mps: np.ndarray  # (3,)
    accel_mps2: np.ndarray  # (3,)
    type_mask: int
    received_s: float  # wall clock (setpoints age on it)

    @property
    def uses_position(self) -> bool:
        return not self.type_mask & 0x7

    @property
    def uses_velocity(self) -> bool:
        return not self.type_mask & 0x38

    @property
    def uses_accel(self) -> bool:
        return not self.type_mask & 0x1C0

    def finite(self) -> bool:
        """Every field the mask uses is a finite number."""
        used = [
            v
            for v, on in (
                (self.position_m, self.uses_position),
                (self.velocity_mps, self.uses_velocity),
                (self.accel_mps2, self.uses_accel),
            )
            if on
        ]
        return all(bool(np.all(np.isfinite(v))) for v in used)


class LegMotion:
    """Straight-line motion to a target as `showc.legs.leg_phases` flies it (the mission
    builder's arrival model): phases of constant equivalent acceleration along the leg, each
    speed change as long as ArduCopter's S-curve for the leg's `Kinematics`."""

    def __init__(
        self,
        start_m: np.ndarray,
        target_m: np.ndarray,
        cruise_mps: float,
        stop: bool,
        speed_mps: float,
        kinematics: Kinematics,
        end_mps: float | None = None,
        delay_s: float = 0.0,
        pass_through: PassThroughPlan | None = None,
    ) -> None:
        self.start_m = start_m  # (3,) NED
        self.target_m = target_m  # (3,) NED
        delta = target_m - start_m
        self.length_m = float(np.linalg.norm(delta))
        self.unit = delta / self.length_m if self.length_m > 1e-9 else np.zeros(3)
        self.kinematics = kinematics
        if pass_through is None:
            self.phases = leg_phases(
                self.length_m, speed_mps, cruise_mps, stop, kinematics, end_mps
            )
        else:  # entered through a pass-through waypoint: its speed changes as ArduCopter's
            self.phases = pass_through_phases(
                self.length_m, speed_mps, cruise_mps, stop, kinematics, end_mps, pass_through
            )
        self.top_speed_mps = top_speed_mps(self.phases)
        self.delay_s = delay_s  # at rest on the start before the leg flies
        self.duration_s = delay_s + sum(p.duration_s for p in self.phases)
        self.end_speed_mps = self.phases[-1].v_end_mps if self.phases else 0.0
        if stop:
            self.end_speed_mps = 0.0
        self.elapsed_s = 0.0
        self.leftover_s = 0.0  # of the last step, after arriving: the next item's to use

    def state(self, t_s: float) -> tuple[float, float]:
        """(distance along the leg, speed) t_s into it."""
        travelled = 0.0
        t_s -= self.delay_s
        if t_s <= 0.0:
            return 0.0, 0.0
        for phase in self.phases:
            if t_s <= phase.duration_s:
                accel = (phase.v_end_mps - phase.v_start_mps) / phase.duration_s
                return travelled + phase.v_start_mps * t_s + 0.5 * accel * t_s * t_s, (
                    phase.v_start_mps + accel * t_s
                )
            travelled += phase.length_m
            t_s -= phase.duration_s
        return self.length_m, self.end_speed_mps

    def step(self, dt: float) -> tuple[np.ndarray, np.ndarray, bool]:
        """Advance dt exactly: (position, velocity, arrived)."""
        self.elapsed_s += dt
        if self.elapsed_s >= self.duration_s:
            self.leftover_s = self.elapsed_s - self.duration_s
            return self.target_m.copy(), self.unit * self.end_speed_mps, True
        s, u = self.state(self.elapsed_s)
        return self.start_m + self.unit * s, self.unit * u, False


class Airframe:
    """A fake vehicle's flight in wind: `showc.vehicle`'s model under the autopilot's loops.

    The model's state lives in the ENU axes of the home (z up, as the model wants); positions
    and velocities go in and out in home NED. `wind_enu_mps` (3,) is set by the fleet each tick.
    """

    def __init__(self, params: vehicle_model.VehicleParams, gains: TrackGains) -> None:
        self.params = params
        self.gains = gains
        self.loop = TrackController(1, gains)
        self.wind_enu_mps = np.zeros(3)
        self.thrust_enu_mps2 = vehicle_model.GRAVITY_MPS2 * np.array([0.0, 0.0, 1.0])

    def trim(self, velocity_ned_mps: np.ndarray) -> None:
        """Thrust and integrator that hold the vehicle's velocity against the current wind
        (while something else, a leg, moves it)."""
        air = ned_to_enu(velocity_ned_mps) - self.wind_enu_mps
        drag = self.params.drag_per_mass_per_m * float(np.linalg.norm(air)) * air
        limit = self.gains.integral_limit_mps2
        self.loop.integral[0] = np.clip(drag, -limit, limit)
        self.thrust_enu_mps2 = vehicle_model.saturate_thrust(
            self.params, drag + vehicle_model.GRAVITY_MPS2 * np.array([0.0, 0.0, 1.0])
        )

    def fly(
        self,
        mass: PointMass,
        reference_ned: tuple[np.ndarray, np.ndarray, np.ndarray],
        dt: float,
    ) -> None:
        """One step of dt: the loops' command from the reference (p, v, a in home NED), then
        the model integrated (RK4) in the wind; on the ground it stands."""
        p, v = ned_to_enu(mass.position_ned_m), ned_to_enu(mass.velocity_ned_mps)
        x = np.concatenate([p, v, self.thrust_enu_mps2])[None]
        reference = tuple(ned_to_enu(r)[None] for r in reference_ned)
        u = self.loop.command(x, reference, dt)  # type: ignore[arg-type]
        if not np.all(np.isfinite(u)):
            u = np.zeros((1, 3))  # never integrate a non-number into the state
        x = vehicle_model.step(self.params, x, u, dt, self.wind_enu_mps[None])[0]
        if x[2] <= 0.0:  # the ground: no sinking, no sliding
            x[2] = 0.0
            x[3:6] = 0.0
        mass.position_ned_m = enu_to_ned(x[0:3])
        mass.velocity_ned_mps = enu_to_ned(x[3:6])
        self.thrust_enu_mps2 = x[6:9]


class PointMass:
    """Position (m) and velocity (m/s) in home NED, flown within the fleet's limits; in wind,
    GUIDED and the holds fly `airframe`."""

    def __init__(self, limits: Limits, airframe: Airframe | None = None) -> None:
        self.limits = limits
        self.airframe = airframe
        self.reset()

    def reset(self) -> None:
        self.position_ned_m = np.zeros(3)
        self.velocity_ned_mps = np.zeros(3)
        self.yaw_rad = 0.0
        self.leg: LegMotion | None = None
        self.hold_point_m = np.zeros(3)
        self.setpoint: Setpoint | None = None

    @property
    def on_ground(self) -> bool:
        return bool(self.position_ned_m[2] >= -1e-3)

    def stop_here(self) -> None:
        """Forget legs and setpoints; hold where the vehicle is."""
        self.leg = None
        self.setpoint = None
        self.hold_point_m = self.position_ned_m.copy()

    def start_leg(
        self,
        target_m: np.ndarray,
        cruise_mps: float,
        stop: bool,
        kinematics: Kinematics | None = None,
        end_mps: float | None = None,
        delay_s: float = 0.0,
        pass_through: PassThroughPlan | None = None,
    ) -> None:
        """Fly straight to target_m (NED) at up to cruise_mps, within the speed limits;
        speed changes limited by `kinematics` (default: the fleet's acceleration, no jerk);
        a leg that does not stop slows to `end_mps` at its end when that is slower; the leg
        waits `delay_s` at rest before it flies; a leg entered through a pass-through
        waypoint changes its speed as `pass_through` says."""
        speed_in = float(np.linalg.norm(self.velocity_ned_mps))
        delta = target_m - self.position_ned_m
        length = float(np.linalg.norm(delta))
        if length > 1e-9:  # the fleet's speed limits along this leg (z up for the helper)
            up = np.array([delta[0], delta[1], -delta[2]]) / length
            lim = self.limits
            cruise_mps = min(
                cruise_mps,
                direction_speed_limit(
                    up, lim.max_speed_xy_mps, lim.max_speed_up_mps, lim.max_speed_down_mps
                ),
            )
        self.leg = LegMotion(
            self.position_ned_m.copy(),
            target_m,
            max(cruise_mps, MIN_CRUISE_MPS),
            stop,
            speed_in,
            kinematics or Kinematics(self.limits.max_accel_mps2),
            end_mps,
            delay_s,
            pass_through,
        )

    def step_leg(self, dt: float) -> LegMotion | None:
        """Advance the current leg by dt; the leg when it arrived in this step, else None."""
        leg = self.leg
        assert leg is not None
        self.position_ned_m, self.velocity_ned_mps, arrived = leg.step(dt)
        if self.airframe is not None:
            self.airframe.trim(self.velocity_ned_mps)
        if not arrived:
            return None
        self.leg = None
        self.hold_point_m = self.position_ned_m.copy()
        return leg

    def hold(self, dt: float) -> None:
        """Brake toward the hold point (PD, within the acceleration limit)."""
        if self.airframe is not None:
            zero = np.zeros(3)
            self.airframe.fly(self, (self.hold_point_m, zero, zero), dt)
            return
        self._integrate(
            POSITION_GAIN * (self.hold_point_m - self.position_ned_m)
            - VELOCITY_GAIN * self.velocity_ned_mps,
            dt,
        )

    def track(self, now: float, dt: float) -> None:
        """Follow the GUIDED setpoint, extrapolated by its age; hold once it is stale."""
        sp = self.setpoint
        assert sp is not None
        age = now - sp.received_s
        if age > GUIDED_STALE_S:
            self.hold_point_m = (
                sp.position_m.copy() if sp.uses_position else self.position_ned_m.copy()
            )
            self.setpoint = None
            self.hold(dt)
            return
        a_ff = sp.accel_mps2 if sp.uses_accel else np.zeros(3)
        v_sp = sp.velocity_mps if sp.uses_velocity else np.zeros(3)
        v_t = v_sp + a_ff * age
        p_t = sp.position_m + v_sp * age + 0.5 * a_ff * age * age
        if self.airframe is not None:
            self.airframe.fly(
                self,
                (
                    p_t if sp.uses_position else self.position_ned_m.copy(),
                    v_t if sp.uses_velocity or sp.uses_position else self.velocity_ned_mps.copy(),
                    a_ff,
                ),
                dt,
            )
            return
        command = a_ff.copy()
        if sp.uses_position:
            command += POSITION_GAIN * (p_t - self.position_ned_m)
        if sp.uses_velocity or sp.uses_position:
            command += VELOCITY_GAIN * (v_t - self.velocity_ned_mps)
        self._integrate(command, dt)

    def _integrate(self, accel_mps2: np.ndarray, dt: float) -> None:
        limits = self.limits
        norm = float(np.linalg.norm(accel_mps2))
        if not math.isfinite(norm):
            accel_mps2, norm = np.zeros(3), 0.0  # never integrate a non-number into the state
        if norm > limits.max_accel_mps2:
            accel_mps2 = accel_mps2 * (limits.max_accel_mps2 / norm)
        v_new = self.velocity_ned_mps + accel_mps2 * dt
        horizontal = float(np.hypot(v_new[0], v_new[1]))
        if horizontal > limits.max_speed_xy_mps:
            v_new[:2] *= limits.max_speed_xy_mps / horizontal
        v_new[2] = float(np.clip(v_new[2], -limits.max_speed_up_mps, limits.max_speed_down_mps))
        self.position_ned_m = self.position_ned_m + 0.5 * (self.velocity_ned_mps + v_new) * dt
        self.velocity_ned_mps = v_new
        if self.position_ned_m[2] > 0:  # the ground
            self.position_ned_m[2] = 0.0
            self.velocity_ned_mps[2] = min(self.velocity_ned_mps[2], 0.0)
