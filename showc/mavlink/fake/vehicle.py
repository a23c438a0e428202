"""One fake vehicle: its link (signing, the peer it answers), its state, its modes and the
dispatch of messages to its parts: the mission server, parameters, commands, telemetry, AUTO
and the point mass (`mission.py`, `params.py`, `commands.py`, `telemetry.py`, `auto.py`,
`physics.py`)."""

from __future__ import annotations

import logging
import random
import socket
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from showc.compiled.mission import (
    MissionItem,
)
from showc.mavlink import mavlink
from showc.mavlink.fake.auto import AutoMission
from showc.mavlink.fake.commands import Commands
from showc.mavlink.fake.faults import Faults
from showc.mavlink.fake.mission import MissionServer
from showc.mavlink.fake.params import Parameters, default_parameters
from showc.mavlink.fake.physics import Airframe, PointMass, Setpoint
from showc.mavlink.fake.profiles import Boot, Profile
from showc.mavlink.fake.telemetry import Telemetry
from showc.mavlink.protocol import AUTOPILOT_COMPONENT_ID
from showc.show.schema import Limits

if TYPE_CHECKING:
    from showc.mavlink.fake.fleet import FakeFleet

log = logging.getLogger(__name__)

POWERED_BEFORE_S = 30.0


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
        airframe: Airframe | None = None,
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
        self.flight = PointMass(limits, airframe)
        self.telemetry = Telemetry(self)
        self.auto = AutoMission(self)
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
        self.telemetry.reset()
        self.auto.reset()
        self.landing_phase: str | None = None  # "approach" (AUTO's NAV_LAND), "descent"
        self.setpoint_stamp: tuple[int, float] | None = (
            None  # (time_boot_ms, received): fly's clock
        )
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
        self.auto.hold_until = None
        self.landing_phase = None
        self.flight.stop_here()
        if mode in (self.modes[name] for name in self.profile.hold_modes):
            self._brake_point()
        if mode == self.modes["AUTO"]:
            self.auto.start(now)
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
                self.telemetry.heartbeat()
            finally:
                self._broadcast = False
        if self.peer is None:
            return
        self.telemetry.tick(now)

    def reboot(self, now: float) -> None:
        """Lose everything volatile; the stored missions survive (they are in 'flash')."""
        self.reboots += 1
        self._boot(now)
        self.rebooting_until = now + self.faults.reboot_s
        self.mav = self._new_mav()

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
                self.auto.arrived(leg, now, sim_now)
                if leg.leftover_s > 1e-9 and depth < 8:
                    # the rest of this step belongs to what comes next
                    self._physics(now, leg.leftover_s, sim_now, depth + 1)
            return
        if self.auto.hold_until is not None:
            late = self.auto.hold(now, dt, sim_now)
            if late > 1e-9 and depth < 8:  # the hold ended inside this step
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
        """Straight down (LAND, AUTO's NAV_LAND): LAND_SPEED_HIGH (0: the descent speed) down
        to LAND_ALT_LOW, then LAND_SPEED to the ground; disarmed on touching down."""
        f, params = self.flight, self.params
        if f.leg is None and self.mode == self.modes["LOITER"]:
            # throttle low with no RC input: down at the pilot's largest descent speed
            ground = np.array([f.position_ned_m[0], f.position_ned_m[1], 0.0])
            pilot_down = params["WPNAV_SPEED_DN"] / 100
            f.start_leg(ground, pilot_down, True, self.auto.vertical_kinematics())
        if f.leg is None:
            height = -float(f.position_ned_m[2])
            low = params["LAND_ALT_LOW"] / 100
            high = params["LAND_SPEED_HIGH"] / 100 or self.auto.speeds["descent"]
            final = params["LAND_SPEED"] / 100
            above = height > low + 1e-3 and high > final
            down = np.array([f.position_ned_m[0], f.position_ned_m[1], -low if above else 0.0])
            # the last stretch does not brake: ArduCopter touches down at LAND_SPEED
            # (SITL: "SIM Hit ground at 0.999 m/s")
            speed = high if above else final
            # from the hover the demand is shaped; from LAND_SPEED_HIGH on, a plain change
            moving = abs(float(f.velocity_ned_mps[2])) > 0.1
            kinematics = (
                self.auto.vertical_kinematics() if moving else self.auto.landing_kinematics(speed)
            )
            f.start_leg(down, speed, False, kinematics)
        if f.step_leg(dt) is not None and f.on_ground:
            f.position_ned_m[2] = 0.0
            f.velocity_ned_mps = np.zeros(3)
            self.armed = False  # landed: ArduCopter disarms on its own
            self.landing_phase = None
