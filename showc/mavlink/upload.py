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
- ArduPilot's own ways (measured on ArduCopter 4.7 SITL, see `VehicleStorage` in protocol.py):
  MISSION_COUNT answered NO_SPACE while it boots (retried here until BOOT_TIMEOUT_S), a
  repeated item answered MISSION_ACK(INVALID_SEQUENCE) without ending the transaction, its
  own cancel after 8 s of silence (the transaction is retried whole, TRANSACTION_ATTEMPTS in
  all), altitudes kept in centimetres;
- MAVSDK stays in the tests as the independent peer: its mission_raw client against our fake
  vehicle and its MissionRawServer against this client (tests/test_mavlink_interop.py).
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from showc import geo
from showc.compiled.mission import Mission
from showc.compiled.params import Parameter
from showc.errors import LinkError
from showc.mavlink import mavlink
from showc.mavlink.link import LinkLost, open_link
from showc.mavlink.protocol import (
    AUTOPILOT_COMPONENT_ID,
    GENERIC,
    ITEM_TIMEOUT_S,
    MAX_RETRIES,
    TRANSACTION_TIMEOUT_S,
    BadItem,
    VehicleStorage,
    firmware_version,
    item_from_message,
    item_message,
    mission_differences,
    result_name,
)
from showc.names import drone_name

HEARTBEAT_TIMEOUT_S = 5.0
BOOT_TIMEOUT_S = 30.0  # NO_SPACE answering MISSION_COUNT is retried this long (vehicle booting)
NOT_READY_PAUSE_S = 0.5  # between those retries
TRANSACTION_ATTEMPTS = 3  # a timed-out or cancelled upload or read-back is started again
DUPLICATE_GAP_S = 0.1  # a request for an item sent less than this ago is a duplicate: ignored
VERSION_TIMEOUT_S = 0.5  # per AUTOPILOT_VERSION request (two requests)
PARAM_TIMEOUT_S = 0.5  # per PARAM_SET, until its PARAM_VALUE echo
PARAM_RETRIES = 5
ALIVE_WINDOW_S = 3 * TRANSACTION_TIMEOUT_S  # a vehicle heard this recently is alive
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
    resent: int = 0  # messages sent again after a timeout or a (non-duplicate) repeated request
    duplicates: int = 0  # repeated requests ignored as duplicates
    attempts: int = 0  # upload transactions started (NO_SPACE-while-booting retries included)
    vehicle: str = ""  # "ArduPilot 4.7.0", "PX4", "generic"
    parameters: int = 0  # parameters set and confirmed


class _Failure(Exception):
    """Ends one drone's upload; its message goes in the result table."""


class _Retry(_Failure):
    """A transaction that timed out or was cancelled: worth starting again."""


class _Restarted(_Failure):
    """During the read-back the vehicle is receiving a mission again: a late or duplicated
    MISSION_COUNT of ours started a new upload on it (ArduPilot then asks for item 0 and
    answers MISSION_REQUEST_LIST with DENIED). The upload is done again, then the read-back."""


class _NotReady(_Failure):
    """MISSION_COUNT answered with NO_SPACE before any item: the vehicle is still booting."""


