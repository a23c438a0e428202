"""Mission upload with read-back: our own pymavlink client, one thread per drone.

Why our own client and not MAVSDK's mission_raw (evidence from mavsdk 4.1.0's native binding,
measured here against our fake vehicle with a 10-item mission, one try per seed):
- on a link with 20 % loss, duplication and reordering, mission_raw.upload_mission failed on
  5 of 6 seeds (PROTOCOL_ERROR, TRANSFER_CANCELLED, TIMEOUT), once after the vehicle had stored
  every item; with 20 % duplication alone it failed on 2 of 3. This client verified all of
  them (tests/test_mavlink_upload.py runs that link);
- a mid-upload reboot came back as a bare TIMEOUT and NO_SPACE as TOO_MANY_MISSION_ITEMS: one
  enum per call, while a per-drone report has to say which item and why (a reboot is seen
  in the vehicle's boot clock, a signing mismatch in the signatures);
- the fleet file allows serial, UDP and TCP per drone with MAVLink 2 signing; mavutil gives
  all of them, and ArduPilot's legacy MISSION_REQUEST and home at seq 0 are handled here
  explicitly;
- MAVSDK stays in the tests as the independent peer: its mission_raw client against our fake
  vehicle and its MissionRawServer against this client (tests/test_mavlink_interop.py).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from showc import geo
from showc.compiled.mission import Mission
from showc.errors import LinkError
from showc.mavlink import mavlink, mavutil
from showc.mavlink.protocol import (
    AUTOPILOT_COMPONENT_ID,
    GCS_COMPONENT_ID,
    GCS_SYSTEM_ID,
    ITEM_TIMEOUT_S,
    MAX_RETRIES,
    TRANSACTION_TIMEOUT_S,
    item_from_message,
    item_message,
    mission_differences,
    result_name,
)

HEARTBEAT_TIMEOUT_S = 5.0
MAV_IFLAG_SIGNED = 0x01

Progress = Callable[[str, int, int], None]  # (phase, done, total)


@dataclass(frozen=True)
class Endpoint:
    """Where drone `index` is reached: a mavutil connection string and its system id."""

    index: int
    name: str
    connection: str
    system_id: int
    component_id: int = AUTOPILOT_COMPONENT_ID
    baud: int = 57600  # serial links only


@dataclass
class DroneResult:
    endpoint: Endpoint
    ok: bool = False
    message: str = ""
    items: int = 0
    seconds: float = 0.0
    resent: int = 0  # messages sent again after a timeout or an out-of-sequence request


class _Failure(Exception):
    """Ends one drone's upload; its message goes in the result table."""


