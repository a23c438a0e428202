"""Mission-protocol facts and conversions shared by the uploader, the fake vehicles and fly.

Timings follow the MAVLink mission protocol: 1500 ms for the whole-transaction steps
(MISSION_COUNT, the final ACK), 250 ms per item, at most 5 retries of one step.
"""

from __future__ import annotations

import hashlib
import math
import string
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from showc.compiled.mission import (
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    Mission,
    MissionItem,
)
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


class BadItem(ValueError):
    """A mission item from the vehicle that cannot be a mission item (non-finite degrees)."""


def item_from_message(msg: Any) -> MissionItem:
    """MISSION_ITEM_INT or legacy MISSION_ITEM (float degrees) -> MissionItem; BadItem when the
    legacy item's latitude or longitude is not a finite number of degrees."""
    if msg.get_type() == "MISSION_ITEM":
        if not (math.isfinite(msg.x) and math.isfinite(msg.y)):
            raise BadItem(f"item {msg.seq} has latitude/longitude ({msg.x}, {msg.y})")
        x, y = round(msg.x * 1e7), round(msg.y * 1e7)
        if not (-(2**31) <= x < 2**31 and -(2**31) <= y < 2**31):
            raise BadItem(f"item {msg.seq} has latitude/longitude ({msg.x}, {msg.y})")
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


# --- how a vehicle stores a mission ---------------------------------------------------------

MAV_AUTOPILOT_NAMES = {
    mavlink.MAV_AUTOPILOT_GENERIC: "generic",
    mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA: "ArduPilot",
    mavlink.MAV_AUTOPILOT_PX4: "PX4",
}

# The integer-coordinate frames and the frame ArduPilot returns for them.
_INT_FRAMES = {
    mavlink.MAV_FRAME_GLOBAL_INT: mavlink.MAV_FRAME_GLOBAL,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT: mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT,
}
# Commands whose x, y, z are not a position: ArduPilot returns them in frame 0.
_ARDUPILOT_POSITIONLESS = frozenset({MAV_CMD_DO_CHANGE_SPEED})
# Params ArduPilot does not store for a command (read back as 0; NaN sent means "default").
_ARDUPILOT_UNSTORED = {
    MAV_CMD_NAV_WAYPOINT: (2, 3, 4),
    MAV_CMD_NAV_TAKEOFF: (2, 3, 4),
    MAV_CMD_NAV_LAND: (2, 3),
    MAV_CMD_DO_CHANGE_SPEED: (4,),
}
ALTITUDE_STEP_M = 0.01  # ArduPilot keeps altitudes as whole centimetres


