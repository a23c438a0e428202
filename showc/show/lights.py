"""Light programs: the LED colour of every drone at every sample, from a formation's `lights`.

numpy (and scipy's KD-tree) only; the images and CSV files a program names are read at the
edge (`showc.script_file`) and arrive here as arrays. A program is resolved per formation and
per slot (`program`, a `LightProgram`); once the assignment is known the plan turns it into
per-drone settings (`drone_looks`) and evaluates them at the samples of the transition into
the formation and of its hold (`evaluate`). Colours are floats 0-1.

Timing, per drone, with t the time since the start of the transition into the formation and T
that transition's duration:
  fade   w(t) = clip((t - t0) / d, 0, 1), t0 = start_s (+ T during the hold), d = duration_s
         (the whole transition when no fade is given); colour = (1 - w) previous + w own
  strobe own colour where mod(t - T - phase_s, period_s) < duty * period_s, off elsewhere
A drone without a slot (parked) fades to off with the formation's fade.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from showc.show.formations import colour_rgb, rotation_matrix
from showc.show.schema import (
    Fade,
    Formation,
    Group,
    Light,
    ShowScript,
    Strobe,
    Timeline,
    index_ranges,
)

Loc = tuple[str | int, ...]
LightProblems = list[tuple[Loc, str]]  # (field path, message), located by the caller

_EPS_S = 1e-9  # sample times are sums of steps: compare them with this slack


@dataclass(frozen=True)
class Look:
    """Light settings of k slots (or drones): one entry per slot."""

    rgb: np.ndarray  # (k, 3) floats 0-1, the colour shown once faded in (when on)
    fade_in_hold: np.ndarray  # (k,) bool: the fade starts in the hold, not in the transition
    fade_start_s: np.ndarray  # (k,) seconds into the transition (or the hold)
    fade_duration_s: np.ndarray  # (k,) seconds; NaN: the whole transition
    strobe_period_s: np.ndarray  # (k,) seconds; 0: no strobe
    strobe_on_s: np.ndarray  # (k,) seconds on in each period
    strobe_phase_s: np.ndarray  # (k,) seconds after the hold's start that a period starts

    def take(self, index: np.ndarray) -> Look:
        return Look(*(getattr(self, name)[index] for name in _FIELDS))

    def where(self, mask: np.ndarray, other: Look) -> Look:
        """Entries of `other` where mask (k,) holds, of self elsewhere."""
        picked = []
        for name in _FIELDS:
            mine, theirs = getattr(self, name), getattr(other, name)
            shaped = mask.reshape(mask.shape + (1,) * (mine.ndim - 1))
            picked.append(np.where(shaped, theirs, mine))
        return Look(*picked)


_FIELDS = (
    "rgb",
    "fade_in_hold",
    "fade_start_s",
    "fade_duration_s",
    "strobe_period_s",
    "strobe_on_s",
    "strobe_phase_s",
)


def look(rgb: np.ndarray, fade: Fade | None, strobe: Strobe | None) -> Look:
    """The settings of len(rgb) slots that share one fade and one strobe."""
    k = len(rgb)
    full = np.full
    return Look(
        np.asarray(rgb, dtype=float).reshape(k, 3),
        full(k, fade is not None and fade.during == "hold"),
        full(k, fade.start_s if fade is not None else 0.0),
        full(k, fade.duration_s if fade is not None else np.nan),
        full(k, strobe.period_s if strobe is not None else 0.0),
        full(k, strobe.duty * strobe.period_s if strobe is not None else 0.0),
        full(k, strobe.phase_s if strobe is not None else 0.0),
    )


@dataclass(frozen=True)
class LightProgram:
    """A formation's lights, per slot, and the group parts that follow drones."""

    slots: Look  # (m,) the formation's program with its slot parts applied
    groups: tuple[tuple[np.ndarray, Look], ...]  # (drone indices, per-slot Look), in order
    parked: Look  # (1,) off, with the formation's fade


def solid(rgb: np.ndarray, m: int) -> LightProgram:
    """One colour on every one of m slots, faded in over the whole transition."""
    return LightProgram(
        look(np.tile(rgb, (m, 1)), None, None), (), look(np.zeros((1, 3)), None, None)
    )


