"""Reading and writing `.skyc` archives (Skybrush compiled shows, format version 1).

The archive holds `show.json`: `version` (1), `meta.title`, optionally
`environment.location` (`origin` [latitude, longitude, altitude?], `orientation`: bearing of
+x in degrees) and `settings.validation` (`minDistance`, `maxVelocityXY`, `maxVelocityZ`,
`maxVelocityZUp`, `maxAltitude`), and `swarm.drones[]`, each with `settings.home` [x, y, z],
`settings.trajectory` (`version` 1, `points`: [t, [x, y, z], [control points]] where each point
ends a Bézier segment that starts at the previous one, times relative to `takeoffTime`) and
`settings.lights` (`version` 1, `data`: the light program's bytecode in base64). A field may
instead be a JSON reference `{"$ref": "./path/in/archive.json#"}` to another member. Frame:
the show's NWU frame (x north, y west, z up when the orientation is 0), metres, seconds.

Every problem is a SkycError naming the file, the drone and the field (exit 2).
"""

from __future__ import annotations

import base64
import binascii
import io
import json
import math
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from showc.errors import Problem, SkycError
from showc.skyc.bezier import BezierTrajectory, elevate
from showc.skyc.lights import BytecodeError, ColourTrack, encode_track, execute

FORMAT_VERSION = 1
MAX_MEMBER_BYTES = 256 * 1024 * 1024  # one member of the archive, uncompressed
MAX_TOTAL_BYTES = 1024 * 1024 * 1024  # the whole archive, uncompressed
POSITION_DECIMALS = 9  # control points written to the nanometre (speeds then within 1e-7 m/s)
TIME_DECIMALS = 6


@dataclass(frozen=True)
class SkycDrone:
    name: str
    home_m: np.ndarray  # (3,) show frame
    trajectory: BezierTrajectory  # absolute show times (takeoffTime applied)
    lights: ColourTrack
    takeoff_s: float = 0.0
    landing_s: float | None = None


@dataclass(frozen=True)
class SkycShow:
    title: str
    drones: list[SkycDrone]
    origin: tuple[float, float, float | None] | None = None  # latitude, longitude deg, altitude m
    orientation_deg: float | None = None  # bearing of +x, degrees clockwise from north
    validation: dict[str, float] = field(default_factory=dict)  # settings.validation, as given


class _Reader:
    def __init__(self, path: Path, archive: zipfile.ZipFile) -> None:
        self.path = path
        self.archive = archive
        self.names = set(archive.namelist())

    def fail(self, where: str, message: str) -> SkycError:
        return SkycError(self.path, [Problem(where, message)])

    def member_json(self, name: str, where: str) -> Any:
        if name not in self.names:
            raise self.fail(where, f"the archive has no member '{name}'")
        info = self.archive.getinfo(name)
        if info.file_size > MAX_MEMBER_BYTES:
            raise self.fail(
                where, f"'{name}' is {info.file_size} bytes, more than {MAX_MEMBER_BYTES}"
            )
        try:
            data = self.archive.read(name)
        except (zipfile.BadZipFile, OSError, EOFError, ValueError) as exc:
            raise self.fail(where, f"'{name}' cannot be read from the archive: {exc}") from None
        try:
            return json.loads(data.decode("utf-8"))
        except UnicodeDecodeError:
            raise self.fail(where, f"'{name}' is not UTF-8 text") from None
        except json.JSONDecodeError as exc:
            raise self.fail(where, f"'{name}' line {exc.lineno}: not JSON: {exc.msg}") from None

    def deref(self, value: Any, where: str) -> Any:
        if isinstance(value, dict) and "$ref" in value:
            ref = value["$ref"]
            if not isinstance(ref, str):
                raise self.fail(where, "$ref must be a string")
            name = ref.split("#", 1)[0]
            name = name[2:] if name.startswith("./") else name
            if name.startswith("/") or ".." in name.split("/"):
                raise self.fail(where, f"$ref '{ref}' points outside the archive")
            return self.member_json(name, where)
        return value


def _number(value: Any, where: str, reader: _Reader) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise reader.fail(where, f"expected a finite number, got {json.dumps(value)[:40]}")
    return float(value)


def _vector(value: Any, where: str, reader: _Reader) -> np.ndarray:
    if not isinstance(value, list) or len(value) != 3:
        raise reader.fail(where, f"expected [x, y, z], got {json.dumps(value)[:60]}")
    return np.array([_number(c, f"{where}[{i}]", reader) for i, c in enumerate(value)])


def _dict(value: Any, where: str, reader: _Reader) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise reader.fail(where, f"expected an object, got {type(value).__name__}")
    return value


def _version(doc: dict[str, Any], where: str, reader: _Reader) -> None:
    version = doc.get("version")
    if version != FORMAT_VERSION:
        raise reader.fail(
            f"{where}.version" if where else "version",
            f"unknown format version {json.dumps(version)} (showc reads version {FORMAT_VERSION})",
        )


