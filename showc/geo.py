"""Frame conversions at the edges: show frame <-> ENU <-> NED <-> geodetic (WGS-84, via pymap3d).

Show frame: metres, x/y/z = ENU rotated about up so that +x points at the compass bearing
`heading_deg` (clockwise from north); the default 90 makes it plain east-north-up.
ENU and NED here are local tangent frames at a geodetic origin (latitude_deg, longitude_deg,
altitude_amsl_m). Points are arrays (..., 3); every function is vectorized over leading axes.
"""

from __future__ import annotations

import math

import numpy as np
import pymap3d

Origin = tuple[float, float, float]  # (latitude_deg, longitude_deg, altitude_amsl_m)


def show_to_enu(points_m: np.ndarray, heading_deg: float) -> np.ndarray:
    """Show-frame points or vectors (..., 3) -> ENU at the show origin (..., 3)."""
    p = np.asarray(points_m, dtype=float)
    h = math.radians(heading_deg)
    east = p[..., 0] * math.sin(h) - p[..., 1] * math.cos(h)
    north = p[..., 0] * math.cos(h) + p[..., 1] * math.sin(h)
    return np.stack([east, north, p[..., 2]], axis=-1)


def enu_to_show(enu_m: np.ndarray, heading_deg: float) -> np.ndarray:
    """ENU at the show origin (..., 3) -> show frame (..., 3); inverse of `show_to_enu`."""
    e = np.asarray(enu_m, dtype=float)
    h = math.radians(heading_deg)
    x = e[..., 0] * math.sin(h) + e[..., 1] * math.cos(h)
    y = -e[..., 0] * math.cos(h) + e[..., 1] * math.sin(h)
    return np.stack([x, y, e[..., 2]], axis=-1)


def enu_to_ned(enu: np.ndarray) -> np.ndarray:
    """(east, north, up) -> (north, east, down); its own inverse up to the axis order."""
    e = np.asarray(enu, dtype=float)
    return np.stack([e[..., 1], e[..., 0], -e[..., 2]], axis=-1)


def ned_to_enu(ned: np.ndarray) -> np.ndarray:
    """(north, east, down) -> (east, north, up)."""
    n = np.asarray(ned, dtype=float)
    return np.stack([n[..., 1], n[..., 0], -n[..., 2]], axis=-1)


def show_to_geodetic(points_m: np.ndarray, origin: Origin, heading_deg: float) -> np.ndarray:
    """Show-frame points (..., 3) -> (latitude_deg, longitude_deg, altitude_amsl_m) (..., 3)."""
    enu = show_to_enu(points_m, heading_deg)
    lat, lon, alt = pymap3d.enu2geodetic(enu[..., 0], enu[..., 1], enu[..., 2], *origin)
    return np.stack([np.asarray(lat), np.asarray(lon), np.asarray(alt)], axis=-1)


def geodetic_to_show(geodetic: np.ndarray, origin: Origin, heading_deg: float) -> np.ndarray:
    """(latitude_deg, longitude_deg, altitude_amsl_m) (..., 3) -> show-frame points (..., 3)."""
    g = np.asarray(geodetic, dtype=float)
    e, n, u = pymap3d.geodetic2enu(g[..., 0], g[..., 1], g[..., 2], *origin)
    return enu_to_show(
        np.stack([np.asarray(e), np.asarray(n), np.asarray(u)], axis=-1), heading_deg
    )


def geodetic_to_ned(geodetic: np.ndarray, reference: Origin) -> np.ndarray:
    """Geodetic points (..., 3) -> NED (..., 3) at a reference point, e.g. a drone's home."""
    g = np.asarray(geodetic, dtype=float)
    n, e, d = pymap3d.geodetic2ned(g[..., 0], g[..., 1], g[..., 2], *reference)
    return np.stack([np.asarray(n), np.asarray(e), np.asarray(d)], axis=-1)


def ned_to_geodetic(ned_m: np.ndarray, reference: Origin) -> np.ndarray:
    """NED points (..., 3) at a reference point -> geodetic (..., 3)."""
    p = np.asarray(ned_m, dtype=float)
    lat, lon, alt = pymap3d.ned2geodetic(p[..., 0], p[..., 1], p[..., 2], *reference)
    return np.stack([np.asarray(lat), np.asarray(lon), np.asarray(alt)], axis=-1)


def show_to_home_ned(
    points_m: np.ndarray, origin: Origin, heading_deg: float, home: Origin
) -> np.ndarray:
    """Show-frame points (..., 3) -> NED of a drone's home (the frame MAVLink LOCAL_NED uses)."""
    return geodetic_to_ned(show_to_geodetic(points_m, origin, heading_deg), home)


def home_ned_to_show(
    ned_m: np.ndarray, origin: Origin, heading_deg: float, home: Origin
) -> np.ndarray:
    """NED of a drone's home (..., 3) -> show-frame points (..., 3)."""
    return geodetic_to_show(ned_to_geodetic(ned_m, home), origin, heading_deg)


def show_vectors_to_home_ned(
    vectors: np.ndarray, origin: Origin, heading_deg: float, home: Origin
) -> np.ndarray:
    """Show-frame vectors (velocities, accelerations) (..., 3) -> NED axes at a drone's home.

    Rotates through ECEF, so the tangent planes of origin and home may differ (they do by
    about 1.6e-7 rad per metre apart).
    """
    enu = show_to_enu(vectors, heading_deg)
    u, v, w = pymap3d.enu2uvw(enu[..., 0], enu[..., 1], enu[..., 2], origin[0], origin[1])
    e, n, up = pymap3d.uvw2enu(u, v, w, home[0], home[1])
    return enu_to_ned(np.stack([np.asarray(e), np.asarray(n), np.asarray(up)], axis=-1))


def home_ned_vectors_to_show(
    vectors_ned: np.ndarray, origin: Origin, heading_deg: float, home: Origin
) -> np.ndarray:
    """NED vectors at a drone's home (..., 3) -> show-frame vectors; inverse of the above."""
    enu = ned_to_enu(vectors_ned)
    u, v, w = pymap3d.enu2uvw(enu[..., 0], enu[..., 1], enu[..., 2], home[0], home[1])
    e, n, up = pymap3d.uvw2enu(u, v, w, origin[0], origin[1])
    return enu_to_show(
        np.stack([np.asarray(e), np.asarray(n), np.asarray(up)], axis=-1), heading_deg
    )
