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
from showc.show.artwork import SPACING_MARGIN, Artwork, InfeasibleCount
from showc.show.formations import colour_rgb, local_slots, min_spacing, place
from showc.show.lights import LightProgram, timing_problems
from showc.show.lights import program as light_program
from showc.show.schema import ARTWORK_KINDS, AUTO, Limits, Planner, ShowScript, Timeline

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
    lights: LightProgram | None = None  # None: color_rgb on every slot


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
    """Homes (n, 3) on the ground, z = 0."""
    homes = script.fleet.homes
    if homes.grid is not None:
        g = homes.grid
        cols, rows = np.meshgrid(np.arange(g.columns), np.arange(g.rows), indexing="xy")
        xy = np.stack([cols.ravel(), rows.ravel()], axis=-1) * g.spacing_m + np.asarray(g.origin_m)
    else:
        xy = np.asarray(homes.points_m, dtype=float).reshape(-1, 2)
    return np.hstack([xy, np.zeros((len(xy), 1))])


def _home_count(script: ShowScript) -> int:
    """How many homes the script gives, without building them."""
    homes = script.fleet.homes
    if homes.grid is not None:
        return homes.grid.rows * homes.grid.columns
    return len(homes.points_m or [])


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


class Problems:
    """The problems found so far, each with its field path and script line."""

    def __init__(self, locate: Locate) -> None:
        self.locate = locate
        self.found: list[Problem] = []

    def add(self, loc: Loc, message: str) -> None:
        self.found.append(Problem(field_path(loc), message, self.locate(loc)))


@dataclass(frozen=True)
class _Space:
    """Where drones may be: the altitude limits, outside every zone, inside the fence."""

    limits: Limits
    zones: tuple[CylinderZone, ...]
    fence: Fence | None

    def check(self, points: np.ndarray, loc: Loc, what: str, problems: Problems) -> None:
        """Report the first point (m, 3) below or above the limits, in a zone, outside the fence."""
        limits = self.limits
        low = points[:, 2] < limits.min_altitude_m - 1e-9
        high = points[:, 2] > limits.max_altitude_m + 1e-9
        if low.any():
            problems.add(
                loc,
                f"{what} {int(np.argmax(low))} is at z = {points[low][0, 2]:.2f} m, below "
                f"min_altitude_m {limits.min_altitude_m}",
            )
        if high.any():
            problems.add(
                loc,
                f"{what} {int(np.argmax(high))} is at z = {points[high][0, 2]:.2f} m, above "
                f"max_altitude_m {limits.max_altitude_m}",
            )
        for zone in self.zones:
            inside = zone_clearance(zone, points) < 0
            if inside.any():
                k = int(np.argmax(inside))
                problems.add(
                    loc,
                    f"{what} {k} at ({points[k, 0]:.2f}, {points[k, 1]:.2f}, {points[k, 2]:.2f}) "
                    f"lies inside no-fly zone '{zone.name}'",
                )
        if self.fence is not None:
            outside = fence_clearance(self.fence, points) < 0
            if outside.any():
                k = int(np.argmax(outside))
                problems.add(
                    loc,
                    f"{what} {k} at ({points[k, 0]:.2f}, {points[k, 1]:.2f}, {points[k, 2]:.2f}) "
                    "lies outside the geofence",
                )


# Above this many drone-steps (drones x planning steps of the whole show) a show is refused
# before anything is allocated: planning and verifying take about 165 bytes and 4.5 us per
# drone-step at peak (bench/scale.py: 10,000 drones in 100 s with 3.6 GB), so this is about
# 8 GB and four minutes.
MAX_DRONE_STEPS = 50_000_000
BYTES_PER_DRONE_STEP = 165


def show_steps(timeline: Timeline) -> list[tuple[Loc, int]]:
    """Planning steps of every part of the timeline, with the field that sets each."""
    step = timeline.step_s
    parts: list[tuple[Loc, float | str, float]] = []
    if timeline.takeoff is not None:
        parts.append((("timeline", "takeoff", "duration_s"), timeline.takeoff.duration_s, step))
    for k, key in enumerate(timeline.keyframes):
        loc: Loc = ("timeline", "keyframes", k)
        parts.append(((*loc, "transition_s"), key.transition_s, key.step_s or step))
        parts.append(((*loc, "hold_s"), key.hold_s, step))
    if timeline.landing is not None:
        landing = timeline.landing
        parts.append((("timeline", "landing", "transition_s"), landing.transition_s, step))
        parts.append((("timeline", "landing", "descent_s"), landing.descent_s, step))
    # An "auto" transition's length is found while planning (showc.plan.duration), which
    # refuses any duration past this bound itself; it counts its shortest (0) here.
    return [
        (loc, 0 if isinstance(duration, str) else round(duration / dt))
        for loc, duration, dt in parts
    ]


