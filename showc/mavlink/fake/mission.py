"""The fake vehicles' mission server: upload, download, clear and the current item.

One transaction at a time per vehicle, for the mission, fence and rally types. The profile
decides how the vehicle talks (MISSION_REQUEST or MISSION_REQUEST_INT, what an
out-of-sequence item gets, how often a request is repeated) and what it stores
(`ardupilot_stored`: the read-back of an ArduCopter).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from showc.compiled.mission import (
    LATLON_SCALE,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MissionItem,
)
from showc.mavlink import mavlink
from showc.mavlink.protocol import item_from_message, item_message

if TYPE_CHECKING:
    from showc.mavlink.fake.vehicle import FakeVehicle

MISSION_TYPES = (
    mavlink.MAV_MISSION_TYPE_MISSION,
    mavlink.MAV_MISSION_TYPE_FENCE,
    mavlink.MAV_MISSION_TYPE_RALLY,
)

# Commands ArduPilot stores with a location (AP_Mission::stored_in_location); every other
# command comes back in frame 0 without x, y, z.
POSITIONED_COMMANDS = frozenset({16, 17, 18, 19, 21, 22, 30, 31, 82, 84, 85, 94, 189, 192, 201})
# ArduPilot keeps one flag for the altitude frame and returns the float frame of it.
ARDUPILOT_FRAMES = {
    mavlink.MAV_FRAME_GLOBAL: MAV_FRAME_GLOBAL,
    mavlink.MAV_FRAME_GLOBAL_INT: MAV_FRAME_GLOBAL,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT: MAV_FRAME_GLOBAL_RELATIVE_ALT,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: MAV_FRAME_GLOBAL_RELATIVE_ALT,
    mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT: mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT,
    mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT: mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT,
}


def centimetres(z_m: float) -> float:
    """An altitude as ArduPilot returns it: whole centimetres (truncated) times 0.01f.

    float32 arithmetic as on the vehicle: 10.4374847 m -> 1043 cm -> 10.429999351501465.
    """
    cm = int(np.float32(z_m) * np.float32(100.0))  # int32 conversion truncates toward zero
    return float(np.float32(cm) * np.float32(0.01))


def ardupilot_stored(item: MissionItem) -> MissionItem:
    """What ArduCopter 4.7 returns for an uploaded item (measured, see the package docstring)."""
    if item.command not in POSITIONED_COMMANDS:
        return replace(item, frame=MAV_FRAME_GLOBAL, x=0, y=0, z=0.0)
    frame = ARDUPILOT_FRAMES.get(item.frame, item.frame)
    z = centimetres(item.z)
    if item.command == MAV_CMD_NAV_WAYPOINT:  # only the hold time, in whole seconds
        return replace(
            item,
            frame=frame,
            z=z,
            param1=float(int(item.param1)),
            param2=0.0,
            param3=0.0,
            param4=0.0,
        )
    if item.command == MAV_CMD_NAV_LAND:  # abort altitude kept, the rest rewritten
        return replace(item, frame=frame, z=z, param2=0.0, param3=0.0, param4=1.0)
    return replace(item, frame=frame, z=z)


def home_item(home: tuple[float, float, float]) -> MissionItem:
    """Item 0 of an ArduPilot mission: its home, frame 0, altitude AMSL to the centimetre."""
    lat, lon, alt = home
    return MissionItem(
        MAV_CMD_NAV_WAYPOINT,
        MAV_FRAME_GLOBAL,
        x=round(lat * LATLON_SCALE),
        y=round(lon * LATLON_SCALE),
        z=centimetres(alt),
    )


@dataclass
class Upload:
    mission_type: int
    count: int
    items: list[MissionItem] = field(default_factory=list)
    last_request_s: float = 0.0  # wall clock of the last request sent
    last_item_s: float = 0.0  # ... of the last item accepted (or the COUNT)


class MissionServer:
    """Stored missions ('flash': they survive a reboot) and the transaction in progress."""

    def __init__(self, vehicle: FakeVehicle) -> None:
        self.vehicle = vehicle
        self.missions: dict[int, list[MissionItem]] = {t: [] for t in MISSION_TYPES}
        self.no_space_fired = False
        self.reboot_fired = False
        self.uploads_completed = 0
        self.reset()

    def reset(self) -> None:
        """Forget the volatile state (at boot)."""
        self.upload: Upload | None = None
        self.last_commit: tuple[int, int] | None = None  # (mission type, count) last stored
        self.current_seq = 0

    def handlers(self) -> dict[str, Any]:
        return {
            "MISSION_COUNT": self.on_count,
            "MISSION_ITEM_INT": self.on_item,
            "MISSION_ITEM": self.on_item,
            "MISSION_REQUEST_LIST": self.on_request_list,
            "MISSION_REQUEST_INT": self.on_request,
            "MISSION_REQUEST": self.on_request,
            "MISSION_ACK": self.on_ack,
            "MISSION_CLEAR_ALL": self.on_clear_all,
            "MISSION_SET_CURRENT": self.on_set_current,
        }

    # --- replies -------------------------------------------------------------------------
    def _ack(self, result: int, mission_type: int) -> None:
        v = self.vehicle
        v.send(mavlink.MAVLink_mission_ack_message(*v.gcs, result, mission_type))

    def _request(self, seq: int, mission_type: int, now: float) -> None:
        v = self.vehicle
        if self.upload is not None:
            self.upload.last_request_s = now
        legacy = v.faults.legacy_requests
        if legacy if legacy is not None else v.profile.legacy_requests:
            v.send(mavlink.MAVLink_mission_request_message(*v.gcs, seq, mission_type))
        else:
            v.send(mavlink.MAVLink_mission_request_int_message(*v.gcs, seq, mission_type))

    @property
    def home_at_seq0(self) -> bool:
        v = self.vehicle
        return (
            v.faults.home_at_seq0 if v.faults.home_at_seq0 is not None else v.profile.home_at_seq0
        )

    # --- upload --------------------------------------------------------------------------
    def on_count(self, msg: Any, now: float) -> None:
        v = self.vehicle
        mission_type = int(getattr(msg, "mission_type", 0))
        if mission_type not in self.missions:
            self._ack(mavlink.MAV_MISSION_UNSUPPORTED, mission_type)
            return
        if now - v.boot_time < v.boot.mission_store_s:
            self._ack(mavlink.MAV_MISSION_NO_SPACE, mission_type)  # storage not ready yet
            return
        if msg.count == 0:
            self.missions[mission_type] = []
            self.upload = None
            self._ack(mavlink.MAV_MISSION_ACCEPTED, mission_type)
            return
        self.upload = Upload(mission_type, int(msg.count), last_item_s=now)
        self.last_commit = None
        self._request(0, mission_type, now)

    def on_item(self, msg: Any, now: float) -> None:
        v = self.vehicle
        upload = self.upload
        mission_type = int(getattr(msg, "mission_type", 0))
        if upload is None or upload.mission_type != mission_type:
            if self.last_commit == (mission_type, msg.seq + 1):
                # The last item again: our ACK was lost, so the sender is still waiting for it.
                self._ack(mavlink.MAV_MISSION_ACCEPTED, mission_type)
            return  # otherwise a stray or duplicated item after the transaction ended
        expected = len(upload.items)
        if msg.seq != expected:
            if v.profile.invalid_sequence_ack:
                # ArduPilot: refused, the transaction stays open, its request timer runs on.
                self._ack(mavlink.MAV_MISSION_INVALID_SEQUENCE, mission_type)
            else:  # drop it and ask again for the one we need
                self._request(expected, mission_type, now)
            return
        if v.faults.no_space_after is not None and expected >= v.faults.no_space_after:
            self.no_space_fired = True
            self.upload = None
            self._ack(mavlink.MAV_MISSION_NO_SPACE, mission_type)
            return
        try:
            item = item_from_message(msg)
        except (ValueError, OverflowError):  # a float MISSION_ITEM with NaN/inf degrees
            item = None
        if item is None or not _finite(item):
            self._ack(mavlink.MAV_MISSION_INVALID, mission_type)  # stays open: send it again
            return
        upload.items.append(item)
        upload.last_item_s = now
        if (
            v.faults.reboot_after is not None
            and not self.reboot_fired
            and len(upload.items) >= v.faults.reboot_after
        ):
            self.reboot_fired = True
            v.reboot(now)
            return
        if len(upload.items) == upload.count:
            self._commit(upload)
            self._ack(mavlink.MAV_MISSION_ACCEPTED, mission_type)
        else:
            self._request(len(upload.items), mission_type, now)

    def _commit(self, upload: Upload) -> None:
        items = upload.items
        if upload.mission_type == mavlink.MAV_MISSION_TYPE_MISSION:
            if self.vehicle.profile.ardupilot_storage:
                items = [ardupilot_stored(it) for it in items]
            if self.home_at_seq0:
                items[0] = home_item(self.vehicle.home)
            self.current_seq = 0
        self.missions[upload.mission_type] = items
        self.last_commit = (upload.mission_type, upload.count)
        self.upload = None
        self.uploads_completed += 1

    def on_ack(self, msg: Any, now: float) -> None:
        mission_type = int(getattr(msg, "mission_type", 0))
        if (
            self.upload is not None
            and self.upload.mission_type == mission_type
            and self.vehicle.profile.honours_cancel
        ):
            self.upload = None  # cancelled by the sender: the stored mission stays as it was

    def tick(self, now: float) -> None:
        """Repeat a request after silence; cancel the upload after a longer one."""
        upload, profile = self.upload, self.vehicle.profile
        if upload is None:
            return
        if now - upload.last_item_s >= profile.upload_timeout_s:
            self.upload = None  # the partial upload is dropped, the old mission kept
            self._ack(mavlink.MAV_MISSION_OPERATION_CANCELLED, upload.mission_type)
        elif now - upload.last_request_s >= profile.request_interval_s:
            self._request(len(upload.items), upload.mission_type, now)

    # --- download and the rest -----------------------------------------------------------
    def on_request_list(self, msg: Any, now: float) -> None:
        v = self.vehicle
        mission_type = int(getattr(msg, "mission_type", 0))
        if mission_type not in self.missions:
            self._ack(mavlink.MAV_MISSION_UNSUPPORTED, mission_type)
            return
        count = len(self.missions[mission_type])
        v.send(mavlink.MAVLink_mission_count_message(*v.gcs, count, mission_type))

    def on_request(self, msg: Any, now: float) -> None:
        v = self.vehicle
        mission_type = int(getattr(msg, "mission_type", 0))
        items = self.missions.get(mission_type)
        if items is None or not 0 <= msg.seq < len(items):
            self._ack(mavlink.MAV_MISSION_INVALID_SEQUENCE, mission_type)
            return
        item = items[msg.seq]
        current = 1 if mission_type == 0 and msg.seq == self.current_seq else 0
        item = replace(item, current=current)
        if msg.get_type() == "MISSION_REQUEST" and v.profile.legacy_item_reply:
            v.send(_float_item_message(item, msg.seq, *v.gcs, mission_type))
        else:  # MISSION_ITEM_INT (we announce MISSION_INT), to the legacy request too
            v.send(item_message(item, msg.seq, *v.gcs, mission_type))

    def on_clear_all(self, msg: Any, now: float) -> None:
        mission_type = int(getattr(msg, "mission_type", 0))
        types = (
            list(self.missions) if mission_type == mavlink.MAV_MISSION_TYPE_ALL else [mission_type]
        )
        if any(t not in self.missions for t in types):
            self._ack(mavlink.MAV_MISSION_UNSUPPORTED, mission_type)
            return
        for t in types:
            self.missions[t] = []
        self.current_seq = 0
        self._ack(mavlink.MAV_MISSION_ACCEPTED, mission_type)

    def on_set_current(self, msg: Any, now: float) -> None:
        if 0 <= msg.seq < len(self.missions[0]):
            self.current_seq = int(msg.seq)
        self.vehicle.send(mavlink.MAVLink_mission_current_message(self.current_seq))


def _finite(item: MissionItem) -> bool:
    """Position and altitude are numbers (params may be NaN: 'unset' in MAVLink)."""
    return bool(np.isfinite(item.z))


def _float_item_message(
    item: MissionItem, seq: int, target_system: int, target_component: int, mission_type: int
) -> Any:
    """The legacy MISSION_ITEM: MISSION_ITEM_INT's fields, latitude and longitude in degrees."""
    msg = item_message(item, seq, target_system, target_component, mission_type)
    fields = {name: getattr(msg, name) for name in msg.get_fieldnames()}
    fields["x"], fields["y"] = item.latitude_deg, item.longitude_deg
    return mavlink.MAVLink_mission_item_message(**fields)
