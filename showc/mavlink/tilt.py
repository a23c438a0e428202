"""A multicopter's tilt and its horizontal thrust, in MAVLink's ATTITUDE convention.

ATTITUDE gives roll, pitch and yaw (rad) of the body in NED, yaw from north clockwise, nose
down a negative pitch: the body's axes are Rz(yaw) Ry(pitch) Rx(roll) of NED's (scipy's
intrinsic "ZYX"). A multicopter thrusts along its body's -z axis; holding its altitude, the
thrust's vertical part is g, so its horizontal part is g times the axis's horizontal over its
vertical component. `showc fly` reads a drone's wind from it (ArduCopter leans into the wind
it hovers in: 15.3° of pitch in SITL's 14 m/s), the fake vehicles report their airframe's
thrust through it.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from showc.vehicle import GRAVITY_MPS2


def hover_thrust_ne(attitude_rpy_rad: np.ndarray) -> np.ndarray:
    """The horizontal specific thrust (2,) m/s², north and east, of a drone holding its
    altitude at ATTITUDE (roll, pitch, yaw); zeros when it is not upright."""
    roll, pitch, yaw = (float(x) for x in attitude_rpy_rad)
    z_north, z_east, z_down = Rotation.from_euler("ZYX", [yaw, pitch, roll]).apply([0, 0, 1])
    if not z_down > 0.1:
        return np.zeros(2)
    return -GRAVITY_MPS2 * np.array([z_north, z_east]) / z_down


def attitude_for_thrust(thrust_ned_mps2: np.ndarray, yaw_rad: float) -> tuple[float, float]:
    """(roll, pitch) rad of a body at yaw_rad whose -z axis points along a thrust (3,) NED."""
    thrust = np.asarray(thrust_ned_mps2, dtype=float)
    norm = float(np.linalg.norm(thrust))
    if not (math.isfinite(norm) and norm > 0.0):
        return 0.0, 0.0
    # the body z axis in the yawed frame (forward, right, down) is
    # (sin(pitch) cos(roll), -sin(roll), cos(pitch) cos(roll))
    forward, right, down = Rotation.from_euler("Z", yaw_rad).inv().apply(-thrust / norm)
    roll = math.asin(max(-1.0, min(1.0, -right)))
    return roll, math.atan2(forward, down)
