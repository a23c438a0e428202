"""One fake vehicle: its link (signing, the peer it answers), its state, its telemetry streams
and its AUTO mission executor; the mission server, parameters, commands and the point mass
are its parts (`mission.py`, `params.py`, `commands.py`, `physics.py`).
"""

from __future__ import annotations

import logging
import math
import random
import socket
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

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
from showc.mavlink import mavlink
from showc.mavlink.fake.commands import Commands
from showc.mavlink.fake.faults import Faults
from showc.mavlink.fake.mission import MissionServer
from showc.mavlink.fake.params import STREAM_GROUPS, STREAM_PREFIX, Parameters, default_parameters
from showc.mavlink.fake.physics import PointMass, Setpoint
from showc.mavlink.fake.profiles import Boot, Profile
from showc.mavlink.protocol import AUTOPILOT_COMPONENT_ID
from showc.show.schema import Limits

if TYPE_CHECKING:
    from showc.mavlink.fake.fleet import FakeFleet

log = logging.getLogger(__name__)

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
POWERED_BEFORE_S = 30.0


class Streams:
    """Which telemetry messages go out how often: SET_MESSAGE_INTERVAL per message id, else the
    stream-group rate parameters (ArduPilot's MAV1_*, set by REQUEST_DATA_STREAM), else the
    profile's default (the generic profile streams from the start)."""

    def __init__(self, vehicle: FakeVehicle) -> None:
        self.vehicle = vehicle
        self.senders: dict[int, tuple[str | None, Callable[[float], None]]] = {
            mavlink.MAVLINK_MSG_ID_SYS_STATUS: ("EXT_STAT", vehicle.sys_status),
            mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: ("POSITION", vehicle.global_position),
            mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: ("POSITION", vehicle.local_position),
            mavlink.MAVLINK_MSG_ID_ATTITUDE: ("EXTRA1", vehicle.attitude),
            mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT: ("EXTRA3", vehicle.ekf_status),
            mavlink.MAVLINK_MSG_ID_HOME_POSITION: (None, vehicle.home_position),
            mavlink.MAVLINK_MSG_ID_MISSION_CURRENT: ("EXT_STAT", vehicle.mission_current),
        }
        self.reset()

    def reset(self) -> None:
        self.intervals_s: dict[int, float] = {}  # message id -> period; inf = off
        self.next_s: dict[int, float] = {}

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

    def send_now(self, message_id: int, now: float) -> None:
        self.senders[message_id][1](now)

    def tick(self, now: float) -> None:
        for message_id, (_group, send) in self.senders.items():
            period = self.period_s(message_id)
            if not math.isfinite(period):
                continue
            due = self.next_s.get(message_id, now)
            if now >= due:
                self.next_s[message_id] = max(due + period, now) if period > 0 else now
                send(now)


