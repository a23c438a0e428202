"""A faulty link between a ground station and a SITL: UDP on one side, the SITL's TCP serial0
on the other, with loss, duplication, reordering and blackouts applied per MAVLink frame.

The fake vehicles inject these faults themselves (showc.mavlink.fake.Faults); a real
autopilot does not, so the SITL tests put this in between: the client talks
`udpout:127.0.0.1:PORT`, the proxy connects to `127.0.0.1:TCP_PORT` and cuts the TCP byte
stream into MAVLink 1/2 frames (so each fault hits one whole message, as on a radio).
"""

from __future__ import annotations

import random
import select
import socket
import threading
import time
from dataclasses import dataclass

V1_MAGIC = 0xFE
V2_MAGIC = 0xFD
V2_SIGNED = 0x01  # incompat_flags bit: a 13-byte signature follows the checksum


@dataclass
class Faults:
    loss: float = 0.0  # probability a frame is dropped, each way
    duplicate: float = 0.0  # probability a frame is sent twice
    reorder: float = 0.0  # probability a frame is held back and sent after the next one
    reorder_max_s: float = 0.05  # ... or after this long, if no other frame comes first
    blackout: bool = False  # drop everything, both ways, while set


def split_frames(buffer: bytearray) -> list[bytes]:
    """Whole MAVLink frames from the front of `buffer` (removed from it); bytes before a magic
    are skipped."""
    frames = []
    while buffer:
        if buffer[0] not in (V1_MAGIC, V2_MAGIC):
            del buffer[0]
            continue
        if len(buffer) < 3:
            break
        length = buffer[1]
        if buffer[0] == V1_MAGIC:
            size = 6 + length + 2
        else:
            size = 10 + length + 2 + (13 if buffer[2] & V2_SIGNED else 0)
        if len(buffer) < size:
            break
        frames.append(bytes(buffer[:size]))
        del buffer[:size]
    return frames


class LinkProxy:
    """UDP 127.0.0.1:udp_port <-> TCP 127.0.0.1:tcp_port, faults per frame (a `with` block)."""

    def __init__(self, udp_port: int, tcp_port: int, faults: Faults, seed: int = 0) -> None:
        self.udp_port = udp_port
        self.tcp_port = tcp_port
        self.faults = faults
        self.frames = {"up": 0, "down": 0, "dropped": 0, "duplicated": 0, "reordered": 0}
        self._random = random.Random(seed)
        self._held: dict[str, tuple[bytes, float] | None] = {"up": None, "down": None}
        self._client: tuple[str, int] | None = None
        self._stop = threading.Event()
        self._udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._udp.bind(("127.0.0.1", udp_port))
        self._tcp = socket.create_connection(("127.0.0.1", tcp_port), timeout=10)
        self._thread = threading.Thread(target=self._run, name=f"proxy-{udp_port}", daemon=True)

    @property
    def connection(self) -> str:
        return f"udpout:127.0.0.1:{self.udp_port}"

    def _send(self, direction: str, frame: bytes) -> None:
        if direction == "up":
            self._tcp.sendall(frame)
        elif self._client is not None:
            self._udp.sendto(frame, self._client)

    def _forward(self, direction: str, frame: bytes) -> None:
        self.frames[direction] += 1
        f, r = self.faults, self._random
        if f.blackout or r.random() < f.loss:
            self.frames["dropped"] += 1
            return
        copies = 2 if r.random() < f.duplicate else 1
        self.frames["duplicated"] += copies - 1
        held = self._held[direction]
        if held is None and r.random() < f.reorder:
            self._held[direction] = (frame, time.monotonic())  # overtaken by the next frame
            self.frames["reordered"] += 1
            return
        for _ in range(copies):
            self._send(direction, frame)
        if held is not None:
            self._held[direction] = None
            self._send(direction, held[0])

    def _release_overdue(self) -> None:
        now = time.monotonic()
        for direction, held in self._held.items():
            if held is not None and now - held[1] >= self.faults.reorder_max_s:
                self._held[direction] = None
                self._send(direction, held[0])

    def _run(self) -> None:
        pending = bytearray()
        while not self._stop.is_set():
            ready, _, _ = select.select([self._udp, self._tcp], [], [], 0.01)
            self._release_overdue()
            if self._udp in ready:
                data, address = self._udp.recvfrom(65536)
                self._client = address
                for frame in split_frames(bytearray(data)):
                    self._forward("up", frame)
            if self._tcp in ready:
                data = self._tcp.recv(65536)
                if not data:
                    return  # the SITL closed serial0
                pending += data
                for frame in split_frames(pending):
                    self._forward("down", frame)

    def __enter__(self) -> LinkProxy:
        self._thread.start()
        return self

    def __exit__(self, *_exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self._tcp.close()
        self._udp.close()
        time.sleep(0.2)  # let the SITL see the disconnect before the next client connects
