"""The mission model every edge shares: MAVLink enums, items as MISSION_ITEM_INT carries them,
and the mission files (QGC WPL 110 `.waypoints`, QGroundControl `.plan`, `.setpoints.csv`).

`emit/` builds missions from a planned show and writes them with these formatters; `mavlink/`
uploads, reads back and flies them. Neither imports the other.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from showc.errors import InputError, Problem

# MAVLink enums used here (common.xml); kept as numbers so compiling needs no pymavlink.
MAV_FRAME_GLOBAL = 0
MAV_FRAME_MISSION = 2
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_NAV_LAND = 21
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_DO_CHANGE_SPEED = 178
SPEED_TYPE_GROUND = 1.0  # DO_CHANGE_SPEED param1
SPEED_TYPE_CLIMB = 2.0
SPEED_TYPE_DESCENT = 3.0

WPL_HEADER = "QGC WPL 110"
SETPOINTS_HEADER = (
    "t_s,north_m,east_m,down_m,vn_mps,ve_mps,vd_mps,an_mps2,ae_mps2,ad_mps2,yaw_deg,r,g,b"
)
LATLON_SCALE = 1e7  # MISSION_ITEM_INT x, y are degrees * 1e7
# ArduPilot keeps a waypoint's hold time as a uint16 of whole seconds: measured on ArduCopter
# 4.7 SITL (bench/vehicle_facts.py --sitl --missions), 65535 s is read back as sent, 65536 as 0
# and 100000 as 34464 (modulo 2^16); 2.5 s as 2.
MAX_HOLD_S = 65535


def waypoint_hold_s(planned_s: float) -> float:
    """The hold a NAV_WAYPOINT can carry: whole seconds (rounded down), at most MAX_HOLD_S."""
    return float(min(math.floor(planned_s + 1e-6), MAX_HOLD_S))


@dataclass(frozen=True)
class MissionItem:
    """One mission item as MISSION_ITEM_INT carries it (seq is its index in the mission)."""

    command: int
    frame: int
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0  # latitude, degrees * 1e7 (0 for items without a position)
    y: int = 0  # longitude, degrees * 1e7
    z: float = 0.0  # altitude, metres (relative to home, or AMSL for MAV_FRAME_GLOBAL)
    current: int = 0
    autocontinue: int = 1

    def __post_init__(self) -> None:
        # The vehicle stores params and z as float32: hold exactly those values, so a mission
        # read back from a file or a vehicle compares equal to the one written.
        for name in ("param1", "param2", "param3", "param4", "z"):
            object.__setattr__(self, name, float(np.float32(getattr(self, name))))

    @property
    def params(self) -> tuple[float, float, float, float]:
        return (self.param1, self.param2, self.param3, self.param4)

    @property
    def latitude_deg(self) -> float:
        return self.x / LATLON_SCALE

    @property
    def longitude_deg(self) -> float:
        return self.y / LATLON_SCALE


@dataclass(frozen=True)
class Mission:
    """A drone's mission, home first (seq 0)."""

    items: tuple[MissionItem, ...]

    @property
    def home(self) -> MissionItem:
        return self.items[0]


def deg_to_int(degrees: float) -> int:
    return round(degrees * LATLON_SCALE)


# --- files ---------------------------------------------------------------------------------


def _format_number(value: float) -> str:
    if math.isnan(value):
        return "nan"
    return f"{value:.9g}" if value != int(value) or abs(value) >= 1e15 else f"{int(value)}"


def format_waypoints(mission: Mission) -> str:
    """QGC WPL 110 text: tab-separated, latitude/longitude with 7 decimals (exact 1e-7 degree)."""
    lines = [WPL_HEADER]
    for seq, it in enumerate(mission.items):
        cells = [
            str(seq),
            str(it.current),
            str(it.frame),
            str(it.command),
            *(_format_number(p) for p in it.params),
            f"{it.x / LATLON_SCALE:.7f}",
            f"{it.y / LATLON_SCALE:.7f}",
            _format_number(it.z),
            str(it.autocontinue),
        ]
        lines.append("\t".join(cells))
    return "\n".join(lines) + "\n"


MAX_ITEMS = 65535  # MISSION_COUNT.count and MISSION_ITEM_INT.seq are uint16
FLOAT32_MAX = float(np.finfo(np.float32).max)


