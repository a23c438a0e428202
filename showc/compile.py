"""`showc compile`: script -> plan -> independent verification -> output folder.

The edge that ties the numerical core to files: nothing is written unless the plan
verified, and the output folder appears whole (see `showc.emit.compiled.staged_output`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from showc import __version__
from showc.compiled.show import SCHEMA_VERSION, compiled_from_documents
from showc.emit.compiled import (
    check_replaceable,
    json_text,
    show_metadata,
    staged_output,
    write_json,
)
from showc.errors import VerificationError
from showc.preflight import preflight
from showc.script_file import load_show
from showc.show.model import Show
from showc.trajectory import ShowTrajectory

if TYPE_CHECKING:
    from showc.plan.show_plan import MapFn, PlanResult, ProgressFn
    from showc.skyc.file import SkycShow
    from showc.verify import Verification

# The planner, the verifier and the writers are imported when a show gets that far, so that
# a script or an output folder that is refused is refused without loading them.

# An emitter adds files to the staging folder and returns entries for report.json.
Emitter = Callable[[Show, ShowTrajectory, dict[str, Any], Path], dict[str, Any] | None]


@dataclass
class CompileOptions:
    log_rate_hz: float = 10.0
    progress: ProgressFn | None = None
    workers: int | None = None  # None: all cores
    scheduler: str | None = None  # a Dask scheduler address, e.g. tcp://host:8786
    time_limit_s: float | None = None  # planning the whole show; None: the planner's default
    extra_emitters: list[Emitter] = field(default_factory=list)
    force: bool = False  # replace the output folder even when showc did not write it
    data_dir: Path | None = None  # data files may also lie here (besides the script's folder)
    min_duration: bool = False  # every transition_s as "auto": the shortest that verifies


@dataclass(frozen=True)
class CompileResult:
    show: Show
    plan: PlanResult
    verification: Verification
    report: dict[str, Any]
    output: Path


def planner_settings(show: Show) -> dict[str, Any]:
    settings = show.planner.model_dump()
    settings["barrier_reduction_note"] = (
        "Clarabel does not expose a fixed barrier reduction: its predictor-corrector chooses the centring "
        "per iteration. The value is recorded, not applied."
    )
    return settings


def build_report(
    show: Show, plan: PlanResult, verification: Verification, timing: dict[str, float]
) -> dict[str, Any]:
    return {
        "schema_version": SCHEMA_VERSION,
        "showc_version": __version__,
        "show": show.name,
        "script": str(show.script_path) if show.script_path else None,
        "passed": verification.passed,
        "drones": show.n_drones,
        "duration_s": plan.trajectory.duration_s,
        "safety_distance_m": show.safety_distance_m,
        "verification": verification.to_report(),
        "transitions": [t.to_report() for t in plan.transitions],
        "planner": planner_settings(show),
        "timing": timing,
    }


def plan_and_verify(
    show: Show,
    progress: ProgressFn | None = None,
    map_fn: MapFn | None = None,
    time_limit_s: float | None = None,
) -> tuple[PlanResult, Verification, dict[str, float]]:
    """The in-process core: plan the show, verify it independently; raises on an unsafe plan.
    `map_fn` runs the cluster jobs (default: in this process)."""
    from showc.plan.show_plan import plan_show, serial_map
    from showc.verify import verify

    t0 = time.perf_counter()
    plan = plan_show(show, progress, map_fn or serial_map, time_limit_s)
    t1 = time.perf_counter()
    verification = verify(show, plan.trajectory)
    t2 = time.perf_counter()
    if not verification.passed:
        raise VerificationError(
            verification.failure_message(),
            violations=[v.message for v in verification.violations],
            hint="lengthen the transitions, increase formation spacing, or relax the limits; nothing was written",
        )
    timing = {
        "assign_s": plan.assign_s,
        "plan_s": plan.plan_s,
        "verify_s": t2 - t1,
        "total_s": t2 - t0,
    }
    return plan, verification, timing


def compile_show(
    script: Path, output: Path, options: CompileOptions | None = None
) -> CompileResult:
    options = options or CompileOptions()
    t0 = time.perf_counter()
    show = load_show(script, options.data_dir)
    if options.min_duration:
        from showc.plan.duration import every_transition_auto

        show = every_transition_auto(show)
    # Everything that needs no planner first: a show that cannot work is refused at once, and
    # an output folder we may not replace before minutes of planning.
    preflight(show)
    check_replaceable(Path(output), options.force)
    load_s = time.perf_counter() - t0
    from showc.parallel import cluster_runner

    with cluster_runner(options.workers, options.scheduler) as map_fn:
        plan, verification, timing = plan_and_verify(
            show, options.progress, map_fn, options.time_limit_s
        )
    timing = {"load_s": load_s, **timing}
    report = build_report(show, plan, verification, timing)
    write_outputs(show, plan.trajectory, report, Path(output), options, t0)
    return CompileResult(show, plan, verification, report, Path(output))


def write_outputs(
    show: Show,
    trajectory: ShowTrajectory,
    report: dict[str, Any],
    output: Path,
    options: CompileOptions,
    started_s: float,
    skyc: SkycShow | None = None,
) -> None:
    """Write the compiled folder of a verified plan: built in a staging folder beside
    `output` and renamed into place whole; show.mcap last, with report.json attached as the
    folder holds it (timing.emit_s and timing.total_s, since `started_s`, a
    time.perf_counter(), measured when the log's ticks are written). show.skyc is `skyc`
    when given (an imported show's own curves), else the plan's exact export."""
    from showc.emit.drones import write_drone_files
    from showc.emit.html import write_report_html
    from showc.emit.pool import EmitPool
    from showc.mcaplog.writer import write_compiled_mcap
    from showc.skyc.convert import skyc_from_plan
    from showc.skyc.file import write_skyc

    t_emit = time.perf_counter()
    # The pool closes (its running jobs finish) before the staging folder is renamed or removed.
    with staged_output(output, options.force) as stage, EmitPool(show, options.workers) as pool:
        (stage / "show.yaml").write_text(show.script_text, encoding="utf-8")
        meta = show_metadata(show, trajectory, __version__)
        write_json(stage / "show.json", meta)
        report["outputs"] = {
            "trajectories": "drones/drone_NNN.csv",
            "show": "show.json",
            "script": "show.yaml",
            "missions": "drones/drone_NNN.waypoints, drones/drone_NNN.plan",
            "setpoints": "drones/drone_NNN.setpoints.csv",
            "skyc": "show.skyc",
        }
        write_skyc(stage / "show.skyc", skyc or skyc_from_plan(show, trajectory))
        report.update(write_drone_files(show, trajectory, stage / "drones", pool))
        for emitter in options.extra_emitters:
            extra = emitter(show, trajectory, report, stage)
            if extra:
                report["outputs"].update(extra)

        final: list[str] = []  # report.json's text, as show.mcap attaches it

        def final_report(log_entry: dict[str, Any]) -> str:
            report["outputs"].update(log_entry)
            report["timing"]["emit_s"] = time.perf_counter() - t_emit
            report["timing"]["total_s"] = time.perf_counter() - started_s
            final.append(json_text(report))
            return final[-1]

        # The log carries the report's planner and verification figures, and the final report.
        compiled = compiled_from_documents(stage, meta, report, trajectory, json_text(meta))
        report["outputs"].update(write_report_html(compiled, stage / "report.html"))
        write_compiled_mcap(
            compiled,
            show.script_text,
            stage / "show.mcap",
            log_rate_hz=options.log_rate_hz,
            pool=pool,
            final_report=final_report,
        )
        (stage / "report.json").write_text(final[-1], encoding="utf-8")
