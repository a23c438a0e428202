"""`showc import SHOW.skyc -o OUT/`: a Skybrush show as a verified, compiled showc folder."""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer

from showc.console import stderr, stdout
from showc.errors import InputError, Problem, VerificationError

MAX_REPAIR_ROUNDS = 4


def _origin(text: str | None) -> tuple[float, float, float] | None:
    if text is None:
        return None
    parts = text.split(",")
    try:
        values = [float(p) for p in parts]
    except ValueError:
        values = []
    if len(values) not in (2, 3) or not (-90 <= values[0] <= 90 and -180 <= values[1] <= 180):
        raise InputError(
            "--origin",
            [Problem("", f"expected LAT,LON[,ALT_AMSL] in degrees and metres, got '{text}'")],
        )
    return (values[0], values[1], values[2] if len(values) == 3 else 0.0)


def _separation_lines(verification: Any) -> list[str]:
    """Every pair the verifier found too close: which drones, how close, when."""
    from showc.names import drone_name

    lines = []
    for v in sorted(
        (v for v in verification.violations if v.kind == "separation"), key=lambda v: v.t_s
    ):
        i, j = v.drones
        lines.append(
            f"{drone_name(i)} & {drone_name(j)}: {v.value:.3f} m apart at t = {v.t_s:.2f} s "
            f"(limit {v.limit:g} m)"
        )
    return lines


def _failed(verification: Any, replanned: bool) -> VerificationError:
    pairs = _separation_lines(verification)
    message = verification.failure_message()
    if pairs:
        message += "\nseparation conflicts:\n" + "\n".join(f"  {line}" for line in pairs)
    if replanned:
        hint = "the re-planned show still fails; nothing was written"
    elif pairs:
        hint = "--replan re-plans the drones of each conflict with showc's SCP; nothing was written"
    else:
        hint = (
            "these are the file's own paths: limits a .skyc does not state come from the options "
            "(--max-accel, --min-altitude, ...); nothing was written"
        )
    return VerificationError(
        message, violations=[v.message for v in verification.violations], hint=hint
    )


def import_skyc(
    source: Path,
    output: Path,
    settings: Any,
    *,
    replan: bool = False,
    force: bool = False,
    workers: int | None = None,
) -> dict[str, Any]:
    """Read, verify (and with `replan` repair) a `.skyc` show and write it as compile does."""
    from showc import __version__
    from showc.compile import CompileOptions, planner_settings, write_outputs
    from showc.compiled.show import SCHEMA_VERSION
    from showc.emit.compiled import check_replaceable
    from showc.skyc.convert import plan_from_skyc, skyc_from_plan, validation_of
    from showc.skyc.file import read_skyc
    from showc.skyc.repair import repair_conflicts
    from showc.verify import verify

    t0 = time.perf_counter()
    skyc = read_skyc(source)
    if skyc.origin is None and settings.origin is None:
        raise InputError(
            source,
            [Problem("environment.location", "the show has no geographic origin")],
            hint="give one with --origin LAT,LON[,ALT_AMSL]",
        )
    check_replaceable(output, force)
    t1 = time.perf_counter()
    imported = plan_from_skyc(skyc, settings)
    show, trajectory = imported.show, imported.trajectory
    verification = verify(show, trajectory)
    t2 = time.perf_counter()
    first = verification
    rounds: list[dict[str, Any]] = []
    if not verification.passed and replan:
        pad_s = 1.0
        for _ in range(MAX_REPAIR_ROUNDS):
            if not any(v.kind == "separation" for v in verification.violations):
                break  # what is left is the file's own speeds, accelerations or altitudes
            trajectory, clusters = repair_conflicts(show, trajectory, verification, pad_s)
            verification = verify(show, trajectory)
            rounds.append(
                {
                    "window_pad_s": pad_s,
                    "clusters": [c.to_report() for c in clusters],
                    "violations_after": verification.violation_count,
                }
            )
            if verification.passed:
                break
            pad_s *= 2.0
    t3 = time.perf_counter()
    if not verification.passed:
        raise _failed(verification, replan)
    bound = float(imported.deviation_bound_m.max(initial=0.0))
    worst = int(np.argmax(imported.deviation_bound_m)) if len(imported.deviation_bound_m) else 0
    separation = verification.to_report().get("min_separation_m")
    report: dict[str, Any] = {
        "schema_version": SCHEMA_VERSION,
        "showc_version": __version__,
        "show": show.name,
        "script": None,
        "passed": True,
        "drones": show.n_drones,
        "duration_s": trajectory.duration_s,
        "safety_distance_m": show.safety_distance_m,
        "verification": verification.to_report(),
        "transitions": [],
        "planner": planner_settings(show),
        "import": {
            "source": str(source),
            "format": "skyc version 1",
            "title": skyc.title,
            "frame": "skyc NWU turned by its orientation = showc show frame with heading_deg "
            f"{show.heading_deg:g} (coordinates unchanged)",
            "origin_from": imported.origin_source,
            "limits_from": imported.sources,
            "step_s": show.timeline.step_s,
            "sampling": (
                "each Bézier path sampled as the ZOH double integrator on the show's step "
                "(per step the acceleration that best meets the path's position and velocity at "
                "the step's end); the bound is the largest distance between the sampled and the "
                "Bézier path at any instant (measured at 8 points per step and every breakpoint, "
                "plus max|p''| δ²/8 between them)"
            ),
            "deviation_bound_m": bound,
            "deviation_bound_drone": worst,
            "deviation_bound_per_drone_m": imported.deviation_bound_m.round(9).tolist(),
            "skyc_min_separation_lower_bound_m": (
                None if separation is None or (replan and rounds) else separation - 2.0 * bound
            ),
            "first_verification_passed": first.passed,
            "first_verification_violations": [v.to_report() for v in first.violations],
            "replan_rounds": rounds,
        },
        "timing": {"load_s": t1 - t0, "verify_s": t2 - t1, "plan_s": t3 - t2, "total_s": t3 - t0},
    }
    if rounds:
        export = skyc_from_plan(show, trajectory)  # the repaired plan, exactly
    else:
        origin = skyc.origin or (show.latitude_deg, show.longitude_deg, show.altitude_amsl_m)
        export = replace(skyc, validation=validation_of(show), origin=origin)
    write_outputs(
        show,
        trajectory,
        report,
        output,
        CompileOptions(workers=workers, force=force),
        t0,
        skyc=export,
    )
    return report


