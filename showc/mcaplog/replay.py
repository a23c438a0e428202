"""Replay a showc log as MAVLink: every drone's recorded (or planned) state, one system id each.

Per sample and drone: GLOBAL_POSITION_INT, LOCAL_POSITION_NED (north-east-down from the
drone's home, as a vehicle's EKF origin on its pad) and ATTITUDE; a HEARTBEAT per drone once a
second of wall-clock time. Drone i (drone_{i+1:03d}) sends as system id i + 1, component 1,
each with its own sequence numbers, so a ground station sees a fleet. Timing follows the
log's times divided by `rate`, as `ros2 bag play` does; time_boot_ms is the log time since
the replay's first sample.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np

from showc import geo
from showc.errors import LinkError, LogError
from showc.mavlink import mavlink, mavutil
from showc.mavlink.link import open_link as open_peer_link
from showc.mcaplog.reader import ShowLog
from showc.names import drone_name

Source = Literal["auto", "telemetry", "plan"]
MAX_SYSTEM_ID = 254  # MAVLink system ids are one byte; 255 is by convention the ground station
HEARTBEAT_PERIOD_S = 1.0  # wall clock, as vehicles send it
_MAX_SLEEP_S = 0.05  # sleep in short steps so that a stop request is honoured quickly


@dataclass(frozen=True)
class DroneStream:
    """One drone's states to send, in log order (all arrays (m, ...))."""

    drone: int  # 0-based
    times_s: np.ndarray  # (m,) show time
    geodetic: np.ndarray  # (m, 3) latitude_deg, longitude_deg, altitude_amsl_m
    relative_alt_m: np.ndarray  # (m,) above the drone's home
    local_ned_m: np.ndarray  # (m, 3) from the drone's home
    velocity_ned_mps: np.ndarray  # (m, 3) at the drone's home
    attitude_rpy_rad: np.ndarray  # (m, 3) roll, pitch, yaw (clockwise from north)
    armed: np.ndarray  # (m,) bool


@dataclass
class ReplayStats:
    messages: int = 0
    samples: int = 0
    loops: int = 0
    wall_s: float = 0.0


def parse_drones(text: str, n_drones: int) -> list[int]:
    """'1-4,7' (drone numbers as in drone_NNN, = system ids) -> 0-based indices [0, 1, 2, 3, 6]."""
    chosen: set[int] = set()
    for part in (p.strip() for p in text.split(",")):
        if not part:
            continue
        first, _, last = part.partition("-")
        try:
            low, high = int(first), int(last or first)
        except ValueError:
            raise LogError(
                f"--drones: '{part}' is not a drone number or range such as 1-4"
            ) from None
        if not 1 <= low <= high <= n_drones:
            raise LogError(f"--drones: '{part}' is outside the log's drones 1 to {n_drones}")
        chosen.update(range(low - 1, high))
    if not chosen:
        raise LogError("--drones: no drone chosen")
    return sorted(chosen)


