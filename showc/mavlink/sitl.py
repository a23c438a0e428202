"""ArduCopter SITL instances at a compiled show's homes (`showc sitl`, sitl_tests/).

Instance k (drone k) runs `arducopter --model + -I k --home LAT,LON,ALT,0` in its own folder
(it writes `eeprom.bin` and its logs there) with the defaults file(s) given (copter.parm, then
the show's OUT/ardupilot.parm: `show_parameters`), then its own `showc.parm`
(`MAV_SYSID k+1`: ArduPilot 4.7 renamed SYSID_THISMAV and silently ignores the old name, so
every drone would be system 1). It serves MAVLink on TCP 127.0.0.1:5760 + 10·k (serial0) and
does not boot until a client connects there.

The simulator binds every interface, so it is started only inside a network namespace whose
only interface is loopback (`unshare -rn sh -c 'ip link set lo up && ...'`).

Readiness follows ArduPilot autotest's `wait_ready_to_arm`: the vehicle's own state, polled
with MAV_CMD_REQUEST_MESSAGE (one message per request, so no stream is left switched on
for the clients that come after): HOME_POSITION answered, EKF_STATUS_REPORT with attitude,
velocity and absolute position estimates and no constant-position mode or GPS glitch,
SYS_STATUS with the GPS present, enabled and healthy and the pre-arm bit set. A drone that
is not ready in time is named with what it still lacks and its last "PreArm:" STATUSTEXT.
"""

from __future__ import annotations

import ctypes
import os
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import yaml

from showc import geo
from showc.compiled.show import CompiledShow
from showc.errors import LinkError
from showc.mavlink import mavlink, mavutil
from showc.mavlink.protocol import AUTOPILOT_COMPONENT_ID, GCS_COMPONENT_ID, GCS_SYSTEM_ID
from showc.mavlink.upload import Endpoint
from showc.mavlink.vehicle import EKF_ERRORS, EKF_REQUIRED, GPS_SENSOR, PREARM_BIT
from showc.names import drone_name

SERIAL0_BASE_PORT = 5760  # instance k: TCP 5760 + 10 k
PORT_STEP = 10
SYSID_PARAM = "MAV_SYSID"  # ArduPilot 4.7; SYSID_THISMAV before (ignored by 4.7)
POLL_S = 0.5  # between MAV_CMD_REQUEST_MESSAGE polls while waiting for readiness
PR_SET_PDEATHSIG = 1

# Readiness (EKF flags, GPS and pre-arm bits) is judged with the vehicle verbs' constants.


def only_loopback() -> bool:
    """True inside a network namespace whose only interface is loopback."""
    return {name for _index, name in socket.if_nameindex()} == {"lo"}


def require_loopback_namespace() -> None:
    if not only_loopback():
        names = ", ".join(sorted(name for _i, name in socket.if_nameindex()))
        raise LinkError(
            f"refusing to start ArduCopter SITL: it binds every interface, and this process "
            f"sees {names}",
            hint="run inside a network namespace with only loopback: "
            "unshare -rn sh -c 'ip link set lo up && showc sitl ...'",
        )


def homes_geodetic(compiled: CompiledShow) -> list[tuple[float, float, float]]:
    """Each drone's planned home as (latitude_deg, longitude_deg, altitude_amsl_m)."""
    homes = geo.show_to_geodetic(compiled.homes_m, compiled.origin, compiled.heading_deg)
    return [(float(h[0]), float(h[1]), float(h[2])) for h in homes]


def show_parameters(compiled: CompiledShow) -> list[Path]:
    """The compiled show's own ArduCopter parameters (OUT/ardupilot.parm: the WPNAV speeds,
    accelerations and LAND_SPEED its missions are timed for), when the folder has them."""
    parm = compiled.folder / "ardupilot.parm"
    return [parm] if parm.is_file() else []


def instance_port(instance: int) -> int:
    return SERIAL0_BASE_PORT + PORT_STEP * instance


