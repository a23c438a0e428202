"""Planning and verification at drone-show scale.

    .venv/bin/python bench/scale.py                      # n = 16, 100, 1000, 5000, 10000
    .venv/bin/python bench/scale.py --sizes 16 100 1000  # a subset
    .venv/bin/python bench/scale.py --write-show 10000 shows/generated_10000.yaml

Each size is a generated show measured in its own process (so peak memory is its own): a
ground grid at 3 m spacing takes off to a carpet, flies to a sphere past a no-fly
cylinder, then to a rotated carpet. Per size it prints the assignment time, the
conflicting pair-intervals of the initial guess, clusters and the largest one, SCP
time, verify time, total time, the time beyond assignment per drone and planning step
(flat across sizes: linear growth in the work), peak memory of planning and verifying,
minimum separation and violations; beside them
the violations of plain straight lines with the same assignment, and for n <= 64 the time
of ONE iteration of an all-pairs SCP over the whole fleet (every pair at every step in one
QP) on the transition with the most conflicts, and its ratio to our time for that whole
transition. The 16-drone row is the paper's scenario.
"""

from __future__ import annotations

import argparse
import json
import math
import resource
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import yaml

SIZES = [16, 64, 100, 1000, 5000, 10000]
ALL_PAIRS_LIMIT_S = 120.0  # Clarabel's own time limit for the all-pairs comparison
# Above this many separation rows the all-pairs QP does not fit this machine (64 drones x 200
# steps: 806,400 rows took 11 GB before its first iteration); the table then gives the count.
ALL_PAIRS_MAX_ROWS = 150_000
PAPER = Path(__file__).resolve().parent.parent / "shows" / "paper_grid_to_circle.yaml"


