"""The compiled show as every edge reads it: a frozen, typed view of OUT/ (show.json,
report.json, drones/drone_NNN.csv). `emit/` writes the folder; `mavlink/`, `mcaplog/` and
`commands/` read it through `read_compiled` and never touch its dictionaries.

Frames and units: the show frame is metres, right-handed, z up, its +x axis at compass bearing
`heading_deg`; times are seconds from show start.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import orjson

from showc.errors import OutputError, ShowcError
from showc.names import drone_name
from showc.show.model import CylinderZone, Fence, fence_from_vertices
from showc.show.schema import Limits, VehicleModel
from showc.trajectory import Segment, ShowTrajectory
from showc.vehicle import VehicleParams

SCHEMA_VERSION = 1
CSV_HEADER = "t,x,y,z,vx,vy,vz,ax,ay,az,r,g,b"


class Origin(NamedTuple):
    """The show frame's geodetic origin (a tuple, as `showc.geo` takes it)."""

    latitude_deg: float
    longitude_deg: float
    altitude_amsl_m: float


@dataclass(frozen=True)
class SeparationFigure:
    """The verified minimum separation and where it happens."""

    distance_m: float  # inf with fewer than two drones
    drones: tuple[str, ...]  # the two drone names, empty with fewer than two drones
    t_s: float | None


@dataclass(frozen=True)
class VerificationSummary:
    """The verifier's headline figures from report.json."""

    passed: bool
    min_separation: SeparationFigure
    min_obstacle_clearance_m: float | None  # None without no-fly zones
    min_fence_clearance_m: float | None  # None without a geofence
    max_speed_xy_mps: float | None
    max_accel_mps2: float | None
    terminal_error_max_m: float | None
    violation_count: int
    # Every figure of report.json's verification (these and the rest), each as compact JSON
    # text: what a log's 'verification' metadata record holds.
    figures_json: dict[str, str]


@dataclass(frozen=True)
class IterationFigures:
    """One SCP iteration of a transition (iteration 0: the initial guess); None where
    report.json gives no figure for it."""

    iteration: int
    cost: float | None
    objective: float | None
    trust_radius_m: float | None
    solve_s: float | None
    build_s: float | None
    ip_iterations: float | None
    status: str | None


@dataclass(frozen=True)
class TransitionFigures:
    """report.json's planner statistics of one transition, per SCP iteration."""

    number: int  # its place in report.json's transitions
    source: str | None  # formation names ("from", "to"); None when the report lacks them
    target: str | None
    iterations: int  # SCP iterations (rows may add iteration 0, the initial guess)
    rows: tuple[IterationFigures, ...]


@dataclass(frozen=True)
class DroneMissionSummary:
    """report.json's entry of one drone's mission."""

    drone: str
    items: int
    waypoints: int
    max_arrival_error_s: float
    max_deviation_m: float
    landing_spot_m: tuple[float, float]  # show frame, where NAV_LAND touches down


@dataclass(frozen=True)
class MissionsCheck:
    """report.json's check of what the missions fly in AUTO (their leg model, takeoff to
    touchdown): separation, no-fly zones and fence. Zone and fence failures stop a compile;
    a separation failure is reported here and warned of."""

    passed: bool
    min_separation: SeparationFigure
    violation_count: int


@dataclass(frozen=True)
class ShowHeader:
    """show.json's header, checked (each field's type, shape and range): where the show is
    and where each drone starts. What a log's reader needs without the trajectories."""

    homes_m: np.ndarray  # (n, 3) show frame; one row per drone
    origin: Origin
    heading_deg: float  # compass bearing of the show frame's +x axis
    duration_s: float | None  # planned duration, when show.json gives it
    name: str

    @property
    def n_drones(self) -> int:
        return int(self.homes_m.shape[0])


