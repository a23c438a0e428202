"""Issue 13: hostile scripts are refused in bounded time and memory, each error at its file,
line and field with exit code 2; data files stay inside the script's folder."""

from __future__ import annotations

import os
import re
import time
import tracemalloc
from pathlib import Path
from typing import Any

import pytest
import yaml
from typer.testing import CliRunner

from showc.cli import app
from showc.errors import ShowScriptError
from showc.script_file import MAX_CSV_BYTES, MAX_SCRIPT_BYTES, load_show
from tests.conftest import base_script

runner = CliRunner()


def _text(data: dict[str, Any]) -> str:
    return yaml.safe_dump(data, sort_keys=False)


def _refused(script: Path, *expected: str, args: tuple[str, ...] = ()) -> str:
    """`showc validate` refuses the script with exit 2, naming it and each expected text, in
    bounded time, without a traceback."""
    t0 = time.perf_counter()
    result = runner.invoke(app, ["validate", str(script), *args])
    elapsed = time.perf_counter() - t0
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output and f"error: {script.parent}" in result.output
    for text in expected:
        assert text in result.output, result.output
    assert elapsed < 20.0  # a guard against a hang, not a timing goal (bench/hostile.py)
    return result.output


def _peak_mb(fn: Any) -> float:
    tracemalloc.start()
    try:
        fn()
    except ShowScriptError:
        pass
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return peak / 1e6


