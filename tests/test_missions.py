import itertools
import json
import math
from pathlib import Path

import numpy as np
import pytest
from test_missions_fixtures import paper_show, straight_show

from showc import geo
from showc.compiled import mission as cm
from showc.emit import missions as ms
from showc.errors import InputError
from showc.legs import (
    START_LAG_S,
    direction_speed_limit,
    leg_motion,
    shaped_start_lag_s,
    start_lag_s,
)
from showc.trajectory import Segment, ShowTrajectory, integrate_zoh


@pytest.fixture(scope="module")
def show():
    return paper_show()


def circle_trajectory(
    show,
    radius_m: float = 10.0,
    speed_mps: float = 3.0,
    laps: float = 1.0,
    dt_s: float = 0.1,
    spread: float = 1.0,
) -> ShowTrajectory:
    """Every drone flies its own circle at constant speed (ZOH centripetal acceleration), the
    circles `spread` times as far apart as the homes."""
    n = show.n_drones
    omega = speed_mps / radius_m
    steps = round(laps * 2 * math.pi / omega / dt_s)
    t = np.arange(steps) * dt_s
    # Acceleration sampled at the middle of each step keeps the ZOH path on the circle.
    angle = omega * (t + dt_s / 2)
    accel_one = (
        -(omega**2) * radius_m * np.stack([np.cos(angle), np.sin(angle), 0 * angle], axis=-1)
    )
    accel = np.repeat(accel_one[None], n, axis=0)
    start = spread * show.homes_m + np.array([radius_m, 0.0, 10.0])
    p, v = integrate_zoh(start, np.tile([0.0, speed_mps, 0.0], (n, 1)), accel, dt_s)
    times = np.arange(steps + 1) * dt_s
    return ShowTrajectory(
        times, p, v, accel, np.ones_like(p), (Segment("transition", 0, steps, "a", "b"),)
    )


def item_points_show(mission: ms.Mission, show) -> np.ndarray:
    """NAV_WAYPOINT positions of a mission back in the show frame (m, 3)."""
    origin = (show.latitude_deg, show.longitude_deg, show.altitude_amsl_m)
    home_alt = mission.home.z
    rows = [
        (it.latitude_deg, it.longitude_deg, home_alt + it.z)
        for it in mission.items[1:]
        if it.command == ms.MAV_CMD_NAV_WAYPOINT
    ]
    return geo.geodetic_to_show(np.array(rows), origin, show.heading_deg)


def dense_distance_to_polyline(
    trajectory: ShowTrajectory, drone: int, vertices: np.ndarray
) -> float:
    """Largest distance from the exact path (20 points per step) to the polyline."""
    worst = 0.0
    for t in np.linspace(
        trajectory.times_s[0], trajectory.times_s[-1], 20 * len(trajectory.times_s)
    ):
        p = trajectory.state_at(t)[0][drone]
        best = math.inf
        for a, b in itertools.pairwise(vertices):
            ab = b - a
            s = 0.0 if ab @ ab == 0 else float(np.clip((p - a) @ ab / (ab @ ab), 0, 1))
            best = min(best, float(np.linalg.norm(p - a - s * ab)))
        worst = max(worst, best)
    return worst


def test_circle_legs_stay_within_tolerance_with_few_waypoints(show) -> None:
    # circles far apart: the separation margin leaves the whole tolerance to the fit
    trajectory = circle_trajectory(show, spread=10.0)
    built = ms.build_mission(show, trajectory, 0, tolerance_m=0.2)
    vertices = item_points_show(built.mission, show)
    # The greedy fit starts at the first sample, which the mission reaches first.
    assert np.linalg.norm(vertices[0] - trajectory.positions_m[0, 0]) < 0.02
    assert dense_distance_to_polyline(trajectory, 0, vertices) <= 0.2
    assert built.max_deviation_m <= 0.2
    # A chord of a 10 m circle with 0.2 m sagitta spans 2 acos(1 - 0.02) = 0.4 rad: at least 16 legs.
    minimum = math.ceil(2 * math.pi / (2 * math.acos(1 - 0.2 / 10.0)))
    legs = len(vertices) - 1
    assert minimum <= legs <= math.ceil(1.35 * minimum)
    coarser = ms.build_mission(show, trajectory, 0, tolerance_m=1.0)
    assert coarser.waypoints < built.waypoints


