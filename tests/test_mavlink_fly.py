"""`showc fly` of the paper show on 16 fake vehicles, and its hold on a lost link."""

from __future__ import annotations

import re
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from test_missions_fixtures import PAPER, compile_with_missions, endpoints_for
from typer.testing import CliRunner

from showc.cli import app
from showc.compiled.show import read_compiled
from showc.errors import FlightAbortedError, LinkError
from showc.mavlink.fake import FakeFleet, homes_for_show
from showc.mavlink.fly import FlightResult, FlyOptions, fly_show

pytestmark = pytest.mark.timeout(120)

TOLERANCE_M = 0.5


@pytest.fixture(scope="module")
def compiled(tmp_path_factory) -> Path:
    return compile_with_missions(PAPER, tmp_path_factory.mktemp("paper") / "out")


# Both fake autopilots: ArduCopter as measured (nothing streamed until asked, home and arming
# only after boot, BRAKE), on a 1/20 boot clock; and the generic (PX4-like) vehicle.
PROFILES = ("ardupilot", "generic")
BOOT_SCALE = 0.05  # ardupilot: home after 1 s, arming accepted after 2.25 s
HOLD_TEXT = {"ardupilot": "BRAKE", "generic": "position hold (at rest on the target)"}


@pytest.fixture(params=PROFILES)
def autopilot(request) -> str:
    return request.param


def show_fleet(compiled: Path, base_port: int = 0, autopilot: str = "ardupilot") -> FakeFleet:
    show = read_compiled(compiled)
    fleet = FakeFleet(
        show.n_drones,
        base_port,
        homes=homes_for_show(show.origin, show.heading_deg, show.homes_m),
        limits=show.limits,
        autopilot=autopilot,
        boot_scale=BOOT_SCALE,
    )
    for vehicle in fleet.vehicles:  # a brisk climb and landing keep the test short
        vehicle.params["WPNAV_SPEED_UP"] = 300.0
        vehicle.params["LAND_SPEED"] = 200.0
    return fleet


def test_lost_link_makes_every_drone_hold(compiled: Path, autopilot: str) -> None:
    show = read_compiled(compiled)
    with show_fleet(compiled, autopilot=autopilot) as fleet:
        silenced = fleet.vehicles[4]

        def cut_link() -> None:
            # once the show is running (its setpoints move), drone_005 goes silent (its reboot
            # window never ends)
            while (target := silenced.guided_target) is None or not np.any(target.velocity_mps):
                time.sleep(0.05)
            time.sleep(0.5)
            silenced.rebooting_until = time.monotonic() + 1e6

        threading.Thread(target=cut_link, daemon=True).start()
        with pytest.raises(FlightAbortedError) as raised:
            fly_show(show, endpoints_for(fleet), options=FlyOptions(link_timeout_s=0.5, land=False))
        modes = [v.mode_name for i, v in enumerate(fleet.vehicles) if i != 4]
        time.sleep(1.0)
        speeds = [
            float((v.velocity_ned_mps**2).sum() ** 0.5)
            for i, v in enumerate(fleet.vehicles)
            if i != 4
        ]
    message = str(raised.value)
    assert re.match(r"lost link at t = [\d.]+ s with drone_005; ", message), message
    assert "these drones did not confirm a hold: drone_005 (no HEARTBEAT for" in message
    assert f"the others confirmed ({HOLD_TEXT[autopilot]})" in message
    if autopilot == "ardupilot":
        assert modes == ["BRAKE"] * 15  # as each vehicle's HEARTBEAT said when fly returned
    assert max(speeds) < 0.5  # the others have braked to a hold, not flying on
    result = raised.value.result
    assert isinstance(result, FlightResult) and result.aborted
    confirmed = {h.name: h.confirmed for h in result.holds}
    assert confirmed.pop("drone_005") is False and all(confirmed.values())
    # what was flown until the link was lost is kept, each drone up to the abort
    assert len(result.telemetry.samples) > 15 * 5


