"""`show.mcap`: the compiled show as an MCAP log that Foxglove renders without set-up.

Writer: foxglove-sdk (its Rust MCAP writer and native message types): it writes a file with
no server, under Foxglove's exact schema names. Measured on this project's 2-core machine
(shared, load ~2.6), 1,000 drones x 601 ticks of scene, poses, frames and a JSON state
topic, same content both ways: foxglove-sdk 2.6-4.1 s, mcap + mcap-protobuf-support +
foxglove-schemas-protobuf 5.5-8.1 s. JSON payloads go through orjson, which serializes
numpy arrays directly (0.34 ms against 2.9 ms per 1,000-drone tick for the `json` module).
The drones' part of /scene and /drones/poses is encoded here from arrays, to the bytes the
SDK's message types give (they cost a Python object per drone and value); the ticks go in
blocks whose states, figures and messages are computed on the emit pool (`write_blocks`).

Timestamps: log time = publish time = every message's own timestamp, in nanoseconds since
the Unix epoch: show time 0 is the script's `show.start_time` (a time without a zone is
taken as UTC, so the log is the same on every machine), else the whole second at which the
log was written (the compile time); the metadata record says which (`time_base`).
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import foxglove
import numpy as np
import orjson
from foxglove.channels import FrameTransformChannel
from foxglove.mcap import MCAPCompression, MCAPWriteOptions
from foxglove.messages import (
    Color,
    CylinderPrimitive,
    FrameTransform,
    LinePrimitive,
    LinePrimitiveLineType,
    Point3,
    Pose,
    PosesInFrame,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    TextPrimitive,
    Timestamp,
    Vector3,
)

from showc import __version__
from showc.emit.compiled import show_metadata
from showc.emit.pool import EmitPool
from showc.errors import OutputError
from showc.flown import min_separation
from showc.mcaplog import (
    LOG_FORMAT_VERSION,
    METADATA_NAME,
    ROOT_FRAME,
    SHOW_FRAME,
    TOPIC_PLANNER,
    TOPIC_POSES,
    TOPIC_SCENE,
    TOPIC_STATE,
    TOPIC_TF,
    TOPIC_VERIFY,
)
from showc.names import drone_name
from showc.show.model import Show
from showc.trajectory import ShowTrajectory

DRONE_DIAMETER_M = 0.5  # the sphere drawn for a drone (its body and light, not its safety envelope)
ZONE_COLOR = (0.9, 0.1, 0.1, 0.35)
FENCE_COLOR = (1.0, 0.85, 0.1, 1.0)
LABEL_COLOR = (1.0, 1.0, 1.0, 1.0)
NS_PER_S = 1_000_000_000
_JSON = orjson.OPT_SERIALIZE_NUMPY

_TIMESTAMP_SCHEMA = {
    "type": "object",
    "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}},
}
_VECTORS = {
    "type": "array",
    "items": {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3},
}
STATE_SCHEMA: dict[str, Any] = {
    "title": "showc.DroneStates",
    "description": "Planned state of every drone at one instant, show frame (ENU before heading). "
    "Row i belongs to drone_{i+1:03d} (MAVLink system id i+1).",
    "type": "object",
    "properties": {
        "timestamp": _TIMESTAMP_SCHEMA,
        "t_s": {"type": "number", "description": "seconds since show start"},
        "position_m": _VECTORS,
        "velocity_mps": _VECTORS,
        "acceleration_mps2": {
            **_VECTORS,
            "description": "constant until the next trajectory sample",
        },
        "color_rgb": {**_VECTORS, "description": "LED colour, floats 0-1"},
    },
    "required": [
        "timestamp",
        "t_s",
        "position_m",
        "velocity_mps",
        "acceleration_mps2",
        "color_rgb",
    ],
}
PLANNER_SCHEMA: dict[str, Any] = {
    "title": "showc.PlannerIteration",
    "description": "One SCP iteration of one transition (iteration 0: the initial guess), "
    "logged at the transition's start.",
    "type": "object",
    "properties": {
        "timestamp": _TIMESTAMP_SCHEMA,
        "transition": {"type": "integer"},
        "label": {"type": "string"},
        "iteration": {"type": "integer"},
        "iterations": {"type": "integer"},
        "cost": {"type": ["number", "null"]},
        "trust_radius_m": {"type": ["number", "null"]},
        "objective": {"type": ["number", "null"]},
        "solve_s": {"type": ["number", "null"]},
        "build_s": {"type": ["number", "null"]},
        "ip_iterations": {"type": ["number", "null"]},
        "status": {"type": ["string", "null"]},
    },
    "required": ["timestamp", "transition", "iteration"],
}
VERIFY_SCHEMA: dict[str, Any] = {
    "title": "showc.VerifyTick",
    "description": "Safety figures of the plan at this instant (the compile's verifier checks "
    "continuous time; these are the values at the log's ticks).",
    "type": "object",
    "properties": {
        "timestamp": _TIMESTAMP_SCHEMA,
        "t_s": {"type": "number"},
        "min_separation_m": {"type": ["number", "null"]},
        "closest_pair": {"type": "array", "items": {"type": "string"}},
        "min_zone_clearance_m": {"type": ["number", "null"]},
        "min_fence_clearance_m": {"type": ["number", "null"]},
        "max_altitude_m": {"type": "number"},
        "max_speed_mps": {"type": "number"},
        "violations": {"type": "array", "items": {"type": "string"}},
    },
    "required": ["timestamp", "t_s", "violations"],
}


@dataclass(frozen=True)
class LogSource:
    """What a log is written from: the compiled show as data (show.json layout), not objects."""

    meta: dict[str, Any]  # `showc.emit.compiled.show_metadata` layout
    trajectory: ShowTrajectory
    report: dict[str, Any]
    script_text: str


def epoch_from_start_time(start_time: datetime | str | None) -> float | None:
    """Unix seconds of the show's start; a time without a zone is taken as UTC."""
    if start_time is None:
        return None
    when = datetime.fromisoformat(start_time) if isinstance(start_time, str) else start_time
    if when.tzinfo is None:
        when = when.replace(tzinfo=UTC)
    return when.timestamp()


