"""`showc inspect` and `showc replay`: MCAP logs summarized, and put back on the wire as MAVLink."""

from __future__ import annotations

import threading
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Literal

import typer
from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn
from rich.table import Table

from showc.commands.mavlink import MinSeparation
from showc.console import stderr, stdout
from showc.names import drone_name

if TYPE_CHECKING:
    from showc.mavlink.replay import DroneStream
    from showc.mcaplog.reader import ShowLog

commands = typer.Typer()  # registered on the showc app by `register`

NS_PER_S = 1_000_000_000
Source = Literal["auto", "telemetry", "plan"]


def _log_path(path: Path) -> Path:
    """A compiled folder stands for its show.mcap."""
    return path / "show.mcap" if path.is_dir() and (path / "show.mcap").is_file() else path


@commands.command()
def inspect(
    log_file: Annotated[
        Path,
        typer.Argument(
            metavar="LOG.mcap", help="show.mcap (or its compiled folder) or a flight log"
        ),
    ],
    min_separation_m: MinSeparation = None,
) -> None:
    """Summarize a log: duration, drones, topics; for flight logs the worst deviation from the plan
    and the smallest separation flown (a warning below the show's safety distance)."""
    from showc.flown import deviation_from_plan, judge_separation, min_flown_separation
    from showc.mcaplog.reader import read_log

    log = read_log(_log_path(log_file))
    start = datetime.fromtimestamp(log.start_epoch_ns / NS_PER_S, tz=UTC)
    kind = "flight log" if log.telemetry is not None else "planned show"
    stdout.print(
        f"{log_file}: {kind} of '{log.name}' (showc {log.showc_version})",
        highlight=False,
        soft_wrap=True,
    )
    stdout.print(f"  show start  {start.isoformat()}", highlight=False, soft_wrap=True)
    stdout.print(
        f"  duration    {log.duration_s:.1f} s of log time, {log.planned_duration_s:.1f} s planned",
        highlight=False,
        soft_wrap=True,
    )
    stdout.print(f"  drones      {log.n_drones}", highlight=False, soft_wrap=True)
    if log.planned_minimum is not None:
        m = log.planned_minimum
        stdout.print(
            f"  planned     smallest separation {m.distance_m:.3f} m ({m.pair[0]}, {m.pair[1]}) "
            f"at t = {m.t_s:.2f} s (at the log's ticks)",
            highlight=False,
            soft_wrap=True,
        )
    if log.violation_ticks:
        stdout.print(
            f"  [bold red]violations[/bold red] at {log.violation_ticks} ticks of the plan "
            f"(see /verify)",
            highlight=False,
            soft_wrap=True,
        )
    separation: tuple[float, int, int, float] | None = None
    if log.telemetry is not None:
        reporting = len({s.drone for s in log.telemetry.samples})
        stdout.print(
            f"  telemetry   {len(log.telemetry.samples)} reports from {reporting} drones",
            highlight=False,
            soft_wrap=True,
        )
        worst, drone, t_s = deviation_from_plan(log.planned, log.telemetry)
        if drone >= 0:
            stdout.print(
                f"  deviation   worst {worst:.3f} m from the plan ({drone_name(drone)} at "
                f"t = {t_s:.2f} s)",
                highlight=False,
                soft_wrap=True,
            )
        separation = min_flown_separation(log.telemetry)
        distance, a, b, t_sep = separation
        if a >= 0:
            stdout.print(
                f"  flown       smallest separation {distance:.3f} m ({drone_name(a)}, "
                f"{drone_name(b)}) at t = {t_sep:.2f} s",
                highlight=False,
                soft_wrap=True,
            )
    table = Table("topic", "schema", "encoding", "messages", box=None, pad_edge=False)
    for topic in log.topics:
        table.add_row(topic.topic, topic.schema, topic.encoding, str(topic.messages))
    stdout.print(table)
    if separation is not None:
        warning = judge_separation(separation, log.compiled.safety_distance_m, min_separation_m)
        if warning:
            stderr.print(f"[yellow]{warning}[/yellow]", highlight=False, soft_wrap=True)