@dataclass
class Readiness:
    """What one vehicle reported while we waited; times in s since its first connection."""

    name: str
    home_s: float | None = None  # HOME_POSITION first answered
    ekf_s: float | None = None  # EKF_STATUS_REPORT flags good
    gps_s: float | None = None  # SYS_STATUS GPS present, enabled, healthy
    prearm_s: float | None = None  # SYS_STATUS pre-arm bit set
    system_id: int | None = None  # from its HEARTBEAT
    ekf_flags: int = 0
    prearm_text: str = ""  # last "PreArm: ..." STATUSTEXT
    texts: list[str] = field(default_factory=list)  # every STATUSTEXT, in order

    @property
    def ready(self) -> bool:
        return None not in (self.home_s, self.ekf_s, self.gps_s, self.prearm_s)

    @property
    def ready_s(self) -> float | None:
        """When the last of the four came, or None while one is missing."""
        times = (self.home_s, self.ekf_s, self.gps_s, self.prearm_s)
        return None if None in times else max(t for t in times if t is not None)

    def missing(self) -> str:
        lacks = [
            what
            for what, t in (
                ("HEARTBEAT", self.system_id),
                ("HOME_POSITION", self.home_s),
                (f"EKF (flags 0x{self.ekf_flags:x})", self.ekf_s),
                ("GPS healthy", self.gps_s),
                ("pre-arm checks", self.prearm_s),
            )
            if t is None
        ]
        reason = f"; last: {self.prearm_text!r}" if self.prearm_text else ""
        return f"{self.name}: no {', no '.join(lacks)}{reason}"


def _request_message(conn: Any, system: int, message_id: int) -> None:
    conn.mav.command_long_send(
        system,
        AUTOPILOT_COMPONENT_ID,
        mavlink.MAV_CMD_REQUEST_MESSAGE,
        0,
        message_id,
        0,
        0,
        0,
        0,
        0,
        0,
    )


def open_tcp(endpoint: Endpoint, timeout_s: float) -> Any:
    """A mavutil connection to a SITL's serial0, retried until it accepts (or LinkError)."""
    deadline = time.monotonic() + timeout_s
    last = ""
    while time.monotonic() < deadline:
        try:
            return mavutil.mavlink_connection(
                endpoint.connection,
                source_system=GCS_SYSTEM_ID,
                source_component=GCS_COMPONENT_ID,
            )
        except OSError as exc:
            last = str(exc)
            time.sleep(0.5)
    raise LinkError(
        f"{endpoint.name}: {endpoint.connection} did not accept within {timeout_s:.0f} s ({last})"
    )


def wait_ready(
    endpoint: Endpoint,
    timeout_s: float,
    *,
    conn: Any = None,
    started: float | None = None,
    alive: Callable[[], None] = lambda: None,
) -> Readiness:
    """Wait until the vehicle says it is ready to arm (see the module's docstring).

    Uses `conn` if given (left open), else opens and closes its own connection. `alive` is
    called at every poll (it raises when the vehicle's process has died). Returns the Readiness
    whether or not it became ready; the caller decides what a timeout means."""
    own = conn is None
    if conn is None:
        conn = open_tcp(endpoint, timeout_s)
    started = time.monotonic() if started is None else started
    state = Readiness(endpoint.name)
    system = endpoint.system_id
    deadline = started + timeout_s
    next_poll = 0.0
    try:
        while time.monotonic() < deadline and not state.ready:
            now = time.monotonic()
            if now >= next_poll:
                alive()
                conn.mav.heartbeat_send(
                    mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0
                )
                for message_id in (
                    mavlink.MAVLINK_MSG_ID_HOME_POSITION,
                    mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT,
                    mavlink.MAVLINK_MSG_ID_SYS_STATUS,
                ):
                    if state.system_id is not None:
                        _request_message(conn, system, message_id)
                next_poll = now + POLL_S
            msg = conn.recv_match(blocking=True, timeout=0.1)
            if msg is None or msg.get_srcComponent() != endpoint.component_id:
                continue
            kind = msg.get_type()
            if kind == "HEARTBEAT" and state.system_id is None:
                state.system_id = msg.get_srcSystem()  # whichever it is: a wrong one is named
            if state.system_id is not None and state.system_id != system:
                break  # another system answers here: waiting longer will not change it
            if msg.get_srcSystem() != system:
                continue
            t = time.monotonic() - started
            if kind == "HOME_POSITION" and state.home_s is None:
                state.home_s = t
            elif kind == "EKF_STATUS_REPORT":
                state.ekf_flags = int(msg.flags)
                good = (msg.flags & EKF_REQUIRED) == EKF_REQUIRED and not msg.flags & EKF_ERRORS
                if good and state.ekf_s is None:
                    state.ekf_s = t
            elif kind == "SYS_STATUS":
                gps = all(
                    int(getattr(msg, f"onboard_control_sensors_{part}")) & GPS_SENSOR
                    for part in ("present", "enabled", "health")
                )
                if gps and state.gps_s is None:
                    state.gps_s = t
                if msg.onboard_control_sensors_health & PREARM_BIT and state.prearm_s is None:
                    state.prearm_s = t
            elif kind == "STATUSTEXT":
                text = str(msg.text).rstrip("\x00")
                state.texts.append(text)
                if text.startswith("PreArm"):
                    state.prearm_text = text
    finally:
        if own:
            conn.close()
    return state


