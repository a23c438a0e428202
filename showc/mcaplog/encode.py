"""The drones' part of /scene and /drones/poses, encoded for the whole fleet at once.

foxglove-sdk builds a Python object per position, pose, colour, sphere and entity: about
2.7 us per drone and tick, most of a 1,000-drone log's time. These build the same protobuf
bytes from arrays (proto3 as the SDK writes it: fields in number order, a double equal to
0.0 or -0.0 left out, every nested message present; the tests compare with the SDK).
"""

from __future__ import annotations

import numpy as np

from showc.mcaplog import NS_PER_S, SHOW_FRAME

DRONE_DIAMETER_M = 0.5  # the sphere drawn for a drone (its body and light, not its safety envelope)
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


def name_rows(names: list[str]) -> NameRows:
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
    """SceneUpdate {entities} with one SceneEntity per drone (its id from `name_rows`): a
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
