"""Shortest transitions (`showc compile --min-duration`) on the bundled 64-drone show.

    .venv/bin/python bench/durations.py [--show shows/full_show_64.yaml]

Makes every transition `transition_s: auto`, plans and verifies the whole show in process
(no files written) and prints per transition: the straight-line lower bound, the any-path
bound, the chosen duration, their ratio, the tries and the time (wall clock and process CPU),
then the whole show's verification. Target: within 10 % of the bound where no conflict binds,
and every transition verified (the whole show is verified again at the end, independently).
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

from rich.console import Console
from rich.table import Table

from showc.compile import plan_and_verify
from showc.plan.duration import every_transition_auto
from showc.script_file import load_show

SHOW = Path(__file__).resolve().parent.parent / "shows" / "full_show_64.yaml"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--show", type=Path, default=SHOW)
    args = parser.parse_args()
    show = every_transition_auto(load_show(args.show))
    cpu0, t0 = time.process_time(), time.perf_counter()
    plan, verification, _ = plan_and_verify(show)
    cpu, wall = time.process_time() - cpu0, time.perf_counter() - t0
    table = Table(title=f"{show.name}: every transition auto", box=None)
    for name in ("transition", "bound", "any path", "chosen", "ratio", "tries", "verified", "time"):
        table.add_column(name, justify="left" if name == "transition" else "right")
    for stats in plan.transitions:
        d = stats.duration_search
        assert d is not None
        ratio = "-" if d.bound_s == 0 else f"{d.chosen_s / d.bound_s:.3f}"
        table.add_row(
            f"{stats.source} -> {stats.target}",
            f"{d.bound_s:.2f} s",
            f"{d.any_path_bound_s:.2f} s",
            f"{d.chosen_s:.2f} s",
            ratio,
            str(len(d.tries)),
            f"{sum(t.verified for t in d.tries)}/{len(d.tries)}",
            f"{d.time_s:.2f} s",
        )
    console = Console()
    console.print(table)
    console.print(
        f"show {plan.trajectory.duration_s:.1f} s, verified: {verification.passed}, "
        f"min separation {verification.min_separation_m:.3f} m (>= {show.safety_distance_m} m); "
        f"plan + verify {wall:.1f} s wall, {cpu:.1f} s CPU; load average "
        + " ".join(f"{x:.2f}" for x in os.getloadavg())
    )


if __name__ == "__main__":
    main()
