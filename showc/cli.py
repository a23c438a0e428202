"""The showc command line: the one place that prints errors and sets exit codes."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer
import typer.core

from showc.commands import logs, mavlink, simulate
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
            stderr.print("interrupted")
            raise typer.Exit(130) from exc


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


@app.command()
def validate(
    script: Annotated[Path, typer.Argument(help="show script (YAML)")],
) -> None:
    """Check a show script without planning: schema, formations, limits, obstacles."""
    from showc.script_file import load_show

    show = load_show(script)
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
        Path, typer.Option("-o", "--output", help="output folder; replaced whole, only on success")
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
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="print only errors")] = False,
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

    # A bar per transition (clusters solved / total); silent when stderr is not a terminal.
    bars = Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=stderr,
        disable=quiet or not stderr.is_terminal,
    )
    tasks: dict[str, Any] = {}

    def progress(label: str, done: int, total: int) -> None:
        if label not in tasks:
            tasks[label] = bars.add_task(f"planning {label}", total=total)
        bars.update(tasks[label], completed=done, total=total)

    options = CompileOptions(
        log_rate_hz=log_rate, progress=progress, workers=workers, scheduler=scheduler
    )
    with bars:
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
    t = report["timing"]
    table.add_row(
        "time: plan / verify / total",
        f"{t['plan_s']:.3f} / {t['verify_s']:.3f} / {t['total_s']:.3f} s",
        "",
    )
    stdout.print(table)
    stdout.print(f"[green]verified[/green]: wrote {output}/", highlight=False)


# The edges' commands (showc/commands/), after the core's own.
for _module in (logs, mavlink, simulate):
    _module.register(app)