def test_billion_laughs_is_refused_at_its_alias(write_script) -> None:
    lines = ['a0: &a0 ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    lines += [f"a{k}: &a{k} [{','.join([f'*a{k - 1}'] * 9)}]" for k in range(1, 10)]
    script = write_script("\n".join(lines) + "\n" + _text(base_script()))
    _refused(script, "refused", "values once its aliases are expanded")
    assert _peak_mb(lambda: load_show(script)) < 200.0


def test_an_alias_bomb_inside_a_field_is_refused(write_script) -> None:
    bomb = ["x-points:", "  - &b0 [[1.0, 2.0, 3.0], [1.0, 2.0, 3.0]]"]
    bomb += [f"  - &b{k} [*b{k - 1}, *b{k - 1}]" for k in range(1, 25)]
    text = _text(base_script()).replace(
        "formations:\n", "formations:\n- name: bomb\n  shape:\n    points_m: *b24\n", 1
    )
    script = write_script("\n".join(bomb) + "\n" + text)
    output = _refused(script, "aliases are expanded")
    # At the alias where the expansion passes the bound (the anchors already expand that far).
    assert any(f"show.yaml:{line}:" in output for line in range(2, len(bomb) + 1))
    assert _peak_mb(lambda: load_show(script)) < 200.0


def test_moderate_aliases_still_work(write_script) -> None:
    text = _text(base_script()).replace("  limits:\n", "  limits: &limits\n", 1)
    text = text.replace("  safety_distance_m: 2.0", "  safety_distance_m: 2.0\nx-copy: *limits", 1)
    script = write_script(text)
    _refused(script, "x-copy", "unknown key")  # the alias is read; the key is the problem


def test_an_alias_to_its_own_enclosing_anchor_is_refused(write_script) -> None:
    text = _text(base_script()).replace("  name: test", "  name: &n [*n]", 1)
    _refused(write_script(text), "show.yaml:3:", "refers to its own enclosing anchor")


def test_deep_nesting_is_refused_without_recursion(write_script) -> None:
    deep = "[" * 50_000 + "]" * 50_000
    script = write_script(_text(base_script()).replace("  name: test", f"  name: {deep}", 1))
    _refused(script, "show.yaml:3:")
    text = _text(base_script()).replace("  name: test", "  name: " + "[" * 70 + "]" * 70, 1)
    _refused(write_script(text), "more than 64 deep")


def test_a_huge_script_is_refused_before_it_is_parsed(write_script) -> None:
    script = write_script(_text(base_script()) + "#" * (MAX_SCRIPT_BYTES + 1))
    _refused(script, "more than the", "allowed")
    assert _peak_mb(lambda: load_show(script)) < 50.0


def test_a_device_as_script_is_refused() -> None:
    _refused(Path("/dev/zero"), "not a regular file")


NON_FINITE = [
    ("max_speed_xy_mps: 5.0", "max_speed_xy_mps: .inf", "fleet.limits.max_speed_xy_mps"),
    ("altitude_amsl_m: 400.0", "altitude_amsl_m: .nan", "show.origin.altitude_amsl_m"),
    ("altitude_amsl_m: 400.0", "altitude_amsl_m: -.inf", "show.origin.altitude_amsl_m"),
    ("- 10.0\n", "- .nan\n", "formations[0].offset_m[2]"),
    ("hold_s: 1.0", "hold_s: .inf", "timeline.keyframes[0].hold_s"),
]


@pytest.mark.parametrize(("old", "new", "field"), NON_FINITE, ids=[n[1] for n in NON_FINITE])
def test_non_finite_numbers_are_refused_at_their_field(write_script, old, new, field) -> None:
    text = _text(base_script())
    assert old in text
    script = write_script(text.replace(old, new, 1))
    output = _refused(script, field, "finite number")
    line = text.splitlines().index(next(li for li in text.splitlines() if old.strip() in li)) + 1
    assert f"show.yaml:{line}:" in output


OUT_OF_RANGE: list[tuple[str, Any, str]] = [
    (
        "obstacles",
        {"no_fly_zones": [{"name": "z", "center_m": [90, 0], "radius_m": 1e308}]},
        "radius_m",
    ),
    ("timeline.step_s", 1e-9, "timeline.step_s"),
    ("timeline.keyframes.0.hold_s", 1e9, "timeline.keyframes[0].hold_s"),
    ("formations.0.shape", {"circle": {"count": 2e9, "radius_m": 9.0}}, "circle.count"),
    ("formations.0.offset_m", [1e12, 0.0, 10.0], "formations[0].offset_m[0]"),
    ("fleet.limits.max_speed_xy_mps", "2.0", "fleet.limits.max_speed_xy_mps"),
    ("fleet.limits.max_speed_xy_mps", True, "fleet.limits.max_speed_xy_mps"),
    ("fleet.drones", True, "fleet.drones"),
    ("fleet.drones", 4.0, "fleet.drones"),
    ("showc", True, "showc"),
    ("groups", [{"name": "g", "drones": [True]}], "groups[0].drones[0]"),
    ("formations.0.color", [255, True, 0], "formations[0].color"),
]


def _set(data: dict[str, Any], path: str, value: Any) -> None:
    node: Any = data
    keys = path.split(".")
    for key in keys[:-1]:
        node = node[int(key)] if key.isdigit() else node[key]
    node[int(keys[-1]) if keys[-1].isdigit() else keys[-1]] = value


@pytest.mark.parametrize(
    ("path", "value", "field"), OUT_OF_RANGE, ids=[f"{p}={v!r}" for p, v, _ in OUT_OF_RANGE]
)
def test_out_of_range_and_mistyped_numbers_are_refused(write_script, path, value, field) -> None:
    data = base_script()
    _set(data, path, value)
    _refused(write_script(data), field)


@pytest.mark.parametrize(
    ("path", "value", "expected"),
    [
        ("groups", [{"name": "g", "drones": ["0-999999999"]}], "drone 999999999 does not exist"),
        (
            "fleet.homes",
            {"grid": {"rows": 1_000_000, "columns": 1_000_000, "spacing_m": 3.0}},
            "1000000000000 home positions for 4 drones",
        ),
        ("formations.0.shape", {"sphere": {"count": 999_999, "radius_m": 9.0}}, "999999 slots"),
    ],
    ids=["group range", "home grid", "formation count"],
)
def test_sizes_are_checked_before_anything_is_built(write_script, path, value, expected) -> None:
    data = base_script()
    _set(data, path, value)
    script = write_script(data)
    _refused(script, expected)
    assert _peak_mb(lambda: load_show(script)) < 50.0


def test_the_problem_size_is_estimated_and_refused_with_its_figure(write_script) -> None:
    data = base_script()
    data["fleet"]["drones"] = 10_000
    data["fleet"]["homes"] = {"grid": {"rows": 100, "columns": 100, "spacing_m": 3.0}}
    data["timeline"]["keyframes"][1]["hold_s"] = 86_400.0
    script = write_script(data)
    output = _refused(
        script,
        "timeline.keyframes[1].hold_s",
        "too large to plan",
        "10,000 drones x 864,",
    )
    assert re.search(r"steps = 8,64\d,\d{3},000 drone-steps \(about [\d,.]+ GB\)", output)
    assert _peak_mb(lambda: load_show(script)) < 50.0


def _csv_script(write_script, name: str) -> Path:
    data = base_script()
    data["formations"][1]["shape"] = {"csv": name}
    return write_script(data)


@pytest.mark.parametrize("name", ["/etc/shadow", "/etc/passwd", "../../../../etc/passwd"])
def test_csv_outside_the_scripts_folder_is_refused_unread(write_script, name) -> None:
    output = _refused(_csv_script(write_script, name), "formations[1].shape.csv", "outside")
    assert "root:" not in output  # nothing of the file is quoted


def test_csv_that_is_not_a_regular_file_is_refused(tmp_path: Path, write_script) -> None:
    output = _refused(_csv_script(write_script, "/dev/zero"), "formations[1].shape.csv")
    assert "outside" in output
    (tmp_path / "zero.csv").symlink_to("/dev/zero")  # a link out of the folder
    _refused(_csv_script(write_script, "zero.csv"), "outside")
    os.mkfifo(tmp_path / "pipe.csv")  # inside the folder, but opening it would block
    _refused(_csv_script(write_script, "pipe.csv"), "formations[1].shape.csv", "not a regular file")
    (tmp_path / "folder.csv").mkdir()
    _refused(_csv_script(write_script, "folder.csv"), "not a regular file")


def test_symlink_out_of_the_folder_is_refused(tmp_path: Path, write_script) -> None:
    (tmp_path / "escape.csv").symlink_to("/etc/passwd")
    _refused(_csv_script(write_script, "escape.csv"), "outside")


def test_an_oversized_csv_is_refused_before_it_is_read(tmp_path: Path, write_script) -> None:
    with open(tmp_path / "big.csv", "wb") as handle:
        handle.truncate(MAX_CSV_BYTES + 1)  # sparse: no disk space used
    script = _csv_script(write_script, "big.csv")
    _refused(script, "formations[1].shape.csv", "more than the")
    assert _peak_mb(lambda: load_show(script)) < 50.0


def test_csv_rows_are_reported_by_position_not_quoted(tmp_path: Path, write_script) -> None:
    (tmp_path / "slots.csv").write_text("x,y,z\n0,0,10\nsecret-text,0,10\n")
    output = _refused(_csv_script(write_script, "slots.csv"), "slots.csv:3:", "expected numbers")
    assert "secret" not in output


def test_csv_from_a_data_dir(tmp_path: Path, write_script) -> None:
    data_dir = tmp_path / "data"
    data_dir.mkdir()
    (data_dir / "line.csv").write_text("x,y,z\n-6,0,0\n-2,0,0\n2,0,0\n6,0,0\n")
    script = _csv_script(write_script, "line.csv")
    _refused(script, "No such file")
    result = runner.invoke(app, ["validate", str(script), "--data-dir", str(data_dir)])
    assert result.exit_code == 0, result.output
    # Outside both the script's folder and the data folder: still refused.
    assert "outside" in _refused(
        _csv_script(write_script, "/etc/passwd"), args=("--data-dir", str(data_dir))
    )


def test_validate_of_a_huge_fleet_stays_bounded(write_script) -> None:
    """100,000 drones load, resolve and pre-check within memory (no n x n anything)."""
    data = base_script()
    data["fleet"]["drones"] = 90_000
    data["fleet"]["homes"] = {"grid": {"rows": 300, "columns": 300, "spacing_m": 3.0}}
    data["fleet"]["limits"]["max_altitude_m"] = 100.0
    grid = {"grid": {"rows": 300, "columns": 300, "spacing_m": 3.0}}
    data["formations"] = [
        {"name": "carpet", "shape": grid, "offset_m": [448.5, 448.5, 20.0]},
        {"name": "far", "shape": grid, "offset_m": [5000.0, 0.0, 20.0]},
    ]
    data["timeline"] = {
        "takeoff": {"altitude_m": 20.0, "duration_s": 10.0},
        "keyframes": [
            {"formation": "carpet", "transition_s": 20.0},
            {"formation": "far", "transition_s": 5.0},
        ],
    }
    result = runner.invoke(app, ["validate", str(write_script(data))])
    assert result.exit_code == 3, result.output
    assert "timeline.keyframes[1].transition_s" in result.output
    assert "whatever the assignment" in result.output
    assert os.path.getsize(write_script(data)) < 10_000


def test_an_integer_of_thousands_of_digits_is_refused_at_its_line(write_script) -> None:
    """Python refuses to convert it (a ValueError, not a YAML error): before, a traceback."""
    text = _text(base_script()).replace("  drones: 4", "  drones: " + "9" * 5000, 1)
    script = write_script(text)
    line = text.splitlines().index("  drones: " + "9" * 5000) + 1
    _refused(script, f"show.yaml:{line}:", "more than 100 digits")


def test_a_list_as_mapping_key_is_a_yaml_error(write_script) -> None:
    _refused(write_script("showc: 1\n? [a, b]\n: 3\n"), "show.yaml:2:", "unhashable key")
