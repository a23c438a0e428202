"""MAVLink commands: `showc upload`, `showc fake-vehicles`, `showc fly`.

Registered on the showc app by `register` (called by showc/cli.py); errors are
ShowcErrors, printed (and turned into exit codes) by the CLI's one handler.
"""

from __future__ import annotations

import time
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from showc.commands.simulate import TurbulenceOption, WindFromOption, WindSpeedOption
from showc.console import stderr, stdout
from showc.errors import LinkError
from showc.names import drone_name

commands = typer.Typer()  # registered on the showc app by `register`

DEFAULT_BASE_PORT = 20000

CompiledDir = Annotated[Path, typer.Argument(help="compiled show folder (from 'showc compile')")]
BasePort = Annotated[
    int, typer.Option("--base-port", help="drone i is udpout:127.0.0.1:(PORT + i), system id i + 1")
]
FleetOption = Annotated[
    Path | None, typer.Option("--fleet", help="fleet file: a connection and system id per drone")
]
KeyOption = Annotated[
    Path | None,
    typer.Option(
        "--signing-key-file", help="MAVLink 2 signing key: 64 hex digits, 32 bytes, or a passphrase"
    ),
]

MinSeparation = Annotated[
    float | None,
    typer.Option(
        "--min-separation",
        min=0.0,
        help="metres: a smaller flown separation is an error (exit 9), not a warning",
    ),
]


def _endpoints(count: int, base_port: int, fleet: Path | None) -> list:
    from showc.mavlink.fleet_file import load_fleet
    from showc.mavlink.upload import default_endpoints

    return load_fleet(fleet, count) if fleet is not None else default_endpoints(count, base_port)


@commands.command()
def upload(
    compiled: CompiledDir,
    base_port: BasePort = DEFAULT_BASE_PORT,
    fleet: FleetOption = None,
    signing_key_file: KeyOption = None,
) -> None:
    """Upload every drone's mission concurrently, read each back and compare item by item.

    On ArduPilot vehicles the parameters of OUT/ardupilot.parm (when the file exists) are set
    and confirmed first. Never arms or moves a drone."""
    from showc.compiled.mission import read_waypoints
    from showc.compiled.params import PARAM_FILE_NAME, read_param_file
    from showc.compiled.show import read_compiled
    from showc.mavlink.protocol import read_signing_key
    from showc.mavlink.upload import upload_fleet

    show = read_compiled(compiled)
    count = show.n_drones
    check = show.missions_check
    if check is not None and not check.passed:
        closest = check.min_separation
        stderr.print(
            f"[yellow]warning[/yellow]: {compiled}: flown in AUTO, these missions' leg model "
            f"comes within {closest.distance_m:.3f} m ({' & '.join(closest.drones)} at "
            f"{closest.t_s or 0.0:.2f} s), under the safety distance "
            f"{show.safety_distance_m:g} m: fly the show with `showc fly` (GUIDED), not in "
            "AUTO. Uploading them anyway.",
            highlight=False,
            soft_wrap=True,
        )
    missions = [
        read_waypoints(compiled / "drones" / f"{drone_name(i)}.waypoints") for i in range(count)
    ]
    param_file = compiled / PARAM_FILE_NAME
    parameters = read_param_file(param_file) if param_file.exists() else ()
    endpoints = _endpoints(count, base_port, fleet)
    key = read_signing_key(signing_key_file) if signing_key_file is not None else None
    started = time.monotonic()
    with Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[phase]}"),
        TimeElapsedColumn(),
        console=stdout,
        transient=count > 40,
    ) as progress:
        tasks = [
            progress.add_task(e.name, total=2 * len(m.items), phase="connecting")
            for e, m in zip(endpoints, missions, strict=True)
        ]

        def reporter(k: int):
            total = len(missions[k].items)

            def report(phase: str, done: int, _total: int) -> None:
                progress.update(
                    tasks[k], completed=done + (total if phase == "read-back" else 0), phase=phase
                )

            return report

        results = upload_fleet(
            endpoints,
            missions,
            signing_key=key,
            per_drone_progress=reporter,
            parameters=parameters,
        )
        for k, result in enumerate(results):
            progress.update(tasks[k], phase="verified" if result.ok else "FAILED")
    elapsed = time.monotonic() - started
    table = Table(title=f"upload to {count} drones ({elapsed:.1f} s)")
    numeric = ("sysid", "items", "time", "resent")
    for column in ("drone", "endpoint", "sysid", "vehicle", "items", "time", "resent", "result"):
        table.add_column(column, justify="right" if column in numeric else "left")
    for r in results:
        table.add_row(
            r.endpoint.name,
            r.endpoint.connection,
            str(r.endpoint.system_id),
            r.vehicle or "?",
            str(r.items),
            f"{r.seconds:.2f} s",
            str(r.resent),
            f"[green]{r.message}[/green]" if r.ok else f"[red]{r.message}[/red]",
        )
    stdout.print(table)
    if parameters:
        set_on = sum(1 for r in results if r.parameters)
        stdout.print(
            f"{param_file}: {len(parameters)} parameters set and confirmed on {set_on} ArduPilot "
            f"vehicles; {sum(1 for r in results if r.ok and not r.parameters)} other vehicles "
            "skipped them",
            highlight=False,
        )
    failed = [r for r in results if not r.ok]
    if failed:
        names = "; ".join(f"{r.endpoint.name}: {r.message}" for r in failed)
        raise LinkError(
            f"{len(failed)} of {count} drones failed: {names}",
            hint="the other drones hold verified missions; fix these and upload again",
        )
    stdout.print(
        f"[green]verified[/green]: every mission read back as stored on {count} drones",
        highlight=False,
    )


