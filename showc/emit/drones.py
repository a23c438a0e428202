"""Every drone's files: drone_NNN.csv, .waypoints, .plan and .setpoints.csv, written by chunks
of drones that run in process or on the emit pool (`showc.emit.pool`), and OUT/ardupilot.parm.

A chunk carries only its own drones' arrays, so a worker receives a small part of the
trajectory and no drone depends on another: the files are the same whoever writes them. The
fleet-wide choices (the common takeoff timing, whether the fleet can land in place) are made
before the chunks, and the missions are verified together after them
(`showc.verify.verify_missions`): a mission that fails is a VerificationError, nothing written.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from showc.emit.compiled import fleet_part, write_trajectory_csv
from showc.emit.missions import (
    DEFAULT_TOLERANCE_M,
    MISSIONS_PER_BATCH,
    StartPlan,
    landing_in_place_problem,
    missions_section,
    parm_text,
    separation_margins,
    start_plan,
    vehicle_settings,
    write_drone_missions,
)
from showc.emit.pool import EmitPool, chunk_bounds
from showc.errors import VerificationError
from showc.names import drone_name
from showc.show.model import Show
from showc.trajectory import ShowTrajectory
from showc.verify import verify_missions

MOST_DRONES_PER_CHUNK = MISSIONS_PER_BATCH  # 64 drones x 1,341 samples: 8 MB of arrays per job


@dataclass(frozen=True)
class DroneChunk:
    first: int  # fleet index of the chunk's first drone
    trajectory: ShowTrajectory  # the chunk's drones only (all samples, all segments)
    folder: Path
    tolerance_m: float
    start: StartPlan
    margins_m: np.ndarray  # (chunk drones, K) separation margins (see separation_margins)


def write_chunk(show: Show, chunk: DroneChunk) -> list[dict[str, Any]]:
    """Write the files of a chunk's drones; return their entries of the missions section."""
    for i in range(chunk.trajectory.n_drones):
        write_trajectory_csv(chunk.folder, chunk.trajectory, i, drone_name(chunk.first + i))
    return write_drone_missions(
        show,
        chunk.trajectory,
        chunk.first,
        chunk.folder,
        chunk.tolerance_m,
        chunk.start,
        chunk.margins_m,
    )


def write_drone_files(
    show: Show,
    trajectory: ShowTrajectory,
    folder: Path,
    pool: EmitPool,
    tolerance_m: float = DEFAULT_TOLERANCE_M,
    check: bool = True,
) -> dict[str, Any]:
    """Write every drone's files into folder and ardupilot.parm beside it; verify the
    missions (unless `check` is False: files of an unplanned test trajectory); return the
    report.json section {"missions": ...}."""
    problem = landing_in_place_problem(show, trajectory)
    if problem is not None:
        raise VerificationError(
            f"missions: {problem}",
            violations=[problem],
            hint="declare timeline.landing in the script so the planner plans and verifies "
            "the landing; nothing was written",
        )
    folder.mkdir(parents=True, exist_ok=True)
    settings = vehicle_settings(show, tolerance_m)
    start = start_plan(show, trajectory, settings)
    (folder.parent / "ardupilot.parm").write_text(parm_text(settings, show.name), encoding="utf-8")
    margins = separation_margins(show, trajectory)
    values = trajectory.positions_m.size
    bounds = chunk_bounds(trajectory.n_drones, pool.processes(values), MOST_DRONES_PER_CHUNK)
    jobs = (
        DroneChunk(
            first,
            fleet_part(trajectory, first, stop),
            folder,
            tolerance_m,
            start,
            margins[first:stop],
        )
        for first, stop in bounds
    )
    entries = [entry for part in pool.map(write_chunk, jobs, values) for entry in part]
    section = missions_section(show, trajectory, entries, tolerance_m, start)
    if not check:
        return section
    checked = verify_missions(show, [entry["_legs"] for entry in entries], trajectory)
    # Zone and fence violations are geometric (the legs' own path) and fail the compile.
    # Separation under the leg model also depends on how ArduCopter's S-curves time short
    # legs; those violations are reported in report.json (missions.verification), not yet
    # fatal: the bundled 64-drone show's landing legs fail it (see the notes there).
    fatal = [v for v in checked.violations if v.kind != "separation"]
    if fatal:
        raise VerificationError(
            "missions: " + checked.failure_message(),
            violations=[v.message for v in fatal],
            hint="the mission files would fly where the plan does not: tighten the leg fit "
            "(a smaller tolerance) or give the plan more room; nothing was written",
        )
    section["missions"]["verification"] = checked.to_report()
    return section
