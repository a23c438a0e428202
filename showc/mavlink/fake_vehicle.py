"""A fleet of simulated ArduCopter-like vehicles speaking MAVLink 2 on loopback UDP.

Vehicle i listens on udpin 127.0.0.1:(base_port + i) with system id i + 1 (and, given
tcp_base_port, on TCP 127.0.0.1:(tcp_base_port + i)) and answers the peer it last heard from.
Base port 0 binds free ports (see `ports`, `tcp_ports`). One thread serves the whole fleet: a selector over every socket,
a heap of delayed datagrams (latency, reordering) and a 50 Hz tick for the point-mass
physics, timeouts and 10 Hz telemetry. Usable from Python:

    with FakeFleet(count=16, base_port=20000) as fleet:
        ...  # fleet.vehicles[i].mission_items(), .position_ned_m, .mode, ...

Flight model (shared with the arrival-time model of `showc.emit.missions`): a point mass
whose speed changes at the fleet's acceleration limit. AUTO flies each leg straight at the
last DO_CHANGE_SPEED (speed along the leg), stops at holds and before non-waypoint items;
GUIDED tracks SET_POSITION_TARGET_LOCAL_NED position + velocity + acceleration with a PD law
on top of the acceleration feed-forward. Local NED is the NED frame of the vehicle's home.
"""

from __future__ import annotations

import heapq
import itertools
import math
import random
import selectors
import socket
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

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
from showc.errors import LinkError
from showc.legs import direction_speed_limit
from showc.mavlink import mavlink
from showc.mavlink.protocol import (
    AUTOPILOT_COMPONENT_ID,
    COPTER_MODES,
    ITEM_TIMEOUT_S,
    MAX_RETRIES,
    item_from_message,
    item_message,
)
from showc.mavlink.recording import FleetRecorder
from showc.show.schema import Limits as FleetLimits

TICK_S = 0.02
DEFAULT_ORIGIN = (47.397742, 8.545594, 488.0)
POSITION_GAIN = 4.0  # 1/s^2: with the velocity gain, a critically damped 2 rad/s loop
VELOCITY_GAIN = 4.0  # 1/s
GUIDED_STALE_S = 0.5
POWERED_BEFORE_S = 30.0  # a setpoint older than this is held, not extrapolated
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


@dataclass(frozen=True)
class Faults:
    """What a vehicle does wrong on purpose. Probabilities apply to each datagram, both ways."""

    loss: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0  # held back 20-60 ms, so later datagrams overtake it
    latency_s: float = 0.0
    no_space_after: int | None = None  # answer NO_SPACE once an upload has delivered K items
    reboot_after: int | None = None  # reboot (once) when an upload has delivered K items
    reboot_s: float = 1.0  # silent while rebooting
    signing_key: bytes | None = None  # require MAVLink 2 signing with this key
    legacy_requests: bool = False  # request items with MISSION_REQUEST, as ArduPilot does
    home_at_seq0: bool = False  # store its own home as item 0 of a mission, as ArduPilot does
    seed: int = 0


@dataclass(frozen=True)
class Limits:
    """The point mass's limits (defaults: the paper scenario's fleet)."""

    max_speed_xy_mps: float = 8.0
    max_speed_up_mps: float = 3.0
    max_speed_down_mps: float = 2.0
    max_accel_mps2: float = 6.0

    @classmethod
    def of_show(cls, limits: FleetLimits) -> Limits:
        """From a compiled show's fleet limits."""
        return cls(
            limits.max_speed_xy_mps,
            limits.max_speed_up_mps,
            limits.max_speed_down_mps,
            limits.max_accel_mps2,
        )


@dataclass
class _Upload:
    mission_type: int
    count: int
    items: list[MissionItem] = field(default_factory=list)
    last_activity: float = 0.0
    retries: int = 0


