"""Flight logs: the planned scene and what the drones reported, in one MCAP file.

The plan is logged at the trajectory's own samples, so a reader rebuilds it exactly and the
deviation `showc inspect` computes equals the one `showc fly` printed (`showc.flown`).
Show time 0 is the flight clock's `telemetry.start_epoch_s`.

Topics besides the planned ones (see `showc.mcaplog`):
  /telemetry/drone_NNN  JSON  every report of one drone, show frame
  /flown/scene          foxglove.SceneUpdate  where each drone was at each planned tick; a
                        drone not reporting at a tick is deleted there (so every tick names
                        every drone that ever reported)
  /flown/deviation      JSON  distance flown - planned per drone at each planned tick
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from foxglove.channels import SceneUpdateChannel
from foxglove.messages import (
    Color,
    Pose,
    Quaternion,
    SceneEntity,
    SceneEntityDeletion,
    SceneEntityDeletionType,
    SceneUpdate,
    SpherePrimitive,
    Vector3,
)

from showc.compiled.show import CompiledShow
from showc.errors import OutputError
from showc.flown import finite_tracks
from showc.mcaplog import NS_PER_S, SHOW_FRAME, TELEMETRY_PREFIX
from showc.mcaplog.encode import DRONE_DIAMETER_M
from showc.mcaplog.logfile import LogWriter, foxglove_timestamp, json_stamp, wrapped_errors
from showc.mcaplog.scene import LogSource, PlannedScene
from showc.names import drone_name
from showc.telemetry import FlownTelemetry, TelemetrySample

TOPIC_FLOWN_SCENE = "/flown/scene"
TOPIC_FLOWN_DEVIATION = "/flown/deviation"
FLOWN_COLOR = (0.85, 0.85, 0.85, 0.6)  # flown spheres: translucent grey beside the lit plan

_VECTOR = {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3}
TELEMETRY_SCHEMA: dict[str, Any] = {
    "title": "showc.Telemetry",
    "description": "One report of one drone, converted to the show frame (ENU before heading).",
    "type": "object",
    "properties": {
        "timestamp": {
            "type": "object",
            "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}},
        },
        "t_s": {"type": "number", "description": "seconds since show start"},
        "drone": {"type": "integer", "description": "0-based; MAVLink system id drone + 1"},
        "position_m": _VECTOR,
        "velocity_mps": _VECTOR,
        "attitude_rpy_rad": {
            **_VECTOR,
            "description": "roll, pitch, yaw (yaw clockwise from north)",
        },
        "mode": {"type": "string"},
        "armed": {"type": "boolean"},
        "link_quality": {"type": ["number", "null"], "description": "0-1 over the last second"},
    },
    "required": ["timestamp", "t_s", "drone", "position_m", "velocity_mps", "attitude_rpy_rad"],
}


DEVIATION_SCHEMA: dict[str, Any] = {
    "title": "showc.FlownDeviation",
    "description": "Distance between where each drone was (its reports interpolated to this planned "
    "tick) and its plan; null for a drone not reporting then. `showc inspect` reports the worst "
    "deviation at the reports themselves.",
    "type": "object",
    "properties": {
        "timestamp": {
            "type": "object",
            "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}},
        },
        "t_s": {"type": "number"},
        "max_deviation_m": {"type": ["number", "null"]},
        "worst_drone": {"type": ["string", "null"]},
        "deviation_m": {"type": "array", "items": {"type": ["number", "null"]}},
    },
    "required": ["timestamp", "t_s", "deviation_m"],
}


def _deviations(flown: dict[int, np.ndarray], planned_m: np.ndarray) -> np.ndarray:
    """Per tick and drone, |flown - planned| (T, n); NaN where a drone is not reporting."""
    out = np.full(planned_m.shape[:2], np.nan)
    for drone, track in flown.items():
        if drone < planned_m.shape[1]:
            out[:, drone] = np.linalg.norm(track - planned_m[:, drone], axis=1)
    return out


def _script_text(compiled: CompiledShow) -> str:
    try:
        return (compiled.folder / "show.yaml").read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return ""  # the log still holds show.json; the script is a courtesy


def _flown_positions(telemetry: FlownTelemetry, ticks_s: np.ndarray) -> dict[int, np.ndarray]:
    """Per reporting drone, its position (T, 3) at the ticks (NaN outside its reports)."""
    out = {}
    for drone, (times, positions) in sorted(finite_tracks(telemetry).items()):
        if not 0 <= drone < telemetry.drones:
            continue
        at = np.stack([np.interp(ticks_s, times, positions[:, axis]) for axis in range(3)], axis=-1)
        at[(ticks_s < times[0]) | (ticks_s > times[-1])] = np.nan
        out[drone] = at
    return out


def _telemetry_payload(sample: TelemetrySample, ns: int) -> dict[str, Any]:
    return {
        "timestamp": json_stamp(ns),
        "t_s": float(sample.t_s),
        "drone": int(sample.drone),
        "position_m": np.asarray(sample.position_m, dtype=float),
        "velocity_mps": np.asarray(sample.velocity_mps, dtype=float),
        "attitude_rpy_rad": np.asarray(sample.attitude_rpy_rad, dtype=float),
        "mode": str(sample.mode),
        "armed": bool(sample.armed),
        "link_quality": float(sample.link_quality),
    }


def write_flight_log(path: Path, compiled: CompiledShow, telemetry: FlownTelemetry) -> None:
    """Write the flight log `path`: the compiled plan and the flown telemetry, in time order."""
    path = Path(path)
    trajectory = compiled.trajectory
    if telemetry.drones < 1:
        raise OutputError(f"cannot write {path}: the telemetry names no drones")
    source = LogSource(compiled, _script_text(compiled), compiled.report_json_text)
    ticks = trajectory.times_s
    epoch_ns = round(telemetry.start_epoch_s * NS_PER_S)
    samples = sorted(telemetry.samples, key=lambda s: s.t_s)
    sample_ns = [epoch_ns + round(s.t_s * NS_PER_S) for s in samples]
    if sample_ns and sample_ns[0] < 0:
        raise OutputError(
            f"cannot write {path}: a telemetry sample lies before 1970 (start_epoch_s "
            f"{telemetry.start_epoch_s}, t_s {samples[0].t_s})"
        )
    flown = _flown_positions(telemetry, ticks)
    size = Vector3(x=DRONE_DIAMETER_M, y=DRONE_DIAMETER_M, z=DRONE_DIAMETER_M)
    identity = Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
    grey = Color(r=FLOWN_COLOR[0], g=FLOWN_COLOR[1], b=FLOWN_COLOR[2], a=FLOWN_COLOR[3])

    with wrapped_errors(path), LogWriter(path) as log:
        scene = PlannedScene(log, source, ticks, epoch_ns)
        log.metadata("time", {"time_base": "flight clock (telemetry.start_epoch_s)"})
        log.metadata(
            "flight",
            {
                "drones": str(telemetry.drones),
                "samples": str(len(samples)),
                "reporting_drones": str(len(flown)),
            },
        )
        channels = {
            d: log.json_channel(f"{TELEMETRY_PREFIX}{drone_name(d)}", TELEMETRY_SCHEMA)
            for d in sorted({s.drone for s in samples})
        }
        flown_scene = SceneUpdateChannel(TOPIC_FLOWN_SCENE, context=log.context)
        deviation_channel = log.json_channel(TOPIC_FLOWN_DEVIATION, DEVIATION_SCHEMA)
        deviations = _deviations(flown, scene.states["position_m"])
        scene.write_records()
        next_sample = 0
        for j in range(len(ticks)):
            tick_ns = int(scene.tick_ns[j])
            while next_sample < len(samples) and sample_ns[next_sample] <= tick_ns:
                sample = samples[next_sample]
                log.log_json(
                    channels[sample.drone],
                    _telemetry_payload(sample, sample_ns[next_sample]),
                    sample_ns[next_sample],
                )
                next_sample += 1
            scene.write_tick(j)
            stamp = foxglove_timestamp(tick_ns)
            entities = []
            deletions = []
            for d, track in flown.items():
                entity_id = f"flown_{drone_name(d)[6:]}"
                p = track[j].tolist()
                if np.isnan(p[0]):  # not reporting now: its sphere goes (a viewer keeps it else)
                    deletions.append(
                        SceneEntityDeletion(
                            timestamp=stamp, type=SceneEntityDeletionType.MatchingId, id=entity_id
                        )
                    )
                    continue
                entities.append(
                    SceneEntity(
                        timestamp=stamp,
                        frame_id=SHOW_FRAME,
                        id=entity_id,
                        spheres=[
                            SpherePrimitive(
                                pose=Pose(
                                    position=Vector3(x=p[0], y=p[1], z=p[2]), orientation=identity
                                ),
                                size=size,
                                color=grey,
                            )
                        ],
                    )
                )
            flown_scene.log(SceneUpdate(deletions=deletions, entities=entities), log_time=tick_ns)
            log.messages += 1
            row = deviations[j]
            reporting = np.isfinite(row)
            worst = int(np.nanargmax(row)) if reporting.any() else -1
            log.log_json(
                deviation_channel,
                {
                    "timestamp": json_stamp(tick_ns),
                    "t_s": float(ticks[j]),
                    "max_deviation_m": float(row[worst]) if worst >= 0 else None,
                    "worst_drone": drone_name(worst) if worst >= 0 else None,
                    "deviation_m": row,  # NaN is written as null
                },
                tick_ns,
            )
        for index in range(next_sample, len(samples)):
            sample = samples[index]
            log.log_json(
                channels[sample.drone],
                _telemetry_payload(sample, sample_ns[index]),
                sample_ns[index],
            )
