"""Hostile input files of `showc upload`: mission files and the ArduPilot parameter file."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from test_missions_fixtures import PAPER, compile_with_missions
from typer.testing import CliRunner

from showc.cli import app
from showc.compiled.mission import WPL_HEADER, parse_waypoints, read_waypoints
from showc.compiled.params import MAX_PARAMETERS, Parameter, parse_param_file, read_param_file
from showc.errors import InputError
from showc.mavlink import mavlink
from showc.mavlink.protocol import item_message


def wpl(*rows: str) -> str:
    return "\n".join([WPL_HEADER, *rows]) + "\n"


def row(seq: int, frame: str = "3", command: str = "16", p: str = "0", alt: str = "10") -> str:
    return f"{seq}\t0\t{frame}\t{command}\t{p}\t0\t0\t0\t47.3976988\t8.5455304\t{alt}\t1"


@pytest.mark.parametrize(
    ("text", "match"),
    [
        (wpl(row(0), row(1, command="70000")), r"m\.waypoints:3: COMMAND 70000 is not a MAV_CMD"),
        (wpl(row(0, frame="300")), r"m\.waypoints:2: FRAME 300 is not a MAV_FRAME"),
        (wpl(row(0, command="-1")), r"m\.waypoints:2: COMMAND -1"),
        (wpl(row(0, p="inf")), r"m\.waypoints:2: P1 inf is not a float32"),
        (wpl(row(0, p="1e39")), r"m\.waypoints:2: P1 1e\+39 is not a float32"),
        (wpl(row(0, alt="1e39")), r"m\.waypoints:2: ALT 1e\+39 is not a float32"),
        (wpl(row(0, alt="nan")), r"m\.waypoints:2: position .* is not a valid location"),
        (
            wpl(row(0), row(1, frame="x" * 10_000)),
            r"m\.waypoints:3: not a number in '1\t0\tx{76}'$",
        ),
    ],
)
def test_hostile_waypoints_name_file_and_line(text: str, match: str) -> None:
    with pytest.raises(InputError, match=match):
        parse_waypoints(text, "m.waypoints")


def test_nan_params_mean_unset_and_are_kept() -> None:
    mission = parse_waypoints(wpl(row(0, p="nan")), "m.waypoints")
    assert str(mission.items[0].param1) == "nan"
    assert item_message(mission.items[0], 0, 1, 1).pack(mavlink.MAVLink(None))


def test_more_items_than_mission_count_can_carry(tmp_path: Path) -> None:
    path = tmp_path / "big.waypoints"
    path.write_text(wpl(*(row(k) for k in range(65536))))
    with pytest.raises(InputError, match=r"big\.waypoints:65537: more than 65535 items"):
        read_waypoints(path)


def test_every_accepted_item_packs_into_mission_item_int() -> None:
    """What parse_waypoints accepts never fails later in struct.pack (the struct.error crash)."""
    mav = mavlink.MAVLink(None)
    text = wpl(row(0, frame="255", command="65535", p="-3.4e38", alt="3.4e38"), row(1, p="nan"))
    for seq, item in enumerate(parse_waypoints(text, "m.waypoints").items):
        assert item_message(item, seq, 1, 1).pack(mav)


@pytest.fixture(scope="module")
def compiled(tmp_path_factory) -> Path:
    return compile_with_missions(PAPER, tmp_path_factory.mktemp("paper") / "out")


def test_cli_upload_of_a_hostile_waypoints_file_exits_2_naming_file_and_line(
    compiled: Path, tmp_path: Path
) -> None:
    out = tmp_path / "out"
    shutil.copytree(compiled, out)
    path = out / "drones" / "drone_003.waypoints"
    lines = path.read_text().splitlines()
    cells = lines[4].split("\t")
    cells[3] = "70000"
    lines[4] = "\t".join(cells)
    path.write_text("\n".join(lines) + "\n")
    result = CliRunner().invoke(app, ["upload", str(out), "--base-port", "9"])
    assert result.exit_code == 2, result.output
    assert "drone_003.waypoints:5: COMMAND 70000 is not a MAV_CMD" in result.output
    assert "Traceback" not in result.output


# --- the ArduPilot parameter file ------------------------------------------------------------


def test_parameter_file_reads_names_values_and_lines(tmp_path: Path) -> None:
    path = tmp_path / "ardupilot.parm"
    path.write_text(
        "# written by showc compile\n\nWPNAV_SPEED 600   # cm/s\nWPNAV_ACCEL,250\n"
        "LAND_SPEED\t50\nWPNAV_JERK 1.5\n"
    )
    assert read_param_file(path) == (
        Parameter("WPNAV_SPEED", 600.0, 3),
        Parameter("WPNAV_ACCEL", 250.0, 4),
        Parameter("LAND_SPEED", 50.0, 5),
        Parameter("WPNAV_JERK", 1.5, 6),
    )


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("WPNAV_SPEED\n", r"a\.parm:1: expected 'NAME VALUE', got 'WPNAV_SPEED'"),
        ("A 1\nWPNAV_SPEED 5 6\n", r"a\.parm:2: expected 'NAME VALUE'"),
        ("wpnav_speed 5\n", r"a\.parm:1: 'wpnav_speed' is not a parameter name"),
        ("A_NAME_LONGER_THAN_16 5\n", r"a\.parm:1: 'A_NAME_LONGER_THAN_16' is not a parameter"),
        ("WPNAV_SPEED fast\n", r"a\.parm:1: WPNAV_SPEED: 'fast' is not a number"),
        ("WPNAV_SPEED nan\n", r"a\.parm:1: WPNAV_SPEED: nan is not a finite float"),
        ("WPNAV_SPEED 1e39\n", r"a\.parm:1: WPNAV_SPEED: 1e39 is not a finite float"),
        (
            "WPNAV_SPEED 5\n#\nWPNAV_SPEED 6\n",
            r"a\.parm:3: WPNAV_SPEED: set again \(first on line 1\)",
        ),
        (
            "".join(f"P{k} 1\n" for k in range(MAX_PARAMETERS + 1)),
            rf"a\.parm:{MAX_PARAMETERS + 1}: more than {MAX_PARAMETERS} parameters",
        ),
    ],
)
def test_parameter_file_errors_name_file_and_line(text: str, match: str) -> None:
    with pytest.raises(InputError, match=match):
        parse_param_file(text, "a.parm")


def test_parameter_file_is_bounded(tmp_path: Path) -> None:
    path = tmp_path / "huge.parm"
    path.write_text("# " + "x" * (1 << 20) + "\n")
    with pytest.raises(InputError, match=r"huge\.parm: larger than 1048576 bytes"):
        read_param_file(path)
    with pytest.raises(InputError, match=r"missing\.parm: no such file"):
        read_param_file(tmp_path / "missing.parm")
