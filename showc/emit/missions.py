"""Per-drone MAVLink missions (.waypoints, .plan) and setpoint files, from a planned show.

Mission of drone i (ArduPilot conventions; seq 0 is home, as ArduPilot and QGC WPL expect):

  0  home                 MAV_FRAME_GLOBAL, altitude AMSL
  1  DO_CHANGE_SPEED      climb speed so the takeoff takes as long as planned
  2  NAV_TAKEOFF          at home, to the altitude of the first planned airborne point
  .  DO_CHANGE_SPEED + NAV_WAYPOINT per leg (ground speed; holds as waypoint hold times)
  .  DO_CHANGE_SPEED      descent speed
  n  NAV_LAND             in place (latitude and longitude 0), below the last waypoint,
                          which is held above the drone's landing spot: its own home, or
                          with landing homes "any" its assigned spot of the home grid

Positions use MAV_FRAME_GLOBAL_RELATIVE_ALT (altitude relative to home); latitude and
longitude come from the show origin and heading through pymap3d (`showc.geo`) and are kept
as integers of 1e-7 degree, the unit MISSION_ITEM_INT carries, so a file and an upload hold
exactly the same numbers.

Waypoints are chosen greedily (longest leg first) so that every straight leg stays within the
tolerance of the exact zero-order-hold path, and leg speeds are solved against the leg model
of ArduCopter's S-curves (`showc.legs`) so that the modelled arrival times follow the plan
where ArduCopter can fly them (a leg too short for its speed is predicted late, as flown).
Holds become whole-second waypoint hold times (ArduPilot keeps whole seconds, at most 65535);
the next leg's speed absorbs the fraction. The fake vehicles fly AUTO with the same model; the
report's arrival errors are what to expect from it (measured against ArduCopter SITL in
sitl_tests/README.md).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from showc import geo
from showc.compiled.mission import (
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MAV_FRAME_MISSION,
    MAX_HOLD_S,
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
from showc.legs import (
    LAND_SETTLE_S,
    SETTLE_S,
    START_LAG_HORIZONTAL_S,
    START_LAG_S,
    START_LAG_VERTICAL_S,
    Kinematics,
    MissionLegs,
    clamp,
    direction_accel_limit,
    direction_speed_limit,
    leg_motion,
    mission_motion,
    shaped_start_kinematics,
    solve_leg_speed,
    start_lag_s,
)
from showc.names import drone_name
from showc.show.model import Show, fence_clearance, zone_clearance
from showc.trajectory import ShowTrajectory

DEFAULT_TOLERANCE_M = 0.2
QUANTIZATION_M = 0.012  # 1e-7 degree of latitude is 1.1 cm
MIN_FIT_TOLERANCE_M = 0.001
# The separation margin of a pair the plan keeps at the safety distance is millimetres; a fit
# that tight cuts the path into 0.1 s legs, whose S-curves ArduCopter (and the arrival model)
# flies seconds late, which breaks separation far more than a few centimetres of chord would.
SEPARATION_FIT_FLOOR_M = 0.03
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


def fit_legs(path: _Path, start: int, stop: int, tolerance_m: float | np.ndarray) -> list[int]:
    """Sample indices start..stop (both kept) whose chords stay within tolerance of the path;
    `tolerance_m` is one figure or one per interval (K,), a chord keeping the least of its own.

    Greedy longest reach: gallop then bisect for the farthest valid end. The chosen legs are
    always checked; only minimality rests on validity being (nearly) monotonic in the end.
    """
    local = np.broadcast_to(np.asarray(tolerance_m, dtype=float), (len(path.mids_m),))

    def fits(a: int, b: int) -> bool:
        return path.deviation(a, b) <= float(local[a:b].min())

    chosen = [start]
    a = start
    while a < stop:
        good, step = a + 1, 1
        bad = None
        while True:
            probe = min(a + step, stop)
            if fits(a, probe):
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
                if fits(a, mid):
                    good = mid
                else:
                    bad = mid
        chosen.append(good)
        a = good
    return chosen


# --- building one mission ------------------------------------------------------------------


@dataclass(frozen=True)
class DroneMission:
    mission: Mission
    waypoints: int  # NAV_WAYPOINTs along the show
    max_arrival_error_s: float  # modelled arrival time minus planned, largest magnitude
    max_deviation_m: float  # straight legs from the exact path, largest
    speeds_mps: tuple[float, ...]  # cruise speed along each leg between takeoff and landing
    arrivals: tuple[tuple[int, float], ...] = ()  # (seq, planned time s) of each planned arrival
    arrival_table: tuple[dict[str, Any], ...] = ()  # per NAV item: seq, planned/predicted times
    legs: MissionLegs | None = None  # what the stored mission flies, for the verifier
    landing_spot_m: tuple[float, float] = (0.0, 0.0)  # show frame, where NAV_LAND touches down


def _spans(
    trajectory: ShowTrajectory, path: _Path, first: int, last: int
) -> tuple[float, list[tuple[int, int, float]]]:
    """The moving stretches from sample `first` to `last`: the plan's hold before the first
    one (s) and (start, stop, hold after it in s) of each, holds and still moves merged."""
    segments = [s for s in trajectory.segments if s.stop > first and s.start < last]
    kinds = (
        [
            ("hold" if s.kind == "hold" else "move", max(s.start, first), min(s.stop, last))
            for s in segments
        ]
        if segments
        else [("move", first, last)]
    )
    times = trajectory.times_s
    initial = 0.0
    spans: list[tuple[int, int, float]] = []
    for kind, a, b in kinds:
        if b <= a:
            continue
        still = float(np.ptp(path.samples_m[a : b + 1], axis=0).max()) < 1e-9
        if kind == "hold" or still:
            hold = float(times[b] - times[a])
            if spans:
                start, stop, before = spans[-1]
                spans[-1] = (start, stop, before + hold)
            else:
                initial += hold
            continue
        if spans and spans[-1][1] == a and spans[-1][2] < HOLD_STOP_S:
            spans[-1] = (spans[-1][0], b, 0.0)  # a pass-through point: one moving stretch
        else:
            spans.append((a, b, 0.0))
    return initial, spans


HOLD_STOP_S = 0.5  # shorter planned holds are flown through, longer ones stop and wait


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


@dataclass(frozen=True)
class VehicleSettings:
    """The ArduCopter parameters the missions rely on (written to OUT/ardupilot.parm, set on
    each vehicle at upload) and the kinematics the arrival model derives from them.

    ArduCopter 4.7 flies AUTO legs as S-curves: speed along a leg limited by WPNAV_SPEED (or
    the mission's DO_CHANGE_SPEED), WPNAV_SPEED_UP/DN; acceleration by WPNAV_ACCEL and
    WPNAV_ACCEL_Z; jerk by WPNAV_JERK; snap by jerk * pi / (2 * ATC_INPUT_TC) and the attitude
    controller's ATC_ACC_R_MAX * g, both halved. The attitude parameters are the vehicle's own
    tuning and are not set here: the model assumes ArduCopter's defaults (ATC_INPUT_TC 0.15 s,
    ATC_ACC_R_MAX 110000 cdeg/s^2). NAV_TAKEOFF and NAV_LAND use the vertical position
    controller (jerk PSC_JERK_D, default 5 m/s^3); NAV_LAND descends at LAND_SPEED_HIGH down
    to LAND_ALT_LOW, then at LAND_SPEED: both are set to one landing speed.
    """

    speed_xy_mps: float
    speed_up_mps: float
    speed_down_mps: float
    accel_xy_mps2: float
    accel_z_mps2: float
    jerk_mps3: float
    radius_m: float
    land_speed_mps: float
    max_tilt_deg: float = 30.0  # the fleet.vehicle tilt: ANGLE_MAX

    @property
    def snap_mps4(self) -> float:
        snap = self.jerk_mps3 * math.pi / (2.0 * max(ATC_INPUT_TC_S, 0.1))
        return 0.5 * min(snap, math.radians(ATC_ACC_R_MAX_CDEG / 100.0) * GRAVITY_MPS2)

    def leg_kinematics(self, unit: np.ndarray) -> Kinematics:
        accel = direction_accel_limit(unit, self.accel_xy_mps2, self.accel_z_mps2)
        return Kinematics(accel, self.jerk_mps3, self.snap_mps4, legs_from_rest=True)

    @property
    def vertical_kinematics(self) -> Kinematics:
        return Kinematics(self.accel_z_mps2, PSC_JERK_D_MPS3)

    @property
    def landing_kinematics(self) -> Kinematics:
        """NAV_LAND's descent from the hover to the landing speed, as ArduCopter's position
        controller shapes it (`showc.legs.shaped_start_lag_s`)."""
        return shaped_start_kinematics(self.land_speed_mps, self.accel_z_mps2, PSC_JERK_D_MPS3)

    def parameters(self) -> list[tuple[str, float, str]]:
        """(name, value, comment) of each parameter, in ArduCopter's units."""
        return [
            ("WPNAV_SPEED", round(self.speed_xy_mps * 100), "cm/s, fleet max_speed_xy_mps"),
            ("WPNAV_SPEED_UP", round(self.speed_up_mps * 100), "cm/s, fleet max_speed_up_mps"),
            ("WPNAV_SPEED_DN", round(self.speed_down_mps * 100), "cm/s, max_speed_down_mps"),
            ("WPNAV_ACCEL", round(self.accel_xy_mps2 * 100), "cm/s/s, fleet max_accel_mps2"),
            ("WPNAV_ACCEL_Z", round(self.accel_z_mps2 * 100), "cm/s/s, fleet max_accel_mps2"),
            ("WPNAV_JERK", self.jerk_mps3, "m/s/s/s: short S-curve ramps"),
            (
                "WPNAV_RADIUS",
                round(self.radius_m * 100),
                "cm: holds start within it; corners cut at most this much",
            ),
            ("PSC_JERK_XY", PSC_JERK_XY_MPS3, "m/s/s/s: targets follow the plan's steps"),
            ("ANGLE_MAX", round(self.max_tilt_deg * 100), "cdeg, fleet.vehicle max_tilt_deg"),
            ("LAND_SPEED", round(self.land_speed_mps * 100), "cm/s, the verified descent"),
            ("LAND_SPEED_HIGH", round(self.land_speed_mps * 100), "cm/s, the same speed"),
        ]