def test_mission_layout_and_timing(show) -> None:
    trajectory = straight_show(show, takeoff=True, hold_s=2.0)
    for drone in (0, 7):
        built = ms.build_mission(show, trajectory, drone)
        items = built.mission.items
        home = geo.show_to_geodetic(
            show.homes_m[drone],
            (show.latitude_deg, show.longitude_deg, show.altitude_amsl_m),
            show.heading_deg,
        )
        assert items[0].frame == ms.MAV_FRAME_GLOBAL and items[0].command == ms.MAV_CMD_NAV_WAYPOINT
        assert (items[0].x, items[0].y) == (round(home[0] * 1e7), round(home[1] * 1e7))
        takeoff = items[2]
        assert takeoff.command == ms.MAV_CMD_NAV_TAKEOFF and (takeoff.x, takeoff.y) == (
            items[0].x,
            items[0].y,
        )
        assert takeoff.z == pytest.approx(5.0, abs=1e-3)  # the end of the planned climb
        land = items[-1]
        last = [it for it in items if it.command == ms.MAV_CMD_NAV_WAYPOINT][-1]
        # no planned landing: NAV_LAND in place (latitude and longitude 0, ArduPilot's "land
        # here"), below the last formation point, which is held first
        assert land.command == ms.MAV_CMD_NAV_LAND and (land.x, land.y) == (0, 0)
        assert last.param1 == pytest.approx(ms.LAND_HOLD_S)
        touchdown = built.legs.targets_m[-1]
        assert np.allclose(touchdown[:2], built.legs.targets_m[-2][:2])
        assert np.allclose(built.landing_spot_m, touchdown[:2])
        for k, it in enumerate(items):
            if (
                it.command in (ms.MAV_CMD_NAV_WAYPOINT, ms.MAV_CMD_NAV_TAKEOFF, ms.MAV_CMD_NAV_LAND)
                and k > 0
            ):
                assert items[k - 1].command == ms.MAV_CMD_DO_CHANGE_SPEED
                assert it.frame == ms.MAV_FRAME_GLOBAL_RELATIVE_ALT
        holds = [
            it.param1 for it in items if it.command == ms.MAV_CMD_NAV_WAYPOINT and it.param1 > 0
        ]
        # the plan's 2 s hold, and LAND_HOLD_S at the last waypoint before NAV_LAND
        assert holds == [pytest.approx(2.0), pytest.approx(ms.LAND_HOLD_S)]
        # Speed-solved legs: the modelled arrivals follow the plan.
        assert built.max_arrival_error_s < 0.05
        assert all(0 < s <= show.limits.max_speed_xy_mps for s in built.speeds_mps)


def replay_arrivals(mission: cm.Mission, show) -> list[float]:
    """Arrival times at each NAV_WAYPOINT after the first, from the file's items only, as
    ArduCopter flies them: DO_CHANGE_SPEED is the horizontal speed limit (scaled along the
    leg), each leg an S-curve with the limits of OUT/ardupilot.parm, a leg after a hold
    starting late as ArduCopter does (`start_lag_s`: longer the more level the leg)."""
    settings = ms.vehicle_settings(show)
    origin = (show.latitude_deg, show.longitude_deg, show.altitude_amsl_m)
    home_alt = mission.home.z
    clock, speed_in, ground, position, held = 0.0, 0.0, 1.0, None, False
    arrivals = []
    items = mission.items
    for k, it in enumerate(items):
        if it.command == ms.MAV_CMD_DO_CHANGE_SPEED and it.param1 == ms.SPEED_TYPE_GROUND:
            ground = it.param2
        elif it.command in (ms.MAV_CMD_NAV_TAKEOFF, ms.MAV_CMD_NAV_WAYPOINT) and k > 0:
            here = geo.geodetic_to_show(
                np.array([it.latitude_deg, it.longitude_deg, home_alt + it.z]),
                origin,
                show.heading_deg,
            )
            if it.command == ms.MAV_CMD_NAV_TAKEOFF or position is None:
                # The first waypoint is reached START_LAG_S before show time 0 (so that the leg
                # after its hold starts on time); the show clock counts from there.
                clock = it.param1 - START_LAG_S if it.command == ms.MAV_CMD_NAV_WAYPOINT else 0.0
                position = None if it.command == ms.MAV_CMD_NAV_TAKEOFF else here
                held = it.param1 > 0 and it.command == ms.MAV_CMD_NAV_WAYPOINT
                continue
            delta = here - position
            unit = delta / np.linalg.norm(delta)
            if held:
                clock += start_lag_s(unit)
            speed = direction_speed_limit(
                unit, ground, settings.speed_up_mps, settings.speed_down_mps
            )
            nxt = [i for i in items[k + 1 :] if i.command != ms.MAV_CMD_DO_CHANGE_SPEED]
            stop = it.param1 > 0 or nxt[0].command != ms.MAV_CMD_NAV_WAYPOINT
            duration, speed_in = leg_motion(
                float(np.linalg.norm(delta)), speed_in, speed, stop, settings.leg_kinematics(unit)
            )
            clock += duration
            arrivals.append(clock)
            clock += it.param1
            held = it.param1 > 0
            position = here
    return arrivals