@dataclass
class _LegMotion:
    """Straight-line motion to a target with the missions module's speed model."""

    start_m: np.ndarray  # (3,) NED
    target_m: np.ndarray  # (3,) NED
    cruise_mps: float
    stop: bool
    speed_mps: float  # current speed along the leg
    travelled_m: float = 0.0
    leftover_s: float = 0.0  # of the last step, after arriving: the next item's to use

    @property
    def length_m(self) -> float:
        return float(np.linalg.norm(self.target_m - self.start_m))

    def step(self, dt: float, accel: float) -> tuple[np.ndarray, np.ndarray, bool]:
        """Advance dt exactly (piecewise-constant acceleration): (position, velocity, arrived)."""
        length = self.length_m
        if length < 1e-6:
            return self.target_m.copy(), np.zeros(3), True
        direction = (self.target_m - self.start_m) / length
        a, left = accel, dt
        s, u = self.travelled_m, self.speed_mps
        arrived = False
        for _ in range(4):  # at most: change speed, cruise, brake
            if left <= 1e-12:
                break
            remaining = length - s
            if self.stop and u * u / (2 * a) >= remaining - 1e-9:
                # On the braking curve: decelerate at a, reaching rest at the target.
                if u / a <= left or remaining <= 1e-9:
                    s, u, arrived, left = length, 0.0, True, max(left - u / a, 0.0)
                    break
                s, u, left = s + u * left - 0.5 * a * left * left, u - a * left, 0.0
                break
            rate = (
                a if u < self.cruise_mps - 1e-12 else (-a if u > self.cruise_mps + 1e-12 else 0.0)
            )
            phase = left if rate == 0 else min(left, abs(self.cruise_mps - u) / a)
            if self.stop:
                phase = min(phase, _time_to_braking(remaining, u, rate, a))
            else:
                reach = _time_to_cover(remaining, u, rate)
                if reach <= phase:
                    s, u, arrived, left = length, u + rate * reach, True, left - reach
                    break
            s, u, left = s + u * phase + 0.5 * rate * phase * phase, u + rate * phase, left - phase
        self.travelled_m, self.speed_mps = s, max(u, 0.0)
        self.leftover_s = left if arrived else 0.0
        if arrived:
            return self.target_m.copy(), direction * self.speed_mps, True
        return self.start_m + direction * s, direction * self.speed_mps, False


def _time_to_braking(remaining: float, u: float, rate: float, a: float) -> float:
    """Time until the braking distance (u^2 / 2a) equals the distance left, speed changing at rate."""
    # remaining - (u t + rate t^2 / 2) = (u + rate t)^2 / (2a)  ->  A t^2 + B t + C = 0
    qa = 0.5 * rate + rate * rate / (2 * a)
    qb = u + u * rate / a
    qc = u * u / (2 * a) - remaining
    if abs(qa) < 1e-12:
        return -qc / qb if qb > 1e-12 else math.inf
    disc = qb * qb - 4 * qa * qc
    if disc < 0:
        return math.inf
    roots = [(-qb + sign * math.sqrt(disc)) / (2 * qa) for sign in (1.0, -1.0)]
    positive = [r for r in roots if r >= 0]
    return min(positive) if positive else math.inf


