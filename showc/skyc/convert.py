"""showc plans to `.skyc` shows and back.

Frames: a `.skyc` show frame is NWU (x north, y west, z up) turned by
`environment.location.orientation`, the bearing of its +x axis clockwise from north. showc's
show frame is right-handed with z up and +x at bearing `heading_deg` (y 90° to its left), so
the two are the same frame when heading_deg = orientation: coordinates carry over unchanged,
exactly (`heading_of`). A `.skyc` without a location is plain NWU: heading 0.

Export (`skyc_from_plan`) is exact: each run of one acceleration of the ZOH plan is one
quadratic Bézier, written degree-elevated to cubic and rounded to the nanometre (at most
0.87 nm off, the control points' rounding); lights are the per-sample colours, linear between
samples, as SET_COLOR / FADE_TO_COLOR / SLEEP bytecode on the 20 ms tick.

Import (`plan_from_skyc`) samples each Bézier path on the show's step as the ZOH double
integrator showc verifies (`showc.skyc.bezier.fit_zoh`) and bounds, per drone, how far that
sampled path strays from the Bézier path at any instant: the verified separation minus twice
the largest bound is a proven lower bound on the separation of the `.skyc` paths themselves.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import yaml

from showc.names import drone_name
from showc.show.model import Show
from showc.show.schema import ShowScript
from showc.skyc.bezier import BezierTrajectory, fit_zoh, from_zoh
from showc.skyc.file import SkycDrone, SkycShow
from showc.skyc.lights import ColourTrack, track_from_samples
from showc.trajectory import Segment, ShowTrajectory

# Fleet limits when neither the .skyc nor the command line gives them: Skybrush's own
# validation defaults for outdoor shows (3 m apart, 8 m/s horizontally, 3 m/s up and down,
# 150 m ceiling) and showc's acceleration, floor and step.
DEFAULT_SAFETY_DISTANCE_M = 3.0
DEFAULT_MAX_SPEED_XY_MPS = 8.0
DEFAULT_MAX_SPEED_Z_MPS = 3.0
DEFAULT_MAX_ALTITUDE_M = 150.0
DEFAULT_MAX_ACCEL_MPS2 = 6.0
DEFAULT_MIN_ALTITUDE_M = 2.0
DEFAULT_STEP_S = 0.1
HOME_TOLERANCE_M = 0.05  # a path that ends this close to its home has landed there


def heading_of(skyc: SkycShow) -> float:
    """showc's heading_deg for a `.skyc` frame: its orientation (0 for plain NWU)."""
    return float(skyc.orientation_deg or 0.0) % 360.0


def skyc_from_plan(show: Show, trajectory: ShowTrajectory) -> SkycShow:
    """A verified showc plan as a `.skyc` show (frame: heading_deg becomes the orientation)."""
    drones: list[SkycDrone] = []
    times = trajectory.times_s
    for i in range(show.n_drones):
        curve, _ = from_zoh(trajectory, i)
        lights = track_from_samples(times, trajectory.colors_rgb[i])
        drones.append(
            SkycDrone(
                drone_name(i),
                show.homes_m[i].copy(),
                curve,
                lights,
                takeoff_s=float(times[0]),
                landing_s=float(times[-1]),
            )
        )
    origin = (show.latitude_deg, show.longitude_deg, show.altitude_amsl_m)
    return SkycShow(show.name, drones, origin, show.heading_deg % 360.0, validation_of(show))


def validation_of(show: Show) -> dict[str, float]:
    """A `.skyc`'s settings.validation for a show's safety distance and limits."""
    limits = show.limits
    return {
        "minDistance": show.safety_distance_m,
        "maxVelocityXY": limits.max_speed_xy_mps,
        "maxVelocityZ": limits.max_speed_down_mps,
        "maxVelocityZUp": limits.max_speed_up_mps,
        "maxAltitude": limits.max_altitude_m,
    }