@dataclass
class MissionLink:
    """A MAVLink connection to one vehicle for mission transactions (not thread-safe)."""

    endpoint: Endpoint
    signing_key: bytes | None = None
    timeout_scale: float = 1.0
    boot_timeout_s: float = BOOT_TIMEOUT_S
    conn: Any = None
    resent: int = 0
    duplicates: int = 0
    attempts: int = 0
    boot_ms: int | None = None
    rebooted: bool = False
    vehicle_signs: bool = False
    bad_signatures: int = 0
    storage: VehicleStorage = GENERIC
    unconfirmed: bool = False  # the last upload ended without its ACCEPTED (see _upload_once)
    last_heard: float = 0.0  # monotonic time of the last valid message from the vehicle
    _last_heartbeat_sent: float = field(default=0.0)

    def open(self) -> None:
        try:
            self.conn = open_link(
                self.endpoint.connection,
                system_id=self.endpoint.system_id,
                baud=self.endpoint.baud,
                signing_key=self.signing_key,
            )
        except Exception as exc:  # mavutil raises OSError, SerialException, ValueError...
            raise _Failure(f"cannot open {self.endpoint.connection}: {exc}") from exc

    def close(self) -> None:
        if self.conn is not None:
            try:
                self.conn.close()
            except (OSError, AttributeError):
                pass
            self.conn = None

    @property
    def _target(self) -> tuple[int, int]:
        return (self.endpoint.system_id, self.endpoint.component_id)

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
            except OSError as exc:  # LinkLost included
                raise _Failure(f"link lost: {exc}") from exc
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

    def _pause(self, seconds: float) -> None:
        """Wait, still receiving (and sending our heartbeat)."""
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.receive(deadline - time.monotonic())

    def _signing_hint(self) -> str:
        if self.bad_signatures and self.signing_key is not None:
            return "; messages from the vehicle fail our signature check: the signing key differs"
        if self.vehicle_signs and self.signing_key is None:
            return "; the vehicle signs its messages and ignores unsigned ones: give --signing-key-file"
        return ""

    def wait_heartbeat(self, timeout_s: float = HEARTBEAT_TIMEOUT_S) -> Any:
        deadline = time.monotonic() + timeout_s
        self._last_heartbeat_sent = 0.0
        while time.monotonic() < deadline:
            msg = self.receive(deadline - time.monotonic())
            if msg is not None and msg.get_type() == "HEARTBEAT":
                return msg
            if self.bad_signatures >= 3:
                break  # the vehicle is there, but signs with another key
        raise _Failure(
            f"no valid HEARTBEAT from system {self.endpoint.system_id}" + self._signing_hint()
        )

    def identify(self, heartbeat: Any) -> VehicleStorage:
        """The vehicle's mission storage, from its HEARTBEAT autopilot and (when it answers
        REQUEST_MESSAGE or the older capability request) its AUTOPILOT_VERSION."""
        version = ""
        for command, params in (
            (mavlink.MAV_CMD_REQUEST_MESSAGE, (mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION,)),
            (mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, (1,)),
        ):
            p = [*params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][:7]
            self.conn.mav.command_long_send(*self._target, command, 0, *p)
            deadline = time.monotonic() + VERSION_TIMEOUT_S * self.timeout_scale
            msg = None
            while time.monotonic() < deadline:
                msg = self.receive(deadline - time.monotonic())
                if msg is not None and msg.get_type() == "AUTOPILOT_VERSION":
                    break
            if msg is not None and msg.get_type() == "AUTOPILOT_VERSION":
                version = firmware_version(msg.flight_sw_version)
                break
        self.storage = VehicleStorage(int(heartbeat.autopilot), version)
        return self.storage

    def _alive(self) -> bool:
        """Heard within ALIVE_WINDOW_S (its heartbeat is 1 Hz: at 20 % loss a 1.5 s window
        misses it 4 % of the time, 4.5 s 0.2 %)."""
        return time.monotonic() - self.last_heard < ALIVE_WINDOW_S

    def _retries_allowed(self) -> int:
        """MAX_RETRIES per protocol step, tripled while the vehicle is evidently alive (still
        heard, and nothing says our messages cannot reach it): at 20 % loss each way a step
        fails 6 times in a row with p = 0.36^6 = 0.2 %, too often for a fleet; 16 make it 1e-7."""
        return 3 * MAX_RETRIES if self._alive() and not self._signing_hint() else MAX_RETRIES

    def _gave_up(self, text: str) -> _Failure:
        """A step that got no answer: worth a new transaction if the vehicle is still heard."""
        if self._alive() and not self._signing_hint():
            return _Retry(text)
        return _Failure(text + self._signing_hint())

    def _check_reboot(self, phase: str) -> None:
        if self.rebooted:
            raise _Failure(
                f"the vehicle rebooted during the {phase} (its boot clock restarted); "
                "its mission may be the old one: upload again"
            )

    def _retrying(self, transaction: Callable[[], Any], what: str, not_ready: str = "") -> Any:
        """Run a transaction; start it again after a timeout or cancel (TRANSACTION_ATTEMPTS
        in all) and, while the vehicle says NO_SPACE before any item, every NOT_READY_PAUSE_S
        for up to boot_timeout_s."""
        boot_deadline = time.monotonic() + self.boot_timeout_s
        attempt = 0
        while True:
            attempt += 1
            self.attempts += 1
            try:
                return transaction()
            except _NotReady as exc:
                if time.monotonic() >= boot_deadline:
                    raise _Failure(f"{exc} for {self.boot_timeout_s:.0f} s{not_ready}") from exc
                attempt -= 1  # waiting for the vehicle to boot is not a failed attempt
                self._pause(NOT_READY_PAUSE_S)
            except _Retry as exc:
                if attempt >= TRANSACTION_ATTEMPTS:
                    raise _Failure(f"{exc} ({attempt} {what} attempts)") from exc

    # --- parameters ----------------------------------------------------------------------
    def set_parameters(self, parameters: Sequence[Parameter]) -> int:
        """PARAM_SET each one and wait for the vehicle's PARAM_VALUE echo; the count set."""
        for parameter in parameters:
            name = parameter.name
            echoed: float | None = None
            for attempt in range(PARAM_RETRIES + 1):
                if attempt:
                    self.resent += 1
                self.conn.mav.param_set_send(
                    *self._target,
                    name.encode("ascii"),
                    parameter.value,
                    mavlink.MAV_PARAM_TYPE_REAL32,
                )
                deadline = time.monotonic() + PARAM_TIMEOUT_S * self.timeout_scale
                while time.monotonic() < deadline:
                    msg = self.receive(deadline - time.monotonic())
                    if msg is not None and msg.get_type() == "PARAM_VALUE" and msg.param_id == name:
                        echoed = float(msg.param_value)
                        break
                if echoed is not None:
                    break
            if echoed is None:
                raise _Failure(
                    f"parameter {name} (line {parameter.line}): no PARAM_VALUE after "
                    f"{PARAM_RETRIES + 1} PARAM_SETs: the vehicle has no such parameter, or "
                    "does not hear us" + self._signing_hint()
                )
            if not np.float32(echoed) == np.float32(parameter.value):
                raise _Failure(
                    f"parameter {name} (line {parameter.line}): set {parameter.value:g}, the "
                    f"vehicle holds {echoed:g}"
                )
        return len(parameters)

    # --- upload --------------------------------------------------------------------------
    def upload(
        self,
        mission: Mission,
        progress: Progress | None = None,
        mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION,
    ) -> None:
        count = len(mission.items)
        self._retrying(
            lambda: self._upload_once(mission, progress, mission_type),
            "upload",
            f": the vehicle is still booting, or cannot hold {count} items",
        )

    def _upload_once(self, mission: Mission, progress: Progress | None, mission_type: int) -> None:
        target = self._target
        count = len(mission.items)
        sent_at: dict[int, float] = {}  # seq -> when we last sent it (this transaction)
        counts_sent = 0
        self.unconfirmed = False

        def send_count() -> None:
            nonlocal counts_sent
            if counts_sent:
                self.resent += 1
            counts_sent += 1
            self.conn.mav.mission_count_send(*target, count, mission_type)

        def send_item(seq: int) -> None:
            if seq in sent_at:
                self.resent += 1
            sent_at[seq] = time.monotonic()
            self.conn.mav.send(item_message(mission.items[seq], seq, *target, mission_type))

        send_count()
        resend: Callable[[], None] = send_count
        timeout = TRANSACTION_TIMEOUT_S * self.timeout_scale
        deadline = time.monotonic() + timeout
        retries = 0
        highest = -1  # the highest item the vehicle asked for
        wanted = -1  # the item it asked for last (a repeated MISSION_COUNT restarts at 0)
        waiting_for = "MISSION_REQUEST for item 0"
        while True:
            self._check_reboot("upload")
            msg = self.receive(deadline - time.monotonic())
            if msg is None:
                retries += 1
                if retries > self._retries_allowed() or (
                    self.vehicle_signs and self.signing_key is None
                ):
                    raise self._gave_up(
                        f"no {waiting_for}"
                        + (f" after {retries - 1} retries" if retries > 1 else "")
                    )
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
                if seq in sent_at and time.monotonic() - sent_at[seq] < DUPLICATE_GAP_S:
                    self.duplicates += 1  # a duplicated or overtaken request: already answered
                    continue
                # Legacy MISSION_REQUEST is answered with MISSION_ITEM_INT too (ArduPilot accepts it).
                send_item(seq)
                wanted = seq
                highest = max(highest, seq)
                resend = functools.partial(send_item, seq)
                retries = 0
                last = seq == count - 1
                timeout = (TRANSACTION_TIMEOUT_S if last else ITEM_TIMEOUT_S) * self.timeout_scale
                deadline = time.monotonic() + timeout
                waiting_for = "MISSION_ACK" if last else f"MISSION_REQUEST for item {seq + 1}"
                if progress is not None:
                    progress("upload", highest + 1, count)
            elif kind == "MISSION_ACK":
                if getattr(msg, "mission_type", 0) != mission_type:
                    continue
                result = int(msg.type)
                if result == mavlink.MAV_MISSION_ACCEPTED:
                    if highest == count - 1:
                        return
                    continue  # a stale ACK (e.g. of an earlier clear): keep going
                if result == mavlink.MAV_MISSION_INVALID_SEQUENCE:
                    continue  # ArduPilot: a repeated or out-of-order item; the upload goes on
                if result == mavlink.MAV_MISSION_NO_SPACE and highest < 0:
                    raise _NotReady(
                        f"the vehicle answered NO_SPACE to MISSION_COUNT ({count} items)"
                    )
                if result == mavlink.MAV_MISSION_ERROR and highest == count - 1:
                    # ArduPilot answers a repeated last item with ERROR once it has stored the
                    # mission, whether we resent it or the link duplicated it (its ACCEPTED
                    # may be lost): the read-back, which compares every item, decides
                    self.unconfirmed = True
                    return
                if result == mavlink.MAV_MISSION_OPERATION_CANCELLED:
                    raise _Retry(
                        f"the vehicle cancelled the upload after {highest + 1} of {count} items"
                    )
                item = f" (item {wanted} was the last sent)" if wanted >= 0 else ""
                raise _Failure(
                    f"the vehicle rejected the mission with {result_name(result)} "
                    f"after {highest + 1} of {count} items were sent{item}"
                    + (
                        "; ArduPilot writes items as they arrive: it may now hold a partial "
                        "mission, upload again before flying"
                        if self.storage.ardupilot and highest >= 0
                        else ""
                    )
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
                kind = msg.get_type()
                ours = getattr(msg, "mission_type", 0) == mavlink.MAV_MISSION_TYPE_MISSION
                if kind in ("MISSION_REQUEST", "MISSION_REQUEST_INT") and ours and msg.seq == 0:
                    # (a late request for a later item is a leftover of the upload: ignored)
                    raise _Restarted("read-back: the vehicle asked for item 0 again")
                if (
                    kind == "MISSION_ACK"
                    and msg.type
                    not in (mavlink.MAV_MISSION_ACCEPTED, mavlink.MAV_MISSION_INVALID_SEQUENCE)
                    and ours
                ):
                    if msg.type == mavlink.MAV_MISSION_ERROR:
                        continue  # ArduPilot's answer to a repeated last item: late, not ours
                    text = f"read-back: the vehicle answered {result_name(msg.type)} to {what}"
                    if msg.type == mavlink.MAV_MISSION_DENIED:
                        raise _Restarted(text + " (it is receiving a mission)")
                    raise _Failure(text)
                if accept(msg):
                    return msg
            attempt += 1
            if attempt > self._retries_allowed():
                break
            self.resent += 1
            send()
        raise self._gave_up(f"read-back: no answer to {what} after {attempt - 1} retries")

    def download(
        self, progress: Progress | None = None, mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION
    ) -> Mission:
        mission: Mission = self._retrying(
            lambda: self._download_once(progress, mission_type), "read-back"
        )
        return mission

    def _download_once(self, progress: Progress | None, mission_type: int) -> Mission:
        target = self._target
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
            try:
                items.append(item_from_message(msg))
            except BadItem as exc:
                raise _Failure(f"read-back: the vehicle sent an impossible item: {exc}") from exc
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
    storage: VehicleStorage | None = None,
    parameters: Sequence[Parameter] = (),
    heartbeat_timeout_s: float = HEARTBEAT_TIMEOUT_S,
    boot_timeout_s: float = BOOT_TIMEOUT_S,
) -> DroneResult:
    """Upload a mission to one drone, read it back and compare item by item, at the precision
    the vehicle stores (`storage`, or what its HEARTBEAT and AUTOPILOT_VERSION say). On an
    ArduPilot vehicle `parameters` are set first (and confirmed); other vehicles skip them."""
    result = DroneResult(endpoint, items=len(mission.items))
    started = time.monotonic()
    link = MissionLink(endpoint, signing_key, boot_timeout_s=boot_timeout_s)
    notes: list[str] = []
    try:
        link.open()
        heartbeat = link.wait_heartbeat(heartbeat_timeout_s)
        found = link.identify(heartbeat)
        used = storage if storage is not None else found
        result.vehicle = found.name
        if parameters:
            if found.ardupilot:
                result.parameters = link.set_parameters(parameters)
                notes.append(f"{result.parameters} parameters set")
            else:
                notes.append(f"parameters not set ({found.name} is not ArduPilot)")
        back, differences = _upload_and_read_back(link, mission, progress, used)
        if differences:
            shown = "; ".join(differences[:3]) + (
                f"; and {len(differences) - 3} more" if len(differences) > 3 else ""
            )
            raise _Failure(f"read-back differs ({used.name} storage): {shown}")
        result.ok = True
        home = _home_note(mission, back, used)
        result.message = "; ".join([f"verified {len(mission.items)} items", *notes, *home])
    except _Failure as failure:
        result.message = str(failure)
    except (LinkLost, OSError) as exc:  # a send on a link that went away
        result.message = f"link lost: {exc}"
    except Exception as exc:  # pymavlink on a hostile packet: this drone fails, not the fleet
        result.message = f"unexpected {type(exc).__name__} from the link: {exc}"
    finally:
        result.resent = link.resent
        result.duplicates = link.duplicates
        result.attempts = link.attempts
        result.seconds = time.monotonic() - started
        link.close()
    return result


