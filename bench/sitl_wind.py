"""Plain `fly` and `fly --replan` on ArduCopter SITL in its simulated wind, side by side.

    unshare -rn sh -c 'ip link set lo up && .venv/bin/python bench/sitl_wind.py \
        [SHOW.yaml (default sitl_tests/four_drones.yaml)] [--cases calm,8,14] [--sitl BINARY] \
        [--modes plain,replan] [--nice-sitl 10]'

Compiles the script, then for each wind case and each mode starts one fresh SITL per drone
at its home (`showc.mavlink.sitl.SitlFleet`: copter.parm, the show's OUT/ardupilot.parm, the
case's SIM_WIND_SPD / SIM_WIND_DIR / SIM_WIND_TURB as defaults), waits until every drone is
ready to arm, flies the show (plain: the compiled setpoints; --replan: the MPC from
telemetry), lands, and stops the simulators. Fresh instances per flight, because `fly` takes
off only from the homes and lands below the final formation.

Cases (issue 10): `calm` no wind; `8` 8 m/s, turbulence 1 (SIM_WIND_DIR 180, ArduPilot's
default); `14` 14 m/s, turbulence 4, from the east (SIM_WIND_DIR 90: the bearing the wind
comes from). Prints, per case, the worst deviation from the plan and the smallest separation
flown for both modes, and for --replan the re-plan time (median / p99 / max) and deadline
misses, with the load average: on a shared machine the re-plan times are inflated and the
MPC misses its deadlines, which costs it accuracy (the figures say how much). The re-plan
times are given as wall clock and as the MPC process's CPU time (the difference is what the
simulators and the flight's own threads took of the cores meanwhile), the misses both ways; then where
the worst deviation and the smallest separation happened, the instants a late re-plan
skipped, the largest disturbance estimate and how many drones the MPC re-planned on average.
Run it only inside a network namespace that has loopback alone: the simulator binds every
interface.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from showc.compile import compile_show
from showc.compiled.show import read_compiled
from showc.errors import FlightAbortedError
from showc.mavlink.fly import FlightResult, FlyOptions, fly_show
from showc.mavlink.sitl import SitlFleet, homes_geodetic, show_parameters

ROOT = Path(__file__).resolve().parents[1]
SITL = ROOT.parent.parent / "shared" / "sitl" / "arducopter"
if not SITL.exists():
    SITL = Path("/work/shared/sitl/arducopter")
CASES = {  # name: (SIM_WIND_SPD m/s, SIM_WIND_DIR deg it comes from, SIM_WIND_TURB)
    "calm": (0.0, 180.0, 0.0),
    "8": (8.0, 180.0, 1.0),
    "14": (14.0, 90.0, 4.0),
}


def load() -> str:
    return "load average " + " ".join(f"{x:.2f}" for x in os.getloadavg())


def fly_once(
    compiled,
    sitl: Path,
    case: str,
    replan: bool,
    folder: Path,
    nice: int = 0,
    extra_params: dict[str, float] | None = None,
    options: FlyOptions | None = None,
) -> FlightResult:
    speed, direction, turbulence = CASES[case]
    params = {"SIM_WIND_SPD": speed, "SIM_WIND_DIR": direction, "SIM_WIND_TURB": turbulence}
    params |= extra_params or {}
    defaults = [sitl.parent / "copter.parm", *show_parameters(compiled)]
    with SitlFleet(sitl, defaults, homes_geodetic(compiled), folder, params=params) as fleet:
        fleet.wait_ready(240.0, log=lambda m: None)
        for process in fleet.processes:  # the simulators yield the cores to the ground station
            os.setpriority(os.PRIO_PROCESS, process.pid, nice)
        options = replace(
            options or FlyOptions(),
            replan=replan,
            ready_timeout_s=240.0,
            approach_timeout_s=120.0,
        )
        try:
            return fly_show(compiled, fleet.endpoints, options=options, log=print)
        except FlightAbortedError as aborted:
            assert isinstance(aborted.result, FlightResult)
            print(f"  aborted: {aborted}")
            return aborted.result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("show", nargs="?", default=str(ROOT / "sitl_tests" / "four_drones.yaml"))
    parser.add_argument("--cases", default="calm,8,14")
    parser.add_argument("--modes", default="plain,replan")
    parser.add_argument("--sitl", default=str(SITL))
    parser.add_argument(
        "--nice-sitl",
        type=int,
        default=0,
        help="niceness of the simulators once ready (e.g. 10: on a machine with fewer cores "
        "than drones they stand in for the drones' own computers, which do not take the "
        "ground station's cores)",
    )
    args = parser.parse_args()
    sitl = Path(args.sitl)
    if not sitl.exists():
        sys.exit(f"{sitl}: no ArduCopter SITL binary")
    cases = args.cases.split(",")
    modes = args.modes.split(",")
    with tempfile.TemporaryDirectory(prefix="showc-sitl-wind-") as tmp:
        out = Path(tmp) / "out"
        compile_show(Path(args.show), out)
        compiled = read_compiled(out)
        print(f"{compiled.name}: {compiled.n_drones} drones, safety {compiled.safety_distance_m} m")
        rows = []
        for case in cases:
            for mode in modes:
                started = time.monotonic()
                print(f"case {case}, {mode} ({load()})", flush=True)
                result = fly_once(
                    compiled,
                    sitl,
                    case,
                    mode == "replan",
                    Path(tmp) / f"{case}-{mode}",
                    args.nice_sitl,
                )
                rows.append((case, mode, result, time.monotonic() - started, load()))
    print()
    print(
        f"{'case':>5} {'mode':>7} {'worst dev m':>11} {'min sep m':>9} "
        f"{'re-plan wall / CPU med/p99/max ms':>36} {'misses wall/CPU':>16}  load at the end"
    )
    for case, mode, result, _wall, at_end in rows:
        deviation = result.deviation[0]
        separation = result.separation[0]
        replan, misses = "-", "-"
        if result.replan is not None:
            figures = result.replan
            med, p99, worst = figures.summary_ms()
            cpu_med, cpu_p99, cpu_worst = figures.summary_ms(cpu=True)
            replan = (
                f"{med:.0f}/{p99:.0f}/{worst:.0f} / {cpu_med:.0f}/{cpu_p99:.0f}/{cpu_worst:.0f}"
            )
            misses = f"{figures.misses}/{figures.cpu_misses} of {len(figures.replan_s)}"
        flag = " (aborted)" if result.aborted else ""
        print(
            f"{case:>5} {mode:>7} {deviation:>11.3f} {separation:>9.3f} {replan:>36} "
            f"{misses:>16}  {at_end}{flag}"
        )
    print()
    for case, mode, result, _wall, _at_end in rows:
        _, drone, t_dev = result.deviation
        _, a, b, t_sep = result.separation
        line = (
            f"{case} {mode}: worst deviation drone {drone + 1} at {t_dev:.2f} s, smallest "
            f"separation drones {a + 1} & {b + 1} at {t_sep:.2f} s"
        )
        if result.replan is not None:
            figures = result.replan
            line += (
                f"; {figures.skipped} instants skipped, disturbance estimate up to "
                f"{max(figures.disturbance_mps2, default=0.0):.2f} m/s², "
                f"{sum(figures.replanned) / max(1, len(figures.replanned)):.1f} drones "
                f"re-planned on average, {figures.fallbacks} fallbacks"
            )
            slow = [
                f"{t:.1f} s: {wall * 1000:.0f}/{cpu * 1000:.0f} ms"
                for t, wall, cpu in zip(
                    figures.show_t_s, figures.replan_s, figures.replan_cpu_s, strict=True
                )
                if wall > figures.period_s
            ]
            line += f"; late re-plans (wall/CPU): {', '.join(slow) or 'none'}"
        print(line)


if __name__ == "__main__":
    main()