def log_ticks(duration_s: float, rate_hz: float) -> np.ndarray:
    """Tick times 0, 1/rate, ... up to and including the show's end (T,)."""
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise OutputError(f"the log rate must be a positive number of hertz, got {rate_hz}")
    count = math.floor(duration_s * rate_hz + 1e-9) + 1
    ticks = np.arange(count) / rate_hz
    if duration_s - ticks[-1] > 1e-9:
        ticks = np.append(ticks, duration_s)
    return ticks


def foxglove_timestamp(ns: int) -> Timestamp:
    return Timestamp(ns // NS_PER_S, ns % NS_PER_S)


def json_stamp(ns: int) -> dict[str, int]:
    return {"sec": ns // NS_PER_S, "nsec": ns % NS_PER_S}


def _color(rgba: tuple[float, float, float, float]) -> Color:
    return Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])


def _finite_or_none(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


class LogWriter:
    """One MCAP file written through foxglove-sdk; whole or absent (written aside, then renamed)."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self.messages = 0
        self._context = foxglove.Context()  # our own: never the SDK's global one
        self._partial = self.path.with_name(f".{self.path.name}.partial-{os.getpid()}")
        self._writer: foxglove.mcap.MCAPWriter | None = None

    def __enter__(self) -> LogWriter:
        # zstd level 1 in the writing thread: on the shared 2-core machine (load ~2.8) the bench
        # took 4.2 s this way, 5.0 s at level 3, 5.2-6.5 s with the SDK's compression threads,
        # for a file 6 % larger than level 3's.
        options = MCAPWriteOptions(
            compression=MCAPCompression.Zstd, profile="", compression_level=1, compression_threads=0
        )
        try:
            self._writer = foxglove.open_mcap(
                self._partial, allow_overwrite=True, context=self._context, writer_options=options
            )
        except Exception as exc:  # the SDK raises its own (Rust) error types
            raise OutputError(f"cannot create {self.path}: {exc}") from exc
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        assert self._writer is not None
        try:
            self._writer.close()
            if exc_type is None:
                os.replace(self._partial, self.path)
        except Exception as error:
            if exc_type is None:
                raise OutputError(f"cannot write {self.path}: {error}") from error
        finally:
            if self._partial.exists():
                self._partial.unlink()

    @property
    def context(self) -> foxglove.Context:
        return self._context

    def json_channel(self, topic: str, schema: dict[str, Any]) -> foxglove.Channel:
        return foxglove.Channel(topic, schema=schema, context=self._context)

    def log_json(self, channel: foxglove.Channel, payload: dict[str, Any], ns: int) -> None:
        self.log_bytes(channel, orjson.dumps(payload, option=_JSON), ns)

    def log_bytes(self, channel: foxglove.Channel, message: bytes, ns: int) -> None:
        """A message already encoded in the channel's encoding."""
        channel.log(message, log_time=ns)
        self.messages += 1

    def metadata(self, name: str, values: dict[str, str]) -> None:
        assert self._writer is not None
        self._writer.write_metadata(name, values)

    def attach(self, name: str, media_type: str, data: bytes, ns: int) -> None:
        assert self._writer is not None
        self._writer.attach(
            log_time=ns, create_time=ns, name=name, media_type=media_type, data=data
        )


def _accel_at(trajectory: ShowTrajectory, k: np.ndarray) -> np.ndarray:
    """`ShowTrajectory.accel_rows()[:, k]` (n, T, 3) without the fleet's copy: the row after
    the last interval is zero."""
    accel = trajectory.accelerations_mps2
    intervals = accel.shape[1]
    if intervals == 0:
        return np.zeros((trajectory.n_drones, len(k), 3))
    out = accel[:, np.minimum(k, intervals - 1)]
    out[:, k >= intervals] = 0.0
    return out


def _states_at(trajectory: ShowTrajectory, ticks_s: np.ndarray) -> dict[str, np.ndarray]:
    """Exact ZOH states at the ticks, (T, n, 3) each, C-ordered for per-tick serialization."""
    times = trajectory.times_s
    last_interval = max(len(times) - 2, 0)
    k = np.clip(np.searchsorted(times, ticks_s, side="right") - 1, 0, last_interval)
    tau = (ticks_s - times[k])[None, :, None]
    # Past the last sample the drones rest (the final row of accel_rows is zero).
    at_end = ticks_s >= times[-1]
    k_accel = np.where(at_end, len(times) - 1, k)
    a = _accel_at(trajectory, k)
    positions = (
        trajectory.positions_m[:, k] + trajectory.velocities_mps[:, k] * tau + 0.5 * a * tau**2
    )
    velocities = trajectory.velocities_mps[:, k] + a * tau
    positions[:, at_end] = trajectory.positions_m[:, -1:]
    velocities[:, at_end] = trajectory.velocities_mps[:, -1:]
    colour_k = np.clip(np.searchsorted(times, ticks_s + 1e-9, side="right") - 1, 0, len(times) - 1)
    return {
        "position_m": np.ascontiguousarray(positions.transpose(1, 0, 2)),
        "velocity_mps": np.ascontiguousarray(velocities.transpose(1, 0, 2)),
        "acceleration_mps2": np.ascontiguousarray(
            _accel_at(trajectory, k_accel).transpose(1, 0, 2)
        ),
        "color_rgb": np.ascontiguousarray(
            np.clip(trajectory.colors_rgb[:, colour_k], 0.0, 1.0).transpose(1, 0, 2)
        ),
    }


def _zone_clearance(meta: dict[str, Any], positions_m: np.ndarray) -> np.ndarray:
    """Smallest horizontal distance outside any no-fly cylinder at each tick (T,); +inf without zones."""
    out = np.full(positions_m.shape[0], np.inf)
    for zone in meta.get("no_fly_zones") or []:
        horizontal = np.linalg.norm(positions_m[..., :2] - np.asarray(zone["center_m"]), axis=-1)
        clearance = horizontal - float(zone["radius_m"])
        z = positions_m[..., 2]
        z_min = -np.inf if zone.get("z_min_m") is None else float(zone["z_min_m"])
        z_max = np.inf if zone.get("z_max_m") is None else float(zone["z_max_m"])
        clearance = np.where((z < z_min) | (z > z_max), np.inf, clearance)
        out = np.minimum(out, clearance.min(axis=1))
    return out


def _fence_clearance(meta: dict[str, Any], positions_m: np.ndarray) -> np.ndarray:
    """Smallest distance inside the geofence prism at each tick (T,); +inf without a fence."""
    fence = meta.get("geofence")
    if not fence:
        return np.full(positions_m.shape[0], np.inf)
    vertices = np.asarray(fence["polygon_m"], dtype=float)  # counter-clockwise (see show.model)
    edges = np.roll(vertices, -1, axis=0) - vertices
    normals = np.stack([edges[:, 1], -edges[:, 0]], axis=-1)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    offsets = np.einsum("ij,ij->i", normals, vertices)
    inside = (offsets - positions_m[..., :2] @ normals.T).min(axis=-1)
    if fence.get("ceiling_m") is not None:
        inside = np.minimum(inside, float(fence["ceiling_m"]) - positions_m[..., 2])
    return inside.min(axis=1)


def _static_entities(meta: dict[str, Any]) -> dict[str, Any]:
    """Primitives drawn on every tick: no-fly cylinders and the geofence, in the show frame."""
    ceiling = float(meta["limits"]["max_altitude_m"])
    cylinders = []
    for zone in meta.get("no_fly_zones") or []:
        bottom = 0.0 if zone.get("z_min_m") is None else float(zone["z_min_m"])
        top = ceiling if zone.get("z_max_m") is None else float(zone["z_max_m"])
        cx, cy = (float(c) for c in zone["center_m"])
        diameter = 2.0 * float(zone["radius_m"])
        cylinders.append(
            CylinderPrimitive(
                pose=Pose(
                    position=Vector3(x=cx, y=cy, z=0.5 * (bottom + top)),
                    orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0),
                ),
                size=Vector3(x=diameter, y=diameter, z=top - bottom),
                bottom_scale=1.0,
                top_scale=1.0,
                color=_color(ZONE_COLOR),
            )
        )
    lines = []
    fence = meta.get("geofence")
    if fence:
        top = ceiling if fence.get("ceiling_m") is None else float(fence["ceiling_m"])
        corners = [(float(x), float(y)) for x, y in fence["polygon_m"]]
        identity = Pose(
            position=Vector3(x=0.0, y=0.0, z=0.0),
            orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0),
        )

        def fence_line(kind: LinePrimitiveLineType, points: list[Point3]) -> LinePrimitive:
            return LinePrimitive(
                type=kind,
                pose=identity,
                thickness=2.0,
                scale_invariant=True,
                color=_color(FENCE_COLOR),
                points=points,
            )

        for z in (0.0, top):  # the outline on the ground and at the ceiling
            lines.append(
                fence_line(
                    LinePrimitiveLineType.LineLoop, [Point3(x=x, y=y, z=z) for x, y in corners]
                )
            )
        uprights = [Point3(x=x, y=y, z=z) for x, y in corners for z in (0.0, top)]
        lines.append(fence_line(LinePrimitiveLineType.LineList, uprights))
    return {"cylinders": cylinders, "lines": lines, "label_height_m": ceiling}