def _time_to_cover(distance: float, u: float, rate: float) -> float:
    """Time to travel `distance` starting at speed u with constant acceleration rate."""
    if abs(rate) < 1e-12:
        return distance / u if u > 1e-12 else math.inf
    disc = u * u + 2 * rate * distance
    if disc < 0:
        return math.inf
    return (-u + math.sqrt(disc)) / rate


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
    ) -> None:
        self.fleet = fleet
        self.index = index
        self.system_id = index + 1
        self.port = sock.getsockname()[1]
        self.sock = sock
        self.home = home  # (latitude_deg, longitude_deg, altitude_amsl_m)
        self.limits = limits
        self.faults = faults
        self.rng = random.Random(faults.seed * 100_003 + index)
        # whom we answer: the UDP address last heard from, or the TCP client last heard from
        self.peer: tuple[str, int] | socket.socket | None = None
        self.tcp_listener: socket.socket | None = None
        self.tcp_clients: set[socket.socket] = set()
        self.gcs = (255, 0)  # (system, component) of the ground station we last heard
        self.mav = self._new_mav()
        self.params: dict[str, float] = {
            "SYSID_THISMAV": float(self.system_id),
            "WPNAV_SPEED": limits.max_speed_xy_mps * 100 / 2,
            "WPNAV_SPEED_UP": limits.max_speed_up_mps * 100 / 2,
            "WPNAV_SPEED_DN": limits.max_speed_down_mps * 100 / 2,
            "WPNAV_ACCEL": limits.max_accel_mps2 * 100,
            "LAND_SPEED": 50.0,
            "RTL_ALT": 1500.0,
            "ARMING_CHECK": 1.0,
        }
        self.missions: dict[int, list[MissionItem]] = {0: [], 1: [], 2: []}
        # Powered up a while before the ground station connects, as at a real field.
        self._boot(time.monotonic() - POWERED_BEFORE_S)
        # what the faults did, for tests to check that they really fired
        self.no_space_fired = False
        self.reboot_fired = False
        self.reboots = 0
        self.uploads_completed = 0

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
        self.mode = COPTER_MODES["STABILIZE"]
        self.position_ned_m = np.zeros(3)
        self.velocity_ned_mps = np.zeros(3)
        self.yaw_rad = 0.0
        self.upload: _Upload | None = None
        self.last_commit: tuple[int, int] | None = None  # (mission type, count) last stored
        self.current_seq = 0
        self.leg: _LegMotion | None = None
        self.hold_until: float | None = None
        self.hold_point_m = np.zeros(3)
        self.guided_target: tuple[np.ndarray, np.ndarray, np.ndarray, int, float] | None = None
        self.setpoint_stamp: tuple[int, float] | None = (
            None  # (time_boot_ms, received), fly's clock
        )
        self.speeds = {
            "ground": self.params["WPNAV_SPEED"] / 100,
            "climb": self.params["WPNAV_SPEED_UP"] / 100,
            "descent": self.params["LAND_SPEED"] / 100,
        }
        self.landing_phase: str | None = None
        self.next_heartbeat = now
        self.next_telemetry = now

    def mission_items(self, mission_type: int = 0) -> tuple[MissionItem, ...]:
        return tuple(self.missions[mission_type])

    @property
    def mode_name(self) -> str:
        return next((n for n, v in COPTER_MODES.items() if v == self.mode), str(self.mode))

    @property
    def on_ground(self) -> bool:
        return self.position_ned_m[2] >= -1e-3

    def time_boot_ms(self, now: float) -> int:
        return int((now - self.boot_time) * 1000) & 0xFFFFFFFF

    # --- link ----------------------------------------------------------------------------
    def write(self, data: bytes) -> None:
        """pymavlink's MAVLink object writes packed messages here; apply the faults, then send."""
        if self.peer is None or self.rebooting(time.monotonic()):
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

    def receive(self, data: bytes, now: float) -> None:
        if self.rebooting(now):
            return
        for msg in self.mav.parse_buffer(data) or []:
            if msg.get_type() == "BAD_DATA":
                continue  # includes unsigned or wrongly signed messages when signing is required
            self.handle(msg, now)

    # --- messages ------------------------------------------------------------------------
    def _for_me(self, msg: Any) -> bool:
        target = getattr(msg, "target_system", 0)
        return target in (0, self.system_id)

    def handle(self, msg: Any, now: float) -> None:
        kind = msg.get_type()
        if not self._for_me(msg):
            return
        self.gcs = (msg.get_srcSystem(), msg.get_srcComponent())  # whom to address answers to
        handler: Callable[[Any, float], None] | None = getattr(self, f"_on_{kind.lower()}", None)
        if handler is not None:
            handler(msg, now)

    def _ack(self, result: int, mission_type: int) -> None:
        self.send(mavlink.MAVLink_mission_ack_message(*self.gcs, result, mission_type))

    def _request(self, seq: int, mission_type: int) -> None:
        if self.faults.legacy_requests:
            self.send(mavlink.MAVLink_mission_request_message(*self.gcs, seq, mission_type))
        else:
            self.send(mavlink.MAVLink_mission_request_int_message(*self.gcs, seq, mission_type))

    def _on_mission_count(self, msg: Any, now: float) -> None:
        mission_type = int(getattr(msg, "mission_type", 0))
        if mission_type not in self.missions:
            self._ack(mavlink.MAV_MISSION_UNSUPPORTED, mission_type)
            return
        if msg.count == 0:
            self.missions[mission_type] = []
            self.upload = None
            self._ack(mavlink.MAV_MISSION_ACCEPTED, mission_type)
            return
        if (
            self.upload is not None
            and self.upload.mission_type == mission_type
            and self.upload.count == msg.count
            and not self.upload.items
        ):
            self._request(0, mission_type)  # a repeated COUNT: our first request was lost
            self.upload.last_activity = now
            return
        self.upload = _Upload(mission_type, int(msg.count), last_activity=now)
        self.last_commit = None
        self._request(0, mission_type)

    def _on_mission_item_int(self, msg: Any, now: float) -> None:
        upload = self.upload
        mission_type = int(getattr(msg, "mission_type", 0))
        if upload is None or upload.mission_type != mission_type:
            if self.last_commit == (mission_type, msg.seq + 1):
                # The last item again: our ACK was lost, so the sender is still waiting for it.
                self._ack(mavlink.MAV_MISSION_ACCEPTED, mission_type)
            return  # otherwise a stray or duplicated item after the transaction ended
        expected = len(upload.items)
        if msg.seq != expected:
            # Out of sequence (duplicate or reordered): drop it and ask again for the one we need.
            self._request(expected, mission_type)
            upload.last_activity = now
            return
        if self.faults.no_space_after is not None and expected >= self.faults.no_space_after:
            self.no_space_fired = True
            self.upload = None
            self._ack(mavlink.MAV_MISSION_NO_SPACE, mission_type)
            return
        upload.items.append(item_from_message(msg))
        upload.last_activity = now
        upload.retries = 0
        if (
            self.faults.reboot_after is not None
            and not self.reboot_fired
            and len(upload.items) >= self.faults.reboot_after
        ):
            self.reboot_fired = True
            self.reboot(now)
            return
        if len(upload.items) == upload.count:
            if mission_type == 0 and self.faults.home_at_seq0:
                lat, lon, alt = self.home
                upload.items[0] = replace(
                    upload.items[0], x=round(lat * 1e7), y=round(lon * 1e7), z=alt
                )
            self.missions[mission_type] = upload.items
            self.last_commit = (mission_type, upload.count)
            self.upload = None
            self.uploads_completed += 1
            if mission_type == 0:
                self.current_seq = 0
            self._ack(mavlink.MAV_MISSION_ACCEPTED, mission_type)
        else:
            self._request(len(upload.items), mission_type)

    _on_mission_item = _on_mission_item_int

    def _on_mission_request_list(self, msg: Any, now: float) -> None:
        mission_type = int(getattr(msg, "mission_type", 0))
        if mission_type not in self.missions:
            self._ack(mavlink.MAV_MISSION_UNSUPPORTED, mission_type)
            return
        self.send(
            mavlink.MAVLink_mission_count_message(
                *self.gcs, len(self.missions[mission_type]), mission_type
            )
        )

    def _on_mission_request_int(self, msg: Any, now: float) -> None:
        mission_type = int(getattr(msg, "mission_type", 0))
        items = self.missions.get(mission_type)
        if items is None or not 0 <= msg.seq < len(items):
            self._ack(mavlink.MAV_MISSION_INVALID_SEQUENCE, mission_type)
            return
        item = items[msg.seq]
        current = 1 if mission_type == 0 and msg.seq == self.current_seq else 0
        self.send(item_message(replace(item, current=current), msg.seq, *self.gcs, mission_type))

    # The legacy request is answered with MISSION_ITEM_INT too (we announce MISSION_INT).
    _on_mission_request = _on_mission_request_int

    def _on_mission_ack(self, msg: Any, now: float) -> None:
        mission_type = int(getattr(msg, "mission_type", 0))
        if self.upload is not None and self.upload.mission_type == mission_type:
            self.upload = None  # cancelled by the sender: the stored mission stays as it was

    def _on_mission_clear_all(self, msg: Any, now: float) -> None:
        mission_type = int(getattr(msg, "mission_type", 0))
        types = (
            list(self.missions) if mission_type == mavlink.MAV_MISSION_TYPE_ALL else [mission_type]
        )
        if any(t not in self.missions for t in types):
            self._ack(mavlink.MAV_MISSION_UNSUPPORTED, mission_type)
            return
        for t in types:
            self.missions[t] = []
        self.current_seq = 0
        self._ack(mavlink.MAV_MISSION_ACCEPTED, mission_type)

    def _on_mission_set_current(self, msg: Any, now: float) -> None:
        if 0 <= msg.seq < len(self.missions[0]):
            self.current_seq = int(msg.seq)
        self.send(mavlink.MAVLink_mission_current_message(self.current_seq))

    def _on_set_mode(self, msg: Any, now: float) -> None:
        self._set_mode(int(msg.custom_mode), now)

    def _on_set_position_target_local_ned(self, msg: Any, now: float) -> None:
        if msg.coordinate_frame != mavlink.MAV_FRAME_LOCAL_NED:
            return
        self.guided_target = (
            np.array([msg.x, msg.y, msg.z]),
            np.array([msg.vx, msg.vy, msg.vz]),
            np.array([msg.afx, msg.afy, msg.afz]),
            int(msg.type_mask),
            now,
        )
        self.setpoint_stamp = (int(msg.time_boot_ms), now)
        if not msg.type_mask & 0x400:  # yaw given
            self.yaw_rad = float(msg.yaw)

    def _on_param_request_list(self, msg: Any, now: float) -> None:
        for index, name in enumerate(self.params):
            self._param_value(name, index)

    def _on_param_request_read(self, msg: Any, now: float) -> None:
        names = list(self.params)
        name = (
            msg.param_id
            if msg.param_index < 0
            else (names[msg.param_index] if msg.param_index < len(names) else "")
        )
        if name in self.params:
            self._param_value(name, names.index(name))

    def _on_param_set(self, msg: Any, now: float) -> None:
        if msg.param_id in self.params:
            self.params[msg.param_id] = float(msg.param_value)
            self._param_value(msg.param_id, list(self.params).index(msg.param_id))

    def _param_value(self, name: str, index: int) -> None:
        self.send(
            mavlink.MAVLink_param_value_message(
                name.encode(),
                self.params[name],
                mavlink.MAV_PARAM_TYPE_REAL32,
                len(self.params),
                index,
            )
        )

    def _on_command_int(self, msg: Any, now: float) -> None:
        self._command(msg, now)

    def _on_command_long(self, msg: Any, now: float) -> None:
        self._command(msg, now)

    def _command(self, msg: Any, now: float) -> None:
        command = int(msg.command)
        result = mavlink.MAV_RESULT_ACCEPTED
        then: Callable[[], None] | None = None
        p = [msg.param1, msg.param2, msg.param3, msg.param4]
        if command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] >= 0.5:
                if self.mode == COPTER_MODES["AUTO"]:
                    result = mavlink.MAV_RESULT_DENIED  # ArduCopter will not arm in AUTO
                else:
                    self.armed = True
            elif self.on_ground or int(p[1]) == 21196:
                self.armed = False
            else:
                result = mavlink.MAV_RESULT_DENIED
        elif command == mavlink.MAV_CMD_NAV_TAKEOFF:
            altitude = float(msg.param7 if msg.get_type() == "COMMAND_LONG" else msg.z)
            if not self.armed or self.mode != COPTER_MODES["GUIDED"] or altitude <= 0:
                result = mavlink.MAV_RESULT_DENIED
            else:
                self.guided_target = None
                self._start_leg(
                    np.array([self.position_ned_m[0], self.position_ned_m[1], -altitude]),
                    self.params["WPNAV_SPEED_UP"] / 100,
                    stop=True,
                )
        elif command == mavlink.MAV_CMD_DO_SET_MODE:
            if not self._set_mode(int(p[1]), now):
                result = mavlink.MAV_RESULT_DENIED
        elif command == mavlink.MAV_CMD_MISSION_START:
            if not self.armed or len(self.missions[0]) < 2:
                result = mavlink.MAV_RESULT_DENIED
            else:
                self.current_seq = 1
                self._set_mode(COPTER_MODES["AUTO"], now)
        elif command == mavlink.MAV_CMD_NAV_LAND:
            self._set_mode(COPTER_MODES["LAND"], now)
        elif command == mavlink.MAV_CMD_REQUEST_MESSAGE:
            if int(p[0]) == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
                then = self._autopilot_version
            elif int(p[0]) == mavlink.MAVLINK_MSG_ID_HOME_POSITION:
                then = lambda: self._home_position(now)  # noqa: E731
            else:
                result = mavlink.MAV_RESULT_UNSUPPORTED
        elif command == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            then = self._autopilot_version
        elif command == mavlink.MAV_CMD_GET_HOME_POSITION:
            then = lambda: self._home_position(now)  # noqa: E731
        elif command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            pass
        else:
            result = mavlink.MAV_RESULT_UNSUPPORTED
        self.send(mavlink.MAVLink_command_ack_message(command, result))
        if then is not None:
            then()  # the requested message follows its acknowledgement

    def _set_mode(self, mode: int, now: float) -> bool:
        if mode not in COPTER_MODES.values():
            return False
        if mode == COPTER_MODES["AUTO"] and (not self.armed or len(self.missions[0]) < 2):
            return False
        self.mode = mode
        self.leg = None
        self.hold_until = None
        self.hold_point_m = self.position_ned_m.copy()
        self.landing_phase = None
        self.guided_target = None
        if mode == COPTER_MODES["AUTO"]:
            self.current_seq = max(self.current_seq, 1)
            self._next_auto_item(now, advance=False)
        elif mode == COPTER_MODES["LAND"]:
            self.landing_phase = "descent"
        return True

    # --- periodic messages ---------------------------------------------------------------
    def _heartbeat(self) -> None:
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        if self.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        if self.mode in (COPTER_MODES["AUTO"], COPTER_MODES["GUIDED"]):
            base |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED | mavlink.MAV_MODE_FLAG_AUTO_ENABLED
        state = mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY
        self.send(
            mavlink.MAVLink_heartbeat_message(
                mavlink.MAV_TYPE_QUADROTOR,
                mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                base,
                self.mode,
                state,
                3,
            )
        )

    def _autopilot_version(self) -> None:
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

    def _home_position(self, now: float) -> None:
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

    def _telemetry(self, now: float) -> None:
        boot_ms = self.time_boot_ms(now)
        p, v = self.position_ned_m, self.velocity_ned_mps
        lat, lon, alt = geo.ned_to_geodetic(p, self.home)
        heading = int(math.degrees(self.yaw_rad) % 360 * 100)
        self.send(
            mavlink.MAVLink_global_position_int_message(
                boot_ms,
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
        self.send(
            mavlink.MAVLink_local_position_ned_message(boot_ms, p[0], p[1], p[2], v[0], v[1], v[2])
        )
        self.send(mavlink.MAVLink_attitude_message(boot_ms, 0.0, 0.0, self.yaw_rad, 0.0, 0.0, 0.0))
        sensors = 0x3FFFFF
        self.send(
            mavlink.MAVLink_sys_status_message(
                sensors, sensors, sensors, 100, 12600, 500, 90, 0, 0, 0, 0, 0, 0
            )
        )

    def tick(self, now: float, dt: float, sim_now: float) -> None:
        """now: wall clock (protocol timeouts); dt, sim_now: simulated time (flight)."""
        if self.rebooting(now):
            return
        if self.rebooting_until and now >= self.rebooting_until:
            self.rebooting_until = 0.0
        if self.upload is not None and now - self.upload.last_activity > ITEM_TIMEOUT_S:
            self.upload.retries += 1
            if self.upload.retries > MAX_RETRIES:
                mission_type = self.upload.mission_type
                self.upload = None  # the partial upload is dropped, the old mission kept
                self._ack(mavlink.MAV_MISSION_OPERATION_CANCELLED, mission_type)
            else:
                self.upload.last_activity = now
                self._request(len(self.upload.items), self.upload.mission_type)
        self._physics(now, dt, sim_now)
        if self.peer is None:
            return
        if now >= self.next_heartbeat:
            self.next_heartbeat = now + 1.0
            self._heartbeat()
            self._home_position(now)
        if now >= self.next_telemetry:
            self.next_telemetry = now + 1.0 / self.fleet.telemetry_hz
            self._telemetry(now)

    def reboot(self, now: float) -> None:
        """Lose everything volatile; the stored missions survive (they are in 'flash')."""
        self.reboots += 1
        self._boot(now)
        self.rebooting_until = now + self.faults.reboot_s
        self.mav = self._new_mav()

    # --- physics -------------------------------------------------------------------------
    def _start_leg(self, target_m: np.ndarray, cruise_mps: float, stop: bool) -> None:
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
        self.leg = _LegMotion(
            self.position_ned_m.copy(), target_m, max(cruise_mps, 0.05), stop, speed_in
        )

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
        items = self.missions[0]
        if advance:
            self.current_seq += 1
        while self.current_seq < len(items):
            item = items[self.current_seq]
            if item.command == MAV_CMD_DO_CHANGE_SPEED:
                key = {SPEED_TYPE_CLIMB: "climb", SPEED_TYPE_DESCENT: "descent"}.get(
                    item.param1, "ground"
                )
                if item.param2 > 0:
                    self.speeds[key] = item.param2
                self.current_seq += 1
                continue
            if item.command == MAV_CMD_NAV_TAKEOFF:
                target = np.array([self.position_ned_m[0], self.position_ned_m[1], -item.z])
                self._start_leg(target, self.speeds["climb"], stop=True)
            elif item.command == MAV_CMD_NAV_WAYPOINT:
                following = next(
                    (
                        it
                        for it in items[self.current_seq + 1 :]
                        if it.command != MAV_CMD_DO_CHANGE_SPEED
                    ),
                    None,
                )
                stop = (
                    item.param1 > 0
                    or following is None
                    or following.command != MAV_CMD_NAV_WAYPOINT
                )
                self._start_leg(self._item_target(item), self.speeds["ground"], stop)
            elif item.command == MAV_CMD_NAV_LAND:
                target = (
                    self._item_target(item) if (item.x or item.y) else self.position_ned_m.copy()
                )
                target[2] = self.position_ned_m[2]
                self._start_leg(target, self.speeds["ground"], stop=True)
                self.landing_phase = "approach"
            else:
                self.current_seq += 1  # commands this model does not fly are skipped
                continue
            self.send(mavlink.MAVLink_mission_current_message(self.current_seq))
            return
        self.leg = None
        self.hold_point_m = self.position_ned_m.copy()  # mission done: hover (LOITER-like)

    def _physics(self, now: float, dt: float, sim_now: float, depth: int = 0) -> None:
        accel = self.limits.max_accel_mps2
        if not self.armed:
            self.velocity_ned_mps = np.zeros(3)
            return
        if self.landing_phase == "descent":
            down = (
                self.speeds["descent"]
                if self.mode == COPTER_MODES["AUTO"]
                else self.params["LAND_SPEED"] / 100
            )
            if self.leg is None:  # straight down to the ground, the same speed model as legs
                ground = np.array([self.position_ned_m[0], self.position_ned_m[1], 0.0])
                self._start_leg(ground, down, stop=True)
            assert self.leg is not None
            self.position_ned_m, self.velocity_ned_mps, arrived = self.leg.step(dt, accel)
            if arrived:
                self.position_ned_m[2] = 0.0
                self.velocity_ned_mps = np.zeros(3)
                self.leg = None
                self.armed = False  # landed: ArduCopter disarms on its own
                self.landing_phase = None
            return
        if self.leg is not None:
            leg = self.leg
            self.position_ned_m, self.velocity_ned_mps, arrived = leg.step(dt, accel)
            if arrived:
                self.leg = None
                self.hold_point_m = self.position_ned_m.copy()
                if self.mode == COPTER_MODES["AUTO"]:
                    item = self.missions[0][self.current_seq]
                    if item.command == MAV_CMD_NAV_WAYPOINT:
                        self.send(mavlink.MAVLink_mission_item_reached_message(self.current_seq))
                    if item.command == MAV_CMD_NAV_LAND:
                        self.landing_phase = "descent"
                    elif item.command == MAV_CMD_NAV_WAYPOINT and item.param1 > 0:
                        # the hold runs from the moment of arrival, inside this step
                        self.hold_until = sim_now - leg.leftover_s + item.param1
                    else:
                        self._next_auto_item(now)
                    if leg.leftover_s > 1e-9 and depth < 8:
                        # the rest of this step belongs to what comes next
                        self._physics(now, leg.leftover_s, sim_now, depth + 1)
            return
        if self.hold_until is not None:
            self.velocity_ned_mps = np.zeros(3)
            if sim_now >= self.hold_until:
                late = min(sim_now - self.hold_until, dt)  # the hold ended inside this step
                self.hold_until = None
                self._next_auto_item(now)
                if late > 1e-9 and depth < 8:
                    self._physics(now, late, sim_now, depth + 1)
            return
        if self.mode == COPTER_MODES["GUIDED"] and self.guided_target is not None:
            self._track(now, dt)
            return
        self._hold(dt)

    def _hold(self, dt: float) -> None:
        """Brake toward the hold point (PD, within the acceleration limit)."""
        self._integrate(
            POSITION_GAIN * (self.hold_point_m - self.position_ned_m)
            - VELOCITY_GAIN * self.velocity_ned_mps,
            dt,
        )

    def _track(self, now: float, dt: float) -> None:
        assert self.guided_target is not None
        p_sp, v_sp, a_sp, mask, received = self.guided_target
        age = now - received
        if age > GUIDED_STALE_S:
            self.hold_point_m = p_sp.copy() if not mask & 0x7 else self.position_ned_m.copy()
            self.guided_target = None
            self._hold(dt)
            return
        use_p, use_v, use_a = not mask & 0x7, not mask & 0x38, not mask & 0x1C0
        a_ff = a_sp if use_a else np.zeros(3)
        v_t = (v_sp if use_v else np.zeros(3)) + a_ff * age
        p_t = p_sp + (v_sp if use_v else 0) * age + 0.5 * a_ff * age * age
        command = a_ff.copy()
        if use_p:
            command += POSITION_GAIN * (p_t - self.position_ned_m)
        if use_v or use_p:
            command += VELOCITY_GAIN * (v_t - self.velocity_ned_mps)
        self._integrate(command, dt)

    def _integrate(self, accel_mps2: np.ndarray, dt: float) -> None:
        limits = self.limits
        norm = float(np.linalg.norm(accel_mps2))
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


def _home(values: Sequence[float] | np.ndarray) -> tuple[float, float, float]:
    return (float(values[0]), float(values[1]), float(values[2]))


class FakeFleet:
    """`count` fake vehicles in one thread; a context manager (start on enter, stop on exit)."""

    def __init__(
        self,
        count: int,
        base_port: int = 20000,
        *,
        homes: Sequence[tuple[float, float, float]] | None = None,
        limits: Limits | None = None,
        faults: Faults | Sequence[Faults] | None = None,
        telemetry_hz: float = 10.0,
        speedup: float = 1.0,
        tcp_base_port: int | None = None,
        host: str = "127.0.0.1",
        recorder: FleetRecorder | None = None,
    ) -> None:
        if count < 1:
            raise LinkError("a fake fleet needs at least one vehicle")
        if homes is None:
            # Default homes: a row 5 m apart, eastward from the default origin.
            homes = [
                _home(geo.ned_to_geodetic(np.array([0.0, 5.0 * i, 0.0]), DEFAULT_ORIGIN))
                for i in range(count)
            ]
        if len(homes) != count:
            raise LinkError(f"{len(homes)} home positions given for {count} fake vehicles")
        per_vehicle = list(faults) if isinstance(faults, Sequence) else [faults or Faults()] * count
        if len(per_vehicle) != count:
            raise LinkError(f"{len(per_vehicle)} fault settings given for {count} fake vehicles")
        self.telemetry_hz = telemetry_hz
        self.recorder = recorder  # samples what the vehicles fly, for a flight log
        self.speedup = speedup  # simulated seconds per wall-clock second (AUTO tests); GUIDED
        # setpoints age on the wall clock, so `showc fly` needs speedup 1
        self._selector = selectors.DefaultSelector()
        self._queue: list[tuple[float, int, Callable[[], None]]] = []
        self._counter = itertools.count()
        self._stop = threading.Event()
        self._closed = False
        self._thread: threading.Thread | None = None
        self.vehicles: list[FakeVehicle] = []
        try:
            for i in range(count):
                sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                try:
                    sock.bind((host, base_port + i if base_port else 0))
                except OSError as exc:
                    sock.close()
                    raise LinkError(
                        f"cannot listen on udp {host}:{base_port + i} for fake vehicle {i + 1}: "
                        f"{exc.strerror}",
                        hint="choose another --base-port",
                    ) from exc
                sock.setblocking(False)
                vehicle = FakeVehicle(
                    self, i, sock, _home(homes[i]), limits or Limits(), per_vehicle[i]
                )
                self.vehicles.append(vehicle)
                self._selector.register(sock, selectors.EVENT_READ, ("udp", vehicle))
                if tcp_base_port is not None:
                    vehicle.tcp_listener = self._listen_tcp(
                        host, tcp_base_port + i if tcp_base_port else 0, i
                    )
                    self._selector.register(
                        vehicle.tcp_listener, selectors.EVENT_READ, ("accept", vehicle)
                    )
        except BaseException:
            self.close()
            raise

    @staticmethod
    def _listen_tcp(host: str, port: int, index: int) -> socket.socket:
        listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            listener.bind((host, port))
            listener.listen(4)
        except OSError as exc:
            listener.close()
            raise LinkError(
                f"cannot listen on tcp {host}:{port} for fake vehicle {index + 1}: {exc.strerror}",
                hint="choose another --tcp-base-port",
            ) from exc
        listener.setblocking(False)
        return listener

    @property
    def ports(self) -> list[int]:
        """UDP port of each vehicle."""
        return [v.port for v in self.vehicles]

    @property
    def tcp_ports(self) -> list[int]:
        """TCP port of each vehicle (when the fleet was given tcp_base_port)."""
        return [
            v.tcp_listener.getsockname()[1] for v in self.vehicles if v.tcp_listener is not None
        ]

    def emit(self, vehicle: FakeVehicle, data: bytes) -> None:
        """Send a datagram to the vehicle's peer through its fault model."""
        peer = vehicle.peer
        if peer is None or isinstance(peer, socket.socket):
            return
        self._through_faults(vehicle, lambda: self._sendto(vehicle, data, peer))

    def _sendto(self, vehicle: FakeVehicle, data: bytes, peer: tuple[str, int]) -> None:
        try:
            vehicle.sock.sendto(data, peer)
        except OSError:
            pass  # nobody listening (the ground station went away): UDP drops it too

    def _through_faults(self, vehicle: FakeVehicle, action: Callable[[], None]) -> None:
        f, rng = vehicle.faults, vehicle.rng
        if f.loss and rng.random() < f.loss:
            return
        copies = 2 if f.duplicate and rng.random() < f.duplicate else 1
        for _ in range(copies):
            delay = f.latency_s
            if f.reorder and rng.random() < f.reorder:
                delay += rng.uniform(0.02, 0.06)
            if delay <= 0:
                action()
            else:
                heapq.heappush(self._queue, (time.monotonic() + delay, next(self._counter), action))

    def _accept(self, vehicle: FakeVehicle) -> None:
        assert vehicle.tcp_listener is not None
        try:
            client, _address = vehicle.tcp_listener.accept()
        except OSError:
            return
        client.setblocking(False)
        vehicle.tcp_clients.add(client)
        self._selector.register(client, selectors.EVENT_READ, ("tcp", vehicle, client))

    def _read_tcp(self, vehicle: FakeVehicle, client: socket.socket, now: float) -> None:
        try:
            data = client.recv(65536)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            data = b""
        if not data:  # the client closed the connection
            self._selector.unregister(client)
            vehicle.tcp_clients.discard(client)
            if vehicle.peer is client:
                vehicle.peer = None
            client.close()
            return
        if vehicle.rebooting(now):
            return
        vehicle.peer = client
        vehicle.receive(data, now)

    def _read(self, vehicle: FakeVehicle, now: float) -> None:
        while True:
            try:
                data, address = vehicle.sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            if vehicle.rebooting(now):
                continue
            vehicle.peer = address

            def deliver(data: bytes = data, vehicle: FakeVehicle = vehicle) -> None:
                vehicle.receive(data, time.monotonic())

            self._through_faults(vehicle, deliver)

    def _run(self) -> None:
        last = time.monotonic()
        next_tick = last
        sim_now = last
        while not self._stop.is_set():
            now = time.monotonic()
            wait = max(0.0, min(next_tick, self._queue[0][0] if self._queue else next_tick) - now)
            for key, _ in self._selector.select(timeout=min(wait, TICK_S)):
                kind, vehicle = key.data[0], key.data[1]
                if kind == "udp":
                    self._read(vehicle, time.monotonic())
                elif kind == "accept":
                    self._accept(vehicle)
                else:
                    self._read_tcp(vehicle, key.data[2], time.monotonic())
            now = time.monotonic()
            while self._queue and self._queue[0][0] <= now:
                heapq.heappop(self._queue)[2]()
            if now >= next_tick:
                dt = min(now - last, 0.1) * self.speedup
                last = now
                sim_now += dt
                for vehicle in self.vehicles:
                    vehicle.tick(now, dt, sim_now)
                if self.recorder is not None:
                    self.recorder.sample(self.vehicles, now)
                next_tick = max(next_tick + TICK_S, now)

    def start(self) -> FakeFleet:
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="fake-fleet", daemon=True)
            self._thread.start()
        return self

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        for vehicle in self.vehicles:
            for sock in [
                vehicle.sock,
                *vehicle.tcp_clients,
                *([vehicle.tcp_listener] if vehicle.tcp_listener else []),
            ]:
                try:
                    self._selector.unregister(sock)
                except (KeyError, ValueError):
                    pass
                sock.close()
            vehicle.tcp_clients.clear()
        self._selector.close()

    def __enter__(self) -> FakeFleet:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()


def homes_for_show(
    origin: tuple[float, float, float], heading_deg: float, homes_m: np.ndarray
) -> list[tuple[float, float, float]]:
    """Geodetic homes (latitude_deg, longitude_deg, altitude_amsl_m) of a show's drones."""
    lla = geo.show_to_geodetic(np.asarray(homes_m, dtype=float), origin, heading_deg)
    return [_home(row) for row in lla]