def _upload_and_read_back(
    link: MissionLink, mission: Mission, progress: Progress | None, storage: VehicleStorage
) -> tuple[Mission, list[str]]:
    """Upload, read back, compare: the read-back and its differences. Both are done again
    (TRANSACTION_ATTEMPTS in all) when the vehicle restarted receiving meanwhile, or when an
    upload that ended without ACCEPTED does not read back as sent."""
    for attempt in range(1, TRANSACTION_ATTEMPTS + 1):
        link.upload(mission, progress)
        try:
            back = link.download(progress)
        except _Restarted as exc:
            if attempt == TRANSACTION_ATTEMPTS:
                raise _Failure(f"{exc} ({attempt} uploads)") from exc
            continue
        differences = mission_differences(mission, back, storage)
        if not (differences and link.unconfirmed and attempt < TRANSACTION_ATTEMPTS):
            return back, differences
    raise AssertionError("unreachable")


HOME_NOTE_M = 1.0


def _home_note(planned: Mission, back: Mission, storage: VehicleStorage) -> list[str]:
    """ArduPilot keeps its own home at seq 0: say so when it is away from the planned home
    (the waypoints are absolute, their altitudes relative to that home)."""
    if storage.compares_home or not back.items:
        return []
    want, got = planned.home, back.home
    if not (math.isfinite(got.z) and abs(got.x) <= 90e7 and abs(got.y) <= 180e7):
        return ["its home is not a valid position"]
    if got.x == 0 and got.y == 0:
        return ["it has no home yet (ArduPilot sets it once it has a position)"]
    offset = geo.geodetic_to_ned(
        np.array([got.latitude_deg, got.longitude_deg, got.z]),
        (want.latitude_deg, want.longitude_deg, want.z),
    )
    distance = float(np.hypot(offset[0], offset[1]))
    if distance <= HOME_NOTE_M:
        return []
    return [f"its home is {distance:.1f} m from the planned home (altitudes are relative to it)"]