def _segment_labels(meta: dict[str, Any], ticks_s: np.ndarray) -> list[str]:
    """The label of the segment flown at each tick (the later one on a boundary)."""
    segments = meta.get("segments") or []
    if not segments:
        return [""] * len(ticks_s)
    starts = np.array([float(s["t_start_s"]) for s in segments])
    index = np.clip(np.searchsorted(starts, ticks_s + 1e-9, side="right") - 1, 0, len(segments) - 1)
    labels = []
    for s in segments:
        if s["kind"] == "hold":
            labels.append(str(s["target"]))
        else:
            labels.append(f"{s['kind']}: {s['source']} -> {s['target']}")
    return [labels[i] for i in index]


# Per-iteration figures of a transition in report.json, and what they are called in the log.
_ITERATION_FIGURES = {
    "cost": "cost",
    "objective": "objective",
    "trust_radius_m": "trust_radius_m",
    "solve_s": "solve_s",
    "build_s": "build_s",
    "ip_iterations": "ip_iterations",
    "solver_status": "status",
}


def _iteration_rows(transition: dict[str, Any]) -> list[dict[str, Any]]:
    """One row per SCP iteration; row 0 is the initial guess when a figure has one more entry.

    The report may be partial: a list shorter than the iterations leaves the rest null, a
    scalar (e.g. one solver_status for the whole transition) applies to every iteration.
    """
    counted = transition.get("scp_iterations")
    lists = {
        key: list(v)
        for key in _ITERATION_FIGURES
        if isinstance(v := transition.get(key), list | tuple)
    }
    if isinstance(counted, int) and not isinstance(counted, bool):
        iterations = counted
    else:
        iterations = max((len(v) for v in lists.values()), default=0)
    with_guess = any(len(v) == iterations + 1 for v in lists.values())
    rows = []
    for j in range(0 if with_guess else 1, iterations + 1):
        row: dict[str, Any] = {"iteration": j, "iterations": iterations}
        for key, name in _ITERATION_FIGURES.items():
            value = transition.get(key)
            if key in lists:
                index = j if len(lists[key]) == iterations + 1 else j - 1
                value = lists[key][index] if 0 <= index < len(lists[key]) else None
            elif j == 0:
                value = None  # a scalar describes the iterations, not the initial guess
            row[name] = None if value is None else (str(value) if name == "status" else value)
        rows.append(row)
    return rows


