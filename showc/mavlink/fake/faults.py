"""What a fake vehicle does wrong on purpose (link faults, mission-store failures, reboots)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Faults:
    """Probabilities apply to each datagram, both ways."""

    loss: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0  # held back 20-60 ms, so later datagrams overtake it
    latency_s: float = 0.0
    no_space_after: int | None = None  # answer NO_SPACE once an upload has delivered K items
    reboot_after: int | None = None  # reboot (once) when an upload has delivered K items
    reboot_s: float = 1.0  # silent while rebooting
    signing_key: bytes | None = None  # require MAVLink 2 signing with this key
    legacy_requests: bool | None = None  # MISSION_REQUEST instead of _INT (None: the profile's)
    home_at_seq0: bool | None = None  # home as mission item 0 (None: the profile's)
    seed: int = 0