@dataclass(frozen=True)
class ImportSettings:
    """What the import takes when the `.skyc` does not say (None: the file's value, else the
    default above)."""

    step_s: float = DEFAULT_STEP_S
    safety_distance_m: float | None = None
    max_speed_xy_mps: float | None = None
    max_speed_up_mps: float | None = None
    max_speed_down_mps: float | None = None
    max_accel_mps2: float = DEFAULT_MAX_ACCEL_MPS2
    min_altitude_m: float = DEFAULT_MIN_ALTITUDE_M
    max_altitude_m: float | None = None
    origin: tuple[float, float, float] | None = None  # used when the file has none


@dataclass(frozen=True)
class ImportedPlan:
    show: Show
    trajectory: ShowTrajectory
    deviation_bound_m: np.ndarray  # (n,) sup |sampled ZOH path - .skyc path| per drone
    sources: dict[str, str]  # where each limit came from: "file", "option" or "default"
    origin_source: str


def _pick(
    option: float | None,
    file_value: float | None,
    default: float,
    key: str,
    sources: dict[str, str],
) -> float:
    if option is not None:
        sources[key] = "option"
        return option
    if file_value is not None:
        sources[key] = "file"
        return file_value
    sources[key] = "default"
    return default


def _segments(
    z_m: np.ndarray, homes_m: np.ndarray, end_m: np.ndarray, floor_m: float
) -> tuple[Segment, ...]:
    """Takeoff until every drone is at the floor, descent after the last sample they all are
    (when every drone ends on its home), the show in between."""
    last = z_m.shape[1] - 1
    airborne = np.flatnonzero((z_m >= floor_m - 1e-9).all(axis=0))
    if not len(airborne):
        return (Segment("transition", 0, last, "skyc", "skyc"),)
    up, down = int(airborne[0]), int(airborne[-1])
    landed = bool(np.all(np.linalg.norm(end_m - homes_m, axis=1) <= HOME_TOLERANCE_M))
    out: list[Segment] = []
    if up > 0:
        out.append(Segment("takeoff", 0, up, "homes", "skyc"))
    if down < last:
        stop = down if landed else last
        if stop > up:
            out.append(Segment("transition", up, stop, "skyc", "skyc"))
        if landed:
            out.append(Segment("descent", down, last, "skyc", "homes"))
    elif down > up:
        out.append(Segment("transition", up, down, "skyc", "skyc"))
    return tuple(out) or (Segment("hold", 0, last, "skyc", "skyc"),)


def _colours(tracks: list[ColourTrack], times_s: np.ndarray) -> np.ndarray:
    return np.stack([t.colour_at(np.rint(times_s * 1000.0)) / 255.0 for t in tracks])


