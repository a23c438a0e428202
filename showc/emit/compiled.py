"""The compiled-show folder: what `showc compile` writes and what every later command reads.

OUT/
  report.json          verification figures, planner statistics, timing (schema_version 1)
  show.json            the resolved show: origin, heading, homes, limits, zones, segments
  show.yaml            the script exactly as compiled
  drones/drone_NNN.csv t,x,y,z,vx,vy,vz,ax,ay,az,r,g,b in the show frame, SI units, colours 0-1

`write_output_dir` builds everything in a temporary sibling folder and renames it into place
only when every emitter succeeded, so OUT is either whole or untouched.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from showc.compiled.show import CSV_HEADER, SCHEMA_VERSION
from showc.emit.decimals import table_bytes
from showc.errors import OutputError
from showc.names import drone_name
from showc.show.model import Show
from showc.trajectory import ShowTrajectory


def show_metadata(show: Show, trajectory: ShowTrajectory, showc_version: str) -> dict[str, Any]:
    return {
        "schema_version": SCHEMA_VERSION,
        "showc_version": showc_version,
        "name": show.name,
        "origin": {
            "latitude_deg": show.latitude_deg,
            "longitude_deg": show.longitude_deg,
            "altitude_amsl_m": show.altitude_amsl_m,
        },
        "heading_deg": show.heading_deg,
        "start_time": show.start_time.isoformat() if show.start_time else None,
        "drones": show.n_drones,
        "homes_m": show.homes_m.round(6).tolist(),
        "limits": show.limits.model_dump(),
        "vehicle": show.script.fleet.vehicle.model_dump(),
        "safety_distance_m": show.safety_distance_m,
        "no_fly_zones": [
            {
                "name": z.name,
                "center_m": z.center_xy_m.tolist(),
                "radius_m": z.radius_m,
                "z_min_m": None if np.isinf(z.z_min_m) else z.z_min_m,
                "z_max_m": None if np.isinf(z.z_max_m) else z.z_max_m,
            }
            for z in show.zones
        ],
        "geofence": None
        if show.fence is None
        else {
            "polygon_m": show.fence.vertices_xy_m.tolist(),
            "ceiling_m": None if np.isinf(show.fence.ceiling_m) else show.fence.ceiling_m,
        },
        "formations": {
            name: {"slots_m": f.slots_m.round(6).tolist(), "color_rgb": f.color_rgb.tolist()}
            for name, f in show.formations.items()
        },
        "segments": [
            {
                "kind": s.kind,
                "start": s.start,
                "stop": s.stop,
                "source": s.source,
                "target": s.target,
                "t_start_s": float(trajectory.times_s[s.start]),
                "t_stop_s": float(trajectory.times_s[s.stop]),
            }
            for s in trajectory.segments
        ],
        "duration_s": trajectory.duration_s,
    }


def fleet_part(trajectory: ShowTrajectory, start: int, stop: int) -> ShowTrajectory:
    """Drones start..stop-1 of a trajectory (views of its arrays, no copy)."""
    return replace(
        trajectory,
        positions_m=trajectory.positions_m[start:stop],
        velocities_mps=trajectory.velocities_mps[start:stop],
        accelerations_mps2=trajectory.accelerations_mps2[start:stop],
        colors_rgb=trajectory.colors_rgb[start:stop],
    )


def accel_row_table(trajectory: ShowTrajectory, drone: int) -> np.ndarray:
    """One drone's accelerations aligned with the samples (K+1, 3): `ShowTrajectory.accel_rows`
    for one drone, without building the whole fleet's."""
    return np.concatenate([trajectory.accelerations_mps2[drone], np.zeros((1, 3))])


def trajectory_table(trajectory: ShowTrajectory, drone: int) -> np.ndarray:
    """Rows t,x,y,z,vx,vy,vz,ax,ay,az,r,g,b of one drone: (K+1, 13)."""
    t = trajectory.times_s[:, None]
    return np.hstack(
        [
            t,
            trajectory.positions_m[drone],
            trajectory.velocities_mps[drone],
            accel_row_table(trajectory, drone),
            trajectory.colors_rgb[drone],
        ]
    )


