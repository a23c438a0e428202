"""A multicopter's tilt and its horizontal thrust, in MAVLink's ATTITUDE convention.

ATTITUDE gives roll, pitch and yaw (rad) of the body in NED, yaw from north clockwise, nose
down a negative pitch. A multicopter thrusts along its body's -z axis; holding its altitude,
the thrust's vertical part is g, so its horizontal part is g times the axis's horizontal over
its vertical component. `showc fly` reads a drone's wind from it (ArduCopter leans into the
wind it hovers in: 15.3° of pitch in SITL's 14 m/s), the fake vehicles report their
airframe's thrust through it.
"""

from __future__ import annotations

import math

import numpy as np

GRAVITY_MPS2 = 9.80665


def hover_thrust_ne(attitude_rpy_rad: np.ndarray) -> np.ndarray:
    """The horizontal specific thrust (2,) m/s², north and east, of a drone holding its
    altitude at ATTITUDE (roll, pitch, yaw); zeros when it is not upright."""
    roll, pitch, yaw = (float(x) for x in attitude_rpy_rad)
    # the body z axis in NED, R = Rz(yaw) Ry(pitch) Rx(roll) applied to (0, 0, 1)
    z_north = math.cos(yaw) * math.sin(pitch) * math.cos(roll) + math.sin(yaw) * math.sin(roll)
    z_east = math.sin(yaw) * math.sin(pitch) * math.cos(roll) - math.cos(yaw) * math.sin(roll)
    z_down = math.cos(pitch) * math.cos(roll)
    if not z_down > 0.1:
        return np.zeros(2)
    return -GRAVITY_MPS2 * np.array([z_north, z_east]) / z_down


def attitude_for_thrust(thrust_ned_mps2: np.ndarray, yaw_rad: float) -> tuple[float, float]:
    """(roll, pitch) rad of a body at yaw_rad whose -z axis points along a thrust (3,) NED."""
    thrust = np.asarray(thrust_ned_mps2, dtype=float)
    norm = float(np.linalg.norm(thrust))
    if not (math.isfinite(norm) and norm > 0.0):
        return 0.0, 0.0
    z_north, z_east, z_down = -thrust / norm
    forward = math.cos(yaw_rad) * z_north + math.sin(yaw_rad) * z_east  # sin(pitch) cos(roll)
    right = math.sin(yaw_rad) * z_north - math.cos(yaw_rad) * z_east  # sin(roll)
    roll = math.asin(max(-1.0, min(1.0, right)))
    pitch = math.atan2(forward, z_down)
    return roll, pitch
