"""`show.mcap`: the compiled show as an MCAP log that Foxglove renders without set-up.

Writer: foxglove-sdk (its Rust MCAP writer and native message types): it writes a file with
no server, under Foxglove's exact schema names. Measured on this project's 2-core machine
(shared, load ~2.6), 1,000 drones x 601 ticks of scene, poses, frames and a JSON state
topic, same content both ways: foxglove-sdk 2.6-4.1 s, mcap + mcap-protobuf-support +
foxglove-schemas-protobuf 5.5-8.1 s. JSON payloads go through orjson, which serializes
numpy arrays directly (0.34 ms against 2.9 ms per 1,000-drone tick for the `json` module).

The log is written from the typed compiled show (`showc.compiled.show.CompiledShow`) by
focused modules: `logfile` (the MCAP file), `encode` (the drones' protobuf bytes), `scene`
(the planned topics), `figures` (/verify), `planner` (/planner/stats); this one orchestrates.

Timestamps: log time = publish time = every message's own timestamp, in nanoseconds since
the Unix epoch: show time 0 is the script's `show.start_time` (a time without a zone is
taken as UTC, so the log is the same on every machine), else the whole second at which the
log was written (the compile time); the metadata record says which (`time_base`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from showc.compiled.show import CompiledShow
from showc.mcaplog import NS_PER_S
from showc.mcaplog.logfile import LogWriter, epoch_from_start_time, log_ticks, wrapped_errors
from showc.mcaplog.scene import BlockMap, InProcess, LogSource, SceneLog

# Given the log's entry for report.json (its figures but the file's size, unknown until the
# file is closed), returns report.json's final text, which the log attaches.
FinalReport = Callable[[dict[str, Any]], str]


def write_show_mcap(
    source: LogSource,
    path: Path,
    *,
    log_rate_hz: float = 10.0,
    start_epoch_s: float | None = None,
    pool: BlockMap | None = None,
    final_report: FinalReport | None = None,
) -> dict[str, Any]:
    """Write the compiled show as `path` (an MCAP file); returns its entry for report.json,
    {"mcap": {...}}, with the file's size in bytes.

    start_epoch_s overrides the Unix time of show time 0 (default: the show's start_time, else
    now); `pool` computes the figures of blocks of ticks (default: in this process), the file
    is the same either way. With `final_report`, report.json is attached last, as that
    function finishes it from the log's entry (the compile's report, timing included);
    otherwise the source's report_text is attached with the records.
    """
    path = Path(path)
    show = source.show
    epoch_s = start_epoch_s if start_epoch_s is not None else epoch_from_start_time(show.start_time)
    time_base = (
        "show.start_time"
        if show.start_time is not None and start_epoch_s is None
        else ("given" if start_epoch_s is not None else "compile time")
    )
    if epoch_s is None:
        epoch_s = float(math.floor(time.time()))
    ticks = log_ticks(show.trajectory.duration_s, log_rate_hz)
    epoch_ns = round(epoch_s * NS_PER_S)
    with wrapped_errors(path), LogWriter(path) as log:
        scene = SceneLog(log, source, ticks, epoch_ns)
        log.metadata("time", {"time_base": time_base, "log_rate_hz": repr(float(log_rate_hz))})
        scene.write_records()
        scene.write_blocks(pool or InProcess())
        entry = {
            "file": path.name,
            "messages": log.messages,
            "log_rate_hz": float(log_rate_hz),
            "ticks": len(ticks),
            "time_base": time_base,
            "start_time": datetime.fromtimestamp(epoch_ns / NS_PER_S, tz=UTC).isoformat(),
        }
        if final_report is not None:
            scene.attach_report(final_report({"mcap": entry}))
    return {"mcap": {**entry, "bytes": path.stat().st_size}}


def write_compiled_mcap(
    show: CompiledShow,
    script_text: str,
    path: Path,
    *,
    log_rate_hz: float,
    pool: BlockMap | None,
    final_report: FinalReport,
) -> None:
    """The compile's show.mcap, written last: it attaches report.json as `final_report`
    finishes it (the compile writes the same text as OUT/report.json)."""
    write_show_mcap(
        LogSource(show, script_text, None),
        path,
        log_rate_hz=log_rate_hz,
        pool=pool,
        final_report=final_report,
    )