def csv_bytes(header: str, table: np.ndarray, decimals: int) -> bytes:
    """A CSV file: the header line, then every row of `table` (m, c) with `decimals` digits
    after the point (what np.savetxt writes with fmt "%.{decimals}f" and delimiter ",")."""
    return b"%s\n%s\n" % (header.encode("ascii"), table_bytes(table, decimals))


def write_trajectory_csv(folder: Path, trajectory: ShowTrajectory, drone: int, name: str) -> None:
    """folder/NAME.csv of one drone of `trajectory`. 9 decimals: nanometre positions, so a
    reader can recompute the ZOH path exactly."""
    table = trajectory_table(trajectory, drone)
    (folder / f"{name}.csv").write_bytes(csv_bytes(CSV_HEADER, table, 9))


def write_trajectory_csvs(trajectory: ShowTrajectory, folder: Path) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    for i in range(trajectory.n_drones):
        write_trajectory_csv(folder, trajectory, i, drone_name(i))


def json_text(data: Any) -> str:
    """The text of a JSON file of the compiled folder (show.json, report.json)."""
    return json.dumps(data, indent=2, allow_nan=False) + "\n"


def write_json(path: Path, data: Any) -> None:
    path.write_text(json_text(data), encoding="utf-8")


Emitter = Callable[[Show, ShowTrajectory, dict[str, Any], Path], dict[str, Any] | None]


# Written into every compiled folder: a folder that holds it is ours to replace.
OUTPUT_MARKER = ".showc-output"


def check_replaceable(out_dir: Path, force: bool = False) -> None:
    """OutputError unless out_dir is absent, an empty folder, or a folder a previous compile
    wrote (it holds OUTPUT_MARKER); `force` allows replacing any folder."""
    out_dir = Path(out_dir)
    if not out_dir.exists() and not out_dir.is_symlink():
        return
    if not out_dir.is_dir():
        raise OutputError(f"{out_dir} exists and is not a folder; choose another -o")
    if force or (out_dir / OUTPUT_MARKER).is_file():
        return
    try:
        empty = next(out_dir.iterdir(), None) is None
    except OSError as exc:
        raise OutputError(f"cannot read the output folder {out_dir}: {exc.strerror}") from exc
    if not empty:
        raise OutputError(
            f"{out_dir} is not empty and was not written by 'showc compile' (it has no "
            f"{OUTPUT_MARKER}); it is left untouched",
            hint="choose another -o, or give --force to replace that folder whole",
        )


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextmanager
def staged_output(out_dir: Path, force: bool = False) -> Iterator[Path]:
    """Yield an empty staging folder beside out_dir; on success it replaces out_dir whole
    (only when `check_replaceable` allows it, checked again just before). The folder gets
    the permissions of the umask (mkdtemp's are 0700) and holds OUTPUT_MARKER."""
    out_dir = Path(out_dir)
    check_replaceable(out_dir, force)
    parent = out_dir.resolve().parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.staging-", dir=parent))
    except OSError as exc:
        raise OutputError(
            f"cannot create the output folder next to {out_dir}: {exc.strerror}"
        ) from exc
    try:
        os.chmod(staging, 0o777 & ~_umask())
        (staging / OUTPUT_MARKER).write_text(
            "written by 'showc compile'; the next compile to this folder replaces it whole\n",
            encoding="utf-8",
        )
        yield staging
        check_replaceable(out_dir, force)
        # The swap runs with SIGTERM and SIGINT held back, so that a signal cannot leave the
        # previous output renamed away and the new one unplaced.
        mask = getattr(signal, "pthread_sigmask", None)  # POSIX only
        held = mask(signal.SIG_BLOCK, {signal.SIGTERM, signal.SIGINT}) if mask else None
        try:
            backup = None
            if out_dir.exists():
                backup = parent / f".{out_dir.name}.old-{os.getpid()}"
                os.replace(out_dir, backup)
            os.replace(staging, out_dir)
        finally:
            if mask is not None and held is not None:
                mask(signal.SIG_SETMASK, held)
        if backup is not None:
            shutil.rmtree(backup, ignore_errors=True)
    except OSError as exc:
        raise OutputError(f"cannot write {out_dir}: {exc.strerror}") from exc
    finally:
        if staging.exists():
            shutil.rmtree(staging, ignore_errors=True)