def _planned_segment(
    segments: list[dict[str, Any]], cursor: int, transition: dict[str, Any]
) -> int | None:
    """Index of the segment a report transition planned: the next planned segment (a transition,
    or the landing that a 'wall -> homes' transition becomes) from `cursor` leaving its source."""
    planned = [
        k
        for k in range(cursor, len(segments))
        if segments[k].get("kind") in ("transition", "landing")
    ]
    source = transition.get("from")
    for k in planned:
        if source is None or segments[k].get("source") == source:
            return k
    return planned[0] if planned else None


def _planner_messages(
    meta: dict[str, Any], report: dict[str, Any], ticks_s: np.ndarray
) -> dict[int, list[dict[str, Any]]]:
    """Per tick index, the SCP iterations of the transitions starting there."""
    segments = list(meta.get("segments") or [])
    out: dict[int, list[dict[str, Any]]] = {}
    cursor = 0
    for number, transition in enumerate(report.get("transitions") or []):
        if not isinstance(transition, dict):
            continue
        k = _planned_segment(segments, cursor, transition)
        segment = segments[k] if k is not None else None
        cursor = k + 1 if k is not None else cursor
        start_s = float(segment["t_start_s"]) if segment else 0.0
        tick = min(int(np.searchsorted(ticks_s, start_s - 1e-9)), len(ticks_s) - 1)
        if "from" in transition and "to" in transition:
            label = f"{transition['from']} -> {transition['to']}"
        else:
            label = f"{segment['source']} -> {segment['target']}" if segment else str(number)
        for row in _iteration_rows(transition):
            out.setdefault(tick, []).append({"transition": number, "label": label, **row})
    return out


# --- the drones' part of /scene and /drones/poses, encoded for the whole fleet at once -----
# foxglove-sdk builds a Python object per position, pose, colour, sphere and entity: about
# 2.7 us per drone and tick, most of a 1,000-drone log's time. These build the same protobuf
# bytes from arrays (proto3 as the SDK writes it: fields in number order, a double equal to
# 0.0 or -0.0 left out, every nested message present; the tests compare with the SDK).

_DOUBLE_TAGS = bytes([0x09, 0x11, 0x19, 0x21])  # fields 1-4, wire type 1 (64-bit)


def _varint(value: int) -> bytes:
    out = bytearray()
    while value >= 0x80:
        out.append(value & 0x7F | 0x80)
        value >>= 7
    out.append(value)
    return bytes(out)


def _field(number: int, payload: bytes) -> bytes:
    """A length-delimited field (wire type 2)."""
    return _varint(number << 3 | 2) + _varint(len(payload)) + payload


def _timestamp_field(ns: int) -> bytes:
    """Field 1, timestamp {seconds, nanos}, of a SceneEntity or a PosesInFrame."""
    sec, nsec = ns // NS_PER_S, ns % NS_PER_S
    body = (b"\x08" + _varint(sec) if sec else b"") + (b"\x10" + _varint(nsec) if nsec else b"")
    return _field(1, body)


def _double_field(number: int, value: float) -> bytes:
    return bytes([_DOUBLE_TAGS[number - 1]]) + np.float64(value).astype("<f8").tobytes()


