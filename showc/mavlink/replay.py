"""Replay recorded or planned drone states as MAVLink: one system id per drone.

Per sample and drone: GLOBAL_POSITION_INT, LOCAL_POSITION_NED (north-east-down from the
drone's home, as a vehicle's EKF origin on its pad) and ATTITUDE; a HEARTBEAT per drone once a
second of wall-clock time. Drone i (drone_{i+1:03d}) sends as system id i + 1, component 1,
each with its own sequence numbers, so a ground station sees a fleet. Timing follows the
log's times divided by `rate`, as `ros2 bag play` does; time_boot_ms is the log time since
the replay's first sample.

Input is typed arrays (`DroneTrack`, show frame), from a flight's telemetry or a plan: this
module does not read logs (`showc replay` reads them with `showc.mcaplog` and hands the arrays
over).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from showc import geo
from showc.errors import LinkError, LogError
from showc.mavlink import mavlink, mavutil
from showc.mavlink.link import open_link as open_peer_link
from showc.names import drone_name
from showc.telemetry import FlownTelemetry
from showc.trajectory import ShowTrajectory

MAX_SYSTEM_ID = 254  # MAVLink system ids are one byte; 255 is by convention the ground station
HEARTBEAT_PERIOD_S = 1.0  # wall clock, as vehicles send it
_MAX_SLEEP_S = 0.05  # sleep in short steps so that a stop request is honoured quickly


@dataclass(frozen=True)
class DroneTrack:
    """One drone's states to replay, show frame, in time order (all arrays (m, ...))."""

    drone: int  # 0-based
    times_s: np.ndarray  # (m,) show time
    positions_m: np.ndarray  # (m, 3)
    velocities_mps: np.ndarray  # (m, 3)
    attitude_rpy_rad: np.ndarray  # (m, 3) roll, pitch, yaw (clockwise from north)
    armed: np.ndarray  # (m,) bool


@dataclass(frozen=True)
class ShowFrame:
    """Where the show frame is on the Earth, and each drone's home in it."""

    origin: geo.Origin  # latitude_deg, longitude_deg, altitude_amsl_m
    heading_deg: float  # compass bearing of the show frame's +x axis
    homes_m: np.ndarray  # (n, 3) show frame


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


def check_system_ids(drones: list[int], n_drones: int, where: str) -> None:
    """Every chosen drone needs a system id of its own (1-254)."""
    if drones and max(drones) + 1 > MAX_SYSTEM_ID:
        raise LogError(
            f"{where}: {drone_name(max(drones))} would need system id {max(drones) + 1}; MAVLink "
            f"system ids end at {MAX_SYSTEM_ID} (255 is the ground station's)",
            hint=f"replay at most {MAX_SYSTEM_ID} drones at a time, e.g. --drones 1-{min(n_drones, MAX_SYSTEM_ID)}",
        )


def telemetry_tracks(telemetry: FlownTelemetry, drones: list[int]) -> list[DroneTrack]:
    """The chosen drones' reports, each drone's in time order."""
    rows_of: dict[int, list] = {drone: [] for drone in drones}
    for sample in telemetry.samples:
        if sample.drone in rows_of:
            rows_of[sample.drone].append(sample)
    out = []
    for drone in drones:
        rows = sorted(rows_of[drone], key=lambda s: s.t_s)
        out.append(
            DroneTrack(
                drone=drone,
                times_s=np.array([s.t_s for s in rows], dtype=float),
                positions_m=np.array([s.position_m for s in rows], dtype=float).reshape(-1, 3),
                velocities_mps=np.array([s.velocity_mps for s in rows], dtype=float).reshape(-1, 3),
                attitude_rpy_rad=np.array([s.attitude_rpy_rad for s in rows], dtype=float).reshape(
                    -1, 3
                ),
                armed=np.array([s.armed for s in rows], dtype=bool),
            )
        )
    return out


def plan_tracks(
    trajectory: ShowTrajectory, heading_deg: float, drones: list[int]
) -> list[DroneTrack]:
    """The chosen drones' planned states at the trajectory's samples: armed, level, facing the
    show's +x (the plan has no attitude)."""
    times = trajectory.times_s
    attitude = np.zeros((len(times), 3))
    attitude[:, 2] = math.radians(heading_deg)
    return [
        DroneTrack(
            drone=drone,
            times_s=times,
            positions_m=trajectory.positions_m[drone],
            velocities_mps=trajectory.velocities_mps[drone],
            attitude_rpy_rad=attitude,
            armed=np.ones(len(times), dtype=bool),
        )
        for drone in drones
    ]


def within(track: DroneTrack, start_s: float | None, end_s: float | None) -> DroneTrack:
    """The track's samples between start_s and end_s (either may be None: no bound)."""
    keep = np.ones(len(track.times_s), dtype=bool)
    if start_s is not None:
        keep &= track.times_s >= start_s - 1e-9
    if end_s is not None:
        keep &= track.times_s <= end_s + 1e-9
    return DroneTrack(
        track.drone,
        track.times_s[keep],
        track.positions_m[keep],
        track.velocities_mps[keep],
        track.attitude_rpy_rad[keep],
        track.armed[keep],
    )


def _check_finite(track: DroneTrack, where: str) -> None:
    """A state that is not a finite number cannot be sent: refuse it, naming drone and time."""
    fields = {
        "time": track.times_s[:, None],
        "position": track.positions_m,
        "velocity": track.velocities_mps,
        "attitude": track.attitude_rpy_rad,
    }
    for name, values in fields.items():
        bad = ~np.isfinite(values).all(axis=1)
        if bad.any():
            row = int(np.argmax(bad))
            raise LogError(
                f"{where}: {drone_name(track.drone)}'s {name} at sample {row} "
                f"(t = {track.times_s[row]} s) is not finite; nothing was sent"
            )


def streams(tracks: list[DroneTrack], frame: ShowFrame, where: str) -> list[DroneStream]:
    """The MAVLink states of each track: geodetic, and north-east-down from the drone's home.
    `where` (the log) names the source in errors."""
    origin, heading = frame.origin, frame.heading_deg
    out = []
    for track in tracks:
        _check_finite(track, where)
        home = tuple(
            float(v) for v in geo.show_to_geodetic(frame.homes_m[track.drone], origin, heading)
        )
        home_origin: geo.Origin = (home[0], home[1], home[2])
        positions = track.positions_m
        geodetic = geo.show_to_geodetic(positions, origin, heading).reshape(-1, 3)
        out.append(
            DroneStream(
                drone=track.drone,
                times_s=track.times_s,
                geodetic=geodetic,
                relative_alt_m=geodetic[:, 2] - home[2],
                local_ned_m=geo.show_to_home_ned(positions, origin, heading, home_origin).reshape(
                    -1, 3
                ),
                velocity_ned_mps=geo.show_vectors_to_home_ned(
                    track.velocities_mps, origin, heading, home_origin
                ).reshape(-1, 3),
                attitude_rpy_rad=track.attitude_rpy_rad,
                armed=track.armed,
            )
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
    """The link the replay sends on (udpout:HOST:PORT, tcp:HOST:PORT, a serial device): the one
    place where the replay opens its socket."""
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
