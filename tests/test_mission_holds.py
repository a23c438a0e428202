"""Waypoint hold times as ArduCopter 4.7 stores them (measured on SITL with
`bench/vehicle_facts.py --sitl --missions`: a uint16 of whole seconds)."""

from __future__ import annotations

from showc.compiled import mission as cm


def test_hold_times_are_kept_as_arducopter_stores_them() -> None:
    assert cm.MAX_HOLD_S == 65535
    assert cm.waypoint_hold_s(300.0) == 300.0
    assert cm.waypoint_hold_s(2.5) == 2.0
    assert cm.waypoint_hold_s(1e6) == 65535.0
