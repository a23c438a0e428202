"""What the missions fly in AUTO is checked (report.json missions.verification): a pair of
missions closer than the safety distance does not stop a compile (the plan and its setpoints,
which `showc fly` streams, are verified), but compile and upload say so, naming the pair."""

from __future__ import annotations

import itertools
import json
import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from showc import cli
from showc.compiled.show import read_compiled


def _with_failed_missions(compiled: Path, out: Path) -> Path:
    shutil.copytree(compiled, out)
    report_path = out / "report.json"
    report = json.loads(report_path.read_text())
    check = report["missions"]["verification"]
    check.update(
        passed=False,
        min_separation_m=2.5,
        min_separation_at={"drones": ["drone_003", "drone_007"], "t_s": 1.25},
        violation_count=3,
    )
    report_path.write_text(json.dumps(report))
    return out


@pytest.fixture
def failed_missions(compiled_paper: Path, tmp_path: Path) -> Path:
    return _with_failed_missions(compiled_paper, tmp_path / "paper")


def test_the_missions_check_is_read_typed(compiled_paper: Path, failed_missions: Path) -> None:
    passing = read_compiled(compiled_paper).missions_check
    assert passing is not None and passing.passed
    assert passing.min_separation.distance_m >= 3.0
    failing = read_compiled(failed_missions).missions_check
    assert failing is not None and not failing.passed
    assert failing.min_separation.distance_m == 2.5
    assert failing.min_separation.drones == ("drone_003", "drone_007")
    assert failing.violation_count == 3


def test_compile_summary_warns_of_missions_that_would_break_separation(
    compiled_paper: Path, failed_missions: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    report = json.loads((compiled_paper / "report.json").read_text())
    cli._print_summary(report, compiled_paper)
    passed = capsys.readouterr()
    assert "missions in AUTO" in passed.out
    assert "warning" not in passed.err
    cli._print_summary(json.loads((failed_missions / "report.json").read_text()), failed_missions)
    failed = capsys.readouterr()
    assert "warning" in failed.err
    assert "2.500 m" in failed.err and "drone_003 & drone_007" in failed.err
    assert "showc fly" in failed.err


def test_upload_warns_before_it_uploads(failed_missions: Path) -> None:
    # nothing listens on these ports: the upload fails (exit 7) after the warning
    result = CliRunner().invoke(cli.app, ["upload", str(failed_missions), "--base-port", "45200"])
    assert result.exit_code == 7
    assert "warning" in result.output
    assert "2.500 m" in result.output and "drone_003 & drone_007" in result.output


def test_each_mission_counts_its_pass_through_waypoints(compiled_paper: Path) -> None:
    from showc.compiled.mission import MAV_CMD_NAV_WAYPOINT, read_waypoints

    report = json.loads((compiled_paper / "report.json").read_text())
    for entry in report["missions"]["drones"]:
        items = read_waypoints(compiled_paper / "drones" / f"{entry['drone']}.waypoints").items
        navs = [it for it in items[1:] if it.command != 178]  # after home, DO_CHANGE_SPEED out
        # a waypoint without a hold that another waypoint follows is flown through
        through = sum(
            1
            for it, after in itertools.pairwise(navs)
            if it.command == MAV_CMD_NAV_WAYPOINT
            and it.param1 == 0
            and after.command == MAV_CMD_NAV_WAYPOINT
        )
        assert entry["pass_through_waypoints"] == through
    assert any(e["pass_through_waypoints"] > 0 for e in report["missions"]["drones"])
