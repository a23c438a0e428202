"""One MCAP file written through foxglove-sdk, and the time stamps of its messages.

Timestamps: log time = publish time = every message's own timestamp, in nanoseconds since
the Unix epoch.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterator
from contextlib import contextmanager
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import foxglove
import numpy as np
import orjson
from foxglove.mcap import MCAPCompression, MCAPWriteOptions
from foxglove.messages import Timestamp

from showc.errors import OutputError
from showc.mcaplog import NS_PER_S

JSON_OPTIONS = orjson.OPT_SERIALIZE_NUMPY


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
        self.log_bytes(channel, orjson.dumps(payload, option=JSON_OPTIONS), ns)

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


@contextmanager
def wrapped_errors(path: Path) -> Iterator[None]:
    """The SDK's own exceptions become an OutputError naming the file."""
    try:
        yield
    except OutputError:
        raise
    except (OSError, RuntimeError, ValueError, TypeError) as exc:
        raise OutputError(f"cannot write {path}: {exc}") from exc


TIMESTAMP_SCHEMA = {
    "type": "object",
    "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}},
}
