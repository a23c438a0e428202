"""Reading showc's MCAP logs back for `inspect` and `replay`: defensive, every failure a LogError.

Only the JSON topics are decoded (the planned state, verification figures and telemetry);
the Foxglove scene topics are counted, not parsed, so reading needs no protobuf runtime.
A file that is not MCAP, is truncated, fails a CRC, or is MCAP written by another tool is
refused with a LogError naming the file and what is wrong.
"""

from __future__ import annotations

import re
import struct
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
import orjson
from mcap.exceptions import McapError
from mcap.reader import make_reader

from showc.compiled.show import (
    CompiledShow,
    ShowHeader,
    compiled_from_documents,
    finite_number,
    show_header,
    shown,
)
from showc.errors import LogError
from showc.mcaplog import (
    LOG_FORMAT_VERSION,
    METADATA_NAME,
    TELEMETRY_PREFIX,
    TOPIC_STATE,
    TOPIC_VERIFY,
)
from showc.telemetry import FlownTelemetry, TelemetrySample
from showc.trajectory import ShowTrajectory

_NS = 1_000_000_000
_REQUIRED_META = (
    "name",
    "drones",
    "origin",
    "heading_deg",
    "homes_m",
    "limits",
    "safety_distance_m",
)
MCAP_MAGIC = b"\x89MCAP0\r\n"
_TELEMETRY_TOPIC = re.compile(re.escape(TELEMETRY_PREFIX) + r"drone_(\d{3,})$")
_INT64_MAX = (1 << 63) - 1  # MCAP log times are 64-bit nanoseconds since the epoch
# Decompression errors from zstandard / lz4 and malformed records surface as these.
_READ_ERRORS: tuple[type[BaseException], ...] = (
    McapError,
    EOFError,
    struct.error,
    ValueError,
    KeyError,
    IndexError,
    TypeError,
    OSError,
    OverflowError,
    MemoryError,
)
try:  # zstandard.ZstdError derives from Exception only
    import zstandard

    _READ_ERRORS = (*_READ_ERRORS, zstandard.ZstdError)
except ImportError:  # pragma: no cover - mcap requires it for zstd chunks
    pass


@dataclass(frozen=True)
class TopicInfo:
    topic: str
    schema: str  # schema name, "" when the channel has none
    encoding: str  # message encoding, e.g. "protobuf", "json"
    messages: int


@dataclass(frozen=True)
class PlannedMinimum:
    """The smallest planned separation at the log's ticks (from /verify)."""

    distance_m: float
    pair: tuple[str, str]
    t_s: float


@dataclass
class ShowLog:
    """A showc log read back; the planned states (large) are read on first use of `planned`."""

    path: Path
    info: dict[str, str]  # the 'showc' metadata record
    show: ShowHeader  # the show metadata's header, checked
    _meta: dict[str, Any]  # show.json as recorded, for `compiled` only
    _report: dict[str, Any]  # report.json as attached ({} when absent), for `compiled` only
    start_epoch_ns: int  # Unix time of show time 0
    first_ns: int  # log time of the first and last message
    last_ns: int
    topics: tuple[TopicInfo, ...]
    planned_minimum: PlannedMinimum | None
    telemetry: FlownTelemetry | None  # flight logs only
    violation_ticks: int = 0  # /verify ticks that list a violation

    @cached_property
    def planned(self) -> ShowTrajectory:
        """The plan at the log's ticks: exact when they are the trajectory's samples (flight
        logs, and show.mcap at 1 / step Hz)."""
        with _reading(self.path) as stream:
            reader = make_reader(stream, validate_crcs=True)
            rows = []
            for _, channel, message in reader.iter_messages(
                topics=[TOPIC_STATE], log_time_order=True
            ):
                rows.append((message.log_time, _payload(channel, message, self.path)))
        return _planned(rows, self.start_epoch_ns, self.show.n_drones, self.path)

    @property
    def compiled(self) -> CompiledShow:
        return compiled_from_documents(self.path.parent, self._meta, self._report, self.planned)

    @property
    def showc_version(self) -> str:
        return self.info.get("showc_version", "?")

    @property
    def name(self) -> str:
        return self.show.name

    @property
    def n_drones(self) -> int:
        return self.show.n_drones

    @property
    def planned_duration_s(self) -> float:
        known = self.show.duration_s
        return (self.last_ns - self.first_ns) / _NS if known is None else known

    @property
    def duration_s(self) -> float:
        return (self.last_ns - self.first_ns) / _NS


def _numbers(
    payload: dict[str, Any], key: str, shape: tuple[int | None, ...], where: str
) -> np.ndarray:
    """payload[key] as floats of the given shape (None: any length); else a LogError naming it."""
    try:
        values = np.asarray(payload[key], dtype=float)
    except KeyError:
        raise LogError(f"{where}: field '{key}' is missing") from None
    except (TypeError, ValueError, OverflowError):
        raise LogError(f"{where}: field '{key}' is not a list of numbers") from None
    if values.ndim != len(shape) or any(
        want is not None and got != want for got, want in zip(values.shape, shape, strict=True)
    ):
        expected = "(" + ", ".join("n" if w is None else str(w) for w in shape) + ")"
        raise LogError(f"{where}: field '{key}' has shape {values.shape}, expected {expected}")
    return values


