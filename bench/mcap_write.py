"""Benchmark: write show.mcap for 1,000 drones, 60 s at 10 Hz. Target: 5 s or less.

Run: .venv/bin/python bench/mcap_write.py [--drones 1000] [--duration 60] [--rate 10]
Prints the time, file size and messages per second of `write_show_mcap`; the trajectory is a
straight rest-to-rest flight from a grid to a sphere and back to rest (no planner involved).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from showc import __version__
from showc.compiled.show import compiled_from_documents
from showc.emit.compiled import json_text, show_metadata
from showc.mcaplog.scene import LogSource
from showc.mcaplog.writer import write_show_mcap
from showc.script_file import load_show
from showc.trajectory import Segment, ShowTrajectory, integrate_zoh


def _script(drones: int, columns: int) -> str:
    rows = -(-drones // columns)
    return f"""showc: 1
show:
  name: "bench {drones} drones"
  origin: {{latitude_deg: 47.397742, longitude_deg: 8.545594, altitude_amsl_m: 488.0}}
  start_time: "2026-07-01T21:30:00Z"
fleet:
  drones: {drones}
  homes:
    points_m: {[[4.0 * (i % columns), 4.0 * (i // columns)] for i in range(drones)]}
  limits: {{max_speed_xy_mps: 8.0, max_speed_up_mps: 3.0, max_speed_down_mps: 2.0,
            max_accel_mps2: 6.0, min_altitude_m: 2.0, max_altitude_m: 200.0}}
  safety_distance_m: 2.0
obstacles:
  no_fly_zones:
    - {{name: tower, center_m: [-30.0, -30.0], radius_m: 5.0}}
formations:
  - name: grid
    shape: {{points_m: {[[4.0 * (i % columns), 4.0 * (i // columns), 20.0] for i in range(drones)]}}}
    color: "#3060ff"
  - name: sphere
    shape: {{sphere: {{count: {drones}, radius_m: {max(30.0, 2.2 * rows)}}}}}
    offset_m: [{2.0 * columns}, {2.0 * rows}, 70.0]
    color: "#ff8020"
timeline:
  step_s: 0.1
  keyframes:
    - {{formation: grid}}
    - {{formation: sphere, transition_s: 30.0, hold_s: 30.0}}
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drones", type=int, default=1000)
    parser.add_argument("--duration", type=float, default=60.0, help="seconds")
    parser.add_argument("--rate", type=float, default=10.0, help="log rate, Hz")
    args = parser.parse_args()

    with tempfile.TemporaryDirectory() as folder:
        script = Path(folder) / "bench.yaml"
        script.write_text(_script(args.drones, 40), encoding="utf-8")
        show = load_show(script)
        a, b = show.formations["grid"].slots_m, show.formations["sphere"].slots_m
        dt_s, n = 0.1, show.n_drones
        moves = round(args.duration / 2 / dt_s) // 2 * 2
        holds = round(args.duration / dt_s) - moves
        half = moves // 2
        push = (b - a) / (half * dt_s) ** 2
        accel = np.concatenate(
            [
                np.repeat(push[:, None], half, axis=1),
                np.repeat(-push[:, None], half, axis=1),
                np.zeros((n, holds, 3)),
            ],
            axis=1,
        )
        positions, velocities = integrate_zoh(a, np.zeros((n, 3)), accel, dt_s)
        colours = np.linspace(
            show.formations["grid"].color_rgb,
            show.formations["sphere"].color_rgb,
            moves + holds + 1,
        )[None].repeat(n, axis=0)
        trajectory = ShowTrajectory(
            np.arange(moves + holds + 1) * dt_s,
            positions,
            velocities,
            accel,
            colours,
            (
                Segment("transition", 0, moves, "grid", "sphere"),
                Segment("hold", moves, moves + holds, "sphere", "sphere"),
            ),
        )
        report = {
            "verification": {"passed": True},
            "transitions": [
                {
                    "cost": [1.0] * 5,
                    "solve_s": [0.1] * 5,
                    "scp_iterations": 5,
                    "solver_status": ["Solved"] * 5,
                }
            ],
        }
        path = Path(folder) / "show.mcap"
        start = time.perf_counter()
        meta = show_metadata(show, trajectory, __version__)
        compiled = compiled_from_documents(Path(folder), meta, report, trajectory, json_text(meta))
        source = LogSource(compiled, show.script_text, json_text(report))
        entry = write_show_mcap(source, path, log_rate_hz=args.rate)["mcap"]
        elapsed = time.perf_counter() - start

    print(
        f"{'drones':>8} {'duration_s':>10} {'rate_hz':>8} {'ticks':>6} {'messages':>9} "
        f"{'time_s':>7} {'size_MB':>8} {'msg_per_s':>10} {'target':>7}"
    )
    print(
        f"{n:>8} {trajectory.duration_s:>10.1f} {args.rate:>8.1f} {entry['ticks']:>6} "
        f"{entry['messages']:>9} {elapsed:>7.2f} {entry['bytes'] / 1e6:>8.1f} "
        f"{entry['messages'] / elapsed:>10.0f} {'ok' if elapsed <= 5.0 else 'MISSED':>7}"
    )


if __name__ == "__main__":
    main()
