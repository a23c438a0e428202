"""`showc compile` and `showc validate` from the command line: results, errors, atomic output."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

from showc.cli import app
from tests.conftest import SHOWS, base_script

runner = CliRunner()


def test_compile_paper_show_writes_a_verified_report(tmp_path: Path) -> None:
    out = tmp_path / "paper"
    result = runner.invoke(
        app, ["compile", str(SHOWS / "paper_grid_to_circle.yaml"), "-o", str(out)]
    )
    assert result.exit_code == 0, result.output
    # Off a terminal: no progress bars, one log line per transition and repair round.
    assert "━" not in result.output
    lines = [line for line in result.stderr.splitlines() if "planning " in line]
    assert len(lines) == 1 and lines[0].endswith("planning grid -> circle: 4 conflict cluster(s)")
    report = json.loads((out / "report.json").read_text())
    assert report["schema_version"] == 1 and report["passed"] is True and report["drones"] == 16
    v = report["verification"]
    assert v["min_separation_m"] >= 3.0
    assert v["min_obstacle_clearance_m"] >= 0.0
    assert v["terminal_error_max_m"] <= 1e-3
    for key in (
        "max_speed_xy_mps",
        "max_speed_up_mps",
        "max_speed_down_mps",
        "max_accel_mps2",
        "terminal_error_mean_m",
        "min_separation_at",
    ):
        assert key in v
    (transition,) = report["transitions"]
    assert (
        transition["from"] == "grid" and transition["to"] == "circle" and transition["steps"] == 50
    )
    assert transition["scp_iterations"] >= 1
    assert len(transition["cost"]) == transition["scp_iterations"] + 1
    assert len(transition["solve_s"]) == transition["scp_iterations"]
    assert all(b <= a for a, b in zip(transition["cost"], transition["cost"][1:], strict=False))
    assert set(report["timing"]) >= {"assign_s", "plan_s", "verify_s", "total_s"}
    drones = sorted((out / "drones").glob("drone_[0-9][0-9][0-9].csv"))
    assert len(drones) == 16
    table = np.loadtxt(drones[0], delimiter=",", skiprows=1)
    assert (out / "drones" / "drone_001.csv").read_text().splitlines()[
        0
    ] == "t,x,y,z,vx,vy,vz,ax,ay,az,r,g,b"
    assert table.shape == (51, 13)
    # Rows reproduce each other under zero-order-hold acceleration.
    dt = np.diff(table[:, 0])[:, None]
    predicted = table[:-1, 1:4] + table[:-1, 4:7] * dt + 0.5 * table[:-1, 7:10] * dt**2
    assert np.abs(predicted - table[1:, 1:4]).max() < 1e-6
    assert not list(tmp_path.glob(".paper.staging-*"))
    for name in ("drone_001.waypoints", "drone_001.plan", "drone_001.setpoints.csv"):
        assert (out / "drones" / name).is_file()
    assert (out / "show.mcap").stat().st_size > 0
    assert report["outputs"]["mcap"]["file"] == "show.mcap" and "missions" in report


def test_validate_accepts_the_bundled_shows() -> None:
    for script in sorted(SHOWS.glob("*.yaml")):
        result = runner.invoke(app, ["validate", str(script)])
        assert result.exit_code == 0, f"{script}: {result.output}"
        assert "valid" in result.output


def test_compile_help_documents_the_options() -> None:
    result = runner.invoke(app, ["compile", "--help"])
    assert result.exit_code == 0
    for word in ("--output", "--log-rate", "report.json", "drone_NNN.csv"):
        assert word in result.output


Edit = Callable[[dict[str, Any]], Any]


def _set(path: str, value: Any) -> Edit:
    def edit(data: dict[str, Any]) -> None:
        keys = path.split(".")
        node: Any = data
        for key in keys[:-1]:
            node = node[int(key)] if key.isdigit() else node[key]
        last = keys[-1]
        if value is _DELETE:
            del node[last]
        elif last.isdigit():
            node[int(last)] = value
        else:
            node[last] = value

    return edit


_DELETE = object()

BAD_SCRIPTS: list[tuple[str, Edit | str, int, list[str]]] = [
    ("yaml syntax", "showc: 1\nshow:\n  name: [unclosed\n", 2, ["YAML syntax error", "']'"]),
    ("yaml tab", "showc: 1\nshow:\n\tname: x\n", 2, ["YAML syntax error", ":3"]),
    (
        "missing field",
        _set("fleet.safety_distance_m", _DELETE),
        2,
        ["fleet.safety_distance_m", "required"],
    ),
    ("wrong type", _set("fleet.drones", "many"), 2, ["fleet.drones", "integer"]),
    (
        "negative spacing",
        _set("formations.0.shape.grid.spacing_m", -4.0),
        2,
        ["formations[0].shape.grid.spacing_m", "greater than 0"],
    ),
    (
        "formation larger than fleet",
        _set("formations.1.shape.line.count", 9),
        2,
        ["9 slots", "only 4 drones"],
    ),
    (
        "slot in no-fly zone",
        _set(
            "obstacles",
            {"no_fly_zones": [{"name": "mast", "center_m": [4.0, 4.0], "radius_m": 1.0}]},
        ),
        2,
        ["inside no-fly zone 'mast'"],
    ),
    (
        "infeasible transition",
        _set("timeline.keyframes.1.transition_s", 0.4),
        3,
        ["timeline.keyframes[1].transition_s", "takes at least"],
    ),
    ("unknown key", _set("fleet.colour", "red"), 2, ["fleet.colour", "unknown key"]),
    (
        "unknown formation",
        _set("timeline.keyframes.1.formation", "heart"),
        2,
        ["unknown formation 'heart'"],
    ),
    (
        "slots too close",
        _set("formations.0.shape.grid.spacing_m", 1.0),
        2,
        ["less than the safety distance"],
    ),
    (
        "fewer slots without parking",
        _set("formations.1.shape.line.count", 3),
        2,
        ["parking positions"],
    ),
    (
        "takeoff altitude outside limits",
        _set("timeline.takeoff.altitude_m", 1.0),
        2,
        ["timeline.takeoff.altitude_m"],
    ),
    (
        "too few homes",
        _set("fleet.homes", {"points_m": [[0, 0], [4, 0], [8, 0]]}),
        2,
        ["3 home positions for 4 drones"],
    ),
    (
        "duration not whole steps",
        _set("timeline.keyframes.0.hold_s", 1.05),
        2,
        ["whole number of 0.1 s steps"],
    ),
    (
        "group with unknown drone",
        _set("groups", [{"name": "g", "drones": [0, 9]}]),
        2,
        ["drone 9 does not exist"],
    ),
    ("missing csv", _set("formations.1.shape", {"csv": "nowhere.csv"}), 2, ["nowhere.csv"]),
    ("duplicate key", "showc: 1\nshowc: 1\n", 2, ["key given twice", ":2"]),
    ("bad colour", _set("formations.0.color", "#12345"), 2, ["formations[0].color", "#RRGGBB"]),
]


@pytest.mark.parametrize(
    ("label", "edit", "exit_code", "expected"), BAD_SCRIPTS, ids=[b[0] for b in BAD_SCRIPTS]
)
def test_bad_script_gives_its_own_error_and_writes_nothing(
    tmp_path: Path, write_script, label: str, edit: Edit | str, exit_code: int, expected: list[str]
) -> None:
    if isinstance(edit, str):
        script = write_script(edit)
    else:
        data = base_script()
        edit(data)
        script = write_script(data)
    out = tmp_path / "out"
    result = runner.invoke(app, ["compile", str(script), "-o", str(out)])
    assert result.exit_code == exit_code, result.output
    assert "error:" in result.output and str(script) in result.output
    for text in expected:
        assert text in result.output
    assert "Traceback" not in result.output
    assert not out.exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".out.")]


def test_failed_compile_leaves_an_existing_output_untouched(tmp_path: Path, write_script) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("previous show")
    data = base_script()
    data["timeline"]["keyframes"][1]["transition_s"] = 0.4
    result = runner.invoke(app, ["compile", str(write_script(data)), "-o", str(out)])
    assert result.exit_code == 3
    assert (out / "keep.txt").read_text() == "previous show"


def test_successful_compile_replaces_a_previous_output_whole(tmp_path: Path, write_script) -> None:
    out = tmp_path / "out"
    script = str(write_script(base_script()))
    assert runner.invoke(app, ["compile", script, "-o", str(out)]).exit_code == 0
    (out / "stale.txt").write_text("old")
    result = runner.invoke(app, ["compile", script, "-o", str(out)])
    assert result.exit_code == 0, result.output
    assert not (out / "stale.txt").exists()
    assert (out / "report.json").exists()


def test_bundled_full_show_compiles_and_lands_every_drone_home(tmp_path: Path) -> None:
    out = tmp_path / "full"
    result = runner.invoke(
        app, ["compile", str(SHOWS / "full_show_64.yaml"), "-o", str(out), "--workers", "1"]
    )
    assert result.exit_code == 0, result.output
    report = json.loads((out / "report.json").read_text())
    assert report["passed"] and report["drones"] == 64
    assert report["verification"]["min_separation_m"] >= report["safety_distance_m"]
    assert [t["to"] for t in report["transitions"]] == [
        "carpet",
        "globe",
        "ring",
        "spiral",
        "wall",
        "homes",
    ]
    meta = json.loads((out / "show.json").read_text())
    homes = np.asarray(meta["homes_m"])
    for i in (0, 31, 63):
        last = np.loadtxt(out / "drones" / f"drone_{i + 1:03d}.csv", delimiter=",", skiprows=1)[-1]
        assert np.allclose(last[1:4], homes[i], atol=1e-6)
        assert np.allclose(last[10:13], 0.0)  # lights off on the ground


def test_bundled_scale_show_of_1000_drones_compiles_and_verifies(tmp_path: Path) -> None:
    """Issue 5: `showc compile shows/scale_1000.yaml` passes verification, landing included."""
    out = tmp_path / "scale"
    result = runner.invoke(app, ["compile", str(SHOWS / "scale_1000.yaml"), "-o", str(out)])
    assert result.exit_code == 0, result.output
    report = json.loads((out / "report.json").read_text())
    assert report["passed"] and report["drones"] == 1000
    assert report["verification"]["violation_count"] == 0
    assert report["verification"]["min_separation_m"] >= report["safety_distance_m"]
    assert report["transitions"][-1]["to"] == "homes"
    spots = {tuple(d["landing_spot_m"]) for d in report["missions"]["drones"]}
    assert len(spots) == 1000  # every drone on its own spot of the home grid


def test_infeasible_landing_on_own_homes_suggests_any_home(write_script) -> None:
    """The planner's own verdict on a landing (here reached without compile's pre-checks,
    which refuse 0.4 s whatever the assignment and so suggest no other assignment)."""
    from showc.errors import InfeasibleError
    from showc.plan.show_plan import plan_show
    from showc.script_file import load_show

    data = base_script()
    data["timeline"]["landing"]["transition_s"] = 0.4
    with pytest.raises(InfeasibleError) as raised:
        plan_show(load_show(write_script(data)))
    assert "timeline.landing.transition_s" in raised.value.message
    assert "timeline.landing.homes: any" in (raised.value.hint or "")
    data["timeline"]["landing"]["homes"] = "any"
    with pytest.raises(InfeasibleError) as raised:
        plan_show(load_show(write_script(data)))
    assert "homes: any" not in (raised.value.hint or "")


def test_compile_refuses_an_impossible_landing_before_planning(
    tmp_path: Path, write_script
) -> None:
    data = base_script()
    data["timeline"]["landing"]["transition_s"] = 0.4
    result = runner.invoke(app, ["compile", str(write_script(data)), "-o", str(tmp_path / "o")])
    assert result.exit_code == 3
    assert "show.yaml:" in result.output and "timeline.landing.transition_s" in result.output
    assert "whatever the assignment" in result.output
    assert "planning" not in result.output  # refused before the planner started