def _item_range_problem(frame: int, command: int, params: list[float], alt: float) -> str:
    """What MISSION_ITEM_INT cannot carry in these fields ("" when all fit): FRAME is a uint8,
    COMMAND a uint16, P1-P4 float32 (NaN allowed: "unset"), ALT a finite float32."""
    if not 0 <= frame <= 255:
        return f"FRAME {frame} is not a MAV_FRAME (0-255)"
    if not 0 <= command <= 65535:
        return f"COMMAND {command} is not a MAV_CMD (0-65535)"
    for k, value in enumerate(params, start=1):
        if math.isinf(value) or (math.isfinite(value) and abs(value) > FLOAT32_MAX):
            return f"P{k} {value} is not a float32 (finite, or nan for unset)"
    if math.isfinite(alt) and abs(alt) > FLOAT32_MAX:
        return f"ALT {alt} is not a float32"
    return ""


def parse_waypoints(text: str, file: Path | str) -> Mission:
    """Parse QGC WPL 110 text; every problem is an InputError naming the file and line.

    Bounded and range-checked as MISSION_ITEM_INT carries items (see _item_range_problem),
    at most MAX_ITEMS items, so that nothing read here fails later when it is packed."""
    rows = text.splitlines()
    if not rows or rows[0].strip() != WPL_HEADER:
        got = rows[0].strip()[:40] if rows else "an empty file"
        raise InputError(file, [Problem("", f"expected the header '{WPL_HEADER}', got '{got}'", 1)])
    items: list[MissionItem] = []
    for number, row in enumerate(rows[1:], start=2):
        if not row.strip():
            continue
        cells = row.strip().split("\t") if "\t" in row else row.split()
        if len(cells) != 12:
            raise InputError(
                file,
                [
                    Problem(
                        "",
                        f"expected 12 tab-separated columns (INDEX CURRENT FRAME "
                        f"COMMAND P1 P2 P3 P4 LAT LON ALT AUTOCONTINUE), got {len(cells)}",
                        number,
                    )
                ],
            )
        try:
            seq, current, frame, command = (int(c) for c in cells[:4])
            params = [float(c) for c in cells[4:8]]
            lat, lon, alt = (float(c) for c in cells[8:11])
            autocontinue = int(cells[11])
        except ValueError:
            raise InputError(
                file, [Problem("", f"not a number in '{row.strip()[:80]}'", number)]
            ) from None
        if seq != len(items):
            raise InputError(
                file, [Problem("", f"index {seq} out of order; expected {len(items)}", number)]
            )
        if len(items) >= MAX_ITEMS:
            raise InputError(
                file,
                [Problem("", f"more than {MAX_ITEMS} items (MISSION_COUNT is 16 bits)", number)],
            )
        problem = _item_range_problem(frame, command, params, alt)
        if problem:
            raise InputError(file, [Problem("", problem, number)])
        if not (-90 <= lat <= 90 and -180 <= lon <= 180) or not math.isfinite(alt):
            raise InputError(
                file,
                [Problem("", f"position ({lat}, {lon}, {alt}) is not a valid location", number)],
            )
        if current not in (0, 1) or autocontinue not in (0, 1):
            raise InputError(file, [Problem("", "CURRENT and AUTOCONTINUE must be 0 or 1", number)])
        items.append(
            MissionItem(
                command,
                frame,
                params[0],
                params[1],
                params[2],
                params[3],
                x=deg_to_int(lat),
                y=deg_to_int(lon),
                z=alt,
                current=current,
                autocontinue=autocontinue,
            )
        )
    if not items:
        raise InputError(file, [Problem("", "no mission items after the header", 1)])
    return Mission(tuple(items))


def read_input_text(file: Path, max_bytes: int | None = None) -> str:
    """A UTF-8 input file's text; an InputError names the file when it cannot be read or is
    larger than `max_bytes`."""
    if max_bytes is not None:
        try:
            size = file.stat().st_size
        except OSError:
            size = 0  # reading says why
        if size > max_bytes:
            raise InputError(file, [Problem("", f"larger than {max_bytes} bytes")])
    try:
        return file.read_text(encoding="utf-8")
    except FileNotFoundError as exc:
        raise InputError(file, [Problem("", "no such file")]) from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(file, [Problem("", f"cannot read: {exc}")]) from exc