class SitlFleet:
    """N ArduCopter SITL processes, one per drone, each in its own folder (a `with` block)."""

    def __init__(
        self,
        binary: Path | str,
        defaults: Sequence[Path | str],
        homes: Sequence[tuple[float, float, float]],
        folder: Path | str | None = None,
        *,
        params: dict[str, float] | None = None,
        speedup: float = 1.0,
        model: str = "+",
    ) -> None:
        self.binary = Path(binary)
        self.defaults = [Path(d) for d in defaults]
        self.homes = list(homes)
        self.params = dict(params or {})
        self.speedup = speedup
        self.model = model
        self._own_folder = folder is None
        self.folder = (
            Path(tempfile.mkdtemp(prefix="showc-sitl-")) if folder is None else Path(folder)
        )
        self.processes: list[subprocess.Popen[bytes]] = []
        self._logs: list[IO[bytes]] = []
        self.started_s: float | None = None  # monotonic time of the first connections

    @property
    def count(self) -> int:
        return len(self.homes)

    @property
    def endpoints(self) -> list[Endpoint]:
        return [
            Endpoint(k, drone_name(k), f"tcp:127.0.0.1:{instance_port(k)}", k + 1)
            for k in range(self.count)
        ]

    def instance_folder(self, k: int) -> Path:
        return self.folder / drone_name(k)

    def command(self, k: int) -> list[str]:
        lat, lon, alt = self.homes[k]
        defaults = ",".join(
            str(d.resolve()) for d in [*self.defaults, self.instance_folder(k) / "showc.parm"]
        )
        return [
            str(self.binary.resolve()),
            "--model",
            self.model,
            "--speedup",
            f"{self.speedup:g}",
            "-I",
            str(k),
            "--defaults",
            defaults,
            "--home",
            f"{lat:.8f},{lon:.8f},{alt:.2f},0",
        ]

    def start(self) -> None:
        require_loopback_namespace()
        if not self.binary.is_file() or not os.access(self.binary, os.X_OK):
            raise LinkError(f"{self.binary}: not an executable ArduCopter SITL binary")
        for d in self.defaults:
            if not d.is_file():
                raise LinkError(f"{d}: defaults file not found")
        for k in range(self.count):
            folder = self.instance_folder(k)
            folder.mkdir(parents=True, exist_ok=True)
            (folder / "eeprom.bin").unlink(missing_ok=True)  # no parameters left from a past run
            params = {SYSID_PARAM: k + 1, **self.params}
            (folder / "showc.parm").write_text(
                "".join(f"{name} {value:g}\n" for name, value in params.items())
            )
            log = (folder / "sitl.log").open("wb")
            self._logs.append(log)
            self.processes.append(
                subprocess.Popen(
                    self.command(k),
                    cwd=folder,
                    stdin=subprocess.DEVNULL,
                    stdout=log,
                    stderr=subprocess.STDOUT,
                    preexec_fn=_die_with_parent,
                )
            )

    def wait_ports(self, timeout_s: float = 30.0) -> None:
        """Until every instance accepts on serial0: that first connection starts its boot."""
        deadline = time.monotonic() + timeout_s
        waiting = set(range(self.count))
        while waiting and time.monotonic() < deadline:
            for k in sorted(waiting):
                self.check_alive(k)
                try:
                    with socket.create_connection(("127.0.0.1", instance_port(k)), timeout=0.5):
                        waiting.discard(k)
                except OSError:
                    pass
            if waiting:
                time.sleep(0.2)
        if waiting:
            names = ", ".join(drone_name(k) for k in sorted(waiting))
            raise LinkError(f"SITL did not listen within {timeout_s:.0f} s: {names}")
        self.started_s = time.monotonic()

    def check_alive(self, k: int) -> None:
        code = self.processes[k].poll()
        if code is not None:
            log = self.instance_folder(k) / "sitl.log"
            tail = log.read_text(errors="replace").strip().splitlines()[-3:]
            raise LinkError(
                f"{drone_name(k)}: SITL exited with code {code}: {' | '.join(tail)} (log {log})"
            )

    def wait_ready(
        self, timeout_s: float = 180.0, log: Callable[[str], None] = lambda _m: None
    ) -> list[Readiness]:
        """Every vehicle ready to arm (see the module's docstring), or a LinkError naming each
        that is not and why."""
        if self.started_s is None:
            self.wait_ports()
        assert self.started_s is not None
        started = self.started_s
        endpoints = self.endpoints

        def one(k: int) -> Readiness:
            state = wait_ready(
                endpoints[k], timeout_s, started=started, alive=lambda: self.check_alive(k)
            )
            log(
                f"{state.name}: "
                + (f"ready at {state.ready_s:.1f} s" if state.ready else state.missing())
            )
            return state

        with ThreadPoolExecutor(max_workers=max(1, min(self.count, 64))) as pool:
            states = list(pool.map(one, range(self.count)))
        for k in range(self.count):
            self.check_alive(k)
        wrong = [
            f"{s.name} is system {s.system_id}, expected {e.system_id}"
            for s, e in zip(states, endpoints, strict=True)
            if s.system_id is not None and s.system_id != e.system_id
        ]
        late = [
            s.missing()
            for s, e in zip(states, endpoints, strict=True)
            if not s.ready and s.system_id in (None, e.system_id)
        ]
        if wrong or late:
            raise LinkError(
                f"not ready to arm within {timeout_s:.0f} s: " + "; ".join(wrong + late),
                hint=f"SITL logs are in {self.folder}",
            )
        return states

    def write_fleet_file(self, path: Path | str) -> None:
        """The fleet file for these instances (showc upload/fly --fleet), written whole."""
        target = Path(path)
        data = {
            "showc_fleet": 1,
            "drones": [
                {"connection": e.connection, "system_id": e.system_id} for e in self.endpoints
            ],
        }
        partial = target.with_name(target.name + ".partial")
        partial.write_text(
            "# ArduCopter SITL instances started by `showc sitl`\n"
            + yaml.safe_dump(data, sort_keys=False)
        )
        partial.replace(target)

    def close(self) -> None:
        for proc in self.processes:
            if proc.poll() is None:
                proc.terminate()
        for proc in self.processes:
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=10)
        self.processes.clear()
        for log in self._logs:
            log.close()
        self._logs.clear()

    def remove_folder(self) -> None:
        if self._own_folder:
            shutil.rmtree(self.folder, ignore_errors=True)

    def __enter__(self) -> SitlFleet:
        try:
            self.start()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()


def _die_with_parent() -> None:
    """In the child before exec: SIGTERM when showc dies, so no simulator is left behind."""
    libc = ctypes.CDLL(None, use_errno=True)
    libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
