"""Per-drone MAVLink missions (.waypoints, .plan) and setpoint files, from a planned show.

Mission of drone i (ArduPilot conventions; seq 0 is home, as ArduPilot and QGC WPL expect):

  0  home                 MAV_FRAME_GLOBAL, altitude AMSL
  1  DO_CHANGE_SPEED      climb speed so the takeoff takes as long as planned
  2  NAV_TAKEOFF          at home, to the altitude of the first planned airborne point
  .  DO_CHANGE_SPEED + NAV_WAYPOINT per leg (ground speed; holds as waypoint hold times)
  .  DO_CHANGE_SPEED      descent speed
  n  NAV_LAND             at the drone's landing spot: its own home, or with landing
                          homes "any" its assigned spot of the home grid

Positions use MAV_FRAME_GLOBAL_RELATIVE_ALT (altitude relative to home); latitude and
longitude come from the show origin and heading through pymap3d (`showc.geo`) and are kept
as integers of 1e-7 degree, the unit MISSION_ITEM_INT carries, so a file and an upload hold
exactly the same numbers.

Waypoints are chosen greedily (longest leg first) so that every straight leg stays within the
tolerance of the exact zero-order-hold path, and leg speeds are solved against a point-mass
model with the fleet's acceleration limit (`leg_motion`) so that the modelled arrival times
follow the plan. Holds become whole-second waypoint hold times (ArduPilot keeps whole
seconds, at most 255); the next leg's speed absorbs the fraction. The fake vehicles fly AUTO
with the same model; a real autopilot's speed
controller differs, so the report's arrival errors are what to expect from that model.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from showc import geo
from showc.compiled.mission import (
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MAV_FRAME_MISSION,
    SETPOINTS_HEADER,
    SPEED_TYPE_CLIMB,
    SPEED_TYPE_DESCENT,
    SPEED_TYPE_GROUND,
    Mission,
    MissionItem,
    deg_to_int,
    format_waypoints,
    plan_text,
    waypoint_hold_s,
)
from showc.emit.compiled import accel_row_table, csv_bytes, fleet_part
from showc.legs import direction_speed_limit, leg_motion, solve_leg_speed
from showc.names import drone_name
from showc.show.model import Show
from showc.trajectory import ShowTrajectory

DEFAULT_TOLERANCE_M = 0.2
QUANTIZATION_M = 0.012  # 1e-7 degree of latitude is 1.1 cm
MISSIONS_PER_BATCH = 64  # drones converted to geodetic in one pymap3d call (8 MB at 1,341 samples)


def positioned(
    command: int, frame: int, geodetic: np.ndarray, altitude_m: float, *params: float
) -> MissionItem:
    """An item at (latitude_deg, longitude_deg, _) with the given altitude."""
    p = [*params, 0.0, 0.0, 0.0, 0.0][:4]
    return MissionItem(
        command,
        frame,
        p[0],
        p[1],
        p[2],
        p[3],
        deg_to_int(float(geodetic[0])),
        deg_to_int(float(geodetic[1])),
        altitude_m,
    )


def change_speed(speed_type: float, speed_mps: float) -> MissionItem:
    # param3 = -1: leave the throttle alone.
    return MissionItem(
        MAV_CMD_DO_CHANGE_SPEED, MAV_FRAME_MISSION, speed_type, round(speed_mps, 4), -1.0, 0.0
    )


# --- waypoint selection --------------------------------------------------------------------


def _distance_to_segment(points_m: np.ndarray, a_m: np.ndarray, b_m: np.ndarray) -> np.ndarray:
    """Distances (m,) of points (m, 3) to the segment a-b."""
    ab = b_m - a_m
    denom = float(ab @ ab)
    # np.clip and np.linalg.norm spelled out: the same arithmetic at a third of the overhead.
    t = (
        np.zeros(len(points_m))
        if denom < 1e-18
        else np.minimum(np.maximum((points_m - a_m) @ ab / denom, 0.0), 1.0)
    )
    d = points_m - (a_m + t[:, None] * ab)
    return np.sqrt(np.add.reduce(d * d, axis=1))


@dataclass(frozen=True)
class _Path:
    """One drone's exact ZOH path: samples and the midpoints of every interval."""

    samples_m: np.ndarray  # (K+1, 3)
    mids_m: np.ndarray  # (K, 3)

    def deviation(self, a: int, b: int) -> float:
        """Largest distance of the path between samples a and b from the chord a-b."""
        pts = np.concatenate((self.samples_m[a : b + 1], self.mids_m[a:b]))
        return float(_distance_to_segment(pts, self.samples_m[a], self.samples_m[b]).max())