def slot_indices(goals_m: np.ndarray, in_slot: np.ndarray, slots_m: np.ndarray) -> np.ndarray:
    """The slot (n,) each drone was assigned to, -1 when parked: goals_m (n, 3) are the
    assignment's targets, exactly the slots' positions for drones in a slot."""
    from scipy.spatial import cKDTree

    slot_of = np.full(len(goals_m), -1, dtype=np.int64)
    if in_slot.any():
        _, nearest = cKDTree(slots_m).query(goals_m[in_slot])
        slot_of[in_slot] = nearest
    return slot_of


def drone_looks(program: LightProgram, slot_of: np.ndarray) -> Look:
    """Per-drone settings (n,) for drones in slots slot_of (n,) (-1: parked): each drone takes
    its slot's program, a group part's where its drone is in that group, off when parked."""
    n = len(slot_of)
    parked = slot_of < 0
    index = np.where(parked, 0, slot_of)
    out = program.slots.take(index)
    for drones, part in program.groups:
        member = np.zeros(n, dtype=bool)
        member[drones] = True
        out = out.where(member & ~parked, part.take(index))
    return out.where(parked, program.parked.take(np.zeros(n, dtype=np.int64)))


def evaluate(
    drones: Look, previous_rgb: np.ndarray, transition_s: float, times_s: np.ndarray
) -> np.ndarray:
    """Colours (n, K, 3) at times_s (K,) since the start of the transition into a formation
    of transition_s, from each drone's previous colour previous_rgb (n, 3)."""
    t = np.asarray(times_s, dtype=float)[None, :]
    start = (drones.fade_start_s + np.where(drones.fade_in_hold, transition_s, 0.0))[:, None]
    duration = np.where(np.isnan(drones.fade_duration_s), transition_s, drones.fade_duration_s)
    duration = duration[:, None]
    ramp = np.clip((t - start) / np.where(duration > 0, duration, 1.0), 0.0, 1.0)
    weight = np.where(duration > 0, ramp, (t >= start - _EPS_S).astype(float))[..., None]
    own = np.broadcast_to(drones.rgb[:, None, :], (len(drones.rgb), t.shape[1], 3))
    strobing = drones.strobe_period_s > 0
    if strobing.any():
        period = np.where(strobing, drones.strobe_period_s, 1.0)[:, None]
        phase = np.mod(t - transition_s - drones.strobe_phase_s[:, None] + _EPS_S, period)
        lit = ~strobing[:, None] | (phase < drones.strobe_on_s[:, None] - _EPS_S)
        own = own * lit[..., None]
    previous = previous_rgb[:, None, :]
    colours = own - previous  # one (n, K, 3) array, updated in place
    colours *= weight
    colours += previous
    return colours


# --- Resolution: the script's `lights` -> a LightProgram ----------------------------------------


def formation_frame(spec: Formation, slots_m: np.ndarray) -> np.ndarray:
    """Slots (m, 3) in the formation's own frame: its offset, rotation and scale undone."""
    rotation = rotation_matrix(spec.rotation_deg)
    return (slots_m - np.asarray(spec.offset_m, dtype=float)) / spec.scale @ rotation


def _axis(axis: str | tuple[float, float, float]) -> np.ndarray | None:
    if isinstance(axis, str):
        return np.eye(3)["xyz".index(axis)]
    vector = np.asarray(axis, dtype=float)
    norm = float(np.linalg.norm(vector))
    return vector / norm if norm > 0 else None


def _blend(start: np.ndarray, end: np.ndarray, weight: np.ndarray) -> np.ndarray:
    return (1.0 - weight[:, None]) * start[None, :] + weight[:, None] * end[None, :]


