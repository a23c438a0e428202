"""Closed loop under wind: `track` (an autopilot following the streamed plan) and `mpc`
(re-planning with SCP every control period) side by side.

Cases: the paper's scenario and the bundled 64-drone show under a sudden lateral gust (6 m/s
from t = 1.5 s, 0.5 s rise, from the west unless --gust-from says otherwise) and under seeded
turbulence on a steady wind; the 1,000-drone show with MPC under the gust, to show how
re-plan time grows with the fleet. Prints, per run: smallest separation flown, no-fly and
fence clearance, tracking error (median / p95 / max), final formation error, and for MPC the
re-plan time per control instant (median / p99 / max, wall clock and process CPU time: on a
loaded machine the CPU time is the figure that carries over) with deadline misses against
the period (wall and CPU), how many drones were re-planned, the largest cluster and the QPs
solved per instant; the load average before and after each run.

    .venv/bin/python bench/wind.py                      # paper, 64 and 1,000 drones, 3 seeds
    .venv/bin/python bench/wind.py --shows paper --seeds 2
    .venv/bin/python bench/wind.py --shows scale_1000 --window-1000 0,20 --keep /tmp/shows
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from showc import mpc, vehicle, wind
from showc import simulate as sim
from showc.compile import compile_show
from showc.compiled.show import CompiledShow, read_compiled
from showc.trajectory import ShowTrajectory

SHOWS = Path(__file__).resolve().parents[1] / "shows"
SCRIPTS = {
    "paper": SHOWS / "paper_grid_to_circle.yaml",
    "full_show_64": SHOWS / "full_show_64.yaml",
    "scale_1000": SHOWS / "scale_1000.yaml",
}


def _cut(trajectory: ShowTrajectory, until_s: float | None, from_s: float = 0.0) -> ShowTrajectory:
    """The plan between the samples at or before from_s and at or after until_s (the whole
    plan without them); the flight starts from the plan's state at the first sample kept."""
    times = trajectory.times_s
    stop = len(times) if until_s is None else int(np.searchsorted(times, until_s)) + 1
    start = max(0, int(np.searchsorted(times, from_s, side="right")) - 1)
    if start == 0 and stop >= len(times):
        return trajectory
    return replace(
        trajectory,
        times_s=times[start:stop],
        positions_m=trajectory.positions_m[:, start:stop],
        velocities_mps=trajectory.velocities_mps[:, start:stop],
        accelerations_mps2=trajectory.accelerations_mps2[:, start : stop - 1],
        colors_rgb=trajectory.colors_rgb[:, start:stop],
        segments=tuple(
            replace(s, start=s.start - start, stop=s.stop - start)
            for s in trajectory.segments
            if s.start >= start and s.stop < stop
        ),
    )


def _load() -> str:
    return "/".join(f"{x:.1f}" for x in os.getloadavg())


def _spread(values_ms: np.ndarray) -> str:
    """median / p99 / max"""
    return (
        f"{np.median(values_ms):.1f} / {np.percentile(values_ms, 99):.1f} / {values_ms.max():.1f}"
    )


def _run(
    compiled: CompiledShow,
    trajectory: ShowTrajectory,
    spec: wind.WindSpec,
    controller: str,
    period_s: float,
) -> dict[str, float | str]:
    params = vehicle.VehicleParams()
    lim = compiled.limits
    loop: sim.PlanTracker | mpc.MPCController
    if controller == "mpc":
        loop = mpc.MPCController(
            trajectory,
            params,
            mpc.FleetLimits.of(lim),
            compiled.safety_distance_m,
            compiled.zones,
            compiled.fence,
            mpc.MPCOptions(step_s=period_s),
        )
    else:
        loop = sim.PlanTracker(trajectory, sim.TrackGains())
    load_before = _load()
    started = time.perf_counter()
    flight = sim.fly_closed_loop(
        trajectory,
        params,
        wind.WindField(spec, compiled.n_drones, compiled.heading_deg),
        loop,
        sim.SimulationOptions(control_period_s=period_s),
    )
    elapsed = time.perf_counter() - started
    figures = sim.flight_figures(flight, trajectory, compiled.zones, compiled.fence)
    row: dict[str, float | str] = {
        "separation_m": figures.min_separation_m,
        "zone_m": np.nan if figures.min_zone_clearance_m is None else figures.min_zone_clearance_m,
        "fence_m": np.nan
        if figures.min_fence_clearance_m is None
        else figures.min_fence_clearance_m,
        "track_median_m": figures.tracking_median_m,
        "track_p95_m": figures.tracking_p95_m,
        "track_max_m": figures.tracking_max_m,
        "final_m": max((e for _, _, e in figures.keyframe_errors_m), default=np.nan),
        "sim_s": elapsed,
        "load": f"{load_before} → {_load()}",
    }
    if isinstance(loop, mpc.MPCController):
        stats = loop.stats
        replan_ms = np.array(stats.replan_s) * 1000
        cpu_ms = np.array(stats.replan_cpu_s) * 1000
        row |= {
            "replan_ms": _spread(replan_ms),
            "replan_cpu_ms": _spread(cpu_ms),
            "misses": f"{int(np.sum(replan_ms > period_s * 1000))} / "
            f"{int(np.sum(cpu_ms > period_s * 1000))} of {len(replan_ms)}",
            "replanned": f"{np.mean(stats.replanned):.1f} / {max(stats.replanned)}",
            "cluster": f"{np.mean(stats.largest_cluster):.1f} / {max(stats.largest_cluster)}",
            "qps": f"{np.mean(stats.qps):.1f} / {max(stats.qps)} / "
            f"{max(stats.qp_drones, default=0)}",
            "fallbacks": str(stats.fallbacks),
        }
    return row


