"""The fake fleet records what it flies (`fake-vehicles --record`), as a flight log."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from test_missions_fixtures import PAPER, compile_with_missions
from typer.testing import CliRunner

from showc.cli import app
from showc.compiled.mission import read_setpoints
from showc.compiled.show import read_compiled
from showc.flown import deviation_from_plan
from showc.mavlink.fake import FakeFleet, homes_for_show
from showc.mavlink.fly import FlyOptions, fly_show, show_start_s
from showc.mavlink.recording import FleetRecorder
from showc.mcaplog.flight import write_flight_log
from showc.mcaplog.reader import read_log
from showc.names import drone_name

pytestmark = pytest.mark.timeout(120)


@pytest.fixture(scope="module")
def compiled(tmp_path_factory) -> Path:
    return compile_with_missions(PAPER, tmp_path_factory.mktemp("paper") / "out")


def test_fleet_recording_agrees_with_what_fly_received(compiled: Path, tmp_path: Path) -> None:
    show = read_compiled(compiled)
    recorder = FleetRecorder(show.n_drones, show.origin, show.heading_deg)
    base = 24600
    fleet = FakeFleet(
        show.n_drones,
        base,
        homes=homes_for_show(show.origin, show.heading_deg, show.homes_m),
        limits=show.limits,
        recorder=recorder,
    )
    for vehicle in fleet.vehicles:  # a brisk climb and landing keep the test short
        vehicle.params["WPNAV_SPEED_UP"] = 300.0
        vehicle.params["LAND_SPEED"] = 200.0
    received = tmp_path / "received.mcap"
    with fleet:
        result = CliRunner().invoke(
            app, ["fly", str(compiled), "--base-port", str(base), "--record", str(received)]
        )
    assert result.exit_code == 0, result.output
    # The fly command's log: inspect reports the very deviation fly printed.
    printed = re.search(r"worst deviation from the plan\D*([\d.]+) m", result.output)
    inspected = CliRunner().invoke(app, ["inspect", str(received)])
    assert inspected.exit_code == 0, inspected.output
    found = re.search(r"deviation\s+worst ([\d.]+) m", inspected.output)
    assert printed is not None and found is not None
    assert float(found.group(1)) == pytest.approx(float(printed.group(1)), abs=1e-3)
    # The fleet's own log of what it simulated, aligned to the show clock, agrees with what
    # fly received, within the fly tolerance.
    simulated = tmp_path / "simulated.mcap"
    aligned, on_clock = recorder.on_flight_clock(
        show_start_s(_tables(compiled)), show.trajectory.duration_s
    )
    assert on_clock
    write_flight_log(simulated, show, aligned)
    own = read_log(simulated).telemetry
    assert own is not None and own.drones == 16
    for i in range(16):
        times, _ = own.track(i)
        # every 0.1 s through the show (a loaded machine may starve the fleet's thread a while)
        assert len(times) > 40 and times[0] < 0.5 and times[-1] > show.trajectory.duration_s - 0.5
    own_deviation, _, _ = deviation_from_plan(show.trajectory, own)
    flown = read_log(received).telemetry
    assert flown is not None
    fly_deviation, _, _ = deviation_from_plan(show.trajectory, flown)
    assert own_deviation <= 0.5 and fly_deviation <= 0.5
    assert abs(own_deviation - fly_deviation) <= 0.05
    _assert_same_tracks(own, flown)


def _tables(compiled: Path) -> list:
    count = read_compiled(compiled).n_drones
    return [
        read_setpoints(compiled / "drones" / f"{drone_name(i)}.setpoints.csv") for i in range(count)
    ]


def _assert_same_tracks(own, flown, tolerance_m: float = 0.05) -> None:
    """The fleet's own record and fly's telemetry put each drone at the same place at the same
    show time (between the fleet's samples, at most its speed times 0.1 s of curvature)."""
    import numpy as np

    for drone, (times, positions) in flown.tracks().items():
        own_t, own_p = own.track(drone)
        inside = (times >= own_t[0]) & (times <= own_t[-1])
        at = np.stack([np.interp(times[inside], own_t, own_p[:, k]) for k in range(3)], axis=1)
        worst = float(np.linalg.norm(at - positions[inside], axis=1).max())
        assert worst <= tolerance_m, (drone, worst)


def test_a_show_that_starts_on_the_ground_is_logged_on_the_fly_clock(tmp_path: Path) -> None:
    """A show with a takeoff: fly flies it from the end of the planned climb; the fleet's log
    must be on the same clock (a best-fit shift put it 1.94 s off: inspect said 9.689 m on a
    flight fly measured at 0.187 m)."""
    from test_mavlink_fly import SHORT_TAKEOFF_LANDING

    script = tmp_path / "short.yaml"
    script.write_text(SHORT_TAKEOFF_LANDING)
    compiled = compile_with_missions(script, tmp_path / "out")
    show = read_compiled(compiled)
    recorder = FleetRecorder(show.n_drones, show.origin, show.heading_deg)
    fleet = FakeFleet(
        show.n_drones,
        0,
        homes=homes_for_show(show.origin, show.heading_deg, show.homes_m),
        limits=show.limits,
        recorder=recorder,
    )
    for vehicle in fleet.vehicles:
        vehicle.params["WPNAV_SPEED_UP"] = 300.0
        vehicle.params["LAND_SPEED"] = 200.0
    from test_missions_fixtures import endpoints_for

    with fleet:
        result = fly_show(show, endpoints_for(fleet), options=FlyOptions(land=False))
    start = show_start_s(_tables(compiled))
    assert start == pytest.approx(3.0)
    aligned, on_clock = recorder.on_flight_clock(start, show.trajectory.duration_s)
    assert on_clock
    times = [s.t_s for s in aligned.samples]
    assert min(times) >= start - 1e-9 and max(times) <= show.trajectory.duration_s + 1e-9
    log = tmp_path / "simulated.mcap"
    write_flight_log(log, show, aligned)
    inspected = CliRunner().invoke(app, ["inspect", str(log)])
    found = re.search(r"deviation\s+worst ([\d.]+) m", inspected.output)
    assert found is not None, inspected.output
    assert result.deviation[0] <= 0.5
    assert float(found.group(1)) == pytest.approx(result.deviation[0], abs=0.05)
    _assert_same_tracks(aligned, result.telemetry)


def test_a_fleet_never_flown_by_fly_has_no_show_clock(compiled: Path) -> None:
    show = read_compiled(compiled)
    recorder = FleetRecorder(show.n_drones, show.origin, show.heading_deg)
    with FakeFleet(
        show.n_drones,
        0,
        homes=homes_for_show(show.origin, show.heading_deg, show.homes_m),
        limits=show.limits,
        recorder=recorder,
    ) as fleet:
        vehicle = fleet.vehicles[0]
        vehicle.armed = True  # armed by hand: samples, but no setpoint stamped by fly
        import time

        time.sleep(0.5)
    telemetry, on_clock = recorder.on_flight_clock(0.0, show.trajectory.duration_s)
    assert not on_clock and telemetry is recorder.telemetry and telemetry.samples


def test_record_needs_a_compiled_show(tmp_path: Path) -> None:
    result = CliRunner().invoke(
        app,
        [
            "fake-vehicles",
            "--count",
            "2",
            "--base-port",
            "24700",
            "--duration",
            "0.2",
            "--record",
            str(tmp_path / "x.mcap"),
        ],
    )
    assert result.exit_code == 7
    assert "--record needs --show" in result.output
    assert not (tmp_path / "x.mcap").exists()


def test_nothing_armed_writes_no_log(compiled: Path, tmp_path: Path) -> None:
    log = tmp_path / "idle.mcap"
    result = CliRunner().invoke(
        app,
        [
            "fake-vehicles",
            "--show",
            str(compiled),
            "--base-port",
            "24720",
            "--duration",
            "0.3",
            "--record",
            str(log),
        ],
    )
    assert result.exit_code == 0, result.output
    assert "nothing flown" in result.output
    assert not log.exists()