def image_colours(image_rgb: np.ndarray, local_m: np.ndarray, plane: str) -> np.ndarray:
    """Colours (m, 3) of the pixels the slots fall on: image_rgb (h, w, 3), row 0 at the top;
    the slots' bounding box in `plane` ("xy", "xz", "yz") maps onto the corner pixels' centres,
    the first axis to the columns, the second (upwards) to the rows."""
    h, w = image_rgb.shape[:2]
    u, v = (local_m[:, "xyz".index(c)] for c in plane)

    def scaled(values: np.ndarray, size: int) -> np.ndarray:
        low, high = float(values.min()), float(values.max())
        unit = (values - low) / (high - low) if high > low else np.full(len(values), 0.5)
        return np.rint(unit * (size - 1)).astype(np.int64)

    return image_rgb[h - 1 - scaled(v, h), scaled(u, w)]


def _source_rgb(
    light: Light,
    loc: Loc,
    local_m: np.ndarray,
    files: dict[Loc, np.ndarray],
    problems: LightProblems,
) -> np.ndarray | None:
    """Slot colours (m, 3) of the light's colour source; None (and a problem) when unusable."""
    m = len(local_m)
    if light.color is not None:
        return np.tile(colour_rgb(light.color), (m, 1))
    if light.gradient is not None:
        g = light.gradient
        unit = _axis(g.axis)
        if unit is None:
            problems.append(((*loc, "gradient", "axis"), "the axis must not be the zero vector"))
            return None
        along = local_m @ unit
        span = float(along.max() - along.min())
        weight = (along - along.min()) / span if span > 0 else np.zeros(m)
        return _blend(colour_rgb(g.start), colour_rgb(g.end), weight)
    if light.radial is not None:
        r = light.radial
        centre = np.asarray(r.center_m, dtype=float) if r.center_m else local_m.mean(axis=0)
        distance = np.linalg.norm(local_m - centre, axis=1)
        radius = r.radius_m if r.radius_m is not None else float(distance.max())
        weight = np.clip(distance / radius, 0.0, 1.0) if radius > 0 else np.zeros(m)
        return _blend(colour_rgb(r.start), colour_rgb(r.end), weight)
    key: Loc = (*loc, "image", "png") if light.image is not None else (*loc, "csv")
    if key not in files:
        problems.append((key, "the file was not read (load the script with load_show)"))
        return None
    if light.image is not None:
        return image_colours(files[key], local_m, light.image.plane)
    if light.csv is not None:
        rows = files[key]
        if len(rows) != m:
            problems.append(
                (
                    (*loc, "csv"),
                    f"'{light.csv}' has {len(rows)} colours for {m} slots; give one per slot",
                )
            )
            return None
        return rows
    raise ValueError("a light without a colour source")  # callers check source() first


def _group_drones(groups: list[Group], n: int) -> dict[str, np.ndarray]:
    """Each group's drones below n (the ones beyond are reported with the groups)."""
    return {
        g.name: np.asarray(
            [i for low, high in g.ranges() for i in range(low, min(high, n - 1) + 1)],
            dtype=np.int64,
        )
        for g in groups
    }


def program(
    spec: Formation,
    loc: Loc,
    slots_m: np.ndarray,
    files: dict[Loc, np.ndarray],
    groups: list[Group],
    n: int,
) -> tuple[LightProgram, LightProblems]:
    """The program of formation `spec` at field `loc` over its show-frame slots (m, 3); the
    problems found, each with its field path."""
    m = len(slots_m)
    lights = spec.lights
    if lights is None:
        return solid(colour_rgb(spec.color), m), []
    problems: LightProblems = []
    base_loc: Loc = (*loc, "lights")
    if "color" in spec.model_fields_set and lights.source() is not None:
        problems.append(
            ((*loc, "color"), f"give the colour once: color or lights.{lights.source()}, not both")
        )
    local = formation_frame(spec, slots_m)
    base = (
        _source_rgb(lights, base_loc, local, files, problems)
        if lights.source() is not None
        else np.tile(colour_rgb(spec.color), (m, 1))
    )
    base_rgb = base if base is not None else np.zeros((m, 3))
    slots = look(base_rgb, lights.fade, lights.strobe)
    group_parts: list[tuple[np.ndarray, Look]] = []
    drones_of = _group_drones(groups, n)
    for j, part in enumerate(lights.parts):
        part_loc: Loc = (*base_loc, "parts", j)
        rgb = base_rgb
        if part.source() is not None:
            own = _source_rgb(part, part_loc, local, files, problems)
            rgb = own if own is not None else base_rgb
        settings = look(rgb, part.fade or lights.fade, part.strobe or lights.strobe)
        if part.slots is not None:
            ranges = index_ranges(part.slots)
            beyond = [high for _, high in ranges if high >= m]
            if beyond:
                problems.append(
                    (
                        (*part_loc, "slots"),
                        f"slot {beyond[0]} does not exist: '{spec.name}' has {m} slots (0 to {m - 1})",
                    )
                )
                continue
            chosen = np.zeros(m, dtype=bool)
            for low, high in ranges:
                chosen[low : high + 1] = True
            slots = slots.where(chosen, settings)
        elif part.group not in drones_of:
            defined = ", ".join(drones_of) or "none"
            problems.append(
                ((*part_loc, "group"), f"unknown group '{part.group}'; defined: {defined}")
            )
        else:
            group_parts.append((drones_of[str(part.group)], settings))
    return LightProgram(
        slots, tuple(group_parts), look(np.zeros((1, 3)), lights.fade, None)
    ), problems


