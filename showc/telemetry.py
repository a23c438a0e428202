"""Flown telemetry as data: what the drones reported during a flight.

Produced by `showc fly` (from the vehicles' MAVLink telemetry) and by the fake-vehicle
fleet (from its own simulation); consumed by the MCAP flight-log writer and `showc inspect`.
Positions are in the show frame (metres, ENU before heading), so that flown and planned
compare directly.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class TelemetrySample:
    drone: int  # 0-based index; MAVLink system id is drone + 1
    t_s: float  # seconds since the show's start (the flight clock)
    position_m: np.ndarray  # (3,) show frame
    velocity_mps: np.ndarray  # (3,) show frame
    attitude_rpy_rad: np.ndarray  # (3,) roll, pitch, yaw (yaw from north, clockwise)
    mode: str  # e.g. "GUIDED", "AUTO", "LAND"
    armed: bool
    link_quality: float  # 0-1: share of expected messages received over the last second


@dataclass
class FlownTelemetry:
    """All samples of one flight, in arrival order."""

    start_epoch_s: float  # wall-clock time (Unix seconds) of the show's t = 0
    drones: int
    samples: list[TelemetrySample] = field(default_factory=list)

    def add(self, sample: TelemetrySample) -> None:
        self.samples.append(sample)

    def tracks(self) -> dict[int, tuple[np.ndarray, np.ndarray]]:
        """Every reporting drone's times (m,) and positions (m, 3), sorted by time (one pass)."""
        if not self.samples:
            return {}
        drones = np.array([s.drone for s in self.samples])
        times = np.array([s.t_s for s in self.samples], dtype=float)
        positions = np.stack([s.position_m for s in self.samples]).astype(float)
        order = np.lexsort((times, drones))  # by drone, then time (stable: arrival order)
        drones, times, positions = drones[order], times[order], positions[order]
        cuts = np.flatnonzero(np.diff(drones)) + 1
        return {
            int(d[0]): (t, p)
            for d, t, p in zip(
                np.split(drones, cuts),
                np.split(times, cuts),
                np.split(positions, cuts),
                strict=True,
            )
        }

    def track(self, drone: int) -> tuple[np.ndarray, np.ndarray]:
        """One drone's times (m,) and positions (m, 3), sorted by time."""
        rows = sorted((s for s in self.samples if s.drone == drone), key=lambda s: s.t_s)
        if not rows:
            return np.empty(0), np.empty((0, 3))
        return np.array([s.t_s for s in rows]), np.stack([s.position_m for s in rows])
