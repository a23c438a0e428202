"""Artwork geometry and the sampler that turns it into formation slots (numpy/scipy only).

The edge (`showc.artwork_file`) reads fonts, PNG, SVG and mesh files into one of the
geometries below, in metres, centred on the formation's origin; `sample` places exactly
`count` points on it with every pair at least `min_distance_m` apart:

1. dense candidates, uniform on the artwork (by arc length on curves, by area on regions,
   pixels and surfaces, by volume inside closed meshes), from a seeded generator;
2. farthest-point selection among them: each new point is the candidate farthest from those
   already chosen, so the k-th choice's distance bounds every pair of the first k (a
   2-approximation of the best max-min spacing);
3. farthest-point optimization: each point in turn moves to the candidate farthest from
   all the others when that is farther than its own nearest neighbour, sweep after sweep:
   the smallest distance only grows, and the points spread evenly (blue noise) instead of
   crowding the artwork's borders as farthest-point selection alone does.

When `count` does not fit, the error gives the most the sampler placed (a bisection over
counts with the same steps).
The same artwork, count, distance and seed always give the same slots.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy.spatial import cKDTree

# Slots from artwork keep the safety distance plus this share (and the planner's own
# inflation, see `showc.show.model`), so that drones resting in them are never on the limit.
SPACING_MARGIN = 0.05

_MIN_CANDIDATES = 6_000
_CANDIDATES_PER_SLOT = 100
_MAX_CANDIDATES = 120_000
_MAX_TABLE = 16_000_000  # candidate-by-slot distances the optimization keeps (float32)
_SWEEP_WORK = 400_000_000  # candidate-slot visits the optimization may spend in all
_MAX_SWEEPS = 20
_PROBES = 8  # bisection steps for the most slots found when a count does not fit
_CHUNK = 4_096  # candidate points per block of a point-in-shape test


class ArtworkError(ValueError):
    """Artwork that cannot give slots (empty, zero area, not closed): the reason."""


class InfeasibleCount(ArtworkError):
    """Fewer than `count` points fit `min_distance_m` apart; `found` is the most the sampler
    found (its farthest-point prefix that keeps the distance)."""

    def __init__(self, count: int, found: int, min_distance_m: float) -> None:
        super().__init__(
            f"cannot place {count} slots at least {min_distance_m:.3g} m apart on this "
            f"artwork; the most found is {found}: lower the count or make the artwork larger"
        )
        self.count = count
        self.found = found
        self.min_distance_m = min_distance_m


@dataclass(frozen=True)
class Curves:
    """Polylines in the drawing plane: each (k, 2) metres, u right, v up (a closed one
    repeats its first point at its end)."""

    polylines: tuple[np.ndarray, ...]


@dataclass(frozen=True)
class Region:
    """Filled outlines in the drawing plane. `rings[r]` (k, 2) metres is a closed outline of
    shape `shape_of_ring[r]`; shape s covers the points whose winding number around its rings
    is odd (`evenodd[s]`) or non-zero; the region is the union of its shapes."""

    rings: tuple[np.ndarray, ...]
    shape_of_ring: np.ndarray  # (r,) int
    evenodd: np.ndarray  # (s,) bool


@dataclass(frozen=True)
class Raster:
    """Lit pixels of an image: `mask` (h, w), row 0 at the top, square pixels of
    `pixel_m` metres, centred on the image's centre."""

    mask: np.ndarray  # (h, w) bool
    pixel_m: float


@dataclass(frozen=True)
class Surface:
    """A triangle mesh's surface: triangles (t, 3, 3) metres, the formation's own frame."""

    triangles_m: np.ndarray


@dataclass(frozen=True)
class Volume:
    """The inside of a closed triangle mesh: triangles (t, 3, 3) metres."""

    triangles_m: np.ndarray


Artwork = Curves | Region | Raster | Surface | Volume
Plane = Literal["horizontal", "vertical"]


def lift(points_uv: np.ndarray, plane: Plane) -> np.ndarray:
    """Drawing-plane points (m, 2) to the formation's frame (m, 3): vertical puts v on +z
    (the x-z plane, as a vertical grid), horizontal on +y."""
    zeros = np.zeros(len(points_uv))
    if plane == "horizontal":
        return np.stack([points_uv[:, 0], points_uv[:, 1], zeros], axis=-1)
    return np.stack([points_uv[:, 0], zeros, points_uv[:, 1]], axis=-1)