# --- Timing: fades that fit their transition or hold, strobes in whole samples ---------------


def _whole_steps(value_s: float, step_s: float) -> bool:
    count = value_s / step_s
    return abs(count - round(count)) <= 1e-6


def _strobe_problems(strobe: Strobe, loc: Loc, steps: list[float]) -> LightProblems:
    timing = (
        ("period_s", strobe.period_s, 1),
        ("on-time (duty x period_s)", strobe.duty * strobe.period_s, 1),
        ("off-time", (1.0 - strobe.duty) * strobe.period_s, 1),
        ("phase_s", strobe.phase_s, 0),
    )
    for step in sorted(set(steps)):
        for what, value, least in timing:
            if value < least * step - _EPS_S or not _whole_steps(value, step):
                at_least = " (at least one)" if least else ""
                message = (
                    f"the strobe's {what} {value:g} s is not a whole number{at_least} of the "
                    f"{step:g} s planning steps it is shown at; colours change only at samples"
                )
                return [((*loc, "strobe"), message)]
    return []


def timing_problems(script: ShowScript) -> LightProblems:
    """Every fade that does not fit the transition or hold it happens in, and every strobe
    whose timing is not a whole number of the planning steps it is shown at, for each keyframe
    that shows the formation."""
    formations = {f.name: (i, f) for i, f in enumerate(script.formations)}
    problems: LightProblems = []
    timeline: Timeline = script.timeline
    for k, key in enumerate(timeline.keyframes):
        if key.formation not in formations:
            continue  # reported with the timeline
        i, spec = formations[key.formation]
        if spec.lights is None:
            continue
        first_without_takeoff = k == 0 and timeline.takeoff is None
        transition_s = 0.0 if first_without_takeoff else key.transition_s
        if not isinstance(transition_s, int | float):
            # A duration the planner chooses: a fade longer than it goes on into the hold.
            transition_s = float("inf")
        steps = [timeline.step_s] if key.hold_s > 0 else []
        if transition_s > 0:
            steps.append(key.step_s or timeline.step_s)
        base: Loc = ("formations", i, "lights")
        lights: list[tuple[Light, Loc]] = [(spec.lights, base)]
        lights += [(part, (*base, "parts", j)) for j, part in enumerate(spec.lights.parts)]
        for light, loc in lights:
            fade = light.fade
            if fade is not None:
                room = transition_s if fade.during == "transition" else key.hold_s
                end = fade.start_s + fade.duration_s
                if end > room + _EPS_S:
                    problems.append(
                        (
                            (*loc, "fade"),
                            f"the fade ends {end:g} s into the {fade.during} but "
                            f"'{spec.name}' has a {room:g} s {fade.during} at timeline.keyframes[{k}]",
                        )
                    )
            if light.strobe is not None and steps:
                problems += _strobe_problems(light.strobe, loc, steps)
    return problems
