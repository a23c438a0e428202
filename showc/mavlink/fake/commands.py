"""The fake vehicles' commands: COMMAND_LONG / COMMAND_INT, modes, GUIDED setpoints, streams.

Every command reads only the parameters it names; a command whose parameters are not finite
numbers is refused (MAV_RESULT_DENIED) before anything acts on them, and a setpoint with a
non-finite field it uses is ignored, so one hostile packet changes nothing.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from showc.mavlink import mavlink
from showc.mavlink.fake.physics import Setpoint

if TYPE_CHECKING:
    from showc.mavlink.fake.vehicle import FakeVehicle

FORCE_DISARM = 21196  # COMPONENT_ARM_DISARM param2: disarm even in flight
NEED_POSITION = "Arm: Need Position Estimate"  # ArduCopter's pre-arm reason while booting

Result = tuple[int, Callable[[], None] | None]  # MAV_RESULT, then what follows the ACK


class Commands:
    def __init__(self, vehicle: FakeVehicle) -> None:
        self.vehicle = vehicle
        # command -> (handler, the parameter slots it reads: 1-7)
        self.table: dict[int, tuple[Callable[[list[float], float], Result], tuple[int, ...]]] = {
            mavlink.MAV_CMD_COMPONENT_ARM_DISARM: (self.arm_disarm, (1, 2)),
            mavlink.MAV_CMD_NAV_TAKEOFF: (self.takeoff, (7,)),
            mavlink.MAV_CMD_DO_SET_MODE: (self.set_mode, (2,)),
            mavlink.MAV_CMD_MISSION_START: (self.mission_start, ()),
            mavlink.MAV_CMD_NAV_LAND: (self.land, ()),
            mavlink.MAV_CMD_REQUEST_MESSAGE: (self.request_message, (1,)),
            mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: (self.capabilities, ()),
            mavlink.MAV_CMD_GET_HOME_POSITION: (self.home_position, ()),
            mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: (self.message_interval, (1, 2)),
        }

    def handlers(self) -> dict[str, Any]:
        return {
            "COMMAND_LONG": self.on_command,
            "COMMAND_INT": self.on_command,
            "SET_MODE": self.on_set_mode,
            "SET_POSITION_TARGET_LOCAL_NED": self.on_setpoint,
            "REQUEST_DATA_STREAM": self.on_request_data_stream,
        }

    # --- dispatch ------------------------------------------------------------------------
    def on_command(self, msg: Any, now: float) -> None:
        command = int(msg.command)
        p = [
            float(msg.param1),
            float(msg.param2),
            float(msg.param3),
            float(msg.param4),
            float(msg.x if msg.get_type() == "COMMAND_INT" else msg.param5),
            float(msg.y if msg.get_type() == "COMMAND_INT" else msg.param6),
            float(msg.z if msg.get_type() == "COMMAND_INT" else msg.param7),
        ]
        then = None
        entry = self.table.get(command)
        if entry is None:
            result = mavlink.MAV_RESULT_UNSUPPORTED
        elif not all(math.isfinite(p[slot - 1]) for slot in entry[1]):
            result = mavlink.MAV_RESULT_DENIED  # NaN or inf where a number is needed
            self.vehicle.rejected += 1
        else:
            result, then = entry[0](p, now)
        self.vehicle.send(mavlink.MAVLink_command_ack_message(command, result))
        if then is not None:
            then()  # the requested message follows its acknowledgement

    def on_set_mode(self, msg: Any, now: float) -> None:
        self.vehicle.change_mode(int(msg.custom_mode), now)

    def on_setpoint(self, msg: Any, now: float) -> None:
        v = self.vehicle
        if msg.coordinate_frame != mavlink.MAV_FRAME_LOCAL_NED or v.mode != v.modes["GUIDED"]:
            return  # ArduCopter follows setpoints in GUIDED only
        setpoint = Setpoint(
            np.array([msg.x, msg.y, msg.z], dtype=float),
            np.array([msg.vx, msg.vy, msg.vz], dtype=float),
            np.array([msg.afx, msg.afy, msg.afz], dtype=float),
            int(msg.type_mask),
            now,
        )
        use_yaw = not msg.type_mask & 0x400
        if not setpoint.finite() or (use_yaw and not math.isfinite(msg.yaw)):
            v.rejected += 1  # ignored: the vehicle keeps its last good setpoint
            return
        v.flight.setpoint = setpoint
        v.setpoint_stamp = (int(msg.time_boot_ms), now)  # fly's show clock, for --record
        if use_yaw:
            v.flight.yaw_rad = float(msg.yaw)

    def on_request_data_stream(self, msg: Any, now: float) -> None:
        self.vehicle.telemetry.request_data_stream(
            int(msg.req_stream_id), int(msg.req_message_rate), bool(msg.start_stop)
        )

    # --- commands --------------------------------------------------------------------------
    def arm_disarm(self, p: list[float], now: float) -> Result:
        v = self.vehicle
        if p[0] >= 0.5:
            if v.mode == v.modes["AUTO"]:
                return mavlink.MAV_RESULT_DENIED, None  # ArduCopter will not arm in AUTO
            if v.profile.arming_checks and not v.position_ready(now):
                v.statustext(mavlink.MAV_SEVERITY_CRITICAL, NEED_POSITION)
                return mavlink.MAV_RESULT_FAILED, None
            if not v.armed and v.profile.arming_checks:
                v.statustext(mavlink.MAV_SEVERITY_INFO, "Arming motors")
            v.armed = True
            return mavlink.MAV_RESULT_ACCEPTED, None
        if v.flight.on_ground or int(p[1]) == FORCE_DISARM:
            v.armed = False
            return mavlink.MAV_RESULT_ACCEPTED, None
        return mavlink.MAV_RESULT_DENIED, None

    def takeoff(self, p: list[float], now: float) -> Result:
        v = self.vehicle
        altitude = p[6]
        if not v.armed or v.mode != v.modes["GUIDED"] or altitude <= 0:
            return mavlink.MAV_RESULT_DENIED, None
        f = v.flight
        f.setpoint = None
        f.start_leg(
            np.array([f.position_ned_m[0], f.position_ned_m[1], -altitude]),
            v.params["WPNAV_SPEED_UP"] / 100,
            stop=True,
        )
        return mavlink.MAV_RESULT_ACCEPTED, None

    def set_mode(self, p: list[float], now: float) -> Result:
        ok = self.vehicle.change_mode(int(p[1]), now)
        return (mavlink.MAV_RESULT_ACCEPTED if ok else mavlink.MAV_RESULT_DENIED), None

    def mission_start(self, p: list[float], now: float) -> Result:
        v = self.vehicle
        if not v.armed or len(v.mission.missions[0]) < 2:
            return mavlink.MAV_RESULT_DENIED, None
        v.mission.current_seq = 1
        v.change_mode(v.modes["AUTO"], now)
        return mavlink.MAV_RESULT_ACCEPTED, None

    def land(self, p: list[float], now: float) -> Result:
        self.vehicle.change_mode(self.vehicle.modes["LAND"], now)
        return mavlink.MAV_RESULT_ACCEPTED, None

    def request_message(self, p: list[float], now: float) -> Result:
        message_id = int(p[0])
        if message_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return self.capabilities(p, now)
        if message_id == mavlink.MAVLINK_MSG_ID_HOME_POSITION:
            return self.home_position(p, now)
        streams = self.vehicle.telemetry
        if message_id in streams.senders:
            return mavlink.MAV_RESULT_ACCEPTED, lambda: streams.send_now(message_id, now)
        return mavlink.MAV_RESULT_UNSUPPORTED, None

    def capabilities(self, p: list[float], now: float) -> Result:
        return mavlink.MAV_RESULT_ACCEPTED, self.vehicle.telemetry.autopilot_version

    def home_position(self, p: list[float], now: float) -> Result:
        # ArduCopter acknowledges the request while booting and sends nothing until home is set
        v = self.vehicle
        return mavlink.MAV_RESULT_ACCEPTED, lambda: v.telemetry.send_now(
            mavlink.MAVLINK_MSG_ID_HOME_POSITION, now
        )

    def message_interval(self, p: list[float], now: float) -> Result:
        ok = self.vehicle.telemetry.set_interval(int(p[0]), p[1], now)
        return (mavlink.MAV_RESULT_ACCEPTED if ok else mavlink.MAV_RESULT_FAILED), None