def test_waypoint_files_replay_to_planned_times(show, tmp_path: Path) -> None:
    trajectory = straight_show(show, hold_s=1.5)
    ms.write_missions(show, trajectory, tmp_path)
    mission = cm.read_waypoints(tmp_path / "drones" / "drone_005.waypoints")
    arrivals = replay_arrivals(mission, show)
    # Hold 1.5 s at the first point, then one straight leg that the plan flies in 5 s.
    assert arrivals[0] == pytest.approx(1.5 + 5.0, abs=0.02)


def test_leg_motion_covers_the_leg_in_the_time_it_states() -> None:
    rng = np.random.default_rng(4)
    checked = 0
    for _ in range(40):
        length, v_in, cruise = rng.uniform(0.5, 30), rng.uniform(0, 6), rng.uniform(0.3, 8)
        stop = bool(rng.integers(2))
        accel = rng.uniform(1, 6)
        if stop and v_in * v_in / (2 * accel) >= length:
            continue  # cannot stop within the leg: modelled as braking through it
        duration, v_end = ms.leg_motion(length, v_in, cruise, stop, accel)
        # The speed profile: toward the cruise speed at `accel`, and under the braking curve
        # that reaches zero at `duration` when stopping; its integral must be the leg length.
        t = np.linspace(0.0, duration, 200_001)
        forward = np.where(
            v_in < cruise,
            np.minimum(v_in + accel * t, cruise),
            np.maximum(v_in - accel * t, cruise),
        )
        speed = np.minimum(forward, accel * (duration - t)) if stop else forward
        assert float(np.sum((speed[1:] + speed[:-1]) / 2 * np.diff(t))) == pytest.approx(
            length, rel=1e-4
        )
        assert v_end == pytest.approx(0.0 if stop else speed[-1], abs=1e-6)
        solved = ms.solve_leg_speed(length, duration, v_in, stop, accel, 10.0)
        assert ms.leg_motion(length, v_in, solved, stop, accel)[0] == pytest.approx(
            duration, abs=1e-6
        )
        checked += 1
    assert checked > 20


def test_waypoints_round_trip_and_precision(show, tmp_path: Path) -> None:
    trajectory = straight_show(show)
    built = ms.build_mission(show, trajectory, 2)
    text = ms.format_waypoints(built.mission)
    lines = text.splitlines()
    assert lines[0] == "QGC WPL 110"
    lat = lines[1].split("\t")[8]
    assert len(lat.split(".")[1]) >= 7
    parsed = cm.parse_waypoints(text, "x.waypoints")
    assert parsed == built.mission


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("", "expected the header 'QGC WPL 110'"),
        ("QGC WPL 120\n", "expected the header"),
        (
            "QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t47.1\t8.5\t488\n",
            r"bad\.waypoints:2: .*12 tab-separated columns.*got 11",
        ),
        (
            "QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t47.1\t8.5\t488\t1\n1\t0\t3\t16\tx\t0\t0\t0\t47.1\t8.5\t10\t1\n",
            r"bad\.waypoints:3: not a number",
        ),
        (
            "QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t47.1\t8.5\t488\t1\n2\t0\t3\t16\t0\t0\t0\t0\t47.1\t8.5\t10\t1\n",
            r"bad\.waypoints:3: index 2 out of order",
        ),
        (
            "QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t97.1\t8.5\t488\t1\n",
            r"bad\.waypoints:2: .*not a valid location",
        ),
        ("QGC WPL 110\n\n", "no mission items"),
    ],
)
def test_waypoints_reader_rejects_bad_files(tmp_path: Path, text: str, match: str) -> None:
    path = tmp_path / "bad.waypoints"
    path.write_text(text)
    with pytest.raises(InputError, match=match):
        cm.read_waypoints(path)


