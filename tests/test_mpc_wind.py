"""MPC in a wind whose compensation needs more than the fleet's acceleration limit: the limit
bounds what the drones do (command + disturbance - drag), not the command, so a 14 m/s wind
(about 3.9 m/s² of drag on the default vehicle) is held on a show that allows 2 m/s²."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from test_mpc import _fly as fly

from showc import mpc, vehicle, wind
from showc.compiled.show import read_compiled

# the SITL tests' four drones (a square, then a circle), 2 m/s² allowed
FOUR = Path(__file__).resolve().parents[1] / "sitl_tests" / "four_drones.yaml"
PARAMS = vehicle.VehicleParams()
# 14 m/s from the east, ramped in over the first 2 s
WIND = wind.WindSpec(gust=wind.Gust(speed_mps=14.0, from_deg=90.0, onset_s=0.0, rise_s=2.0))


@pytest.fixture(scope="module")
def compiled(tmp_path_factory):
    from showc.compile import compile_show

    out = tmp_path_factory.mktemp("mpc_wind") / "out"
    compile_show(FOUR, out)
    return read_compiled(out)


def test_mpc_compensates_a_wind_beyond_the_acceleration_limit(compiled) -> None:
    lim = compiled.limits
    assert lim.max_accel_mps2 == 2.0
    drag = PARAMS.drag_per_mass_per_m * 14.0**2
    assert drag > 1.9 * lim.max_accel_mps2  # the compensation needs about twice the limit
    controller = mpc.MPCController(
        compiled.trajectory,
        PARAMS,
        mpc.FleetLimits.of(lim),
        compiled.safety_distance_m,
        compiled.zones,
        compiled.fence,
    )
    flight, figures = fly(compiled, WIND, controller)
    # the wind learned as the drag it causes, and compensated (main capped the command at
    # 2 m/s² and the drones were blown 26 m downwind)
    np.testing.assert_allclose(controller.observer.estimate_mps2[:, 0], -drag, rtol=0.03)
    assert figures.tracking_max_m < 0.25
    assert figures.min_separation_m >= compiled.safety_distance_m
    assert controller.stats.fallbacks == 0
    assert max(controller.stats.replanned) > 0
    # once the wind is steady, what the drones do stays within the fleet's limit
    late = flight.times_s[:-1] > 3.0
    accel = np.diff(flight.velocities_mps, axis=1) / np.diff(flight.times_s)[None, :, None]
    assert np.hypot(accel[:, late, 0], accel[:, late, 1]).max() <= 1.05 * lim.max_accel_mps2
