"""`showc fly`'s drag feed-forward: each drone's wind read from its hover tilt before the show,
and the drag its planned velocity adds in that wind streamed as acceleration feed-forward
(ArduCopter's integrator cancels only the drag at rest: in SITL's 14 m/s wind the drones
lagged the plan by 0.15 s x their speed along it, 0.9 m worst)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_missions_fixtures import PAPER, compile_with_missions, endpoints_for

from showc import vehicle as vm
from showc.compiled.show import read_compiled
from showc.mavlink.fake import FakeFleet, homes_for_show
from showc.mavlink.fly import FlightResult, FlyOptions, fly_show
from showc.mavlink.tilt import attitude_for_thrust, hover_thrust_ne
from showc.wind import Turbulence, WindSpec

# Measured on ArduCopter 4.7 SITL hovering in SIM_WIND_SPD 14 from the east (SIM_WIND_DIR 90)
SITL_ATTITUDE_RAD = np.radians([0.2455, -15.319, 90.33])
SITL_DRAG_PER_MASS_PER_M = 0.0137  # what that tilt implies for 14 m/s


def test_a_drone_leaning_into_the_wind_thrusts_against_it() -> None:
    north, east = hover_thrust_ne(SITL_ATTITUDE_RAD)
    assert east == pytest.approx(2.69, abs=0.01)  # nose down while facing east: thrust east
    assert abs(north) < 0.1
    params = vm.VehicleParams(mass_kg=1.0, drag_coefficient_kg_per_m=SITL_DRAG_PER_MASS_PER_M)
    wind = vm.wind_from_hover_thrust(params, np.array([[north, east]]))[0]
    assert wind[1] == pytest.approx(-14.0, abs=0.1)  # blowing west at 14 m/s
    for yaw_deg in (0.0, 37.0, -120.0):
        thrust = np.array([0.3, -2.1, -vm.GRAVITY_MPS2])
        roll, pitch = attitude_for_thrust(thrust, math.radians(yaw_deg))
        back = hover_thrust_ne(np.array([roll, pitch, math.radians(yaw_deg)]))
        np.testing.assert_allclose(back, thrust[:2], atol=1e-9)


def test_the_drag_change_is_what_the_model_adds_to_the_drag_at_rest() -> None:
    params = vm.VehicleParams()
    rng = np.random.default_rng(4)
    velocities = rng.normal(0.0, 3.0, (6, 3))
    wind = np.array([-14.0, 2.0, 0.0])
    thrust = np.tile([0.0, 0.0, vm.GRAVITY_MPS2], (6, 1))

    def acceleration(v: np.ndarray) -> np.ndarray:
        states = np.hstack([np.zeros((6, 3)), v, thrust])
        dx, _, _ = vm._derivative(
            params, states, np.zeros((6, 3)), np.tile(wind, (6, 1)), np.zeros((6, 3)), False
        )
        return dx[:, 3:6]

    lost = acceleration(velocities) - acceleration(np.zeros((6, 3)))
    np.testing.assert_allclose(vm.drag_change(params, velocities, wind), -lost, atol=1e-12)


@pytest.fixture(scope="module")
def compiled(tmp_path_factory):
    return compile_with_missions(PAPER, tmp_path_factory.mktemp("paper") / "out")


def _fly_in(compiled, wind: WindSpec, options: FlyOptions) -> FlightResult:
    """The show flown on fake vehicles whose airframe flies the model in `wind`."""
    show = read_compiled(compiled)
    fleet = FakeFleet(
        show.n_drones,
        0,
        homes=homes_for_show(show.origin, show.heading_deg, show.homes_m),
        limits=show.limits,
        boot_scale=0.0,
        wind=wind,
        vehicle_params=show.vehicle,
    )
    for vehicle in fleet.vehicles:  # a brisk climb keeps the test short
        vehicle.params["WPNAV_SPEED_UP"] = 300.0
    with fleet:
        return fly_show(show, endpoints_for(fleet), options=options, log=lambda _message: None)


def _deviation(compiled, feed_forward: bool) -> float:
    wind = WindSpec(speed_mps=12.0, from_deg=90.0)
    return _fly_in(
        compiled, wind, FlyOptions(drag_feed_forward=feed_forward, land=False)
    ).deviation[0]


def test_the_feed_forward_takes_the_lag_out_of_a_flight_in_wind(compiled) -> None:
    # The fake airframe flies the multicopter model under ArduCopter-like loops in a steady
    # 12 m/s wind from the east and reports its tilt as ArduCopter does.
    without = _deviation(compiled, feed_forward=False)
    with_it = _deviation(compiled, feed_forward=True)
    print(f"fake airframe, 12 m/s: worst deviation {without:.3f} m without, {with_it:.3f} m with")
    assert with_it < 0.6 * without, (with_it, without)


def test_the_show_waits_for_drones_at_rest_and_names_those_that_never_are(compiled) -> None:
    # In strong turbulence no drone is ever within 0.15 m and 0.15 m/s of its first setpoint
    # for long: after the settle timeout the show starts anyway, and says which drones.
    wind = WindSpec(speed_mps=6.0, from_deg=90.0, turbulence=Turbulence(3.0, seed=2))
    result = _fly_in(compiled, wind, FlyOptions(settle_timeout_s=1.0, land=False))
    restless = [note for note in result.notes if note.startswith("not at rest")]
    assert len(restless) == 1 and "drone_0" in restless[0], result.notes
    assert not result.aborted
