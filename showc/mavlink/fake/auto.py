"""AUTO: the fake vehicles fly their stored mission item by item.

DO_CHANGE_SPEED sets the ground, climb or descent speed; NAV_TAKEOFF climbs straight up;
NAV_WAYPOINT flies a straight leg (stopping where it holds or where a non-waypoint follows)
and holds for its param1; NAV_LAND flies to above its position (none with latitude and
longitude 0, ArduPilot's "land here") and descends, the speed demand from the hover shaped
as ArduCopter's position controller shapes it. Other commands are skipped.
MISSION_ITEM_REACHED follows the profile: ArduCopter reports an item when it completes, only
the last of items completed together; the generic profile each waypoint and takeoff on
arrival (as PX4).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from showc import geo
from showc.compiled.mission import (
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    SPEED_TYPE_CLIMB,
    SPEED_TYPE_DESCENT,
    MissionItem,
)
from showc.legs import (
    Kinematics,
    corner_speed_mps,
    direction_accel_limit,
    direction_speed_limit,
    pass_through_cruise_mps,
    pass_through_plan,
    shaped_start_kinematics,
    start_lag_s,
)
from showc.mavlink import mavlink
from showc.mavlink.fake.physics import LegMotion

if TYPE_CHECKING:
    from showc.mavlink.fake.vehicle import FakeVehicle

ATC_INPUT_TC_S = 0.15  # ArduCopter's default attitude input time constant
ATC_ACC_R_MAX_DEG = 1100.0  # ArduCopter's default roll acceleration limit, deg/s^2
GRAVITY_MPS2 = 9.80665
VERTICAL_JERK_MPS3 = 5.0  # ArduCopter's default vertical jerk (position controller)


def _unit(delta: np.ndarray) -> np.ndarray:
    length = float(np.linalg.norm(delta))
    return delta / length if length > 1e-9 else np.zeros(3)


def _speed_key(item: MissionItem) -> str:
    """The limit a DO_CHANGE_SPEED sets: ground, climb or descent."""
    return {SPEED_TYPE_CLIMB: "climb", SPEED_TYPE_DESCENT: "descent"}.get(item.param1, "ground")


class AutoMission:
    def __init__(self, vehicle: FakeVehicle) -> None:
        self.vehicle = vehicle
        self.reset()

    def reset(self) -> None:
        params = self.vehicle.params
        self.hold_until: float | None = None  # simulated time a waypoint's hold ends
        self.settle_s = 0.0  # the current leg starts on its target: the profile's settle
        self.reached: int | None = None  # MISSION_ITEM_REACHED waiting to be sent
        # the last leg ended in a pass-through waypoint: a profile planning legs from rest
        # plans the next one at the speed limits in force before its DO items (showc.legs)
        self.through = False
        self.previous_leg: LegMotion | None = None  # the last waypoint leg flown
        self.after_hold = False  # the next leg starts from rest after a waypoint's hold
        self.speeds = {  # m/s, set by DO_CHANGE_SPEED: horizontal, climb and descent limits
            "ground": params["WPNAV_SPEED"] / 100,
            "climb": params["WPNAV_SPEED_UP"] / 100,
            "descent": params["WPNAV_SPEED_DN"] / 100,
        }

    def leg_kinematics(self, unit_ned: np.ndarray) -> Kinematics:
        """WPNAV's limits of a speed change along a leg: acceleration from WPNAV_ACCEL and
        WPNAV_ACCEL_Z, jerk WPNAV_JERK, snap from the jerk and ArduCopter's default attitude
        tuning (as the mission builder's arrival model assumes)."""
        params = self.vehicle.params
        up = np.array([unit_ned[0], unit_ned[1], -unit_ned[2]])
        jerk = params["WPNAV_JERK"]
        snap = 0.5 * min(
            jerk * math.pi / (2.0 * ATC_INPUT_TC_S), math.radians(ATC_ACC_R_MAX_DEG) * GRAVITY_MPS2
        )
        accel = direction_accel_limit(
            up, params["WPNAV_ACCEL"] / 100, params["WPNAV_ACCEL_Z"] / 100
        )
        return Kinematics(accel, jerk, snap, self.vehicle.profile.legs_from_rest)

    def vertical_kinematics(self) -> Kinematics:
        """The position controller's vertical limits (takeoff, landing)."""
        return Kinematics(self.vehicle.params["WPNAV_ACCEL_Z"] / 100, VERTICAL_JERK_MPS3)

    def landing_kinematics(self, speed_mps: float) -> Kinematics:
        """A descent from the hover to `speed_mps`, as ArduCopter's position controller
        shapes the demand (`showc.legs.shaped_start_lag_s`)."""
        accel = self.vehicle.params["WPNAV_ACCEL_Z"] / 100
        return shaped_start_kinematics(speed_mps, accel, VERTICAL_JERK_MPS3)

    def leg_speed(self, unit_ned: np.ndarray, speeds: dict[str, float] | None = None) -> float:
        """Along-leg speed from the horizontal, climb and descent limits (ArduCopter's rule)."""
        up = np.array([unit_ned[0], unit_ned[1], -unit_ned[2]])
        s = self.speeds if speeds is None else speeds
        return direction_speed_limit(up, s["ground"], s["climb"], s["descent"])

    def corner_speed(self, seq: int, target_ned: np.ndarray) -> float | None:
        """The speed the leg to item `seq` may carry through it into the next waypoint's leg,
        for a profile that plans legs from rest (`showc.legs.corner_speed_mps`)."""
        v = self.vehicle
        if not v.profile.legs_from_rest:
            return None
        following = next(
            (it for it in v.missions[0][seq + 1 :] if it.command != MAV_CMD_DO_CHANGE_SPEED), None
        )
        if following is None or following.command != MAV_CMD_NAV_WAYPOINT:
            return None
        delta = self.item_target(following) - target_ned
        return corner_speed_mps(float(np.linalg.norm(delta)), self.leg_kinematics(_unit(delta)))

    def start(self, now: float) -> None:
        """Entering AUTO: fly from the current item (at least item 1; 0 is home)."""
        mission = self.vehicle.mission
        mission.current_seq = max(mission.current_seq, 1)
        self.reset()  # as ArduCopter's AUTO: speeds back at WPNAV_SPEED, _UP, _DN
        self.next_item(now, advance=False)

    def arrived(self, leg: LegMotion, now: float, sim_now: float) -> None:
        """The leg of the current item ended (inside this step, leg.leftover_s before its end)."""
        v = self.vehicle
        seq = v.mission.current_seq
        item = v.missions[0][seq]
        if (
            item.command in (MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_TAKEOFF)
            and not v.profile.reached_on_completion
        ):
            v.send(mavlink.MAVLink_mission_item_reached_message(seq))  # on arrival, as PX4
        settle, self.settle_s = self.settle_s, 0.0
        if item.command == MAV_CMD_NAV_LAND and settle > 0:
            self.hold_until = sim_now - leg.leftover_s + settle  # then the descent
        elif item.command == MAV_CMD_NAV_LAND:
            v.landing_phase = "descent"
        elif item.command == MAV_CMD_NAV_WAYPOINT and (item.param1 > 0 or settle > 0):
            # the hold runs from the moment of arrival (settled), inside this step
            self.hold_until = sim_now - leg.leftover_s + settle + item.param1
        else:
            self.complete(now)

    def hold(self, now: float, dt: float, sim_now: float) -> float:
        """Hold at a waypoint; the part of this step left after the hold ended (else 0)."""
        assert self.hold_until is not None
        self.vehicle.flight.velocity_ned_mps = np.zeros(3)
        if sim_now < self.hold_until:
            return 0.0
        late = min(sim_now - self.hold_until, dt)
        self.hold_until = None
        v = self.vehicle
        item = v.missions[0][v.mission.current_seq]
        self.after_hold = item.command == MAV_CMD_NAV_WAYPOINT and item.param1 > 0
        if item.command == MAV_CMD_NAV_LAND:
            v.landing_phase = "descent"  # settled over the spot
            return late
        self.complete(now)
        return late

    def item_target(self, item: MissionItem) -> np.ndarray:
        """Mission item position in home NED (relative altitudes are above home)."""
        v = self.vehicle
        if item.frame == mavlink.MAV_FRAME_GLOBAL:
            altitude = item.z
        else:
            altitude = v.home[2] + item.z
        return geo.geodetic_to_ned(
            np.array([item.latitude_deg, item.longitude_deg, altitude]), v.home
        )

    def next_item(self, now: float, advance: bool = True) -> None:
        """Run DO items and start the next NAV item of the mission."""
        v = self.vehicle
        items, f = v.missions[0], v.flight
        if advance:
            v.mission.current_seq += 1
        before = dict(self.speeds)  # the limits a leg after a pass-through is planned at
        late: dict[str, float] = {}  # vertical speeds that reach only the next leg
        walked = 0  # DO items run since the last NAV item
        while v.mission.current_seq < len(items):
            seq = v.mission.current_seq
            item = items[seq]
            if item.command == MAV_CMD_DO_CHANGE_SPEED:
                key = _speed_key(item)
                if item.param2 > 0:
                    if walked and key != "ground" and v.profile.late_vertical_speeds:
                        late[key] = item.param2
                    else:
                        self.speeds[key] = item.param2
                walked += 1
                if v.profile.reached_on_completion:
                    self.reached = seq  # a DO item completes at once
                v.mission.current_seq += 1
                continue
            if item.command == MAV_CMD_NAV_TAKEOFF:
                target = np.array([f.position_ned_m[0], f.position_ned_m[1], -item.z])
                f.start_leg(target, self.speeds["climb"], True, self.vertical_kinematics())
            elif item.command == MAV_CMD_NAV_WAYPOINT:
                following = next(
                    (it for it in items[seq + 1 :] if it.command != MAV_CMD_DO_CHANGE_SPEED), None
                )
                stop = (
                    item.param1 > 0
                    or following is None
                    or following.command != MAV_CMD_NAV_WAYPOINT
                )
                target = self.item_target(item)
                unit = _unit(target - f.position_ned_m)
                if stop:
                    self._settle_if_there(target)
                end = None if stop else self.corner_speed(seq, target)
                kinematics = self.leg_kinematics(unit)
                speed = self.leg_speed(unit)
                cruise = speed
                plan = None
                if self.through and self.previous_leg is not None:
                    length = float(np.linalg.norm(target - f.position_ned_m))
                    planned = self.leg_speed(unit, before)
                    cruise = pass_through_cruise_mps(length, kinematics, speed, planned)
                    previous = self.previous_leg
                    plan = pass_through_plan(
                        length, kinematics, planned, previous.top_speed_mps, previous.kinematics
                    )
                profile = v.profile
                delay = (
                    start_lag_s(unit, profile.start_lag_vertical_s, profile.start_lag_horizontal_s)
                    if self.after_hold
                    else 0.0
                )
                f.start_leg(target, cruise, stop, kinematics, end, delay, plan)
                self.previous_leg = f.leg
                self.through = end is not None
                self.after_hold = False
            elif item.command == MAV_CMD_NAV_LAND:
                self.through = False
                self.after_hold = False
                target = self.item_target(item) if (item.x or item.y) else f.position_ned_m.copy()
                target[2] = f.position_ned_m[2]
                self._settle_if_there(target, v.profile.land_settle_s)
                unit = _unit(target - f.position_ned_m)
                f.start_leg(target, self.leg_speed(unit), True, self.leg_kinematics(unit))
                v.landing_phase = "approach"
            else:
                v.mission.current_seq += 1  # commands this model does not fly are skipped
                continue
            self.speeds.update(late)
            self._send_reached()
            if v.profile.mission_current_on_change:
                v.telemetry.mission_current()
            return
        self.speeds.update(late)
        self._send_reached()
        f.stop_here()  # mission done: hover (LOITER-like)

    def _settle_if_there(self, target_ned: np.ndarray, settle_s: float | None = None) -> None:
        """A stop within WPNAV_RADIUS of where the leg starts takes the profile's settle
        (`settle_s`, default the profile's waypoint settle)."""
        v = self.vehicle
        radius_m = v.params["WPNAV_RADIUS"] / 100
        distance = float(np.linalg.norm(target_ned - v.flight.position_ned_m))
        settle = v.profile.settle_s if settle_s is None else settle_s
        self.settle_s = settle if distance < radius_m else 0.0

    def complete(self, now: float) -> None:
        """The current NAV item is done (arrived, its hold over): on to the next."""
        v = self.vehicle
        if v.profile.reached_on_completion:
            self.reached = v.mission.current_seq
        self.next_item(now)

    def _send_reached(self) -> None:
        """ArduCopter queues MISSION_ITEM_REACHED with the index of the last item completed:
        of a waypoint and the DO items completed right after it, only the last is reported."""
        v = self.vehicle
        if self.reached is not None:
            v.send(mavlink.MAVLink_mission_item_reached_message(self.reached))
            self.reached = None
