"""A scripted MAVLink mission server on loopback, for the peers the fake fleet is not: hostile
ones (non-finite read-backs, a TCP connection closed mid-upload) and ArduPilot's exact answers
as measured on SITL (legacy MISSION_REQUEST, INVALID_SEQUENCE for a repeated item, NO_SPACE
while booting, a repeated MISSION_COUNT restarting the upload at item 0).
"""

from __future__ import annotations

import selectors
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from showc.compiled.mission import MissionItem
from showc.mavlink import mavlink
from showc.mavlink.protocol import item_from_message, item_message

ReadBack = Callable[[int, MissionItem], Any]  # (seq, stored item) -> the message to answer with


@dataclass
class Script:
    autopilot: int = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    no_space_counts: int = 0  # answer this many MISSION_COUNTs with NO_SPACE (booting)
    close_after_items: int | None = None  # TCP: the vehicle goes away after K items
    read_back: ReadBack | None = None
    answer_requests: bool = True  # False: a vehicle that heartbeats but never answers missions
    repeat_requests_after_s: float | None = None  # ask for each item again this much later
    request_delay_s: float = 0.0  # a slow vehicle: wait this long before asking for the next
    cancel_after_items: int | None = None  # OPERATION_CANCELLED after K items ...
    cancels: int = 0  # ... this many times
    lose_accepted: int = 0  # this many final ACCEPTED acks are lost on the way
    # the link duplicates the final item: ArduPilot stores the mission, then answers the copy
    # with ERROR (measured through sitl_tests/link_proxy.py at 20 % duplication)
    duplicate_last_item: bool = False
    recount_on_read_back: int = 0  # this many read-backs meet a late MISSION_COUNT of ours


@dataclass
class _State:
    expected: int = -1
    count: int = 0
    items: list[MissionItem] = field(default_factory=list)


