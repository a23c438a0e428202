"""Closed loop under wind: `track` (an autopilot following the streamed plan) and `mpc`
(re-planning with SCP every control period) side by side.

Cases: the paper's scenario and the bundled 64-drone show under a sudden lateral gust (6 m/s
from t = 1.5 s, 0.5 s rise, from the west unless --gust-from says otherwise) and under seeded
turbulence on a steady wind; the 1,000-drone show with MPC under the gust, to show how
re-plan time grows with the fleet. Prints, per run: smallest separation flown, no-fly and
fence clearance, tracking error (median / p95 / max), final formation error, and for MPC the
re-plan time (median / p99 / max, wall clock) with deadline misses against the period.

    .venv/bin/python bench/wind.py                      # paper + 64 drones, 3 seeds
    .venv/bin/python bench/wind.py --shows paper --seeds 5
    .venv/bin/python bench/wind.py --shows scale_1000 --until 30
"""

from __future__ import annotations

import argparse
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


def _cut(trajectory: ShowTrajectory, until_s: float | None) -> ShowTrajectory:
    """The plan up to until_s (the whole plan without it)."""
    if until_s is None or until_s >= trajectory.times_s[-1]:
        return trajectory
    stop = int(np.searchsorted(trajectory.times_s, until_s)) + 1
    return replace(
        trajectory,
        times_s=trajectory.times_s[:stop],
        positions_m=trajectory.positions_m[:, :stop],
        velocities_mps=trajectory.velocities_mps[:, :stop],
        accelerations_mps2=trajectory.accelerations_mps2[:, : stop - 1],
        colors_rgb=trajectory.colors_rgb[:, :stop],
        segments=tuple(s for s in trajectory.segments if s.stop < stop),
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
            mpc.FleetLimits(
                lim.max_speed_xy_mps,
                lim.max_speed_up_mps,
                lim.max_speed_down_mps,
                lim.max_accel_mps2,
            ),
            compiled.safety_distance_m,
            compiled.zones,
            compiled.fence,
            mpc.MPCOptions(step_s=period_s),
        )
    else:
        loop = sim.PlanTracker(trajectory, sim.TrackGains())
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
    }
    if isinstance(loop, mpc.MPCController):
        replan_ms = np.array(loop.stats.replan_s) * 1000
        row |= {
            "replan_median_ms": float(np.median(replan_ms)),
            "replan_p99_ms": float(np.percentile(replan_ms, 99)),
            "replan_max_ms": float(replan_ms.max()),
            "misses": float(np.sum(replan_ms > period_s * 1000)),
            "instants": float(len(replan_ms)),
            "replanned_mean": float(np.mean(loop.stats.replanned)),
            "fallbacks": float(loop.stats.fallbacks),
        }
    return row


def _print(show: str, case: str, controller: str, row: dict[str, float | str]) -> None:
    text = (
        f"| {show} | {case} | {controller} | {row['separation_m']:.3f} | {row['zone_m']:.3f} "
        f"| {row['fence_m']:.3f} | {row['track_median_m']:.3f} / {row['track_p95_m']:.3f} / "
        f"{row['track_max_m']:.3f} | {row['final_m']:.3f} |"
    )
    if "replan_median_ms" in row:
        text += (
            f" {row['replan_median_ms']:.1f} / {row['replan_p99_ms']:.1f} / "
            f"{row['replan_max_ms']:.1f} | {int(row['misses'])} of {int(row['instants'])} "
            f"| {row['replanned_mean']:.1f} | {int(row['fallbacks'])} |"
        )
    else:
        text += " – | – | – | – |"
    print(text + f" {row['sim_s']:.1f} |", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--shows", default="paper,full_show_64,scale_1000")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--period", type=float, default=0.1, help="control period, s")
    parser.add_argument("--gust-speed", type=float, default=6.0)
    parser.add_argument("--gust-from", type=float, default=270.0)
    parser.add_argument("--turbulence", type=float, default=2.0, help="σ, m/s")
    parser.add_argument(
        "--until", type=float, default=None, help="fly only the first seconds of each show"
    )
    parser.add_argument(
        "--until-1000", type=float, default=30.0, help="seconds of the 1,000-drone show flown"
    )
    args = parser.parse_args()
    print(
        "| show | wind | controller | min separation m | no-fly clearance m | fence clearance m "
        "| tracking median / p95 / max m | final formation error m "
        "| re-plan median / p99 / max ms | deadline misses | drones re-planned | fallbacks "
        "| sim s |"
    )
    print("|" + "---|" * 13)
    with tempfile.TemporaryDirectory() as folder:
        for show in args.shows.split(","):
            out = Path(folder) / show
            compile_show(SCRIPTS[show], out)
            compiled = read_compiled(out)
            until = args.until_1000 if show == "scale_1000" else args.until
            trajectory = _cut(compiled.trajectory, until)
            gust = wind.WindSpec(gust=wind.Gust(args.gust_speed, args.gust_from, 1.5, 0.5))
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
            for case, spec in cases:
                for controller in ("track", "mpc"):
                    _print(
                        f"{show} ({compiled.n_drones})",
                        case,
                        controller,
                        _run(compiled, trajectory, spec, controller, args.period),
                    )


if __name__ == "__main__":
    main()
