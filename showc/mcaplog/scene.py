"""The planned topics of a log (/tf, /scene, /drones/poses, /drones/state, /planner/stats,
/verify), written tick by tick from the compiled show's exact states at the tick.

The drones' part of /scene and /drones/poses is encoded from arrays (`showc.mcaplog.encode`);
the ticks go in blocks whose states, figures and messages are computed on a pool
(`SceneLog.write_blocks`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, replace
from typing import Any, Protocol, TypeVar

import foxglove
import numpy as np
import orjson
from foxglove.channels import FrameTransformChannel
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
from showc.compiled.show import CompiledShow
from showc.mcaplog import (
    LOG_FORMAT_VERSION,
    METADATA_NAME,
    NS_PER_S,
    ROOT_FRAME,
    SHOW_FRAME,
    TOPIC_PLANNER,
    TOPIC_POSES,
    TOPIC_SCENE,
    TOPIC_STATE,
    TOPIC_TF,
    TOPIC_VERIFY,
)
from showc.mcaplog.encode import NameRows, drone_entities_bytes, drone_poses_bytes, name_rows
from showc.mcaplog.figures import (
    VERIFY_SCHEMA,
    Obstacles,
    TickFigures,
    tick_figures,
    verify_message,
)
from showc.mcaplog.logfile import (
    JSON_OPTIONS,
    TIMESTAMP_SCHEMA,
    LogWriter,
    foxglove_timestamp,
    json_stamp,
)
from showc.mcaplog.planner import PLANNER_SCHEMA, planner_messages
from showc.trajectory import ShowTrajectory

ZONE_COLOR = (0.9, 0.1, 0.1, 0.35)
FENCE_COLOR = (1.0, 0.85, 0.1, 1.0)
LABEL_COLOR = (1.0, 1.0, 1.0, 1.0)
J = TypeVar("J")
R = TypeVar("R")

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
        "timestamp": TIMESTAMP_SCHEMA,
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


@dataclass(frozen=True)
class LogSource:
    """What a log is written from: the compiled show (typed, as `read_compiled` gives it) and
    the script it was compiled from."""

    show: CompiledShow
    script_text: str  # "" when unknown
    report_text: str | None  # report.json to attach with the records; None: attached later

    @property
    def trajectory(self) -> ShowTrajectory:
        return self.show.trajectory


class BlockMap(Protocol):
    """Runs fn(context, job) for every job, results in job order (`showc.emit.pool.EmitPool`
    is one); `values` sizes the work."""

    def map(self, fn: Callable[[Any, J], R], jobs: Iterable[J], values: int) -> Iterator[R]: ...


class InProcess:
    """A `BlockMap` that runs every job here, in order."""

    def map(self, fn: Callable[[Any, J], R], jobs: Iterable[J], values: int) -> Iterator[R]:
        for job in jobs:
            yield fn(None, job)


def _color(rgba: tuple[float, float, float, float]) -> Color:
    return Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])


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


@dataclass(frozen=True)
class StaticEntities:
    """Primitives drawn on every tick, in the show frame."""

    cylinders: list[CylinderPrimitive]  # the no-fly zones
    lines: list[LinePrimitive]  # the geofence
    label_height_m: float


def _static_entities(show: CompiledShow) -> StaticEntities:
    """No-fly cylinders (from the ground or z_min to z_max or the ceiling) and the geofence
    (outline on the ground and at its ceiling, and the uprights)."""
    ceiling = float(show.limits.max_altitude_m)
    cylinders = []
    for zone in show.zones:
        bottom = 0.0 if math.isinf(zone.z_min_m) else float(zone.z_min_m)
        top = ceiling if math.isinf(zone.z_max_m) else float(zone.z_max_m)
        cx, cy = (float(c) for c in zone.center_xy_m)
        diameter = 2.0 * float(zone.radius_m)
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
    fence = show.fence
    if fence is not None:
        top = ceiling if math.isinf(fence.ceiling_m) else float(fence.ceiling_m)
        corners = [(float(x), float(y)) for x, y in fence.vertices_xy_m]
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
    return StaticEntities(cylinders, lines, ceiling)


def _segment_labels(trajectory: ShowTrajectory, ticks_s: np.ndarray) -> list[str]:
    """The label of the segment flown at each tick (the later one on a boundary)."""
    segments = trajectory.segments
    if not segments:
        return [""] * len(ticks_s)
    starts = np.array([float(trajectory.times_s[s.start]) for s in segments])
    index = np.clip(np.searchsorted(starts, ticks_s + 1e-9, side="right") - 1, 0, len(segments) - 1)
    labels = [
        str(s.target) if s.kind == "hold" else f"{s.kind}: {s.source} -> {s.target}"
        for s in segments
    ]
    return [labels[i] for i in index]


# --- the planned topics, tick by tick ------------------------------------------------------

# Ticks per block of the log, as drone-ticks: 32,768 (32 ticks of 1,000 drones: 3 MB of
# states, 13 MB of encoded messages) bounds the memory at any fleet size.
BLOCK_DRONE_TICKS = 1 << 15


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
        orjson.dumps(state, option=JSON_OPTIONS),
    )


@dataclass(frozen=True)
class _Block:
    """A block of ticks, and the part of the trajectory its states come from."""

    ticks_s: np.ndarray  # (T,)
    tick_ns: np.ndarray  # (T,)
    window: ShowTrajectory  # every drone, the samples around the ticks (views)
    obstacles: Obstacles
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


def _encode_block(_context: Any, block: _Block) -> tuple[TickFigures, list[TickMessages]]:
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
        show = source.show
        context = log.context
        self._tf = FrameTransformChannel(TOPIC_TF, context=context)
        # The drones' messages come encoded (`showc.mcaplog.encode`): channels of the SDK's schemas.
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
        trajectory = source.trajectory
        self._labels = _segment_labels(trajectory, ticks_s)
        self._planner_at = planner_messages(
            trajectory.segments, trajectory.times_s, show.transitions, ticks_s
        )
        self._static = _static_entities(show)
        self._obstacles = Obstacles(show.zones, show.fence)
        self._names = show.drone_names()
        self._name_rows = name_rows(self._names)
        # The show frame in the world (ENU) frame: a yaw of 90 - heading degrees about up.
        yaw = math.radians(90.0 - float(show.heading_deg))
        self._show_rotation = Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))
        self._safety_m = float(show.safety_distance_m)
        self._max_altitude_m = float(show.limits.max_altitude_m)

    def write_records(self) -> None:
        """Metadata and attachments: the log explains itself without the compiled folder."""
        show, ns = self.source.show, int(self.tick_ns[0])
        origin = show.origin
        self.log.metadata(
            METADATA_NAME,
            {
                "log_format_version": str(LOG_FORMAT_VERSION),
                "showc_version": __version__,
                "show_name": show.name,
                "drones": str(self.source.trajectory.n_drones),
                "origin_latitude_deg": repr(float(origin.latitude_deg)),
                "origin_longitude_deg": repr(float(origin.longitude_deg)),
                "origin_altitude_amsl_m": repr(float(origin.altitude_amsl_m)),
                "heading_deg": repr(float(show.heading_deg)),
                "safety_distance_m": repr(float(show.safety_distance_m)),
                "limits": orjson.dumps(show.limits.model_dump()).decode(),
                "duration_s": repr(self.source.trajectory.duration_s),
                "start_epoch_ns": str(ns - round(float(self.ticks_s[0]) * NS_PER_S)),
                "frames": f"{ROOT_FRAME}: ENU at the origin; {SHOW_FRAME}: ENU rotated so +x has the heading",
                # show.json as written, compact (the text is re-encoded, not read)
                "show_json": orjson.dumps(orjson.loads(show.show_json_text)).decode(),
            },
        )
        if show.verification.figures_json:
            self.log.metadata("verification", dict(show.verification.figures_json))
        if self.source.script_text:
            self.log.attach(
                "show.yaml", "application/yaml", self.source.script_text.encode("utf-8"), ns
            )
        if self.source.report_text is not None:
            self.attach_report(self.source.report_text)

    def attach_report(self, text: str) -> None:
        """report.json, as the compiled folder holds it."""
        self.log.attach(
            "report.json", "application/json", text.encode("utf-8"), int(self.tick_ns[0])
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
        verify = verify_message(
            float(self.ticks_s[j]),
            ns,
            figures,
            row,
            self._names,
            self._safety_m,
            self._max_altitude_m,
        )
        self.log.log_json(self._verify, verify, ns)

    def _static_scene(self, j: int, stamp: Timestamp) -> bytes:
        """The scene's entities other than the drones at tick j, encoded by the SDK."""
        static = self._static
        entities = []
        if static.cylinders:
            entities.append(
                SceneEntity(
                    timestamp=stamp,
                    frame_id=SHOW_FRAME,
                    id="no_fly_zones",
                    cylinders=static.cylinders,
                )
            )
        if static.lines:
            entities.append(
                SceneEntity(timestamp=stamp, frame_id=SHOW_FRAME, id="geofence", lines=static.lines)
            )
        entities.append(
            SceneEntity(
                timestamp=stamp,
                frame_id=SHOW_FRAME,
                id="formation",
                texts=[
                    TextPrimitive(
                        pose=Pose(
                            position=Vector3(x=0.0, y=0.0, z=static.label_height_m),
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

    def write_blocks(self, pool: BlockMap) -> None:
        """Every tick, block by block: each block's states, figures (the closest pair) and
        drone messages are computed on the pool, so memory stays bounded at any fleet size
        and this process only writes."""
        trajectory = self.source.trajectory
        count = len(self.ticks_s)
        per_block = max(1, BLOCK_DRONE_TICKS // max(trajectory.n_drones, 1))
        blocks = (
            _Block(
                self.ticks_s[start : start + per_block],
                self.tick_ns[start : start + per_block],
                _window(trajectory, self.ticks_s[start : start + per_block]),
                self._obstacles,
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
            self._obstacles, self.states["position_m"], self.states["velocity_mps"]
        )

    def write_tick(self, j: int) -> None:
        ns, t_s = int(self.tick_ns[j]), float(self.ticks_s[j])
        messages = _tick_messages(ns, t_s, self.states, j, self._name_rows)
        self.write_tick_from(j, messages, self.figures, j)

    def write_all(self) -> None:
        self.write_records()
        for j in range(len(self.ticks_s)):
            self.write_tick(j)