@dataclass(frozen=True)
class VehicleStorage:
    """How a vehicle stores mission items, chosen from its HEARTBEAT autopilot and its
    AUTOPILOT_VERSION, so that a read-back is compared at what the vehicle can hold.

    `generic` (and PX4): the read-back must be the upload, item 0 included, params and z as
    float32, latitude/longitude to the 1e-7 degree unit.

    `ardupilot`: measured on ArduCopter V4.7.0-dev SITL (../shared/sitl/arducopter); every fact
    below is asserted on the binary by sitl_tests/test_upload_sitl.py (`unshare -rn sh -c 'ip
    link set lo up && .venv/bin/python -m pytest -q sitl_tests/test_upload_sitl.py'`). What
    it does to an uploaded item:
    - item 0 is its own home (the read-back holds the vehicle's home), so it is not compared;
    - altitudes are whole centimetres, truncated toward zero: 35.4374847 -> 35.43,
      -1.007 -> -1.0, 1.999 -> 1.99 (compared to 1 cm);
    - DO_CHANGE_SPEED comes back in frame 0 whatever frame was sent (frame ignored for the
      commands without a position), param4 as 0; NaN params are rejected (MISSION_ACK
      INVALID_PARAM1);
    - the *_INT frames come back as their float twins (GLOBAL_RELATIVE_ALT_INT 6 -> 3);
    - NAV_WAYPOINT keeps param1 (hold) as whole seconds in 16 bits (2.5 -> 2, 1.9999 -> 1,
      300 -> 300, -3 -> 65533: these are differences) and returns param2-4 as 0 (NaN -> 0);
      NaN in param1 is rejected (INVALID_PARAM1);
    - NAV_TAKEOFF keeps param1, returns param2-4 as 0 (NaN -> 0);
    - NAV_LAND keeps param1, returns param2-3 as 0, and param4 as 1.0 for 0, NaN, 0.5 and 45
      (-1 stays -1): 0 or NaN sent and 1.0 back is accepted, anything else is a difference;
    - altitude 123456.789 m is rejected (INVALID_PARAM7); latitude/longitude are kept exactly.
    Anything else that differs is a difference. Transactions on the same binary (asserted by
    the same file, but the first): items are requested with the legacy MISSION_REQUEST; a
    repeated or out-of-sequence item gets MISSION_ACK(INVALID_SEQUENCE) and the transaction
    goes on; a repeated MISSION_COUNT restarts it at item 0; without an item it asks again once
    a second and cancels after about 8 s (OPERATION_CANCELLED, STATUSTEXT "Mission upload
    timeout"); PARAM_SET is echoed by PARAM_VALUE at once (an unknown name: no answer). Seen
    in 2 of 3 fresh starts: MISSION_COUNT answered NO_SPACE for about a second after boot. A
    rejected upload left the new count with the old mission's items behind the rejected one.
    """

    autopilot: int
    version: str = ""  # AUTOPILOT_VERSION flight_sw_version, "4.7.0" ("" when not answered)

    @property
    def ardupilot(self) -> bool:
        return self.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA

    @property
    def name(self) -> str:
        name = MAV_AUTOPILOT_NAMES.get(self.autopilot, f"autopilot {self.autopilot}")
        return f"{name} {self.version}" if self.version else name

    def view(self, item: MissionItem) -> MissionItem:
        """The item with the rewrites this vehicle is known to make undone (both sides of a
        comparison go through it)."""
        if not self.ardupilot:
            return item
        frame = _INT_FRAMES.get(item.frame, item.frame)
        if item.command in _ARDUPILOT_POSITIONLESS:
            frame = 0
        params = list(item.params)
        for k in _ARDUPILOT_UNSTORED.get(item.command, ()):
            if math.isnan(params[k - 1]):
                params[k - 1] = 0.0
        if item.command == MAV_CMD_NAV_LAND and (params[3] == 0.0 or math.isnan(params[3])):
            params[3] = 1.0
        return replace(
            item,
            frame=frame,
            param1=params[0],
            param2=params[1],
            param3=params[2],
            param4=params[3],
        )

    def altitude_tolerance_m(self, item: MissionItem) -> float:
        if self.ardupilot and item.command not in _ARDUPILOT_POSITIONLESS:
            return ALTITUDE_STEP_M * (1 + 1e-4) + float(np.spacing(np.float32(abs(item.z))))
        return 0.0

    @property
    def compares_home(self) -> bool:
        return not self.ardupilot


GENERIC = VehicleStorage(mavlink.MAV_AUTOPILOT_GENERIC)
ARDUPILOT = VehicleStorage(mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA)


def firmware_version(flight_sw_version: int) -> str:
    """AUTOPILOT_VERSION.flight_sw_version (major, minor, patch, type bytes) -> "4.7.0"."""
    v = int(flight_sw_version)
    return f"{(v >> 24) & 0xFF}.{(v >> 16) & 0xFF}.{(v >> 8) & 0xFF}"


def _same_float(a: float, b: float, tolerance: float = 0.0) -> bool:
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    if math.isinf(a) or math.isinf(b):
        return a == b
    return bool(np.float32(a) == np.float32(b)) or abs(a - b) <= tolerance


def item_differences(
    expected: MissionItem, actual: MissionItem, storage: VehicleStorage = GENERIC
) -> list[str]:
    """Fields that differ beyond what `storage` rewrites (`current` is the vehicle's to set)."""
    tolerance_z = storage.altitude_tolerance_m(expected)
    want, got = storage.view(expected), storage.view(actual)
    out = []
    for name in ("command", "frame", "autocontinue", "x", "y"):
        if getattr(want, name) != getattr(got, name):
            out.append(f"{name} {getattr(want, name)} != {getattr(got, name)}")
    for name in ("param1", "param2", "param3", "param4"):
        if not _same_float(getattr(want, name), getattr(got, name)):
            out.append(f"{name} {getattr(want, name)!r} != {getattr(got, name)!r}")
    if not _same_float(want.z, got.z, tolerance_z):
        out.append(f"z {want.z!r} != {got.z!r}")
    return out


def mission_differences(
    expected: Mission, actual: Mission, storage: VehicleStorage = GENERIC
) -> list[str]:
    """Item-by-item comparison; seq 0 is skipped when the vehicle keeps its home there."""
    if len(expected.items) != len(actual.items):
        return [f"vehicle holds {len(actual.items)} items, {len(expected.items)} uploaded"]
    out = []
    for seq, (want, got) in enumerate(zip(expected.items, actual.items, strict=True)):
        if seq == 0 and not storage.compares_home:
            continue
        diffs = item_differences(want, got, storage)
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
