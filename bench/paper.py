"""The paper's reference scenario, its figures beside ours.

    .venv/bin/python bench/paper.py [--runs 7]

Plans and verifies shows/paper_grid_to_circle.yaml in-process (no files written) several
times and prints the median timings; the geometry figures come from the verifier.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

from rich.console import Console
from rich.table import Table

from showc.compile import plan_and_verify
from showc.script_file import load_show

SHOW = Path(__file__).resolve().parent.parent / "shows" / "paper_grid_to_circle.yaml"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--runs", type=int, default=7)
    args = parser.parse_args()
    show = load_show(SHOW)
    plan_and_verify(show)  # warm-up: imports, first-call allocations
    totals, plans, verifies, runs = [], [], [], []
    for _ in range(args.runs):
        t0 = time.perf_counter()
        plan, verification, timing = plan_and_verify(show)
        totals.append(time.perf_counter() - t0)
        plans.append(timing["plan_s"])
        verifies.append(timing["verify_s"])
        runs.append((plan, verification))
    plan, verification = runs[-1]
    transition = plan.transitions[0].to_report()
    iterations = transition["scp_iterations"]
    solve = sum(transition["solve_s"]) + sum(transition["build_s"])
    per_iteration_ms = 1000 * statistics.median(plans) / max(iterations, 1)

    table = Table(title="Paper scenario: 16 drones, grid to circle, N = 50 x 0.1 s, d = 3.0 m")
    table.add_column("figure")
    table.add_column("paper", justify="right")
    table.add_column("showc", justify="right")
    table.add_row(
        "minimum distance, continuous time", "2.95 m", f"{verification.min_separation_m:.3f} m"
    )
    table.add_row("no-fly clearance", "-", f"{verification.min_obstacle_clearance_m:.3f} m")
    table.add_row(
        "final formation error", "< 0.15 m", f"{verification.terminal_error_max_m * 1000:.6f} mm"
    )
    table.add_row(
        "SCP iterations",
        "-",
        f"{iterations} (clusters: {transition['clusters']}, "
        f"largest {transition['largest_cluster']} drones)",
    )
    table.add_row(
        "time per SCP iteration",
        "~120 ms",
        f"{per_iteration_ms:.1f} ms (QP build + solve {1000 * solve / max(iterations, 1):.1f} ms)",
    )
    table.add_row(
        "plan + verify, in process",
        "< 1 s",
        f"{1000 * statistics.median(totals):.1f} ms "
        f"(median of {args.runs}; min {1000 * min(totals):.1f} ms)",
    )
    table.add_row("  of which verify", "-", f"{1000 * statistics.median(verifies):.1f} ms")
    table.add_row("cost per iteration", "-", ", ".join(f"{c:.4g}" for c in transition["cost"]))
    table.add_row(
        "interior-point iterations per SCP iteration",
        "-",
        ", ".join(f"{x:.0f}" for x in transition["ip_iterations"]),
    )
    Console().print(table)


if __name__ == "__main__":
    main()