class AutopilotName(StrEnum):
    """The fake vehicles' profiles (showc.mavlink.fake.PROFILES), for the command line."""

    ardupilot = "ardupilot"
    generic = "generic"


@commands.command("fake-vehicles")
def fake_vehicles(
    count: Annotated[int, typer.Option("--count", min=1, help="number of vehicles")] = 16,
    base_port: Annotated[
        int, typer.Option("--base-port", help="vehicle i listens on udp 127.0.0.1:(PORT + i)")
    ] = DEFAULT_BASE_PORT,
    show: Annotated[
        Path | None, typer.Option("--show", help="compiled show: put the homes and limits there")
    ] = None,
    loss: Annotated[
        float, typer.Option(min=0, max=1, help="datagram loss probability, each way")
    ] = 0.0,
    duplicate: Annotated[
        float, typer.Option(min=0, max=1, help="datagram duplication probability")
    ] = 0.0,
    reorder: Annotated[
        float, typer.Option(min=0, max=1, help="probability a datagram is overtaken")
    ] = 0.0,
    latency_ms: Annotated[float, typer.Option(min=0, help="one-way latency")] = 0.0,
    no_space_after: Annotated[
        int | None, typer.Option(help="reject uploads with NO_SPACE after K items")
    ] = None,
    reboot_after: Annotated[
        int | None, typer.Option(help="reboot once, K items into an upload")
    ] = None,
    autopilot: Annotated[
        AutopilotName,
        typer.Option(
            "--autopilot",
            help="ardupilot: behave like ArduCopter 4.7 (as measured on SITL); generic: PX4-like",
        ),
    ] = AutopilotName.ardupilot,
    boot_scale: Annotated[
        float,
        typer.Option(
            "--boot-scale",
            min=0.0,
            help="scale the profile's boot timings (ardupilot: home 20 s, arming 45 s); 0: ready at once",
        ),
    ] = 1.0,
    legacy_requests: Annotated[
        bool | None,
        typer.Option(help="request items with MISSION_REQUEST (default: the autopilot's way)"),
    ] = None,
    home_at_seq0: Annotated[
        bool | None,
        typer.Option(
            help="keep the vehicle's own home as mission item 0 (default: the autopilot's)"
        ),
    ] = None,
    signing_key_file: Annotated[
        Path | None,
        typer.Option("--signing-key-file", help="require MAVLink 2 signing with this key"),
    ] = None,
    seed: int = 0,
    telemetry_hz: Annotated[
        float,
        typer.Option(
            "--telemetry-hz",
            min=0.1,
            help="generic: the rate it streams at (ardupilot streams what is requested)",
        ),
    ] = 10.0,
    tcp_base_port: Annotated[
        int | None, typer.Option("--tcp-base-port", help="also listen on tcp 127.0.0.1:(PORT + i)")
    ] = None,
    duration_s: Annotated[
        float | None, typer.Option("--duration", help="stop after this many seconds")
    ] = None,
    record: Annotated[
        Path | None,
        typer.Option(
            "--record", help="write what the vehicles flew as a flight log (needs --show)"
        ),
    ] = None,
    wind: Annotated[
        Path | None,
        typer.Option(
            "--wind",
            help="fly GUIDED as the multicopter model in this wind (YAML: steady, gust, "
            "turbulence, as for simulate); overrides the options below",
        ),
    ] = None,
    wind_speed: WindSpeedOption = 0.0,
    wind_from: WindFromOption = 0.0,
    gust: Annotated[
        str | None,
        typer.Option(help="a gust SPEED:FROM_DEG:ONSET_S:RISE_S, onset in show time (fly's clock)"),
    ] = None,
    turbulence: TurbulenceOption = 0.0,
    wind_seed: Annotated[int, typer.Option(help="turbulence seed")] = 0,
) -> None:
    """Run simulated vehicles on loopback UDP until Ctrl-C (or --duration).

    With --record LOG.mcap the vehicles' simulated states are logged beside the plan, on the
    show clock that `showc fly` sends with its setpoints, and written when the fleet stops,
    Ctrl-C included.
    """
    from showc.commands.simulate import wind_spec
    from showc.compiled.show import read_compiled
    from showc.mavlink.fake import DEFAULT_LIMITS, FakeFleet, Faults, homes_for_show
    from showc.mavlink.protocol import read_signing_key
    from showc.mavlink.recording import FleetRecorder

    homes = None
    limits = DEFAULT_LIMITS
    recorder = None
    if record is not None and show is None:
        raise LinkError(
            "--record needs --show OUT/: the flight log holds the plan beside what was flown"
        )
    if show is not None:
        compiled = read_compiled(show)
        count = compiled.n_drones
        homes = homes_for_show(compiled.origin, compiled.heading_deg, compiled.homes_m)
        limits = compiled.limits
        if record is not None:
            recorder = FleetRecorder(count, compiled.origin, compiled.heading_deg)
    faults = Faults(
        loss=loss,
        duplicate=duplicate,
        reorder=reorder,
        latency_s=latency_ms / 1000,
        no_space_after=no_space_after,
        reboot_after=reboot_after,
        legacy_requests=legacy_requests,
        home_at_seq0=home_at_seq0,
        signing_key=read_signing_key(signing_key_file) if signing_key_file else None,
        seed=seed,
    )
    windy = wind is not None or wind_speed > 0 or gust is not None or turbulence > 0
    spec = wind_spec(wind, wind_speed, wind_from, gust, turbulence, wind_seed) if windy else None
    vehicle_params = read_compiled(show).vehicle if show is not None else None
    with FakeFleet(
        count,
        base_port,
        homes=homes,
        limits=limits,
        faults=faults,
        telemetry_hz=telemetry_hz,
        tcp_base_port=tcp_base_port,
        recorder=recorder,
        autopilot=autopilot.value,
        boot_scale=boot_scale,
        wind=spec,
        vehicle_params=vehicle_params,
    ) as fleet:
        tcp = f", tcp {tcp_base_port}-{tcp_base_port + count - 1}" if tcp_base_port else ""
        stdout.print(
            f"{count} fake vehicles on udp 127.0.0.1:{base_port}-{base_port + count - 1}{tcp} "
            f"(system ids 1-{count}, {fleet.profile.name}); Ctrl-C stops",
            highlight=False,
        )
        if spec is not None:
            stdout.print(f"in wind: {_describe_wind(spec)}", highlight=False)
        boot = fleet.profile.boot.scaled(boot_scale)
        if boot.position_s > 0:
            stdout.print(
                f"booting as {fleet.profile.name} does: missions from {boot.mission_store_s:g} s, "
                f"home from {boot.home_s:g} s, arming from {boot.position_s:g} s "
                "(--boot-scale 0: ready at once)",
                highlight=False,
            )
        deadline = None if duration_s is None else time.monotonic() + duration_s
        try:
            while deadline is None or time.monotonic() < deadline:
                time.sleep(
                    0.1 if deadline is None else max(0.0, min(0.1, deadline - time.monotonic()))
                )
        finally:
            if recorder is not None and record is not None and show is not None:
                fleet.close()  # stop the simulation before reading what it recorded
                _write_recording(record, read_compiled(show), recorder)


