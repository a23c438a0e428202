"""Where `fly` loses the plan on ArduCopter SITL: one flight of a show in one wind case, its
flown-minus-planned positions fitted against the plan's velocity and acceleration per axis.

    unshare -rn sh -c 'ip link set lo up && .venv/bin/python bench/sitl_lag.py \
        [SHOW.yaml (default shows/paper_grid_to_circle.yaml)] [--case calm|8|14] [--replan] \
        [--param NAME=VALUE ...]'

Prints the worst deviation and smallest separation, then per show-frame axis the least-squares
fit error = lag × planned velocity + b × planned acceleration + offset (a negative lag: the
drones trail the plan; in SITL's 14 m/s wind without the drag feed-forward, -0.15 s along it),
its R², and the fleet's mean error per half second. `--param` adds SITL parameters to the
case's (e.g. PSC_JERK_XY=5 for ArduCopter's default shaping jerk); `--no-drag-feed-forward`
flies without it.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
import sitl_wind

from showc import simulate as sim
from showc.compile import compile_show
from showc.compiled.show import read_compiled
from showc.flown import planned_positions
from showc.mavlink.fly import FlyOptions


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    root = Path(__file__).resolve().parents[1]
    parser.add_argument("show", nargs="?", default=str(root / "shows/paper_grid_to_circle.yaml"))
    parser.add_argument("--case", default="14", choices=sorted(sitl_wind.CASES))
    parser.add_argument("--replan", action="store_true")
    parser.add_argument("--no-drag-feed-forward", action="store_true")
    parser.add_argument("--param", action="append", default=[], help="NAME=VALUE")
    args = parser.parse_args()
    extra = {name: float(value) for name, value in (p.split("=", 1) for p in args.param)}
    options = FlyOptions(drag_feed_forward=not args.no_drag_feed_forward)
    with tempfile.TemporaryDirectory(prefix="showc-sitl-lag-") as tmp:
        compile_show(Path(args.show), Path(tmp) / "out")
        compiled = read_compiled(Path(tmp) / "out")
        result = sitl_wind.fly_once(
            compiled, sitl_wind.SITL, args.case, args.replan, Path(tmp) / "f", 0, extra, options
        )
    trajectory = compiled.trajectory
    print(
        f"worst deviation {result.deviation[0]:.3f} m, smallest separation {result.separation[0]:.3f} m"
    )
    errors, velocities, accelerations, times = [], [], [], []
    for drone in range(compiled.n_drones):
        t, flown = result.telemetry.track(drone)
        keep = (t >= trajectory.times_s[0]) & (t <= trajectory.times_s[-1])
        t, flown = t[keep], flown[keep]
        errors.append(flown - planned_positions(trajectory, drone, t))
        states = [sim.planned_state(trajectory, x) for x in t]
        velocities.append(np.array([s[1][drone] for s in states]).reshape(-1, 3))
        accelerations.append(np.array([s[2][drone] for s in states]).reshape(-1, 3))
        times.append(t)
    e, v, a, t = (np.concatenate(x) for x in (errors, velocities, accelerations, times))
    for axis, name in enumerate(("x (east)", "y (north)", "z (up)")):
        design = np.column_stack([v[:, axis], a[:, axis], np.ones(len(e))])
        coef, *_ = np.linalg.lstsq(design, e[:, axis], rcond=None)
        residual = e[:, axis] - design @ coef
        spread = float(((e[:, axis] - e[:, axis].mean()) ** 2).sum())
        r2 = 1 - float((residual**2).sum()) / spread if spread > 0 else float("nan")
        print(
            f"{name:10s} lag {coef[0]:+.3f} s, accel {coef[1]:+.3f} s², offset {coef[2]:+.3f} m, "
            f"R² {r2:.2f}, rms {float(np.sqrt((e[:, axis] ** 2).mean())):.3f} m"
        )
    for start in np.arange(trajectory.times_s[0], trajectory.times_s[-1], 0.5):
        window = (t >= start) & (t < start + 0.5)
        if window.any():
            mean = e[window].mean(axis=0)
            worst = float(np.linalg.norm(e[window], axis=1).max())
            print(f"t {start:5.1f} s: mean error {np.round(mean, 3)} m, worst {worst:.3f} m")


if __name__ == "__main__":
    main()