def register(app: typer.Typer) -> None:
    @app.command("import")
    def import_command(
        source: Annotated[Path, typer.Argument(help="a Skybrush compiled show (.skyc)")],
        output: Annotated[
            Path,
            typer.Option(
                "-o", "--output", help="output folder, written as `showc compile` writes it"
            ),
        ],
        replan: Annotated[
            bool,
            typer.Option(
                "--replan", help="re-plan the drones of every separation conflict with showc's SCP"
            ),
        ] = False,
        step: Annotated[
            float,
            typer.Option("--step", min=0.01, max=1.0, help="sampling step of the trajectories, s"),
        ] = 0.1,
        safety_distance: Annotated[
            float | None,
            typer.Option(
                "--safety-distance",
                min=0.01,
                help="centre-to-centre, m (default: the file's minDistance, else 3)",
            ),
        ] = None,
        max_speed_xy: Annotated[
            float | None,
            typer.Option("--max-speed-xy", min=0.01, help="m/s (default: the file's, else 8)"),
        ] = None,
        max_speed_up: Annotated[
            float | None,
            typer.Option("--max-speed-up", min=0.01, help="m/s (default: the file's, else 3)"),
        ] = None,
        max_speed_down: Annotated[
            float | None,
            typer.Option("--max-speed-down", min=0.01, help="m/s (default: the file's, else 3)"),
        ] = None,
        max_accel: Annotated[
            float, typer.Option("--max-accel", min=0.01, help="m/s² (a .skyc states none)")
        ] = 6.0,
        min_altitude: Annotated[
            float, typer.Option("--min-altitude", min=0.0, help="lowest altitude in flight, m")
        ] = 2.0,
        max_altitude: Annotated[
            float | None,
            typer.Option("--max-altitude", min=0.1, help="m (default: the file's, else 150)"),
        ] = None,
        origin: Annotated[
            str | None,
            typer.Option(
                "--origin", help="LAT,LON[,ALT_AMSL] when the file has no geographic origin"
            ),
        ] = None,
        workers: Annotated[
            int | None, typer.Option("--workers", min=1, help="processes for writing")
        ] = None,
        force: Annotated[
            bool, typer.Option("--force", help="replace OUT even if showc did not write it")
        ] = False,
        quiet: Annotated[bool, typer.Option("--quiet", "-q", help="print only errors")] = False,
    ) -> None:
        """Turn a Skybrush .skyc show into a compiled showc folder (drone CSVs, missions,
        setpoints, show.mcap, report.json, show.skyc), verified in continuous time: exit 5
        naming every pair too close unless --replan repairs them, 2 for a bad file."""
        from showc.skyc.convert import ImportSettings

        settings = ImportSettings(
            step_s=step,
            safety_distance_m=safety_distance,
            max_speed_xy_mps=max_speed_xy,
            max_speed_up_mps=max_speed_up,
            max_speed_down_mps=max_speed_down,
            max_accel_mps2=max_accel,
            min_altitude_m=min_altitude,
            max_altitude_m=max_altitude,
            origin=_origin(origin),
        )
        report = import_skyc(source, output, settings, replan=replan, force=force, workers=workers)
        if quiet:
            return
        v, imp = report["verification"], report["import"]
        sep = v["min_separation_m"]
        stdout.print(
            f"{report['show']}: {report['drones']} drones, {report['duration_s']:.1f} s; "
            f"min separation {'n/a' if sep is None else f'{sep:.3f} m'} (>= {report['safety_distance_m']:g} m); "
            f"sampled within {imp['deviation_bound_m'] * 1000:.1f} mm of the .skyc paths",
            highlight=False,
        )
        if imp["replan_rounds"]:
            stderr.print(
                f"re-planned {sum(len(r['clusters']) for r in imp['replan_rounds'])} conflict cluster(s)"
            )
        stdout.print(f"[green]verified[/green]: wrote {output}/", highlight=False)