MAX_WAYPOINTS_BYTES = 64 << 20  # 65,535 items of ~100 characters fit many times over


def read_waypoints(path: Path | str) -> Mission:
    file = Path(path)
    return parse_waypoints(read_input_text(file, MAX_WAYPOINTS_BYTES), file)


def plan_document(
    mission: Mission, cruise_speed_mps: float, hover_speed_mps: float
) -> dict[str, Any]:
    """QGroundControl plan JSON: home as plannedHomePosition, the other items as SimpleItems."""
    home = mission.home

    def param(value: float) -> float | None:
        return None if math.isnan(value) else value

    items = [
        {
            "type": "SimpleItem",
            "autoContinue": bool(it.autocontinue),
            "command": it.command,
            "doJumpId": seq,
            "frame": it.frame,
            "params": [param(p) for p in it.params]
            + [it.x / LATLON_SCALE, it.y / LATLON_SCALE, it.z],
        }
        for seq, it in enumerate(mission.items)
        if seq > 0
    ]
    return {
        "fileType": "Plan",
        "version": 1,
        "groundStation": "showc",
        "mission": {
            "version": 2,
            "firmwareType": 3,  # MAV_AUTOPILOT_ARDUPILOTMEGA
            "vehicleType": 2,  # MAV_TYPE_QUADROTOR
            "cruiseSpeed": cruise_speed_mps,
            "hoverSpeed": hover_speed_mps,
            "plannedHomePosition": [home.x / LATLON_SCALE, home.y / LATLON_SCALE, home.z],
            "items": items,
        },
        "geoFence": {"version": 2, "circles": [], "polygons": []},
        "rallyPoints": {"version": 2, "points": []},
    }


def _json_float(value: float | None) -> str:
    """A float as the json module writes it (allow_nan=False), None as null."""
    if value is None:
        return "null"
    if not math.isfinite(value):
        raise ValueError(f"Out of range float values are not JSON compliant: {value!r}")
    return float.__repr__(value)


def _plan_item_text(item: dict[str, Any]) -> str:
    params = ",\n".join(f"          {_json_float(p)}" for p in item["params"])
    return (
        "      {\n"
        f'        "type": {json.dumps(item["type"])},\n'
        f'        "autoContinue": {"true" if item["autoContinue"] else "false"},\n'
        f'        "command": {int(item["command"])},\n'
        f'        "doJumpId": {int(item["doJumpId"])},\n'
        f'        "frame": {int(item["frame"])},\n'
        '        "params": [\n'
        f"{params}\n"
        "        ]\n"
        "      }"
    )


def plan_text(mission: Mission, cruise_speed_mps: float, hover_speed_mps: float) -> str:
    """The .plan file: `plan_document` exactly as json.dumps(..., indent=2) writes it, and a
    final newline. The items, most of the file, go through one template each: the json
    module indents in pure Python, several times slower."""
    document = plan_document(mission, cruise_speed_mps, hover_speed_mps)
    items = document["mission"]["items"]
    document["mission"]["items"] = []
    head, tail = json.dumps(document, indent=2, allow_nan=False).split('"items": []')
    if not items:
        return f'{head}"items": []{tail}\n'
    body = ",\n".join(_plan_item_text(item) for item in items)
    return f'{head}"items": [\n{body}\n    ]{tail}\n'


def read_setpoints(path: Path | str) -> np.ndarray:
    """Rows (m, 14) of a setpoints file; an InputError names the file and what is wrong."""
    file = Path(path)
    try:
        with file.open(encoding="utf-8") as handle:
            header = handle.readline().strip()
        table = np.loadtxt(file, delimiter=",", skiprows=1, ndmin=2)
    except FileNotFoundError as exc:
        raise InputError(file, [Problem("", "no such file")]) from exc
    except (OSError, ValueError) as exc:
        raise InputError(file, [Problem("", f"cannot read setpoints: {exc}")]) from exc
    if header != SETPOINTS_HEADER:
        raise InputError(file, [Problem("", f"expected the header '{SETPOINTS_HEADER}'", 1)])
    if table.shape[1] != 14 or not np.all(np.isfinite(table)):
        raise InputError(file, [Problem("", "expected 14 finite columns per row")])
    return table
