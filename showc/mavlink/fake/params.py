"""The fake vehicles' parameters and the parameter protocol (list, read, set).

Values are floats sent as MAV_PARAM_TYPE_REAL32. The flight parameters are the ones the fake
flies by (WPNAV_* for AUTO legs and takeoff, LAND_SPEED); the ArduPilot profile also has the
system id under its 4.7 name MAV_SYSID and the stream-rate parameters MAV1_* of its first
MAVLink port, which REQUEST_DATA_STREAM sets and the telemetry streams read.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, MutableMapping
from typing import TYPE_CHECKING, Any

from showc.mavlink import mavlink
from showc.show.schema import Limits

if TYPE_CHECKING:
    from showc.mavlink.fake.profiles import Profile
    from showc.mavlink.fake.vehicle import FakeVehicle

# ArduPilot's stream groups (MAVn_<group> in Hz) and REQUEST_DATA_STREAM's stream ids.
STREAM_GROUPS = {
    mavlink.MAV_DATA_STREAM_RAW_SENSORS: "RAW_SENS",
    mavlink.MAV_DATA_STREAM_EXTENDED_STATUS: "EXT_STAT",
    mavlink.MAV_DATA_STREAM_RC_CHANNELS: "RC_CHAN",
    mavlink.MAV_DATA_STREAM_RAW_CONTROLLER: "RAW_CTRL",
    mavlink.MAV_DATA_STREAM_POSITION: "POSITION",
    mavlink.MAV_DATA_STREAM_EXTRA1: "EXTRA1",
    mavlink.MAV_DATA_STREAM_EXTRA2: "EXTRA2",
    mavlink.MAV_DATA_STREAM_EXTRA3: "EXTRA3",
}
STREAM_PREFIX = "MAV1_"  # serial0, the port the ground station talks to


def default_parameters(profile: Profile, system_id: int, limits: Limits) -> dict[str, float]:
    params = {
        profile.sysid_param: float(system_id),
        "WPNAV_SPEED": limits.max_speed_xy_mps * 100 / 2,
        "WPNAV_SPEED_UP": limits.max_speed_up_mps * 100 / 2,
        "WPNAV_SPEED_DN": limits.max_speed_down_mps * 100 / 2,
        "WPNAV_ACCEL": limits.max_accel_mps2 * 100,
        "WPNAV_ACCEL_Z": limits.max_accel_mps2 * 100,
        "WPNAV_JERK": 1.0,  # m/s^3, ArduCopter's default (SITL)
        "PSC_JERK_XY": 5.0,  # m/s^3, ArduCopter's default (SITL)
        "ANGLE_MAX": 3000.0,  # cdeg, ArduCopter's default (SITL)
        "WPNAV_RADIUS": 200.0,
        "LAND_SPEED": 50.0,
        "LAND_SPEED_HIGH": 0.0,  # 0: WPNAV_SPEED_DN (or the mission's descent speed)
        "LAND_ALT_LOW": 1000.0,  # cm: LAND_SPEED below this height
        "RTL_ALT": 1500.0,
        "ARMING_CHECK": 1.0,
    }
    if not profile.telemetry_by_default:
        params.update({STREAM_PREFIX + group: 0.0 for group in STREAM_GROUPS.values()})
    return params


class Parameters(MutableMapping[str, float]):
    """Name -> value, in a fixed order (PARAM_VALUE carries the index)."""

    def __init__(self, vehicle: FakeVehicle, values: dict[str, float]) -> None:
        self.vehicle = vehicle
        self._store = values

    def __getitem__(self, name: str) -> float:
        return self._store[name]

    def __setitem__(self, name: str, value: float) -> None:
        self._store[name] = float(value)

    def __delitem__(self, name: str) -> None:
        del self._store[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._store)

    def __len__(self) -> int:
        return len(self._store)

    def handlers(self) -> dict[str, Any]:
        return {
            "PARAM_REQUEST_LIST": self.on_request_list,
            "PARAM_REQUEST_READ": self.on_request_read,
            "PARAM_SET": self.on_set,
        }

    def on_request_list(self, msg: Any, now: float) -> None:
        for index, name in enumerate(self._store):
            self._value(name, index)

    def on_request_read(self, msg: Any, now: float) -> None:
        names = list(self._store)
        if msg.param_index >= 0:
            name = names[msg.param_index] if msg.param_index < len(names) else ""
        else:
            name = msg.param_id
        if name in self._store:
            self._value(name, names.index(name))

    def on_set(self, msg: Any, now: float) -> None:
        if msg.param_id not in self._store:
            return  # an unknown name is ignored, as ArduPilot does
        if not math.isfinite(msg.param_value):
            return  # a non-number is refused: the value stays, nothing is echoed
        self._store[msg.param_id] = float(msg.param_value)
        self._value(msg.param_id, list(self._store).index(msg.param_id))

    def _value(self, name: str, index: int) -> None:
        self.vehicle.send(
            mavlink.MAVLink_param_value_message(
                name.encode(),
                self._store[name],
                mavlink.MAV_PARAM_TYPE_REAL32,
                len(self._store),
                index,
            )
        )
