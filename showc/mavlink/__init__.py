"""The MAVLink edge: links, mission upload, fake vehicles, setpoint streaming.

MAVLINK20 must be set before pymavlink's mavutil is first imported (it picks the protocol
version at import time, and message signing needs MAVLink 2); every module that needs
mavutil imports it from here.
"""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"

from pymavlink import mavutil

mavlink = mavutil.mavlink  # the ardupilotmega dialect, MAVLink 2

__all__ = ["mavlink", "mavutil"]