ATC_INPUT_TC_S = 0.15  # ArduCopter's default attitude input time constant (not set by showc)
ATC_ACC_R_MAX_CDEG = 110000.0  # ArduCopter's default roll acceleration limit, cdeg/s^2
GRAVITY_MPS2 = 9.80665
PSC_JERK_D_MPS3 = 5.0  # ArduCopter's default vertical jerk limit (takeoff, landing)
WPNAV_JERK_MPS3 = 20.0  # the largest WPNAV_JERK: S-curve ramps of about 0.2-0.3 s
# The largest PSC_JERK_XY. ArduCopter shapes every position target (GUIDED setpoints, AUTO's
# S-curves) to this jerk before its loops see it; the plan changes its acceleration in steps,
# and at the default 5 m/s^3 the paper show's drones overshot their last points by up to
# 0.6 m on SITL in calm air (0.1 m at 20).
PSC_JERK_XY_MPS3 = 20.0
MAX_LAND_SPEED_MPS = 1.0
# WPNAV_RADIUS no tighter than this: a waypoint's hold starts only once the drone is within
# it, and on SITL a drone stopping after a 31 m climbing leg at 2.4 m/s overshot by 0.3 m and
# came back within 20 cm 1.3 s later, holding that much longer than planned (at 50 cm, on
# time). It also bounds how much a pass-through corner may be cut.
MIN_RADIUS_M = 0.5