def test_plan_file_matches_waypoints(show, tmp_path: Path) -> None:
    trajectory = straight_show(show, takeoff=True)
    report = ms.write_missions(show, trajectory, tmp_path)
    section = report["missions"]
    assert section["tolerance_m"] == 0.2 and len(section["drones"]) == show.n_drones
    for i in (0, 15):
        name = f"drone_{i + 1:03d}"
        mission = cm.read_waypoints(tmp_path / "drones" / f"{name}.waypoints")
        plan = json.loads((tmp_path / "drones" / f"{name}.plan").read_text())
        assert (
            plan["fileType"] == "Plan" and plan["version"] == 1 and plan["mission"]["version"] == 2
        )
        home = plan["mission"]["plannedHomePosition"]
        assert home == pytest.approx(
            [mission.home.latitude_deg, mission.home.longitude_deg, mission.home.z]
        )
        items = plan["mission"]["items"]
        assert len(items) == len(mission.items) - 1
        for entry, it in zip(items, mission.items[1:], strict=True):
            assert entry["type"] == "SimpleItem" and entry["command"] == it.command
            assert entry["frame"] == it.frame and len(entry["params"]) == 7
            assert entry["params"][:4] == list(it.params)
            assert (
                round(entry["params"][4] * 1e7) == it.x and round(entry["params"][5] * 1e7) == it.y
            )
        assert section["drones"][i]["items"] == len(mission.items)


def test_setpoints_are_local_ned_of_home(show, tmp_path: Path) -> None:
    trajectory = straight_show(show, takeoff=True)
    ms.write_missions(show, trajectory, tmp_path)
    table = cm.read_setpoints(tmp_path / "drones" / "drone_004.setpoints.csv")
    assert table.shape == (len(trajectory.times_s), 14)
    assert np.allclose(table[:, 0], trajectory.times_s, atol=1e-6)
    # Heading 90: the show frame is ENU, so NED of home is (y, x, -z) relative to the home.
    rel = trajectory.positions_m[3] - show.homes_m[3]
    assert np.allclose(
        table[:, 1:4], np.stack([rel[:, 1], rel[:, 0], -rel[:, 2]], axis=-1), atol=2e-4
    )
    v = trajectory.velocities_mps[3]
    assert np.allclose(table[:, 4:7], np.stack([v[:, 1], v[:, 0], -v[:, 2]], axis=-1), atol=1e-4)
    assert np.allclose(table[0, 1:4], 0.0, atol=1e-6)  # starts on its home
    assert np.allclose(table[:, 10], 90.0)


def test_setpoints_reader_rejects_bad_files(tmp_path: Path) -> None:
    path = tmp_path / "s.setpoints.csv"
    path.write_text("t,x\n1,2\n")
    with pytest.raises(InputError, match=r"s\.setpoints\.csv"):
        cm.read_setpoints(path)


def test_planned_paper_show_legs_stay_within_tolerance(tmp_path: Path) -> None:
    from test_missions_fixtures import PAPER, compile_with_missions

    from showc.compiled.show import read_compiled

    out = compile_with_missions(PAPER, tmp_path / "paper")
    compiled = read_compiled(out)
    show = paper_show()
    section = json.loads(compiled.report_json_text)["missions"]
    assert section["tolerance_m"] == 0.2 and len(section["drones"]) == 16
    assert any("no takeoff" in note for note in section["notes"])
    for drone in range(16):
        mission = cm.read_waypoints(out / "drones" / f"drone_{drone + 1:03d}.waypoints")
        origin = (show.latitude_deg, show.longitude_deg, show.altitude_amsl_m)
        home_alt = mission.home.z
        # the path the mission flies along the show: from the takeoff point, then the waypoints
        nav = [
            it
            for it in mission.items[1:]
            if it.command in (ms.MAV_CMD_NAV_TAKEOFF, ms.MAV_CMD_NAV_WAYPOINT)
        ]
        vertices = geo.geodetic_to_show(
            np.array([(it.latitude_deg, it.longitude_deg, home_alt + it.z) for it in nav]),
            origin,
            show.heading_deg,
        )
        assert dense_distance_to_polyline(compiled.trajectory, drone, vertices) <= 0.2
        assert section["drones"][drone]["max_deviation_m"] <= 0.2
        # the short legs near the pylons (fit tightened to the plan's clearance) are too short
        # for ArduCopter's S-curves, planned from rest to rest, to follow the plan's speeds:
        # drones 7 and 10 arrive about 2.5 s late, as they did on SITL (within 0.2 s of this
        # prediction, bench/sitl_arrivals.py); missions without pass-through waypoints stay
        # on time
        entry = section["drones"][drone]
        assert entry["max_arrival_error_s"] < (3.0 if entry["pass_through_waypoints"] else 0.2)


