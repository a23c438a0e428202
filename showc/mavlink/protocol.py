"""Mission-protocol facts and conversions shared by the uploader, the fake vehicles and fly.

Timings follow the MAVLink mission protocol: 1500 ms for the whole-transaction steps
(MISSION_COUNT, the final ACK), 250 ms per item, at most 5 retries of one step.
"""

from __future__ import annotations

import hashlib
import math
import string
from pathlib import Path
from typing import Any

import numpy as np

from showc.compiled.mission import Mission, MissionItem
from showc.errors import InputError, Problem
from showc.mavlink import mavlink

TRANSACTION_TIMEOUT_S = 1.5
ITEM_TIMEOUT_S = 0.25
MAX_RETRIES = 5

GCS_SYSTEM_ID = 255
GCS_COMPONENT_ID = 190  # MAV_COMP_ID_MISSIONPLANNER
AUTOPILOT_COMPONENT_ID = 1

# ArduCopter custom modes (HEARTBEAT.custom_mode).
COPTER_MODES = {
    "STABILIZE": 0,
    "AUTO": 3,
    "GUIDED": 4,
    "LOITER": 5,
    "RTL": 6,
    "LAND": 9,
    "BRAKE": 17,
}
COPTER_MODE_NAMES = {number: name for name, number in COPTER_MODES.items()}

MISSION_RESULT_NAMES = {
    value: name.removeprefix("MAV_MISSION_")
    for value, name in (
        (getattr(mavlink, n), n) for n in dir(mavlink) if n.startswith("MAV_MISSION_")
    )
    if isinstance(value, int)
    and name
    not in (
        "MAV_MISSION_TYPE_MISSION",
        "MAV_MISSION_TYPE_FENCE",
        "MAV_MISSION_TYPE_RALLY",
        "MAV_MISSION_TYPE_ALL",
        "MAV_MISSION_TYPE_ENUM_END",
        "MAV_MISSION_RESULT_ENUM_END",
    )
}


def result_name(code: int) -> str:
    """MAV_MISSION_RESULT number -> 'NO_SPACE' etc."""
    return MISSION_RESULT_NAMES.get(code, f"result {code}")


def item_message(
    item: MissionItem,
    seq: int,
    target_system: int,
    target_component: int,
    mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION,
) -> Any:
    """A MISSION_ITEM_INT message carrying `item` at `seq`."""
    return mavlink.MAVLink_mission_item_int_message(
        target_system,
        target_component,
        seq,
        item.frame,
        item.command,
        item.current,
        item.autocontinue,
        item.param1,
        item.param2,
        item.param3,
        item.param4,
        item.x,
        item.y,
        item.z,
        mission_type,
    )


def item_from_message(msg: Any) -> MissionItem:
    """MISSION_ITEM_INT or legacy MISSION_ITEM (float degrees) -> MissionItem."""
    if msg.get_type() == "MISSION_ITEM":
        x, y = round(msg.x * 1e7), round(msg.y * 1e7)
    else:
        x, y = int(msg.x), int(msg.y)
    return MissionItem(
        int(msg.command),
        int(msg.frame),
        float(msg.param1),
        float(msg.param2),
        float(msg.param3),
        float(msg.param4),
        x,
        y,
        float(msg.z),
        int(msg.current),
        int(msg.autocontinue),
    )


def _same_float(a: float, b: float) -> bool:
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    # float32 round trip, as the vehicle stores it
    return bool(np.float32(a) == np.float32(b)) or abs(a - b) <= 1e-6 * max(1.0, abs(a))


def item_differences(expected: MissionItem, actual: MissionItem) -> list[str]:
    """Fields that differ beyond the vehicle's float rounding (`current` is the vehicle's to set)."""
    out = []
    for name in ("command", "frame", "autocontinue"):
        if getattr(expected, name) != getattr(actual, name):
            out.append(f"{name} {getattr(expected, name)} != {getattr(actual, name)}")
    for name in ("param1", "param2", "param3", "param4", "z"):
        if not _same_float(getattr(expected, name), getattr(actual, name)):
            out.append(f"{name} {getattr(expected, name)!r} != {getattr(actual, name)!r}")
    for name in ("x", "y"):  # 1e-7 degree integers; one unit of slack for float conversions
        if abs(getattr(expected, name) - getattr(actual, name)) > 1:
            out.append(f"{name} {getattr(expected, name)} != {getattr(actual, name)}")
    return out


def mission_differences(expected: Mission, actual: Mission, *, skip_home: bool) -> list[str]:
    """Item-by-item comparison; seq 0 is skipped when the vehicle replaces home (ArduPilot)."""
    if len(expected.items) != len(actual.items):
        return [f"vehicle holds {len(actual.items)} items, {len(expected.items)} uploaded"]
    out = []
    for seq, (want, got) in enumerate(zip(expected.items, actual.items, strict=True)):
        if seq == 0 and skip_home:
            continue
        diffs = item_differences(want, got)
        if diffs:
            out.append(f"item {seq}: " + ", ".join(diffs))
    return out


def read_signing_key(path: Path | str) -> bytes:
    """A 32-byte MAVLink 2 signing key from a file: 64 hex digits, 32 raw bytes, or a passphrase
    (SHA-256 of the stripped text, as MAVProxy's `signing setup` does)."""
    file = Path(path)
    try:
        data = file.read_bytes()
    except OSError as exc:
        raise InputError(
            file, [Problem("", f"cannot read the signing key: {exc.strerror}")]
        ) from exc
    text = data.strip()
    try:
        decoded = text.decode("ascii")
    except UnicodeDecodeError:
        decoded = ""
    if len(decoded) == 64 and all(c in string.hexdigits for c in decoded):
        return bytes.fromhex(decoded)
    if len(data) == 32 and not decoded.isprintable():
        return data
    if not text:
        raise InputError(file, [Problem("", "the signing key file is empty")])
    return hashlib.sha256(text).digest()