@commands.command()
def replay(
    log_file: Annotated[
        Path,
        typer.Argument(
            metavar="LOG.mcap", help="show.mcap (or its compiled folder) or a flight log"
        ),
    ],
    to: Annotated[
        str, typer.Option("--to", help="MAVLink link: udpout:HOST:PORT, tcp:HOST:PORT, ...")
    ] = "udpout:127.0.0.1:14550",
    rate: Annotated[float, typer.Option(help="speed factor: 2 plays twice as fast")] = 1.0,
    loop: Annotated[
        bool, typer.Option("--loop", help="start over at the end, until Ctrl-C")
    ] = False,
    start: Annotated[float | None, typer.Option(help="first show time to send, seconds")] = None,
    end: Annotated[float | None, typer.Option(help="last show time to send, seconds")] = None,
    drones: Annotated[
        str | None, typer.Option(help="drone numbers (= system ids), e.g. 1-4,7")
    ] = None,
    source: Annotated[
        str, typer.Option(help="auto (telemetry if recorded, else the plan), telemetry or plan")
    ] = "auto",
) -> None:
    """Stream each drone's recorded (or planned) state as MAVLink, system id = drone number."""
    from showc.errors import LogError
    from showc.mavlink.replay import describe, open_link, parse_drones
    from showc.mavlink.replay import replay as run_replay
    from showc.mcaplog.reader import read_log

    if source not in ("auto", "telemetry", "plan"):
        raise LogError(f"--source must be auto, telemetry or plan, not '{source}'")
    if start is not None and end is not None and end < start:
        raise LogError(f"--end {end} s is before --start {start} s")
    if not rate > 0:
        raise LogError(f"--rate must be a positive factor, got {rate}")
    log = read_log(_log_path(log_file))
    chosen = parse_drones(drones, log.n_drones) if drones else None
    drone_streams = replay_streams(log, source=source, drones=chosen, start_s=start, end_s=end)  # type: ignore[arg-type]
    link = open_link(to)
    stop = threading.Event()
    stderr.print(
        f"replaying {describe(drone_streams)} to {to} at {rate:g}x"
        + (" (looping; Ctrl-C stops)" if loop else ""),
        highlight=False,
        soft_wrap=True,
    )
    progress = Progress(
        TextColumn("replay"),
        BarColumn(),
        TextColumn("{task.percentage:>3.0f}%"),
        TimeRemainingColumn(),
        console=stderr,
        disable=not stderr.is_terminal,
        transient=True,
    )
    try:
        with progress:
            task = progress.add_task("replay", total=1.0)
            stats = run_replay(
                drone_streams,
                link,
                rate=rate,
                loop=loop,
                stop=stop,
                progress=lambda done: progress.update(task, completed=done),
            )
    except KeyboardInterrupt:
        stderr.print("stopped")
        raise typer.Exit(0) from None
    finally:
        link.close()
    stdout.print(
        f"sent {stats.messages} messages ({stats.samples} states, {stats.loops} pass"
        f"{'es' if stats.loops != 1 else ''}) in {stats.wall_s:.2f} s",
        highlight=False,
        soft_wrap=True,
    )


def replay_streams(
    log: ShowLog,
    *,
    source: Source = "auto",
    drones: list[int] | None = None,
    start_s: float | None = None,
    end_s: float | None = None,
) -> list[DroneStream]:
    """What each chosen drone of a log sends: its telemetry (or plan) within [start, end], as
    the MAVLink sender's arrays. The log is read here; the sender never sees it."""
    from showc.errors import LogError
    from showc.mavlink.replay import (
        ShowFrame,
        check_system_ids,
        plan_tracks,
        streams,
        telemetry_tracks,
        within,
    )

    use_telemetry = source == "telemetry" or (source == "auto" and log.telemetry is not None)
    if use_telemetry and log.telemetry is None:
        raise LogError(
            f"{log.path}: --source telemetry, but the log holds no telemetry (it is a plan)"
        )
    chosen = list(range(log.n_drones)) if drones is None else drones
    check_system_ids(chosen, log.n_drones, str(log.path))
    if log.telemetry is not None and use_telemetry:
        tracks = telemetry_tracks(log.telemetry, chosen)
    else:
        tracks = plan_tracks(log.planned, log.show.heading_deg, chosen)
    tracks = [within(track, start_s, end_s) for track in tracks]
    if not any(len(track.times_s) for track in tracks):
        window = (
            f" between {start_s} s and {end_s} s"
            if start_s is not None or end_s is not None
            else ""
        )
        raise LogError(
            f"{log.path}: nothing to replay{window}; the log spans "
            f"{(log.first_ns - log.start_epoch_ns) / 1e9:.1f} s to "
            f"{(log.last_ns - log.start_epoch_ns) / 1e9:.1f} s of show time"
        )
    frame = ShowFrame(log.show.origin, log.show.heading_deg, log.show.homes_m)
    return streams(tracks, frame, str(log.path))


def register(app: typer.Typer) -> None:
    """Add this module's commands to the showc app."""
    app.add_typer(commands)