def test_landing_on_any_home_lands_each_mission_on_its_assigned_spot(write_script) -> None:
    from showc.plan.show_plan import plan_show
    from showc.script_file import load_show
    from tests.conftest import base_script

    data = base_script()
    # Two formations whose chained assignments leave every drone away from its own home.
    data["formations"] = [
        {"name": "a", "shape": {"points_m": [[16, 0, 10], [4, 8, 10], [16, 4, 10], [8, 4, 10]]}},
        {"name": "b", "shape": {"points_m": [[0, 12, 10], [0, 4, 10], [8, 8, 10], [0, 16, 10]]}},
    ]
    data["timeline"]["keyframes"] = [
        {"formation": "a", "transition_s": 8.0, "hold_s": 1.0},
        {"formation": "b", "transition_s": 8.0, "hold_s": 1.0},
    ]
    data["timeline"]["landing"] = {"transition_s": 8.0, "descent_s": 4.0, "homes": "any"}
    show = load_show(write_script(data))
    trajectory = plan_show(show).trajectory
    origin = (show.latitude_deg, show.longitude_deg, show.altitude_amsl_m)
    moved = 0
    for drone in range(show.n_drones):
        built = ms.build_mission(show, trajectory, drone)
        items = built.mission.items
        spot = geo.show_to_geodetic(trajectory.positions_m[drone, -1], origin, show.heading_deg)
        land = items[-1]
        # in place, below the last waypoint, which is held right above the assigned spot
        assert land.command == ms.MAV_CMD_NAV_LAND and (land.x, land.y) == (0, 0)
        last = [it for it in items if it.command == ms.MAV_CMD_NAV_WAYPOINT][-1]
        assert abs(last.x - round(spot[0] * 1e7)) <= 1 and abs(last.y - round(spot[1] * 1e7)) <= 1
        assert last.param1 == pytest.approx(ms.LAND_HOLD_S)
        planned = trajectory.positions_m[drone, -1, :2]
        assert np.hypot(*(np.array(built.landing_spot_m) - planned)) < 0.02
        moved += (last.x, last.y) != (items[0].x, items[0].y)
    assert moved == show.n_drones


def test_plan_text_is_the_plan_document_as_json_writes_it(show) -> None:
    trajectory = straight_show(show, takeoff=True)
    missions = [ms.build_mission(show, trajectory, drone).mission for drone in (0, 7)]
    odd = ms.MissionItem(ms.MAV_CMD_DO_CHANGE_SPEED, ms.MAV_FRAME_MISSION, 1.0, math.nan, -1.0)
    missions.append(ms.Mission((missions[0].home, odd)))
    missions.append(ms.Mission((missions[0].home,)))  # no items after home
    for mission in missions:
        expected = json.dumps(cm.plan_document(mission, 2.5, 1e-7), indent=2, allow_nan=False)
        assert ms.plan_text(mission, 2.5, 1e-7) == expected + "\n"
    infinite = ms.Mission((missions[0].home, ms.MissionItem(16, 3, math.inf)))
    with pytest.raises(ValueError, match="not JSON compliant"):
        ms.plan_text(infinite, 2.5, 2.5)


# --- missions that keep the plan's guarantees ----------------------------------------------


@pytest.fixture(scope="module")
def compiled_paper(tmp_path_factory):
    from test_missions_fixtures import PAPER

    from showc.compile import compile_show

    out = tmp_path_factory.mktemp("paper") / "out"
    compile_show(PAPER, out)
    return out


