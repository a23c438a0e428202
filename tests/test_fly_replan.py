"""`showc fly --replan` against fake vehicles that fly the multicopter model in wind.

A four-drone show (a 3.2 m square to a line; the planner passes drone_001 and drone_003 at
3.017 m) under a seeded gust from the east while the square opens. The re-planning runs in
real time on a shared machine, so the test asserts what holds however loaded it is: the
flight completes with the re-plan figures, the MPC's drones keep their separation and stay near
the plan. Whether --replan beats plain `fly` under the same wind is a bench question
(bench/sitl_wind.py prints both side by side); here it is not asserted.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from showc.cli import app
from showc.compiled.show import read_compiled
from showc.mavlink.fake import FakeFleet, homes_for_show
from showc.mavlink.fake.physics import Airframe, PointMass, Setpoint
from showc.simulate import TrackGains
from showc.vehicle import VehicleParams
from showc.wind import Gust, WindSpec

pytestmark = pytest.mark.timeout(180)

SHOW = """\
showc: 1
show:
  name: "Four drones: square to line"
  origin: {latitude_deg: 47.397742, longitude_deg: 8.545594, altitude_amsl_m: 488.0}
  heading_deg: 90.0
fleet:
  drones: 4
  homes:
    grid: {rows: 2, columns: 2, spacing_m: 3.2, origin_m: [-1.6, -1.6]}
  limits: {max_speed_xy_mps: 8.0, max_speed_up_mps: 3.0, max_speed_down_mps: 2.0,
           max_accel_mps2: 6.0, min_altitude_m: 2.0, max_altitude_m: 60.0}
  safety_distance_m: 3.0
formations:
  - name: square
    shape: {grid: {rows: 2, columns: 2, spacing_m: 3.2}}
    offset_m: [0.0, 0.0, 10.0]
  - name: line
    shape: {line: {count: 4, spacing_m: 3.2, direction: [0.0, 1.0, 0.0]}}
    offset_m: [0.0, 0.0, 10.0]
timeline:
  step_s: 0.1
  keyframes:
    - {formation: square, hold_s: 0.0}
    - {formation: line, transition_s: 3.0, hold_s: 0.0}
"""
# A control period the loaded CI machine keeps (a re-plan of four drones takes 10-150 ms
# there); the default 0.1 s is for the bench, which counts the misses.
PERIOD_S = 0.25
GUST = WindSpec(gust=Gust(speed_mps=4.0, from_deg=90.0, onset_s=0.8, rise_s=0.5))


@pytest.fixture(scope="module")
def compiled(tmp_path_factory) -> Path:
    from showc.compile import compile_show

    folder = tmp_path_factory.mktemp("replan")
    script = folder / "four.yaml"
    script.write_text(SHOW)
    compile_show(script, folder / "out")
    return folder / "out"


def test_airframe_is_pushed_by_the_wind_and_comes_back() -> None:
    # A fake vehicle holding 10 m up as a 6 m/s wind from the east sets in: drag pushes it
    # west (NED east negative), the autopilot's integrator brings it back.
    airframe = Airframe(VehicleParams(), TrackGains())
    mass = PointMass(read_limits(), airframe)
    mass.position_ned_m = np.array([0.0, 0.0, -10.0])
    mass.hold_point_m = mass.position_ned_m.copy()
    airframe.wind_enu_mps = np.array([-6.0, 0.0, 0.0])
    east = []
    for _ in range(500):
        mass.hold(0.02)
        east.append(mass.position_ned_m[1])
    assert min(east) < -0.1  # pushed downwind
    assert abs(east[-1]) < 0.02 and abs(mass.position_ned_m[2] + 10.0) < 0.01  # back, level


def test_airframe_tracks_setpoints_in_calm_air_like_the_point_mass() -> None:
    # No wind: a setpoint 2 m north is reached by both flights within a few centimetres.
    target = Setpoint(np.array([2.0, 0.0, -10.0]), np.zeros(3), np.zeros(3), 0b100000000000, 0.0)
    flights = [
        PointMass(read_limits()),
        PointMass(read_limits(), Airframe(VehicleParams(), TrackGains())),
    ]
    for mass in flights:
        mass.position_ned_m = np.array([0.0, 0.0, -10.0])
        for k in range(400):
            mass.setpoint = Setpoint(
                target.position_m,
                target.velocity_mps,
                target.accel_mps2,
                target.type_mask,
                k * 0.02,
            )
            mass.track(k * 0.02, 0.02)
        assert np.linalg.norm(mass.position_ned_m - target.position_m) < 0.05


def read_limits():
    from showc.mavlink.fake import DEFAULT_LIMITS

    return DEFAULT_LIMITS


def test_fly_replan_on_fake_vehicles_in_a_gust(compiled: Path, tmp_path: Path) -> None:
    from showc.flown import deviation_from_plan, min_flown_separation
    from showc.mcaplog.reader import read_log

    show = read_compiled(compiled)
    base = 24600
    log = tmp_path / "flight.mcap"
    with FakeFleet(
        show.n_drones,
        base,
        homes=homes_for_show(show.origin, show.heading_deg, show.homes_m),
        limits=show.limits,
        boot_scale=0.05,
        wind=GUST,
        vehicle_params=show.vehicle,
    ) as fleet:
        for vehicle in fleet.vehicles:
            vehicle.params["WPNAV_SPEED_UP"] = 300.0
            vehicle.params["LAND_SPEED"] = 200.0
        result = CliRunner().invoke(
            app,
            [
                "fly",
                str(compiled),
                "--base-port",
                str(base),
                "--replan",
                "--control-period",
                str(PERIOD_S),
                "--record",
                str(log),
            ],
            env={"COLUMNS": "200"},
        )
        assert fleet.errors == 0
    assert result.exit_code == 0, result.output
    for row in ("re-plan time median / p99 / max", "deadline misses", "drones re-planned"):
        assert row in result.output
    replans = re.search(r"(\d+) re-plans every 250 ms", result.output)
    assert replans is not None and int(replans.group(1)) >= 5
    assert "0 fallbacks to brake and hold" in result.output
    flown = read_log(log).telemetry
    assert flown is not None and flown.drones == 4
    deviation, drone, _t = deviation_from_plan(show.trajectory, flown)
    separation, _a, _b, _ts = min_flown_separation(flown)
    assert drone >= 0 and deviation <= 1.0, result.output
    assert separation >= show.safety_distance_m - 0.25, result.output
