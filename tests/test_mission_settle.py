"""ArduCopter's settle: a leg that starts on its own target takes time to complete on
ArduCopter 4.7 SITL, which the leg model alone gives as 0.08 s and 0 s: the first formation
point right above the takeoff `SETTLE_S`, NAV_LAND's flight to the spot it is above
`LAND_SETTLE_S`. The missions are timed with both."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from test_missions_fixtures import compile_with_missions

from showc.compiled.mission import MAV_CMD_NAV_LAND
from showc.compiled.show import read_compiled
from showc.emit.missions import build_mission
from showc.legs import LAND_SETTLE_S, SETTLE_S, mission_motion, start_lag_s
from showc.script_file import load_show

ROOT = Path(__file__).resolve().parent.parent
ABOVE_HOMES = ROOT / "sitl_tests" / "four_drones.yaml"  # no takeoff; first points above homes


def _missions(script: Path, out: Path):
    compiled = read_compiled(compile_with_missions(script, out))
    show = load_show(out / "show.yaml")
    return [build_mission(show, compiled.trajectory, i) for i in range(show.n_drones)]


@pytest.fixture(scope="module")
def above_homes(tmp_path_factory: pytest.TempPathFactory):
    return _missions(ABOVE_HOMES, tmp_path_factory.mktemp("settle") / "out")


def test_the_first_point_above_the_takeoff_and_the_landing_settle(above_homes) -> None:
    for built in above_homes:
        legs = built.legs
        assert legs is not None and legs.settle_s is not None
        settle = legs.settle_s
        # takeoff, the first point (right above it), the circle's point, NAV_LAND; the leg to
        # the circle's point starts from rest after the first point's hold
        assert settle[0] == 0.0
        assert settle[1] == SETTLE_S
        assert legs.hold_s[1] > 0
        points = np.vstack([legs.start_m[None], legs.targets_m])
        for k in range(2, len(settle) - 1):
            delta = points[k + 1] - points[k]
            assert settle[k] == pytest.approx(start_lag_s(delta / np.linalg.norm(delta)), abs=1e-3)
        assert built.mission.items[legs.seq[-1]].command == MAV_CMD_NAV_LAND
        assert settle[-1] == LAND_SETTLE_S


def test_the_landing_touches_down_at_the_landing_speed_without_braking(above_homes) -> None:
    # ArduCopter does not slow for the ground (SITL: "SIM Hit ground at 0.999 m/s"): the
    # predicted descent keeps the landing speed to the touchdown, which is its arrival
    for built in above_homes:
        legs = built.legs
        assert legs is not None
        motion = mission_motion(legs)
        touchdown = float(motion.arrivals_s[-1])
        _p, v, _k = motion.state_at(np.array([touchdown - 0.05, touchdown + 0.05]))
        land_speed = float(legs.cruise_mps[-1])
        assert -v[0, 2] == pytest.approx(land_speed, rel=1e-6)
        assert np.all(v[1] == 0.0)  # at rest on the ground after it
        held = float(motion.arrivals_s[-2] + legs.hold_s[-2])
        height = float(legs.targets_m[-2][2] - legs.targets_m[-1][2])
        # the settle, the jerk-limited start of the descent and the descent itself
        assert touchdown - held > LAND_SETTLE_S + height / land_speed


def test_the_settle_is_in_the_predicted_times_and_the_first_point_is_still_on_time(
    above_homes,
) -> None:
    for built in above_homes:
        legs = built.legs
        assert legs is not None
        motion = mission_motion(legs)
        rows = {row["seq"]: row for row in built.arrival_table}
        first = rows[legs.seq[1]]
        # the mission starts early enough to settle onto the first point by its planned time
        assert first["planned_s"] is not None
        assert abs(first["predicted_s"] - first["planned_s"]) < 0.1
        # the motion rests SETTLE_S at the top of the climb before the first point counts
        assert motion.arrivals_s[1] - motion.arrivals_s[0] >= SETTLE_S
        # NAV_LAND: LAND_SETTLE_S over the spot before the descent starts
        climb_down = motion.arrivals_s[-1] - motion.arrivals_s[-2] - legs.hold_s[-2]
        without = mission_motion(
            type(legs)(**{**legs.__dict__, "settle_s": np.zeros(len(legs.seq))})
        )
        climb_down_without = without.arrivals_s[-1] - without.arrivals_s[-2] - legs.hold_s[-2]
        assert climb_down - climb_down_without == pytest.approx(LAND_SETTLE_S, abs=1e-9)


def test_a_first_leg_that_moves_has_no_settle(tmp_path: Path) -> None:
    text = ABOVE_HOMES.read_text()
    # the first formation 3 m east of the homes: a leg that moves after the climb
    text = text.replace("offset_m: [0.0, 0.0, 10.0]", "offset_m: [3.0, 0.0, 10.0]")
    script = tmp_path / "moved.yaml"
    script.write_text(text)
    for built in _missions(script, tmp_path / "out"):
        assert built.legs is not None and built.legs.settle_s is not None
        assert built.legs.settle_s[1] == 0.0