def _path(trajectory: ShowTrajectory, drone: int) -> tuple[_Path, float]:
    """The path of one drone and the bound on how far the arc strays between check points."""
    p = trajectory.positions_m[drone]
    v = trajectory.velocities_mps[drone]
    acc = trajectory.accelerations_mps2[drone]
    dt = np.diff(trajectory.times_s)[:, None]
    half = dt / 2
    mids = p[:-1] + v[:-1] * half + 0.5 * acc * half * half
    # Between two check points half a step apart a ZOH arc leaves their chord by at most
    # |a| (dt/2)^2 / 8; the chord stays within the tolerance because distance to a segment is convex.
    arc = float((np.linalg.norm(acc, axis=1) * (dt[:, 0] / 2) ** 2 / 8).max()) if len(acc) else 0.0
    return _Path(p, mids), arc


def fit_legs(path: _Path, start: int, stop: int, tolerance_m: float) -> list[int]:
    """Sample indices start..stop (both kept) whose chords stay within tolerance of the path.

    Greedy longest reach: gallop then bisect for the farthest valid end. The chosen legs are
    always checked; only minimality rests on validity being (nearly) monotonic in the end.
    """
    chosen = [start]
    a = start
    while a < stop:
        good, step = a + 1, 1
        bad = None
        while True:
            probe = min(a + step, stop)
            if path.deviation(a, probe) <= tolerance_m:
                good = probe
                if probe == stop:
                    break
                step *= 2
            else:
                bad = probe
                break
        if bad is not None:
            while bad - good > 1:
                mid = (good + bad) // 2
                if path.deviation(a, mid) <= tolerance_m:
                    good = mid
                else:
                    bad = mid
        chosen.append(good)
        a = good
    return chosen


# --- building one mission ------------------------------------------------------------------


@dataclass(frozen=True)
class _Leg:
    target: int  # sample index the leg ends at
    hold_s: float  # time to wait at the target


@dataclass(frozen=True)
class DroneMission:
    mission: Mission
    waypoints: int  # NAV_WAYPOINTs along the show
    max_arrival_error_s: float  # modelled arrival time minus planned, largest magnitude
    max_deviation_m: float  # straight legs from the exact path, largest
    speeds_mps: tuple[float, ...]  # cruise speed per leg
    arrivals: tuple[tuple[int, float], ...] = ()  # (seq, planned time s) of each planned arrival


def _plan_legs(
    trajectory: ShowTrajectory, path: _Path, first: int, last: int, tolerance_m: float
) -> list[_Leg]:
    """Legs from sample `first` to `last`: fitted within moving stretches, holds merged."""
    segments = [s for s in trajectory.segments if s.stop > first and s.start < last]
    if not segments:
        spans = [("move", first, last)]
    else:
        spans = [
            ("hold" if s.kind == "hold" else "move", max(s.start, first), min(s.stop, last))
            for s in segments
        ]
    legs: list[_Leg] = []
    times = trajectory.times_s
    for kind, a, b in spans:
        if b <= a:
            continue
        still = float(np.ptp(path.samples_m[a : b + 1], axis=0).max()) < 1e-9
        if kind == "hold" or still:
            hold = float(times[b] - times[a])
            if legs:
                legs[-1] = replace(legs[-1], hold_s=legs[-1].hold_s + hold)
            else:
                legs.append(_Leg(a, hold))
            continue
        for index in fit_legs(path, a, b, tolerance_m)[1:]:
            legs.append(_Leg(index, 0.0))
    return legs


@dataclass(frozen=True)
class _Where:
    """A drone's home and samples in geodetic coordinates: converted once (pymap3d) for both
    its mission and its setpoints."""

    home_m: np.ndarray  # (3,) show frame
    home_geo: np.ndarray  # (3,) latitude_deg, longitude_deg, altitude_amsl_m
    samples_geo: np.ndarray  # (K+1, 3)


def _where(show: Show, trajectory: ShowTrajectory, drone: int, home_m: np.ndarray) -> _Where:
    return _wheres(show, trajectory.positions_m[drone : drone + 1], home_m[None])[0]