def streams(
    log: ShowLog,
    *,
    source: Source = "auto",
    drones: list[int] | None = None,
    start_s: float | None = None,
    end_s: float | None = None,
) -> list[DroneStream]:
    """The states each chosen drone will send, from the telemetry or the plan, within [start, end]."""
    use_telemetry = source == "telemetry" or (source == "auto" and log.telemetry is not None)
    if use_telemetry and log.telemetry is None:
        raise LogError(
            f"{log.path}: --source telemetry, but the log holds no telemetry (it is a plan)"
        )
    chosen = list(range(log.n_drones)) if drones is None else drones
    if chosen and max(chosen) + 1 > MAX_SYSTEM_ID:
        raise LogError(
            f"{log.path}: {drone_name(max(chosen))} would need system id {max(chosen) + 1}; MAVLink "
            f"system ids end at {MAX_SYSTEM_ID} (255 is the ground station's)",
            hint=f"replay at most {MAX_SYSTEM_ID} drones at a time, e.g. --drones 1-{min(log.n_drones, MAX_SYSTEM_ID)}",
        )
    meta = log.meta  # show.json layout
    homes = np.asarray(meta["homes_m"], dtype=float).reshape(-1, 3)
    if len(homes) < log.n_drones:
        raise LogError(
            f"{log.path}: the show metadata lists {len(homes)} homes for {log.n_drones} drones"
        )
    o = meta["origin"]
    origin: geo.Origin = (
        float(o["latitude_deg"]),
        float(o["longitude_deg"]),
        float(o["altitude_amsl_m"]),
    )
    heading = float(meta["heading_deg"])
    out = []
    for drone in chosen:
        if use_telemetry:
            assert log.telemetry is not None
            rows = sorted(
                (s for s in log.telemetry.samples if s.drone == drone), key=lambda s: s.t_s
            )
            times = np.array([s.t_s for s in rows])
            positions = np.array([s.position_m for s in rows]).reshape(-1, 3)
            velocities = np.array([s.velocity_mps for s in rows]).reshape(-1, 3)
            attitude = np.array([s.attitude_rpy_rad for s in rows]).reshape(-1, 3)
            armed = np.array([s.armed for s in rows], dtype=bool)
        else:
            planned = log.planned
            times = planned.times_s
            positions, velocities = planned.positions_m[drone], planned.velocities_mps[drone]
            # The plan has no attitude: level, facing the show's +x.
            attitude = np.zeros((len(times), 3))
            attitude[:, 2] = math.radians(heading)
            armed = np.ones(len(times), dtype=bool)
        keep = np.ones(len(times), dtype=bool)
        if start_s is not None:
            keep &= times >= start_s - 1e-9
        if end_s is not None:
            keep &= times <= end_s + 1e-9
        times, positions, velocities, attitude, armed = (
            a[keep] for a in (times, positions, velocities, attitude, armed)
        )
        home = tuple(float(v) for v in geo.show_to_geodetic(homes[drone], origin, heading))
        home_origin: geo.Origin = (home[0], home[1], home[2])
        geodetic = geo.show_to_geodetic(positions, origin, heading).reshape(-1, 3)
        out.append(
            DroneStream(
                drone=drone,
                times_s=times,
                geodetic=geodetic,
                relative_alt_m=geodetic[:, 2] - home[2],
                local_ned_m=geo.show_to_home_ned(positions, origin, heading, home_origin).reshape(
                    -1, 3
                ),
                velocity_ned_mps=geo.show_vectors_to_home_ned(
                    velocities, origin, heading, home_origin
                ).reshape(-1, 3),
                attitude_rpy_rad=attitude,
                armed=armed,
            )
        )
    if not any(len(s.times_s) for s in out):
        window = (
            f" between {start_s} s and {end_s} s"
            if start_s is not None or end_s is not None
            else ""
        )
        raise LogError(
            f"{log.path}: nothing to replay{window}; the log spans "
            f"{(log.first_ns - log.start_epoch_ns) / 1e9:.1f} s to "
            f"{(log.last_ns - log.start_epoch_ns) / 1e9:.1f} s of show time"
        )
    return out


