"""Skybrush light programs: the bytecode of a `.skyc` drone's `lights.data` (base64).

The program runs on a clock that starts at the show's start with the LED black. Durations are
unsigned varints (7 bits a byte, least significant group first, high bit = more follows) in
ticks of 20 ms; colours are three bytes r, g, b (0-255). The instructions this reader
executes, by opcode:

    0x00 END                       stop; the colour is held from then on
    0x01 NOP
    0x02 SLEEP d                   hold the colour for d ticks
    0x03 WAIT_UNTIL ms             hold the colour until the program clock reaches ms milliseconds
    0x04 SET_COLOR r g b d         show (r, g, b) at once, then hold it for d ticks
    0x05 SET_GRAY v d              SET_COLOR v v v d
    0x06 SET_BLACK d / 0x07 SET_WHITE d
    0x08 FADE_TO_COLOR r g b d     linear from the current colour to (r, g, b) over d ticks
    0x09 FADE_TO_GRAY v d / 0x0A FADE_TO_BLACK d / 0x0B FADE_TO_WHITE d
    0x0C LOOP_BEGIN n              run the body up to the matching LOOP_END n times (0: forever)
    0x0D LOOP_END
    0x12 JUMP address              continue at a byte offset (varint)
    0x14 SET_PYRO mask / 0x15 SET_PYRO_ALL bits    pyrotechnics: no effect on the colour

Programs that depend on the vehicle at run time (0x0E RESET_CLOCK, 0x10/0x11 colours from RC
channels, 0x13 TRIGGERED_JUMP) cannot be turned into a fixed colour track and are refused,
as are unknown opcodes and truncated instructions, each with its byte offset.

A program is executed into a `ColourTrack`: contiguous pieces, each linear in time from one
colour to another (a jump between pieces is a set-colour). `encode_track` writes a track back
as SET_COLOR / FADE_TO_COLOR / SLEEP instructions; times are whole ticks, so a track whose
breakpoints lie on the 20 ms grid round-trips exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

TICK_MS = 20  # one duration unit of the bytecode
MAX_STEPS = 5_000_000  # instructions executed before a program is refused as runaway
DEFAULT_HORIZON_MS = 24 * 3600 * 1000  # where a program that loops forever is cut
LINE_TOLERANCE = 0.25  # of 255: how far samples may lie off the straight fade that replaces them

END, NOP, SLEEP, WAIT_UNTIL = 0x00, 0x01, 0x02, 0x03
SET_COLOR, SET_GRAY, SET_BLACK, SET_WHITE = 0x04, 0x05, 0x06, 0x07
FADE_TO_COLOR, FADE_TO_GRAY, FADE_TO_BLACK, FADE_TO_WHITE = 0x08, 0x09, 0x0A, 0x0B
LOOP_BEGIN, LOOP_END, RESET_CLOCK = 0x0C, 0x0D, 0x0E
SET_COLOR_FROM_CHANNELS, FADE_TO_COLOR_FROM_CHANNELS = 0x10, 0x11
JUMP, TRIGGERED_JUMP, SET_PYRO, SET_PYRO_ALL = 0x12, 0x13, 0x14, 0x15

_RUNTIME_ONLY = {
    RESET_CLOCK: "RESET_CLOCK",
    SET_COLOR_FROM_CHANNELS: "SET_COLOR_FROM_CHANNELS",
    FADE_TO_COLOR_FROM_CHANNELS: "FADE_TO_COLOR_FROM_CHANNELS",
    TRIGGERED_JUMP: "TRIGGERED_JUMP",
}
_BLACK = (0, 0, 0)
_WHITE = (255, 255, 255)


class BytecodeError(ValueError):
    """A light program that cannot be executed: `offset` is the byte it fails at."""

    def __init__(self, offset: int, message: str) -> None:
        super().__init__(f"byte {offset}: {message}")
        self.offset = offset
        self.reason = message


@dataclass(frozen=True)
class ColourTrack:
    """The LED colour over time: piece i runs from start_ms[i] to end_ms[i] (contiguous,
    end_ms[i] == start_ms[i + 1]), linear from colours_from[i] to colours_to[i] (0-255
    floats, (m, 3) each). Before the first piece the LED is black, after the last it holds
    the last colour."""

    start_ms: np.ndarray  # (m,) int
    end_ms: np.ndarray  # (m,) int
    colours_from: np.ndarray  # (m, 3)
    colours_to: np.ndarray  # (m, 3)

    @property
    def end_of_program_ms(self) -> int:
        return int(self.end_ms[-1]) if len(self.end_ms) else 0

    def colour_at(self, t_ms: np.ndarray) -> np.ndarray:
        """Colours (len(t), 3), 0-255 floats, at program times t_ms (ms). At a breakpoint
        the later piece applies."""
        t = np.asarray(t_ms, dtype=float)
        if not len(self.start_ms):
            return np.zeros((len(t), 3))
        index = np.searchsorted(self.start_ms, t, side="right") - 1
        clipped = np.clip(index, 0, len(self.start_ms) - 1)
        start, end = self.start_ms[clipped], self.end_ms[clipped]
        length = (end - start).astype(float)
        fraction = np.where(length > 0, (t - start) / np.where(length > 0, length, 1.0), 1.0)
        fraction = np.clip(fraction, 0.0, 1.0)[:, None]
        c0, c1 = self.colours_from[clipped], self.colours_to[clipped]
        colour = c0 + (c1 - c0) * fraction
        return np.where((index < 0)[:, None], 0.0, colour)


class _Reader:
    def __init__(self, code: bytes) -> None:
        self.code = code
        self.pos = 0
        self.start = 0  # where the instruction being read begins

    def byte(self, what: str) -> int:
        if self.pos >= len(self.code):
            raise BytecodeError(
                self.pos,
                f"the program ends inside the instruction at byte {self.start} ({what} missing)",
            )
        value = self.code[self.pos]
        self.pos += 1
        return value

    def varint(self, what: str) -> int:
        start = self.pos
        value, shift = 0, 0
        while True:
            b = self.byte(what)
            value |= (b & 0x7F) << shift
            shift += 7
            if not b & 0x80:
                return value
            if shift > 63:
                raise BytecodeError(start, f"{what}: a varint longer than 9 bytes")

    def colour(self) -> tuple[int, int, int]:
        return (self.byte("red"), self.byte("green"), self.byte("blue"))


def execute(code: bytes, horizon_ms: int = DEFAULT_HORIZON_MS) -> ColourTrack:
    """Run a light program into its colour track; a program that loops forever is cut at
    `horizon_ms`. Raises BytecodeError (with the byte offset) for what cannot be run."""
    reader = _Reader(code)
    starts: list[int] = []
    ends: list[int] = []
    c_from: list[tuple[float, ...]] = []
    c_to: list[tuple[float, ...]] = []
    now = 0
    colour: tuple[float, ...] = (0.0, 0.0, 0.0)
    loops: list[list[int]] = []  # [body start, iterations left (0: forever), time at body start]
    steps = 0
    jumped_at: dict[int, int] = {}  # JUMP offset -> program time it last ran at

    def piece(
        duration: int, start_colour: tuple[float, ...], end_colour: tuple[float, ...]
    ) -> None:
        nonlocal now, colour
        starts.append(now)
        ends.append(now + duration)
        c_from.append(start_colour)
        c_to.append(end_colour)
        now += duration
        colour = end_colour

    while reader.pos < len(code) and now < horizon_ms:
        steps += 1
        if steps > MAX_STEPS:
            raise BytecodeError(reader.pos, f"more than {MAX_STEPS} instructions executed")
        at = reader.start = reader.pos
        op = reader.byte("opcode")
        if op == END:
            break
        if op in (NOP,):
            continue
        if op == SLEEP:
            piece(reader.varint("duration") * TICK_MS, colour, colour)
        elif op == WAIT_UNTIL:
            deadline = reader.varint("deadline")
            piece(max(deadline - now, 0), colour, colour)
        elif op in (SET_COLOR, SET_GRAY, SET_BLACK, SET_WHITE):
            if op == SET_COLOR:
                target: tuple[float, ...] = tuple(float(c) for c in reader.colour())
            elif op == SET_GRAY:
                target = (float(reader.byte("gray")),) * 3
            else:
                target = tuple(float(c) for c in (_BLACK if op == SET_BLACK else _WHITE))
            piece(reader.varint("duration") * TICK_MS, target, target)
        elif op in (FADE_TO_COLOR, FADE_TO_GRAY, FADE_TO_BLACK, FADE_TO_WHITE):
            if op == FADE_TO_COLOR:
                target = tuple(float(c) for c in reader.colour())
            elif op == FADE_TO_GRAY:
                target = (float(reader.byte("gray")),) * 3
            else:
                target = tuple(float(c) for c in (_BLACK if op == FADE_TO_BLACK else _WHITE))
            piece(reader.varint("duration") * TICK_MS, colour, target)
        elif op == LOOP_BEGIN:
            count = reader.byte("loop count")
            loops.append([reader.pos, count, now])
        elif op == LOOP_END:
            if not loops:
                raise BytecodeError(at, "LOOP_END without a LOOP_BEGIN")
            body, left, began = loops[-1]
            if now == began and left == 0:
                raise BytecodeError(at, "a loop whose body takes no time would never end")
            if left == 1:
                loops.pop()
            else:
                loops[-1][1] = left - 1 if left else 0
                loops[-1][2] = now
                reader.pos = body
        elif op == JUMP:
            address = reader.varint("address")
            if address >= len(code):
                raise BytecodeError(
                    at, f"JUMP to byte {address}, past the program's {len(code)} bytes"
                )
            if jumped_at.get(at) == now:
                raise BytecodeError(at, "a JUMP loop that takes no time would never end")
            jumped_at[at] = now
            loops.clear()
            reader.pos = address
        elif op in (SET_PYRO, SET_PYRO_ALL):
            reader.byte("pyro channels")
        elif op in _RUNTIME_ONLY:
            raise BytecodeError(
                at,
                f"opcode 0x{op:02x} ({_RUNTIME_ONLY[op]}) depends on the vehicle at run time; "
                "it has no fixed colour track",
            )
        else:
            raise BytecodeError(at, f"unknown opcode 0x{op:02x}")
    if loops and now >= horizon_ms:
        # cut at the horizon: the last piece ends there
        ends[-1] = min(ends[-1], horizon_ms)
    return ColourTrack(
        np.asarray(starts, dtype=np.int64),
        np.asarray(ends, dtype=np.int64),
        np.asarray(c_from, dtype=float).reshape(-1, 3),
        np.asarray(c_to, dtype=float).reshape(-1, 3),
    )


def _varint(value: int) -> bytes:
    if value < 0:
        raise ValueError(f"a varint cannot hold {value}")
    out = bytearray()
    while True:
        low = value & 0x7F
        value >>= 7
        if value:
            out.append(low | 0x80)
        else:
            out.append(low)
            return bytes(out)


def _byte_colour(colour: np.ndarray) -> tuple[int, int, int]:
    r, g, b = (int(v) for v in np.clip(np.rint(colour), 0, 255))
    return r, g, b


def encode_track(track: ColourTrack) -> bytes:
    """The bytecode of a colour track: SET_COLOR where the colour jumps, FADE_TO_COLOR where it
    changes linearly, SLEEP where it holds, END. Breakpoints are rounded to the 20 ms tick
    (absolute times, so rounding never accumulates); colours to whole 0-255 values."""
    out = bytearray()
    current = _BLACK
    written_ms = 0  # program time after the instructions written so far, whole ticks
    for start, end, c0, c1 in zip(
        track.start_ms, track.end_ms, track.colours_from, track.colours_to, strict=True
    ):
        end_tick = round(int(end) / TICK_MS)
        start_tick = round(int(start) / TICK_MS)
        ticks = max(end_tick - max(start_tick, written_ms // TICK_MS), 0)
        first, last = _byte_colour(c0), _byte_colour(c1)
        if first != current:
            out += bytes([SET_COLOR, *first]) + _varint(ticks if first == last else 0)
            current = first
            if first == last:
                written_ms += ticks * TICK_MS
                continue
        if last == current:
            if ticks:
                out += bytes([SLEEP]) + _varint(ticks)
        else:
            out += bytes([FADE_TO_COLOR, *last]) + _varint(ticks)
            current = last
        written_ms += ticks * TICK_MS
    out.append(END)
    return bytes(_merge_sleeps(bytes(out)))


def _merge_sleeps(code: bytes) -> bytes:
    """Consecutive SLEEPs as one (the programs we write hold a colour over many samples)."""
    out = bytearray()
    reader = _Reader(code)
    pending = 0
    while reader.pos < len(code):
        op = reader.byte("opcode")
        if op == SLEEP:
            pending += reader.varint("duration")
            continue
        if pending:
            out += bytes([SLEEP]) + _varint(pending)
            pending = 0
        out.append(op)
        if op in (SET_COLOR, FADE_TO_COLOR):
            out += bytes(reader.colour()) + _varint(reader.varint("duration"))
    if pending:
        out += bytes([SLEEP]) + _varint(pending)
    return bytes(out)


def _on_line(times_ms: np.ndarray, colours: np.ndarray, i: int, j: int) -> bool:
    """Do samples i..j lie within LINE_TOLERANCE of the straight fade from sample i to j?"""
    span = times_ms[j] - times_ms[i]
    if span <= 0:
        return False
    w = (times_ms[i : j + 1] - times_ms[i]) / span
    line = colours[i] + (colours[j] - colours[i]) * w[:, None]
    return bool(np.abs(line - colours[i : j + 1]).max() <= LINE_TOLERANCE)


def track_from_samples(times_s: np.ndarray, colours_01: np.ndarray) -> ColourTrack:
    """The track of per-sample colours (K+1, 3) 0-1 at times_s (K+1,): linear between samples,
    each maximal run of samples within LINE_TOLERANCE (of 255) of one straight line in colour
    as one piece, so that with its ends rounded to whole values the bytecode is within
    0.75 / 255 of the samples' linear interpolation at every instant. Black before the
    first sample, the last colour after."""
    times_ms = np.rint(np.asarray(times_s, dtype=float) * 1000.0).astype(np.int64)
    colours = np.clip(np.asarray(colours_01, dtype=float) * 255.0, 0, 255)
    starts: list[int] = []
    ends: list[int] = []
    c_from: list[np.ndarray] = []
    c_to: list[np.ndarray] = []
    if times_ms[0] > 0:
        starts.append(0)
        ends.append(int(times_ms[0]))
        c_from.append(colours[0])
        c_to.append(colours[0])
    last = len(times_ms) - 1
    # next_change[k]: the first sample after k whose colour differs from sample k's
    changes = np.flatnonzero(np.any(colours[1:] != colours[:-1], axis=1)) + 1
    next_change = np.full(last + 1, last + 1, dtype=np.int64)  # last + 1: no change after k
    if len(changes):
        position = np.searchsorted(changes, np.arange(last + 1), side="right")
        found = position < len(changes)
        next_change[found] = changes[position[found]]
    i = 0
    while i < last:
        j = i + 1
        if next_change[i] > i + 1:  # a hold: one piece to the last sample of this colour
            j = int(next_change[i]) - 1
        elif j < last:
            # the longest run from i on one line: gallop, then bisect (fades are long)
            good, step = j, 1
            while good + step <= last and _on_line(times_ms, colours, i, good + step):
                good += step
                step *= 2
            bad = min(good + step, last + 1)
            while bad - good > 1:
                middle = (good + bad) // 2
                if _on_line(times_ms, colours, i, middle):
                    good = middle
                else:
                    bad = middle
            j = good
        starts.append(int(times_ms[i]))
        ends.append(int(times_ms[j]))
        c_from.append(colours[i])
        c_to.append(colours[j])
        i = j
    if not starts:
        starts, ends, c_from, c_to = [0], [int(times_ms[0])], [colours[0]], [colours[0]]
    return ColourTrack(
        np.asarray(starts, dtype=np.int64),
        np.asarray(ends, dtype=np.int64),
        np.asarray(c_from, dtype=float).reshape(-1, 3),
        np.asarray(c_to, dtype=float).reshape(-1, 3),
    )