def import_script(
    skyc: SkycShow, settings: ImportSettings, sources: dict[str, str]
) -> tuple[dict, str]:
    """The show script (as data and as YAML) that holds an imported show's fleet, limits and
    site; its one formation is where the drones are at the end of the takeoff."""
    v = skyc.validation
    z_file = v.get("maxVelocityZ")
    limits = {
        "max_speed_xy_mps": _pick(
            settings.max_speed_xy_mps,
            v.get("maxVelocityXY"),
            DEFAULT_MAX_SPEED_XY_MPS,
            "max_speed_xy_mps",
            sources,
        ),
        "max_speed_up_mps": _pick(
            settings.max_speed_up_mps,
            v.get("maxVelocityZUp", z_file),
            DEFAULT_MAX_SPEED_Z_MPS,
            "max_speed_up_mps",
            sources,
        ),
        "max_speed_down_mps": _pick(
            settings.max_speed_down_mps,
            z_file,
            DEFAULT_MAX_SPEED_Z_MPS,
            "max_speed_down_mps",
            sources,
        ),
        "max_accel_mps2": settings.max_accel_mps2,
        "min_altitude_m": settings.min_altitude_m,
        "max_altitude_m": _pick(
            settings.max_altitude_m,
            v.get("maxAltitude"),
            DEFAULT_MAX_ALTITUDE_M,
            "max_altitude_m",
            sources,
        ),
    }
    sources.setdefault("max_accel_mps2", "option or default")
    safety = _pick(
        settings.safety_distance_m,
        v.get("minDistance"),
        DEFAULT_SAFETY_DISTANCE_M,
        "safety_distance_m",
        sources,
    )
    if skyc.origin is not None:
        lat, lon, alt = skyc.origin
        origin = {
            "latitude_deg": lat,
            "longitude_deg": lon,
            "altitude_amsl_m": alt if alt is not None else 0.0,
        }
    else:
        assert settings.origin is not None
        lat, lon, alt = settings.origin
        origin = {"latitude_deg": lat, "longitude_deg": lon, "altitude_amsl_m": alt}
    homes = [[float(d.home_m[0]), float(d.home_m[1])] for d in skyc.drones]
    start = [
        list(map(float, d.trajectory.position(np.array([d.trajectory.start_s]))[0]))
        for d in skyc.drones
    ]
    script = {
        "showc": 1,
        "show": {"name": skyc.title, "origin": origin, "heading_deg": heading_of(skyc)},
        "fleet": {
            "drones": len(skyc.drones),
            "homes": {"points_m": homes},
            "limits": limits,
            "safety_distance_m": safety,
        },
        "formations": [{"name": "skyc start", "shape": {"points_m": start}}],
        "timeline": {"step_s": settings.step_s, "keyframes": [{"formation": "skyc start"}]},
    }
    header = (
        f"# Imported from a Skybrush .skyc show ('{skyc.title}'): the fleet, limits and site the\n"
        "# imported trajectories were verified against. The paths themselves are the .skyc's\n"
        "# (show.skyc, drones/*.csv); this script does not plan them.\n"
    )
    return script, header + yaml.safe_dump(script, sort_keys=False)


def plan_from_skyc(skyc: SkycShow, settings: ImportSettings) -> ImportedPlan:
    """The `.skyc` show as a showc Show (fleet, limits, site) and its sampled ZOH trajectory."""
    sources: dict[str, str] = {}
    script_data, text = import_script(skyc, settings, sources)
    script = ShowScript.model_validate(script_data)
    step = settings.step_s
    end = max(max(d.trajectory.end_s, d.lights.end_of_program_ms / 1000.0) for d in skyc.drones)
    start = min(0.0, min(d.trajectory.start_s for d in skyc.drones))
    steps = max(math.ceil((end - start) / step - 1e-9), 1)
    times = start + np.arange(steps + 1) * step
    curves: list[BezierTrajectory] = [d.trajectory for d in skyc.drones]
    fit = fit_zoh(curves, times)
    homes = np.array([[d.home_m[0], d.home_m[1], 0.0] for d in skyc.drones])
    colours = _colours([d.lights for d in skyc.drones], times)
    segments = _segments(
        fit.positions_m[:, :, 2], homes, fit.positions_m[:, -1], settings.min_altitude_m
    )
    trajectory = ShowTrajectory(
        times, fit.positions_m, fit.velocities_mps, fit.accelerations_mps2, colours, segments
    )
    n = len(skyc.drones)
    info = script.show
    show = Show(
        name=info.name,
        latitude_deg=info.origin.latitude_deg,
        longitude_deg=info.origin.longitude_deg,
        altitude_amsl_m=info.origin.altitude_amsl_m,
        heading_deg=info.heading_deg,
        start_time=None,
        homes_m=homes,
        limits=script.fleet.limits,
        safety_distance_m=script.fleet.safety_distance_m,
        zones=(),
        fence=None,
        formations={},
        timeline=script.timeline,
        planner=script.planner,
        tracking_weight=np.full(n, script.planner.tracking_weight),
        control_weight=np.full(n, script.planner.control_weight),
        script=script,
        script_path=None,
        script_text=text,
    )
    return ImportedPlan(
        show, trajectory, fit.deviation_bound_m, sources, "file" if skyc.origin else "option"
    )