@dataclass
class MissionLink:
    """A MAVLink connection to one vehicle for mission transactions (not thread-safe)."""

    endpoint: Endpoint
    signing_key: bytes | None = None
    timeout_scale: float = 1.0
    conn: Any = None
    resent: int = 0
    boot_ms: int | None = None
    rebooted: bool = False
    vehicle_signs: bool = False
    bad_signatures: int = 0
    last_heard: float = 0.0  # monotonic time of the last valid message from the vehicle
    _last_heartbeat_sent: float = field(default=0.0)

    def open(self) -> None:
        try:
            self.conn = mavutil.mavlink_connection(
                self.endpoint.connection,
                baud=self.endpoint.baud,
                source_system=GCS_SYSTEM_ID,
                source_component=GCS_COMPONENT_ID,
                autoreconnect=True,
            )
        except Exception as exc:  # mavutil raises OSError, SerialException, ValueError...
            raise _Failure(f"cannot open {self.endpoint.connection}: {exc}") from exc
        if self.signing_key is not None:
            self.conn.setup_signing(
                self.signing_key,
                sign_outgoing=True,
                allow_unsigned_callback=lambda _mav, _msg_id: False,
            )

    def close(self) -> None:
        if self.conn is not None:
            try:
                self.conn.close()
            except OSError:
                pass
            self.conn = None

    # --- receiving -----------------------------------------------------------------------
    def _heartbeat(self) -> None:
        now = time.monotonic()
        if now - self._last_heartbeat_sent >= 1.0:
            self._last_heartbeat_sent = now
            self.conn.mav.heartbeat_send(
                mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0
            )

    def receive(self, timeout_s: float) -> Any | None:
        """The next message from our vehicle's autopilot within timeout_s, or None."""
        deadline = time.monotonic() + timeout_s
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            try:
                msg = self.conn.recv_match(blocking=True, timeout=min(remaining, 0.05))
            except OSError as exc:
                raise _Failure(f"link error: {exc}") from exc
            self._heartbeat()
            if msg is None:
                continue
            kind = msg.get_type()
            if kind == "BAD_DATA":
                if "signature" in str(getattr(msg, "reason", "")).lower():
                    self.bad_signatures += 1
                    if self.bad_signatures >= 3 and not self.last_heard:
                        return None  # only wrongly signed traffic so far: let the caller decide
                continue
            if (
                msg.get_srcSystem() != self.endpoint.system_id
                or msg.get_srcComponent() != self.endpoint.component_id
            ):
                continue
            self.last_heard = time.monotonic()
            buf = msg.get_msgbuf()
            if buf and buf[0] == 0xFD and buf[2] & MAV_IFLAG_SIGNED:
                self.vehicle_signs = True
            boot_ms = getattr(msg, "time_boot_ms", None)
            if boot_ms is not None and kind in (
                "GLOBAL_POSITION_INT",
                "LOCAL_POSITION_NED",
                "ATTITUDE",
            ):
                if self.boot_ms is not None and boot_ms + 1000 < self.boot_ms:
                    self.rebooted = True  # the boot clock went back: not reordering, a restart
                self.boot_ms = int(boot_ms)
            return msg

    def _signing_hint(self) -> str:
        if self.bad_signatures and self.signing_key is not None:
            return "; messages from the vehicle fail our signature check: the signing key differs"
        if self.vehicle_signs and self.signing_key is None:
            return "; the vehicle signs its messages and ignores unsigned ones: give --signing-key-file"
        return ""

    def wait_heartbeat(self, timeout_s: float = HEARTBEAT_TIMEOUT_S) -> None:
        deadline = time.monotonic() + timeout_s
        self._last_heartbeat_sent = 0.0
        while time.monotonic() < deadline:
            msg = self.receive(deadline - time.monotonic())
            if msg is not None and msg.get_type() == "HEARTBEAT":
                return
            if self.bad_signatures >= 3:
                break  # the vehicle is there, but signs with another key
        raise _Failure(
            f"no valid HEARTBEAT from system {self.endpoint.system_id}" + self._signing_hint()
        )

    def _retries_allowed(self) -> int:
        """MAX_RETRIES per protocol step, tripled while the vehicle is evidently alive (still
        heard, and nothing says our messages cannot reach it): at 20 % loss each way a step
        fails 6 times in a row with p = 0.36^6 = 0.2 %, too often for a fleet; 16 make it 1e-7."""
        alive = time.monotonic() - self.last_heard < TRANSACTION_TIMEOUT_S
        return 3 * MAX_RETRIES if alive and not self._signing_hint() else MAX_RETRIES

    def _check_reboot(self, phase: str) -> None:
        if self.rebooted:
            raise _Failure(
                f"the vehicle rebooted during the {phase} (its boot clock restarted); "
                "its mission may be the old one: upload again"
            )

    # --- upload --------------------------------------------------------------------------
    def upload(
        self,
        mission: Mission,
        progress: Progress | None = None,
        mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION,
    ) -> None:
        target = (self.endpoint.system_id, self.endpoint.component_id)
        count = len(mission.items)

        def send_count() -> None:
            self.conn.mav.mission_count_send(*target, count, mission_type)

        send_count()
        resend: Callable[[], None] = send_count
        timeout = TRANSACTION_TIMEOUT_S * self.timeout_scale
        deadline = time.monotonic() + timeout
        retries = 0
        highest = -1
        waiting_for = "MISSION_REQUEST for item 0"
        while True:
            self._check_reboot("upload")
            msg = self.receive(deadline - time.monotonic())
            if msg is None:
                retries += 1
                if retries > self._retries_allowed() or (
                    self.vehicle_signs and self.signing_key is None
                ):
                    raise _Failure(
                        f"no {waiting_for}"
                        + (f" after {retries - 1} retries" if retries > 1 else "")
                        + self._signing_hint()
                    )
                self.resent += 1
                resend()
                deadline = time.monotonic() + timeout
                continue
            kind = msg.get_type()
            if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
                if getattr(msg, "mission_type", 0) != mission_type:
                    continue
                seq = int(msg.seq)
                if not 0 <= seq < count:
                    raise _Failure(f"the vehicle requested item {seq} of a {count}-item mission")
                # Legacy MISSION_REQUEST is answered with MISSION_ITEM_INT too (ArduPilot accepts it).
                self.conn.mav.send(item_message(mission.items[seq], seq, *target, mission_type))
                if seq < highest:
                    # A late or repeated request (reordered, duplicated, or our item was lost):
                    # answered, but our place in the transaction stays where it was.
                    self.resent += 1
                    continue
                if seq == highest:
                    self.resent += 1
                highest = seq

                def send_item(seq: int = seq) -> None:
                    self.conn.mav.send(item_message(mission.items[seq], seq, *target, mission_type))

                resend = send_item
                retries = 0
                timeout = (
                    ITEM_TIMEOUT_S if seq < count - 1 else TRANSACTION_TIMEOUT_S
                ) * self.timeout_scale
                deadline = time.monotonic() + timeout
                waiting_for = (
                    f"MISSION_REQUEST for item {seq + 1}" if seq < count - 1 else "MISSION_ACK"
                )
                if progress is not None:
                    progress("upload", seq + 1, count)
            elif kind == "MISSION_ACK":
                if getattr(msg, "mission_type", 0) != mission_type:
                    continue
                if msg.type == mavlink.MAV_MISSION_ACCEPTED:
                    if highest == count - 1:
                        return
                    continue  # a stale ACK (e.g. of an earlier clear): keep going
                raise _Failure(
                    f"the vehicle rejected the mission with {result_name(msg.type)} "
                    f"after {highest + 1} of {count} items were sent"
                )

    # --- download ------------------------------------------------------------------------
    def _exchange(
        self, send: Callable[[], None], accept: Callable[[Any], bool], timeout_s: float, what: str
    ) -> Any:
        send()
        attempt = 0
        while True:
            deadline = time.monotonic() + timeout_s * self.timeout_scale
            while True:
                self._check_reboot("read-back")
                msg = self.receive(deadline - time.monotonic())
                if msg is None:
                    break
                if (
                    msg.get_type() == "MISSION_ACK"
                    and msg.type != mavlink.MAV_MISSION_ACCEPTED
                    and getattr(msg, "mission_type", 0) == mavlink.MAV_MISSION_TYPE_MISSION
                ):
                    raise _Failure(
                        f"read-back: the vehicle answered {result_name(msg.type)} to {what}"
                    )
                if accept(msg):
                    return msg
            attempt += 1
            if attempt > self._retries_allowed():
                break
            self.resent += 1
            send()
        raise _Failure(
            f"read-back: no answer to {what} after {attempt - 1} retries" + self._signing_hint()
        )

    def download(
        self, progress: Progress | None = None, mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION
    ) -> Mission:
        target = (self.endpoint.system_id, self.endpoint.component_id)
        count_msg = self._exchange(
            lambda: self.conn.mav.mission_request_list_send(*target, mission_type),
            lambda m: (
                m.get_type() == "MISSION_COUNT" and getattr(m, "mission_type", 0) == mission_type
            ),
            TRANSACTION_TIMEOUT_S,
            "MISSION_REQUEST_LIST",
        )
        count = int(count_msg.count)
        items = []
        for seq in range(count):

            def request(seq: int = seq) -> None:
                self.conn.mav.mission_request_int_send(*target, seq, mission_type)

            def is_item(m: Any, seq: int = seq) -> bool:
                return bool(
                    m.get_type() in ("MISSION_ITEM_INT", "MISSION_ITEM")
                    and m.seq == seq
                    and getattr(m, "mission_type", 0) == mission_type
                )

            msg = self._exchange(
                request,
                is_item,
                ITEM_TIMEOUT_S,
                f"MISSION_REQUEST_INT for item {seq}",
            )
            items.append(item_from_message(msg))
            if progress is not None:
                progress("read-back", seq + 1, count)
        self.conn.mav.mission_ack_send(*target, mavlink.MAV_MISSION_ACCEPTED, mission_type)
        return Mission(tuple(items))