class _ByteRows:
    """One protobuf byte string per row (per drone), built as blocks of columns: a block's
    byte at a row is kept where its mask is set (a double left out, a shorter name)."""

    def __init__(self, rows: int) -> None:
        self.rows = rows
        self.lengths = np.zeros(rows, dtype=np.int64)
        self._data: list[np.ndarray] = []
        self._keep: list[np.ndarray] = []

    def block(self, data: np.ndarray, keep: np.ndarray, lengths: np.ndarray) -> _ByteRows:
        """Columns data (rows, w) of which keep (rows, w) holds lengths (rows,) per row."""
        self._data.append(data)
        self._keep.append(keep)
        self.lengths += lengths
        return self

    def constant(self, data: bytes) -> _ByteRows:
        block = np.frombuffer(data, dtype=np.uint8)
        self._data.append(np.broadcast_to(block, (self.rows, len(block))))
        self._keep.append(np.ones((self.rows, len(block)), dtype=bool))
        self.lengths += len(block)
        return self

    def doubles(self, values: np.ndarray) -> _ByteRows:
        """Fields 1..k of doubles (rows, k), each left out where it is zero."""
        rows, k = values.shape
        data = np.empty((rows, k, 9), dtype=np.uint8)
        data[:, :, 0] = np.frombuffer(_DOUBLE_TAGS[:k], dtype=np.uint8)
        data[:, :, 1:] = (
            np.ascontiguousarray(values, dtype="<f8").view(np.uint8).reshape(rows, k, 8)
        )
        present = values != 0.0
        keep = np.repeat(present, 9, axis=1)
        return self.block(data.reshape(rows, 9 * k), keep, 9 * np.count_nonzero(present, axis=1))

    def message(self, tag: int, inner: _ByteRows) -> _ByteRows:
        """inner as a length-delimited field: its tag, its length (a varint), its bytes."""
        length = inner.lengths
        if len(length) and int(length.max()) >= 1 << 14:
            raise ValueError("a per-drone message of 16 KiB or more")  # never: about 150 bytes
        varint = np.stack([length & 0x7F | np.where(length >= 0x80, 0x80, 0), length >> 7], 1)
        two = length >= 0x80
        self.constant(bytes([tag]))
        self.block(varint.astype(np.uint8), np.stack([length >= 0, two], axis=1), 1 + two)
        self._data += inner._data
        self._keep += inner._keep
        self.lengths += inner.lengths
        return self

    def join(self) -> bytes:
        if not self._data:
            return b""
        return np.hstack(self._data)[np.hstack(self._keep)].tobytes()


NameRows = tuple[np.ndarray, np.ndarray, np.ndarray]


def _name_rows(names: list[str]) -> NameRows:
    """Field 3 (id) of each drone's SceneEntity as a `_ByteRows.block`."""
    fields = [_field(3, name.encode()) for name in names]
    lengths = np.array([len(f) for f in fields], dtype=np.int64)
    width = int(lengths.max()) if len(fields) else 0
    data = np.zeros((len(fields), width), dtype=np.uint8)
    for row, field in enumerate(fields):
        data[row, : len(field)] = np.frombuffer(field, dtype=np.uint8)
    return data, np.arange(width) < lengths[:, None], lengths


_IDENTITY = _field(2, _double_field(4, 1.0))  # Pose.orientation: w = 1, x = y = z = 0
_SPHERE_SIZE = _field(2, b"".join(_double_field(i, DRONE_DIAMETER_M) for i in (1, 2, 3)))


def _pose_rows(positions_m: np.ndarray) -> _ByteRows:
    """Pose {position, orientation: identity} of each drone."""
    rows = len(positions_m)
    position = _ByteRows(rows).doubles(positions_m)
    return _ByteRows(rows).message(0x0A, position).constant(_IDENTITY)


def drone_poses_bytes(ns: int, positions_m: np.ndarray) -> bytes:
    """PosesInFrame {timestamp, frame_id: show, poses} of every drone, encoded."""
    poses = _ByteRows(len(positions_m)).message(0x1A, _pose_rows(positions_m))
    return _timestamp_field(ns) + _field(2, SHOW_FRAME.encode()) + poses.join()


def drone_entities_bytes(
    ns: int, positions_m: np.ndarray, colors_rgb: np.ndarray, names: NameRows
) -> bytes:
    """SceneUpdate {entities} with one SceneEntity per drone (its id from `_name_rows`): a
    sphere of DRONE_DIAMETER_M in its opaque LED colour, encoded."""
    rows = len(positions_m)
    colour = _ByteRows(rows).doubles(np.column_stack([colors_rgb, np.ones(rows)]))
    sphere = (
        _ByteRows(rows)
        .message(0x0A, _pose_rows(positions_m))
        .constant(_SPHERE_SIZE)
        .message(0x1A, colour)
    )
    entity = (
        _ByteRows(rows)
        .constant(_timestamp_field(ns) + _field(2, SHOW_FRAME.encode()))
        .block(*names)
        .message(0x4A, sphere)
    )
    return _ByteRows(rows).message(0x12, entity).join()


# --- the planned topics, tick by tick ------------------------------------------------------

# Ticks per block of the log, as drone-ticks: 32,768 (32 ticks of 1,000 drones: 3 MB of
# states, 13 MB of encoded messages) bounds the memory at any fleet size.
BLOCK_DRONE_TICKS = 1 << 15


