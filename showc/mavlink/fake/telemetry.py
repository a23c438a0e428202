"""The fake vehicles' messages and telemetry streams.

Which message goes out how often: SET_MESSAGE_INTERVAL per message id, else the stream-group
rate parameters (ArduPilot's MAV1_*, which REQUEST_DATA_STREAM sets), else the profile's
default (the ardupilot profile streams nothing unasked, the generic one position, attitude,
status and home from the start). Sensor bits and EKF flags follow the vehicle's boot, with
the values ArduCopter SITL reported (see the package docstring).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

from showc import geo
from showc.mavlink import mavlink
from showc.mavlink.fake.params import STREAM_GROUPS, STREAM_PREFIX
from showc.mavlink.tilt import attitude_for_thrust

if TYPE_CHECKING:
    from showc.mavlink.fake.vehicle import FakeVehicle

CAPABILITIES = (
    mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
)
PREARM_CHECK = mavlink.MAV_SYS_STATUS_PREARM_CHECK
# SYS_STATUS sensor bits (present, enabled, healthy) as ArduCopter SITL reports them
SENSORS_BOOTING = (0x5371FC2F, 0x52419C2F, 0x47519C2F)  # just after home is set
SENSORS_NO_POSITION = (0x5371FC2F, 0x5361FC2F, 0x4771FC2F)  # until the EKF has a position
SENSORS_READY = (0x5371FC2F, 0x5361FC2F, 0x5771FC2F)  # pre-arm checks pass
SENSORS_GENERIC = (0x3FFFFF | PREARM_CHECK,) * 3
EKF_FLAGS_BOOTING = 0xA7  # attitude, velocity, vertical position, no horizontal position
EKF_FLAGS_READY = 0x33F
RECHECK_S = 0.25  # how often the stream rates are re-read (a PARAM_SET of MAV1_* included)


class Telemetry:
    """The vehicle's messages (HEARTBEAT, AUTOPILOT_VERSION, the telemetry) and which of them
    go out how often: SET_MESSAGE_INTERVAL per message id, else the
    stream-group rate parameters (ArduPilot's MAV1_*, set by REQUEST_DATA_STREAM), else the
    profile's default (the generic profile streams from the start)."""

    def __init__(self, vehicle: FakeVehicle) -> None:
        self.vehicle = vehicle
        self.senders: dict[int, tuple[str | None, Callable[[float], None]]] = {
            mavlink.MAVLINK_MSG_ID_SYS_STATUS: ("EXT_STAT", self.sys_status),
            mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: ("POSITION", self.global_position),
            mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: ("POSITION", self.local_position),
            mavlink.MAVLINK_MSG_ID_ATTITUDE: ("EXTRA1", self.attitude),
            mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT: ("EXTRA3", self.ekf_status),
            mavlink.MAVLINK_MSG_ID_HOME_POSITION: (None, self.home_position),
            mavlink.MAVLINK_MSG_ID_MISSION_CURRENT: ("EXT_STAT", self.mission_current),
        }
        self.reset()

    def reset(self) -> None:
        self.intervals_s: dict[int, float] = {}  # message id -> period; inf = off
        self.next_s: dict[int, float] = {}
        self._periods: dict[int, float] = {}  # the streaming ones, re-read every RECHECK_S
        self._recheck_s = -math.inf

    def default_period_s(self, message_id: int) -> float:
        v = self.vehicle
        group = self.senders[message_id][0]
        if v.profile.telemetry_by_default:
            if message_id == mavlink.MAVLINK_MSG_ID_HOME_POSITION:
                return 1.0
            if message_id in (
                mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT,
                mavlink.MAVLINK_MSG_ID_MISSION_CURRENT,
            ):
                return math.inf
            return 1.0 / v.fleet.telemetry_hz
        rate = v.params.get(STREAM_PREFIX + group, 0.0) if group else 0.0
        return 1.0 / rate if rate > 0 else math.inf

    def period_s(self, message_id: int) -> float:
        if message_id in self.intervals_s:
            return self.intervals_s[message_id]
        return self.default_period_s(message_id)

    def set_interval(self, message_id: int, interval_us: float, now: float) -> bool:
        """SET_MESSAGE_INTERVAL: > 0 microseconds, -1 off, 0 back to the default."""
        if message_id not in self.senders:
            return False
        if interval_us == 0:
            self.intervals_s.pop(message_id, None)
        elif interval_us < 0:
            self.intervals_s[message_id] = math.inf
        else:
            self.intervals_s[message_id] = interval_us / 1e6
        self.next_s[message_id] = now
        self._recheck_s = -math.inf  # at once
        return True

    def request_data_stream(self, stream_id: int, rate_hz: int, start: bool) -> None:
        """REQUEST_DATA_STREAM sets the stream-group rates (all groups for stream 0)."""
        v = self.vehicle
        groups = (
            list(STREAM_GROUPS.values())
            if stream_id == mavlink.MAV_DATA_STREAM_ALL
            else [STREAM_GROUPS[stream_id]]
            if stream_id in STREAM_GROUPS
            else []
        )
        for group in groups:
            if STREAM_PREFIX + group in v.params:
                v.params[STREAM_PREFIX + group] = float(rate_hz if start else 0)
        self._recheck_s = -math.inf

    def send_now(self, message_id: int, now: float) -> None:
        self.senders[message_id][1](now)

    def tick(self, now: float) -> None:
        if now >= self._recheck_s:  # rates change by parameter too (MAV1_*): re-read them
            self._recheck_s = now + RECHECK_S
            self._periods = {m: p for m in self.senders if math.isfinite(p := self.period_s(m))}
        for message_id, period in self._periods.items():
            due = self.next_s.get(message_id, now)
            if now >= due:
                self.next_s[message_id] = max(due + period, now) if period > 0 else now
                self.senders[message_id][1](now)

    # --- the messages --------------------------------------------------------------------
    def heartbeat(self) -> None:
        v = self.vehicle
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        if v.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        if v.mode in (v.modes["AUTO"], v.modes["GUIDED"]):
            base |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED | mavlink.MAV_MODE_FLAG_AUTO_ENABLED
        state = mavlink.MAV_STATE_ACTIVE if v.armed else mavlink.MAV_STATE_STANDBY
        v.send(
            mavlink.MAVLink_heartbeat_message(
                mavlink.MAV_TYPE_QUADROTOR, v.profile.autopilot, base, v.mode, state, 3
            )
        )

    def autopilot_version(self) -> None:
        v = self.vehicle
        v.send(
            mavlink.MAVLink_autopilot_version_message(
                CAPABILITIES,
                0x04070000,
                0,
                0,
                0,
                bytes(8),
                bytes(8),
                bytes(8),
                0,
                0,
                v.system_id,
            )
        )

    def home_position(self, now: float) -> None:
        v = self.vehicle
        if not v.home_ready(now):
            return  # ArduCopter has no home until its GPS and EKF have one
        lat, lon, alt = v.home
        v.send(
            mavlink.MAVLink_home_position_message(
                round(lat * 1e7),
                round(lon * 1e7),
                round(alt * 1000),
                0.0,
                0.0,
                0.0,
                [1.0, 0.0, 0.0, 0.0],
                0.0,
                0.0,
                0.0,
                int(now * 1e6),
            )
        )

    def global_position(self, now: float) -> None:
        v = self.vehicle
        p, vel = v.flight.position_ned_m, v.flight.velocity_ned_mps
        lat, lon, alt = geo.ned_to_geodetic(p, v.home)
        heading = int(math.degrees(v.flight.yaw_rad) % 360 * 100)
        v.send(
            mavlink.MAVLink_global_position_int_message(
                v.time_boot_ms(now),
                round(float(lat) * 1e7),
                round(float(lon) * 1e7),
                round(float(alt) * 1000),
                round(-p[2] * 1000),
                round(vel[0] * 100),
                round(vel[1] * 100),
                round(vel[2] * 100),
                heading,
            )
        )

    def local_position(self, now: float) -> None:
        v = self.vehicle
        p, vel = v.flight.position_ned_m, v.flight.velocity_ned_mps
        v.send(
            mavlink.MAVLink_local_position_ned_message(
                v.time_boot_ms(now), p[0], p[1], p[2], vel[0], vel[1], vel[2]
            )
        )

    def attitude(self, now: float) -> None:
        """Level, or in wind the tilt of the airframe's thrust (ArduCopter leans into the
        wind it holds against)."""
        v = self.vehicle
        roll = pitch = 0.0
        airframe = v.flight.airframe
        if airframe is not None and not v.flight.on_ground:
            thrust_ned = geo.enu_to_ned(airframe.thrust_enu_mps2)
            roll, pitch = attitude_for_thrust(thrust_ned, v.flight.yaw_rad)
        v.send(
            mavlink.MAVLink_attitude_message(
                v.time_boot_ms(now), roll, pitch, v.flight.yaw_rad, 0.0, 0.0, 0.0
            )
        )

    def sensors(self, now: float) -> tuple[int, int, int]:
        v = self.vehicle
        if not v.profile.arming_checks:
            return SENSORS_GENERIC
        if not v.home_ready(now):
            return SENSORS_BOOTING
        return SENSORS_READY if v.position_ready(now) else SENSORS_NO_POSITION

    def sys_status(self, now: float) -> None:
        v = self.vehicle
        present, enabled, health = self.sensors(now)
        v.send(
            mavlink.MAVLink_sys_status_message(
                present, enabled, health, 100, 12600, 500, 90, 0, 0, 0, 0, 0, 0
            )
        )

    def ekf_status(self, now: float) -> None:
        v = self.vehicle
        flags = EKF_FLAGS_READY if v.position_ready(now) else EKF_FLAGS_BOOTING
        v.send(mavlink.MAVLink_ekf_status_report_message(flags, 0.1, 0.1, 0.1, 0.1, 0.0))

    def mission_current(self, now: float | None = None) -> None:
        v = self.vehicle
        v.send(mavlink.MAVLink_mission_current_message(v.mission.current_seq))