@dataclass(frozen=True)
class CompiledShow:
    """A compiled show read back from its folder (no planner needed)."""

    folder: Path
    name: str
    origin: Origin
    heading_deg: float  # compass bearing of the show frame's +x axis
    start_time: str | None  # ISO 8601, when the script gives one
    homes_m: np.ndarray  # (n, 3) show frame
    limits: Limits
    vehicle: VehicleParams  # the multicopter model for closed-loop simulation
    safety_distance_m: float  # centre to centre
    zones: tuple[CylinderZone, ...]
    fence: Fence | None
    duration_s: float
    trajectory: ShowTrajectory
    verification: VerificationSummary
    missions: tuple[DroneMissionSummary, ...]  # empty when the folder has no missions
    missions_check: MissionsCheck | None  # None when the folder has no checked missions
    show_json_text: str  # show.json as written, for attaching to logs
    report_json_text: str  # report.json as written
    formation_slots_m: dict[str, np.ndarray]  # (m, 3) per formation name
    transitions: tuple[TransitionFigures, ...]  # the planner's statistics from report.json

    @property
    def n_drones(self) -> int:
        return int(self.homes_m.shape[0])

    def drone_names(self) -> list[str]:
        return [drone_name(i) for i in range(self.n_drones)]

    @property
    def landing_spots_m(self) -> np.ndarray:
        """(n, 2) where each drone's mission lands (its home when the folder has no missions)."""
        if not self.missions:
            return self.homes_m[:, :2].copy()
        return np.array([m.landing_spot_m for m in self.missions], dtype=float)


def shown(value: Any) -> str:
    """A value for a message, cut short: a hostile file may hold anything."""
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def finite_number(value: Any, what: str, error: type[ShowcError] = OutputError) -> float:
    """A JSON number as a finite float; else `error` naming `what`."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise error(f"{what} is {shown(value)}, not a number")
    try:
        number = float(value)
    except OverflowError:
        number = math.inf
    if not math.isfinite(number):
        raise error(f"{what} is {shown(value)}, not a finite number")
    return number


def show_header(
    meta: dict[str, Any], where: str, error: type[ShowcError] = OutputError
) -> ShowHeader:
    """The header of a show.json document (from a folder, or recorded in a log), checked;
    a problem is `error` naming `where` and the field."""
    try:
        drones, homes_m, origin = meta["drones"], meta["homes_m"], meta["origin"]
        heading, name = meta["heading_deg"], meta["name"]
    except KeyError as exc:
        raise error(f"{where} lacks {exc}") from None
    if isinstance(drones, bool) or not isinstance(drones, int) or drones < 1:
        raise error(f"{where}: drones is {shown(drones)}, not a positive whole number")
    try:
        homes = np.asarray(homes_m, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise error(f"{where}: homes_m is not a list of [x, y, z] points") from None
    if homes.shape != (drones, 3):
        raise error(
            f"{where}: homes_m has shape {homes.shape}, expected ({drones}, 3) for {drones} drones"
        )
    if not np.isfinite(homes).all():
        raise error(f"{where}: homes_m holds a value that is not finite")
    if not isinstance(origin, dict):
        raise error(f"{where}: origin is {shown(origin)}, not an object")
    try:
        latitude, longitude, altitude = (
            finite_number(origin[key], f"{where}: origin.{key}", error)
            for key in ("latitude_deg", "longitude_deg", "altitude_amsl_m")
        )
    except KeyError as exc:
        raise error(f"{where}: origin lacks {exc}") from None
    if not (-90.0 <= latitude <= 90.0 and -180.0 <= longitude <= 180.0):
        raise error(f"{where}: origin ({latitude}, {longitude}) is not a latitude and longitude")
    duration = meta.get("duration_s")
    return ShowHeader(
        homes_m=homes,
        origin=Origin(latitude, longitude, altitude),
        heading_deg=finite_number(heading, f"{where}: heading_deg", error),
        duration_s=None
        if duration is None
        else finite_number(duration, f"{where}: duration_s", error),
        name=str(name),
    )


def _float_or_none(value: Any) -> float | None:
    return None if value is None else float(value)


def _zone(data: dict[str, Any]) -> CylinderZone:
    low, high = data.get("z_min_m"), data.get("z_max_m")
    return CylinderZone(
        name=str(data["name"]),
        center_xy_m=np.asarray(data["center_m"], dtype=float).reshape(2),
        radius_m=float(data["radius_m"]),
        z_min_m=-math.inf if low is None else float(low),
        z_max_m=math.inf if high is None else float(high),
    )


def _fence(data: dict[str, Any] | None) -> Fence | None:
    if data is None:
        return None
    ceiling = data.get("ceiling_m")
    return fence_from_vertices(
        np.asarray(data["polygon_m"], dtype=float).reshape(-1, 2),
        math.inf if ceiling is None else float(ceiling),
    )


def _verification(data: dict[str, Any]) -> VerificationSummary:
    at = data.get("min_separation_at") or {}
    distance = data.get("min_separation_m")
    return VerificationSummary(
        passed=bool(data["passed"]),
        min_separation=SeparationFigure(
            math.inf if distance is None else float(distance),
            tuple(str(d) for d in at.get("drones", [])),
            _float_or_none(at.get("t_s")),
        ),
        min_obstacle_clearance_m=_float_or_none(data.get("min_obstacle_clearance_m")),
        min_fence_clearance_m=_float_or_none(data.get("min_fence_clearance_m")),
        max_speed_xy_mps=_float_or_none(data.get("max_speed_xy_mps")),
        max_accel_mps2=_float_or_none(data.get("max_accel_mps2")),
        terminal_error_max_m=_float_or_none(data.get("terminal_error_max_m")),
        violation_count=int(data.get("violation_count", 0)),
        figures_json={
            str(key): orjson.dumps(value, option=orjson.OPT_SERIALIZE_NUMPY).decode()
            for key, value in data.items()
        },
    )


# Per-iteration figures of a transition in report.json, and the IterationFigures field of each.
_ITERATION_FIGURES = {
    "cost": "cost",
    "objective": "objective",
    "trust_radius_m": "trust_radius_m",
    "solve_s": "solve_s",
    "build_s": "build_s",
    "ip_iterations": "ip_iterations",
    "solver_status": "status",
}


def _transition(number: int, data: dict[str, Any]) -> TransitionFigures:
    """One row per SCP iteration; row 0 is the initial guess when a figure has one more entry.

    The report may be partial: a list shorter than the iterations leaves the rest None, a
    scalar (e.g. one solver_status for the whole transition) applies to every iteration.
    """
    counted = data.get("scp_iterations")
    lists = {
        key: list(v) for key in _ITERATION_FIGURES if isinstance(v := data.get(key), list | tuple)
    }
    if isinstance(counted, int) and not isinstance(counted, bool):
        iterations = counted
    else:
        iterations = max((len(v) for v in lists.values()), default=0)
    with_guess = any(len(v) == iterations + 1 for v in lists.values())
    rows = []
    for j in range(0 if with_guess else 1, iterations + 1):
        row: dict[str, Any] = {}
        for key, name in _ITERATION_FIGURES.items():
            value = data.get(key)
            if key in lists:
                index = j if len(lists[key]) == iterations + 1 else j - 1
                value = lists[key][index] if 0 <= index < len(lists[key]) else None
            elif j == 0:
                value = None  # a scalar describes the iterations, not the initial guess
            row[name] = (
                None if value is None else (str(value) if name == "status" else float(value))
            )
        rows.append(IterationFigures(iteration=j, **row))
    source, target = data.get("from"), data.get("to")
    return TransitionFigures(
        number,
        None if source is None else str(source),
        None if target is None else str(target),
        iterations,
        tuple(rows),
    )


def _transitions(data: Any) -> tuple[TransitionFigures, ...]:
    """report.json's transitions (entries that are not objects are skipped, keeping numbers)."""
    return tuple(
        _transition(number, t) for number, t in enumerate(data or []) if isinstance(t, dict)
    )