def upload_one(
    endpoint: Endpoint,
    mission: Mission,
    *,
    signing_key: bytes | None = None,
    progress: Progress | None = None,
    skip_home: bool = True,
    heartbeat_timeout_s: float = HEARTBEAT_TIMEOUT_S,
) -> DroneResult:
    """Upload a mission to one drone, read it back and compare item by item."""
    result = DroneResult(endpoint, items=len(mission.items))
    started = time.monotonic()
    link = MissionLink(endpoint, signing_key)
    try:
        link.open()
        link.wait_heartbeat(heartbeat_timeout_s)
        link.upload(mission, progress)
        back = link.download(progress)
        differences = mission_differences(mission, back, skip_home=skip_home)
        if differences:
            shown = "; ".join(differences[:3]) + (
                f"; and {len(differences) - 3} more" if len(differences) > 3 else ""
            )
            raise _Failure(f"read-back differs: {shown}")
        result.ok = True
        result.message = f"verified {len(mission.items)} items" + _home_note(
            mission, back, skip_home
        )
    except _Failure as failure:
        result.message = str(failure)
    finally:
        result.resent = link.resent
        result.seconds = time.monotonic() - started
        link.close()
    return result


HOME_NOTE_M = 1.0


def _home_note(planned: Mission, back: Mission, skip_home: bool) -> str:
    """ArduPilot keeps its own home at seq 0: say so when it is away from the planned home
    (the waypoints are absolute, their altitudes relative to that home)."""
    if not skip_home or not back.items:
        return ""
    want, got = planned.home, back.home
    offset = geo.geodetic_to_ned(
        np.array([got.latitude_deg, got.longitude_deg, got.z]),
        (want.latitude_deg, want.longitude_deg, want.z),
    )
    distance = float(np.hypot(offset[0], offset[1]))
    if distance <= HOME_NOTE_M:
        return ""
    return f"; its home is {distance:.1f} m from the planned home (altitudes are relative to it)"


