"""The showc command line: the one place that prints errors and sets exit codes."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import click
import typer
import typer.core
from rich.console import Console

from showc.errors import ShowcError

stderr = Console(stderr=True)
stdout = Console()


class _ShowcGroup(typer.core.TyperGroup):
    """Turns every ShowcError raised by any command into a message and its exit code."""

    def invoke(self, ctx: click.Context) -> Any:
        try:
            return super().invoke(ctx)
        except ShowcError as exc:
            stderr.print(f"[bold red]error:[/bold red] {exc.format_message()}", markup=True, highlight=False,
                         soft_wrap=True)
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
    stdout.print(f"{script}: valid: '{show.name}', {show.n_drones} drones, "
                 f"{len(show.formations)} formations, {len(show.zones)} no-fly zones")


# Commands from the edges register themselves here (one import per module).
