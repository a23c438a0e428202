"""`showc sitl`: ArduCopter SITL instances at a compiled show's homes, and their fleet file.

Registered on the showc app by `register` (called by showc/cli.py); errors are ShowcErrors,
printed (and turned into exit codes) by the CLI's one handler.
"""

from __future__ import annotations

import signal
import time
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.table import Table

from showc.console import stderr, stdout
from showc.errors import LinkError

commands = typer.Typer()  # registered on the showc app by `register`


def _parse_params(values: list[str]) -> dict[str, float]:
    params = {}
    for value in values:
        name, _, number = value.partition("=")
        try:
            params[name.strip().upper()] = float(number)
        except ValueError:
            raise LinkError(
                f"--param {value!r}: expected NAME=NUMBER, e.g. WPNAV_RADIUS=50"
            ) from None
        if not name.strip():
            raise LinkError(f"--param {value!r}: expected NAME=NUMBER, e.g. WPNAV_RADIUS=50")
    return params


def _stop_on_sigterm() -> None:
    """SIGTERM (e.g. `kill` from a script) stops the simulators as Ctrl-C does."""

    def handler(_signum: int, _frame: Any) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, handler)


@commands.command()
def sitl(
    compiled: Annotated[Path, typer.Argument(help="compiled show folder: the drones' homes")],
    binary: Annotated[
        Path, typer.Option("--sitl", help="ArduCopter SITL binary, e.g. ../shared/sitl/arducopter")
    ],
    fleet_file: Annotated[
        Path, typer.Option("--fleet-file", help="write the fleet file here once all are ready")
    ],
    defaults: Annotated[
        list[Path] | None,
        typer.Option("--defaults", help="parameter defaults file(s), e.g. copter.parm"),
    ] = None,
    param: Annotated[
        list[str] | None, typer.Option("--param", help="NAME=VALUE for every instance")
    ] = None,
    work_dir: Annotated[
        Path | None,
        typer.Option("--work-dir", help="one folder per instance here (default: a temp folder)"),
    ] = None,
    speedup: Annotated[float, typer.Option("--speedup", min=0.1, help="simulation speed")] = 1.0,
    ready_timeout_s: Annotated[
        float, typer.Option("--ready-timeout", min=1.0, help="seconds to wait for readiness")
    ] = 240.0,
    duration_s: Annotated[
        float | None, typer.Option("--duration", help="stop after this many seconds")
    ] = None,
) -> None:
    """Start one ArduCopter SITL per drone at its home, with the --defaults files, then the
    show's OUT/ardupilot.parm, then --param; when every one is ready to arm
    (home set, EKF and GPS good, pre-arm checks passing) write the fleet file, then run until
    Ctrl-C (or SIGTERM, or --duration).

    Refuses to run unless this process is in a network namespace with only loopback
    (the simulator binds every interface): unshare -rn sh -c 'ip link set lo up && showc sitl ...'."""
    from showc.compiled.show import read_compiled
    from showc.mavlink.sitl import (
        SitlFleet,
        homes_geodetic,
        require_loopback_namespace,
        show_parameters,
    )

    require_loopback_namespace()
    show = read_compiled(compiled)
    fleet_file.unlink(missing_ok=True)  # it appears only when this run's instances are ready
    _stop_on_sigterm()
    fleet = SitlFleet(
        binary,
        [*(defaults or []), *show_parameters(show)],
        homes_geodetic(show),
        work_dir,
        params=_parse_params(param or []),
        speedup=speedup,
    )
    count = fleet.count
    try:
        with fleet:
            stdout.print(
                f"started {count} ArduCopter SITL instances in {fleet.folder} (logs there); "
                "waiting until each is ready to arm",
                highlight=False,
            )
            started = time.monotonic()
            states = fleet.wait_ready(
                ready_timeout_s, log=lambda line: stdout.print(line, highlight=False)
            )
            table = Table(title=f"{count} SITL vehicles ready ({time.monotonic() - started:.0f} s)")
            for column in ("drone", "connection", "sysid", "home", "EKF", "pre-arm"):
                table.add_column(
                    column, justify="left" if column in ("drone", "connection") else "right"
                )
            for e, s in zip(fleet.endpoints, states, strict=True):
                table.add_row(
                    e.name,
                    e.connection,
                    str(e.system_id),
                    f"{s.home_s:.1f} s",
                    f"{s.ekf_s:.1f} s",
                    f"{s.prearm_s:.1f} s",
                )
            stdout.print(table)
            fleet.write_fleet_file(fleet_file)
            stdout.print(
                f"wrote {fleet_file}: showc upload/fly {compiled} --fleet {fleet_file}; "
                "Ctrl-C stops the simulators",
                highlight=False,
            )
            deadline = None if duration_s is None else time.monotonic() + duration_s
            while deadline is None or time.monotonic() < deadline:
                for k in range(count):
                    fleet.check_alive(k)
                time.sleep(0.5)
    except KeyboardInterrupt:
        stderr.print("stopping the simulators", highlight=False)
    finally:
        fleet_file.unlink(missing_ok=True)
    stdout.print(f"stopped {count} SITL instances", highlight=False)


def register(app: typer.Typer) -> None:
    """Add this module's commands to the showc app."""
    app.add_typer(commands)
