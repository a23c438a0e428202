"""Formation shapes: generators that turn a shape description into slot positions.

All functions return `slots_m: (m, 3)` in the formation's own frame, centred on its
origin, before the formation's scale, rotation and offset are applied.
"""

from __future__ import annotations

import numpy as np

from showc.show.artwork import Artwork, Curves, Raster, Region, lift, sample
from showc.show.schema import (
    CircleShape,
    Formation,
    GridShape,
    LineShape,
    MeshShape,
    SphereShape,
)

GOLDEN_ANGLE_RAD = np.pi * (3.0 - np.sqrt(5.0))


def grid_slots(shape: GridShape) -> np.ndarray:
    """Columns along x, rows along y (horizontal) or z (vertical), layers along the third axis."""
    cols = (np.arange(shape.columns) - (shape.columns - 1) / 2.0) * shape.spacing_m
    rows = (np.arange(shape.rows) - (shape.rows - 1) / 2.0) * shape.spacing_m
    layers = (np.arange(shape.layers) - (shape.layers - 1) / 2.0) * shape.spacing_m
    c, r, layer = np.meshgrid(cols, rows, layers, indexing="ij")
    if shape.plane == "horizontal":
        points = np.stack([c, r, layer], axis=-1)
    else:
        points = np.stack([c, layer, r], axis=-1)
    return points.reshape(-1, 3)


def circle_slots(shape: CircleShape) -> np.ndarray:
    angles = 2.0 * np.pi * np.arange(shape.count) / shape.count
    u, v = shape.radius_m * np.cos(angles), shape.radius_m * np.sin(angles)
    zeros = np.zeros_like(u)
    if shape.plane == "horizontal":
        return np.stack([u, v, zeros], axis=-1)
    return np.stack([u, zeros, v], axis=-1)


def line_slots(shape: LineShape) -> np.ndarray:
    direction = np.asarray(shape.direction, dtype=float)
    norm = np.linalg.norm(direction)
    if norm == 0.0:
        raise ValueError("line direction must not be the zero vector")
    offsets = (np.arange(shape.count) - (shape.count - 1) / 2.0) * shape.spacing_m
    return offsets[:, None] * (direction / norm)[None, :]


def sphere_slots(shape: SphereShape) -> np.ndarray:
    """Near-even points on a sphere (Fibonacci lattice): spacing about 3.5 r / sqrt(count)."""
    k = np.arange(shape.count) + 0.5
    z = 1.0 - 2.0 * k / shape.count
    radial = np.sqrt(np.clip(1.0 - z * z, 0.0, None))
    theta = GOLDEN_ANGLE_RAD * k
    unit = np.stack([radial * np.cos(theta), radial * np.sin(theta), z], axis=-1)
    return shape.radius_m * unit


def rotation_matrix(rotation_deg: float | tuple[float, float, float]) -> np.ndarray:
    """Yaw about +z, or (roll, pitch, yaw) composed as Rz(yaw) Ry(pitch) Rx(roll)."""
    if isinstance(rotation_deg, int | float):
        roll, pitch, yaw = 0.0, 0.0, float(rotation_deg)
    else:
        roll, pitch, yaw = (float(a) for a in rotation_deg)
    cr, sr = np.cos(np.radians(roll)), np.sin(np.radians(roll))
    cp, sp = np.cos(np.radians(pitch)), np.sin(np.radians(pitch))
    cy, sy = np.cos(np.radians(yaw)), np.sin(np.radians(yaw))
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    return rz @ ry @ rx


def artwork_slots(formation: Formation, art: Artwork, min_distance_m: float) -> np.ndarray:
    """`count` slots (m, 3) sampled on a formation's artwork, at least `min_distance_m` apart
    in the formation's own frame (before its scale); InfeasibleCount when they do not fit."""
    shape = formation.shape
    spec = shape.text or shape.image or shape.svg or shape.mesh
    if spec is None:
        raise ValueError(f"formation '{formation.name}' is not drawn from artwork")
    points = sample(art, spec.count, min_distance_m)
    if isinstance(art, Curves | Region | Raster) and not isinstance(spec, MeshShape):
        return lift(points, spec.plane)
    return points


def local_slots(
    formation: Formation,
    csv_points_m: np.ndarray | None = None,
    artwork: Artwork | None = None,
    artwork_spacing_m: float = 0.0,
) -> np.ndarray:
    """Slots of a formation's shape in its own frame; `csv_points_m` is the loaded CSV, if
    any; `artwork` the read artwork, sampled `artwork_spacing_m` apart (own frame)."""
    shape = formation.shape
    if artwork is not None:
        return artwork_slots(formation, artwork, artwork_spacing_m)
    if shape.grid is not None:
        return grid_slots(shape.grid)
    if shape.circle is not None:
        return circle_slots(shape.circle)
    if shape.line is not None:
        return line_slots(shape.line)
    if shape.sphere is not None:
        return sphere_slots(shape.sphere)
    if shape.points_m is not None:
        return np.asarray(shape.points_m, dtype=float).reshape(-1, 3)
    if csv_points_m is None:
        needs = "CSV points" if shape.csv is not None else "artwork read from its files"
        raise ValueError(f"formation '{formation.name}' needs its {needs}")
    return np.asarray(csv_points_m, dtype=float).reshape(-1, 3)


def place(formation: Formation, slots_m: np.ndarray) -> np.ndarray:
    """Apply the formation's scale, then rotation, then offset: show-frame slots (m, 3)."""
    rotation = rotation_matrix(formation.rotation_deg)
    return formation.scale * slots_m @ rotation.T + np.asarray(formation.offset_m, dtype=float)


def colour_rgb(colour: str | tuple[int, int, int]) -> np.ndarray:
    """An LED colour as floats in [0, 1], shape (3,)."""
    if isinstance(colour, str):
        text = colour.lstrip("#")
        return np.array([int(text[i : i + 2], 16) for i in (0, 2, 4)], dtype=float) / 255.0
    return np.asarray(colour, dtype=float) / 255.0


def min_spacing(points_m: np.ndarray) -> float:
    """Smallest distance between any two points (inf for fewer than two)."""
    if len(points_m) < 2:
        return float("inf")
    from scipy.spatial import cKDTree

    distances, _ = cKDTree(points_m).query(points_m, k=2)
    return float(distances[:, 1].min())