def _schedule(drone_streams: list[DroneStream]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All samples in time order: times (N,), stream index (N,), row in that stream (N,)."""
    times = np.concatenate([s.times_s for s in drone_streams])
    which = np.concatenate([np.full(len(s.times_s), k) for k, s in enumerate(drone_streams)])
    rows = np.concatenate([np.arange(len(s.times_s)) for s in drone_streams])
    order = np.argsort(times, kind="stable")
    return times[order], which[order], rows[order]


def open_link(target: str) -> mavutil.mavfile:
    try:
        return open_peer_link(target, source_component=0)  # bound to the target's interface
    except Exception as exc:  # pymavlink raises whatever its transport raises
        raise LinkError(
            f"cannot open {target}: {exc}",
            hint="use udpout:HOST:PORT (a ground station listening), tcp:HOST:PORT or a "
            "serial device",
        ) from exc


class _Sender:
    """One MAVLink encoder per drone over a shared link: own system id, own sequence numbers."""

    def __init__(self, link: mavutil.mavfile, drone_streams: list[DroneStream]) -> None:
        self.encoders = [
            mavlink.MAVLink(link, srcSystem=s.drone + 1, srcComponent=1) for s in drone_streams
        ]
        for encoder in self.encoders:
            encoder.robust_parsing = True
        self.messages = 0

    def heartbeat(self, k: int, armed: bool) -> None:
        mode = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
        if armed:
            mode |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        self.encoders[k].heartbeat_send(
            mavlink.MAV_TYPE_QUADROTOR,
            mavlink.MAV_AUTOPILOT_GENERIC,
            mode,
            0,
            mavlink.MAV_STATE_ACTIVE,
        )
        self.messages += 1

    def state(self, k: int, stream: DroneStream, row: int, boot_ms: int) -> None:
        lat, lon, alt = stream.geodetic[row]
        north, east, down = stream.local_ned_m[row]
        vn, ve, vd = stream.velocity_ned_mps[row]
        roll, pitch, yaw = stream.attitude_rpy_rad[row]
        encoder = self.encoders[k]
        heading_cdeg = round(math.degrees(yaw) * 100) % 36000
        encoder.global_position_int_send(
            boot_ms,
            round(lat * 1e7),
            round(lon * 1e7),
            round(alt * 1000),
            round(stream.relative_alt_m[row] * 1000),
            _cm(vn),
            _cm(ve),
            _cm(vd),
            heading_cdeg,
        )
        encoder.local_position_ned_send(
            boot_ms, float(north), float(east), float(down), float(vn), float(ve), float(vd)
        )
        # Yaw in ATTITUDE is -pi..pi; body rates are not known from a log.
        wrapped_yaw = math.atan2(math.sin(yaw), math.cos(yaw))
        encoder.attitude_send(boot_ms, float(roll), float(pitch), wrapped_yaw, 0.0, 0.0, 0.0)
        self.messages += 3


def _cm(value_mps: float) -> int:
    return max(-32768, min(32767, round(value_mps * 100)))


def replay(
    drone_streams: list[DroneStream],
    link: mavutil.mavfile,
    *,
    rate: float = 1.0,
    loop: bool = False,
    stop: threading.Event | None = None,
    progress: Callable[[float], None] | None = None,
) -> ReplayStats:
    """Send the streams in log time scaled by 1/rate; with `loop`, start over until `stop` is set."""
    if not (math.isfinite(rate) and rate > 0):
        raise LogError(f"--rate must be a positive factor, got {rate}")
    stop = stop or threading.Event()
    times, which, rows = _schedule(drone_streams)
    sender = _Sender(link, drone_streams)
    stats = ReplayStats()
    t_first, span = float(times[0]), float(times[-1] - times[0])
    started = time.monotonic()
    boot_offset_ms = 0
    last_heartbeat = -math.inf
    last_row = [0] * len(
        drone_streams
    )  # per stream, the row sent last (its armed state goes in HEARTBEAT)
    while True:
        loop_start = time.monotonic()
        for index in range(len(times)):
            due = loop_start + (times[index] - t_first) / rate
            while (wait := due - time.monotonic()) > 0:
                if stop.wait(min(wait, _MAX_SLEEP_S)):
                    break
            if stop.is_set():
                break
            now = time.monotonic()
            if now - last_heartbeat >= HEARTBEAT_PERIOD_S:
                for k, s in enumerate(drone_streams):
                    sender.heartbeat(k, bool(s.armed[last_row[k]]) if len(s.armed) else False)
                last_heartbeat = now
            k = int(which[index])
            last_row[k] = int(rows[index])
            sender.state(
                k,
                drone_streams[k],
                last_row[k],
                boot_offset_ms + round((times[index] - t_first) * 1000),
            )
            stats.samples += 1
            if progress is not None:
                progress((times[index] - t_first) / span if span > 0 else 1.0)
        stats.loops += 1
        if not loop or stop.is_set():
            break
        boot_offset_ms += round(span * 1000) + 1
    stats.messages = sender.messages
    stats.wall_s = time.monotonic() - started
    return stats


def describe(drone_streams: list[DroneStream]) -> str:
    names = [drone_name(s.drone) for s in drone_streams]
    shown = ", ".join(names[:4]) + (f", ... ({len(names)} drones)" if len(names) > 4 else "")
    return shown