def _wheres(show: Show, positions_m: np.ndarray, homes_m: np.ndarray) -> list[_Where]:
    """`_Where` of drones whose samples are positions_m (c, K+1, 3) and homes homes_m (c, 3):
    two pymap3d calls for all of them (elementwise: the same numbers as one by one)."""
    origin = (show.latitude_deg, show.longitude_deg, show.altitude_amsl_m)
    samples_geo = geo.show_to_geodetic(positions_m, origin, show.heading_deg)
    return [
        _Where(home, geo.show_to_geodetic(home, origin, show.heading_deg), samples_geo[i])
        for i, home in enumerate(homes_m)
    ]


def build_mission(
    show: Show, trajectory: ShowTrajectory, drone: int, tolerance_m: float = DEFAULT_TOLERANCE_M
) -> DroneMission:
    """The mission of one drone; see the module docstring for its layout."""
    where = _where(show, trajectory, drone, show.homes_m[drone])
    return _build_mission(show, trajectory, drone, where, tolerance_m)


def _build_mission(
    show: Show, trajectory: ShowTrajectory, drone: int, where: _Where, tolerance_m: float
) -> DroneMission:
    """The mission of drone `drone` of `trajectory` (which may hold a part of the fleet: its
    home and geodetic samples come in `where`)."""
    origin = (show.latitude_deg, show.longitude_deg, show.altitude_amsl_m)
    limits = show.limits
    accel = limits.max_accel_mps2
    times = trajectory.times_s
    path, arc_m = _path(trajectory, drone)
    budget_m = tolerance_m - arc_m - QUANTIZATION_M
    if budget_m <= 0:
        budget_m = tolerance_m / 2  # very coarse steps: keep some margin rather than none
    home_show = where.home_m
    home_geo = where.home_geo
    home_alt = float(home_geo[2])

    def relative_alt(geodetic: np.ndarray) -> float:
        return float(geodetic[2]) - home_alt

    samples = path.samples_m
    samples_geo = where.samples_geo
    # The first sample high enough to be airborne: the end of a vertical takeoff, or sample 0
    # when the show starts in its first formation.
    takeoff = next((s for s in trajectory.segments if s.kind == "takeoff"), None)
    first = takeoff.stop if takeoff is not None else 0
    descent = next((s for s in trajectory.segments if s.kind == "descent"), None)
    last = descent.start if descent is not None else len(times) - 1

    items: list[MissionItem] = [
        MissionItem(
            MAV_CMD_NAV_WAYPOINT,
            MAV_FRAME_GLOBAL,
            x=deg_to_int(float(home_geo[0])),
            y=deg_to_int(float(home_geo[1])),
            z=home_alt,
            current=1,
        ),
    ]
    errors: list[float] = []
    speeds: list[float] = []
    arrivals: list[tuple[int, float]] = []
    takeoff_alt = relative_alt(samples_geo[first])
    climb_time = float(times[first] - times[0]) if takeoff is not None else 0.0
    climb = (
        solve_leg_speed(takeoff_alt, climb_time, 0.0, True, accel, limits.max_speed_up_mps)
        if climb_time > 0
        else limits.max_speed_up_mps / 2
    )
    items.append(change_speed(SPEED_TYPE_CLIMB, climb))
    items.append(
        positioned(MAV_CMD_NAV_TAKEOFF, MAV_FRAME_GLOBAL_RELATIVE_ALT, home_geo, takeoff_alt)
    )
    legs = _plan_legs(trajectory, path, first, last, budget_m)
    initial_hold = waypoint_hold_s(legs[0].hold_s) if legs and legs[0].target == first else 0.0
    if legs and legs[0].target == first:
        legs = legs[1:]
    if takeoff is not None:
        climbed = leg_motion(takeoff_alt, 0.0, climb, True, accel)[0]
        errors.append(climbed - climb_time)
        clock = float(times[0]) + climbed
    else:
        clock = float(times[first])  # without a takeoff the show clock starts at the first point
    position = np.array([home_show[0], home_show[1], samples[first, 2]])
    transfer = float(np.linalg.norm(position - samples[first])) > budget_m
    if transfer or initial_hold:
        # Without a planned takeoff: climb above home, then fly straight to the first point.
        items.append(change_speed(SPEED_TYPE_GROUND, limits.max_speed_xy_mps / 2))
        items.append(
            positioned(
                MAV_CMD_NAV_WAYPOINT,
                MAV_FRAME_GLOBAL_RELATIVE_ALT,
                samples_geo[first],
                relative_alt(samples_geo[first]),
                initial_hold,
            )
        )
        arrivals.append((len(items) - 1, float(times[first])))
        clock += initial_hold
    position = samples[first]
    speed_in = 0.0
    deviation = 0.0
    previous = first
    for j, leg in enumerate(legs):
        target = samples[leg.target]
        delta = target - position
        length = float(np.linalg.norm(delta))
        hold = waypoint_hold_s(leg.hold_s)
        # The vehicle's rule, not the plan's speed: it stops only to hold or before landing.
        stop = hold > 0 or j == len(legs) - 1
        limit = direction_speed_limit(
            delta / max(length, 1e-12),
            limits.max_speed_xy_mps,
            limits.max_speed_up_mps,
            limits.max_speed_down_mps,
        )
        planned = float(times[leg.target])
        speed = solve_leg_speed(length, planned - clock, speed_in, stop, accel, limit)
        duration, speed_in = leg_motion(length, speed_in, speed, stop, accel)
        clock += duration
        errors.append(clock - planned)
        clock += hold  # the next leg's speed absorbs what the whole-second hold left out
        speeds.append(speed)
        items.append(change_speed(SPEED_TYPE_GROUND, speed))
        items.append(
            positioned(
                MAV_CMD_NAV_WAYPOINT,
                MAV_FRAME_GLOBAL_RELATIVE_ALT,
                samples_geo[leg.target],
                relative_alt(samples_geo[leg.target]),
                hold,
            )
        )
        arrivals.append((len(items) - 1, planned))
        deviation = max(deviation, path.deviation(previous, leg.target) + arc_m)
        previous = leg.target
        position = target
    if descent is not None:
        down_time = float(times[descent.stop] - times[descent.start])
        height = float(samples[descent.start, 2] - samples[descent.stop, 2])
        down = solve_leg_speed(height, down_time, 0.0, True, accel, limits.max_speed_down_mps)
        errors.append(
            clock + leg_motion(height, 0.0, down, True, accel)[0] - float(times[descent.stop])
        )
    else:
        down = limits.max_speed_down_mps / 2
        if np.linalg.norm(position[:2] - home_show[:2]) > budget_m:
            # NAV_LAND flies home at the last leg's speed; the show did not plan this return.
            items.append(change_speed(SPEED_TYPE_GROUND, limits.max_speed_xy_mps / 2))
    items.append(change_speed(SPEED_TYPE_DESCENT, down))
    # A planned landing ends on the drone's spot of the home grid (its own home unless the
    # script lands on "any" home); without one, NAV_LAND returns it to its own home.
    landing = show.timeline.landing
    land_geo = home_geo
    if descent is not None and landing is not None and landing.homes == "any":
        spot = trajectory.positions_m[drone, descent.stop]
        land_geo = geo.show_to_geodetic(spot, origin, show.heading_deg)
    items.append(positioned(MAV_CMD_NAV_LAND, MAV_FRAME_GLOBAL_RELATIVE_ALT, land_geo, 0.0))
    if descent is not None:
        arrivals.append((len(items) - 1, float(times[descent.stop])))  # touchdown
    worst = max((abs(e) for e in errors), default=0.0)
    waypoints = sum(1 for it in items[1:] if it.command == MAV_CMD_NAV_WAYPOINT)
    return DroneMission(
        Mission(tuple(items)), waypoints, worst, deviation, tuple(speeds), tuple(arrivals)
    )


