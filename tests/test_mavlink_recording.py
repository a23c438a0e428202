"""The fake fleet records what it flies (`fake-vehicles --record`), as a flight log."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from test_missions_fixtures import PAPER, compile_with_missions
from typer.testing import CliRunner

from showc.cli import app
from showc.compiled.show import read_compiled
from showc.flown import deviation_from_plan
from showc.mavlink.fake import FakeFleet, homes_for_show
from showc.mavlink.recording import FleetRecorder, align_to_plan
from showc.mcaplog.flight import write_flight_log
from showc.mcaplog.reader import read_log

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
        autopilot="generic",  # until fly requests streams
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
    write_flight_log(simulated, show, align_to_plan(recorder.telemetry, show.trajectory))
    own = read_log(simulated).telemetry
    assert own is not None and own.drones == 16
    for i in range(16):
        times, _ = own.track(i)
        assert len(times) > 40 and times[0] < 0.1 and times[-1] > show.trajectory.duration_s - 0.1
    own_deviation, _, _ = deviation_from_plan(show.trajectory, own)
    flown = read_log(received).telemetry
    assert flown is not None
    fly_deviation, _, _ = deviation_from_plan(show.trajectory, flown)
    assert own_deviation <= 0.5 and fly_deviation <= 0.5
    assert abs(own_deviation - fly_deviation) <= 0.25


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
