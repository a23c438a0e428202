"""One MAVLink vehicle and the small verbs a flight is made of (`showc fly`, sitl_tests/).

A `Vehicle` opens one link and keeps a receiver thread that holds the vehicle's latest state:
HEARTBEAT (mode, armed, autopilot), SYS_STATUS sensor bits, EKF_STATUS_REPORT flags,
HOME_POSITION, STATUSTEXT, position and attitude, and when each message kind arrived. The same
thread sends the ground station's HEARTBEAT once a second (ArduPilot's GCS failsafe wants it).

Verbs, each with a timeout and a reason on failure:
  request_streams   SET_MESSAGE_INTERVAL per message (REQUEST_DATA_STREAM when refused or
                    unanswered); `stream_problems` says which stream does not arrive at the rate
  readiness_problems  what the vehicle still lacks before it may arm: HOME_POSITION, EKF flags,
                    GPS present/enabled/healthy and the pre-arm bit in SYS_STATUS (each where
                    the vehicle reports it), following ArduPilot autotest's wait_ready_to_arm
  set_mode / wait_mode  DO_SET_MODE, confirmed by the HEARTBEAT's custom_mode
  arm               retried until the HEARTBEAT says armed; the vehicle's STATUSTEXT is the reason
  hold              ArduPilot: BRAKE (LOITER if BRAKE is refused), confirmed by HEARTBEAT;
                    other autopilots: position-hold setpoints until the vehicle echoes the
                    target in POSITION_TARGET_LOCAL_NED
Fleet helpers (`wait_ready`, `arm_all`, `hold_all`, ...) run a verb on every vehicle at once and
name the drones that failed and why.

Timestamps: every report keeps the vehicle's own `time_boot_ms`; `BootClock` maps it onto this
computer's monotonic clock from the arrivals (a line through the earliest arrival per window:
the least-delayed reports), so flown figures use when the vehicle measured, not when the
datagram happened to arrive.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from showc.errors import LinkError
from showc.mavlink import mavlink
from showc.mavlink.link import open_link
from showc.mavlink.protocol import COPTER_MODE_NAMES, COPTER_MODES
from showc.mavlink.upload import Endpoint

COMMAND_TIMEOUT_S = 1.0
COMMAND_RETRIES = 3
HEARTBEAT_PERIOD_S = 1.0  # our GCS heartbeat
RATE_WINDOW_S = 2.0  # window over which a stream's rate is measured
RATE_FRACTION = 0.7  # a stream arrives "at the rate asked" at this share of it or more
HOLD_MODES = ("BRAKE", "LOITER")  # ArduCopter modes that hold position, in order of preference
HOLD_ECHO_M = 0.2  # generic hold: POSITION_TARGET_LOCAL_NED within this of the hold target
HOLD_REST_MPS = 0.2  # generic hold: ... or the vehicle this slow,
HOLD_SETTLED_M = 1.0  # this close to the target,
HOLD_SETTLED_S = 1.0  # for this long

# EKF_STATUS_REPORT flags a vehicle needs before it may arm and fly by GPS (ArduPilot
# autotest's wait_ekf_happy with require_absolute), and the flags that must be clear.
EKF_REQUIRED = (
    mavlink.EKF_ATTITUDE
    | mavlink.EKF_VELOCITY_HORIZ
    | mavlink.EKF_VELOCITY_VERT
    | mavlink.EKF_POS_HORIZ_REL
    | mavlink.EKF_PRED_POS_HORIZ_REL
    | mavlink.EKF_POS_HORIZ_ABS
    | mavlink.EKF_POS_VERT_ABS
    | mavlink.EKF_PRED_POS_HORIZ_ABS
)
EKF_ERRORS = mavlink.EKF_CONST_POS_MODE | mavlink.EKF_UNINITIALIZED | mavlink.ESTIMATOR_GPS_GLITCH
GPS_SENSOR = mavlink.MAV_SYS_STATUS_SENSOR_GPS
PREARM_BIT = mavlink.MAV_SYS_STATUS_PREARM_CHECK
# type_mask: position only (ignore velocity, acceleration, yaw rate; yaw given)
TYPE_MASK_POSITION = 0b100111111000


@dataclass(frozen=True)
class Stream:
    """A message the flight needs at a rate; `data_stream` is its REQUEST_DATA_STREAM group."""

    name: str  # MAVLink message name, e.g. "LOCAL_POSITION_NED"
    rate_hz: float
    required: bool  # the flight cannot go on without it (others are checked where they arrive)
    data_stream: int | None

    @property
    def message_id(self) -> int:
        return int(getattr(mavlink, f"MAVLINK_MSG_ID_{self.name}"))


def fly_streams(position_hz: float = 10.0) -> tuple[Stream, ...]:
    """What `showc fly` asks every vehicle for."""
    return (
        Stream("LOCAL_POSITION_NED", position_hz, True, mavlink.MAV_DATA_STREAM_POSITION),
        Stream("HEARTBEAT", 1.0, True, None),
        Stream("SYS_STATUS", 2.0, True, mavlink.MAV_DATA_STREAM_EXTENDED_STATUS),
        Stream("ATTITUDE", position_hz, False, mavlink.MAV_DATA_STREAM_EXTRA1),
        Stream("GLOBAL_POSITION_INT", 2.0, False, mavlink.MAV_DATA_STREAM_POSITION),
        Stream("EKF_STATUS_REPORT", 2.0, False, mavlink.MAV_DATA_STREAM_EXTRA3),
    )


class BootClock:
    """Maps a vehicle's time_boot_ms onto the local monotonic clock.

    Each report gives one arrival (local time) for one boot time; arrival = boot time + offset
    + delay, delay >= 0. Per window of `window_s` of boot time the earliest arrival relative to
    boot time is kept (the least-delayed report), and a line through those minima gives offset
    and rate (a vehicle clock that runs slow, like a loaded simulator, is followed). A boot
    time that goes backwards (a reboot) starts over."""

    def __init__(self, window_s: float = 1.0) -> None:
        self.window_s = window_s
        self._minima: dict[int, tuple[float, float]] = {}  # window -> (boot_s, arrival - boot)
        self._last_boot_s = -1.0
        self.resets = 0
        # the receiver thread adds while others (fly --replan's re-planning) map
        self._lock = threading.Lock()

    def add(self, boot_ms: int, arrival_s: float) -> None:
        boot_s = boot_ms / 1000.0
        if boot_s + 5.0 < self._last_boot_s:  # the vehicle rebooted
            with self._lock:
                self._minima.clear()
            self.resets += 1
        self._last_boot_s = boot_s
        key = int(boot_s // self.window_s)
        lag = arrival_s - boot_s
        with self._lock:
            known = self._minima.get(key)
            if known is None or lag < known[1]:
                self._minima[key] = (boot_s, lag)

    def mapping(self) -> tuple[float, float] | None:
        """(offset_s, rate): local = offset + rate * boot_s; None before any report."""
        with self._lock:
            minima = list(self._minima.values())
        if not minima:
            return None
        boot = np.array([b for b, _ in minima])
        lag = np.array([lag for _, lag in minima])
        if len(boot) < 3 or float(np.ptp(boot)) < 5.0:
            return float(lag.min()), 1.0
        slope, intercept = np.polyfit(boot, lag, 1)
        # a point of the line must not lie above any window's minimum by much: shift it down
        intercept -= max(0.0, float((intercept + slope * boot - lag).max()))
        return float(intercept), float(1.0 + slope)

    def to_local(self, boot_ms: np.ndarray) -> np.ndarray:
        mapping = self.mapping()
        if mapping is None:
            raise ValueError("no report yet")
        offset, rate = mapping
        return offset + rate * np.asarray(boot_ms, dtype=float) / 1000.0


@dataclass
class Report:
    """One position report as received: vehicle time and state, local NED of its EKF origin."""

    boot_ms: int
    arrival_s: float  # local monotonic
    ned_m: np.ndarray  # (3,)
    velocity_mps: np.ndarray  # (3,)
    attitude_rpy_rad: np.ndarray  # (3,)
    mode: int
    armed: bool
    link_quality: float  # share of the asked position rate received over the last second


@dataclass
class HoldResult:
    """How one drone ended an aborted flight."""

    name: str
    confirmed: bool
    how: str  # e.g. "BRAKE", "on the ground, disarmed", "no HEARTBEAT for 3.1 s"


class Vehicle:
    """One vehicle's link: a receiver thread keeps its latest state and its position reports."""

    def __init__(self, endpoint: Endpoint, signing_key: bytes | None = None) -> None:
        self.endpoint = endpoint
        self.name = endpoint.name
        try:  # bound towards the peer, its datagrams only (showc.mavlink.link)
            self.conn = open_link(
                endpoint.connection,
                system_id=endpoint.system_id,
                baud=endpoint.baud,
                signing_key=signing_key,
            )
        except Exception as exc:  # mavutil raises OSError, SerialException, ValueError...
            raise LinkError(f"{endpoint.name}: cannot open {endpoint.connection}: {exc}") from exc
        self.send_lock = threading.Lock()
        self.send_errors = 0  # sends that failed (a closed TCP link): the silence tells the rest
        self.acks: deque[tuple[float, Any]] = deque(maxlen=64)  # (monotonic, COMMAND_ACK)
        self.texts: deque[tuple[float, str]] = deque(maxlen=64)  # (monotonic, STATUSTEXT)
        self.last_heard = 0.0
        self.heartbeats = 0
        self.mode = -1
        self.armed = False
        self.autopilot = -1
        self.sensors: tuple[int, int, int] | None = None  # SYS_STATUS present, enabled, health
        self.ekf_flags: int | None = None
        self.ned_m = np.full(3, np.nan)
        self.velocity_mps = np.zeros(3)
        self.attitude = np.zeros(3)
        self.position_target: np.ndarray | None = None  # POSITION_TARGET_LOCAL_NED (x, y, z)
        self.reported_home: tuple[float, float, float] | None = None  # from HOME_POSITION
        self.clock = BootClock()
        self.position_hz = 10.0  # asked rate of LOCAL_POSITION_NED (for link_quality)
        self.recording = False
        self.reports: list[Report] = []
        self.requested: dict[str, str] = {}  # stream -> how it was asked
        self._arrivals: dict[str, deque[float]] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._receive, name=f"fly-{self.name}", daemon=True)
        self._thread.start()

    # --- receiving -------------------------------------------------------------------------
    def _receive(self) -> None:
        next_heartbeat = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= next_heartbeat:
                next_heartbeat = now + HEARTBEAT_PERIOD_S
                self.heartbeat()
            try:
                msg = self.conn.recv_match(blocking=True, timeout=0.1)
            except (OSError, AttributeError):  # AttributeError: mavutil after a closed socket
                time.sleep(0.05)
                continue
            if msg is None or msg.get_type() == "BAD_DATA":
                continue
            if (
                msg.get_srcSystem() != self.endpoint.system_id
                or msg.get_srcComponent() != self.endpoint.component_id
            ):
                continue
            self._on_message(msg, time.monotonic())

    def _on_message(self, msg: Any, now: float) -> None:
        kind = msg.get_type()
        self.last_heard = now
        self._arrivals.setdefault(kind, deque(maxlen=256)).append(now)
        boot_ms = getattr(msg, "time_boot_ms", None)
        if isinstance(boot_ms, int):
            self.clock.add(boot_ms, now)
        if kind == "HEARTBEAT":
            self.heartbeats += 1
            self.mode = int(msg.custom_mode)
            self.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            self.autopilot = int(msg.autopilot)
        elif kind == "COMMAND_ACK":
            self.acks.append((now, msg))
        elif kind == "STATUSTEXT":
            self.texts.append((now, str(msg.text).rstrip("\x00")))
        elif kind == "SYS_STATUS":
            self.sensors = (
                int(msg.onboard_control_sensors_present),
                int(msg.onboard_control_sensors_enabled),
                int(msg.onboard_control_sensors_health),
            )
        elif kind == "EKF_STATUS_REPORT":
            self.ekf_flags = int(msg.flags)
        elif kind == "ATTITUDE":
            self.attitude = np.array([msg.roll, msg.pitch, msg.yaw])
        elif kind == "HOME_POSITION":
            self.reported_home = (msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1000)
        elif kind == "POSITION_TARGET_LOCAL_NED":
            self.position_target = np.array([msg.x, msg.y, msg.z])
        elif kind == "LOCAL_POSITION_NED":
            self.ned_m = np.array([msg.x, msg.y, msg.z])
            self.velocity_mps = np.array([msg.vx, msg.vy, msg.vz])
            if self.recording:
                recent = sum(1 for t in self._arrivals[kind] if now - t <= 1.0)
                self.reports.append(
                    Report(
                        int(msg.time_boot_ms),
                        now,
                        self.ned_m,
                        self.velocity_mps,
                        self.attitude.copy(),
                        self.mode,
                        self.armed,
                        min(1.0, recent / self.position_hz),
                    )
                )

    # --- sending ---------------------------------------------------------------------------
    def _send(self, send: Callable[..., None], *args: Any) -> None:
        """One message out; a link that fails (a closed TCP connection) is counted, not raised:
        the vehicle's silence is what names it lost."""
        with self.send_lock:
            try:
                send(*args)
            except OSError:
                self.send_errors += 1

    def heartbeat(self) -> None:
        self._send(
            self.conn.mav.heartbeat_send,
            mavlink.MAV_TYPE_GCS,
            mavlink.MAV_AUTOPILOT_INVALID,
            0,
            0,
            0,
        )

    def send_command(self, command: int, *params: float, confirmation: int = 0) -> None:
        p = [*params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][:7]
        self._send(
            self.conn.mav.command_long_send,
            self.endpoint.system_id,
            self.endpoint.component_id,
            command,
            confirmation,
            *p,
        )

    def command(
        self,
        command: int,
        *params: float,
        timeout_s: float = COMMAND_TIMEOUT_S,
        retries: int = COMMAND_RETRIES,
    ) -> int:
        """COMMAND_LONG with retries; the MAV_RESULT, or -1 when never acknowledged."""
        for confirmation in range(retries):
            sent = time.monotonic()
            self.send_command(command, *params, confirmation=confirmation)
            deadline = sent + timeout_s
            while time.monotonic() < deadline:
                for arrived, ack in list(self.acks):
                    if (
                        ack.command == command
                        and arrived >= sent
                        and ack.result != mavlink.MAV_RESULT_IN_PROGRESS
                    ):
                        return int(ack.result)
                time.sleep(0.005)
        return -1

    def request_message(self, message_id: int) -> None:
        """MAV_CMD_REQUEST_MESSAGE, not waiting for its acknowledgement."""
        self.send_command(mavlink.MAV_CMD_REQUEST_MESSAGE, message_id)

    def setpoint(
        self,
        ned_m: np.ndarray,
        vel_mps: np.ndarray,
        acc_mps2: np.ndarray,
        yaw_rad: float,
        type_mask: int,
        stamp_ms: int = 0,
    ) -> None:
        self._send(
            self.conn.mav.set_position_target_local_ned_send,
            stamp_ms & 0xFFFFFFFF,
            self.endpoint.system_id,
            self.endpoint.component_id,
            mavlink.MAV_FRAME_LOCAL_NED,
            type_mask,
            *ned_m,
            *vel_mps,
            *acc_mps2,
            yaw_rad,
            0.0,
        )

    # --- telemetry streams -----------------------------------------------------------------
    def request_streams(self, streams: Sequence[Stream]) -> dict[str, str]:
        """Ask for each stream with SET_MESSAGE_INTERVAL; a refused or unanswered request falls
        back to REQUEST_DATA_STREAM of its group. Returns how each stream was asked."""
        how: dict[str, str] = {}
        fallback: dict[int, float] = {}
        for stream in streams:
            if stream.name == "LOCAL_POSITION_NED":
                self.position_hz = stream.rate_hz
            result = self.command(
                mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                stream.message_id,
                round(1e6 / stream.rate_hz),
                timeout_s=0.5,
                retries=2,
            )
            if result == mavlink.MAV_RESULT_ACCEPTED:
                how[stream.name] = "SET_MESSAGE_INTERVAL"
            elif stream.data_stream is not None:
                group = stream.data_stream
                fallback[group] = max(fallback.get(group, 0.0), stream.rate_hz)
                how[stream.name] = "REQUEST_DATA_STREAM (SET_MESSAGE_INTERVAL " + (
                    "unanswered)" if result < 0 else f"result {result})"
                )
            else:
                how[stream.name] = "not requestable"
        for group, rate in fallback.items():
            self._send(
                self.conn.mav.request_data_stream_send,
                self.endpoint.system_id,
                self.endpoint.component_id,
                group,
                max(1, round(rate)),
                1,
            )
        self.requested = how
        return how

    def rate_hz(self, name: str, window_s: float = RATE_WINDOW_S) -> float:
        """Arrivals per second of one message kind over the last window_s."""
        now = time.monotonic()
        arrivals = self._arrivals.get(name, ())
        return sum(1 for t in arrivals if now - t <= window_s) / window_s

    def stream_problems(
        self, streams: Sequence[Stream], window_s: float = RATE_WINDOW_S
    ) -> list[str]:
        """The required streams that do not arrive at RATE_FRACTION of the rate asked."""
        problems = []
        for s in streams:
            if not s.required:
                continue
            rate = self.rate_hz(s.name, window_s)
            if rate < RATE_FRACTION * s.rate_hz:
                problems.append(f"{s.name} at {rate:.1f} Hz (asked {s.rate_hz:g} Hz)")
        return problems

    # --- readiness -------------------------------------------------------------------------
    def last_text(self, prefix: str = "", since_s: float = 0.0) -> str:
        for t, text in reversed(self.texts):
            if t >= since_s and text.startswith(prefix):
                return text
        return ""

    def readiness_problems(self) -> list[str]:
        """What this vehicle lacks before it may arm; empty when ready. Each check applies
        where the vehicle reports it (EKF_STATUS_REPORT and the pre-arm bit are ArduPilot's)."""
        problems = []
        if self.heartbeats == 0:
            return ["no HEARTBEAT"]
        if self.reported_home is None:
            problems.append("no HOME_POSITION")
        if self.ekf_flags is not None:
            flags = self.ekf_flags
            if flags & EKF_REQUIRED != EKF_REQUIRED or flags & EKF_ERRORS:
                problems.append(f"EKF not ready (flags 0x{flags:x})")
        if self.sensors is None:
            problems.append("no SYS_STATUS")
        else:
            present, enabled, health = self.sensors
            if present & GPS_SENSOR and not (enabled & health & GPS_SENSOR):
                problems.append("GPS not healthy (SYS_STATUS)")
            if present & PREARM_BIT and not health & PREARM_BIT:
                reason = self.last_text("PreArm")
                problems.append(f"pre-arm checks failing{': ' + reason if reason else ''}")
        return problems

    # --- modes, arming, hold ---------------------------------------------------------------
    @property
    def mode_name(self) -> str:
        return COPTER_MODE_NAMES.get(self.mode, str(self.mode))

    @property
    def is_ardupilot(self) -> bool:
        return self.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA

    def wait_mode(self, modes: Sequence[str], timeout_s: float, since_beat: int = 0) -> bool:
        """True once a HEARTBEAT after `since_beat` reports one of `modes`."""
        wanted = {COPTER_MODES[m] for m in modes}
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.heartbeats > since_beat and self.mode in wanted:
                return True
            time.sleep(0.02)
        return False

    def set_mode(self, mode: str, timeout_s: float = 5.0) -> tuple[bool, str]:
        """DO_SET_MODE until a HEARTBEAT confirms it; (confirmed, reason when not)."""
        deadline = time.monotonic() + timeout_s
        reason = "no answer"
        while time.monotonic() < deadline:
            beats = self.heartbeats
            sent = time.monotonic()
            result = self.command(
                mavlink.MAV_CMD_DO_SET_MODE,
                mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                COPTER_MODES[mode],
                timeout_s=0.5,
                retries=1,
            )
            if result == mavlink.MAV_RESULT_ACCEPTED:
                if self.wait_mode([mode], min(2.5, max(0.0, deadline - time.monotonic())), beats):
                    return True, ""
                reason = f"accepted, but the HEARTBEAT still says {self.mode_name}"
            elif result >= 0:
                text = self.last_text(since_s=sent - 0.5)
                reason = f"result {result}" + (f": {text}" if text else "")
                time.sleep(0.3)
        return False, reason

    def arm(self, timeout_s: float) -> tuple[bool, str]:
        """Arm, retried until the HEARTBEAT says armed; (armed, the vehicle's reason if not)."""
        deadline = time.monotonic() + timeout_s
        reason = "no answer"
        while time.monotonic() < deadline:
            if self.armed:
                return True, ""
            sent = time.monotonic()
            result = self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout_s=0.7, retries=1)
            if result == mavlink.MAV_RESULT_ACCEPTED:
                end = time.monotonic() + 2.0
                while time.monotonic() < min(end, deadline) and not self.armed:
                    time.sleep(0.02)
                if self.armed:
                    return True, ""
                reason = "accepted, but the HEARTBEAT does not say armed"
            else:
                time.sleep(0.2)  # the reason's STATUSTEXT follows the ack
                text = self.last_text(since_s=sent - 0.2)
                reason = ("no answer" if result < 0 else f"result {result}") + (
                    f": {text}" if text else ""
                )
                time.sleep(0.8)
        return bool(self.armed), reason

    def hold(self, timeout_s: float, link_timeout_s: float) -> HoldResult:
        """Make the vehicle hold where it is, confirmed by the vehicle itself."""
        silent = time.monotonic() - self.last_heard
        if silent > link_timeout_s:
            self._hold_setpoints(0.2)  # in case only our receiving side is cut
            return HoldResult(self.name, False, f"no HEARTBEAT for {silent:.1f} s")
        if not self.armed:
            return HoldResult(self.name, True, "on the ground, disarmed")
        if self.is_ardupilot:
            deadline = time.monotonic() + timeout_s
            reasons = []
            for mode in HOLD_MODES:
                if self.mode_name in HOLD_MODES:
                    return HoldResult(self.name, True, self.mode_name)
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                ok, reason = self.set_mode(mode, left / 2 if mode == HOLD_MODES[0] else left)
                if ok:
                    return HoldResult(self.name, True, mode)
                reasons.append(f"{mode} {reason}")
            return HoldResult(self.name, False, "; ".join(reasons) or "timed out")
        return self._generic_hold(timeout_s)

    def _hold_setpoints(self, duration_s: float) -> np.ndarray | None:
        target = self.ned_m.copy()
        if not np.all(np.isfinite(target)):
            return None
        end = time.monotonic() + duration_s
        while True:
            self.setpoint(
                target, np.zeros(3), np.zeros(3), float(self.attitude[2]), TYPE_MASK_POSITION
            )
            if time.monotonic() >= end:
                return target
            time.sleep(0.1)

    def _generic_hold(self, timeout_s: float) -> HoldResult:
        """Position-hold setpoints at where the vehicle is, repeated until it acknowledges them:
        its POSITION_TARGET_LOCAL_NED echoes the target, or it reports itself at rest within
        HOLD_SETTLED_M of the target for HOLD_SETTLED_S."""
        target = self.ned_m.copy()
        if not np.all(np.isfinite(target)):
            return HoldResult(self.name, False, "no position reported to hold at")
        self.send_command(
            mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
            mavlink.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED,
            100_000,
        )
        deadline = time.monotonic() + timeout_s
        self.position_target = None
        settled_since: float | None = None
        while time.monotonic() < deadline:
            yaw = float(self.attitude[2])
            self.setpoint(target, np.zeros(3), np.zeros(3), yaw, TYPE_MASK_POSITION)
            echo = self.position_target
            if echo is not None and float(np.linalg.norm(echo - target)) <= HOLD_ECHO_M:
                return HoldResult(self.name, True, "position hold (target echoed)")
            now = time.monotonic()
            at_rest = (
                float(np.linalg.norm(self.velocity_mps)) <= HOLD_REST_MPS
                and float(np.linalg.norm(self.ned_m - target)) <= HOLD_SETTLED_M
            )
            settled_since = (settled_since or now) if at_rest else None
            if settled_since is not None and now - settled_since >= HOLD_SETTLED_S:
                return HoldResult(self.name, True, "position hold (at rest on the target)")
            time.sleep(0.1)
        return HoldResult(self.name, False, "did not settle on its hold setpoint")

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        try:
            self.conn.close()
        except (OSError, AttributeError):
            pass