def setpoint_table(
    show: Show, trajectory: ShowTrajectory, drone: int, accel_rows: np.ndarray | None = None
) -> np.ndarray:
    """Rows of drone_NNN.setpoints.csv (K+1, 14): the trajectory in the NED frame of the drone's
    home. Yaw is constant, the show heading (every drone faces the show's +x axis)."""
    accel = accel_row_table(trajectory, drone) if accel_rows is None else accel_rows[drone]
    where = _where(show, trajectory, drone, show.homes_m[drone])
    return _setpoint_table(show, trajectory, drone, where, accel)


def _setpoint_table(
    show: Show, trajectory: ShowTrajectory, drone: int, where: _Where, accel_rows: np.ndarray
) -> np.ndarray:
    """`setpoint_table` of drone `drone` of `trajectory`, its accelerations (K+1, 3) given."""
    origin = (show.latitude_deg, show.longitude_deg, show.altitude_amsl_m)
    home_t = (float(where.home_geo[0]), float(where.home_geo[1]), float(where.home_geo[2]))
    ned = geo.geodetic_to_ned(where.samples_geo, home_t)
    vel = geo.show_vectors_to_home_ned(
        trajectory.velocities_mps[drone], origin, show.heading_deg, home_t
    )
    acc = geo.show_vectors_to_home_ned(accel_rows, origin, show.heading_deg, home_t)
    yaw = np.full((len(trajectory.times_s), 1), show.heading_deg % 360.0)
    return np.hstack(
        [trajectory.times_s[:, None], ned, vel, acc, yaw, trajectory.colors_rgb[drone]]
    )