def _check_problem_size(script: ShowScript, problems: Problems) -> bool:
    """Refuse a show whose trajectory would not fit (drones x steps), before building it."""
    n = script.fleet.drones
    steps = show_steps(script.timeline)
    total = sum(count for _, count in steps) + 1
    if n * total <= MAX_DRONE_STEPS:
        return True
    loc, _ = max(steps, key=lambda part: part[1])
    problems.add(
        loc,
        f"the show is too large to plan: {n:,} drones x {total:,} steps = {n * total:,} "
        f"drone-steps (about {n * total * BYTES_PER_DRONE_STEP / 1e9:,.1f} GB), at most "
        f"{MAX_DRONE_STEPS:,}; this part has the most steps: shorten it, raise step_s or "
        "use fewer drones",
    )
    return False


def _zones(script: ShowScript) -> tuple[CylinderZone, ...]:
    return tuple(
        CylinderZone(
            z.name,
            np.asarray(z.center_m, dtype=float),
            z.radius_m,
            z.z_min_m if z.z_min_m is not None else -np.inf,
            z.z_max_m if z.z_max_m is not None else np.inf,
        )
        for z in script.obstacles.no_fly_zones
    )


def _checked_homes(script: ShowScript, problems: Problems) -> np.ndarray | None:
    """The homes (n, 3), or None when their number is wrong (then they are not built)."""
    n = script.fleet.drones
    count = _home_count(script)
    if count != n:
        problems.add(
            ("fleet", "homes"), f"{count} home positions for {n} drones; give one per drone"
        )
        return None
    homes = _home_points(script)
    safety = script.fleet.safety_distance_m
    grid = script.fleet.homes.grid
    spacing = grid.spacing_m if grid is not None and n > 1 else min_spacing(homes)
    if spacing < safety:
        problems.add(
            ("fleet", "homes"),
            f"homes are {spacing:.2f} m apart, less than the safety distance {safety} m",
        )
    return homes


def _checked_fence(
    script: ShowScript, homes: np.ndarray | None, problems: Problems
) -> Fence | None:
    fence = _fence(script)
    geofence = script.obstacles.geofence
    if fence is None or geofence is None:
        return fence
    if geofence.polygon_m is not None and (
        len(fence.vertices_xy_m) < 3 or not _fence_is_convex(fence)
    ):
        problems.add(("obstacles", "geofence", "polygon_m"), "the geofence polygon must be convex")
    if homes is not None and np.any(fence_clearance(fence, homes) < 0):
        problems.add(("obstacles", "geofence"), "some home positions lie outside the geofence")
    return fence


def _home_loc(script: ShowScript, k: int) -> Loc:
    if script.fleet.homes.points_m is not None:
        return ("fleet", "homes", "points_m", k)
    return ("fleet", "homes")


def _column_altitudes(script: ShowScript) -> list[tuple[Loc, str, float]]:
    """The vertical columns drones fly above their homes: (field, what, top altitude)."""
    timeline = script.timeline
    columns: list[tuple[Loc, str, float]] = []
    if timeline.takeoff is not None:
        columns.append(
            (("timeline", "takeoff", "altitude_m"), "takeoff", timeline.takeoff.altitude_m)
        )
    if timeline.landing is not None:
        altitude = timeline.landing.altitude_m or (
            timeline.takeoff.altitude_m if timeline.takeoff else None
        )
        if altitude is not None:
            loc: Loc = ("timeline", "landing")
            if timeline.landing.altitude_m is not None:
                loc = (*loc, "altitude_m")
            columns.append((loc, "landing descent", altitude))
    return columns