def test_fly_paper_show_on_16_fake_vehicles(compiled: Path, tmp_path: Path, autopilot: str) -> None:
    """`showc fly --record`: within 0.5 m of the plan, separation kept, 20 Hz, landed."""
    from showc.flown import deviation_from_plan, min_flown_separation
    from showc.mcaplog.reader import read_log  # the MCAP engineer's reader

    show = read_compiled(compiled)
    base = 24200
    log = tmp_path / "flight.mcap"
    with show_fleet(compiled, base, autopilot) as fleet:
        result = CliRunner().invoke(
            app, ["fly", str(compiled), "--base-port", str(base), "--record", str(log)]
        )
        landed = [(v.position_ned_m.copy(), v.armed) for v in fleet.vehicles]
    assert result.exit_code == 0, result.output
    assert (
        "worst deviation from the plan" in result.output
        and "smallest separation flown" in result.output
    )
    rate = re.search(r"setpoint rate\D*([\d.]+) Hz", result.output)
    assert rate is not None and float(rate.group(1)) >= 10.0
    assert "landed vertically below the final formation" in result.output
    flown = read_log(log).telemetry
    assert flown is not None and flown.drones == 16
    deviation, drone, _t = deviation_from_plan(show.trajectory, flown)
    separation, _a, _b, _ts = min_flown_separation(flown)
    assert drone >= 0 and deviation <= TOLERANCE_M
    assert separation >= show.safety_distance_m - TOLERANCE_M
    for i in range(16):  # every drone reported through the whole show
        times, _ = flown.track(i)
        assert times[0] < 0.3 and times[-1] > show.trajectory.duration_s - 0.3
    assert all(abs(p[2]) < 0.05 and not armed for p, armed in landed)


def test_cli_fake_vehicles_runs_for_its_duration(compiled: Path) -> None:
    base = 24300
    started = time.monotonic()
    result = CliRunner().invoke(
        app,
        ["fake-vehicles", "--show", str(compiled), "--base-port", str(base), "--duration", "0.5"],
    )
    assert result.exit_code == 0, result.output
    assert f"16 fake vehicles on udp 127.0.0.1:{base}-{base + 15}" in result.output
    assert 0.5 <= time.monotonic() - started < 5