def vehicle_settings(show: Show, tolerance_m: float = DEFAULT_TOLERANCE_M) -> VehicleSettings:
    """The parameters for a show's fleet, clamped to the ranges ArduCopter accepts."""
    limits = show.limits
    return VehicleSettings(
        speed_xy_mps=clamp(limits.max_speed_xy_mps, 0.1, 20.0),
        speed_up_mps=clamp(limits.max_speed_up_mps, 0.1, 10.0),
        speed_down_mps=clamp(limits.max_speed_down_mps, 0.1, 5.0),
        accel_xy_mps2=clamp(limits.max_accel_mps2, 0.5, 5.0),
        accel_z_mps2=clamp(limits.max_accel_mps2, 0.5, 5.0),
        jerk_mps3=WPNAV_JERK_MPS3,
        radius_m=clamp(max(tolerance_m, MIN_RADIUS_M), 0.05, 10.0),
        land_speed_mps=clamp(min(limits.max_speed_down_mps, MAX_LAND_SPEED_MPS), 0.3, 2.0),
        # the lean the plan's vehicle model and the MPC assume; ArduCopter's default of 30°
        # saturated a drone flying the paper show upwind in SITL's 14 m/s wind for 1.9 s
        max_tilt_deg=clamp(show.script.fleet.vehicle.max_tilt_deg, 10.0, 80.0),
    )


def parm_text(settings: VehicleSettings, show_name: str) -> str:
    """OUT/ardupilot.parm: ArduPilot's defaults-file format, `NAME VALUE` per line."""
    lines = [
        f"# showc: ArduCopter parameters '{show_name}' is timed and tracked with",
        "# (the missions in AUTO, the setpoints of `showc fly` in GUIDED; `showc upload` sets",
        "# them on every vehicle)",
    ]
    for name, value, comment in settings.parameters():
        lines.append(f"{name} {_format_value(value)}  # {comment}")
    return "\n".join(lines) + "\n"


def _format_value(value: float) -> str:
    return str(int(value)) if float(value).is_integer() else f"{value:g}"


def altitude_cm(altitude_m: float) -> float:
    """An altitude as ArduPilot stores it: whole centimetres."""
    return round(altitude_m * 100.0) / 100.0


@dataclass(frozen=True)
class StartPlan:
    """How the missions of a show without a takeoff reach the first formation point: a
    vertical NAV_TAKEOFF above home, then a straight leg, every drone arriving at the first
    point `lead_s` after the mission start (show time 0)."""

    climb_s: float  # every drone's climb takes this long
    lead_s: float  # mission start to show time 0


def start_plan(show: Show, trajectory: ShowTrajectory, settings: VehicleSettings) -> StartPlan:
    """The common climb and transfer times of the fleet (its slowest drone at half speed)."""
    first = trajectory.positions_m[:, 0]
    homes = show.homes_m
    heights = np.maximum(first[:, 2] - homes[:, 2], 0.0)
    climb_speed = settings.speed_up_mps / 2
    climb_s = max(
        leg_motion(float(h), 0.0, climb_speed, True, settings.vertical_kinematics)[0]
        for h in heights
    )
    transfer_s = 0.0
    for drone in range(show.n_drones):
        delta = first[drone] - np.array([homes[drone, 0], homes[drone, 1], first[drone, 2]])
        length = float(np.linalg.norm(delta))
        if length < settings.radius_m:  # already there: ArduCopter's settle (SETTLE_S)
            transfer_s = max(transfer_s, SETTLE_S + length / (settings.speed_xy_mps / 2))
        else:
            unit = delta / length
            limit = direction_speed_limit(
                unit, settings.speed_xy_mps, settings.speed_up_mps, settings.speed_down_mps
            )
            kin = settings.leg_kinematics(unit)
            transfer_s = max(transfer_s, leg_motion(length, 0.0, limit / 2, True, kin)[0])
    # whole tenths of a second, so the show clock starts on a round figure
    # and the hold that makes the first point a stop (START_HOLD_S), when the plan has none
    opening = trajectory.segments[0] if trajectory.segments else None
    planned_hold = (
        float(trajectory.times_s[opening.stop] - trajectory.times_s[0])
        if opening is not None and opening.kind == "hold" and opening.start == 0
        else 0.0
    )
    # ... and ArduCopter's START_LAG_S after that hold, which the arrival there makes room for
    lead_s = climb_s + transfer_s + (0.0 if waypoint_hold_s(planned_hold) else START_HOLD_S)
    lead_s += START_LAG_S
    return StartPlan(climb_s, math.ceil(lead_s * 10.0) / 10.0)