def _describe_wind(spec: Any) -> str:
    parts = [f"{spec.speed_mps:g} m/s from {spec.from_deg:g}°"]
    if spec.gust is not None:
        g = spec.gust
        parts.append(
            f"gust {g.speed_mps:g} m/s from {g.from_deg:g}° at t = {g.onset_s:g} s "
            f"(rise {g.rise_s:g} s)"
        )
    if spec.turbulence is not None:
        parts.append(f"turbulence σ {spec.turbulence.intensity_mps:g} m/s")
    return ", ".join(parts) + " (GUIDED flies the multicopter model)"


def _write_recording(path: Path, compiled: Any, recorder: Any) -> None:
    from showc.compiled.mission import read_setpoints
    from showc.mavlink.fly import show_start_s
    from showc.mcaplog.flight import write_flight_log

    if not recorder.telemetry.samples:
        stderr.print(f"no vehicle armed: nothing flown, {path} not written", highlight=False)
        return
    tables = [
        read_setpoints(compiled.folder / "drones" / f"{drone_name(i)}.setpoints.csv")
        for i in range(compiled.n_drones)
    ]
    telemetry, on_show_clock = recorder.on_flight_clock(
        show_start_s(tables), compiled.trajectory.duration_s
    )
    if not on_show_clock:
        stderr.print(
            "no setpoint from showc fly reached the fleet, so it has no show clock: the log "
            "counts show time from the first arming",
            highlight=False,
        )
    write_flight_log(path, compiled, telemetry)
    stdout.print(f"wrote {path} ({len(telemetry.samples)} telemetry samples)", highlight=False)