def upload_fleet(
    endpoints: Sequence[Endpoint],
    missions: Sequence[Mission],
    *,
    signing_key: bytes | None = None,
    per_drone_progress: Callable[[int], Progress] | None = None,
    skip_home: bool = True,
) -> list[DroneResult]:
    """Upload every mission concurrently (one thread per drone); results in endpoint order.

    `per_drone_progress(k)` gives the progress callback of drone k (called from its thread)."""
    if len(endpoints) != len(missions):
        raise LinkError(f"{len(endpoints)} endpoints for {len(missions)} missions")

    def run(k: int) -> DroneResult:
        report = per_drone_progress(k) if per_drone_progress is not None else None
        return upload_one(
            endpoints[k], missions[k], signing_key=signing_key, progress=report, skip_home=skip_home
        )

    if not endpoints:
        return []
    with ThreadPoolExecutor(
        max_workers=min(len(endpoints), 128), thread_name_prefix="upload"
    ) as pool:
        return list(pool.map(run, range(len(endpoints))))


def default_endpoints(count: int, base_port: int, host: str = "127.0.0.1") -> list[Endpoint]:
    """Drone i at udpout:host:(base_port + i), system id i + 1."""
    from showc.names import drone_name

    return [
        Endpoint(i, drone_name(i), f"udpout:{host}:{base_port + i}", i + 1) for i in range(count)
    ]