# The last waypoint before NAV_LAND is held this long, so that the descent in place starts
# from a settled hover above the landing spot. With NAV_LAND at the spot, after an unheld stop
# ArduCopter 4.7 began the descent 0.9-1.9 s after the stop completed (full_show_64 on SITL,
# the drone still bouncing from the stop); after a 1 s hold, 0.25-1.1 s after it, and a 2 s
# hold shortened that no further (in place it starts as the hold ends: LAND_SETTLE_S).
LAND_HOLD_S = 1.0

# A waypoint without a hold that another waypoint follows is flown through by ArduCopter, but
# the plan starts at rest on its first formation point: without a planned hold there, the
# missions arrive this long before show time 0 and hold (whole seconds, as ArduCopter keeps
# holds) so that the stop the model flies is the one ArduCopter flies.
START_HOLD_S = 1.0


def landing_in_place_problem(show: Show, trajectory: ShowTrajectory) -> str | None:
    """Why a show without a landing cannot land in place (vertically below its last
    points), or None. Landing columns whose horizontal distances are at least the safety
    distance never come closer than that whatever their timing; closer ones might."""
    if any(s.kind == "descent" for s in trajectory.segments) or show.n_drones < 2:
        return None
    last = trajectory.positions_m[:, -1, :2]
    pairs = cKDTree(last).query_pairs(show.safety_distance_m * (1 - 1e-9), output_type="ndarray")
    if len(pairs) == 0:
        return None
    i, j = (int(x) for x in pairs[0])
    distance = float(np.linalg.norm(last[i] - last[j]))
    return (
        f"the show has no landing, so each drone would land vertically below its last point; "
        f"{len(pairs)} pair(s) of those points are closer horizontally than the safety distance "
        f"{show.safety_distance_m:g} m ({drone_name(i)} and {drone_name(j)}: {distance:.2f} m), "
        "so their descents could collide"
    )


def build_mission(
    show: Show,
    trajectory: ShowTrajectory,
    drone: int,
    tolerance_m: float = DEFAULT_TOLERANCE_M,
    start: StartPlan | None = None,
) -> DroneMission:
    """The mission of one drone; see the module docstring for its layout."""
    settings = vehicle_settings(show, tolerance_m)
    start = start or start_plan(show, trajectory, settings)
    where = _where(show, trajectory, drone, show.homes_m[drone])
    margin = separation_margins(show, trajectory)[drone]
    return _build_mission(show, trajectory, drone, where, tolerance_m, settings, start, margin)


def separation_margins(show: Show, trajectory: ShowTrajectory) -> np.ndarray:
    """Each drone's margin over the safety distance at each interval (n, K): half of how much
    farther than the safety distance its nearest neighbour is at the interval's two samples
    (at most DEFAULT_TOLERANCE_M ... inf where no drone is near). Two drones' legs that each
    stray less than this from the plan cannot, by geometry alone, close the gap."""
    n, samples = trajectory.positions_m.shape[:2]
    nearest = np.full((n, samples), np.inf)
    if n >= 2:
        for k in range(samples):
            distance, _ = cKDTree(trajectory.positions_m[:, k]).query(
                trajectory.positions_m[:, k], k=2
            )
            nearest[:, k] = distance[:, 1]
    margin = 0.5 * (nearest - show.safety_distance_m)
    return np.minimum(margin[:, :-1], margin[:, 1:])


def _local_tolerance(
    show: Show,
    samples_m: np.ndarray,
    mids_m: np.ndarray,
    tolerance_m: float,
    margin_m: np.ndarray | None = None,
) -> np.ndarray:
    """The fit tolerance at each interval (K,): never more than the plan's clearance from a
    no-fly zone or the geofence there (at both samples and the midpoint), nor than the
    drone's separation margin `margin_m` (K,) there, though never below
    SEPARATION_FIT_FLOOR_M for the margin (zones and fence have no floor)."""
    tol = np.full(len(mids_m), tolerance_m)
    if margin_m is not None:
        tol = np.minimum(tol, np.maximum(margin_m, SEPARATION_FIT_FLOOR_M))
    points = [samples_m[:-1], samples_m[1:], mids_m]
    for zone in show.zones:
        clearance = np.minimum.reduce([zone_clearance(zone, p) for p in points])
        tol = np.minimum(tol, np.maximum(clearance, 0.0))
    if show.fence is not None:
        clearance = np.minimum.reduce([fence_clearance(show.fence, p) for p in points])
        tol = np.minimum(tol, np.maximum(clearance, 0.0))
    return tol


_Nav = tuple[int, float, bool, float, Kinematics, float | None, float]