def test_no_landing_show_lands_in_place_verified(compiled_paper: Path) -> None:
    """The paper show has no landing: every mission ends with NAV_LAND straight below its
    last formation point, at the report's landing_spot_m, and the mission check (takeoff to
    touchdown) passed."""
    from showc.compiled.show import read_compiled

    compiled = read_compiled(compiled_paper)
    report = json.loads(compiled.report_json_text)
    section = report["missions"]
    assert section["verification"]["passed"] is True
    # the checked motion spans the climb before show time 0 and the descents after the show
    assert section["verification"]["start_s"] < 0
    assert section["verification"]["end_s"] > compiled.duration_s + 5.0
    for drone in range(compiled.n_drones):
        mission = cm.read_waypoints(compiled_paper / "drones" / f"drone_{drone + 1:03d}.waypoints")
        land = mission.items[-1]
        last = [it for it in mission.items if it.command == ms.MAV_CMD_NAV_WAYPOINT][-1]
        # in place: ArduCopter descends below the held last waypoint
        assert land.command == ms.MAV_CMD_NAV_LAND and (land.x, land.y) == (0, 0)
        spot = geo.geodetic_to_show(
            np.array([last.latitude_deg, last.longitude_deg, mission.home.z]),
            compiled.origin,
            compiled.heading_deg,
        )
        assert np.hypot(*(spot[:2] - compiled.landing_spots_m[drone])) < 0.01
        # ... which is where the plan ends, not home (5-10 m away on this show)
        end = compiled.trajectory.positions_m[drone, -1, :2]
        assert np.hypot(*(spot[:2] - end)) < 0.02
        assert np.hypot(*(spot[:2] - compiled.homes_m[drone, :2])) > 3.0
        # touchdown: from the end of the last waypoint's hold, the height at the landing
        # speed and the lag of ArduCopter's shaped descent (WPNAV_ACCEL_Z 5 m/s^2 here)
        *_, last_row, land_row = section["drones"][drone]["arrivals"]
        descent_s = land_row["predicted_s"] - last_row["reached_s"]
        lag = shaped_start_lag_s(1.0, 5.0, ms.PSC_JERK_D_MPS3)
        assert descent_s == pytest.approx(last.z / 1.0 + lag, abs=2e-3)
    parm = (compiled_paper / "ardupilot.parm").read_text()
    assert "LAND_SPEED 100" in parm and "WPNAV_ACCEL 500" in parm
    # GUIDED and AUTO targets shaped at the largest jerk; the lean the vehicle model assumes
    # (fleet.vehicle.max_tilt_deg, 35° by default), not ArduCopter's 30°
    assert "PSC_JERK_XY 20" in parm and "ANGLE_MAX 3500" in parm


def test_a_final_formation_that_cannot_land_in_place_is_refused(write_script) -> None:
    from typer.testing import CliRunner

    from showc.cli import app
    from tests.conftest import base_script

    data = base_script()
    # drones stacked 4 m apart vertically at the end: their descents would meet
    data["formations"].append(
        {"name": "tower", "shape": {"points_m": [[0, 0, 8], [0, 0, 12], [8, 0, 8], [8, 0, 12]]}}
    )
    data["timeline"]["keyframes"].append({"formation": "tower", "transition_s": 8.0})
    data["timeline"].pop("landing", None)
    script = write_script(data)
    out = script.parent / "out"
    result = CliRunner().invoke(app, ["compile", str(script), "-o", str(out)])
    assert result.exit_code == 5, result.output
    assert "timeline.landing" in result.output and "land vertically" in result.output
    assert not out.exists()


def test_mission_keeps_out_of_zones_where_the_plain_fit_would_enter(compiled_paper: Path) -> None:
    """On the paper show the plan passes the pylons with millimetres to spare; a straight-leg
    fit at the flat 0.2 m tolerance cuts into them, the zone-aware fit does not."""
    from showc.compiled.show import read_compiled
    from showc.show.model import zone_clearance

    compiled = read_compiled(compiled_paper)
    show = paper_show()
    trajectory = compiled.trajectory
    report = json.loads(compiled.report_json_text)
    assert report["verification"]["min_obstacle_clearance_m"] < 0.05  # the plan's, tight
    plain_worst = math.inf
    for drone in range(show.n_drones):
        path, _arc = ms._path(trajectory, drone)
        chosen = ms.fit_legs(path, 0, len(trajectory.times_s) - 1, 0.2)
        for a, b in itertools.pairwise(chosen):
            chord = np.linspace(path.samples_m[a], path.samples_m[b], 200)
            for zone in show.zones:
                plain_worst = min(plain_worst, float(zone_clearance(zone, chord).min()))
    assert plain_worst < -0.05  # the plain fit enters a zone
    mission = report["missions"]["verification"]
    assert mission["min_obstacle_clearance_m"] >= -cm_tolerance()