def _check_homes_and_columns(
    script: ShowScript, homes: np.ndarray, space: _Space, problems: Problems
) -> None:
    """No home inside a zone; every takeoff and descent column (home up to its altitude)
    clear of the zones and under the fence's ceiling. Only for a show that takes off or lands
    (otherwise it starts and ends in formation, and the homes are not flown)."""
    columns = _column_altitudes(script)
    for zone in space.zones if columns else ():
        inside = zone_clearance(zone, homes) < 0
        if inside.any():
            k = int(np.argmax(inside))
            problems.add(
                _home_loc(script, k),
                f"home of drone_{k + 1:03d} at ({homes[k, 0]:.2f}, {homes[k, 1]:.2f}) lies "
                f"inside no-fly zone '{zone.name}' ({int(inside.sum())} home(s) in all); "
                "move the homes or the zone",
            )
    for loc, what, top in columns:
        for zone in space.zones:
            if not (zone.z_min_m < top and zone.z_max_m > 0.0):
                continue
            horizontal = np.linalg.norm(homes[:, :2] - zone.center_xy_m, axis=1) - zone.radius_m
            over = (horizontal < 0) & ~(zone_clearance(zone, homes) < 0)
            if over.any():
                k = int(np.argmax(over))
                problems.add(
                    loc,
                    f"the {what} column of drone_{k + 1:03d} (straight up from its home at "
                    f"({homes[k, 0]:.2f}, {homes[k, 1]:.2f}) to {top:g} m) crosses no-fly zone "
                    f"'{zone.name}' ({int(over.sum())} column(s) in all); drones climb and "
                    "descend vertically above their homes: move the homes or the zone",
                )
        fence = space.fence
        if fence is not None and top > fence.ceiling_m:
            problems.add(
                loc,
                f"the {what} altitude {top:g} m is above the geofence ceiling {fence.ceiling_m:g} m",
            )


def _slot_count(script: ShowScript, i: int, csv_points: dict[int, np.ndarray]) -> int:
    """How many slots formation i has, without generating them."""
    shape = script.formations[i].shape
    if shape.grid is not None:
        return shape.grid.rows * shape.grid.columns * shape.grid.layers
    for counted in (shape.circle, shape.line, shape.sphere):
        if counted is not None:
            return counted.count
    if shape.points_m is not None:
        return len(shape.points_m)
    for kind in ARTWORK_KINDS:
        drawn = getattr(shape, kind)
        if drawn is not None:
            return int(drawn.count)
    return len(csv_points.get(i, ()))


def artwork_spacing(script: ShowScript) -> float:
    """How far apart slots drawn from artwork are placed (m, show frame): the safety distance
    plus SPACING_MARGIN of it, plus what the planner adds at its samples (a_max dt^2 / 4 at
    the largest step, and its solver buffer), so drones resting in them are never on the
    limit."""
    timeline = script.timeline
    steps = [timeline.step_s, *(k.step_s for k in timeline.keyframes if k.step_s is not None)]
    a_max = script.fleet.limits.max_accel_mps2
    return (
        script.fleet.safety_distance_m * (1.0 + SPACING_MARGIN)
        + a_max * max(steps) ** 2 / 4.0
        + script.planner.solver_buffer_m
    )