def _build_mission(
    show: Show,
    trajectory: ShowTrajectory,
    drone: int,
    where: _Where,
    tolerance_m: float,
    settings: VehicleSettings,
    start: StartPlan,
    margin_m: np.ndarray | None = None,
) -> DroneMission:
    """The mission of drone `drone` of `trajectory` (which may hold a part of the fleet: its
    home and geodetic samples come in `where`; its separation margins in `margin_m` (K,))."""
    times = trajectory.times_s
    path, arc_m = _path(trajectory, drone)
    local = _local_tolerance(show, path.samples_m, path.mids_m, tolerance_m, margin_m)
    # what the chord may stray: the local tolerance less the arc between check points and
    # the position quantisation; never below a millimetre, so straight stretches stay one leg
    budget = np.maximum(local - arc_m - QUANTIZATION_M, MIN_FIT_TOLERANCE_M)
    home_geo = where.home_geo
    home_alt = float(home_geo[2])
    samples = path.samples_m
    samples_geo = where.samples_geo

    def relative_alt(geodetic: np.ndarray) -> float:
        return altitude_cm(float(geodetic[2]) - home_alt)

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
            z=altitude_cm(home_alt),
            current=1,
        ),
    ]
    # (item, along-leg cruise speed, stop, hold, kinematics, planned arrival, settle before the
    # leg) of every NAV item after home, in order; the flown times come from the leg model over
    # the stored numbers
    navs: list[_Nav] = []
    vertical = settings.vertical_kinematics
    takeoff_alt = relative_alt(samples_geo[first])
    height = max(float(samples[first, 2] - where.home_m[2]), 0.0)
    initial_hold, spans = _spans(trajectory, path, first, last)
    initial_hold = waypoint_hold_s(initial_hold)
    above_home = np.array([where.home_m[0], where.home_m[1], samples[first, 2]])
    # the first formation point right above the takeoff: ArduCopter settles onto it
    first_settle = (
        SETTLE_S if float(np.linalg.norm(samples[first] - above_home)) < settings.radius_m else 0.0
    )
    if takeoff is not None:
        climb_time = float(times[first] - times[0])
        t0 = float(times[0])
        if initial_hold:  # arrive at the first point on time, settle included
            climb_time = max(climb_time - first_settle, 0.1)
    else:
        climb_time = start.climb_s
        t0 = float(times[0]) - start.lead_s
    climb = solve_leg_speed(height, climb_time, 0.0, True, vertical, settings.speed_up_mps)
    climb = round(climb, 2)
    items.append(change_speed(SPEED_TYPE_CLIMB, climb))
    items.append(
        positioned(MAV_CMD_NAV_TAKEOFF, MAV_FRAME_GLOBAL_RELATIVE_ALT, home_geo, takeoff_alt)
    )
    navs.append(
        (len(items) - 1, climb, True, 0.0, vertical, float(times[first]) if takeoff else None, 0.0)
    )
    # later legs climb within the fleet's limit again
    items.append(change_speed(SPEED_TYPE_CLIMB, settings.speed_up_mps))
    position = above_home
    clock = t0 + leg_motion(height, 0.0, climb, True, vertical)[0]
    if takeoff is None or initial_hold:
        # the first formation point: straight from above home, arriving at show time 0 (or
        # START_HOLD_S before it, to stop there, when the plan holds there for less)
        # ... and held so that the hold ends ArduCopter's START_LAG_S before the plan leaves,
        # so that the first leg starts on time
        first_due = float(times[first]) - (0.0 if initial_hold else START_HOLD_S) - START_LAG_S
        delta = samples[first] - position
        length = float(np.linalg.norm(delta))
        unit = delta / length if length > 0 else np.array([1.0, 0.0, 0.0])
        limit = direction_speed_limit(
            unit, settings.speed_xy_mps, settings.speed_up_mps, settings.speed_down_mps
        )
        kin = settings.leg_kinematics(unit)
        available = first_due - clock - first_settle
        speed = solve_leg_speed(length, available, 0.0, True, kin, limit)
        speed = _ground_speed_item(items, unit, speed, settings)
        # held until the plan leaves the point, from where the model has the drone arrive
        # (whole seconds, at least one: a stop); the next leg's speed makes up the fraction
        arrival = clock + first_settle + leg_motion(length, 0.0, speed, True, kin)[0]
        departure = float(times[first]) + initial_hold
        first_hold = float(min(max(round(departure - START_LAG_S - arrival), 1), MAX_HOLD_S))
        items.append(
            positioned(
                MAV_CMD_NAV_WAYPOINT,
                MAV_FRAME_GLOBAL_RELATIVE_ALT,
                samples_geo[first],
                relative_alt(samples_geo[first]),
                first_hold,
            )
        )
        navs.append((len(items) - 1, speed, True, first_hold, kin, first_due, first_settle))
        clock = arrival + first_hold
    position = samples[first]
    speed_in = 0.0
    deviation = 0.0
    for n, (a, b, hold_after) in enumerate(spans):
        final = n == len(spans) - 1
        stops_at_end = final or hold_after >= HOLD_STOP_S
        chosen = fit_legs(path, a, b, budget)
        for start_leg, end in itertools.pairwise(chosen):
            stop = end == b and stops_at_end
            target = samples[end]
            delta = target - position
            length = float(np.linalg.norm(delta))
            unit = delta / max(length, 1e-12)
            limit = direction_speed_limit(
                unit, settings.speed_xy_mps, settings.speed_up_mps, settings.speed_down_mps
            )
            kin = settings.leg_kinematics(unit)
            planned = float(times[end])
            # a leg that starts from rest after a hold starts late, the more so the more level
            lag = start_lag_s(unit) if navs[-1][3] > 0 else 0.0
            speed = solve_leg_speed(length, planned - clock - lag, speed_in, stop, kin, limit)
            speed = _ground_speed_item(items, unit, speed, settings)
            duration, speed_in = leg_motion(length, speed_in, speed, stop, kin)
            arrival = clock + lag + duration
            hold = 0.0
            if stop and hold_after >= HOLD_STOP_S:
                # wait for the plan's departure: the hold re-syncs the mission with the plan
                wait = round(float(times[b]) + hold_after - START_LAG_S - arrival)
                hold = float(min(max(wait, 1), MAX_HOLD_S))
            elif stop and final and end == b:
                # the stop before NAV_LAND, held so that the descent starts from a settled hover
                hold = LAND_HOLD_S
            clock = arrival + hold
            items.append(
                positioned(
                    MAV_CMD_NAV_WAYPOINT,
                    MAV_FRAME_GLOBAL_RELATIVE_ALT,
                    samples_geo[end],
                    relative_alt(samples_geo[end]),
                    hold,
                )
            )
            navs.append((len(items) - 1, speed, stop, hold, kin, planned, lag))
            deviation = max(deviation, path.deviation(start_leg, end) + arc_m)
            position = target
    # NAV_LAND: straight down at the landing speed from the held last point, which is above
    # the planned spot of a planned descent (its own home, or with landing homes "any" its
    # assigned spot), else the last formation point. Latitude and longitude 0: ArduPilot's
    # "land where you are", whose descent starts as the hold ends (LAND_SETTLE_S); at a
    # position it first flies a leg to there at its current altitude truncated to whole
    # centimetres, 0-3 cm long, starting the descent at once or 0.8 s late by the sign of a
    # sub-centimetre hover error (see LAND_SETTLE_S)
    land = settings.land_speed_mps
    items.append(change_speed(SPEED_TYPE_DESCENT, land))
    items.append(MissionItem(MAV_CMD_NAV_LAND, MAV_FRAME_GLOBAL_RELATIVE_ALT))
    touchdown = float(times[descent.stop]) if descent is not None else None
    # the speed demand from the hover shaped by the position controller (landing_kinematics);
    # it does not brake at the ground but touches down at the landing speed (SITL: "SIM Hit
    # ground at 0.999 m/s"), so the leg does not stop
    landing = settings.landing_kinematics
    navs.append((len(items) - 1, land, False, 0.0, landing, touchdown, LAND_SETTLE_S))
    mission = Mission(tuple(items))
    flown = mission_legs(mission, navs, t0, show, settings)
    motion = mission_motion(flown)
    arrivals: list[dict[str, Any]] = []
    planned_arrivals: list[tuple[int, float]] = []
    errors = []
    for k, (seq, _speed, _stop, hold, _kin, due, _settle) in enumerate(navs):
        predicted = float(motion.arrivals_s[k])
        if due is not None:
            errors.append(predicted - due)
            planned_arrivals.append((seq, due))
        arrivals.append(
            {
                "seq": seq,
                "command": items[seq].command,
                "planned_s": None if due is None else round(due, 3),
                "predicted_s": round(predicted, 3),
                # ArduCopter reports the item reached when its hold is over
                "reached_s": round(predicted + hold, 3),
            }
        )
    worst = max((abs(e) for e in errors), default=0.0)
    waypoints = sum(1 for it in items[1:] if it.command == MAV_CMD_NAV_WAYPOINT)
    return DroneMission(
        mission,
        waypoints,
        worst,
        deviation,
        tuple(n[1] for n in navs[1:-1]),
        tuple(planned_arrivals),
        tuple(arrivals),
        flown,
        (float(flown.targets_m[-1][0]), float(flown.targets_m[-1][1])),
    )