def cm_tolerance() -> float:
    from showc.verify import MISSION_CLEARANCE_TOL_M

    return MISSION_CLEARANCE_TOL_M


def test_verifier_catches_a_planted_mission_that_enters_a_zone(show) -> None:
    from showc.verify import verify_missions

    trajectory = straight_show(show)
    built = [ms.build_mission(show, trajectory, d) for d in range(show.n_drones)]
    legs = [b.legs for b in built]
    assert all(leg is not None for leg in legs)
    # (the synthetic show is not planned around the zones: only drone_004's record matters)
    before = verify_missions(show, legs)  # type: ignore[arg-type]
    assert not [v for v in before.violations if v.kind == "no_fly_zone" and v.drones == (3,)]
    # move drone 3's last show waypoint into the west pylon
    planted = legs[3]
    assert planted is not None
    zone = show.zones[0]
    targets = planted.targets_m.copy()
    k = len(targets) - 2
    targets[k, :2] = zone.center_xy_m
    legs[3] = replace_legs(planted, targets)
    checked = verify_missions(show, legs)  # type: ignore[arg-type]
    assert not checked.passed and checked.min_obstacle_clearance_m < -0.5
    messages = [
        v.message for v in checked.violations if v.kind == "no_fly_zone" and v.drones == (3,)
    ]
    assert messages and all("drone_004" in m for m in messages)
    # the legs to and from the planted waypoint are inside the zone
    named = (f"mission item {planted.seq[k]})", f"mission item {planted.seq[k + 1]})")
    assert any(name in messages[0] for name in named) and "t = " in messages[0]


def replace_legs(legs, targets: np.ndarray):
    from dataclasses import replace

    return replace(legs, targets_m=targets)


def test_missions_are_quantised_to_what_ardupilot_stores(compiled_paper: Path) -> None:
    for drone in range(16):
        mission = cm.read_waypoints(compiled_paper / "drones" / f"drone_{drone + 1:03d}.waypoints")
        for it in mission.items:
            # whole centimetres (held as float32, as the vehicle returns them)
            assert abs(it.z * 100 - round(it.z * 100)) < 1e-3 * max(1.0, abs(it.z))
            assert isinstance(it.x, int) and isinstance(it.y, int)
            assert float(np.float32(round(it.z * 100) / 100)) == it.z


# Measured on ArduCopter 4.7.0-dev SITL (../shared/sitl/arducopter, copter.parm plus
# OUT/ardupilot.parm), four instances, sitl_tests/four_drones.yaml flown in AUTO:
#   unshare -rn sh -c 'ip link set lo up && .venv/bin/python bench/sitl_arrivals.py \
#       sitl_tests/four_drones.yaml'
# MISSION_ITEM_REACHED of the circle waypoint (seq 9, hold 3 s) after that of the first
# formation point (seq 6, hold 3 s), in the simulator's clock, per drone (the model: 13.27-
# 13.28 s, with the leg's START_LAG_S after the hold; the ground speed is the leg's first DO
# item, the descent speed restored after it):
SITL_REACHED_CIRCLE_AFTER_FIRST_S = (13.32, 13.30, 13.30, 13.28)


def test_arrival_model_agrees_with_arducopter_sitl(tmp_path: Path) -> None:
    from showc.compile import compile_show

    script = Path(__file__).resolve().parent.parent / "sitl_tests" / "four_drones.yaml"
    compile_show(script, tmp_path / "out")
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    for drone, measured in enumerate(SITL_REACHED_CIRCLE_AFTER_FIRST_S):
        # the first formation point and the circle point: the mission's two NAV_WAYPOINTs
        first, circle = [
            a for a in report["missions"]["drones"][drone]["arrivals"] if a["command"] == 16
        ]
        predicted = circle["reached_s"] - first["reached_s"]
        assert abs(predicted - measured) < 0.15
        # the point mass at the fleet's acceleration (the old model) was 13.0 s flat; SITL
        # flew the old missions (no parameters) 0.94 s late
    parm = (tmp_path / "out" / "ardupilot.parm").read_text()
    assert "WPNAV_JERK 20" in parm and "WPNAV_ACCEL 200" in parm
