"""Recording what a fake fleet flies, as `FlownTelemetry` for a flight log.

The fleet's vehicles simulate positions in the NED frame of their homes; the recorder turns
them into the show frame (through pymap3d, like everything geodetic here) so that a log of a
rehearsal compares with the plan directly.

Time: samples are taken on the fleet's monotonic clock from the first arming. The show clock
comes from `showc fly` itself: every setpoint it streams carries the flight clock in its
time_boot_ms field (show time + `FLIGHT_CLOCK_OFFSET_S`, in ms). The recorder keeps, over
every setpoint any vehicle received, the smallest (arrival - stamped show time): the
least-delayed datagram, so show time = fleet clock - that offset, with the link's smallest
delay as the only error. A fleet that never received a stamped setpoint (flown in AUTO, say)
has no show clock: its log counts from the first arming, and says so.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

from showc import geo
from showc.mavlink.fly import FLIGHT_CLOCK_OFFSET_S
from showc.telemetry import FlownTelemetry, TelemetrySample

if TYPE_CHECKING:
    from showc.mavlink.fake.vehicle import FakeVehicle

Origin = tuple[float, float, float]


def show_zero(vehicles: list[FakeVehicle], known: float | None) -> float | None:
    """Show time 0 on the monotonic clock from the setpoints fly stamped (the least-delayed
    one so far, `known` included); None while no stamped setpoint has arrived."""
    for v in vehicles:
        stamp = v.setpoint_stamp
        if stamp is not None and stamp[0] > 0:
            zero = stamp[1] - (stamp[0] / 1000.0 - FLIGHT_CLOCK_OFFSET_S)
            if known is None or zero < known:
                known = zero
    return known


class FleetRecorder:
    """Samples every vehicle at `rate_hz` once any vehicle has armed."""

    def __init__(
        self, drones: int, origin: Origin, heading_deg: float, rate_hz: float = 10.0
    ) -> None:
        self.origin = origin
        self.heading_deg = heading_deg
        self.period_s = 1.0 / rate_hz
        self.telemetry = FlownTelemetry(start_epoch_s=0.0, drones=drones)
        self._t0: float | None = None  # monotonic time of the first arming (t_s = 0 there)
        self._next = 0.0
        # smallest (arrival - stamped show time) of fly's setpoints: show time 0 on the
        # monotonic clock; None until a stamped setpoint arrived
        self.show_zero_s: float | None = None

    def sample(self, vehicles: list[FakeVehicle], now: float) -> None:
        """Called from the fleet's thread every tick; records at most once per period."""
        self.show_zero_s = show_zero(vehicles, self.show_zero_s)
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

    def on_flight_clock(self, start_s: float, end_s: float) -> tuple[FlownTelemetry, bool]:
        """The recorded samples on the show clock, those from show time start_s to end_s (the
        span `showc fly` flies: before it, a takeoff the plan does not describe). Returns
        (telemetry, True) when fly's clock was received; without it (the samples counted from
        the first arming, unclipped, False)."""
        recorded = self.telemetry
        if self.show_zero_s is None or self._t0 is None:
            return recorded, False
        shift = self.show_zero_s - self._t0  # t_s of show time 0
        out = FlownTelemetry(start_epoch_s=recorded.start_epoch_s + shift, drones=recorded.drones)
        for s in recorded.samples:
            t_show = s.t_s - shift
            if start_s - 1e-9 <= t_show <= end_s + 1e-9:
                out.add(replace(s, t_s=t_show))
        return out, True