@dataclass(frozen=True)
class TickFigures:
    """Safety figures of the plan at each tick of a block: (T,) each, pairs (T, 2)."""

    separation_m: np.ndarray
    pairs: np.ndarray  # drone indices of the closest pair, (-1, -1) with fewer than two
    zone_m: np.ndarray
    fence_m: np.ndarray
    top_m: np.ndarray
    speed_mps: np.ndarray


def tick_figures(
    meta: dict[str, Any], positions_m: np.ndarray, velocities_mps: np.ndarray
) -> TickFigures:
    """The figures of ticks whose states are positions, velocities (T, n, 3); `meta` needs
    the show.json entries no_fly_zones and geofence."""
    separation, pairs = min_separation(positions_m)
    return TickFigures(
        separation,
        pairs,
        _zone_clearance(meta, positions_m),
        _fence_clearance(meta, positions_m),
        positions_m[..., 2].max(axis=1),
        np.linalg.norm(velocities_mps, axis=2).max(axis=1),
    )


# Per tick: the drones' part of /scene, /drones/poses and /drones/state, encoded.
TickMessages = tuple[bytes, bytes, bytes]


def _tick_messages(
    ns: int, t_s: float, states: dict[str, np.ndarray], row: int, names: NameRows
) -> TickMessages:
    positions = states["position_m"][row]
    state = {
        "timestamp": json_stamp(ns),
        "t_s": t_s,
        "position_m": positions,
        "velocity_mps": states["velocity_mps"][row],
        "acceleration_mps2": states["acceleration_mps2"][row],
        "color_rgb": states["color_rgb"][row],
    }
    return (
        drone_entities_bytes(ns, positions, states["color_rgb"][row], names),
        drone_poses_bytes(ns, positions),
        orjson.dumps(state, option=_JSON),
    )


@dataclass(frozen=True)
class _Block:
    """A block of ticks, and the part of the trajectory its states come from."""

    ticks_s: np.ndarray  # (T,)
    tick_ns: np.ndarray  # (T,)
    window: ShowTrajectory  # every drone, the samples around the ticks (views)
    obstacles: dict[str, Any]  # show.json's no_fly_zones and geofence
    names: NameRows


def _window(trajectory: ShowTrajectory, ticks_s: np.ndarray) -> ShowTrajectory:
    """The samples that `_states_at` reads for these ticks, as a trajectory of their own on
    which it gives the same states: up to one sample past the last tick's interval (or the
    show's end), so that neither the clipping nor the rest at the end moves."""
    times = trajectory.times_s
    last_interval = max(len(times) - 2, 0)
    k = np.clip(np.searchsorted(times, ticks_s, side="right") - 1, 0, last_interval)
    first, stop = int(k.min()), min(int(k.max()) + 2, len(times))
    return replace(
        trajectory,
        times_s=times[first:stop],
        positions_m=trajectory.positions_m[:, first:stop],
        velocities_mps=trajectory.velocities_mps[:, first:stop],
        accelerations_mps2=trajectory.accelerations_mps2[:, first : stop - 1],
        colors_rgb=trajectory.colors_rgb[:, first:stop],
        segments=(),
    )


def _encode_block(_show: Show, block: _Block) -> tuple[TickFigures, list[TickMessages]]:
    """A pool job (`showc.emit.pool`): the figures and the drones' messages of a block."""
    states = _states_at(block.window, block.ticks_s)
    figures = tick_figures(block.obstacles, states["position_m"], states["velocity_mps"])
    messages = [
        _tick_messages(int(ns), float(t_s), states, row, block.names)
        for row, (ns, t_s) in enumerate(zip(block.tick_ns, block.ticks_s, strict=True))
    ]
    return figures, messages