def _trajectory(
    doc: Any, where: str, reader: _Reader
) -> tuple[BezierTrajectory, float, float | None]:
    doc = _dict(doc, where, reader)
    _version(doc, where, reader)
    takeoff = _number(doc.get("takeoffTime", 0.0), f"{where}.takeoffTime", reader)
    landing = doc.get("landingTime")
    landing_s = None if landing is None else _number(landing, f"{where}.landingTime", reader)
    points = doc.get("points")
    if not isinstance(points, list) or not points:
        raise reader.fail(
            f"{where}.points", "expected a non-empty list of [t, [x, y, z], [controls]]"
        )
    times: list[float] = []
    controls: list[np.ndarray] = []
    previous: np.ndarray | None = None
    for k, point in enumerate(points):
        at = f"{where}.points[{k}]"
        if not isinstance(point, list) or len(point) not in (2, 3):
            raise reader.fail(at, "expected [t, [x, y, z], [control points]]")
        t = _number(point[0], f"{at}[0]", reader) + takeoff
        if times and t < times[-1]:
            raise reader.fail(
                f"{at}[0]", f"time {t - takeoff:g} s goes back before {times[-1] - takeoff:g} s"
            )
        end = _vector(point[1], f"{at}[1]", reader)
        via = point[2] if len(point) == 3 else []
        if not isinstance(via, list) or len(via) > 2:
            raise reader.fail(
                f"{at}[2]", "expected at most 2 control points (quadratic or cubic segments)"
            )
        via_m = [_vector(c, f"{at}[2][{j}]", reader) for j, c in enumerate(via)]
        if previous is not None:
            controls.append(elevate([previous, *via_m, end]))
        elif via_m:
            raise reader.fail(
                f"{at}[2]", "the first point starts the path: it cannot have control points"
            )
        times.append(t)
        previous = end
    if len(times) == 1:
        assert previous is not None
        times.append(times[0])
        controls.append(elevate([previous, previous]))
    return BezierTrajectory(np.array(times), np.stack(controls)), takeoff, landing_s


def _lights(doc: Any, where: str, reader: _Reader) -> ColourTrack:
    if doc is None:
        return execute(b"")
    doc = _dict(doc, where, reader)
    _version(doc, where, reader)
    data = doc.get("data")
    if not isinstance(data, str):
        raise reader.fail(f"{where}.data", "expected the program's bytecode as a base64 string")
    try:
        code = base64.b64decode(data, validate=True)
    except (binascii.Error, ValueError):
        raise reader.fail(f"{where}.data", "not valid base64") from None
    try:
        return execute(code)
    except BytecodeError as exc:
        raise reader.fail(f"{where}.data", f"light program {exc}") from None


def read_skyc(path: Path | str) -> SkycShow:
    """Read and check a `.skyc` file; raises SkycError (exit 2) naming what is wrong."""
    file = Path(path)
    try:
        archive = zipfile.ZipFile(file)
    except FileNotFoundError:
        raise SkycError(file, [Problem("", "no such file")]) from None
    except (zipfile.BadZipFile, OSError) as exc:
        raise SkycError(file, [Problem("", f"not a ZIP archive (a .skyc is one): {exc}")]) from None
    with archive:
        reader = _Reader(file, archive)
        total = sum(info.file_size for info in archive.infolist())
        if total > MAX_TOTAL_BYTES:
            raise reader.fail(
                "", f"the archive expands to {total} bytes, more than {MAX_TOTAL_BYTES}"
            )
        doc = _dict(reader.member_json("show.json", "show.json"), "show.json", reader)
        _version(doc, "", reader)
        meta = doc.get("meta") or {}
        title = str(meta.get("title") or file.stem) if isinstance(meta, dict) else file.stem
        swarm = _dict(doc.get("swarm"), "swarm", reader)
        specs = swarm.get("drones")
        if not isinstance(specs, list) or not specs:
            raise reader.fail("swarm.drones", "expected a non-empty list of drones")
        drones: list[SkycDrone] = []
        for i, spec in enumerate(specs):
            where = f"swarm.drones[{i}]"
            settings = _dict(
                _dict(spec, where, reader).get("settings"), f"{where}.settings", reader
            )
            name = str(settings.get("name") or f"drone {i + 1}")
            label = f"{where} ({name})"
            if "home" not in settings:
                raise reader.fail(f"{label}.settings.home", "missing")
            home = _vector(settings["home"], f"{label}.settings.home", reader)
            if "trajectory" not in settings:
                raise reader.fail(f"{label}.settings.trajectory", "missing")
            trajectory, takeoff, landing = _trajectory(
                reader.deref(settings["trajectory"], f"{label}.settings.trajectory"),
                f"{label}.settings.trajectory",
                reader,
            )
            lights = _lights(
                reader.deref(settings.get("lights"), f"{label}.settings.lights"),
                f"{label}.settings.lights",
                reader,
            )
            drones.append(SkycDrone(name, home, trajectory, lights, takeoff, landing))
        origin, orientation = _location(doc, reader)
        validation = _validation(doc, reader)
    return SkycShow(title, drones, origin, orientation, validation)