def _missions(data: dict[str, Any] | None) -> tuple[DroneMissionSummary, ...]:
    if not data:
        return ()
    return tuple(
        DroneMissionSummary(
            drone=str(d["drone"]),
            items=int(d["items"]),
            waypoints=int(d["waypoints"]),
            max_arrival_error_s=float(d["max_arrival_error_s"]),
            max_deviation_m=float(d["max_deviation_m"]),
            landing_spot_m=(float(d["landing_spot_m"][0]), float(d["landing_spot_m"][1])),
        )
        for d in data["drones"]
    )


def _missions_check(data: dict[str, Any] | None) -> MissionsCheck | None:
    check = (data or {}).get("verification")
    if not check:
        return None
    at = check.get("min_separation_at") or {}
    distance = _float_or_none(check.get("min_separation_m"))
    return MissionsCheck(
        passed=bool(check["passed"]),
        min_separation=SeparationFigure(
            math.inf if distance is None else distance,
            tuple(str(d) for d in at.get("drones") or ()),
            _float_or_none(at.get("t_s")),
        ),
        violation_count=int(check.get("violation_count", 0)),
    )


def _read_json(path: Path, folder: Path) -> tuple[str, dict[str, Any]]:
    try:
        text = path.read_text(encoding="utf-8")
        data = json.loads(text)
    except FileNotFoundError as exc:
        raise OutputError(
            f"{exc.filename}: not found; is {folder} a folder written by 'showc compile'?"
        ) from exc
    except (OSError, ValueError) as exc:
        raise OutputError(f"{path}: cannot read the compiled show: {exc}") from exc
    if not isinstance(data, dict):
        raise OutputError(f"{path}: expected a JSON object")
    version = data.get("schema_version")
    if version != SCHEMA_VERSION:
        newer = isinstance(version, int) and version > SCHEMA_VERSION
        raise OutputError(
            f"{path}: schema_version {version!r} is not {SCHEMA_VERSION}"
            + (
                " (written by a newer showc: upgrade showc)"
                if newer
                else " (written by an older showc: compile the show again)"
            )
        )
    return text, data