# --- the fleet ---------------------------------------------------------------------------


def parallel(count: int, action: Callable[[int], Any]) -> list[Any]:
    """action(i) for i in range(count), at once (one thread per vehicle, at most 64)."""
    with ThreadPoolExecutor(max_workers=max(1, min(count, 64))) as pool:
        return list(pool.map(action, range(count)))


def open_fleet(endpoints: Sequence[Endpoint], signing_key: bytes | None = None) -> list[Vehicle]:
    vehicles: list[Vehicle] = []
    try:
        for endpoint in endpoints:
            vehicles.append(Vehicle(endpoint, signing_key))
    except LinkError:
        for v in vehicles:
            v.close()
        raise
    return vehicles


def connect(vehicles: Sequence[Vehicle], timeout_s: float) -> None:
    """Wait for every vehicle's first HEARTBEAT (ours go out once a second)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if all(v.heartbeats > 0 for v in vehicles):
            return
        time.sleep(0.05)
    silent = [v.name for v in vehicles if v.heartbeats == 0]
    raise LinkError(
        f"no HEARTBEAT within {timeout_s:.0f} s from: {', '.join(silent)}",
        hint="nothing was armed; check the fleet file or --base-port (and --signing-key-file)",
    )


@dataclass
class ReadyReport:
    """When each vehicle became ready, in s after the wait began (None: never)."""

    ready_s: dict[str, float | None] = field(default_factory=dict)


def wait_ready(
    vehicles: Sequence[Vehicle],
    streams: Sequence[Stream],
    timeout_s: float,
    log: Callable[[str], None] = lambda _m: None,
) -> ReadyReport:
    """Request the streams, then wait until every vehicle is ready to arm and its required
    streams arrive at the rate asked; a LinkError names each drone that is not, and why."""
    parallel(len(vehicles), lambda i: vehicles[i].request_streams(streams))
    for v in vehicles:
        fallback = {k: h for k, h in v.requested.items() if h.startswith("REQUEST_DATA")}
        if fallback:
            log(f"{v.name}: " + ", ".join(f"{k} by {h}" for k, h in fallback.items()))
    started = time.monotonic()
    deadline = started + timeout_s
    report = ReadyReport({v.name: None for v in vehicles})
    next_poll = 0.0
    next_request = started + 5.0
    next_log = started + 10.0
    while True:
        now = time.monotonic()
        waited = now - started
        pending = []
        for v in vehicles:
            if waited >= RATE_WINDOW_S:  # the window holds only what arrived since the request
                flowing = v.stream_problems(streams)
            else:
                flowing = ["measuring stream rates"]
            silent = {p.split(" at ")[0] for p in flowing}
            # a stream that does not flow is named once, as such
            problems = flowing + [p for p in v.readiness_problems() if p[3:] not in silent]
            if problems:
                report.ready_s[v.name] = None
                pending.append((v, problems))
            elif report.ready_s[v.name] is None:
                report.ready_s[v.name] = waited
        if not pending:
            return report
        if now >= deadline:
            break
        if now >= next_poll:  # HOME_POSITION is sent on request (and once set, by some)
            next_poll = now + 1.0
            for v, _problems in pending:
                if v.reported_home is None:
                    v.request_message(mavlink.MAVLINK_MSG_ID_HOME_POSITION)
        if now >= next_request:  # a request lost on the way, or a vehicle that rebooted
            next_request = now + 5.0
            for v, problems in pending:
                if any(" Hz (asked " in p for p in problems):
                    v.request_streams(streams)
        if now >= next_log:
            next_log = now + 10.0
            v, problems = pending[0]
            log(
                f"waiting for {len(pending)} of {len(vehicles)} drones to be ready "
                f"({waited:.0f} s; {v.name}: {', '.join(problems)})"
            )
        time.sleep(0.1)
    streams_only = all(any(" Hz (asked " in p for p in problems) for _v, problems in pending)
    detail = "; ".join(f"{v.name}: {', '.join(problems)}" for v, problems in pending)
    what = "telemetry does not flow" if streams_only else "not ready to arm"
    raise LinkError(
        f"{what} within {timeout_s:.0f} s on {len(pending)} of {len(vehicles)} drones: {detail}",
        hint="nothing was armed; a freshly started ArduPilot needs about a minute "
        "(--ready-timeout sets the wait)",
    )


def set_mode_all(vehicles: Sequence[Vehicle], mode: str, timeout_s: float) -> None:
    """Every vehicle in `mode` (confirmed by HEARTBEAT), or a LinkError naming those not."""
    results = parallel(len(vehicles), lambda i: vehicles[i].set_mode(mode, timeout_s))
    bad = [f"{v.name} ({r[1]})" for v, r in zip(vehicles, results, strict=True) if not r[0]]
    if bad:
        raise LinkError(f"these drones did not switch to {mode}: {', '.join(bad)}")


def arm_all(vehicles: Sequence[Vehicle], timeout_s: float) -> None:
    """Every vehicle armed at the same time (a vehicle that disarmed itself while others were
    still refusing is armed again), or a LinkError with each refusing vehicle's reason."""
    deadline = time.monotonic() + timeout_s
    reasons: dict[str, str] = {}
    while True:
        left = max(0.5, deadline - time.monotonic())

        def arm_one(i: int, left: float = left) -> tuple[bool, str]:
            return (True, "") if vehicles[i].armed else vehicles[i].arm(left)

        results = parallel(len(vehicles), arm_one)
        reasons = {v.name: r[1] for v, r in zip(vehicles, results, strict=True) if not r[0]}
        if not reasons and all(v.armed for v in vehicles):
            return
        if time.monotonic() >= deadline:
            break
    bad = [f"{name} ({reason})" for name, reason in reasons.items()] or [
        v.name for v in vehicles if not v.armed
    ]
    raise LinkError(f"these drones refused to arm within {timeout_s:.0f} s: {', '.join(bad)}")


