"""The TCP link keeps MAVLink framing whole when the kernel takes only part of a message."""

from __future__ import annotations

import socket

import pytest

from showc.mavlink import mavutil
from showc.mavlink.link import TCP_MAX_PENDING_BYTES, LinkLost, open_link


class _Stingy:
    """A socket stand-in that takes at most `chunk` bytes per send and refuses every other call,
    as a full kernel buffer does; what it took is kept in `taken`."""

    def __init__(self, chunk: int) -> None:
        self.chunk = chunk
        self.calls = 0
        self.taken = bytearray()
        self.refusing = False

    def send(self, data: bytes | bytearray) -> int:
        self.calls += 1
        if self.refusing or self.calls % 2 == 0:
            raise BlockingIOError
        part = bytes(data[: self.chunk])
        self.taken += part
        return len(part)

    def close(self) -> None:
        pass


@pytest.fixture
def tcp_link():
    server = socket.create_server(("127.0.0.1", 0))
    port = server.getsockname()[1]
    link = open_link(f"tcp:127.0.0.1:{port}", system_id=1)
    peer, _ = server.accept()
    yield link
    link.close()
    peer.close()
    server.close()


def test_partial_sends_are_completed_in_order(tcp_link):
    stingy = _Stingy(chunk=7)
    tcp_link.port = stingy
    for seq in range(40):
        tcp_link.mav.mission_request_int_send(1, 1, seq)
    for _ in range(200):  # later writes flush what is left
        tcp_link.write(b"")
    parser = mavutil.mavlink.MAVLink(None)
    messages = parser.parse_buffer(bytes(stingy.taken)) or []
    assert [m.seq for m in messages] == list(range(40))
    assert all(m.get_type() == "MISSION_REQUEST_INT" for m in messages)


def test_a_peer_that_never_reads_is_lost(tcp_link):
    stingy = _Stingy(chunk=0)
    stingy.refusing = True
    tcp_link.port = stingy
    with pytest.raises(LinkLost, match="has not read"):
        for _ in range(TCP_MAX_PENDING_BYTES // 10 + 10):
            tcp_link.mav.mission_request_int_send(1, 1, 0)
