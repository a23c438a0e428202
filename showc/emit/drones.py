"""Every drone's files: drone_NNN.csv, .waypoints, .plan and .setpoints.csv, written by chunks
of drones that run in process or on the emit pool (`showc.emit.pool`).

A chunk carries only its own drones' arrays, so a worker receives a small part of the
trajectory and no drone depends on another: the files are the same whoever writes them.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from showc.emit.compiled import fleet_part, write_trajectory_csv
from showc.emit.missions import (
    DEFAULT_TOLERANCE_M,
    MISSIONS_PER_BATCH,
    missions_section,
    write_drone_missions,
)
from showc.emit.pool import EmitPool, chunk_bounds
from showc.names import drone_name
from showc.show.model import Show
from showc.trajectory import ShowTrajectory

MOST_DRONES_PER_CHUNK = MISSIONS_PER_BATCH  # 64 drones x 1,341 samples: 8 MB of arrays per job


@dataclass(frozen=True)
class DroneChunk:
    first: int  # fleet index of the chunk's first drone
    trajectory: ShowTrajectory  # the chunk's drones only (all samples, all segments)
    folder: Path
    tolerance_m: float


def write_chunk(show: Show, chunk: DroneChunk) -> list[dict[str, Any]]:
    """Write the files of a chunk's drones; return their entries of the missions section."""
    for i in range(chunk.trajectory.n_drones):
        write_trajectory_csv(chunk.folder, chunk.trajectory, i, drone_name(chunk.first + i))
    return write_drone_missions(
        show, chunk.trajectory, chunk.first, chunk.folder, chunk.tolerance_m
    )


def write_drone_files(
    show: Show,
    trajectory: ShowTrajectory,
    folder: Path,
    pool: EmitPool,
    tolerance_m: float = DEFAULT_TOLERANCE_M,
) -> dict[str, Any]:
    """Write every drone's files into folder; return the report.json section {"missions": ...}."""
    folder.mkdir(parents=True, exist_ok=True)
    values = trajectory.positions_m.size
    bounds = chunk_bounds(trajectory.n_drones, pool.processes(values), MOST_DRONES_PER_CHUNK)
    jobs = (
        DroneChunk(start, fleet_part(trajectory, start, stop), folder, tolerance_m)
        for start, stop in bounds
    )
    entries = [entry for part in pool.map(write_chunk, jobs, values) for entry in part]
    return missions_section(trajectory, entries, tolerance_m)
