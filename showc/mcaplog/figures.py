"""/verify: the plan's safety figures at each tick of the log.

The compile's verifier checks continuous time; these are the values at the log's ticks, from
the same geometry (`showc.show.model.zone_clearance` and `fence_clearance`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from showc.flown import min_separation
from showc.mcaplog.logfile import TIMESTAMP_SCHEMA, json_stamp
from showc.show.model import CylinderZone, Fence, fence_clearance, zone_clearance

VERIFY_SCHEMA: dict[str, Any] = {
    "title": "showc.VerifyTick",
    "description": "Safety figures of the plan at this instant (the compile's verifier checks "
    "continuous time; these are the values at the log's ticks).",
    "type": "object",
    "properties": {
        "timestamp": TIMESTAMP_SCHEMA,
        "t_s": {"type": "number"},
        "min_separation_m": {"type": ["number", "null"]},
        "closest_pair": {"type": "array", "items": {"type": "string"}},
        "min_zone_clearance_m": {"type": ["number", "null"]},
        "min_fence_clearance_m": {"type": ["number", "null"]},
        "max_altitude_m": {"type": "number"},
        "max_speed_mps": {"type": "number"},
        "violations": {"type": "array", "items": {"type": "string"}},
    },
    "required": ["timestamp", "t_s", "violations"],
}


@dataclass(frozen=True)
class Obstacles:
    """What the drones must keep out of (no-fly cylinders) and inside of (the geofence)."""

    zones: tuple[CylinderZone, ...]
    fence: Fence | None


@dataclass(frozen=True)
class TickFigures:
    """Safety figures of the plan at each tick of a block: (T,) each, pairs (T, 2)."""

    separation_m: np.ndarray
    pairs: np.ndarray  # drone indices of the closest pair, (-1, -1) with fewer than two
    zone_m: np.ndarray
    fence_m: np.ndarray
    top_m: np.ndarray
    speed_mps: np.ndarray


def _per_tick(clearance: np.ndarray, positions_m: np.ndarray) -> np.ndarray:
    """The smallest of each tick's clearances (T*n,) -> (T,)."""
    return clearance.reshape(positions_m.shape[:2]).min(axis=1)


def tick_figures(
    obstacles: Obstacles, positions_m: np.ndarray, velocities_mps: np.ndarray
) -> TickFigures:
    """The figures of ticks whose states are positions, velocities (T, n, 3)."""
    separation, pairs = min_separation(positions_m)
    points = positions_m.reshape(-1, 3)
    zone = np.full(positions_m.shape[0], np.inf)
    for z in obstacles.zones:
        zone = np.minimum(zone, _per_tick(zone_clearance(z, points), positions_m))
    fence = (
        np.full(positions_m.shape[0], np.inf)
        if obstacles.fence is None
        else _per_tick(fence_clearance(obstacles.fence, points), positions_m)
    )
    return TickFigures(
        separation,
        pairs,
        zone,
        fence,
        positions_m[..., 2].max(axis=1),
        np.linalg.norm(velocities_mps, axis=2).max(axis=1),
    )


def _finite_or_none(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def verify_message(
    t_s: float,
    ns: int,
    figures: TickFigures,
    row: int,
    names: list[str],
    safety_distance_m: float,
    max_altitude_m: float,
) -> dict[str, Any]:
    """The /verify message of one tick (row `row` of its block's figures)."""
    separation, zone, fence = (
        float(figures.separation_m[row]),
        float(figures.zone_m[row]),
        float(figures.fence_m[row]),
    )
    top = float(figures.top_m[row])
    pair = figures.pairs[row]
    violations = []
    if separation < safety_distance_m - 1e-6:
        violations.append(
            f"{names[pair[0]]} and {names[pair[1]]} are {separation:.3f} m "
            f"apart, less than the safety distance {safety_distance_m} m"
        )
    if zone < 0:
        violations.append(f"a drone is {-zone:.3f} m inside a no-fly zone")
    if fence < 0:
        violations.append(f"a drone is {-fence:.3f} m outside the geofence")
    if top > max_altitude_m + 1e-6:
        violations.append(f"a drone is at {top:.3f} m, above max_altitude_m {max_altitude_m}")
    return {
        "timestamp": json_stamp(ns),
        "t_s": t_s,
        "min_separation_m": _finite_or_none(separation),
        "closest_pair": [names[pair[0]], names[pair[1]]] if pair[0] >= 0 else [],
        "min_zone_clearance_m": _finite_or_none(zone),
        "min_fence_clearance_m": _finite_or_none(fence),
        "max_altitude_m": top,
        "max_speed_mps": float(figures.speed_mps[row]),
        "violations": violations,
    }