def write_drone_missions(
    show: Show, part: ShowTrajectory, first: int, folder: Path, tolerance_m: float
) -> list[dict[str, Any]]:
    """Write drone_NNN.waypoints, .plan and .setpoints.csv of the drones of `part` (a part of
    the fleet: fleet drones first, first + 1, ...) into folder; return their entries of the
    report's missions section."""
    homes_m = show.homes_m[first : first + part.n_drones]
    entries = []
    for i, where in enumerate(_wheres(show, part.positions_m, homes_m)):
        name = drone_name(first + i)
        built = _build_mission(show, part, i, where, tolerance_m)
        (folder / f"{name}.waypoints").write_text(format_waypoints(built.mission), encoding="utf-8")
        cruise = max(built.speeds_mps, default=show.limits.max_speed_xy_mps / 2)
        plan = plan_text(built.mission, cruise, cruise)
        (folder / f"{name}.plan").write_text(plan, encoding="utf-8")
        table = _setpoint_table(show, part, i, where, accel_row_table(part, i))
        (folder / f"{name}.setpoints.csv").write_bytes(csv_bytes(SETPOINTS_HEADER, table, 6))
        entries.append(
            {
                "drone": name,
                "items": len(built.mission.items),
                "waypoints": built.waypoints,
                "max_arrival_error_s": round(built.max_arrival_error_s, 4),
                "max_deviation_m": round(built.max_deviation_m, 4),
                # Where it touches down, in show metres: the ground crew's pick-up spot.
                "landing_spot_m": part.positions_m[i, -1, :2].round(3).tolist(),
            }
        )
    return entries


def missions_section(
    trajectory: ShowTrajectory, drones: list[dict[str, Any]], tolerance_m: float
) -> dict[str, Any]:
    """The report.json section {"missions": {...}} over the drones' entries."""
    has_takeoff = any(s.kind == "takeoff" for s in trajectory.segments)
    has_descent = any(s.kind == "descent" for s in trajectory.segments)
    notes = []
    if not has_takeoff:
        notes.append(
            "the show has no takeoff: each mission climbs above its home and flies straight "
            "to its first formation point; that transfer is not part of the verified plan"
        )
    if not has_descent:
        notes.append(
            "the show has no landing: NAV_LAND flies each drone straight home at its last "
            "altitude; that return is not part of the verified plan"
        )
    return {
        "missions": {
            "tolerance_m": tolerance_m,
            "frame": "MAV_FRAME_GLOBAL_RELATIVE_ALT",
            "arrival_model": "point mass, fleet max_accel_mps2, DO_CHANGE_SPEED as speed along each leg",
            "max_arrival_error_s": max((d["max_arrival_error_s"] for d in drones), default=0.0),
            "notes": notes,
            "drones": drones,
        }
    }


def write_missions(
    show: Show, trajectory: ShowTrajectory, out_dir: Path, tolerance_m: float = DEFAULT_TOLERANCE_M
) -> dict[str, Any]:
    """Write drone_NNN.waypoints, .plan and .setpoints.csv into out_dir/drones, in process;
    return the report.json section {"missions": {...}}."""
    folder = Path(out_dir) / "drones"
    folder.mkdir(parents=True, exist_ok=True)
    drones = []
    for start in range(0, trajectory.n_drones, MISSIONS_PER_BATCH):
        part = fleet_part(trajectory, start, start + MISSIONS_PER_BATCH)
        drones += write_drone_missions(show, part, start, folder, tolerance_m)
    return missions_section(trajectory, drones, tolerance_m)
