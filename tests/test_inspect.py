"""`showc inspect`: the summary of plans and flight logs; corrupt, truncated and foreign files refused."""

from __future__ import annotations

import pytest
from mcap.writer import Writer
from test_mcap_flight import fly, make_compiled
from test_mcap_support import fake_report, log_source, paper_show, straight_trajectory
from typer.testing import CliRunner

from showc.cli import app
from showc.errors import LogError
from showc.flown import deviation_from_plan, min_flown_separation
from showc.mcaplog.flight import write_flight_log
from showc.mcaplog.reader import read_log
from showc.mcaplog.writer import write_show_mcap

runner = CliRunner()


@pytest.fixture(scope="module")
def show_log(tmp_path_factory):
    show = paper_show()
    path = tmp_path_factory.mktemp("inspect") / "show.mcap"
    write_show_mcap(
        log_source(show, straight_trajectory(show), fake_report()), path, start_epoch_s=1.8e9
    )
    return path


def bad_files(folder, good):
    """(name, path) of files a log reader must refuse, made from a good log."""
    data = good.read_bytes()
    files = {
        "text": b"showc: 1\nshow: {}\n",
        "empty": b"",
        "magic only": data[:8],
        "truncated half": data[: len(data) // 2],
        "truncated tail": data[:-1],
        "corrupt middle": data[: len(data) // 2] + bytes(64) + data[len(data) // 2 + 64 :],
        "corrupt footer": data[:-40] + bytes(32) + data[-8:],
    }
    foreign = folder / "foreign.mcap"
    with open(foreign, "wb") as stream:  # a valid MCAP file written by another tool
        writer = Writer(stream)
        writer.start(profile="", library="someone else")
        schema = writer.register_schema("other.Thing", "jsonschema", b"{}")
        channel = writer.register_channel("/other", "json", schema)
        writer.add_message(channel, log_time=1, data=b"{}", publish_time=1)
        writer.finish()
    out = [("foreign", foreign)]
    for name, content in files.items():
        path = folder / f"{name.replace(' ', '_')}.mcap"
        path.write_bytes(content)
        out.append((name, path))
    return out


def test_inspect_summarizes_a_planned_show(show_log):
    result = runner.invoke(app, ["inspect", str(show_log)])
    assert result.exit_code == 0, result.output
    out = result.output
    assert "planned show of 'Paper scenario: grid to circle'" in out
    assert "drones      16" in out
    assert "6.0 s planned" in out
    assert "2027-01-15T08:00:00+00:00" in out  # 1.8e9 s
    for topic, schema in [
        ("/scene", "foxglove.SceneUpdate"),
        ("/tf", "foxglove.FrameTransform"),
        ("/drones/poses", "foxglove.PosesInFrame"),
        ("/verify", "showc.VerifyTick"),
    ]:
        assert any(line.split()[:2] == [topic, schema] for line in out.splitlines()), topic
    assert "deviation" not in out
    # The straight lines of the test trajectory are not planned: some ticks break the separation.
    assert "violations at" in out


def test_inspect_of_a_flight_log_prints_the_fly_commands_figures(tmp_path):
    compiled = make_compiled(tmp_path / "out")
    telemetry = fly(compiled, seed=4)
    path = tmp_path / "flight.mcap"
    write_flight_log(path, compiled, telemetry)
    worst, drone, t_s = deviation_from_plan(compiled.trajectory, telemetry)
    distance, a, b, t_sep = min_flown_separation(telemetry)
    result = runner.invoke(app, ["inspect", str(path)])
    assert result.exit_code == 0, result.output
    assert (
        f"worst {worst:.3f} m from the plan (drone_{drone + 1:03d} at t = {t_s:.2f} s)"
        in result.output
    )
    assert (
        f"smallest separation {distance:.3f} m (drone_{a + 1:03d}, drone_{b + 1:03d}) "
        f"at t = {t_sep:.2f} s"
    ) in result.output
    assert "/telemetry/drone_016" in result.output


def test_inspect_refuses_bad_files_with_a_clear_message(show_log, tmp_path):
    for name, path in bad_files(tmp_path, show_log):
        with pytest.raises(LogError):
            read_log(path)
        result = runner.invoke(app, ["inspect", str(path)])
        assert result.exit_code == 8, (name, result.output)
        assert "error:" in result.output and str(path) in result.output.replace("\n", ""), name
        assert "Traceback" not in result.output, name


def test_inspect_names_what_is_wrong(show_log, tmp_path):
    files = dict(bad_files(tmp_path, show_log))
    messages = {
        name: runner.invoke(app, ["inspect", str(path)]).output for name, path in files.items()
    }
    assert "not an MCAP file" in messages["text"]
    assert "not an MCAP file" in messages["empty"]
    assert "truncated" in messages["truncated half"] and "truncated" in messages["magic only"]
    assert "not a showc log" in messages["foreign"]
    assert "corrupt" in messages["corrupt middle"]
    missing = runner.invoke(app, ["inspect", str(tmp_path / "nope.mcap")])
    assert missing.exit_code == 8 and "no such file" in missing.output
    folder = runner.invoke(app, ["inspect", str(tmp_path)])
    assert folder.exit_code == 8 and "folder" in folder.output


def _flight_log(tmp_path, telemetry_filter=None):
    compiled = make_compiled(tmp_path / "out")
    telemetry = fly(compiled, seed=4)
    if telemetry_filter is not None:
        telemetry.samples[:] = [s for s in telemetry.samples if telemetry_filter(s)]
    path = tmp_path / "flight.mcap"
    write_flight_log(path, compiled, telemetry)
    return compiled, telemetry, path


def test_inspect_warns_when_the_flown_separation_is_below_the_safety_distance(tmp_path):
    """The test trajectory's straight lines bring drones closer than the show's safety distance:
    a warning names the pair and the time; the exit code stays 0."""
    compiled, telemetry, path = _flight_log(tmp_path)
    distance, a, b, t_sep = min_flown_separation(telemetry)
    assert distance < compiled.safety_distance_m
    result = runner.invoke(app, ["inspect", str(path)])
    assert result.exit_code == 0, result.output
    assert (
        f"warning: flown separation {distance:.3f} m between drone_{a + 1:03d} and "
        f"drone_{b + 1:03d} at t = {t_sep:.2f} s is below the show's safety distance "
        f"{compiled.safety_distance_m:g} m"
    ) in result.output.replace("\n", " ")


def test_inspect_min_separation_makes_it_an_error(tmp_path):
    _compiled, telemetry, path = _flight_log(tmp_path)
    distance, a, b, t_sep = min_flown_separation(telemetry)
    below = runner.invoke(app, ["inspect", str(path), "--min-separation", f"{distance + 0.01}"])
    assert below.exit_code == 9, below.output
    assert (
        f"flown separation {distance:.3f} m between drone_{a + 1:03d} and drone_{b + 1:03d} "
        f"at t = {t_sep:.2f} s is below --min-separation"
    ) in below.output.replace("\n", " ")
    above = runner.invoke(app, ["inspect", str(path), "--min-separation", f"{distance - 0.01}"])
    assert above.exit_code == 0, above.output


def test_inspect_says_nothing_when_the_drones_kept_their_distance(tmp_path):
    # drone_001 and drone_004 only: never closer than 9.6 m in the plan
    _compiled, _telemetry, path = _flight_log(tmp_path, lambda s: s.drone in (0, 3))
    result = runner.invoke(app, ["inspect", str(path), "--min-separation", "3"])
    assert result.exit_code == 0, result.output
    assert "smallest separation" in result.output and "warning" not in result.output
