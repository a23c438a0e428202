"""The resolved show: a validated script turned into arrays the planner and verifier use.

`resolve` also performs the checks that need more than one field at a time (a slot inside
a no-fly zone, a formation larger than the fleet, ...). Each problem names its field
path; the loader turns paths into line numbers.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path

import numpy as np

from showc.errors import Problem, ShowScriptError
from showc.show.formations import colour_rgb, local_slots, min_spacing, place
from showc.show.schema import Limits, Planner, ShowScript, Timeline

Loc = tuple[str | int, ...]
Locate = Callable[[Loc], int | None]


def field_path(loc: Loc) -> str:
    """('formations', 2, 'shape') -> 'formations[2].shape'"""
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


@dataclass(frozen=True)
class FormationTarget:
    name: str
    slots_m: np.ndarray  # (m, 3) show frame
    color_rgb: np.ndarray  # (3,) floats 0-1
    parking_m: np.ndarray  # (p, 3) where drones without a slot wait, lights off
    min_spacing_m: float


@dataclass(frozen=True)
class CylinderZone:
    """A vertical no-fly cylinder: drone centres stay outside it."""

    name: str
    center_xy_m: np.ndarray  # (2,)
    radius_m: float
    z_min_m: float  # -inf when it reaches the ground
    z_max_m: float  # +inf when unbounded above


@dataclass(frozen=True)
class Fence:
    """A convex geofence prism: inside when normals_xy @ p_xy <= offsets_m for every edge."""

    vertices_xy_m: np.ndarray  # (v, 2), counter-clockwise
    normals_xy: np.ndarray  # (v, 2) unit outward normals
    offsets_m: np.ndarray  # (v,)
    ceiling_m: float  # +inf when not set


@dataclass(frozen=True)
class Show:
    name: str
    latitude_deg: float
    longitude_deg: float
    altitude_amsl_m: float
    heading_deg: float  # bearing of +x, clockwise from north
    start_time: datetime | None
    homes_m: np.ndarray  # (n, 3) on the ground, z = 0
    limits: Limits
    safety_distance_m: float
    zones: tuple[CylinderZone, ...]
    fence: Fence | None
    formations: dict[str, FormationTarget]
    timeline: Timeline
    planner: Planner
    tracking_weight: np.ndarray  # (n,) alpha_m * Q_i
    control_weight: np.ndarray  # (n,) alpha_m * R_i
    script: ShowScript
    script_path: Path | None = None
    script_text: str = ""
    groups: dict[str, list[int]] = field(default_factory=dict)
    lines: dict[Loc, int] = field(
        default_factory=dict
    )  # script line of each field path, for errors

    def locate(self, loc: Loc) -> int | None:
        probe = tuple(loc)
        while probe:
            if probe in self.lines:
                return self.lines[probe]
            probe = probe[:-1]
        return None

    @property
    def n_drones(self) -> int:
        return int(self.homes_m.shape[0])


def _home_points(script: ShowScript) -> np.ndarray:
    homes = script.fleet.homes
    if homes.grid is not None:
        g = homes.grid
        cols, rows = np.meshgrid(np.arange(g.columns), np.arange(g.rows), indexing="xy")
        xy = np.stack([cols.ravel(), rows.ravel()], axis=-1) * g.spacing_m + np.asarray(g.origin_m)
    else:
        xy = np.asarray(homes.points_m, dtype=float).reshape(-1, 2)
    return np.hstack([xy, np.zeros((len(xy), 1))])


def _fence(script: ShowScript) -> Fence | None:
    spec = script.obstacles.geofence
    if spec is None:
        return None
    if spec.box_m is not None:
        (x0, y0), (x1, y1) = spec.box_m.min_m, spec.box_m.max_m
        vertices = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)
    elif spec.polygon_m is not None:
        vertices = np.asarray(spec.polygon_m, dtype=float)
        # Drop repeated vertices (a polygon closed by repeating its first point): a zero-length
        # edge has no normal.
        distinct = np.linalg.norm(vertices - np.roll(vertices, -1, axis=0), axis=1) > 1e-9
        vertices = vertices[distinct]
        signed_area = 0.5 * np.sum(
            vertices[:, 0] * np.roll(vertices[:, 1], -1)
            - np.roll(vertices[:, 0], -1) * vertices[:, 1]
        )
        if signed_area < 0:
            vertices = vertices[::-1]
    else:
        vertices = np.empty((0, 2))
    ceiling = spec.ceiling_m if spec.ceiling_m is not None else float("inf")
    return fence_from_vertices(vertices, ceiling)


def fence_from_vertices(vertices_xy_m: np.ndarray, ceiling_m: float) -> Fence:
    """The fence of a counter-clockwise convex polygon (v, 2) and a ceiling (+inf for none)."""
    edges = np.roll(vertices_xy_m, -1, axis=0) - vertices_xy_m
    normals = np.stack([edges[:, 1], -edges[:, 0]], axis=-1)
    lengths = np.linalg.norm(normals, axis=1)
    normals = normals / np.where(lengths > 0, lengths, 1.0)[:, None]
    offsets = np.einsum("ij,ij->i", normals, vertices_xy_m)
    return Fence(vertices_xy_m, normals, offsets, ceiling_m)


def _fence_is_convex(fence: Fence) -> bool:
    v = fence.vertices_xy_m
    edges = np.roll(v, -1, axis=0) - v
    cross = edges[:, 0] * np.roll(edges[:, 1], -1) - edges[:, 1] * np.roll(edges[:, 0], -1)
    return bool(np.all(cross >= -1e-9) and np.any(cross > 0))


def zone_clearance(zone: CylinderZone, points_m: np.ndarray) -> np.ndarray:
    """Horizontal distance outside the cylinder (negative inside), +inf above or below it."""
    horizontal = np.linalg.norm(points_m[:, :2] - zone.center_xy_m, axis=1) - zone.radius_m
    outside_z = (points_m[:, 2] > zone.z_max_m) | (points_m[:, 2] < zone.z_min_m)
    return np.where(outside_z, np.inf, horizontal)


def fence_clearance(fence: Fence, points_m: np.ndarray) -> np.ndarray:
    """Distance inside the fence (negative outside), the ceiling included."""
    if len(fence.offsets_m):
        sides = (fence.offsets_m[None, :] - points_m[:, :2] @ fence.normals_xy.T).min(axis=1)
    else:
        sides = np.full(len(points_m), np.inf)
    return np.minimum(sides, fence.ceiling_m - points_m[:, 2])


def resolve(
    script: ShowScript,
    *,
    file: Path | str,
    locate: Locate = lambda loc: None,
    csv_points: dict[int, np.ndarray] | None = None,
    script_text: str = "",
    lines: dict[Loc, int] | None = None,
) -> Show:
    """Check the script as a whole and build the `Show`; raises ShowScriptError listing every problem."""
    problems: list[Problem] = []

    def problem(loc: Loc, message: str) -> None:
        problems.append(Problem(field_path(loc), message, locate(loc)))

    n = script.fleet.drones
    limits = script.fleet.limits
    safety = script.fleet.safety_distance_m
    homes = _home_points(script)
    if len(homes) != n:
        problem(
            ("fleet", "homes"), f"{len(homes)} home positions for {n} drones; give one per drone"
        )
    elif min_spacing(homes) < safety:
        problem(
            ("fleet", "homes"),
            f"homes are {min_spacing(homes):.2f} m apart, less than the safety distance {safety} m",
        )

    zones = tuple(
        CylinderZone(
            z.name,
            np.asarray(z.center_m, dtype=float),
            z.radius_m,
            z.z_min_m if z.z_min_m is not None else -np.inf,
            z.z_max_m if z.z_max_m is not None else np.inf,
        )
        for z in script.obstacles.no_fly_zones
    )
    fence = _fence(script)
    if (
        fence is not None
        and script.obstacles.geofence is not None
        and script.obstacles.geofence.polygon_m is not None
        and (len(fence.vertices_xy_m) < 3 or not _fence_is_convex(fence))
    ):
        problem(("obstacles", "geofence", "polygon_m"), "the geofence polygon must be convex")
    if fence is not None and len(homes) == n and np.any(fence_clearance(fence, homes) < 0):
        problem(("obstacles", "geofence"), "some home positions lie outside the geofence")

    def check_points(points: np.ndarray, loc: Loc, what: str) -> None:
        low = points[:, 2] < limits.min_altitude_m - 1e-9
        high = points[:, 2] > limits.max_altitude_m + 1e-9
        if low.any():
            problem(
                loc,
                f"{what} {int(np.argmax(low))} is at z = {points[low][0, 2]:.2f} m, below "
                f"min_altitude_m {limits.min_altitude_m}",
            )
        if high.any():
            problem(
                loc,
                f"{what} {int(np.argmax(high))} is at z = {points[high][0, 2]:.2f} m, above "
                f"max_altitude_m {limits.max_altitude_m}",
            )
        for zone in zones:
            inside = zone_clearance(zone, points) < 0
            if inside.any():
                k = int(np.argmax(inside))
                problem(
                    loc,
                    f"{what} {k} at ({points[k, 0]:.2f}, {points[k, 1]:.2f}, {points[k, 2]:.2f}) "
                    f"lies inside no-fly zone '{zone.name}'",
                )
        if fence is not None:
            outside = fence_clearance(fence, points) < 0
            if outside.any():
                k = int(np.argmax(outside))
                problem(
                    loc,
                    f"{what} {k} at ({points[k, 0]:.2f}, {points[k, 1]:.2f}, {points[k, 2]:.2f}) "
                    "lies outside the geofence",
                )

    formations: dict[str, FormationTarget] = {}
    fleet_parking = np.asarray(script.fleet.parking_m or [], dtype=float).reshape(-1, 3)
    for i, spec in enumerate(script.formations):
        loc: Loc = ("formations", i)
        if spec.name in formations:
            problem((*loc, "name"), f"formation name '{spec.name}' is used twice")
            continue
        try:
            slots = place(spec, local_slots(spec, (csv_points or {}).get(i)))
        except ValueError as exc:
            problem((*loc, "shape"), str(exc))
            continue
        m = len(slots)
        parking = (
            np.asarray(spec.parking_m, dtype=float).reshape(-1, 3)
            if spec.parking_m is not None
            else fleet_parking
        )
        spacing = min_spacing(slots)
        if m > n:
            problem(
                (*loc, "shape"),
                f"formation '{spec.name}' has {m} slots but the fleet has only "
                f"{n} drones; remove slots or add drones",
            )
        elif m < n and len(parking) < n - m:
            problem(
                (*loc, "parking_m"),
                f"formation '{spec.name}' has {m} slots for {n} drones: "
                f"declare at least {n - m} parking positions (fleet.parking_m or the formation's "
                f"parking_m), {len(parking)} given",
            )
        if spacing < safety:
            problem(
                (*loc, "shape"),
                f"slots of '{spec.name}' are {spacing:.2f} m apart, less than the "
                f"safety distance {safety} m; increase spacing or scale",
            )
        check_points(slots, (*loc, "shape"), "slot")
        if m < n and len(parking):
            check_points(parking, (*loc, "parking_m"), "parking position")
            all_points = np.vstack([slots, parking])
            if min_spacing(all_points) < safety:
                problem(
                    (*loc, "parking_m"),
                    "parking positions are closer than the safety distance "
                    "to slots or to each other",
                )
        formations[spec.name] = FormationTarget(
            spec.name, slots, colour_rgb(spec.color), parking, spacing
        )

    timeline = script.timeline

    def check_multiple(duration: float, step: float, loc: Loc) -> None:
        count = duration / step
        if abs(count - round(count)) > 1e-6:
            problem(loc, f"{duration} s is not a whole number of {step} s steps")

    if timeline.takeoff is not None:
        check_multiple(
            timeline.takeoff.duration_s, timeline.step_s, ("timeline", "takeoff", "duration_s")
        )
        if not limits.min_altitude_m <= timeline.takeoff.altitude_m <= limits.max_altitude_m:
            problem(
                ("timeline", "takeoff", "altitude_m"),
                "takeoff altitude must lie between the fleet's min_altitude_m and max_altitude_m",
            )
    for k, key in enumerate(timeline.keyframes):
        loc = ("timeline", "keyframes", k)
        if key.formation not in formations and all(
            f.name != key.formation for f in script.formations
        ):
            problem(
                (*loc, "formation"),
                f"unknown formation '{key.formation}'; defined: "
                + ", ".join(f.name for f in script.formations),
            )
        step = key.step_s or timeline.step_s
        first_without_takeoff = k == 0 and timeline.takeoff is None
        if first_without_takeoff and key.transition_s > 0:
            problem(
                (*loc, "transition_s"),
                "the first keyframe has no transition without a takeoff "
                "(the show starts at rest in it); add timeline.takeoff or remove transition_s",
            )
        if not first_without_takeoff and key.transition_s <= 0:
            problem((*loc, "transition_s"), "a keyframe needs a transition_s > 0 to be reached")
        check_multiple(key.transition_s, step, (*loc, "transition_s"))
        check_multiple(key.hold_s, timeline.step_s, (*loc, "hold_s"))
    if timeline.landing is not None:
        landing = timeline.landing
        altitude = landing.altitude_m or (timeline.takeoff.altitude_m if timeline.takeoff else None)
        if altitude is None:
            problem(
                ("timeline", "landing", "altitude_m"),
                "give the landing altitude (there is no takeoff to take it from)",
            )
        elif not limits.min_altitude_m <= altitude <= limits.max_altitude_m:
            problem(
                ("timeline", "landing", "altitude_m"),
                "landing altitude must lie between the fleet's min_altitude_m and max_altitude_m",
            )
        check_multiple(
            landing.transition_s, timeline.step_s, ("timeline", "landing", "transition_s")
        )
        check_multiple(landing.descent_s, timeline.step_s, ("timeline", "landing", "descent_s"))

    planner = script.planner
    tracking = np.full(n, planner.tracking_weight)
    control = np.full(n, planner.control_weight)
    seen: dict[int, str] = {}
    groups: dict[str, list[int]] = {}
    for g, group in enumerate(script.groups):
        indices = group.indices()
        bad = [i for i in indices if i >= n]
        if bad:
            problem(
                ("groups", g, "drones"), f"drone {bad[0]} does not exist (drones are 0 to {n - 1})"
            )
            continue
        for i in indices:
            if i in seen:
                problem(("groups", g, "drones"), f"drone {i} is already in group '{seen[i]}'")
            seen[i] = group.name
        q = group.tracking_weight if group.tracking_weight is not None else planner.tracking_weight
        r = group.control_weight if group.control_weight is not None else planner.control_weight
        tracking[indices] = group.weight * q
        control[indices] = group.weight * r
        groups[group.name] = indices

    if problems:
        raise ShowScriptError(file, problems)
    info = script.show
    return Show(
        name=info.name,
        latitude_deg=info.origin.latitude_deg,
        longitude_deg=info.origin.longitude_deg,
        altitude_amsl_m=info.origin.altitude_amsl_m,
        heading_deg=info.heading_deg,
        start_time=info.start_time,
        homes_m=homes,
        limits=limits,
        safety_distance_m=safety,
        zones=zones,
        fence=fence,
        formations=formations,
        timeline=timeline,
        planner=planner,
        tracking_weight=tracking,
        control_weight=control,
        script=script,
        script_path=Path(file),
        script_text=script_text,
        groups=groups,
        lines=dict(lines or {}),
    )