def _ground_speed_item(
    items: list[MissionItem], unit: np.ndarray, speed_mps: float, settings: VehicleSettings
) -> float:
    """Append the DO_CHANGE_SPEED items that make ArduCopter fly `speed_mps` along a leg of
    direction `unit`; return the along-leg speed the stored values give.

    ArduCopter takes the ground speed as the horizontal limit and the climb and descent
    speeds as the vertical ones, and flies a leg at the largest speed within all three
    (`direction_speed_limit`). A leg whose ground speed would be too slow to set (steep or
    vertical legs) is timed by its vertical limit instead, which the next leg restores.

    The limit that times the leg comes first: ArduCopter runs the first DO item before a
    waypoint as it starts the leg and the others just after, and a climb speed changed once
    a leg has started was not flown on SITL (a steep climb behind its climb speed as second
    item arrived 6 s early, bench/sitl_arrivals.py), while a ground speed second was flown
    only after the leg had sped up toward the one before."""
    horizontal = float(np.hypot(unit[0], unit[1]))
    kind = SPEED_TYPE_CLIMB if unit[2] > 0 else SPEED_TYPE_DESCENT
    if horizontal < VERTICAL_LEG or speed_mps * horizontal < MIN_DO_SPEED:
        vertical = max(speed_mps * abs(float(unit[2])), MIN_DO_SPEED)
        items.append(change_speed(kind, vertical))
        items.append(change_speed(SPEED_TYPE_GROUND, settings.speed_xy_mps))
        stored = items[-2].param2
        up, down = settings.speed_up_mps, settings.speed_down_mps
        up, down = (stored, down) if unit[2] > 0 else (up, stored)
        return direction_speed_limit(unit, items[-1].param2, up, down)
    # the vertical limits back at the fleet's where a steep leg before changed them: before
    # the ground speed only the one that would otherwise slow this leg, the others after it
    # (they are for the legs to come): of two DO items ArduCopter applies the second only
    # once the leg has begun, and a ground speed second let a leg from rest accelerate
    # toward the ground speed before it, 0.86 m/s against 0.47, and arrive 0.5 s early (SITL)
    ground = speed_mps * horizontal
    first: list[MissionItem] = []
    after: list[MissionItem] = []
    for speed_type, fleet in (
        (SPEED_TYPE_CLIMB, settings.speed_up_mps),
        (SPEED_TYPE_DESCENT, settings.speed_down_mps),
    ):
        last = next(
            (
                it
                for it in reversed(items)
                if it.command == MAV_CMD_DO_CHANGE_SPEED and it.param1 == speed_type
            ),
            None,
        )
        if last is None or abs(last.param2 - float(np.float32(fleet))) <= 1e-6:
            continue
        this_way = (speed_type == SPEED_TYPE_CLIMB) == (unit[2] > 0) and abs(unit[2]) > 1e-9
        stale = last.param2 / abs(float(unit[2])) if this_way else math.inf
        binds = stale < ground / max(horizontal, 1e-12)
        (first if binds else after).append(change_speed(speed_type, fleet))
    items.extend(first)
    items.append(change_speed(SPEED_TYPE_GROUND, ground))
    stored = items[-1].param2
    items.extend(after)
    return direction_speed_limit(unit, stored, settings.speed_up_mps, settings.speed_down_mps)