def _location(doc: dict[str, Any], reader: _Reader) -> tuple[Any, float | None]:
    environment = doc.get("environment")
    if not isinstance(environment, dict) or environment.get("location") is None:
        return None, None
    location = _dict(environment["location"], "environment.location", reader)
    raw = location.get("origin")
    if not isinstance(raw, list) or len(raw) not in (2, 3):
        raise reader.fail(
            "environment.location.origin", "expected [latitude, longitude, altitude?]"
        )
    lat = _number(raw[0], "environment.location.origin[0]", reader)
    lon = _number(raw[1], "environment.location.origin[1]", reader)
    if not (-90 <= lat <= 90 and -180 <= lon <= 180):
        raise reader.fail(
            "environment.location.origin", f"({lat}, {lon}) is not a latitude, longitude"
        )
    alt = (
        None
        if len(raw) < 3 or raw[2] is None
        else _number(raw[2], "environment.location.origin[2]", reader)
    )
    orientation = _number(
        location.get("orientation", 0.0), "environment.location.orientation", reader
    )
    return (lat, lon, alt), orientation


_VALIDATION_KEYS = ("minDistance", "maxVelocityXY", "maxVelocityZ", "maxVelocityZUp", "maxAltitude")


def _validation(doc: dict[str, Any], reader: _Reader) -> dict[str, float]:
    settings = doc.get("settings")
    if not isinstance(settings, dict) or not isinstance(settings.get("validation"), dict):
        return {}
    given = settings["validation"]
    out: dict[str, float] = {}
    for key in _VALIDATION_KEYS:
        if given.get(key) is not None:
            value = _number(given[key], f"settings.validation.{key}", reader)
            if value <= 0:
                raise reader.fail(f"settings.validation.{key}", f"must be positive, got {value:g}")
            out[key] = value
    return out


# ---------------------------------------------------------------------------------------------
# Writing


def _round(values: np.ndarray) -> list[float]:
    return [round(float(v), POSITION_DECIMALS) + 0.0 for v in values]


def _points(trajectory: BezierTrajectory, takeoff_s: float) -> list[list[Any]]:
    """`points` of a trajectory: linear segments without control points, others cubic."""
    c = trajectory.controls_m
    ends = c[:, 3] - c[:, 0]
    linear = np.stack([c[:, 0], c[:, 0] + ends / 3.0, c[:, 0] + 2.0 * ends / 3.0, c[:, 3]], axis=1)
    is_linear = np.abs(c - linear).max(axis=(1, 2)) <= 1e-9
    rounded = (np.round(c, POSITION_DECIMALS) + 0.0).tolist()
    times = (np.round(trajectory.times_s - takeoff_s, TIME_DECIMALS) + 0.0).tolist()
    out: list[list[Any]] = [[times[0], rounded[0][0] if rounded else [], []]]
    for k, (points, straight) in enumerate(zip(rounded, is_linear.tolist(), strict=True)):
        out.append([times[k + 1], points[3], [] if straight else [points[1], points[2]]])
    return out


def skyc_document(show: SkycShow) -> dict[str, Any]:
    """`show.json` of a show, every drone's trajectory and lights inline."""
    drones = []
    for drone in show.drones:
        trajectory: dict[str, Any] = {
            "version": FORMAT_VERSION,
            "points": _points(drone.trajectory, drone.takeoff_s),
            "takeoffTime": round(drone.takeoff_s, TIME_DECIMALS),
        }
        if drone.landing_s is not None:
            trajectory["landingTime"] = round(drone.landing_s, TIME_DECIMALS)
        drones.append(
            {
                "type": "generic",
                "settings": {
                    "home": _round(drone.home_m),
                    "trajectory": trajectory,
                    "lights": {
                        "version": FORMAT_VERSION,
                        "data": base64.b64encode(encode_track(drone.lights)).decode("ascii"),
                    },
                },
            }
        )
    doc: dict[str, Any] = {"version": FORMAT_VERSION, "meta": {"title": show.title}}
    environment: dict[str, Any] = {"type": "outdoor"}
    if show.origin is not None:
        lat, lon, alt = show.origin
        environment["location"] = {
            "origin": [lat, lon] + ([alt] if alt is not None else []),
            "orientation": show.orientation_deg or 0.0,
        }
    doc["environment"] = environment
    if show.validation:
        doc["settings"] = {"validation": dict(show.validation)}
    doc["swarm"] = {"drones": drones}
    return doc


def skyc_bytes(show: SkycShow) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        text = json.dumps(skyc_document(show), separators=(",", ":"))
        info = zipfile.ZipInfo("show.json", date_time=(2020, 1, 1, 0, 0, 0))
        info.compress_type = zipfile.ZIP_DEFLATED
        archive.writestr(info, text)
    return buffer.getvalue()


def write_skyc(path: Path, show: SkycShow) -> None:
    path.write_bytes(skyc_bytes(show))