def _trajectory(folder: Path, n: int, segments: tuple[Segment, ...]) -> ShowTrajectory:
    tables = []
    for i in range(n):
        path = folder / "drones" / f"{drone_name(i)}.csv"
        try:
            table = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
        except (OSError, ValueError) as exc:
            raise OutputError(f"{path}: cannot read trajectory: {exc}") from exc
        if table.shape[1] != 13:
            raise OutputError(f"{path}: expected 13 columns ({CSV_HEADER}), found {table.shape[1]}")
        if not np.all(np.isfinite(table)):
            raise OutputError(f"{path}: every value must be finite")
        tables.append(table)
    if len({t.shape for t in tables}) != 1:
        raise OutputError(f"{folder}/drones: trajectory files have different lengths")
    stack = np.stack(tables)
    return ShowTrajectory(
        times_s=stack[0, :, 0],
        positions_m=stack[:, :, 1:4],
        velocities_mps=stack[:, :, 4:7],
        accelerations_mps2=stack[:, :-1, 7:10],
        colors_rgb=stack[:, :, 10:13],
        segments=segments,
    )


def read_compiled(folder: Path | str) -> CompiledShow:
    """Read a compiled-show folder; every problem is an OutputError naming the file."""
    folder = Path(folder)
    meta_text, meta = _read_json(folder / "show.json", folder)
    report_text, report = _read_json(folder / "report.json", folder)
    n = show_header(meta, f"{folder / 'show.json'}").n_drones
    try:
        segments = _segments(meta)
    except (KeyError, TypeError, ValueError) as exc:
        raise OutputError(f"{folder / 'show.json'}: malformed: {exc!r}") from exc
    trajectory = _trajectory(folder, n, segments)
    return compiled_from_documents(folder, meta, report, trajectory, meta_text, report_text)


def _segments(meta: dict[str, Any]) -> tuple[Segment, ...]:
    return tuple(
        Segment(s["kind"], int(s["start"]), int(s["stop"]), s["source"], s["target"])
        for s in meta["segments"]
    )


def compiled_from_documents(
    folder: Path,
    meta: dict[str, Any],
    report: dict[str, Any],
    trajectory: ShowTrajectory,
    meta_text: str | None = None,
    report_text: str | None = None,
) -> CompiledShow:
    """A CompiledShow from show.json and report.json documents (read from a folder, or from a
    log's attachments) and the trajectory; an OutputError names what is malformed."""
    header = show_header(meta, f"{folder / 'show.json'}")
    try:
        return CompiledShow(
            folder=folder,
            name=header.name,
            origin=header.origin,
            heading_deg=header.heading_deg,
            start_time=meta.get("start_time"),
            homes_m=header.homes_m,
            limits=Limits.model_validate(meta["limits"]),
            vehicle=VehicleParams(
                **VehicleModel.model_validate(meta.get("vehicle", {})).model_dump()
            ),
            safety_distance_m=float(meta["safety_distance_m"]),
            zones=tuple(_zone(z) for z in meta.get("no_fly_zones") or []),
            fence=_fence(meta.get("geofence")),
            duration_s=trajectory.duration_s if header.duration_s is None else header.duration_s,
            trajectory=trajectory,
            verification=_verification(report["verification"]),
            missions=_missions(report.get("missions")),
            missions_check=_missions_check(report.get("missions")),
            show_json_text=json.dumps(meta) if meta_text is None else meta_text,
            report_json_text=json.dumps(report) if report_text is None else report_text,
            formation_slots_m={
                str(name): np.asarray(f["slots_m"], dtype=float).reshape(-1, 3)
                for name, f in (meta.get("formations") or {}).items()
            },
            transitions=_transitions(report.get("transitions")),
        )
    except (KeyError, TypeError, ValueError, IndexError, AttributeError) as exc:
        raise OutputError(f"{folder}: show.json or report.json is malformed: {exc!r}") from exc
