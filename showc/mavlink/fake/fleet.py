"""A fleet of fake vehicles in one thread: sockets, the link faults, the clock.

Vehicle i listens on udpin HOST:(base_port + i) with system id i + 1 (and, given
tcp_base_port, on TCP HOST:(tcp_base_port + i)). Base port 0 binds free ports (see `ports`,
`tcp_ports`). One thread serves the whole fleet: a selector over every socket, a heap of
delayed datagrams (latency, reordering) and a 50 Hz tick for the physics, timeouts and
telemetry. An exception in one vehicle's handling is logged and counted (`errors`, and the
vehicle's own `errors`); the thread and every other vehicle go on.

Wind (`wind=WindSpec(...)`): one `showc.wind.WindField` for the fleet (vehicle i is its drone
i), advanced every tick; GUIDED and the holds then fly `physics.Airframe` (the multicopter of
`showc.vehicle` with `vehicle_params`) in it. Directions are compass bearings the wind
blows from. The wind's clock is the show clock `showc fly` stamps on its setpoints (as the
recorder reads it), so a gust's `onset_s` is show time; before a stamped setpoint arrived the
gust has not begun (steady wind and turbulence blow from the start). Without `wind` the
vehicles fly the point mass, exactly as before.
"""

from __future__ import annotations

import heapq
import itertools
import logging
import selectors
import socket
import threading
import time
from collections.abc import Callable, Sequence
from functools import partial

import numpy as np

from showc import geo
from showc.errors import LinkError
from showc.mavlink.fake.faults import Faults
from showc.mavlink.fake.physics import DEFAULT_LIMITS, Airframe
from showc.mavlink.fake.profiles import Profile, profile_named
from showc.mavlink.fake.vehicle import FakeVehicle
from showc.mavlink.recording import FleetRecorder, show_zero
from showc.show.schema import Limits
from showc.simulate import TrackGains
from showc.vehicle import VehicleParams
from showc.wind import WindField, WindSpec

log = logging.getLogger(__name__)

TICK_S = 0.02
DEFAULT_ORIGIN = (47.397742, 8.545594, 488.0)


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
        autopilot: str | Profile = "ardupilot",
        boot_scale: float = 1.0,
        wind: WindSpec | None = None,
        vehicle_params: VehicleParams | None = None,
        gains: TrackGains | None = None,
    ) -> None:
        """autopilot: the profile ('ardupilot': ArduCopter 4.7 as measured, or 'generic');
        boot_scale multiplies the profile's boot timings (0 makes every vehicle ready at once);
        wind: fly GUIDED and holds as the multicopter `vehicle_params` (default `VehicleParams()`)
        under the autopilot loops `gains` (default ArduCopter's) in this wind (module docstring).
        """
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
        self.profile = profile_named(autopilot)
        if wind is not None:
            try:
                self.wind: WindField | None = WindField(wind, count, heading_deg=90.0)  # ENU
            except ValueError as exc:
                raise LinkError(f"fake fleet wind: {exc}") from exc
        else:
            self.wind = None
        self._show_zero_s: float | None = None  # show time 0 on the monotonic clock
        boot = self.profile.boot.scaled(boot_scale)
        self.errors = 0  # exceptions caught in vehicle handling (each logged)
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
                    self,
                    i,
                    sock,
                    _home(homes[i]),
                    limits or DEFAULT_LIMITS,
                    per_vehicle[i],
                    self.profile,
                    boot,
                    None
                    if wind is None
                    else Airframe(vehicle_params or VehicleParams(), gains or TrackGains()),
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
        if vehicle.peer is None:
            vehicle.peer = client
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
        self._guarded(vehicle, lambda: vehicle.receive(data, now, client))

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

            def deliver(
                data: bytes = data, vehicle: FakeVehicle = vehicle, address: tuple = address
            ) -> None:
                # the peer is set inside, only by a datagram that passes the signature check
                self._guarded(vehicle, lambda: vehicle.receive(data, time.monotonic(), address))

            self._through_faults(vehicle, deliver)

    def _guarded(self, vehicle: FakeVehicle, action: Callable[[], object]) -> None:
        """Run one vehicle's work; an exception is that vehicle's, never the fleet's."""
        try:
            action()
        except Exception:
            self.errors += 1
            vehicle.errors += 1
            log.exception("fake vehicle %d failed; the fleet goes on", vehicle.system_id)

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
                heapq.heappop(self._queue)[2]()  # deliveries guard themselves; sends cannot raise
            if now >= next_tick:
                dt = min(now - last, 0.1) * self.speedup
                last = now
                sim_now += dt
                self._blow(now, dt)
                for vehicle in self.vehicles:
                    self._guarded(vehicle, partial(vehicle.tick, now, dt, sim_now))
                if self.recorder is not None:
                    try:
                        self.recorder.sample(self.vehicles, now)
                    except Exception:
                        self.errors += 1
                        log.exception("the fleet recorder failed; the fleet goes on")
                next_tick = max(next_tick + TICK_S, now)

    def _blow(self, now: float, dt: float) -> None:
        """Give every vehicle this tick's wind, then move the turbulence on by dt."""
        if self.wind is None:
            return
        self._show_zero_s = show_zero(self.vehicles, self._show_zero_s)
        # no show clock yet: long before any gust
        show_t = -1e9 if self._show_zero_s is None else now - self._show_zero_s
        for vehicle, wind_enu in zip(self.vehicles, self.wind.at(show_t), strict=True):
            if vehicle.flight.airframe is not None:
                vehicle.flight.airframe.wind_enu_mps = wind_enu
        self.wind.advance(dt)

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
