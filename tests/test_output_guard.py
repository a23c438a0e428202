"""Issue 13: compile never destroys what showc did not write; OUT honours the umask (issue 12);
SIGTERM mid-compile leaves no staging folder and no worker process behind."""

from __future__ import annotations

import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

from showc.cli import app
from showc.emit.compiled import OUTPUT_MARKER
from tests.conftest import SHOWS, base_script

runner = CliRunner()


def _compile(script: Path, out: Path, *extra: str) -> tuple[int, str]:
    result = runner.invoke(app, ["compile", str(script), "-o", str(out), "--workers", "1", *extra])
    return result.exit_code, result.output


def test_a_folder_showc_did_not_write_is_left_untouched(tmp_path: Path, write_script) -> None:
    """`-o` the script's own folder: before, exit 0 and the other scripts were gone."""
    script = write_script(base_script())
    (tmp_path / "other_show.yaml").write_text("keep me")
    code, output = _compile(script, tmp_path)
    assert code == 6, output
    assert str(tmp_path) in output and "--force" in output and "Traceback" not in output
    assert (tmp_path / "other_show.yaml").read_text() == "keep me" and script.exists()
    assert not [p for p in tmp_path.parent.iterdir() if p.name.startswith(f".{tmp_path.name}.")]


def test_the_guard_is_checked_before_planning(tmp_path: Path, write_script) -> None:
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    code, output = _compile(write_script(base_script()), out)
    assert code == 6 and "planning" not in output  # refused before the planner started
    assert (out / "notes.txt").read_text() == "mine"


def test_absent_empty_and_previous_outputs_are_replaced(tmp_path: Path, write_script) -> None:
    script = write_script(base_script())
    out = tmp_path / "out"
    assert _compile(script, out)[0] == 0  # absent
    assert (out / OUTPUT_MARKER).is_file()
    (out / "stale.txt").write_text("old")
    assert _compile(script, out)[0] == 0  # a previous output, marker and all
    assert not (out / "stale.txt").exists()
    empty = tmp_path / "empty"
    empty.mkdir()
    assert _compile(script, empty)[0] == 0
    assert (empty / "report.json").is_file()


def test_force_replaces_any_folder(tmp_path: Path, write_script) -> None:
    out = tmp_path / "theirs"
    out.mkdir()
    (out / "data.bin").write_text("x")
    code, output = _compile(write_script(base_script()), out, "--force")
    assert code == 0, output
    assert not (out / "data.bin").exists() and (out / "report.json").is_file()


def test_a_file_in_the_way_is_refused(tmp_path: Path, write_script) -> None:
    out = tmp_path / "out"
    out.write_text("a file")
    code, output = _compile(write_script(base_script()), out, "--force")
    assert code == 6 and "is not a folder" in output
    assert out.read_text() == "a file"


def test_output_folder_honours_the_umask(tmp_path: Path, write_script) -> None:
    """Issue 12: OUT was drwx------ (mkdtemp) while OUT/drones was drwxr-xr-x."""
    script = write_script(base_script())
    old = os.umask(0o022)
    try:
        assert _compile(script, tmp_path / "a")[0] == 0
        os.umask(0o027)
        assert _compile(script, tmp_path / "b")[0] == 0
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "a").stat().st_mode) == 0o755
    assert stat.S_IMODE((tmp_path / "a" / "drones").stat().st_mode) == 0o755
    assert stat.S_IMODE((tmp_path / "b").stat().st_mode) == 0o750
    assert stat.S_IMODE((tmp_path / "b" / "drones").stat().st_mode) == 0o750


def _descendants(pid: int) -> set[int]:
    """Every live process below `pid` (from /proc)."""
    parents: dict[int, int] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            parents[int(entry.name)] = int(fields[1])
    found: set[int] = set()
    frontier = {pid}
    while frontier:
        frontier = {child for child, parent in parents.items() if parent in frontier} - found
        found |= frontier
    return found


def _alive(pid: int) -> bool:
    try:
        state = (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _long_write_show(folder: Path) -> Path:
    """400 drones, no conflicts, a five-minute hold: planning is quick and writing long."""
    data = base_script()
    data["fleet"]["drones"] = 400
    data["fleet"]["homes"] = {"grid": {"rows": 20, "columns": 20, "spacing_m": 3.0}}
    grid = {"grid": {"rows": 20, "columns": 20, "spacing_m": 3.0}}
    data["formations"] = [{"name": "carpet", "shape": grid, "offset_m": [28.5, 28.5, 10.0]}]
    data["timeline"] = {
        "takeoff": {"altitude_m": 5.0, "duration_s": 5.0},
        "keyframes": [{"formation": "carpet", "transition_s": 5.0, "hold_s": 300.0}],
    }
    path = folder / "long_write.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")
@pytest.mark.parametrize("phase", ["planning", "writing"])
def test_sigterm_mid_compile_leaves_nothing_behind(tmp_path: Path, phase: str) -> None:
    """A real `showc compile` on two workers, SIGTERM while its pool runs (planning: the
    1,000-drone show's clusters; writing: the drone files), then: exit 143, no hidden staging
    folder, no output, and none of its child processes alive."""
    script = SHOWS / "scale_1000.yaml" if phase == "planning" else _long_write_show(tmp_path)
    out = tmp_path / "out"
    command = [sys.executable, "-c", "from showc.cli import app; app()"]
    process = subprocess.Popen(
        [*command, "compile", str(script), "-o", str(out), "--workers", "2"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    seen: set[int] = set()
    deadline = time.monotonic() + 240.0
    try:
        while time.monotonic() < deadline and process.poll() is None:
            children = _descendants(process.pid)
            seen |= children
            staging = list(tmp_path.glob(".out.staging-*"))
            if children and (bool(staging) == (phase == "writing")):
                break
            time.sleep(0.05)
        assert process.poll() is None, "compile ended before its pool ran"
        assert seen, "no worker process seen"
        time.sleep(0.3)
        seen |= _descendants(process.pid)
        process.send_signal(signal.SIGTERM)
        _, err = process.communicate(timeout=60)
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == 128 + signal.SIGTERM, err
    assert "terminated" in err and "Traceback" not in err
    assert not out.exists()
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith(".out.")]
    time.sleep(0.5)
    assert not [pid for pid in seen if _alive(pid)], "worker processes outlived compile"
