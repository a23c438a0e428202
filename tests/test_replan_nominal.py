"""`fly --replan`'s live loop on a virtual clock: the fake vehicles' flight in seeded wind.

The paper show's 16 drones fly the fake vehicles' GUIDED airframe (`showc.mavlink.fake`: the
multicopter model under ArduCopter's position P / velocity PI loops, as with `--wind`) in a
steady 8 m/s wind from the east with seeded turbulence, once on the compiled setpoints (plain
`fly`) and once on the setpoints of `LiveReplanner` (`fly --replan`), which re-plans from the
telemetry every 0.1 s. No sockets and no wall clock: telemetry is handed to the replanner as
the vehicles' reports, the re-plans run to completion at their instants, so the flight is the
same on a loaded machine. Seen with re-plans that started from the measured state: the MPC's
target moved onto the drone at every re-plan and its disturbance estimate ran away: 16 m off
the plan, plain `fly` 0.63 m.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from showc import geo
from showc.compiled.mission import read_setpoints
from showc.compiled.show import CompiledShow, read_compiled
from showc.flown import deviation_from_plan, min_flown_separation
from showc.mavlink.fake import DEFAULT_LIMITS, homes_for_show
from showc.mavlink.fake.physics import Airframe, PointMass, Setpoint
from showc.mavlink.fly import TYPE_MASK_PVA_YAW, state_at
from showc.mavlink.replan import LiveReplanner
from showc.mavlink.vehicle import Report
from showc.names import drone_name
from showc.simulate import TrackGains
from showc.telemetry import FlownTelemetry, TelemetrySample
from showc.wind import Turbulence, WindField, WindSpec

pytestmark = pytest.mark.timeout(120)

WIND = WindSpec(speed_mps=8.0, from_deg=90.0, turbulence=Turbulence(2.0, seed=1))
DT_S = 0.01  # the vehicles' physics step
REPORT_EVERY = 5  # telemetry and setpoints at 20 Hz
REPLAN_EVERY = 10  # re-plans at 10 Hz


class _Clock:
    """Vehicle time is the show time (ms): the replanner's local clock is the show clock."""

    def mapping(self) -> tuple[float, float]:
        return (0.0, 0.0)

    def to_local(self, boot_ms: np.ndarray) -> np.ndarray:
        return np.asarray(boot_ms, dtype=float) / 1000.0


class _Link:
    """What LiveReplanner reads of a vehicle: its position reports (home NED)."""

    def __init__(self) -> None:
        self.reports: list[Report] = []
        self.clock = _Clock()
        self.ned_m = np.zeros(3)
        self.velocity_mps = np.zeros(3)

    def report(self, t_s: float, mass: PointMass) -> None:
        self.ned_m, self.velocity_mps = mass.position_ned_m.copy(), mass.velocity_ned_mps.copy()
        self.reports.append(
            Report(round(t_s * 1000), t_s, self.ned_m, self.velocity_mps, np.zeros(3), 4, True, 1.0)
        )


def _fly(show: CompiledShow, replan: bool) -> FlownTelemetry:
    n = show.n_drones
    tables = [
        read_setpoints(show.folder / "drones" / f"{drone_name(i)}.setpoints.csv") for i in range(n)
    ]
    wind = WindField(WIND, n, heading_deg=90.0)  # each vehicle's home ENU, as the fake fleet
    t0 = float(show.trajectory.times_s[0])
    end = float(show.trajectory.times_s[-1]) + 1.0
    masses = []
    for table in tables:
        mass = PointMass(DEFAULT_LIMITS, Airframe(show.vehicle, TrackGains()))
        mass.position_ned_m = state_at(table, t0)[0].copy()
        masses.append(mass)
    links = [_Link() for _ in range(n)]
    homes = homes_for_show(show.origin, show.heading_deg, show.homes_m)
    replanner = LiveReplanner(show, links, homes, 0.1, 2.0) if replan else None  # type: ignore[arg-type]
    telemetry = FlownTelemetry(start_epoch_s=0.0, drones=n)
    try:
        for k in range(round((end - t0) / DT_S) + 1):
            t = t0 + k * DT_S
            for mass, flow in zip(masses, wind.at(t), strict=True):
                assert mass.airframe is not None
                mass.airframe.wind_enu_mps = flow
                if k == 0:
                    mass.airframe.trim(np.zeros(3))  # settled in the wind before the show
            if k % REPORT_EVERY == 0:
                for i, (mass, link) in enumerate(zip(masses, links, strict=True)):
                    link.report(t, mass)
                    p, v = _show_state(show, homes[i], mass)
                    telemetry.add(TelemetrySample(i, t, p, v, np.zeros(3), "GUIDED", True, 1.0))
            if replanner is not None and k % REPLAN_EVERY == 0:
                replanner.replan(t, t)
            if k % REPORT_EVERY == 0:
                streamed = replanner.setpoints(t) if replanner is not None else None
                for i, (mass, table) in enumerate(zip(masses, tables, strict=True)):
                    p, v, a, _yaw = state_at(table, t)
                    if streamed is not None and streamed[3][i]:
                        p, v, a = streamed[0][i], streamed[1][i], streamed[2][i]
                    mass.setpoint = Setpoint(p, v, a, TYPE_MASK_PVA_YAW, t)
            for mass in masses:
                mass.track(t, DT_S)
            wind.advance(DT_S)
    finally:
        if replanner is not None:
            replanner.stop()
    return telemetry


def _show_state(show: CompiledShow, home, mass: PointMass) -> tuple[np.ndarray, np.ndarray]:
    """A vehicle's position and velocity (3,) each in the show frame (telemetry's frame)."""
    p = geo.home_ned_to_show(mass.position_ned_m[None], show.origin, show.heading_deg, home)[0]
    v = geo.home_ned_vectors_to_show(
        mass.velocity_ned_mps[None], show.origin, show.heading_deg, home
    )[0]
    return p, v


@pytest.fixture(scope="module")
def flights(compiled_paper: Path) -> tuple[CompiledShow, FlownTelemetry, FlownTelemetry]:
    show = read_compiled(compiled_paper)
    return show, _fly(show, replan=False), _fly(show, replan=True)


def test_replan_flies_no_worse_than_plain_fly_in_wind(flights) -> None:
    show, plain, replanned = flights
    plain_deviation = deviation_from_plan(show.trajectory, plain)[0]
    plain_separation = min_flown_separation(plain)[0]
    deviation = deviation_from_plan(show.trajectory, replanned)[0]
    separation = min_flown_separation(replanned)[0]
    figures = f"plain {plain_deviation:.3f} m / {plain_separation:.3f} m, --replan "
    figures += f"{deviation:.3f} m / {separation:.3f} m"
    # what the wind does to plain fly here: the test's premise
    assert plain_separation < show.safety_distance_m and plain_deviation > 0.5, figures
    # the autopilot tracks the MPC's targets as it tracks the plan's, and the targets keep
    # SAFETY_MARGIN_M more apart (measured: plain 0.629 m / 2.824 m, --replan 0.571 m /
    # 2.870 m; re-planned from the measured state: 16.0 m / 2.863 m)
    assert deviation <= plain_deviation + 0.05, figures
    assert separation >= plain_separation + 0.02, figures