@commands.command()
def fly(
    compiled: CompiledDir,
    base_port: BasePort = DEFAULT_BASE_PORT,
    fleet: FleetOption = None,
    signing_key_file: KeyOption = None,
    rate_hz: Annotated[
        float, typer.Option("--rate-hz", min=10.0, help="setpoints per second per drone")
    ] = 20.0,
    land: Annotated[
        bool, typer.Option(help="land vertically after the show (when the final formation allows)")
    ] = True,
    record: Annotated[
        Path | None,
        typer.Option("--record", help="write the flight log (MCAP) here, an aborted flight too"),
    ] = None,
    ready_timeout_s: Annotated[
        float,
        typer.Option(
            "--ready-timeout",
            min=1.0,
            help="seconds to wait for every drone's home, EKF, GPS, pre-arm and telemetry",
        ),
    ] = 120.0,
    min_separation_m: MinSeparation = None,
    replan: Annotated[
        bool,
        typer.Option(
            "--replan",
            help="re-plan the next seconds every control period with the MPC from telemetry "
            "(as simulate --controller mpc) and stream its setpoints",
        ),
    ] = False,
    control_period: Annotated[
        float, typer.Option(min=0.02, max=1.0, help="--replan: control period, s")
    ] = 0.1,
    horizon: Annotated[float, typer.Option(min=0.2, max=10.0, help="--replan: horizon, s")] = 2.0,
    drag_feed_forward: Annotated[
        bool,
        typer.Option(
            help="read each drone's wind from its hover tilt before the show and add the drag "
            "its planned velocity makes in it to the acceleration feed-forward (uses the "
            "show's fleet.vehicle drag and mass)"
        ),
    ] = True,
) -> None:
    """Fly the show by streaming position + velocity + acceleration setpoints in GUIDED.

    Waits for every drone to be ready, arms and takes off every drone. Ctrl-C or a lost link
    makes every drone hold position (confirmed by each drone). With --replan the setpoints are
    the MPC's, re-planned every control period from the drones' telemetry."""
    from showc.compiled.show import read_compiled
    from showc.errors import FlightAbortedError
    from showc.mavlink.fly import FlightResult, FlyOptions, fly_show
    from showc.mavlink.protocol import read_signing_key

    show = read_compiled(compiled)
    count = show.n_drones
    endpoints = _endpoints(count, base_port, fleet)
    key = read_signing_key(signing_key_file) if signing_key_file is not None else None
    options = FlyOptions(
        rate_hz=rate_hz,
        land=land,
        ready_timeout_s=ready_timeout_s,
        replan=replan,
        control_period_s=control_period,
        horizon_s=horizon,
        drag_feed_forward=drag_feed_forward,
    )
    try:
        result = fly_show(
            show,
            endpoints,
            signing_key=key,
            options=options,
            log=lambda line: stdout.print(line, highlight=False),
        )
    except FlightAbortedError as aborted:
        if isinstance(aborted.result, FlightResult):
            _flight_summary(show, aborted.result, record, min_separation_m=None)
        raise
    _flight_summary(show, result, record, min_separation_m)