VERTICAL_LEG = 1e-3  # horizontal share of a leg's direction below which it is vertical
MIN_DO_SPEED = 0.2  # m/s: ArduCopter ignores slower DO_CHANGE_SPEED ground speeds


def mission_legs(
    mission: Mission,
    navs: list[_Nav],
    start_s: float,
    show: Show,
    settings: VehicleSettings,
) -> MissionLegs:
    """The legs the mission's stored numbers fly (positions from the quantised items, back in
    the show frame): what the verifier checks and the arrival model times (`settings`: the
    parameters the mission starts AUTO with)."""
    origin = (show.latitude_deg, show.longitude_deg, show.altitude_amsl_m)
    home = mission.home
    rows = []
    for seq, *_ in navs:
        it = mission.items[seq]
        rows.append((it.latitude_deg, it.longitude_deg, home.z + it.z))
    rows.append((home.latitude_deg, home.longitude_deg, home.z))
    points = geo.geodetic_to_show(np.array(rows), origin, show.heading_deg)
    home_m = points[-1]
    targets = points[:-1].copy()
    # NAV_TAKEOFF climbs above home; NAV_LAND descends to the ground (home's altitude), in
    # place (latitude and longitude 0) below the waypoint before it
    targets[0, :2] = home_m[:2]
    land = mission.items[navs[-1][0]]
    if land.command == MAV_CMD_NAV_LAND and land.x == 0 and land.y == 0 and len(targets) > 1:
        targets[-1, :2] = targets[-2, :2]
    targets[-1, 2] = home_m[2]
    return MissionLegs(
        start_s=start_s,
        start_m=home_m,
        targets_m=targets,
        cruise_mps=np.array([n[1] for n in navs]),
        stop=np.array([n[2] for n in navs]),
        hold_s=np.array([n[3] for n in navs]),
        kinematics=tuple(n[4] for n in navs),
        seq=tuple(n[0] for n in navs),
        settle_s=np.array([n[6] for n in navs]),
        planned_mps=_planned_speeds(mission, [n[0] for n in navs], home_m, targets, settings),
    )


def _planned_speeds(
    mission: Mission,
    seqs: list[int],
    start_m: np.ndarray,
    targets_m: np.ndarray,
    settings: VehicleSettings,
) -> np.ndarray:
    """Along each leg (m,), the speed the limits in force before its own DO_CHANGE_SPEED items
    give: AUTO starts at WPNAV_SPEED, _UP and _DN (OUT/ardupilot.parm), and each DO item
    changes one of them for the legs after it."""
    limits = {
        SPEED_TYPE_GROUND: settings.speed_xy_mps,
        SPEED_TYPE_CLIMB: settings.speed_up_mps,
        SPEED_TYPE_DESCENT: settings.speed_down_mps,
    }
    planned = np.zeros(len(seqs))
    previous, first = start_m, 1
    for k, (seq, target) in enumerate(zip(seqs, targets_m, strict=True)):
        before = dict(limits)
        for it in mission.items[first:seq]:
            if it.command == MAV_CMD_DO_CHANGE_SPEED and it.param2 > 0 and it.param1 in limits:
                limits[it.param1] = it.param2
        delta = target - previous
        unit = delta / max(float(np.linalg.norm(delta)), 1e-12)
        planned[k] = direction_speed_limit(
            unit, before[SPEED_TYPE_GROUND], before[SPEED_TYPE_CLIMB], before[SPEED_TYPE_DESCENT]
        )
        previous, first = target, seq + 1
    return planned