def disarm_all(vehicles: Sequence[Vehicle]) -> None:
    """Disarm the armed vehicles (they are on the ground: used before any takeoff)."""
    parallel(
        len(vehicles),
        lambda i: (
            vehicles[i].command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0) if vehicles[i].armed else 0
        ),
    )


def hold_all(
    vehicles: Sequence[Vehicle], timeout_s: float = 5.0, link_timeout_s: float = 3.0
) -> list[HoldResult]:
    """Every vehicle told to hold at once; each result says whether the vehicle confirmed.
    A second Ctrl-C during the hold does not cut it short."""
    results: list[HoldResult] = []
    while True:
        try:
            results = parallel(len(vehicles), lambda i: vehicles[i].hold(timeout_s, link_timeout_s))
            return results
        except KeyboardInterrupt:
            continue


def describe_hold(results: Sequence[HoldResult]) -> str:
    """'every drone confirmed a hold (BRAKE)' or which did not, and why."""
    failed = [r for r in results if not r.confirmed]
    modes = sorted({r.how for r in results if r.confirmed})
    if not failed:
        return f"every drone confirmed a hold ({', '.join(modes)})"
    held = [r.name for r in results if r.confirmed]
    text = "these drones did not confirm a hold: " + ", ".join(
        f"{r.name} ({r.how})" for r in failed
    )
    if held:
        text += f"; the others confirmed ({', '.join(modes)})"
    return text