def _planned(
    rows: list[tuple[int, dict[str, Any]]], start_ns: int, n: int, file: Path
) -> ShowTrajectory:
    if not rows:
        raise LogError(f"{file}: no {TOPIC_STATE} messages; the log holds no planned state")
    # t_s as written (exact); the log time in whole nanoseconds would round it.
    times = np.array(
        [
            finite_number(p["t_s"], f"{file}: {TOPIC_STATE} message {index}: t_s", LogError)
            if isinstance(p.get("t_s"), int | float)
            else (log_time - start_ns) / _NS
            for index, (log_time, p) in enumerate(rows)
        ]
    )
    if np.any(np.diff(times) <= 0):
        raise LogError(f"{file}: {TOPIC_STATE} messages are not in increasing time order")
    stacks: dict[str, list[np.ndarray]] = {
        k: [] for k in ("position_m", "velocity_mps", "acceleration_mps2", "color_rgb")
    }
    for index, (_, payload) in enumerate(rows):
        for key, stack in stacks.items():
            stack.append(_numbers(payload, key, (n, 3), f"{file}: {TOPIC_STATE} message {index}"))
    arrays = {key: np.stack(stack, axis=1) for key, stack in stacks.items()}  # (n, T, 3)
    for key, values in arrays.items():
        if not np.isfinite(values).all():
            index = int(np.argwhere(~np.isfinite(values))[0][1])
            raise LogError(f"{file}: {TOPIC_STATE} message {index}: {key} is not finite")
    return ShowTrajectory(
        times_s=times,
        positions_m=arrays["position_m"],
        velocities_mps=arrays["velocity_mps"],
        accelerations_mps2=arrays["acceleration_mps2"][:, :-1],
        colors_rgb=arrays["color_rgb"],
        segments=(),
    )


def _sample(payload: dict[str, Any], drone: int, where: str) -> TelemetrySample:
    def vector(key: str) -> np.ndarray:
        return _numbers(payload, key, (3,), where)

    if "t_s" not in payload:
        raise LogError(f"{where}: field 't_s' is missing")
    t_s = finite_number(payload["t_s"], f"{where}: t_s", LogError)
    try:
        return TelemetrySample(
            drone=drone,
            t_s=t_s,
            position_m=vector("position_m"),
            velocity_mps=vector("velocity_mps"),
            attitude_rpy_rad=vector("attitude_rpy_rad"),
            mode=str(payload.get("mode", "")),
            armed=bool(payload.get("armed", False)),
            # null in JSON: not measured (written from NaN)
            link_quality=float(quality)
            if (quality := payload.get("link_quality")) is not None
            else float("nan"),
        )
    except KeyError as exc:
        raise LogError(f"{where}: field {exc} is missing") from None
    except (TypeError, ValueError) as exc:
        raise LogError(f"{where}: {exc}") from None


@contextmanager
def _reading(file: Path) -> Iterator[Any]:
    """Open a log for reading; every failure inside becomes a LogError naming the file."""
    try:
        with open(file, "rb") as stream:
            _check_ends(stream, file)
            yield stream
    except FileNotFoundError:
        raise LogError(f"{file}: no such file") from None
    except IsADirectoryError:
        raise LogError(f"{file}: is a folder, not an MCAP log") from None
    except LogError:
        raise
    except _READ_ERRORS as exc:
        detail = str(exc) or type(exc).__name__
        raise LogError(f"{file}: corrupt MCAP log: {detail}") from exc


def read_log(path: Path | str) -> ShowLog:
    """Read a showc MCAP log (show.mcap or a flight log); raises LogError for anything else."""
    file = Path(path)
    with _reading(file) as stream:
        return _read(stream, file)


def _payload(channel: Any, message: Any, file: Path) -> dict[str, Any]:
    topic = channel.topic
    if channel.message_encoding != "json":
        raise LogError(f"{file}: topic {topic} is {channel.message_encoding}, expected json")
    try:
        payload = orjson.loads(message.data)
    except orjson.JSONDecodeError as exc:
        raise LogError(
            f"{file}: {topic} at log time {message.log_time}: invalid JSON: {exc}"
        ) from None
    if not isinstance(payload, dict):
        raise LogError(f"{file}: {topic} at log time {message.log_time}: expected a JSON object")
    return payload


def _check_ends(stream: Any, file: Path) -> None:
    """Tell 'not MCAP at all' and 'cut short' apart before the reader sees the file."""
    head = stream.read(len(MCAP_MAGIC))
    if head != MCAP_MAGIC:
        raise LogError(f"{file}: not an MCAP file (it does not start with the MCAP magic bytes)")
    stream.seek(0, 2)
    size = stream.tell()
    stream.seek(size - len(MCAP_MAGIC) if size >= 2 * len(MCAP_MAGIC) else 0)
    if size < 2 * len(MCAP_MAGIC) or stream.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
        raise LogError(
            f"{file}: truncated MCAP log ({size} bytes, no closing magic bytes)",
            hint="a log whose recorder stopped while writing it is not finished; "
            "record again, or recover its messages with 'mcap recover'",
        )
    stream.seek(0)