def _pass_through(legs: MissionLegs | None) -> int:
    """NAV_WAYPOINTs of a mission flown through without stopping or holding (NAV_LAND, the
    last leg, touches down without braking but passes through nothing)."""
    if legs is None:
        return 0
    return int(np.count_nonzero(~legs.stop[:-1].astype(bool) & (legs.hold_s[:-1] <= 0)))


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
    show: Show,
    part: ShowTrajectory,
    first: int,
    folder: Path,
    tolerance_m: float,
    start: StartPlan,
    margins_m: np.ndarray | None = None,
) -> list[dict[str, Any]]:
    """Write drone_NNN.waypoints, .plan and .setpoints.csv of the drones of `part` (a part of
    the fleet: fleet drones first, first + 1, ...) into folder; return their entries of the
    report's missions section (each with its flown legs under "_legs", for the verifier)."""
    settings = vehicle_settings(show, tolerance_m)
    homes_m = show.homes_m[first : first + part.n_drones]
    entries = []
    for i, where in enumerate(_wheres(show, part.positions_m, homes_m)):
        name = drone_name(first + i)
        margin = None if margins_m is None else margins_m[i]
        built = _build_mission(show, part, i, where, tolerance_m, settings, start, margin)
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
                # flown through without stopping: ArduCopter is later than the model there
                "pass_through_waypoints": _pass_through(built.legs),
                "max_arrival_error_s": round(built.max_arrival_error_s, 4),
                "max_deviation_m": round(built.max_deviation_m, 4),
                # Where NAV_LAND touches down, in show metres: the ground crew's pick-up spot.
                "landing_spot_m": [round(v, 3) for v in built.landing_spot_m],
                "arrivals": list(built.arrival_table),
                "_legs": built.legs,
            }
        )
    return entries


def missions_section(
    show: Show,
    trajectory: ShowTrajectory,
    drones: list[dict[str, Any]],
    tolerance_m: float,
    start: StartPlan,
) -> dict[str, Any]:
    """The report.json section {"missions": {...}} over the drones' entries (without their
    "_legs")."""
    has_takeoff = any(s.kind == "takeoff" for s in trajectory.segments)
    has_descent = any(s.kind == "descent" for s in trajectory.segments)
    settings = vehicle_settings(show, tolerance_m)
    notes = []
    if not has_takeoff:
        notes.append(
            "the show has no takeoff: each mission climbs vertically above its home "
            f"(NAV_TAKEOFF, {start.climb_s:.1f} s) and flies straight to its first formation "
            f"point, every drone arriving there {start.lead_s:.1f} s after the mission starts "
            "(show time 0); both are checked with the missions"
        )
    if not has_descent:
        notes.append(
            "the show has no landing: each mission lands in place, vertically below its last "
            f"formation point at {settings.land_speed_mps:g} m/s (NAV_LAND, LAND_SPEED); "
            "those descents are checked with the missions"
        )
    notes.append(
        "NAV_LAND has latitude and longitude 0, ArduPilot's 'land here': each drone descends "
        f"below its last waypoint, held {LAND_HOLD_S:g} s above its landing_spot_m (QGroundControl "
        "draws that item at 0, 0; PX4 does not take these missions)"
    )
    notes.append(
        "arrival times are predicted for ArduCopter with OUT/ardupilot.parm set; "
        "ArduCopter reports a waypoint reached when its hold is over (reached_s)"
    )
    notes.append(
        "the model plans every leg from rest to rest, as ArduCopter does, so a leg too short "
        "to reach its set speed (chains of pass_through_waypoints) is predicted as late as "
        "ArduCopter flies it: max_arrival_error_s is what AUTO will do, not a model error; "
        "measured on ArduCopter 4.7 SITL (bench/sitl_arrivals.py), waypoints completed within "
        "-0.30...+0.47 s of reached_s and touchdowns came -0.16...+0.43 s from it; "
        "`showc fly` streams the verified plan instead"
    )
    return {
        "missions": {
            "tolerance_m": tolerance_m,
            "frame": "MAV_FRAME_GLOBAL_RELATIVE_ALT",
            "arrival_model": (
                "ArduCopter S-curve legs, each planned from rest to rest: speed along each leg "
                "from DO_CHANGE_SPEED (a leg after a pass-through waypoint at the speed before "
                "it unless it has room to change), acceleration "
                f"{settings.accel_xy_mps2:g} m/s^2 (WPNAV_ACCEL), jerk "
                f"{settings.jerk_mps3:g} m/s^3 (WPNAV_JERK), snap {settings.snap_mps4:.1f} m/s^4, "
                f"a late start after a hold, {START_LAG_VERTICAL_S:g} s straight up or down to "
                f"{START_LAG_HORIZONTAL_S:g} s level"
            ),
            "parameters": "ardupilot.parm",
            "start_s": -start.lead_s if not has_takeoff else 0.0,
            "max_arrival_error_s": max((d["max_arrival_error_s"] for d in drones), default=0.0),
            "notes": notes,
            "drones": [{k: v for k, v in d.items() if k != "_legs"} for d in drones],
        }
    }


def write_missions(
    show: Show, trajectory: ShowTrajectory, out_dir: Path, tolerance_m: float = DEFAULT_TOLERANCE_M
) -> dict[str, Any]:
    """Write drone_NNN.waypoints, .plan and .setpoints.csv into out_dir/drones and
    ardupilot.parm into out_dir, in process; return the report.json section
    {"missions": {...}} (unverified: compile checks the missions, see emit/drones.py)."""
    folder = Path(out_dir) / "drones"
    folder.mkdir(parents=True, exist_ok=True)
    settings = vehicle_settings(show, tolerance_m)
    start = start_plan(show, trajectory, settings)
    (Path(out_dir) / "ardupilot.parm").write_text(parm_text(settings, show.name), encoding="utf-8")
    margins = separation_margins(show, trajectory)
    drones = []
    for first in range(0, trajectory.n_drones, MISSIONS_PER_BATCH):
        stop = first + MISSIONS_PER_BATCH
        part = fleet_part(trajectory, first, stop)
        drones += write_drone_missions(
            show, part, first, folder, tolerance_m, start, margins[first:stop]
        )
    return missions_section(show, trajectory, drones, tolerance_m, start)
