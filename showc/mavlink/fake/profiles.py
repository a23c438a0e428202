"""Autopilot profiles: what kind of vehicle a fake vehicle pretends to be.

`ARDUPILOT` follows ArduCopter 4.7 as measured on the SITL binary (the facts and the commands
that measured them are in the package docstring, `showc.mavlink.fake`); `GENERIC` is a
PX4-like vehicle that does everything the MAVLink mission protocol describes and nothing more
(MISSION_REQUEST_INT, exact storage, item 0 a normal item, telemetry on from the start, no boot
delay).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from showc.errors import LinkError
from showc.legs import (
    LAND_SETTLE_S,
    SETTLE_S,
    START_LAG_HORIZONTAL_S,
    START_LAG_VERTICAL_S,
)
from showc.mavlink import mavlink
from showc.mavlink.protocol import COPTER_MODES, ITEM_TIMEOUT_S, MAX_RETRIES


@dataclass(frozen=True)
class Boot:
    """Seconds from power-on (the fleet's start) until each part of the vehicle is ready."""

    mission_store_s: float = 0.0  # MISSION_COUNT is answered NO_SPACE before this
    home_s: float = 0.0  # no HOME_POSITION (REQUEST_MESSAGE is acknowledged, nothing sent)
    position_s: float = 0.0  # EKF/GPS not good: arming refused, pre-arm bit clear

    def scaled(self, factor: float) -> Boot:
        """Every timing times `factor` (tests pass small factors to stay fast)."""
        return Boot(self.mission_store_s * factor, self.home_s * factor, self.position_s * factor)


@dataclass(frozen=True)
class Profile:
    """Behaviour of one autopilot family, as far as the fake vehicles model it."""

    name: str
    autopilot: int  # HEARTBEAT.autopilot
    modes: dict[str, int]  # custom mode numbers (HEARTBEAT.custom_mode, DO_SET_MODE param2)
    hold_modes: tuple[str, ...]  # modes that hold position
    legacy_requests: bool  # ask for items with MISSION_REQUEST (not MISSION_REQUEST_INT)
    legacy_item_reply: bool  # answer a legacy MISSION_REQUEST with a float MISSION_ITEM
    home_at_seq0: bool  # item 0 of the mission is the vehicle's own home
    invalid_sequence_ack: bool  # an out-of-sequence item: MISSION_ACK(INVALID_SEQUENCE)
    ardupilot_storage: bool  # cm altitudes, frame 0 without a position, NAV_LAND rewritten
    request_interval_s: float  # an upload's next request is repeated after this silence
    upload_timeout_s: float  # ... and the upload is cancelled after this silence
    honours_cancel: bool  # a MISSION_ACK from the sender ends the upload
    telemetry_by_default: bool  # stream position/attitude/status without being asked
    arming_checks: bool  # refuse to arm (with a STATUSTEXT reason) until position is good
    # MISSION_ITEM_REACHED when an item completes (after its hold; DO items too; of items
    # completed together only the last), else for each waypoint on arrival
    reached_on_completion: bool
    mission_current_on_change: bool  # MISSION_CURRENT unasked when the item changes
    sysid_param: str  # the system id parameter
    boot: Boot
    # time to complete a stop within WPNAV_RADIUS of where the leg starts (the first waypoint
    # above the takeoff, NAV_LAND over its spot): ArduCopter's, as measured (legs.SETTLE_S)
    settle_s: float = 0.0
    # NAV_LAND's wait before the descent, in place or over its spot (legs.LAND_SETTLE_S);
    # ArduCopter waits 0.8 s more at a position when its altitude truncated to centimetres
    # makes the leg there 1-3 cm long, which the fake's exact altitude never does
    land_settle_s: float = 0.0
    # of several DO items before a NAV item, only the first runs before its leg starts; a
    # climb or descent speed among the later ones takes effect from the next leg (ArduCopter,
    # measured: sitl_tests/README.md, "DO_CHANGE_SPEED order")
    late_vertical_speeds: bool = False
    # every AUTO leg planned from rest to rest, so a short leg is flown below its cruise speed
    # even between pass-through waypoints (ArduCopter's SCurve: legs.rest_to_rest_peak_mps)
    legs_from_rest: bool = False
    # a leg from rest after a waypoint's hold starts this late, level and straight up or down
    # (ArduCopter: legs.START_LAG_HORIZONTAL_S, START_LAG_VERTICAL_S; in between with the
    # leg's horizontal share, legs.start_lag_s)
    start_lag_horizontal_s: float = 0.0
    start_lag_vertical_s: float = 0.0


ARDUPILOT = Profile(
    name="ardupilot",
    autopilot=mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
    modes=dict(COPTER_MODES),
    hold_modes=("BRAKE", "LOITER"),
    legacy_requests=True,
    legacy_item_reply=True,
    home_at_seq0=True,
    invalid_sequence_ack=True,
    ardupilot_storage=True,
    request_interval_s=1.0,
    upload_timeout_s=8.0,
    honours_cancel=False,
    telemetry_by_default=False,
    arming_checks=True,
    reached_on_completion=True,
    mission_current_on_change=False,
    sysid_param="MAV_SYSID",
    boot=Boot(mission_store_s=3.0, home_s=20.0, position_s=45.0),
    settle_s=SETTLE_S,
    land_settle_s=LAND_SETTLE_S,
    late_vertical_speeds=True,
    legs_from_rest=True,
    start_lag_horizontal_s=START_LAG_HORIZONTAL_S,
    start_lag_vertical_s=START_LAG_VERTICAL_S,
)

# PX4's custom mode of AUTO.LOITER ("Hold"): main mode 4 << 16 | sub mode 3 << 24
PX4_HOLD_MODE = (4 << 16) | (3 << 24)

GENERIC = Profile(
    name="generic",
    autopilot=mavlink.MAV_AUTOPILOT_GENERIC,
    modes={**COPTER_MODES, "HOLD": PX4_HOLD_MODE},
    hold_modes=("BRAKE", "LOITER", "HOLD"),
    legacy_requests=False,
    legacy_item_reply=False,
    home_at_seq0=False,
    invalid_sequence_ack=False,
    ardupilot_storage=False,
    request_interval_s=ITEM_TIMEOUT_S,
    upload_timeout_s=ITEM_TIMEOUT_S * (MAX_RETRIES + 1),
    honours_cancel=True,
    telemetry_by_default=True,
    arming_checks=False,
    reached_on_completion=False,
    mission_current_on_change=True,
    sysid_param="SYSID_THISMAV",
    boot=Boot(),
)

PROFILES = {p.name: p for p in (ARDUPILOT, GENERIC)}


def profile_named(name: str | Profile) -> Profile:
    """A profile by name ('ardupilot', 'generic'), or the profile itself."""
    if isinstance(name, Profile):
        return name
    try:
        return PROFILES[name]
    except KeyError:
        raise LinkError(
            f"unknown autopilot profile {name!r}", hint=f"choose one of {', '.join(PROFILES)}"
        ) from None


def with_boot(profile: Profile, boot: Boot) -> Profile:
    return replace(profile, boot=boot)