def _read(stream: Any, file: Path) -> ShowLog:
    reader = make_reader(stream, validate_crcs=True)
    summary = reader.get_summary()
    if summary is None:
        raise LogError(f"{file}: the MCAP file has no summary section (truncated, or not finished)")
    info: dict[str, str] | None = None
    for record in reader.iter_metadata():
        if record.name == METADATA_NAME:
            info = dict(record.metadata)
    if info is None:
        raise LogError(
            f"{file}: an MCAP file, but not a showc log (no '{METADATA_NAME}' metadata record)"
        )
    if info.get("log_format_version") != str(LOG_FORMAT_VERSION):
        raise LogError(
            f"{file}: log_format_version is {info.get('log_format_version')!r}; this showc reads "
            f"version {LOG_FORMAT_VERSION}"
        )
    try:
        meta = orjson.loads(info["show_json"])
        start_text = info["start_epoch_ns"]
    except (KeyError, orjson.JSONDecodeError) as exc:
        raise LogError(
            f"{file}: the '{METADATA_NAME}' metadata record is incomplete: {exc}"
        ) from exc
    start_ns = _epoch_ns(start_text, file)
    if not isinstance(meta, dict):
        raise LogError(
            f"{file}: the '{METADATA_NAME}' metadata record's show_json is not an object"
        )
    missing = [key for key in _REQUIRED_META if key not in meta]
    if missing:
        raise LogError(f"{file}: the show metadata lacks {', '.join(missing)}")
    show = show_header(meta, f"{file}: the show metadata", LogError)

    counts = dict(summary.statistics.channel_message_counts) if summary.statistics else {}
    topics = tuple(
        sorted(
            (
                TopicInfo(
                    ch.topic,
                    summary.schemas[ch.schema_id].name if ch.schema_id in summary.schemas else "",
                    ch.message_encoding,
                    int(counts.get(ch.id, 0)),
                )
                for ch in summary.channels.values()
            ),
            key=lambda t: t.topic,
        )
    )
    first_ns = summary.statistics.message_start_time if summary.statistics else start_ns
    last_ns = summary.statistics.message_end_time if summary.statistics else start_ns

    telemetry_topics = {
        t.topic: _telemetry_drone(t.topic, m.group(1), show.n_drones, file)
        for t in topics
        if (m := _TELEMETRY_TOPIC.match(t.topic))
    }
    wanted = [TOPIC_VERIFY, *telemetry_topics]
    minimum: PlannedMinimum | None = None
    violation_ticks = 0
    samples: list[TelemetrySample] = []
    for _, channel, message in reader.iter_messages(topics=wanted, log_time_order=True):
        topic = channel.topic
        payload = _payload(channel, message, file)
        if topic == TOPIC_VERIFY:
            violation_ticks += bool(payload.get("violations"))
            distance = payload.get("min_separation_m")
            if isinstance(distance, int | float) and (
                minimum is None or distance < minimum.distance_m
            ):
                pair = payload.get("closest_pair") or ["", ""]
                minimum = PlannedMinimum(
                    float(distance),
                    (str(pair[0]), str(pair[-1])),
                    (message.log_time - start_ns) / _NS,
                )
        else:
            where = f"{file}: {topic} at log time {message.log_time}"
            samples.append(_sample(payload, telemetry_topics[topic], where))

    telemetry = None
    if telemetry_topics:
        telemetry = FlownTelemetry(
            start_epoch_s=start_ns / _NS, drones=show.n_drones, samples=samples
        )
    report: dict[str, Any] = {}
    for attachment in reader.iter_attachments():
        if attachment.name == "report.json":
            loaded = orjson.loads(attachment.data)
            report = loaded if isinstance(loaded, dict) else {}
    return ShowLog(
        file,
        info,
        show,
        meta,
        report,
        start_ns,
        int(first_ns),
        int(last_ns),
        topics,
        minimum,
        telemetry,
        violation_ticks,
    )


def _epoch_ns(text: str, file: Path) -> int:
    """The metadata's start_epoch_ns: whole nanoseconds that fit a log time."""
    where = f"{file}: the '{METADATA_NAME}' metadata record's start_epoch_ns"
    if not re.fullmatch(r"-?[0-9]{1,19}", text.strip()):
        raise LogError(f"{where} is {shown(text)}, not a whole number of nanoseconds")
    value = int(text)
    if abs(value) > _INT64_MAX:
        raise LogError(f"{where} {value} does not fit a 64-bit log time")
    return value


def _telemetry_drone(topic: str, digits: str, n_drones: int, file: Path) -> int:
    """The 0-based drone a telemetry topic names; one the show does not have is an error."""
    number = int(digits) if len(digits) <= 9 else n_drones + 1
    if not 1 <= number <= n_drones:
        raise LogError(
            f"{file}: topic {shown(topic)} names a drone the show does not have "
            f"(it has drones 1 to {n_drones})"
        )
    return number - 1
