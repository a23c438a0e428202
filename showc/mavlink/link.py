"""Opening a MAVLink link to one peer: who may talk to us.

mavutil's own UDP sockets listen on every interface and take datagrams from any sender, and
its TCP client prints and reconnects on its own when the peer closes. Here, for upload, fly
and replay:
- `udpout:HOST:PORT` binds to the local address of the route to HOST (127.0.0.1 for a
  loopback target) and keeps only datagrams from HOST:PORT itself;
- `udpin:HOST:PORT` listens on HOST only (as given) and locks onto the first peer that sends a
  valid MAVLink message from the expected system id (after the signature check when signing
  is on); datagrams from any other address are dropped from then on, and nothing is sent
  before a peer is known;
- `tcp:HOST:PORT` connects once; a closed or reset connection raises `LinkLost` from the next
  receive or send instead of reconnecting or printing; what the kernel does not take at once
  is kept and sent first next time (a message cut in half would garble the stream), up to
  TCP_MAX_PENDING_BYTES, beyond which the peer is taken as lost;
- with a signing key, outgoing messages are signed and unsigned or wrongly signed ones are
  rejected before any other use (pymavlink turns them into BAD_DATA).
Serial devices and the other mavutil kinds are opened by mavutil as they are.
"""

from __future__ import annotations

import errno
import socket
from typing import Any

from showc.mavlink import mavutil
from showc.mavlink.protocol import GCS_COMPONENT_ID, GCS_SYSTEM_ID

UDP_MAX_PACKET = 65535
TCP_MAX_PENDING_BYTES = 1 << 20  # ~4,000 setpoints unread by the peer: it is not listening


class LinkLost(ConnectionError):
    """The peer closed the connection, or the link's socket failed."""


def local_address_towards(host: str, port: int) -> str:
    """The local IP address the kernel routes `host` from (no packet is sent)."""
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        probe.connect((socket.gethostbyname(host), port))
        return str(probe.getsockname()[0])
    except OSError:
        return "0.0.0.0"
    finally:
        probe.close()


class _PeerUdp(mavutil.mavudp):
    """A mavutil UDP socket that talks to one peer only (see the module docstring)."""

    def __init__(self, kind: str, address: str, expected_system: int | None, **kwargs: Any):
        host, _, port = address.rpartition(":")
        listen = kind == "udpin"
        super().__init__(address, input=listen, **kwargs)
        self.expected_system = expected_system
        self.dropped = 0  # datagrams from other senders
        self._sender: tuple[str, int] | None = None
        if listen:
            self.peer: tuple[str, int] | None = None
        else:
            target = (socket.gethostbyname(host), int(port))
            self.port.bind((local_address_towards(*target), 0))
            self.peer = target
            self.destination_addr = target
            self.resolved_destination_addr = target[0]

    def recv(self, n: int | None = None) -> bytes | str:
        try:
            data, sender = self.port.recvfrom(UDP_MAX_PACKET)
        except OSError as exc:
            if exc.errno in (errno.EAGAIN, errno.EWOULDBLOCK, errno.ECONNREFUSED):
                return ""
            raise LinkLost(f"UDP socket failed: {exc}") from exc
        if self.peer is not None and sender != self.peer:
            self.dropped += 1
            return ""
        self._sender = sender
        return bytes(data)

    def recv_msg(self) -> Any:
        msg = super().recv_msg()
        if (
            self.peer is None
            and msg is not None
            and self._sender is not None
            and msg.get_type() != "BAD_DATA"
            and (self.expected_system is None or msg.get_srcSystem() == self.expected_system)
        ):
            self.peer = self._sender  # udpin: the first valid peer is ours from now on
        return msg

    def write(self, buf: bytes) -> None:
        if self.peer is None:
            return  # udpin before the vehicle spoke: nobody to talk to
        try:
            self.port.sendto(buf, self.peer)
        except OSError:
            pass  # a full buffer or an unreachable port: the datagram is lost, as on a radio


class _StrictTcp(mavutil.mavtcp):
    """mavutil's TCP client without reconnects or prints: a closed peer is LinkLost."""

    def __init__(self, address: str, **kwargs: Any) -> None:
        self._pending = bytearray()  # bytes the kernel did not take yet, in order
        super().__init__(address, autoreconnect=False, retries=0, **kwargs)

    def do_connect(self) -> None:
        self.port = socket.create_connection(self.destination_addr, timeout=5.0)
        self.port.setblocking(False)
        self.port.setsockopt(socket.SOL_TCP, socket.TCP_NODELAY, 1)

    def handle_disconnect(self) -> None:
        raise LinkLost("the vehicle reset the TCP connection")

    def handle_eof(self) -> None:
        raise LinkLost("the vehicle closed the TCP connection")

    def write(self, buf: bytes) -> None:
        pending = self._pending
        pending += buf
        try:
            while pending:
                sent = self.port.send(pending)
                del pending[:sent]
        except BlockingIOError:
            if len(pending) > TCP_MAX_PENDING_BYTES:
                raise LinkLost(
                    f"the vehicle has not read {len(pending)} bytes sent to it over TCP"
                ) from None
        except OSError as exc:
            raise LinkLost(f"TCP send failed: {exc}") from exc

    def close(self) -> None:
        try:
            self.port.close()
        except OSError:
            pass


def open_link(
    connection: str,
    *,
    system_id: int | None = None,
    baud: int = 57600,
    source_system: int = GCS_SYSTEM_ID,
    source_component: int = GCS_COMPONENT_ID,
    signing_key: bytes | None = None,
) -> Any:
    """A mavutil connection to one peer (see the module docstring); `system_id` is the peer's
    system id when known (udpin locks onto the first sender of it). Raises OSError, ValueError
    (a malformed address) or serial errors as mavutil does."""
    kind, _, rest = connection.partition(":")
    ids = {"source_system": source_system, "source_component": source_component}
    conn: Any
    if kind in ("udpout", "udpin", "udp") and rest:
        conn = _PeerUdp("udpout" if kind == "udpout" else "udpin", rest, system_id, **ids)
    elif kind == "tcp" and rest:
        conn = _StrictTcp(rest, **ids)
    else:
        conn = mavutil.mavlink_connection(connection, baud=baud, **ids)
    if signing_key is not None:
        conn.setup_signing(
            signing_key,
            sign_outgoing=True,
            allow_unsigned_callback=lambda _mav, _msg_id: False,
        )
    return conn
