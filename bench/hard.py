"""Hard planning cases: dense exchanges, a whole fleet crossing, exactly head-on swaps.

    .venv/bin/python bench/hard.py [--case dense|reversed|head-on] [--time-limit 120] [--workers N]

Plans and verifies (in process, no files written) the scripts in bench/shows/:
- dense_exchange_64.yaml: 64 drones between a 4x4x4 grid and a sphere, both at a slot
  spacing of 1.025 x the safety distance, there and back (target: 10 s);
- reversed_landing_100.yaml: 100 drones land on their own homes from the reversed order,
  every path through the middle of the grid (target: 30 s);
- head_on_16.yaml: two lines of 8 swap exactly head-on in the landing transition, at the
  shortest duration the limits allow: tried from the bound up in 5 % steps (target: within
  20 % of the bound).
Clusters run on --workers processes (default: all cores, as `showc compile`). For each it
prints wall time, this process's CPU time (all its threads; with --workers 1 the whole
plan, and a figure the machine's load does not inflate), the hardest transition's SCP iterations, clusters and its
initial guess, and the verifier's continuous-time minimum separation.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from rich.console import Console
from rich.table import Table

from showc.compile import plan_and_verify
from showc.errors import ShowcError
from showc.parallel import cluster_runner, default_workers
from showc.plan.profile import min_duration_s
from showc.script_file import load_show
from showc.show.model import Show

SHOWS = Path(__file__).resolve().parent / "shows"


def _row(name: str, show: Show, time_limit_s: float, workers: int | None) -> dict[str, Any]:
    t0, cpu0 = time.perf_counter(), time.process_time()
    try:
        with cluster_runner(workers) as map_fn:
            plan, verification, _ = plan_and_verify(show, None, map_fn, time_limit_s)
    except ShowcError as exc:
        return {"case": name, "time_s": time.perf_counter() - t0, "error": exc.message}
    elapsed = time.perf_counter() - t0
    cpu = time.process_time() - cpu0
    reports = [t.to_report() for t in plan.transitions]
    hardest = max(reports, key=lambda r: r["plan_s"])
    return {
        "case": name,
        "time_s": elapsed,
        "cpu_s": cpu,
        "transition": f"{hardest['from']} -> {hardest['to']}",
        "plan_s": hardest["plan_s"],
        "scp_iterations": hardest["scp_iterations"],
        "clusters": f"{hardest['clusters']} (largest {hardest['largest_cluster']})",
        "guess": hardest["initial_guess"],
        "min_separation_m": verification.min_separation_m,
        "safety_m": show.safety_distance_m,
    }


def _with_landing(path: Path, transition_s: float, folder: Path) -> Show:
    data = yaml.safe_load(path.read_text(encoding="utf-8"))
    data["timeline"]["landing"]["transition_s"] = transition_s
    out = folder / f"{path.stem}_{transition_s:.2f}.yaml"
    out.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return load_show(out)


def head_on(time_limit_s: float, workers: int | None) -> dict[str, Any]:
    """The shortest landing that plans and verifies, from the limits' bound up in 5 % steps."""
    path = SHOWS / "head_on_16.yaml"
    show = load_show(path)
    # The landing flies each drone straight across, from the line it was swapped onto to
    # its own home: the two lines' distance apart, rest to rest.
    across = float(np.ptp(show.homes_m[:, 1]))
    bound = min_duration_s(np.array([0.0, across, 0.0]), show.limits)
    dt = show.timeline.step_s
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as folder:
        for share in np.arange(1.0, 1.501, 0.05):
            duration = float(np.ceil(bound * share / dt - 1e-9) * dt)
            row = _row(
                "head-on swap, 2 x 8",
                _with_landing(path, duration, Path(folder)),
                time_limit_s,
                workers,
            )
            if "error" not in row:
                row["time_s"] = time.perf_counter() - t0
                row["duration"] = f"{duration:.1f} s = {duration / bound:.3f} x bound {bound:.2f} s"
                return row
    return {
        "case": "head-on swap, 2 x 8",
        "time_s": time.perf_counter() - t0,
        "error": row["error"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--case", choices=["dense", "reversed", "head-on"], action="append")
    parser.add_argument("--time-limit", type=float, default=120.0, help="per case, seconds")
    parser.add_argument("--workers", type=int, default=None, help="default: all cores")
    args = parser.parse_args()
    cases = args.case or ["dense", "reversed", "head-on"]
    rows = []
    for case in cases:
        if case == "dense":
            show = load_show(SHOWS / "dense_exchange_64.yaml")
            rows.append(_row("dense exchange, 64, 1.025 d", show, args.time_limit, args.workers))
        elif case == "reversed":
            show = load_show(SHOWS / "reversed_landing_100.yaml")
            rows.append(_row("reversed own-home landing, 100", show, args.time_limit, args.workers))
        else:
            rows.append(head_on(args.time_limit, args.workers))
    workers = args.workers or default_workers()
    table = Table(title=f"Hard planning cases (plan + verify, {workers} worker(s))")
    for column in (
        "case",
        "time",
        "CPU",
        "hardest transition",
        "SCP it.",
        "clusters",
        "guess",
        "min sep.",
    ):
        table.add_column(column)
    for row in rows:
        if "error" in row:
            table.add_row(row["case"], f"{row['time_s']:.1f} s", f"FAILED: {row['error']}")
            continue
        case = row["case"] + (f"\n{row['duration']}" if "duration" in row else "")
        table.add_row(
            case,
            f"{row['time_s']:.2f} s",
            f"{row['cpu_s']:.2f} s",
            f"{row['transition']} ({row['plan_s']:.2f} s)",
            str(row["scp_iterations"]),
            row["clusters"],
            row["guess"],
            f"{row['min_separation_m']:.3f} m (d {row['safety_m']:.2f})",
        )
    console = Console(width=160)
    console.print(table)
    # Wall times follow the machine's load: print it beside them.
    console.print(f"load average (1, 5, 15 min): {', '.join(f'{x:.1f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