def test_ctrl_c_makes_every_drone_hold(compiled: Path, tmp_path: Path, autopilot: str) -> None:
    import signal
    import subprocess
    import sys

    base = 24400
    showc = Path(sys.executable).parent / "showc"
    log = tmp_path / "aborted.mcap"
    with show_fleet(compiled, base, autopilot) as fleet:
        proc = subprocess.Popen(
            [
                str(showc),
                "fly",
                str(compiled),
                "--base-port",
                str(base),
                "--no-land",
                "--record",
                str(log),
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            # a test run started in the background inherits SIGINT ignored: fly must hear it
            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
        )
        try:
            deadline = time.monotonic() + 60
            # interrupt 1 s into the show: fly stamps its setpoints with the show clock from
            # the show's start on (before it, during the approach, the stamp is 0)
            while time.monotonic() < deadline and not all(
                v.setpoint_stamp is not None and v.setpoint_stamp[0] > 0 for v in fleet.vehicles
            ):
                time.sleep(0.02)
            time.sleep(1.0)
            proc.send_signal(signal.SIGINT)
            output, _ = proc.communicate(timeout=30)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait(timeout=5)
        modes = [v.mode_name for v in fleet.vehicles]
        time.sleep(1.0)
        speeds = [float((v.velocity_ned_mps**2).sum() ** 0.5) for v in fleet.vehicles]
    assert proc.returncode == 7, output
    assert "interrupted at t = " in output
    assert f"every drone confirmed a hold ({HOLD_TEXT[autopilot]})" in output
    if autopilot == "ardupilot":
        assert modes == ["BRAKE"] * 16
    assert max(speeds) < 0.3
    # the summary of what was flown is printed, and the log written, aborted as it was
    assert "worst deviation from the plan" in output and "(aborted)" in output
    assert f"wrote {log}" in output.replace("\n", "")
    from showc.mcaplog.reader import read_log

    flown = read_log(log).telemetry
    assert flown is not None and len({s.drone for s in flown.samples}) == 16


SHORT_TAKEOFF_LANDING = """
showc: 1
show:
  name: "takeoff, a circle, landing"
  origin: {latitude_deg: -35.363262, longitude_deg: 149.165237, altitude_amsl_m: 584.0}
fleet:
  drones: 4
  homes:
    grid: {rows: 2, columns: 2, spacing_m: 5.0, origin_m: [-2.5, -2.5]}
  limits: {max_speed_xy_mps: 5.0, max_speed_up_mps: 2.5, max_speed_down_mps: 1.5, max_accel_mps2: 2.0,
           min_altitude_m: 2.0, max_altitude_m: 40.0}
  safety_distance_m: 3.0
formations:
  - {name: circle, shape: {circle: {count: 4, radius_m: 6.0}}, offset_m: [0.0, 0.0, 5.0]}
timeline:
  step_s: 0.1
  takeoff: {altitude_m: 3.0, duration_s: 3.0}
  keyframes:
    - {formation: circle, transition_s: 5.0}
  landing: {altitude_m: 3.0, transition_s: 4.0, descent_s: 4.0}
"""


def test_fly_a_show_with_takeoff_and_landing(tmp_path: Path, autopilot: str) -> None:
    from showc.mavlink.fly import show_start_s

    script = tmp_path / "short.yaml"
    script.write_text(SHORT_TAKEOFF_LANDING)
    out = compile_with_missions(script, tmp_path / "out")
    show = read_compiled(out)
    with show_fleet(out, autopilot=autopilot) as fleet:
        result = fly_show(show, endpoints_for(fleet), options=FlyOptions(rate_hz=20.0))
        landed = [v.position_ned_m.copy() for v in fleet.vehicles]
    from showc.compiled.mission import read_setpoints

    start = show_start_s(
        [read_setpoints(out / "drones" / f"drone_{i + 1:03d}.setpoints.csv") for i in range(4)]
    )
    assert start == pytest.approx(3.0)  # the end of the planned 3 s climb: airborne, at rest
    assert any("starts on the ground" in note for note in result.notes)
    assert result.deviation[0] <= TOLERANCE_M, (result.deviation, start)
    assert result.separation[0] >= show.safety_distance_m - TOLERANCE_M
    assert result.landed and all(
        abs(p[2]) < 0.05 and abs(p[0]) < 0.1 and abs(p[1]) < 0.1 for p in landed
    )


def test_fly_refuses_a_drone_off_its_home(compiled: Path, autopilot: str) -> None:
    from showc import geo

    show = read_compiled(compiled)
    homes = homes_for_show(show.origin, show.heading_deg, show.homes_m)
    moved = geo.ned_to_geodetic(np.array([3.0, 0.0, 0.0]), homes[2])  # 3 m north of its home
    homes[2] = (float(moved[0]), float(moved[1]), float(moved[2]))
    with FakeFleet(
        16, 0, homes=homes, limits=show.limits, autopilot=autopilot, boot_scale=BOOT_SCALE
    ) as fleet:
        with pytest.raises(LinkError, match=r"not on their planned homes: drone_003 \(3\.0 m\)"):
            fly_show(show, endpoints_for(fleet))
        assert not any(v.armed for v in fleet.vehicles)


def test_telemetry_that_does_not_flow_is_named_before_arming(
    compiled: Path, autopilot: str
) -> None:
    """Vehicles that take no stream request (the generic one keeps its 2 Hz default, the
    ArduPilot one sends nothing): fly asks for 10 Hz, measures, and refuses with a per-drone
    message; nothing is armed."""
    show = read_compiled(compiled)
    with FakeFleet(
        16,
        0,
        homes=homes_for_show(show.origin, show.heading_deg, show.homes_m),
        limits=show.limits,
        telemetry_hz=2.0,
        autopilot=autopilot,
        boot_scale=BOOT_SCALE,
    ) as fleet:
        for vehicle in fleet.vehicles:
            vehicle.telemetry.set_interval = lambda *_args: False  # type: ignore[method-assign]
            vehicle.telemetry.request_data_stream = lambda *_args: None  # type: ignore[method-assign]
        with pytest.raises(LinkError) as raised:
            fly_show(show, endpoints_for(fleet), options=FlyOptions(ready_timeout_s=4.0))
        assert not any(v.armed for v in fleet.vehicles)
    message = str(raised.value)
    assert not isinstance(raised.value, FlightAbortedError)
    assert message.startswith("telemetry does not flow within 4 s on 16 of 16 drones"), message
    rate = "2.0" if autopilot == "generic" else "0.0"
    assert f"drone_016: LOCAL_POSITION_NED at {rate} Hz (asked 10 Hz)" in message


def test_streams_refused_by_interval_come_by_request_data_stream(compiled: Path) -> None:
    """An ArduPilot that refuses SET_MESSAGE_INTERVAL still streams after REQUEST_DATA_STREAM,
    and fly finds it ready."""
    from showc.mavlink.vehicle import connect, fly_streams, open_fleet, wait_ready

    show = read_compiled(compiled)
    with show_fleet(compiled) as fleet:
        for vehicle in fleet.vehicles:
            vehicle.telemetry.set_interval = lambda *_args: False  # type: ignore[method-assign]
        vehicles = open_fleet(endpoints_for(fleet))
        try:
            connect(vehicles, 5.0)
            report = wait_ready(vehicles, fly_streams(10.0), 10.0)
            assert all(t is not None for t in report.ready_s.values())
            assert vehicles[0].requested["LOCAL_POSITION_NED"].startswith("REQUEST_DATA_STREAM")
            assert vehicles[0].rate_hz("LOCAL_POSITION_NED") >= 7.0
        finally:
            for v in vehicles:
                v.close()
    assert show.n_drones == len(vehicles)


def test_fly_stops_below_min_separation_with_its_own_exit_code(compiled: Path) -> None:
    base = 24500
    with show_fleet(compiled, base):
        result = CliRunner().invoke(
            app,
            ["fly", str(compiled), "--base-port", str(base), "--min-separation", "50"],
        )
    assert result.exit_code == 9, result.output
    assert re.search(
        r"flown separation [\d.]+ m between drone_\d{3} and drone_\d{3} at t = [\d.]+ s is "
        r"below --min-separation 50 m",
        result.output.replace("\n", " "),
    )
    assert "smallest separation flown" in result.output  # the figures came first


def test_a_closed_tcp_link_makes_every_drone_hold(compiled: Path) -> None:
    """Over TCP: drone_005's vehicle closes the connection mid-show (and takes no new one).
    fly names it, and every other drone confirms BRAKE."""
    import socket

    from showc.mavlink.upload import Endpoint
    from showc.names import drone_name

    show = read_compiled(compiled)
    fleet = FakeFleet(
        show.n_drones,
        0,
        homes=homes_for_show(show.origin, show.heading_deg, show.homes_m),
        limits=show.limits,
        tcp_base_port=0,
        boot_scale=BOOT_SCALE,
    )
    with fleet:
        endpoints = [
            Endpoint(i, drone_name(i), f"tcp:127.0.0.1:{port}", i + 1)
            for i, port in enumerate(fleet.tcp_ports)
        ]
        closed = fleet.vehicles[4]

        def close_link() -> None:
            while closed.flight.setpoint is None or closed.position_ned_m[2] > -9.0:
                time.sleep(0.05)
            time.sleep(1.0)
            assert closed.tcp_listener is not None
            closed.tcp_listener.close()  # no reconnection either
            for client in list(closed.tcp_clients):
                client.shutdown(socket.SHUT_RDWR)

        threading.Thread(target=close_link, daemon=True).start()
        with pytest.raises(FlightAbortedError) as raised:
            fly_show(show, endpoints, options=FlyOptions(land=False))
        modes = [v.mode_name for i, v in enumerate(fleet.vehicles) if i != 4]
    message = str(raised.value)
    assert re.match(r"lost link at t = [\d.]+ s with drone_005; ", message), message
    assert "drone_005 (no HEARTBEAT for" in message and "the others confirmed (BRAKE)" in message
    assert modes == ["BRAKE"] * 15


def test_a_fleet_still_booting_is_named_with_what_it_lacks(compiled: Path) -> None:
    """ArduPilot-like vehicles just powered up (home after 20 s, arming after 45 s): with
    --ready-timeout 3 fly names every drone and what it still lacks, before arming any."""
    show = read_compiled(compiled)
    base = 24800
    with FakeFleet(
        show.n_drones,
        base,
        homes=homes_for_show(show.origin, show.heading_deg, show.homes_m),
        limits=show.limits,
        autopilot="ardupilot",
        boot_scale=1.0,
    ) as fleet:
        result = CliRunner().invoke(
            app, ["fly", str(compiled), "--base-port", str(base), "--ready-timeout", "3"]
        )
        assert not any(v.armed for v in fleet.vehicles)
    output = result.output.replace("\n", " ")
    assert result.exit_code == 7, output
    assert "not ready to arm within 3 s on 16 of 16 drones" in output
    assert "drone_016: no HOME_POSITION, EKF not ready (flags 0xa7)" in output
    assert "pre-arm checks failing" in output