class FakeVehicle:
    """One simulated vehicle; driven by its FakeFleet's thread."""

    def __init__(
        self,
        fleet: FakeFleet,
        index: int,
        sock: socket.socket,
        home: tuple[float, float, float],
        limits: Limits,
        faults: Faults,
        profile: Profile,
        boot: Boot,
    ) -> None:
        self.fleet = fleet
        self.index = index
        self.system_id = index + 1
        self.port = sock.getsockname()[1]
        self.sock = sock
        self.home = home  # (latitude_deg, longitude_deg, altitude_amsl_m)
        self.limits = limits
        self.faults = faults
        self.profile = profile
        self.boot = boot  # the profile's boot timings, scaled by the fleet
        self.modes = profile.modes
        self.rng = random.Random(faults.seed * 100_003 + index)
        # whom we answer: the UDP address last heard from, or the TCP client last heard from
        self.peer: tuple[str, int] | socket.socket | None = None
        self.tcp_listener: socket.socket | None = None
        self.tcp_clients: set[socket.socket] = set()
        self.gcs = (255, 0)  # (system, component) of the ground station we last heard
        self._broadcast = False  # write() also to every TCP connection (heartbeats)
        self.mav = self._new_mav()
        self.params = Parameters(self, default_parameters(profile, self.system_id, limits))
        self.mission = MissionServer(self)
        self.commands = Commands(self)
        self.flight = PointMass(limits)
        self.streams = Streams(self)
        self.handlers: dict[str, Callable[[Any, float], None]] = {
            **self.mission.handlers(),
            **self.params.handlers(),
            **self.commands.handlers(),
        }
        self.reboots = 0
        self.rejected = 0  # hostile or malformed packets refused
        self.errors = 0  # exceptions in a handler (logged; the fleet goes on)
        # A vehicle that boots at once was powered up a while before the ground station
        # connects, as at a real field; one with boot timings boots when its fleet starts.
        self._boot(time.monotonic() - (POWERED_BEFORE_S if boot == Boot() else 0.0))

    # --- state ---------------------------------------------------------------------------
    def _new_mav(self) -> Any:
        mav = mavlink.MAVLink(self, srcSystem=self.system_id, srcComponent=AUTOPILOT_COMPONENT_ID)
        mav.robust_parsing = True
        if self.faults.signing_key is not None:
            mav.signing.secret_key = self.faults.signing_key
            mav.signing.sign_outgoing = True
            mav.signing.allow_unsigned_callback = lambda _mav, _msg_id: False
            mav.signing.timestamp = int((time.time() - 1420070400) * 1e5)
            mav.signing.link_id = 0
        return mav

    def _boot(self, now: float) -> None:
        self.boot_time = now
        self.rebooting_until = 0.0
        self.armed = False
        self.mode = self.modes["STABILIZE"]
        self.flight.reset()
        self.mission.reset()
        self.streams.reset()
        self.hold_until: float | None = None
        self.speeds = {
            "ground": self.params["WPNAV_SPEED"] / 100,
            "climb": self.params["WPNAV_SPEED_UP"] / 100,
            "descent": self.params["LAND_SPEED"] / 100,
        }
        self.landing_phase: str | None = None
        self.setpoint_stamp: tuple[int, float] | None = (
            None  # (time_boot_ms, received): fly's clock
        )
        self._reached: int | None = None  # MISSION_ITEM_REACHED waiting to be sent
        self.next_heartbeat = now

    def position_ready(self, now: float) -> bool:
        return now - self.boot_time >= self.boot.position_s

    def home_ready(self, now: float) -> bool:
        return now - self.boot_time >= self.boot.home_s

    # Delegations kept for the tests and tools that read a vehicle's state directly.
    @property
    def missions(self) -> dict[int, list[MissionItem]]:
        return self.mission.missions

    @property
    def upload(self) -> Any:
        return self.mission.upload

    @property
    def current_seq(self) -> int:
        return self.mission.current_seq

    @property
    def no_space_fired(self) -> bool:
        return self.mission.no_space_fired

    @property
    def reboot_fired(self) -> bool:
        return self.mission.reboot_fired

    @property
    def uploads_completed(self) -> int:
        return self.mission.uploads_completed

    @property
    def position_ned_m(self) -> np.ndarray:
        return self.flight.position_ned_m

    @property
    def velocity_ned_mps(self) -> np.ndarray:
        return self.flight.velocity_ned_mps

    @property
    def yaw_rad(self) -> float:
        return self.flight.yaw_rad

    @property
    def guided_target(self) -> Setpoint | None:
        return self.flight.setpoint

    def mission_items(self, mission_type: int = 0) -> tuple[MissionItem, ...]:
        return tuple(self.mission.missions[mission_type])

    @property
    def mode_name(self) -> str:
        return next((n for n, v in self.modes.items() if v == self.mode), str(self.mode))

    @property
    def on_ground(self) -> bool:
        return self.flight.on_ground

    def time_boot_ms(self, now: float) -> int:
        return int((now - self.boot_time) * 1000) & 0xFFFFFFFF

    # --- link ----------------------------------------------------------------------------
    def write(self, data: bytes) -> None:
        """pymavlink's MAVLink object writes packed messages here; apply the faults, then send."""
        if self.rebooting(time.monotonic()):
            return
        if self._broadcast:
            # every TCP connection is a link of its own, as a serial port: heartbeats (signed
            # when the vehicle signs) go out on each, whoever the peer is
            for client in self.tcp_clients - {self.peer}:
                try:
                    client.send(bytes(data))
                except OSError:
                    pass
        if self.peer is None:
            return
        if isinstance(self.peer, socket.socket):
            try:
                self.peer.send(bytes(data))  # a reliable stream: the datagram faults do not apply
            except OSError:
                pass  # buffer full or client gone; a real autopilot drops it too
            return
        self.fleet.emit(self, bytes(data))

    def send(self, msg: Any) -> None:
        self.mav.send(msg)

    def rebooting(self, now: float) -> bool:
        return now < self.rebooting_until

    def receive(
        self, data: bytes, now: float, sender: tuple[str, int] | socket.socket | None = None
    ) -> bool:
        """Parse and handle a datagram (or a stream chunk); True if it held a valid message.

        The sender becomes the peer only after a message of it passed the parser, signature
        check included: an unsigned or wrongly signed packet cannot redirect our replies.
        """
        if self.rebooting(now):
            return False
        try:
            messages = self.mav.parse_buffer(data) or []
        except Exception:  # pymavlink raises many kinds on garbage
            self.rejected += 1
            messages = []
        if not isinstance(sender, socket.socket):
            self._end_datagram()
        valid = False
        for msg in messages:
            if msg.get_type() == "BAD_DATA":
                self.rejected += 1  # includes unsigned or wrongly signed messages when signing
                continue
            if not valid and sender is not None:
                self.peer = sender
            valid = True
            self.handle(msg, now)
        return valid

    def _end_datagram(self) -> None:
        """A datagram holds whole messages: what is left of it is garbage, not the start of the
        next one (parsed as a stream, one bad datagram would swallow the good ones after it)."""
        mav = self.mav
        if len(mav.buf) - mav.buf_index:
            self.rejected += 1
        mav.buf = bytearray()
        mav.buf_index = 0
        mav.expected_length = mavlink.HEADER_LEN_V1 + 2
        mav.have_prefix_error = False

    # --- messages ------------------------------------------------------------------------
    def handle(self, msg: Any, now: float) -> None:
        kind = msg.get_type()
        if getattr(msg, "target_system", 0) not in (0, self.system_id):
            return
        self.gcs = (msg.get_srcSystem(), msg.get_srcComponent())  # whom to address answers to
        handler = self.handlers.get(kind)
        if handler is None:
            return
        try:
            handler(msg, now)
        except Exception:  # one bad packet must never stop this vehicle or the fleet
            self.errors += 1
            log.exception("fake vehicle %d: %s handler failed", self.system_id, kind)
            if kind in ("COMMAND_LONG", "COMMAND_INT"):
                self.send(
                    mavlink.MAVLink_command_ack_message(msg.command, mavlink.MAV_RESULT_FAILED)
                )

    def statustext(self, severity: int, text: str) -> None:
        self.send(mavlink.MAVLink_statustext_message(severity, text.encode()[:50]))

    def change_mode(self, mode: int, now: float) -> bool:
        if mode not in self.modes.values():
            return False
        if mode == self.modes["AUTO"] and (not self.armed or len(self.missions[0]) < 2):
            return False
        self.mode = mode
        self.hold_until = None
        self.landing_phase = None
        self.flight.stop_here()
        if mode in (self.modes[name] for name in self.profile.hold_modes):
            self._brake_point()
        if mode == self.modes["AUTO"]:
            self.mission.current_seq = max(self.mission.current_seq, 1)
            self._next_auto_item(now, advance=False)
        elif mode == self.modes["LAND"]:
            self.landing_phase = "descent"
        return True

    def _brake_point(self) -> None:
        """Brake in a straight line at the acceleration limit, then hold where it stopped."""
        f, v = self.flight, self.flight.velocity_ned_mps
        speed = float(np.linalg.norm(v))
        if speed > 1e-3:
            stop = f.position_ned_m + v / speed * (speed * speed / (2 * self.limits.max_accel_mps2))
            f.start_leg(stop, speed, stop=True)

    # --- periodic messages ---------------------------------------------------------------
    def heartbeat(self) -> None:
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        if self.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        if self.mode in (self.modes["AUTO"], self.modes["GUIDED"]):
            base |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED | mavlink.MAV_MODE_FLAG_AUTO_ENABLED
        state = mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY
        self.send(
            mavlink.MAVLink_heartbeat_message(
                mavlink.MAV_TYPE_QUADROTOR, self.profile.autopilot, base, self.mode, state, 3
            )
        )

    def autopilot_version(self) -> None:
        self.send(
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
                self.system_id,
            )
        )

    def home_position(self, now: float) -> None:
        if not self.home_ready(now):
            return  # ArduCopter has no home until its GPS and EKF have one
        lat, lon, alt = self.home
        self.send(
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
        p, v = self.flight.position_ned_m, self.flight.velocity_ned_mps
        lat, lon, alt = geo.ned_to_geodetic(p, self.home)
        heading = int(math.degrees(self.flight.yaw_rad) % 360 * 100)
        self.send(
            mavlink.MAVLink_global_position_int_message(
                self.time_boot_ms(now),
                round(float(lat) * 1e7),
                round(float(lon) * 1e7),
                round(float(alt) * 1000),
                round(-p[2] * 1000),
                round(v[0] * 100),
                round(v[1] * 100),
                round(v[2] * 100),
                heading,
            )
        )

    def local_position(self, now: float) -> None:
        p, v = self.flight.position_ned_m, self.flight.velocity_ned_mps
        self.send(
            mavlink.MAVLink_local_position_ned_message(
                self.time_boot_ms(now), p[0], p[1], p[2], v[0], v[1], v[2]
            )
        )

    def attitude(self, now: float) -> None:
        self.send(
            mavlink.MAVLink_attitude_message(
                self.time_boot_ms(now), 0.0, 0.0, self.flight.yaw_rad, 0.0, 0.0, 0.0
            )
        )

    def sensors(self, now: float) -> tuple[int, int, int]:
        if not self.profile.arming_checks:
            return SENSORS_GENERIC
        if not self.home_ready(now):
            return SENSORS_BOOTING
        return SENSORS_READY if self.position_ready(now) else SENSORS_NO_POSITION

    def sys_status(self, now: float) -> None:
        present, enabled, health = self.sensors(now)
        self.send(
            mavlink.MAVLink_sys_status_message(
                present, enabled, health, 100, 12600, 500, 90, 0, 0, 0, 0, 0, 0
            )
        )

    def ekf_status(self, now: float) -> None:
        flags = EKF_FLAGS_READY if self.position_ready(now) else EKF_FLAGS_BOOTING
        self.send(mavlink.MAVLink_ekf_status_report_message(flags, 0.1, 0.1, 0.1, 0.1, 0.0))

    def mission_current(self, now: float | None = None) -> None:
        self.send(mavlink.MAVLink_mission_current_message(self.mission.current_seq))

    def tick(self, now: float, dt: float, sim_now: float) -> None:
        """now: wall clock (protocol timeouts); dt, sim_now: simulated time (flight)."""
        if self.rebooting(now):
            return
        if self.rebooting_until and now >= self.rebooting_until:
            self.rebooting_until = 0.0
        self.mission.tick(now)
        self._physics(now, dt, sim_now)
        if now >= self.next_heartbeat and (self.peer is not None or self.tcp_clients):
            self.next_heartbeat = now + 1.0
            self._broadcast = True
            try:
                self.heartbeat()
            finally:
                self._broadcast = False
        if self.peer is None:
            return
        self.streams.tick(now)

    def reboot(self, now: float) -> None:
        """Lose everything volatile; the stored missions survive (they are in 'flash')."""
        self.reboots += 1
        self._boot(now)
        self.rebooting_until = now + self.faults.reboot_s
        self.mav = self._new_mav()

    # --- AUTO ----------------------------------------------------------------------------
    def _item_target(self, item: MissionItem) -> np.ndarray:
        """Mission item position in home NED (relative altitudes are above home)."""
        if item.frame == mavlink.MAV_FRAME_GLOBAL:
            altitude = item.z
        else:
            altitude = self.home[2] + item.z
        return geo.geodetic_to_ned(
            np.array([item.latitude_deg, item.longitude_deg, altitude]), self.home
        )

    def _next_auto_item(self, now: float, advance: bool = True) -> None:
        """Run DO items and start the next NAV item of the mission."""
        items, f = self.missions[0], self.flight
        if advance:
            self.mission.current_seq += 1
        while self.mission.current_seq < len(items):
            seq = self.mission.current_seq
            item = items[seq]
            if item.command == MAV_CMD_DO_CHANGE_SPEED:
                key = {SPEED_TYPE_CLIMB: "climb", SPEED_TYPE_DESCENT: "descent"}.get(
                    item.param1, "ground"
                )
                if item.param2 > 0:
                    self.speeds[key] = item.param2
                if self.profile.reached_on_completion:
                    self._reached = seq  # a DO item completes at once
                self.mission.current_seq += 1
                continue
            if item.command == MAV_CMD_NAV_TAKEOFF:
                target = np.array([f.position_ned_m[0], f.position_ned_m[1], -item.z])
                f.start_leg(target, self.speeds["climb"], stop=True)
            elif item.command == MAV_CMD_NAV_WAYPOINT:
                following = next(
                    (it for it in items[seq + 1 :] if it.command != MAV_CMD_DO_CHANGE_SPEED), None
                )
                stop = (
                    item.param1 > 0
                    or following is None
                    or following.command != MAV_CMD_NAV_WAYPOINT
                )
                f.start_leg(self._item_target(item), self.speeds["ground"], stop)
            elif item.command == MAV_CMD_NAV_LAND:
                target = self._item_target(item) if (item.x or item.y) else f.position_ned_m.copy()
                target[2] = f.position_ned_m[2]
                f.start_leg(target, self.speeds["ground"], stop=True)
                self.landing_phase = "approach"
            else:
                self.mission.current_seq += 1  # commands this model does not fly are skipped
                continue
            self._send_reached()
            if self.profile.mission_current_on_change:
                self.mission_current()
            return
        self._send_reached()
        f.stop_here()  # mission done: hover (LOITER-like)

    def _complete(self, now: float) -> None:
        """The current NAV item is done (arrived, its hold over): on to the next."""
        if self.profile.reached_on_completion:
            self._reached = self.mission.current_seq
        self._next_auto_item(now)

    def _send_reached(self) -> None:
        """ArduCopter queues MISSION_ITEM_REACHED with the index of the last item completed:
        of a waypoint and the DO items completed right after it, only the last is reported."""
        if self._reached is not None:
            self.send(mavlink.MAVLink_mission_item_reached_message(self._reached))
            self._reached = None

    def _physics(self, now: float, dt: float, sim_now: float, depth: int = 0) -> None:
        f = self.flight
        if not self.armed:
            f.velocity_ned_mps = np.zeros(3)
            return
        if self.landing_phase == "descent":
            self._descend(dt)
            return
        if f.leg is not None:
            leg = f.step_leg(dt)
            if leg is not None and self.mode == self.modes["AUTO"]:
                seq = self.mission.current_seq
                item = self.missions[0][seq]
                if item.command == MAV_CMD_NAV_WAYPOINT and not self.profile.reached_on_completion:
                    self.send(mavlink.MAVLink_mission_item_reached_message(seq))  # on arrival
                if item.command == MAV_CMD_NAV_LAND:
                    self.landing_phase = "descent"
                elif item.command == MAV_CMD_NAV_WAYPOINT and item.param1 > 0:
                    # the hold runs from the moment of arrival, inside this step
                    self.hold_until = sim_now - leg.leftover_s + item.param1
                else:
                    self._complete(now)
                if leg.leftover_s > 1e-9 and depth < 8:
                    # the rest of this step belongs to what comes next
                    self._physics(now, leg.leftover_s, sim_now, depth + 1)
            return
        if self.hold_until is not None:
            f.velocity_ned_mps = np.zeros(3)
            if sim_now >= self.hold_until:
                late = min(sim_now - self.hold_until, dt)  # the hold ended inside this step
                self.hold_until = None
                self._complete(now)
                if late > 1e-9 and depth < 8:
                    self._physics(now, late, sim_now, depth + 1)
            return
        if self.mode == self.modes["GUIDED"] and f.setpoint is not None:
            f.track(now, dt)
            return
        if self.mode == self.modes["LOITER"] and self.profile.arming_checks and not f.on_ground:
            # ArduCopter's LOITER with no RC input (SITL): throttle low, so it descends and lands
            self.landing_phase = "descent"
            self._descend(dt)
            return
        f.hold(dt)

    def _descend(self, dt: float) -> None:
        f = self.flight
        down = (
            self.speeds["descent"]
            if self.mode == self.modes["AUTO"]
            else self.params["LAND_SPEED"] / 100
        )
        if f.leg is None:  # straight down to the ground, the same speed model as legs
            f.start_leg(np.array([f.position_ned_m[0], f.position_ned_m[1], 0.0]), down, True)
        if f.step_leg(dt) is not None:
            f.position_ned_m[2] = 0.0
            f.velocity_ned_mps = np.zeros(3)
            self.armed = False  # landed: ArduCopter disarms on its own
            self.landing_phase = None