class SceneLog:
    """The planned topics of one log (/tf, /scene, /drones/poses, /drones/state,
    /planner/stats, /verify), written tick by tick from the states and figures at the tick."""

    def __init__(
        self, log: LogWriter, source: LogSource, ticks_s: np.ndarray, epoch_ns: int
    ) -> None:
        self.log = log
        self.source = source
        self.ticks_s = ticks_s
        self.tick_ns = epoch_ns + np.round(ticks_s * NS_PER_S).astype(np.int64)
        meta = source.meta
        context = log.context
        self._tf = FrameTransformChannel(TOPIC_TF, context=context)
        # The drones' messages come encoded (above): channels of the SDK's own schemas.
        self._scene = foxglove.Channel(
            TOPIC_SCENE,
            schema=SceneUpdate.get_schema(),
            message_encoding="protobuf",
            context=context,
        )
        self._poses = foxglove.Channel(
            TOPIC_POSES,
            schema=PosesInFrame.get_schema(),
            message_encoding="protobuf",
            context=context,
        )
        self._state = log.json_channel(TOPIC_STATE, STATE_SCHEMA)
        self._planner = log.json_channel(TOPIC_PLANNER, PLANNER_SCHEMA)
        self._verify = log.json_channel(TOPIC_VERIFY, VERIFY_SCHEMA)
        self._labels = _segment_labels(meta, ticks_s)
        self._planner_at = _planner_messages(meta, source.report, ticks_s)
        self._static = _static_entities(meta)
        self._names = [drone_name(i) for i in range(source.trajectory.n_drones)]
        self._name_rows = _name_rows(self._names)
        # The show frame in the world (ENU) frame: a yaw of 90 - heading degrees about up.
        yaw = math.radians(90.0 - float(meta["heading_deg"]))
        self._show_rotation = Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))
        self._safety_m = float(meta["safety_distance_m"])
        self._max_altitude_m = float(meta["limits"]["max_altitude_m"])

    def write_records(self) -> None:
        """Metadata and attachments: the log explains itself without the compiled folder."""
        meta, ns = self.source.meta, int(self.tick_ns[0])
        origin = meta["origin"]
        self.log.metadata(
            METADATA_NAME,
            {
                "log_format_version": str(LOG_FORMAT_VERSION),
                "showc_version": __version__,
                "show_name": str(meta["name"]),
                "drones": str(self.source.trajectory.n_drones),
                "origin_latitude_deg": repr(float(origin["latitude_deg"])),
                "origin_longitude_deg": repr(float(origin["longitude_deg"])),
                "origin_altitude_amsl_m": repr(float(origin["altitude_amsl_m"])),
                "heading_deg": repr(float(meta["heading_deg"])),
                "safety_distance_m": repr(float(meta["safety_distance_m"])),
                "limits": orjson.dumps(meta["limits"]).decode(),
                "duration_s": repr(self.source.trajectory.duration_s),
                "start_epoch_ns": str(ns - round(float(self.ticks_s[0]) * NS_PER_S)),
                "frames": f"{ROOT_FRAME}: ENU at the origin; {SHOW_FRAME}: ENU rotated so +x has the heading",
                "show_json": orjson.dumps(meta).decode(),
            },
        )
        verification = self.source.report.get("verification")
        if isinstance(verification, dict) and verification:
            self.log.metadata(
                "verification",
                {str(k): orjson.dumps(v, option=_JSON).decode() for k, v in verification.items()},
            )
        if self.source.script_text:
            self.log.attach(
                "show.yaml", "application/yaml", self.source.script_text.encode("utf-8"), ns
            )
        if self.source.report:
            self.log.attach(
                "report.json",
                "application/json",
                orjson.dumps(self.source.report, option=_JSON | orjson.OPT_INDENT_2),
                ns,
            )

    def write_tick_from(
        self, j: int, messages: TickMessages, figures: TickFigures, row: int
    ) -> None:
        """Tick j of the log from its encoded drone messages and row `row` of its figures."""
        ns = int(self.tick_ns[j])
        stamp = foxglove_timestamp(ns)
        self._tf.log(
            FrameTransform(
                timestamp=stamp,
                parent_frame_id=ROOT_FRAME,
                child_frame_id=SHOW_FRAME,
                translation=Vector3(x=0.0, y=0.0, z=0.0),
                rotation=self._show_rotation,
            ),
            log_time=ns,
        )
        self.log.messages += 1
        drones, poses, state = messages
        # A repeated field's entries concatenate: the drones first, then the static entities.
        self.log.log_bytes(self._scene, drones + self._static_scene(j, stamp), ns)
        self.log.log_bytes(self._poses, poses, ns)
        self.log.log_bytes(self._state, state, ns)
        for message in self._planner_at.get(j, []):
            self.log.log_json(self._planner, {"timestamp": json_stamp(ns), **message}, ns)
        self.log.log_json(self._verify, self._verify_message(j, ns, figures, row), ns)

    def _static_scene(self, j: int, stamp: Timestamp) -> bytes:
        """The scene's entities other than the drones at tick j, encoded by the SDK."""
        static = self._static
        entities = []
        if static["cylinders"]:
            entities.append(
                SceneEntity(
                    timestamp=stamp,
                    frame_id=SHOW_FRAME,
                    id="no_fly_zones",
                    cylinders=static["cylinders"],
                )
            )
        if static["lines"]:
            entities.append(
                SceneEntity(
                    timestamp=stamp, frame_id=SHOW_FRAME, id="geofence", lines=static["lines"]
                )
            )
        entities.append(
            SceneEntity(
                timestamp=stamp,
                frame_id=SHOW_FRAME,
                id="formation",
                texts=[
                    TextPrimitive(
                        pose=Pose(
                            position=Vector3(x=0.0, y=0.0, z=static["label_height_m"]),
                            orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0),
                        ),
                        billboard=True,
                        font_size=14.0,
                        scale_invariant=True,
                        color=_color(LABEL_COLOR),
                        text=self._labels[j],
                    )
                ],
            )
        )
        return SceneUpdate(entities=entities).encode()

    def _verify_message(self, j: int, ns: int, figures: TickFigures, row: int) -> dict[str, Any]:
        separation, zone, fence = (
            float(figures.separation_m[row]),
            float(figures.zone_m[row]),
            float(figures.fence_m[row]),
        )
        top = float(figures.top_m[row])
        pair = figures.pairs[row]
        violations = []
        if separation < self._safety_m - 1e-6:
            violations.append(
                f"{self._names[pair[0]]} and {self._names[pair[1]]} are {separation:.3f} m "
                f"apart, less than the safety distance {self._safety_m} m"
            )
        if zone < 0:
            violations.append(f"a drone is {-zone:.3f} m inside a no-fly zone")
        if fence < 0:
            violations.append(f"a drone is {-fence:.3f} m outside the geofence")
        if top > self._max_altitude_m + 1e-6:
            violations.append(
                f"a drone is at {top:.3f} m, above max_altitude_m {self._max_altitude_m}"
            )
        return {
            "timestamp": json_stamp(ns),
            "t_s": float(self.ticks_s[j]),
            "min_separation_m": _finite_or_none(separation),
            "closest_pair": [self._names[pair[0]], self._names[pair[1]]] if pair[0] >= 0 else [],
            "min_zone_clearance_m": _finite_or_none(zone),
            "min_fence_clearance_m": _finite_or_none(fence),
            "max_altitude_m": top,
            "max_speed_mps": float(figures.speed_mps[row]),
            "violations": violations,
        }

    def write_blocks(self, pool: EmitPool) -> None:
        """Every tick, block by block: each block's states, figures (the closest pair) and
        drone messages are computed on the pool, so memory stays bounded at any fleet size
        and this process only writes."""
        trajectory = self.source.trajectory
        count = len(self.ticks_s)
        per_block = max(1, BLOCK_DRONE_TICKS // max(trajectory.n_drones, 1))
        obstacles = {key: self.source.meta.get(key) for key in ("no_fly_zones", "geofence")}
        blocks = (
            _Block(
                self.ticks_s[start : start + per_block],
                self.tick_ns[start : start + per_block],
                _window(trajectory, self.ticks_s[start : start + per_block]),
                obstacles,
                self._name_rows,
            )
            for start in range(0, count, per_block)
        )
        j = 0
        for figures, messages in pool.map(_encode_block, blocks, trajectory.n_drones * count * 3):
            for row, tick in enumerate(messages):
                self.write_tick_from(j, tick, figures, row)
                j += 1


class PlannedScene(SceneLog):
    """The planned topics with their states and figures computed for all ticks at once (a
    flight log reads them and writes its own messages between the ticks)."""

    def __init__(
        self, log: LogWriter, source: LogSource, ticks_s: np.ndarray, epoch_ns: int
    ) -> None:
        super().__init__(log, source, ticks_s, epoch_ns)
        self.states = _states_at(source.trajectory, ticks_s)
        self.figures = tick_figures(
            source.meta, self.states["position_m"], self.states["velocity_mps"]
        )

    def write_tick(self, j: int) -> None:
        ns, t_s = int(self.tick_ns[j]), float(self.ticks_s[j])
        messages = _tick_messages(ns, t_s, self.states, j, self._name_rows)
        self.write_tick_from(j, messages, self.figures, j)

    def write_all(self) -> None:
        self.write_records()
        for j in range(len(self.ticks_s)):
            self.write_tick(j)


@contextmanager
def wrapped_errors(path: Path) -> Iterator[None]:
    """The SDK's own exceptions become an OutputError naming the file."""
    try:
        yield
    except OutputError:
        raise
    except (OSError, RuntimeError, ValueError, TypeError) as exc:
        raise OutputError(f"cannot write {path}: {exc}") from exc


def write_show_mcap(
    show: Show,
    trajectory: ShowTrajectory,
    report: dict[str, Any],
    path: Path,
    *,
    log_rate_hz: float = 10.0,
    start_epoch_s: float | None = None,
    pool: EmitPool | None = None,
) -> dict[str, Any]:
    """Write the compiled show as `path` (an MCAP file); returns the entry for report.json.

    start_epoch_s overrides the Unix time of show time 0 (default: show.start_time, else now);
    `pool` computes the figures of blocks of ticks (default: in this process). The file is
    the same either way.
    """
    path = Path(path)
    source = LogSource(
        show_metadata(show, trajectory, __version__), trajectory, report, show.script_text
    )
    epoch_s = start_epoch_s if start_epoch_s is not None else epoch_from_start_time(show.start_time)
    time_base = (
        "show.start_time"
        if show.start_time is not None and start_epoch_s is None
        else ("given" if start_epoch_s is not None else "compile time")
    )
    if epoch_s is None:
        epoch_s = float(math.floor(time.time()))
    ticks = log_ticks(trajectory.duration_s, log_rate_hz)
    epoch_ns = round(epoch_s * NS_PER_S)
    with wrapped_errors(path), LogWriter(path) as log:
        scene = SceneLog(log, source, ticks, epoch_ns)
        log.metadata("time", {"time_base": time_base, "log_rate_hz": repr(float(log_rate_hz))})
        scene.write_records()
        scene.write_blocks(pool or EmitPool(show, workers=1))
    return {
        "mcap": {
            "file": path.name,
            "messages": log.messages,
            "bytes": path.stat().st_size,
            "log_rate_hz": float(log_rate_hz),
            "ticks": len(ticks),
            "time_base": time_base,
            "start_time": datetime.fromtimestamp(epoch_ns / NS_PER_S, tz=UTC).isoformat(),
        }
    }


def show_mcap_emitter(
    log_rate_hz: float = 10.0, pool: EmitPool | None = None
) -> Callable[..., dict[str, Any]]:
    """An emitter for `showc.compile` (show, trajectory, report, stage) that writes stage/show.mcap."""

    def emit(
        show: Show, trajectory: ShowTrajectory, report: dict[str, Any], stage: Path
    ) -> dict[str, Any]:
        return write_show_mcap(
            show, trajectory, report, Path(stage) / "show.mcap", log_rate_hz=log_rate_hz, pool=pool
        )

    return emit