def _formations(
    script: ShowScript,
    csv_points: dict[int, np.ndarray],
    space: _Space,
    problems: Problems,
    artwork: dict[int, Artwork] | None = None,
    light_files: dict[Loc, np.ndarray] | None = None,
) -> dict[str, FormationTarget]:
    n = script.fleet.drones
    safety = script.fleet.safety_distance_m
    drawn = artwork or {}
    drawn_spacing = artwork_spacing(script)
    formations: dict[str, FormationTarget] = {}
    fleet_parking = np.asarray(script.fleet.parking_m or [], dtype=float).reshape(-1, 3)
    for i, spec in enumerate(script.formations):
        loc: Loc = ("formations", i)
        if spec.name in formations:
            problems.add((*loc, "name"), f"formation name '{spec.name}' is used twice")
            continue
        m = _slot_count(script, i, csv_points)
        if m > n:
            problems.add(
                (*loc, "shape"),
                f"formation '{spec.name}' has {m} slots but the fleet has only "
                f"{n} drones; remove slots or add drones",
            )
            continue
        try:
            own = local_slots(spec, csv_points.get(i), drawn.get(i), drawn_spacing / spec.scale)
            slots = place(spec, own)
        except InfeasibleCount as exc:
            kind = next(k for k in ARTWORK_KINDS if getattr(spec.shape, k) is not None)
            problems.add(
                (*loc, "shape", kind, "count"),
                f"formation '{spec.name}': {exc.count} slots do not fit at least "
                f"{drawn_spacing:.3g} m apart (the safety distance plus "
                f"{SPACING_MARGIN:.0%} and the planner's margin); the most the sampler "
                f"placed is {exc.found}: lower the count or enlarge the artwork (its size "
                "or the formation's scale)",
            )
            continue
        except ValueError as exc:
            problems.add((*loc, "shape"), str(exc))
            continue
        parking = (
            np.asarray(spec.parking_m, dtype=float).reshape(-1, 3)
            if spec.parking_m is not None
            else fleet_parking
        )
        if m < n and len(parking) < n - m:
            problems.add(
                (*loc, "parking_m"),
                f"formation '{spec.name}' has {m} slots for {n} drones: "
                f"declare at least {n - m} parking positions (fleet.parking_m or the formation's "
                f"parking_m), {len(parking)} given",
            )
        grid = spec.shape.grid
        # A grid's spacing is known (scaling and rotating keep it): no tree over its slots.
        spacing = grid.spacing_m * spec.scale if grid is not None and m > 1 else min_spacing(slots)
        if spacing < safety:
            problems.add(
                (*loc, "shape"),
                f"slots of '{spec.name}' are {spacing:.2f} m apart, less than the "
                f"safety distance {safety} m; increase spacing or scale",
            )
        space.check(slots, (*loc, "shape"), "slot", problems)
        if m < n and len(parking):
            space.check(parking, (*loc, "parking_m"), "parking position", problems)
            if min_spacing(np.vstack([slots, parking])) < safety:
                problems.add(
                    (*loc, "parking_m"),
                    "parking positions are closer than the safety distance "
                    "to slots or to each other",
                )
        program, found = light_program(spec, loc, slots, light_files or {}, script.groups, n)
        for where, message in found:
            problems.add(where, message)
        formations[spec.name] = FormationTarget(
            spec.name, slots, colour_rgb(spec.color), parking, spacing, program
        )
    return formations


def _check_multiple(duration: float | str, step: float, loc: Loc, problems: Problems) -> None:
    if isinstance(duration, str):  # "auto": chosen on the step grid
        return
    count = duration / step
    if abs(count - round(count)) > 1e-6:
        problems.add(loc, f"{duration} s is not a whole number of {step} s steps")


def _check_timeline(script: ShowScript, problems: Problems) -> None:
    """Durations in whole steps, altitudes within the limits, keyframes that can be reached."""
    timeline = script.timeline
    limits = script.fleet.limits
    names = [f.name for f in script.formations]
    if timeline.takeoff is not None:
        _check_multiple(
            timeline.takeoff.duration_s,
            timeline.step_s,
            ("timeline", "takeoff", "duration_s"),
            problems,
        )
        if not limits.min_altitude_m <= timeline.takeoff.altitude_m <= limits.max_altitude_m:
            problems.add(
                ("timeline", "takeoff", "altitude_m"),
                "takeoff altitude must lie between the fleet's min_altitude_m and max_altitude_m",
            )
    for k, key in enumerate(timeline.keyframes):
        loc: Loc = ("timeline", "keyframes", k)
        if key.formation not in names:
            problems.add(
                (*loc, "formation"),
                f"unknown formation '{key.formation}'; defined: " + ", ".join(names),
            )
        first_without_takeoff = k == 0 and timeline.takeoff is None
        seconds = 0.0 if isinstance(key.transition_s, str) else key.transition_s
        auto = key.transition_s == AUTO
        if first_without_takeoff and (auto or seconds > 0):
            problems.add(
                (*loc, "transition_s"),
                "the first keyframe has no transition without a takeoff "
                "(the show starts at rest in it); add timeline.takeoff or remove transition_s",
            )
        if not first_without_takeoff and not auto and seconds <= 0:
            problems.add(
                (*loc, "transition_s"), "a keyframe needs a transition_s > 0 to be reached"
            )
        _check_multiple(
            key.transition_s, key.step_s or timeline.step_s, (*loc, "transition_s"), problems
        )
        _check_multiple(key.hold_s, timeline.step_s, (*loc, "hold_s"), problems)
    if timeline.landing is not None:
        landing = timeline.landing
        altitude = landing.altitude_m or (timeline.takeoff.altitude_m if timeline.takeoff else None)
        if altitude is None:
            problems.add(
                ("timeline", "landing", "altitude_m"),
                "give the landing altitude (there is no takeoff to take it from)",
            )
        elif not limits.min_altitude_m <= altitude <= limits.max_altitude_m:
            problems.add(
                ("timeline", "landing", "altitude_m"),
                "landing altitude must lie between the fleet's min_altitude_m and max_altitude_m",
            )
        _check_multiple(
            landing.transition_s, timeline.step_s, ("timeline", "landing", "transition_s"), problems
        )
        _check_multiple(
            landing.descent_s, timeline.step_s, ("timeline", "landing", "descent_s"), problems
        )


