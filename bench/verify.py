"""Verifier figures on synthetic shows: time, pair-intervals checked, peak memory.

Each show: a square grid at 3 m spacing, 10 m up, holds 5 s, flies straight and synchronized
(rest to rest, 20 s at 0.1 s) to a second 3 m grid, holds 5 s. Two transitions:
  translate  the grid moves 30 m east, 20 m north and 10 m up (neighbours keep their distance)
  rotate     the grid turns by 90 degrees about its centre and climbs 10 m: straight chords
             bring neighbours to 3 m / sqrt(2), so the verifier finds (and reports) conflicts
Run: .venv/bin/python bench/verify.py [--sizes 100 1000 10000]
"""

from __future__ import annotations

import argparse
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np
import yaml

from showc.script_file import load_show
from showc.show.model import Show
from showc.trajectory import Segment, ShowTrajectory, integrate_zoh
from showc.verify import verify

DT_S, TRANSITION_S, HOLD_S, SPACING_M = 0.1, 20.0, 5.0, 3.0


def grid_points(side: int, z_m: float) -> np.ndarray:
    """(side^2, 3) points at SPACING_M, centred on the origin."""
    axis = (np.arange(side) - (side - 1) / 2.0) * SPACING_M
    x, y = np.meshgrid(axis, axis, indexing="ij")
    return np.stack([x.ravel(), y.ravel(), np.full(x.size, z_m)], axis=-1)


def synthetic(folder: Path, side: int, motion: str) -> tuple[Show, ShowTrajectory]:
    start = grid_points(side, 10.0)
    if motion == "translate":
        end = start + np.array([30.0, 20.0, 10.0])
    else:
        end = start[:, [1, 0, 2]] * np.array([-1.0, 1.0, 1.0]) + np.array([0.0, 0.0, 10.0])
    n = len(start)
    script = {
        "showc": 1,
        "show": {
            "name": f"bench {n}",
            "origin": {"latitude_deg": 47.0, "longitude_deg": 8.0, "altitude_amsl_m": 400.0},
        },
        "fleet": {
            "drones": n,
            "homes": {"grid": {"rows": side, "columns": side, "spacing_m": 3.0}},
            "limits": {
                "max_speed_xy_mps": 15.0,
                "max_speed_up_mps": 5.0,
                "max_speed_down_mps": 3.0,
                "max_accel_mps2": 6.0,
                "min_altitude_m": 2.0,
                "max_altitude_m": 100.0,
            },
            "safety_distance_m": 2.5,
        },
        "formations": [
            {
                "name": "a",
                "shape": {"grid": {"rows": side, "columns": side, "spacing_m": 3.0}},
                "offset_m": [0.0, 0.0, 10.0],
            },
            {"name": "b", "shape": {"points_m": end.tolist()}},
        ],
        "timeline": {
            "step_s": DT_S,
            "keyframes": [
                {"formation": "a", "hold_s": HOLD_S},
                {"formation": "b", "transition_s": TRANSITION_S, "hold_s": HOLD_S},
            ],
        },
    }
    path = folder / f"bench_{n}_{motion}.yaml"
    path.write_text(yaml.safe_dump(script), encoding="utf-8")
    show = load_show(path)
    hold, move = round(HOLD_S / DT_S), round(TRANSITION_S / DT_S)
    peak = 4.0 * (end - start) / TRANSITION_S**2
    signs = np.where(np.arange(move) < move // 2, 1.0, -1.0)
    accel = np.concatenate(
        [np.zeros((n, hold, 3)), peak[:, None, :] * signs[None, :, None], np.zeros((n, hold, 3))],
        axis=1,
    )
    positions, velocities = integrate_zoh(start, np.zeros_like(start), accel, DT_S)
    steps = accel.shape[1]
    segments = (
        Segment("hold", 0, hold, "a", "a"),
        Segment("transition", hold, hold + move, "a", "b"),
        Segment("hold", hold + move, steps, "b", "b"),
    )
    traj = ShowTrajectory(
        np.arange(steps + 1) * DT_S,
        positions,
        velocities,
        accel,
        np.ones((n, steps + 1, 3)),
        segments,
    )
    return show, traj


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[100, 1000, 10000])
    args = parser.parse_args()
    print(
        f"{'drones':>7} {'motion':>9} {'steps':>6} {'verify s':>9} {'pairs checked':>14} "
        f"{'per drone-step':>15} {'peak MiB':>9} {'min sep m':>10} {'violations':>10}"
    )
    with tempfile.TemporaryDirectory() as tmp:
        for size in args.sizes:
            side = round(np.sqrt(size))
            for motion in ("translate", "rotate"):
                show, traj = synthetic(Path(tmp), side, motion)
                t0 = time.perf_counter()
                result = verify(show, traj)
                elapsed = time.perf_counter() - t0
                tracemalloc.start()  # a second run, traced: numpy reports its buffers
                verify(show, traj)
                _, peak = tracemalloc.get_traced_memory()
                tracemalloc.stop()
                steps = len(traj.times_s) - 1
                n = traj.n_drones
                print(
                    f"{n:>7} {motion:>9} {steps:>6} {elapsed:>9.3f} {result.pairs_checked:>14} "
                    f"{result.pairs_checked / (n * steps):>15.2f} {peak / 2**20:>9.1f} "
                    f"{result.min_separation_m:>10.3f} {result.violation_count:>10}"
                )


if __name__ == "__main__":
    main()
