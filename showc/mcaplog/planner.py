"""/planner/stats: the SCP iterations of each transition, logged at the transition's start."""

from __future__ import annotations

from typing import Any

import numpy as np

from showc.compiled.show import TransitionFigures
from showc.mcaplog.logfile import TIMESTAMP_SCHEMA
from showc.trajectory import Segment

PLANNER_SCHEMA: dict[str, Any] = {
    "title": "showc.PlannerIteration",
    "description": "One SCP iteration of one transition (iteration 0: the initial guess), "
    "logged at the transition's start.",
    "type": "object",
    "properties": {
        "timestamp": TIMESTAMP_SCHEMA,
        "transition": {"type": "integer"},
        "label": {"type": "string"},
        "iteration": {"type": "integer"},
        "iterations": {"type": "integer"},
        "cost": {"type": ["number", "null"]},
        "trust_radius_m": {"type": ["number", "null"]},
        "objective": {"type": ["number", "null"]},
        "solve_s": {"type": ["number", "null"]},
        "build_s": {"type": ["number", "null"]},
        "ip_iterations": {"type": ["number", "null"]},
        "status": {"type": ["string", "null"]},
    },
    "required": ["timestamp", "transition", "iteration"],
}


def _planned_segment(segments: tuple[Segment, ...], cursor: int, source: str | None) -> int | None:
    """Index of the segment a report transition planned: the next planned segment (a transition,
    or the landing that a 'wall -> homes' transition becomes) from `cursor` leaving its source."""
    planned = [
        k for k in range(cursor, len(segments)) if segments[k].kind in ("transition", "landing")
    ]
    for k in planned:
        if source is None or segments[k].source == source:
            return k
    return planned[0] if planned else None


def planner_messages(
    segments: tuple[Segment, ...],
    times_s: np.ndarray,
    transitions: tuple[TransitionFigures, ...],
    ticks_s: np.ndarray,
) -> dict[int, list[dict[str, Any]]]:
    """Per tick index, the SCP iterations of the transitions starting there (`segments` index
    the trajectory samples `times_s`)."""
    out: dict[int, list[dict[str, Any]]] = {}
    cursor = 0
    for transition in transitions:
        k = _planned_segment(segments, cursor, transition.source)
        segment = segments[k] if k is not None else None
        cursor = k + 1 if k is not None else cursor
        start_s = float(times_s[segment.start]) if segment else 0.0
        tick = min(int(np.searchsorted(ticks_s, start_s - 1e-9)), len(ticks_s) - 1)
        if transition.source is not None and transition.target is not None:
            label = f"{transition.source} -> {transition.target}"
        else:
            label = f"{segment.source} -> {segment.target}" if segment else str(transition.number)
        for row in transition.rows:
            out.setdefault(tick, []).append(
                {
                    "transition": transition.number,
                    "label": label,
                    "iteration": row.iteration,
                    "iterations": transition.iterations,
                    "cost": row.cost,
                    "objective": row.objective,
                    "trust_radius_m": row.trust_radius_m,
                    "solve_s": row.solve_s,
                    "build_s": row.build_s,
                    "ip_iterations": row.ip_iterations,
                    "status": row.status,
                }
            )
    return out