def _group_weights(
    script: ShowScript, problems: Problems
) -> tuple[np.ndarray, np.ndarray, dict[str, list[int]]]:
    """Per-drone tracking and control weights (n,) and the groups' drones."""
    n = script.fleet.drones
    planner = script.planner
    tracking = np.full(n, planner.tracking_weight)
    control = np.full(n, planner.control_weight)
    seen: dict[int, str] = {}
    groups: dict[str, list[int]] = {}
    for g, group in enumerate(script.groups):
        beyond = [high for _, high in group.ranges() if high >= n]
        if beyond:
            problems.add(
                ("groups", g, "drones"),
                f"drone {beyond[0]} does not exist (drones are 0 to {n - 1})",
            )
            continue
        indices = group.indices()
        for i in indices:
            if i in seen:
                problems.add(("groups", g, "drones"), f"drone {i} is already in group '{seen[i]}'")
            seen[i] = group.name
        q = group.tracking_weight if group.tracking_weight is not None else planner.tracking_weight
        r = group.control_weight if group.control_weight is not None else planner.control_weight
        tracking[indices] = group.weight * q
        control[indices] = group.weight * r
        groups[group.name] = indices
    return tracking, control, groups


def resolve(
    script: ShowScript,
    *,
    file: Path | str,
    locate: Locate = lambda loc: None,
    csv_points: dict[int, np.ndarray] | None = None,
    artwork: dict[int, Artwork] | None = None,
    script_text: str = "",
    lines: dict[Loc, int] | None = None,
    light_files: dict[Loc, np.ndarray] | None = None,
) -> Show:
    """Check the script as a whole and build the `Show`; raises ShowScriptError listing every problem.

    The size of the problem is checked first, from the script's numbers alone: nothing
    larger than `MAX_DRONE_STEPS` (or a formation larger than the fleet) is ever built.
    """
    problems = Problems(locate)
    if not _check_problem_size(script, problems):
        raise ShowScriptError(file, problems.found)
    homes = _checked_homes(script, problems)
    zones = _zones(script)
    fence = _checked_fence(script, homes, problems)
    space = _Space(script.fleet.limits, zones, fence)
    if homes is not None:
        _check_homes_and_columns(script, homes, space, problems)
    formations = _formations(script, csv_points or {}, space, problems, artwork, light_files)
    _check_timeline(script, problems)
    for where, message in timing_problems(script):
        problems.add(where, message)
    tracking, control, groups = _group_weights(script, problems)
    if problems.found or homes is None:
        raise ShowScriptError(file, problems.found)
    info = script.show
    return Show(
        name=info.name,
        latitude_deg=info.origin.latitude_deg,
        longitude_deg=info.origin.longitude_deg,
        altitude_amsl_m=info.origin.altitude_amsl_m,
        heading_deg=info.heading_deg,
        start_time=info.start_time,
        homes_m=homes,
        limits=script.fleet.limits,
        safety_distance_m=script.fleet.safety_distance_m,
        zones=zones,
        fence=fence,
        formations=formations,
        timeline=script.timeline,
        planner=script.planner,
        tracking_weight=tracking,
        control_weight=control,
        script=script,
        script_path=Path(file),
        script_text=script_text,
        groups=groups,
        lines=dict(lines or {}),
    )
