"""`showc simulate`: fly a compiled show in closed loop in simulation, under wind."""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
import typer
from pydantic import BaseModel, ConfigDict, Field
from rich.table import Table

from showc.console import stdout
from showc.errors import InputError, Problem
from showc.names import drone_name
from showc.wind import Gust, Turbulence, WindSpec

commands = typer.Typer()  # registered on the showc app by `register`

# the inline wind options (simulate, fake-vehicles)
WindSpeedOption = Annotated[float, typer.Option(help="steady wind speed, m/s")]
WindFromOption = Annotated[float, typer.Option(help="compass bearing the wind blows from")]
TurbulenceOption = Annotated[float, typer.Option(help="turbulence intensity, m/s (σ)")]

Finite = Annotated[float, Field(allow_inf_nan=False, strict=True)]
Speed = Annotated[float, Field(ge=0, le=60, allow_inf_nan=False, strict=True)]
Bearing = Annotated[float, Field(ge=0, lt=360, allow_inf_nan=False, strict=True)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class GustFile(_Strict):
    speed_mps: Speed
    from_deg: Bearing
    onset_s: Finite
    rise_s: Annotated[float, Field(ge=0, le=60, allow_inf_nan=False, strict=True)] = 0.5
    duration_s: Annotated[float, Field(ge=0, allow_inf_nan=True, strict=True)] = math.inf


class TurbulenceFile(_Strict):
    intensity_mps: Annotated[float, Field(ge=0, le=20, allow_inf_nan=False, strict=True)]
    length_scale_m: Annotated[float, Field(gt=0, le=10_000, allow_inf_nan=False, strict=True)] = (
        30.0
    )
    correlation: Annotated[float, Field(ge=0, le=1, allow_inf_nan=False, strict=True)] = 0.0
    seed: Annotated[int, Field(ge=0, strict=True)] = 0


class WindFile(_Strict):
    """A wind file (YAML): `steady: {speed_mps, from_deg}`, `gust: {...}`, `turbulence: {...}`."""

    class Steady(_Strict):
        speed_mps: Speed
        from_deg: Bearing

    steady: Steady | None = None
    gust: GustFile | None = None
    turbulence: TurbulenceFile | None = None

    def spec(self) -> WindSpec:
        return WindSpec(
            speed_mps=self.steady.speed_mps if self.steady else 0.0,
            from_deg=self.steady.from_deg if self.steady else 0.0,
            gust=Gust(**self.gust.model_dump()) if self.gust else None,
            turbulence=Turbulence(**self.turbulence.model_dump()) if self.turbulence else None,
        )


def read_wind_file(path: Path) -> WindSpec:
    """The wind of a YAML file; every problem is an InputError naming the file, line and field."""
    from showc.compiled.mission import read_input_text
    from showc.script_file import read_yaml, validate_model

    if path.is_file() and path.stat().st_size > 1_000_000:
        raise InputError(path, [Problem("", "a wind file must be under 1 MB")])
    data, lines = read_yaml(read_input_text(path), path)
    return validate_model(WindFile, data, path, lines).spec()


def wind_spec(
    wind_file: Path | None,
    wind_speed: float,
    wind_from: float,
    gust: str | None,
    turbulence: float,
    seed: int,
) -> WindSpec:
    """The wind of `--wind FILE`, else of the inline options (simulate, fake-vehicles)."""
    if wind_file is not None:
        return read_wind_file(wind_file)
    gust_spec = None
    if gust is not None:
        try:
            speed, bearing, onset, rise = (float(part) for part in gust.split(":"))
        except ValueError:
            raise InputError(
                "--gust", [Problem("", f"expected SPEED:FROM_DEG:ONSET_S:RISE_S, got '{gust}'")]
            ) from None
        gust_spec = Gust(speed, bearing, onset, rise)
    spec = WindSpec(
        speed_mps=wind_speed,
        from_deg=wind_from,
        gust=gust_spec,
        turbulence=Turbulence(turbulence, seed=seed) if turbulence > 0 else None,
    )
    try:
        spec.check()
    except ValueError as exc:
        raise InputError("--wind options", [Problem("", str(exc))]) from exc
    return spec


@commands.command()
def simulate(
    compiled: Annotated[Path, typer.Argument(metavar="OUT/", help="a folder from showc compile")],
    wind: Annotated[
        Path | None,
        typer.Option("--wind", help="wind file (YAML: steady, gust, turbulence); overrides below"),
    ] = None,
    wind_speed: WindSpeedOption = 0.0,
    wind_from: WindFromOption = 0.0,
    gust: Annotated[
        str | None,
        typer.Option(help="a gust SPEED:FROM_DEG:ONSET_S:RISE_S, e.g. 6:270:1.5:0.5"),
    ] = None,
    turbulence: TurbulenceOption = 0.0,
    seed: Annotated[int, typer.Option(help="turbulence seed")] = 0,
    controller: Annotated[
        Literal["track", "mpc"],
        typer.Option(
            help="track: what an autopilot does with streamed setpoints; mpc: re-plan the "
            "next seconds every control period with SCP from the measured states"
        ),
    ] = "track",
    control_period: Annotated[float, typer.Option(help="control period, s")] = 0.1,
    horizon: Annotated[float, typer.Option(help="MPC horizon, s")] = 2.0,
    record: Annotated[
        Path | None, typer.Option("--record", help="write the simulated flight log (MCAP) here")
    ] = None,
) -> None:
    """Fly the compiled show in closed loop in simulation (no MAVLink): a multicopter model
    with thrust and tilt limits, drag and a thrust lag, in wind."""
    from showc.compiled.show import read_compiled
    from showc.mpc import FleetLimits, MPCController, MPCOptions
    from showc.simulate import PlanTracker, SimulationOptions, flight_figures, fly_closed_loop
    from showc.wind import WindField

    show = read_compiled(compiled)
    spec = wind_spec(wind, wind_speed, wind_from, gust, turbulence, seed)
    if not (0.01 <= control_period <= 1.0):
        raise InputError("--control-period", [Problem("", "must lie in [0.01, 1] s")])
    if not (0.2 <= horizon <= 10.0):
        raise InputError("--horizon", [Problem("", "must lie in [0.2, 10] s")])
    started = time.perf_counter()
    field = WindField(spec, show.n_drones, show.heading_deg)
    options = SimulationOptions(control_period_s=control_period)
    params = show.vehicle
    limits = show.limits
    loop: PlanTracker | MPCController
    if controller == "mpc":
        loop = MPCController(
            show.trajectory,
            params,
            FleetLimits.of(limits),
            show.safety_distance_m,
            show.zones,
            show.fence,
            MPCOptions(horizon_s=horizon, step_s=control_period),
        )
    else:
        loop = PlanTracker(show.trajectory, options.gains)
    flight = fly_closed_loop(show.trajectory, params, field, loop, options)
    figures = flight_figures(flight, show.trajectory, show.zones, show.fence)
    elapsed = time.perf_counter() - started
    table = Table(title=f"simulated flight of {show.name}: {show.n_drones} drones, {controller}")
    table.add_column("figure")
    table.add_column("value", justify="right")
    table.add_column("where")
    i, j = figures.min_separation_pair
    table.add_row(
        "smallest separation flown",
        f"{figures.min_separation_m:.3f} m",
        f"{drone_name(i)} & {drone_name(j)} at {figures.min_separation_t_s:.2f} s "
        f"(safety {show.safety_distance_m} m)"
        if i >= 0
        else "",
    )
    if figures.min_zone_clearance_m is not None:
        table.add_row("no-fly clearance flown", f"{figures.min_zone_clearance_m:.3f} m", ">= 0")
    if figures.min_fence_clearance_m is not None:
        table.add_row("fence clearance flown", f"{figures.min_fence_clearance_m:.3f} m", ">= 0")
    table.add_row(
        "tracking error median / p95 / max",
        f"{figures.tracking_median_m:.3f} / {figures.tracking_p95_m:.3f} / "
        f"{figures.tracking_max_m:.3f} m",
        f"max: {drone_name(figures.tracking_max_drone)} at {figures.tracking_max_t_s:.2f} s",
    )
    for formation, t_s, error in figures.keyframe_errors_m:
        table.add_row(f"formation error: {formation}", f"{error:.3f} m", f"at {t_s:.2f} s")
    if isinstance(loop, MPCController):
        stats = loop.stats
        # wall clock and the process's CPU time of each re-plan: on a loaded machine the
        # wall clock includes the time other processes held the cores, the CPU time does not
        for label, seconds in (("wall", stats.replan_s), ("CPU", stats.replan_cpu_s)):
            replan_ms = np.array(seconds) * 1000
            misses = int(np.sum(replan_ms > control_period * 1000))
            table.add_row(
                f"re-plan time ({label}) median / p99 / max",
                f"{np.median(replan_ms):.1f} / {np.percentile(replan_ms, 99):.1f} / "
                f"{replan_ms.max():.1f} ms",
                f"{misses} of {len(replan_ms)} past the {control_period * 1000:.0f} ms period",
            )
        table.add_row(
            "drones re-planned",
            f"{np.mean(stats.replanned):.1f} on average",
            f"max {max(stats.replanned)}; {stats.fallbacks} fallbacks to brake and hold",
        )
    table.add_row("simulation time", f"{elapsed:.2f} s", f"{len(flight.times_s)} steps")
    stdout.print(table)
    if figures.min_separation_m < show.safety_distance_m:
        stdout.print(
            f"[yellow]warning[/yellow]: flown separation {figures.min_separation_m:.3f} m is "
            f"below the safety distance {show.safety_distance_m} m",
            highlight=False,
        )
    if record is not None:
        from showc.mcaplog.flight import write_flight_log

        write_flight_log(record, show, _telemetry(flight, show.heading_deg))
        stdout.print(f"wrote {record}", highlight=False)


def _telemetry(flight, heading_deg: float, rate_hz: float = 10.0):
    """The simulated flight as telemetry reports at `rate_hz`, stamped on the show clock."""
    from showc.telemetry import FlownTelemetry, TelemetrySample
    from showc.vehicle import attitude_rpy_rad

    every = max(1, round(1.0 / (rate_hz * float(np.diff(flight.times_s[:2])[0]))))
    telemetry = FlownTelemetry(start_epoch_s=time.time(), drones=flight.n_drones)
    for k in range(0, len(flight.times_s), every):
        attitude = attitude_rpy_rad(flight.thrust_mps2[:, k], heading_deg)
        for drone in range(flight.n_drones):
            telemetry.add(
                TelemetrySample(
                    drone=drone,
                    t_s=float(flight.times_s[k]),
                    position_m=flight.positions_m[drone, k].copy(),
                    velocity_mps=flight.velocities_mps[drone, k].copy(),
                    attitude_rpy_rad=attitude[drone],
                    mode="SIM",
                    armed=True,
                    link_quality=1.0,
                )
            )
    return telemetry


def register(app: typer.Typer) -> None:
    """Add this module's commands to the showc app."""
    app.add_typer(commands)