def _flight_summary(
    show: Any, result: Any, record: Path | None, min_separation_m: float | None
) -> None:
    """Write the log (when asked and anything was flown), print the figures, judge separation."""
    from showc.flown import judge_separation

    if record is not None:
        if result.telemetry.samples:
            from showc.mcaplog.flight import write_flight_log

            write_flight_log(record, show, result.telemetry)
        else:
            stderr.print(f"the show had not started: nothing flown, {record} not written")
            record = None
    deviation, worst_drone, worst_t = result.deviation
    separation, a, b, sep_t = result.separation
    safety = show.safety_distance_m
    title = f"flight of {show.name}: {show.n_drones} drones"
    table = Table(title=title + (" (aborted)" if result.aborted else ""))
    table.add_column("figure")
    table.add_column("value", justify="right")
    table.add_column("where")
    table.add_row(
        "worst deviation from the plan",
        f"{deviation:.3f} m" if worst_drone >= 0 else "-",
        f"{drone_name(worst_drone)} at {worst_t:.2f} s" if worst_drone >= 0 else "no telemetry",
    )
    table.add_row(
        "smallest separation flown",
        f"{separation:.3f} m" if a >= 0 else "-",
        f"{drone_name(a)} & {drone_name(b)} at {sep_t:.2f} s (safety {safety} m)" if a >= 0 else "",
    )
    table.add_row("setpoint rate", f"{result.setpoint_rate_hz:.1f} Hz", "per drone")
    if result.replan is not None:
        import numpy as np

        figures = result.replan
        median, p99, worst = figures.summary_ms()
        table.add_row(
            "re-plan time median / p99 / max",
            f"{median:.1f} / {p99:.1f} / {worst:.1f} ms",
            f"{len(figures.replan_s)} re-plans every {figures.period_s * 1000:.0f} ms",
        )
        median, p99, worst = figures.summary_ms(cpu=True)
        table.add_row(
            "re-plan CPU time median / p99 / max",
            f"{median:.1f} / {p99:.1f} / {worst:.1f} ms",
            "the MPC process's own",
        )
        table.add_row(
            "deadline misses",
            str(figures.misses),
            f"re-plans past the {figures.period_s * 1000:.0f} ms period "
            f"({figures.cpu_misses} by CPU time alone); {figures.skipped} instants skipped",
        )
        table.add_row(
            "drones re-planned",
            f"{np.mean(figures.replanned):.1f} on average" if figures.replanned else "-",
            f"{figures.fallbacks} fallbacks to brake and hold",
        )
    table.add_row("telemetry samples", str(len(result.telemetry.samples)), "")
    stdout.print(table)
    for note in result.notes:
        stdout.print(note, highlight=False)
    for hold in result.holds:
        state = "holds" if hold.confirmed else "[red]did not confirm a hold[/red]"
        stdout.print(f"{hold.name}: {state} ({hold.how})", highlight=False)
    if record is not None:
        stdout.print(f"wrote {record}", highlight=False)
    warning = judge_separation(result.separation, safety, min_separation_m)
    if warning:
        stderr.print(f"[yellow]{warning}[/yellow]", highlight=False, soft_wrap=True)


def register(app: typer.Typer) -> None:
    """Add this module's commands to the showc app."""
    app.add_typer(commands)