COLUMNS = (
    "show",
    "wind",
    "controller",
    "min separation m",
    "no-fly clearance m",
    "fence clearance m",
    "tracking median / p95 / max m",
    "final formation error m",
    "re-plan wall median / p99 / max ms",
    "re-plan CPU median / p99 / max ms",
    "deadline misses wall / CPU",
    "drones re-planned mean / max",
    "largest cluster mean / max",
    "QPs per instant mean / max / largest QP (drones)",
    "fallbacks",
    "load average before → after",
    "sim s",
)
MPC_KEYS = ("replan_ms", "replan_cpu_ms", "misses", "replanned", "cluster", "qps", "fallbacks")


def _print(show: str, case: str, controller: str, row: dict[str, float | str]) -> None:
    cells = [
        show,
        case,
        controller,
        f"{row['separation_m']:.3f}",
        f"{row['zone_m']:.3f}",
        f"{row['fence_m']:.3f}",
        f"{row['track_median_m']:.3f} / {row['track_p95_m']:.3f} / {row['track_max_m']:.3f}",
        f"{row['final_m']:.3f}",
        *(str(row.get(key, "–")) for key in MPC_KEYS),
        str(row["load"]),
        f"{row['sim_s']:.1f}",
    ]
    print("| " + " | ".join(cells) + " |", flush=True)


def _compiled(show: str, keep: Path) -> CompiledShow:
    """The compiled show, compiled into keep/show unless a compilation is already there."""
    out = keep / show
    if not (out / "show.json").exists():
        compile_show(SCRIPTS[show], out)
    return read_compiled(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--shows", default="paper,full_show_64,scale_1000")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--period", type=float, default=0.1, help="control period, s")
    parser.add_argument("--gust-speed", type=float, default=6.0)
    parser.add_argument("--gust-from", type=float, default=270.0)
    parser.add_argument(
        "--gust-after", type=float, default=1.5, help="gust onset, s after the window's start"
    )
    parser.add_argument("--turbulence", type=float, default=2.0, help="σ, m/s")
    parser.add_argument(
        "--window",
        default=None,
        help="START,END: fly only this part of each show (s; either may be empty), from the "
        "plan's state at START",
    )
    parser.add_argument(
        "--window-1000",
        default="0,20",
        help="the same for the 1,000-drone show (keeps its run time bounded)",
    )
    parser.add_argument(
        "--keep",
        type=Path,
        default=None,
        help="compile the shows into this folder and reuse what is already compiled there",
    )
    args = parser.parse_args()
    print("| " + " | ".join(COLUMNS) + " |")
    print("|" + "---|" * len(COLUMNS), flush=True)
    with tempfile.TemporaryDirectory() as folder:
        keep = args.keep or Path(folder)
        for show in args.shows.split(","):
            compiled = _compiled(show, keep)
            window = args.window_1000 if show == "scale_1000" else args.window
            start_s, until_s = 0.0, None
            if window:
                first, _, last = window.partition(",")
                start_s = float(first) if first else 0.0
                until_s = float(last) if last else None
            trajectory = _cut(compiled.trajectory, until_s, start_s)
            onset_s = float(trajectory.times_s[0]) + args.gust_after
            gust = wind.WindSpec(gust=wind.Gust(args.gust_speed, args.gust_from, onset_s, 0.5))
            cases = [("gust", gust)]
            if show != "scale_1000":
                cases += [
                    (
                        f"turbulence seed {seed}",
                        wind.WindSpec(
                            speed_mps=4.0,
                            from_deg=0.0,
                            turbulence=wind.Turbulence(args.turbulence, 10.0, 0.0, seed),
                        ),
                    )
                    for seed in range(args.seeds)
                ]
            label = f"{show} ({compiled.n_drones})"
            if trajectory is not compiled.trajectory:
                label += f" {trajectory.times_s[0]:.0f}–{trajectory.times_s[-1]:.0f} s"
            for case, spec in cases:
                for controller in ("track", "mpc"):
                    _print(
                        label,
                        case,
                        controller,
                        _run(compiled, trajectory, spec, controller, args.period),
                    )


if __name__ == "__main__":
    main()
