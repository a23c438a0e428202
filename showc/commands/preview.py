"""`showc preview`: render a compiled show's animation with its lights (GIF or MP4)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

import typer

from showc.console import stdout

commands = typer.Typer()  # registered on the showc app by `register`


@commands.command()
def preview(
    compiled: Annotated[Path, typer.Argument(metavar="OUT/", help="a folder from showc compile")],
    output: Annotated[
        Path | None,
        typer.Option(
            "-o", "--output", help="preview.gif or preview.mp4 (default: OUT/preview.gif)"
        ),
    ] = None,
    fps: Annotated[
        float, typer.Option("--fps", min=1.0, max=60.0, help="frames per second")
    ] = 10.0,
    view: Annotated[
        Literal["top", "side", "3d"],
        typer.Option("--view", help="top (x-y), side (x-z, from the south) or 3d"),
    ] = "3d",
    width: Annotated[
        int,
        typer.Option(
            "--width", min=160, max=3840, help="pixels; the height is 3/4 of it (multiples of 16)"
        ),
    ] = 640,
) -> None:
    """Render the compiled show as an animation: every drone at its exact position in its LED
    colour on a dark background, one frame every 1/fps s of show time."""
    from showc.compiled.show import read_compiled
    from showc.emit.preview import write_preview

    show = read_compiled(compiled)
    target = output if output is not None else compiled / "preview.gif"
    w = max(16, width // 16 * 16)
    size = (w, max(16, round(w * 3 / 4 / 16) * 16))
    frames = write_preview(show, target, fps=fps, view=view, size=size)
    stdout.print(
        f"wrote {target}: {frames} frames at {fps:g} fps, {size[0]}x{size[1]}, {view} view",
        highlight=False,
        soft_wrap=True,
    )


def register(app: typer.Typer) -> None:
    """Add this module's commands to the showc app."""
    app.add_typer(commands)
