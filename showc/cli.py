"""The showc command line: the one place that prints errors and sets exit codes."""

from __future__ import annotations

import signal
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Any

import typer
import typer.core

from showc.commands import logs, mavlink, preview, simulate, sitl, skyc
from showc.console import stderr, stdout
from showc.errors import ShowcError


class _ShowcGroup(typer.core.TyperGroup):
    """Turns every ShowcError raised by any command into a message and its exit code."""

    def invoke(self, ctx: Any) -> Any:
        try:
            return super().invoke(ctx)
        except ShowcError as exc:
            stderr.print(
                f"[bold red]error:[/bold red] {exc.format_message()}",
                markup=True,
                highlight=False,
                soft_wrap=True,
            )
            raise typer.Exit(exc.exit_code) from exc
        except KeyboardInterrupt as exc:
            signum = getattr(exc, "signum", signal.SIGINT)
            stderr.print("terminated" if signum == signal.SIGTERM else "interrupted")
            raise typer.Exit(128 + signum) from exc


class _Signalled(KeyboardInterrupt):
    """SIGTERM or SIGINT arrived: unwinds like Ctrl-C, so every `with` block cleans up."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


@contextmanager
def _signals_unwind() -> Iterator[None]:
    """While the block runs, SIGTERM and SIGINT raise `_Signalled` in it (so the staging
    folder is removed and the worker processes are stopped on the way out); a second signal
    during that clean-up is ignored, so it completes."""

    def handler(signum: int, frame: object) -> None:
        for name in (signal.SIGTERM, signal.SIGINT):
            signal.signal(name, signal.SIG_IGN)
        raise _Signalled(signum)

    previous = {name: signal.signal(name, handler) for name in (signal.SIGTERM, signal.SIGINT)}
    try:
        yield
    finally:
        for name, old in previous.items():
            signal.signal(name, old)


app = typer.Typer(
    cls=_ShowcGroup,
    name="showc",
    help="Compile drone light shows into verified, collision-free flight plans.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


@app.callback()
def _main() -> None:
    """Compile drone light shows into verified, collision-free flight plans."""


DataDir = Annotated[
    Path | None,
    typer.Option(
        "--data-dir",
        help="a folder data files (CSV formations) may also come from; by default they must "
        "lie in the script's folder",
    ),
]


@app.command()
def validate(
    script: Annotated[Path, typer.Argument(help="show script (YAML)")],
    data_dir: DataDir = None,
) -> None:
    """Check a show script without planning: schema, formations, limits, obstacles, and
    every duration against the lower bounds the fleet's limits set (what compile checks
    before planning)."""
    from showc.preflight import preflight
    from showc.script_file import load_show

    show = load_show(script, data_dir)
    preflight(show)
    stdout.print(
        f"{script}: valid: '{show.name}', {show.n_drones} drones, "
        f"{len(show.formations)} formations, {len(show.zones)} no-fly zones"
    )


@app.command("compile")
def compile_command(
    script: Annotated[
        Path, typer.Argument(help="show script (YAML), e.g. shows/paper_grid_to_circle.yaml")
    ],
    output: Annotated[
        Path,
        typer.Option(
            "-o",
            "--output",
            help="output folder; replaced whole, only on success, and only when it is absent, "
            "empty or written by an earlier compile",
        ),
    ],
    log_rate: Annotated[
        float,
        typer.Option("--log-rate", min=0.1, max=100.0, help="ticks per second in the MCAP log"),
    ] = 10.0,
    workers: Annotated[
        int | None,
        typer.Option(
            "--workers",
            min=1,
            help="processes for independent clusters and for the drones' files and the log "
            "(default: all cores; 1: in this process)",
        ),
    ] = None,
    scheduler: Annotated[
        str | None, typer.Option("--scheduler", help="plan on a Dask cluster, e.g. tcp://host:8786")
    ] = None,
    time_limit: Annotated[
        float,
        typer.Option(
            "--time-limit",
            min=0.001,
            help="seconds of planning allowed for the whole show (each transition: "
            "planner.transition_time_limit_s); past it, exit 4 with what was reached",
        ),
    ] = 3600.0,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="print only errors")] = False,
    force: Annotated[
        bool,
        typer.Option("--force", help="replace the output folder even if showc did not write it"),
    ] = False,
    data_dir: DataDir = None,
    min_duration: Annotated[
        bool,
        typer.Option(
            "--min-duration",
            help="every transition as transition_s: auto: the shortest duration the limits "
            "allow that plans and verifies (bound, then bisection; in report.json)",
        ),
    ] = False,
) -> None:
    """Plan a show, verify it in continuous time, and write its flight files.

    Writes OUT/report.json (verification figures, planner statistics, timing),
    OUT/drones/drone_NNN.csv (t,x,y,z,vx,vy,vz,ax,ay,az,r,g,b in the show frame, SI units, at
    every planning step), OUT/show.json and a copy of the script. Nothing is written when
    the script is invalid, a transition is infeasible or verification fails: the exit code
    says which (2 script, 3 infeasible, 4 solver, 5 verification, 6 output).
    """
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from showc.compile import CompileOptions, compile_show

    # On a terminal, a bar per transition and repair round (clusters solved / total); off a
    # terminal (CI, ssh, a log file), one line per transition and repair round.
    on_terminal = stderr.is_terminal
    bars = Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=stderr,
        disable=quiet or not on_terminal,
    )
    tasks: dict[str, Any] = {}

    started = time.perf_counter()
    log_lines = not quiet and not stderr.is_terminal  # CI, ssh, a pipe: one line per round

    def progress(label: str, done: int, total: int) -> None:
        if label not in tasks:
            tasks[label] = bars.add_task(f"planning {label}", total=total)
            if log_lines:
                stderr.print(
                    f"[{time.perf_counter() - started:7.1f} s] planning {label}: "
                    f"{total} conflict cluster(s)",
                    highlight=False,
                    soft_wrap=True,
                )
        bars.update(tasks[label], completed=done, total=total)

    options = CompileOptions(
        log_rate_hz=log_rate,
        progress=progress,
        workers=workers,
        scheduler=scheduler,
        force=force,
        data_dir=data_dir,
        time_limit_s=time_limit,
        min_duration=min_duration,
    )
    with _signals_unwind(), bars:
        result = compile_show(script, output, options)
    if not quiet:
        _print_summary(result.report, output)


def _print_summary(report: dict[str, Any], output: Path) -> None:
    from rich.table import Table

    v = report["verification"]
    table = Table(
        title=f"{report['show']}: {report['drones']} drones, {report['duration_s']:.1f} s", box=None
    )
    table.add_column("check")
    table.add_column("value", justify="right")
    table.add_column("limit", justify="right")
    sep = v["min_separation_at"]
    if v["min_separation_m"] is None:  # one drone: no pair to separate
        table.add_row("min separation (continuous)", "no pairs", "")
    else:
        table.add_row(
            "min separation (continuous)",
            f"{v['min_separation_m']:.3f} m",
            f">= {report['safety_distance_m']:.3f} m",
        )
        table.add_row("  between", f"{' & '.join(sep['drones'])} at {sep['t_s']:.2f} s", "")
    if v.get("min_obstacle_clearance_m") is not None:
        table.add_row("min no-fly clearance", f"{v['min_obstacle_clearance_m']:.3f} m", ">= 0")
    table.add_row("max horizontal speed", f"{v['max_speed_xy_mps']:.2f} m/s", "")
    table.add_row(
        "max climb / descent",
        f"{v['max_speed_up_mps']:.2f} / {v['max_speed_down_mps']:.2f} m/s",
        "",
    )
    table.add_row("max acceleration", f"{v['max_accel_mps2']:.2f} m/s²", "")
    table.add_row("terminal error max", f"{v['terminal_error_max_m'] * 1000:.3f} mm", "")
    missions = (report.get("missions") or {}).get("verification")
    if missions and missions.get("min_separation_m") is not None:
        table.add_row(
            "missions in AUTO: min separation",
            f"{missions['min_separation_m']:.3f} m",
            f">= {report['safety_distance_m']:.3f} m",
        )
    t = report["timing"]
    table.add_row(
        "time: plan / verify / total",
        f"{t['plan_s']:.3f} / {t['verify_s']:.3f} / {t['total_s']:.3f} s",
        "",
    )
    stdout.print(table)
    searched = [t for t in report["transitions"] if "duration_search" in t]
    if searched:
        durations = Table(title="shortest transitions (transition_s: auto)", box=None)
        for name in ("transition", "bound", "chosen", "ratio", "tries", "time"):
            durations.add_column(name, justify="left" if name == "transition" else "right")
        for t in searched:
            d = t["duration_search"]
            durations.add_row(
                f"{t['from']} -> {t['to']}",
                f"{d['bound_s']:.2f} s",
                f"{d['chosen_s']:.2f} s",
                "-" if d["ratio_to_bound"] is None else f"{d['ratio_to_bound']:.3f}",
                str(len(d["tries"])),
                f"{d['time_s']:.1f} s",
            )
        stdout.print(durations)
    stdout.print(f"[green]verified[/green]: wrote {output}/", highlight=False)
    if missions and not missions["passed"]:
        at = missions["min_separation_at"]
        stderr.print(
            f"[yellow]warning[/yellow]: flown in AUTO, the missions' leg model comes within "
            f"{missions['min_separation_m']:.3f} m ({' & '.join(at['drones'])} at "
            f"{at['t_s']:.2f} s; {missions['violation_count']} violation(s) in report.json "
            "missions.verification). The plan and its setpoints are verified: fly this show "
            "with `showc fly` (GUIDED), not its .waypoints in AUTO.",
            highlight=False,
            soft_wrap=True,
        )


# The edges' commands (showc/commands/), after the core's own.
for _module in (logs, mavlink, preview, simulate, sitl, skyc):
    _module.register(app)