def upload_fleet(
    endpoints: Sequence[Endpoint],
    missions: Sequence[Mission],
    *,
    signing_key: bytes | None = None,
    per_drone_progress: Callable[[int], Progress] | None = None,
    storage: VehicleStorage | None = None,
    parameters: Sequence[Parameter] = (),
    boot_timeout_s: float = BOOT_TIMEOUT_S,
) -> list[DroneResult]:
    """Upload every mission concurrently (one thread per drone); results in endpoint order.

    `per_drone_progress(k)` gives the progress callback of drone k (called from its thread)."""
    if len(endpoints) != len(missions):
        raise LinkError(f"{len(endpoints)} endpoints for {len(missions)} missions")

    def run(k: int) -> DroneResult:
        report = per_drone_progress(k) if per_drone_progress is not None else None
        return upload_one(
            endpoints[k],
            missions[k],
            signing_key=signing_key,
            progress=report,
            storage=storage,
            parameters=parameters,
            boot_timeout_s=boot_timeout_s,
        )

    if not endpoints:
        return []
    with ThreadPoolExecutor(
        max_workers=min(len(endpoints), 128), thread_name_prefix="upload"
    ) as pool:
        return list(pool.map(run, range(len(endpoints))))


def default_endpoints(count: int, base_port: int, host: str = "127.0.0.1") -> list[Endpoint]:
    """Drone i at udpout:host:(base_port + i), system id i + 1."""
    return [
        Endpoint(i, drone_name(i), f"udpout:{host}:{base_port + i}", i + 1) for i in range(count)
    ]