class ScriptedVehicle:
    """System `system_id`, component 1, on udp (or tcp) 127.0.0.1:`port` once started."""

    def __init__(
        self,
        script: Script,
        system_id: int = 1,
        tcp: bool = False,
        talk_to: tuple[str, int] | None = None,
    ) -> None:
        """`talk_to`: start sending heartbeats there (a ground station on udpin)."""
        self.script = script
        self.system_id = system_id
        self.tcp = tcp
        self.mission: list[MissionItem] = []
        self.received: list[str] = []  # message types heard from the ground station
        self.counts_seen = 0
        self.invalid_sequence_acks = 0
        self._upload = _State()
        self._peer: Any = talk_to
        self._later: list[tuple[float, int, bool]] = []  # (when, seq, repeat) requests to send
        self._selector = selectors.DefaultSelector()
        self._stop = threading.Event()
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM if tcp else socket.SOCK_DGRAM)
        if tcp:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.bind(("127.0.0.1", 0))
        if tcp:
            self.sock.listen(1)
        self.sock.setblocking(False)
        self._selector.register(self.sock, selectors.EVENT_READ)
        self.port = int(self.sock.getsockname()[1])
        self.mav = mavlink.MAVLink(self, srcSystem=system_id, srcComponent=1)
        self.mav.robust_parsing = True
        self._parser = mavlink.MAVLink(None)
        self._parser.robust_parsing = True
        self._thread = threading.Thread(target=self._run, daemon=True)

    @property
    def connection(self) -> str:
        return f"{'tcp' if self.tcp else 'udpout'}:127.0.0.1:{self.port}"

    def write(self, data: bytes) -> None:
        try:
            if self.tcp and isinstance(self._peer, socket.socket):
                self._peer.send(bytes(data))
            elif self._peer is not None and not self.tcp:
                self.sock.sendto(bytes(data), self._peer)
        except OSError:
            pass

    def __enter__(self) -> ScriptedVehicle:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        if isinstance(self._peer, socket.socket):
            self._peer.close()
        self.sock.close()

    def _run(self) -> None:
        next_heartbeat = 0.0
        while not self._stop.is_set():
            for key, _ in self._selector.select(timeout=0.02):
                sock = key.fileobj
                assert isinstance(sock, socket.socket)
                try:
                    if self.tcp and sock is self.sock:
                        client, _ = sock.accept()
                        client.setblocking(False)
                        self._peer = client
                        self._selector.register(client, selectors.EVENT_READ)
                        continue
                    if self.tcp:
                        data = sock.recv(4096)
                        if not data:
                            self._selector.unregister(sock)
                            continue
                    else:
                        data, self._peer = sock.recvfrom(65535)
                except OSError:
                    continue
                for msg in self._parser.parse_buffer(data) or []:
                    if msg.get_type() != "BAD_DATA":
                        self.received.append(msg.get_type())
                        self._handle(msg)
            now = time.monotonic()
            for when, seq, repeat in [x for x in self._later if x[0] <= now]:
                self._later.remove((when, seq, repeat))
                self._request(seq, repeat)
            if self._peer is not None and now >= next_heartbeat:
                next_heartbeat = now + 0.5
                self.mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, self.script.autopilot, 0, 0, 3)

    def _ask(self, seq: int) -> None:
        """Ask for item `seq`, at once or after the script's request_delay_s."""
        if self.script.request_delay_s:
            self._later.append((time.monotonic() + self.script.request_delay_s, seq, False))
        else:
            self._request(seq, repeat=False)

    def _request(self, seq: int, repeat: bool) -> None:
        self.mav.mission_request_send(255, 190, seq, 0)  # the legacy request, as ArduPilot
        if not repeat and self.script.repeat_requests_after_s is not None:
            self._later.append((time.monotonic() + self.script.repeat_requests_after_s, seq, True))

    def _drop(self) -> None:
        """The vehicle is gone: its connection and its listening port close."""
        assert isinstance(self._peer, socket.socket)
        self._selector.unregister(self._peer)
        self._peer.close()
        self._peer = None
        self._selector.unregister(self.sock)
        self.sock.close()

    def _handle(self, msg: Any) -> None:
        kind = msg.get_type()
        if getattr(msg, "target_system", self.system_id) not in (0, self.system_id):
            return
        s = self.script
        if kind == "COMMAND_LONG":
            self.mav.command_ack_send(msg.command, mavlink.MAV_RESULT_ACCEPTED)
            if msg.command in (
                mavlink.MAV_CMD_REQUEST_MESSAGE,
                mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
            ):
                self.mav.autopilot_version_send(
                    0, 0x04070000, 0, 0, 0, bytes(8), bytes(8), bytes(8), 0, 0, 0
                )
        elif kind == "PARAM_SET":  # echoed at once, as ArduCopter does
            self.mav.param_value_send(
                msg.param_id.encode(), msg.param_value, mavlink.MAV_PARAM_TYPE_REAL32, 1, 65535
            )
        elif kind == "MISSION_COUNT" and s.answer_requests:
            self.counts_seen += 1
            if s.no_space_counts > 0:
                s.no_space_counts -= 1
                self.mav.mission_ack_send(255, 190, mavlink.MAV_MISSION_NO_SPACE, 0)
                return
            self._upload = _State(0, int(msg.count))  # a repeated COUNT restarts at item 0
            self._ask(0)
        elif kind == "MISSION_ITEM_INT":
            up = self._upload
            if up.expected < 0 and self.mission and msg.seq == len(self.mission) - 1:
                # ArduPilot: the last item again once the mission is stored is an ERROR
                self.mav.mission_ack_send(255, 190, mavlink.MAV_MISSION_ERROR, 0)
                return
            if up.expected < 0 or msg.seq != up.expected:
                self.invalid_sequence_acks += 1
                self.mav.mission_ack_send(255, 190, mavlink.MAV_MISSION_INVALID_SEQUENCE, 0)
                return
            up.items.append(item_from_message(msg))
            up.expected += 1
            if s.close_after_items is not None and len(up.items) >= s.close_after_items:
                self._drop()
                return
            if (
                s.cancels
                and s.cancel_after_items is not None
                and up.expected >= s.cancel_after_items
            ):
                s.cancels -= 1
                self._upload = _State()
                self.mav.mission_ack_send(255, 190, mavlink.MAV_MISSION_OPERATION_CANCELLED, 0)
                return
            if up.expected == up.count:
                self.mission = up.items
                self._upload = _State()
                if s.lose_accepted:
                    s.lose_accepted -= 1
                else:
                    self.mav.mission_ack_send(255, 190, mavlink.MAV_MISSION_ACCEPTED, 0)
                if s.duplicate_last_item:
                    self.mav.mission_ack_send(255, 190, mavlink.MAV_MISSION_ERROR, 0)
            else:
                self._ask(up.expected)
        elif kind == "MISSION_REQUEST_LIST":
            if s.recount_on_read_back:
                # a MISSION_COUNT of ours came late: receiving again, so the read-back is denied
                s.recount_on_read_back -= 1
                self._upload = _State(0, len(self.mission))
                self.mav.mission_ack_send(255, 190, mavlink.MAV_MISSION_DENIED, 0)
                self._ask(0)
            elif self._upload.expected >= 0:
                self.mav.mission_ack_send(255, 190, mavlink.MAV_MISSION_DENIED, 0)
            else:
                self.mav.mission_count_send(255, 190, len(self.mission), 0)
        elif kind == "MISSION_REQUEST_INT" and 0 <= msg.seq < len(self.mission):
            item = self.mission[msg.seq]
            answer = (
                s.read_back(msg.seq, item)
                if s.read_back is not None
                else item_message(item, msg.seq, 255, 190)
            )
            self.mav.send(answer)