def show_script(n: int) -> dict:
    columns = math.ceil(math.sqrt(n * 1.6))
    rows = math.ceil(n / columns)
    spacing = 3.0
    # Sphere radius for ~3 m between neighbours on a Fibonacci lattice.
    radius = max(6.0, 3.3 * math.sqrt(n) / 3.5)
    width = columns * spacing
    return {
        "showc": 1,
        "show": {
            "name": f"Generated: {n} drones",
            "origin": {"latitude_deg": 47.3977, "longitude_deg": 8.5456, "altitude_amsl_m": 488.0},
            "start_time": "2026-12-31T23:00:00Z",
        },
        "fleet": {
            "drones": n,
            "homes": {
                "points_m": [
                    [(i % columns) * spacing - width / 2, (i // columns) * spacing]
                    for i in range(n)
                ]
            },
            "limits": {
                "max_speed_xy_mps": 10.0,
                "max_speed_up_mps": 5.0,
                "max_speed_down_mps": 4.0,
                "max_accel_mps2": 4.0,
                "min_altitude_m": 3.0,
                "max_altitude_m": 400.0,
            },
            "safety_distance_m": 2.5,
        },
        "obstacles": {
            "no_fly_zones": [
                {
                    "name": "tower",
                    "center_m": [width / 2 + radius * 0.4, rows * spacing + radius * 0.8],
                    "radius_m": 3.0,
                }
            ]
        },
        "formations": [
            {
                "name": "carpet",
                "shape": {
                    "points_m": [
                        [(i % columns) * spacing - width / 2, (i // columns) * spacing, 20.0]
                        for i in range(n)
                    ]
                },
                "color": "#2040ff",
            },
            {
                "name": "sphere",
                "shape": {"sphere": {"count": n, "radius_m": round(radius, 2)}},
                "offset_m": [0.0, rows * spacing + 2 * radius, 30.0 + radius],
                "color": "#20ff80",
            },
            {
                "name": "carpet turned",
                "shape": {
                    "points_m": [
                        [(i % columns) * spacing - width / 2, (i // columns) * spacing, 25.0]
                        for i in range(n)
                    ]
                },
                "rotation_deg": 30.0,
                "offset_m": [0.0, 0.0, 0.0],
                "color": "#ff4020",
            },
        ],
        "timeline": {
            "takeoff": {"altitude_m": 5.0, "duration_s": 5.0},
            "keyframes": [
                {"formation": "carpet", "transition_s": 6.0, "hold_s": 1.0},
                {
                    "formation": "sphere",
                    "transition_s": round(max(20.0, (rows * spacing + 3 * radius) / 6.0), 0),
                    "hold_s": 1.0,
                },
                {
                    "formation": "carpet turned",
                    "transition_s": round(max(20.0, (rows * spacing + 3 * radius) / 6.0), 0),
                    "hold_s": 1.0,
                },
            ],
        },
    }


def measure(n: int, workers: int | None) -> dict:
    import numpy as np

    from showc.errors import ShowcError, SolverError
    from showc.parallel import cluster_runner
    from showc.plan.profile import choose_profile, straight_lines
    from showc.plan.scp import Cluster, Iterate, solve_cluster
    from showc.plan.show_plan import SCPOptions, margins_for, plan_show
    from showc.script_file import load_show
    from showc.verify import verify

    if n == 16:  # the paper's scenario is the 16-drone row
        show = load_show(PAPER)
    else:
        with tempfile.TemporaryDirectory() as folder:
            path = Path(folder) / "show.yaml"
            path.write_text(yaml.safe_dump(show_script(n)), encoding="utf-8")
            show = load_show(path)
    t0 = time.perf_counter()
    with cluster_runner(workers) as map_fn:
        plan = plan_show(show, map_fn=map_fn)
    t1 = time.perf_counter()
    verification = verify(show, plan.trajectory)
    t2 = time.perf_counter()
    # Peak memory of planning and verifying, before the straight-line comparison below.
    peak_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    reports = [t.to_report() for t in plan.transitions]

    # Straight lines with the same assignments, verified the same way.
    straight = _straight_line_show(show, plan)
    straight_check = verify(show, straight)
    row = {
        "n": n,
        "assign_s": plan.assign_s,
        "conflicting_pairs": sum(r["conflicting_pairs"] for r in reports),
        "clusters": sum(r["clusters"] for r in reports),
        "largest_cluster": max(r["largest_cluster"] for r in reports),
        "scp_s": plan.plan_s,
        "verify_s": t2 - t1,
        "total_s": t2 - t0,
        "peak_mib": peak_mib,
        # Work beyond assignment per drone and planning step: flat means linear growth.
        "us_per_drone_step": 1e6
        * (t2 - t0 - plan.assign_s)
        / (n * (len(plan.trajectory.times_s) - 1)),
        "min_separation_m": verification.min_separation_m,
        "violations": verification.violation_count,
        "straight_violations": straight_check.violation_count,
        "straight_min_separation_m": straight_check.min_separation_m,
    }
    seg_steps = max(s.stop - s.start for s in plan.trajectory.segments if s.kind == "transition")
    all_pairs_rows = n * (n - 1) * seg_steps  # two rows per pair and interval
    if n <= 64 and all_pairs_rows > ALL_PAIRS_MAX_ROWS:
        row["all_pairs_rows"] = all_pairs_rows
    if n <= 64 and all_pairs_rows <= ALL_PAIRS_MAX_ROWS:
        # One all-pairs SCP of the sphere transition: every drone, every pair, every step.
        seg = max(
            (s for s in plan.trajectory.segments if s.kind == "transition"),
            key=lambda s: next(r["conflicting_pairs"] for r in reports if r["to"] == s.target),
        )
        start = plan.trajectory.positions_m[:, seg.start]
        goal = plan.trajectory.positions_m[:, seg.stop]
        steps = seg.stop - seg.start
        dt = float(plan.trajectory.times_s[seg.start + 1] - plan.trajectory.times_s[seg.start])
        profile = choose_profile(goal - start, steps, dt, show.limits)
        p, v, a = straight_lines(start, goal, profile)
        margins = margins_for(show, dt)
        everything = Cluster(
            np.arange(n),
            dt,
            start,
            goal,
            p.copy(),
            show.tracking_weight,
            show.control_weight,
            np.zeros((0, steps + 1, 3)),
            show.limits,
            show.zones,
            show.fence,
            type(margins)(**{**margins.__dict__, "neighbour_m": 1e6}),
        )
        o = SCPOptions.of(show)
        limited = replace(o.solver, time_limit_s=ALL_PAIRS_LIMIT_S)
        t3 = time.perf_counter()
        capped = False
        try:
            solve_cluster(
                everything, Iterate(p, v, a), replace(o, max_iterations=1, solver=limited)
            )
        except SolverError as exc:
            capped = exc.status == "MaxTime"
        except ShowcError:
            pass  # one iteration rarely separates everyone; its time is what we compare
        all_pairs = time.perf_counter() - t3
        ours = next(r["plan_s"] for r in reports if r["to"] == seg.target)
        row["all_pairs_s"] = all_pairs
        row["all_pairs_capped"] = capped
        row["all_pairs_ratio"] = all_pairs / max(ours, 1e-9)
    return row


def _straight_line_show(show, plan):
    from showc.plan.profile import choose_profile, straight_lines
    from showc.trajectory import ShowTrajectory

    traj = plan.trajectory
    positions = traj.positions_m.copy()
    velocities = traj.velocities_mps.copy()
    accel = traj.accelerations_mps2.copy()
    for seg in traj.segments:
        if seg.kind not in ("transition", "landing"):
            continue
        start, goal = traj.positions_m[:, seg.start], traj.positions_m[:, seg.stop]
        steps = seg.stop - seg.start
        dt = float(traj.times_s[seg.start + 1] - traj.times_s[seg.start])
        profile = choose_profile(goal - start, steps, dt, show.limits)
        p, v, a = straight_lines(start, goal, profile)
        positions[:, seg.start : seg.stop + 1] = p
        velocities[:, seg.start : seg.stop + 1] = v
        accel[:, seg.start : seg.stop] = a
    return ShowTrajectory(
        traj.times_s, positions, velocities, accel, traj.colors_rgb, traj.segments
    )


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--sizes", type=int, nargs="+", default=SIZES)
    parser.add_argument("--workers", type=int, default=None, help="default: all cores")
    parser.add_argument("--one", type=int, help=argparse.SUPPRESS)
    parser.add_argument(
        "--write-show", nargs=2, metavar=("N", "PATH"), help="write the generated show script"
    )
    args = parser.parse_args()
    if args.write_show:
        n, path = int(args.write_show[0]), Path(args.write_show[1])
        path.write_text(
            f"# Generated by bench/scale.py --write-show {n}\n"
            + yaml.safe_dump(show_script(n), sort_keys=False),
            encoding="utf-8",
        )
        return
    if args.one is not None:
        print(json.dumps(measure(args.one, args.workers)))
        return
    from rich.console import Console
    from rich.table import Table

    console = Console(width=200)
    table = Table(title="showc at scale (one run; each size in its own process)")
    for col in (
        "n",
        "assign s",
        "conflict pairs",
        "clusters",
        "largest",
        "SCP s",
        "verify s",
        "total s",
        "µs / drone-step",
        "peak MiB",
        "min sep m",
        "violations",
        "straight-line violations",
        "all-pairs s (ratio)",
    ):
        table.add_column(col, justify="right")
    for n in args.sizes:
        cmd = [sys.executable, __file__, "--one", str(n)] + (
            [] if args.workers is None else ["--workers", str(args.workers)]
        )
        done = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if done.returncode != 0:
            table.add_row(
                str(n),
                *["-"] * 12,
                f"failed: {done.stderr.strip().splitlines()[-1] if done.stderr else done.returncode}",
            )
            continue
        r = json.loads(done.stdout.strip().splitlines()[-1])
        if "all_pairs_s" in r:
            capped = "> " if r.get("all_pairs_capped") else ""
            ratio = f"{capped}{r['all_pairs_s']:.2f} ({r['all_pairs_ratio']:.0f}x)"
        elif "all_pairs_rows" in r:
            ratio = f"not run: {r['all_pairs_rows']:,} rows"
        else:
            ratio = "-"
        table.columns[-1].header = "all-pairs: 1 iteration s (x ours)"
        table.add_row(
            str(n),
            f"{r['assign_s']:.2f}",
            str(r["conflicting_pairs"]),
            str(r["clusters"]),
            str(r["largest_cluster"]),
            f"{r['scp_s']:.2f}",
            f"{r['verify_s']:.2f}",
            f"{r['total_s']:.2f}",
            f"{r['us_per_drone_step']:.1f}",
            f"{r['peak_mib']:.0f}",
            f"{r['min_separation_m']:.3f}",
            str(r["violations"]),
            str(r["straight_violations"]),
            ratio,
        )
        console.print(f"n = {n}: done in {r['total_s']:.1f} s", highlight=False)
    console.print(table)


if __name__ == "__main__":
    main()