def sample(art: Artwork, count: int, min_distance_m: float, seed: int = 0) -> np.ndarray:
    """Exactly `count` points on `art`, (count, 2) for drawings or (count, 3) for meshes,
    every pair at least `min_distance_m` apart; InfeasibleCount when the sampler finds
    fewer, ArtworkError when the artwork is empty."""
    rng = np.random.default_rng(seed)
    candidates = candidates_on(art, candidate_count(count), rng)
    if count == 1:
        return candidates[[_central(candidates)]]
    chosen = spread(candidates, count)
    if chosen is not None and smallest_distance(candidates[chosen]) >= min_distance_m:
        return candidates[chosen]
    raise InfeasibleCount(count, _most_found(candidates, count, min_distance_m), min_distance_m)


def candidate_count(count: int) -> int:
    """Candidates for `count` slots: 100 per slot within [6,000, 120,000], fewer when the
    optimization's candidate-by-slot table would pass _MAX_TABLE entries (at least 8 per slot)."""
    wanted = int(np.clip(_CANDIDATES_PER_SLOT * count, _MIN_CANDIDATES, _MAX_CANDIDATES))
    if wanted * count > _MAX_TABLE:
        wanted = max(_MAX_TABLE // count, 8 * count)
    return wanted


def _central(points: np.ndarray) -> int:
    """The candidate nearest the candidates' mean."""
    return int(np.argmin(np.linalg.norm(points - points.mean(axis=0), axis=1)))


def spread(candidates: np.ndarray, count: int) -> np.ndarray | None:
    """Indices (count,) of candidates spread as far apart as the sampler finds: farthest-point
    selection, then farthest-point optimization; None with fewer distinct candidates."""
    order, _ = farthest_points(candidates, count)
    if len(order) < count:
        return None
    if len(candidates) * count > _MAX_TABLE:
        return order  # too large to optimize: farthest-point alone
    sweeps = int(np.clip(_SWEEP_WORK // (len(candidates) * count), 1, _MAX_SWEEPS))
    return optimize(candidates, order, sweeps)


def _most_found(candidates: np.ndarray, count: int, min_distance_m: float) -> int:
    """The largest count below `count` that the sampler places `min_distance_m` apart: at
    least the farthest-point prefix that keeps the distance, raised by bisection over counts
    (a few probes; the optimization is not monotone in the count, so this is the most found,
    not a proven maximum)."""
    _, reach = farthest_points(candidates, count)
    low = 1 + int(np.count_nonzero(reach >= min_distance_m))  # placed by the prefix
    high = count
    for _ in range(_PROBES):
        if high - low <= 1:
            break
        middle = (low + high) // 2
        chosen = spread(candidates, middle)
        if chosen is not None and smallest_distance(candidates[chosen]) >= min_distance_m:
            low = middle
        else:
            high = middle
    return low


def farthest_points(points: np.ndarray, count: int) -> tuple[np.ndarray, np.ndarray]:
    """Greedy farthest-point order: indices (k,) with k = min(count, distinct points) and
    reach (k - 1,), the distance of each new point to those before it (non-increasing, so the
    first j + 1 points are all at least reach[j - 1] apart). Starts at the candidate farthest
    from the mean, so the order does not depend on the candidates' order."""
    start = int(np.argmax(np.linalg.norm(points - points.mean(axis=0), axis=1)))
    order = [start]
    reach: list[float] = []
    nearest = np.linalg.norm(points - points[start], axis=1)
    for _ in range(count - 1):
        j = int(np.argmax(nearest))
        if nearest[j] <= 0.0:
            break  # every candidate is already chosen
        order.append(j)
        reach.append(float(nearest[j]))
        np.minimum(nearest, np.linalg.norm(points - points[j], axis=1), out=nearest)
    return np.asarray(order), np.asarray(reach)


def smallest_distance(points: np.ndarray) -> float:
    """Smallest distance between two of `points` (inf for fewer than two)."""
    if len(points) < 2:
        return float("inf")
    distances, _ = cKDTree(points).query(points, k=2)
    return float(distances[:, 1].min())


def _two_nearest(table: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per row of `table` (r, n >= 2): column and value of its smallest and second smallest."""
    pair = np.argpartition(table, 1, axis=1)[:, :2]
    rows = np.arange(len(table))
    first, second = table[rows, pair[:, 0]], table[rows, pair[:, 1]]
    swap = second < first
    i1 = np.where(swap, pair[:, 1], pair[:, 0])
    i2 = np.where(swap, pair[:, 0], pair[:, 1])
    return i1, np.minimum(first, second), i2, np.maximum(first, second)


def optimize(candidates: np.ndarray, chosen: np.ndarray, sweeps: int) -> np.ndarray:
    """Farthest-point optimization (Schlömer, Heck and Deussen, 2011) on the candidates: each
    point in turn moves to the candidate farthest from all the others when that is farther
    than its own nearest neighbour. No pair gets closer than the smallest before, so the
    smallest distance never falls; up to `sweeps` sweeps, until none moves. Indices (n,)."""
    chosen = np.array(chosen)
    # table[c, i]: candidate c's distance to point i, float32 (n >= 2).
    table = np.linalg.norm(candidates[:, None, :] - candidates[chosen][None, :, :], axis=2).astype(
        np.float32
    )
    i1, d1, i2, d2 = _two_nearest(table)
    for _ in range(sweeps):
        moved = False
        for i in range(len(chosen)):
            free = np.where(i1 == i, d2, d1)  # distance to the nearest other point
            j = int(np.argmax(free))
            if free[j] <= free[chosen[i]] * (1.0 + 1e-6):
                continue
            moved = True
            chosen[i] = j
            column = np.linalg.norm(candidates - candidates[j], axis=1).astype(np.float32)
            table[:, i] = column
            stale = (i1 == i) | (i2 == i)
            closest = ~stale & (column < d1)
            second = ~stale & ~closest & (column < d2)
            i2[closest], d2[closest] = i1[closest], d1[closest]
            i1[closest], d1[closest] = i, column[closest]
            i2[second], d2[second] = i, column[second]
            rows = np.nonzero(stale)[0]
            if len(rows):
                i1[rows], d1[rows], i2[rows], d2[rows] = _two_nearest(table[rows])
        if not moved:
            break
    return chosen


def candidates_on(art: Artwork, wanted: int, rng: np.random.Generator) -> np.ndarray:
    """About `wanted` points spread uniformly on the artwork, (k, 2) or (k, 3)."""
    if isinstance(art, Curves):
        return _on_curves(art, wanted)
    if isinstance(art, Region):
        return _in_box(_bounds(np.vstack(art.rings)), wanted, rng, lambda p: inside_region(art, p))
    if isinstance(art, Raster):
        return _on_raster(art, wanted, rng)
    if isinstance(art, Surface):
        return _on_surface(art.triangles_m, wanted, rng)
    triangles = art.triangles_m
    return _in_box(
        _bounds(triangles.reshape(-1, 3)), wanted, rng, lambda p: inside_volume(triangles, p)
    )


def _bounds(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    if len(points) == 0:
        raise ArtworkError("the artwork draws nothing")
    return points.min(axis=0), points.max(axis=0)


def _on_curves(art: Curves, wanted: int) -> np.ndarray:
    """Points at equal arc-length steps along all the polylines together."""
    segments = [np.stack([line[:-1], line[1:]], axis=1) for line in art.polylines if len(line) >= 2]
    if not segments:
        raise ArtworkError("the artwork has no line to follow")
    seg = np.concatenate(segments)  # (s, 2, d)
    lengths = np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1)
    total = float(lengths.sum())
    if total <= 0.0:
        raise ArtworkError("the artwork's lines have no length")
    at = (np.arange(wanted) + 0.5) * total / wanted
    ends = np.cumsum(lengths)
    k = np.minimum(np.searchsorted(ends, at, side="right"), len(seg) - 1)
    within = (at - (ends[k] - lengths[k])) / np.where(lengths[k] > 0, lengths[k], 1.0)
    within = np.clip(within, 0.0, 1.0)[:, None]
    return seg[k, 0] + within * (seg[k, 1] - seg[k, 0])


def _in_box(
    bounds: tuple[np.ndarray, np.ndarray], wanted: int, rng: np.random.Generator, inside
) -> np.ndarray:
    """Uniform points of the box kept where `inside` holds, drawn in rounds until `wanted`."""
    low, high = bounds
    if np.any(high - low <= 0.0):
        raise ArtworkError("the artwork is flat: it has no area or volume to fill")
    kept: list[np.ndarray] = []
    found, drawn, batch = 0, 0, wanted
    while found < wanted and drawn < 200 * wanted:
        points = rng.uniform(low, high, size=(batch, len(low)))
        hit = points[inside(points)]
        kept.append(hit)
        found += len(hit)
        drawn += batch
        share = max(found / drawn, 1e-3)
        batch = int(min(max((wanted - found) / share * 1.2, 1_000), 10 * wanted))
    if found == 0:
        raise ArtworkError("the artwork encloses no area or volume to fill")
    return np.concatenate(kept)[:wanted]


def inside_region(art: Region, points: np.ndarray) -> np.ndarray:
    """Which of `points` (k, 2) the region covers, (k,) bool."""
    starts = np.concatenate([ring for ring in art.rings])
    ends = np.concatenate([np.roll(ring, -1, axis=0) for ring in art.rings])
    shape_of_edge = np.concatenate(
        [np.full(len(ring), s) for ring, s in zip(art.rings, art.shape_of_ring, strict=True)]
    )
    n_shapes = len(art.evenodd)
    member = np.zeros((len(starts), n_shapes))
    member[np.arange(len(starts)), shape_of_edge] = 1.0
    out = np.zeros(len(points), dtype=bool)
    for first in range(0, len(points), _CHUNK):
        p = points[first : first + _CHUNK, None, :]
        a, b = starts[None], ends[None]
        cross = (b[..., 0] - a[..., 0]) * (p[..., 1] - a[..., 1]) - (p[..., 0] - a[..., 0]) * (
            b[..., 1] - a[..., 1]
        )
        up = (a[..., 1] <= p[..., 1]) & (b[..., 1] > p[..., 1]) & (cross > 0)
        down = (b[..., 1] <= p[..., 1]) & (a[..., 1] > p[..., 1]) & (cross < 0)
        winding = np.rint((up.astype(float) - down.astype(float)) @ member).astype(int)
        covered = np.where(art.evenodd[None, :], winding % 2 == 1, winding != 0)
        out[first : first + _CHUNK] = covered.any(axis=1)
    return out


def _on_raster(art: Raster, wanted: int, rng: np.random.Generator) -> np.ndarray:
    rows, cols = np.nonzero(art.mask)
    if len(rows) == 0:
        raise ArtworkError("no pixel of the image is lit")
    h, w = art.mask.shape
    pick = rng.integers(0, len(rows), size=wanted)
    jitter = rng.uniform(0.0, 1.0, size=(wanted, 2))
    u = (cols[pick] + jitter[:, 0] - w / 2.0) * art.pixel_m
    v = (h / 2.0 - rows[pick] - jitter[:, 1]) * art.pixel_m
    return np.stack([u, v], axis=-1)


def triangle_areas(triangles_m: np.ndarray) -> np.ndarray:
    """Areas (t,) of triangles (t, 3, 3)."""
    edge1 = triangles_m[:, 1] - triangles_m[:, 0]
    edge2 = triangles_m[:, 2] - triangles_m[:, 0]
    return 0.5 * np.linalg.norm(np.cross(edge1, edge2), axis=1)


def _on_surface(triangles_m: np.ndarray, wanted: int, rng: np.random.Generator) -> np.ndarray:
    areas = triangle_areas(triangles_m)
    total = float(areas.sum())
    if len(triangles_m) == 0 or total <= 0.0:
        raise ArtworkError("the mesh has no surface area")
    pick = rng.choice(len(triangles_m), size=wanted, p=areas / total)
    r1, r2 = rng.uniform(size=(2, wanted, 1))
    root = np.sqrt(r1)
    a, b, c = (triangles_m[pick, i] for i in range(3))
    return (1.0 - root) * a + root * (1.0 - r2) * b + root * r2 * c


def inside_volume(triangles_m: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Which of `points` (k, 3) a closed mesh encloses, (k,) bool: the parity of the
    triangles met by a ray from each point towards +z. Each triangle is tested only against
    the points under its x-y bounding circle (a KD-tree query)."""
    tri = triangles_m
    xy = tri[:, :, :2]
    centre = xy.mean(axis=1)
    radius = np.linalg.norm(xy - centre[:, None], axis=2).max(axis=1)
    tree = cKDTree(points[:, :2])
    crossings = np.zeros(len(points), dtype=np.int64)
    for first in range(0, len(tri), _CHUNK):
        block = slice(first, first + _CHUNK)
        near = tree.query_ball_point(centre[block], radius[block] * (1 + 1e-9) + 1e-12)
        sizes = np.fromiter((len(n) for n in near), dtype=np.int64, count=len(near))
        if sizes.sum() == 0:
            continue
        which = np.repeat(np.arange(first, first + len(near)), sizes)
        pts = np.concatenate([np.asarray(n, dtype=np.int64) for n in near if n])
        a, b, c = (tri[which, i] for i in range(3))
        p = points[pts]
        # Barycentric coordinates of p's x-y in the projected triangle.
        det = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1])
        ok = np.abs(det) > 1e-15
        safe = np.where(ok, det, 1.0)
        s = (p[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (p[:, 1] - a[:, 1])
        s = s / safe
        t = (b[:, 0] - a[:, 0]) * (p[:, 1] - a[:, 1]) - (p[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1])
        t = t / safe
        hit = ok & (s >= 0) & (t >= 0) & (s + t < 1)
        z = a[:, 2] + s * (b[:, 2] - a[:, 2]) + t * (c[:, 2] - a[:, 2])
        hit &= z > p[:, 2]
        np.add.at(crossings, pts[hit], 1)
    return crossings % 2 == 1
