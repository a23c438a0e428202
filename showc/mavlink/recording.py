"""Recording what a fake fleet flies, as `FlownTelemetry` for a flight log.

The fleet's vehicles simulate positions in the NED frame of their homes; the recorder turns
them into the show frame (through pymap3d, like everything geodetic here) so that a log of a
rehearsal compares with the plan directly. The vehicles have no show clock: samples count
from the first arming, and `align_to_plan` moves time 0 to where the flight matches the plan.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

from showc import geo
from showc.telemetry import FlownTelemetry, TelemetrySample
from showc.trajectory import ShowTrajectory

if TYPE_CHECKING:
    from showc.mavlink.fake.vehicle import FakeVehicle

Origin = tuple[float, float, float]


class FleetRecorder:
    """Samples every vehicle at `rate_hz` once any vehicle has armed."""

    def __init__(
        self, drones: int, origin: Origin, heading_deg: float, rate_hz: float = 10.0
    ) -> None:
        self.origin = origin
        self.heading_deg = heading_deg
        self.period_s = 1.0 / rate_hz
        self.telemetry = FlownTelemetry(start_epoch_s=0.0, drones=drones)
        self._t0: float | None = None  # monotonic time of show time 0
        self._next = 0.0

    def sample(self, vehicles: list[FakeVehicle], now: float) -> None:
        """Called from the fleet's thread every tick; records at most once per period."""
        if self._t0 is None:
            if not any(v.armed for v in vehicles):
                return
            self._t0 = now
            self.telemetry.start_epoch_s = time.time() - (time.monotonic() - now)
            self._next = now
        if now < self._next:
            return
        self._next += self.period_s * max(1, math.floor((now - self._next) / self.period_s) + 1)
        t_s = now - self._t0
        for v in vehicles:
            position = geo.home_ned_to_show(v.position_ned_m, self.origin, self.heading_deg, v.home)
            velocity = geo.home_ned_vectors_to_show(
                v.velocity_ned_mps, self.origin, self.heading_deg, v.home
            )
            self.telemetry.add(
                TelemetrySample(
                    drone=v.index,
                    t_s=t_s,
                    position_m=np.asarray(position, dtype=float),
                    velocity_mps=np.asarray(velocity, dtype=float),
                    attitude_rpy_rad=np.array([0.0, 0.0, v.yaw_rad]),
                    mode=v.mode_name,
                    armed=v.armed,
                    link_quality=float("nan"),  # the vehicle side does not measure its link
                )
            )


def planned_positions(
    trajectory: ShowTrajectory, drones: np.ndarray, t_s: np.ndarray
) -> np.ndarray:
    """Exact planned positions (m, 3) of drones[i] at t_s[i] (clamped to the show)."""
    times = trajectory.times_s
    t = np.clip(t_s, times[0], times[-1])
    k = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)
    tau = (t - times[k])[:, None]
    a = trajectory.accelerations_mps2[drones, k]
    return (
        trajectory.positions_m[drones, k]
        + trajectory.velocities_mps[drones, k] * tau
        + 0.5 * a * tau * tau
    )


def align_to_plan(
    telemetry: FlownTelemetry, trajectory: ShowTrajectory, step_s: float = 0.05
) -> FlownTelemetry:
    """The samples of the planned span, show time 0 moved to where the flight best matches the plan.

    A fake fleet has no show clock of its own (the first arming is only a guess: a show that
    starts in the air is preceded by a climb), so a rehearsal log is aligned by the time shift
    that minimizes the mean squared distance to the plan.
    """
    if not telemetry.samples:
        return telemetry
    drones = np.array([s.drone for s in telemetry.samples])
    t = np.array([s.t_s for s in telemetry.samples])
    p = np.stack([s.position_m for s in telemetry.samples])
    duration = trajectory.duration_s

    def misfit(shift: float) -> float:
        inside = (t - shift >= 0.0) & (t - shift <= duration)
        if inside.sum() < len(t) * 0.25 * min(1.0, duration / max(t.max(), 1e-9)):
            return float("inf")
        error = p[inside] - planned_positions(trajectory, drones[inside], t[inside] - shift)
        return float((error**2).sum(axis=1).mean())

    coarse = np.arange(0.0, max(t.max() - duration, 0.0) + step_s, step_s * 4)
    best = min(coarse, key=misfit)
    fine = np.arange(max(0.0, best - 4 * step_s), best + 4 * step_s, step_s / 5)
    shift = float(min(fine, key=misfit))
    out = FlownTelemetry(start_epoch_s=telemetry.start_epoch_s + shift, drones=telemetry.drones)
    for s in telemetry.samples:
        # Only the planned span: before a show that starts in the air there is a climb, after
        # one that ends in the air a landing, neither of which the plan describes.
        if -step_s <= s.t_s - shift <= duration + step_s:
            out.add(replace(s, t_s=s.t_s - shift))
    return out
