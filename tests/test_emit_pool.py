"""The emit pool: files written by chunks on worker processes are the same bytes as those
written in process, and a failing job stops the compile with nothing written."""

from __future__ import annotations

import json
import multiprocessing
import os
from pathlib import Path

import pytest
from test_missions_fixtures import paper_show, straight_show
from typer.testing import CliRunner

from showc.cli import app
from showc.emit import missions
from showc.emit.compiled import write_trajectory_csvs
from showc.emit.drones import write_drone_files
from showc.emit.pool import EmitPool, chunk_bounds
from showc.errors import OutputError
from showc.show.model import Show
from tests.conftest import SHOWS

runner = CliRunner()


def files_of(folder: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()
    }


def test_chunks_cover_every_drone_once() -> None:
    for count in (1, 7, 64, 1000, 10_000):
        for processes in (1, 2, 8):
            bounds = chunk_bounds(count, processes, 64)
            assert [b - a for a, b in bounds if b - a > 64] == []
            assert [i for a, b in bounds for i in range(a, b)] == list(range(count))
    assert chunk_bounds(0, 2, 64) == []
    assert len(chunk_bounds(100, 2, 64)) == 8  # about four jobs per process


@pytest.mark.parametrize("takeoff", [False, True])
def test_pool_writes_the_files_the_serial_writers_write(tmp_path: Path, takeoff: bool) -> None:
    show = paper_show()
    trajectory = straight_show(show, takeoff=takeoff)
    serial, pooled = tmp_path / "serial", tmp_path / "pooled"
    write_trajectory_csvs(trajectory, serial / "drones")
    expected = missions.write_missions(show, trajectory, serial)
    with EmitPool(show, workers=2, min_pool_values=0) as pool:
        assert pool.processes(trajectory.positions_m.size) == 2
        # a synthetic trajectory, not a verified plan: the files only, no mission check
        section = write_drone_files(show, trajectory, pooled / "drones", pool, check=False)
    assert section == expected
    written = files_of(pooled)
    assert len(written) == 4 * show.n_drones + 1  # and ardupilot.parm
    assert written == files_of(serial)


def _fail_on_odd(show: Show, job: int) -> int:
    if job % 2:
        raise OutputError(f"job {job} of {show.name} failed")
    return job


def test_a_failing_job_raises_its_own_error_in_the_caller() -> None:
    with (
        EmitPool(paper_show(), workers=2, min_pool_values=0) as pool,
        pytest.raises(OutputError, match=r"job 1 of .* failed"),
    ):
        list(pool.map(_fail_on_odd, range(6), values=1))


def test_compile_with_workers_writes_what_one_process_writes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr("showc.emit.pool.POOL_FROM_VALUES", 0)  # the paper show is small
    outputs = {}
    for workers in ("1", "2"):
        out = tmp_path / f"workers_{workers}"
        script = str(SHOWS / "paper_grid_to_circle.yaml")
        result = runner.invoke(app, ["compile", script, "-o", str(out), "--workers", workers])
        assert result.exit_code == 0, result.output
        files = files_of(out)
        # Planner and emit times differ from run to run, and the log carries them.
        report = json.loads(files.pop("report.json"))
        files.pop("show.mcap")
        outputs[workers] = (files, report["missions"])
    assert outputs["1"] == outputs["2"]


@pytest.mark.skipif(
    multiprocessing.get_start_method() != "fork", reason="the workers must inherit the patch"
)
def test_a_failing_pool_job_leaves_no_output(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr("showc.emit.pool.POOL_FROM_VALUES", 0)
    out = tmp_path / "out"
    # Every drone CSV fails to write, in the workers (forked after the patch).
    monkeypatch.setattr("showc.emit.drones.write_trajectory_csv", _unwritable_csv)
    script = str(SHOWS / "paper_grid_to_circle.yaml")
    result = runner.invoke(app, ["compile", script, "-o", str(out), "--workers", "2"])
    assert result.exit_code == 6, result.output
    assert "cannot write" in result.output
    assert list(tmp_path.iterdir()) == []


def _unwritable_csv(folder: Path, *_: object) -> None:
    raise PermissionError(13, "Permission denied", str(folder / "drone_001.csv"))


def _exit_worker(show: Show, job: int) -> int:
    os._exit(3)  # as if the worker were killed


def test_a_killed_worker_is_an_output_error() -> None:
    with (
        EmitPool(paper_show(), workers=2, min_pool_values=0) as pool,
        pytest.raises(OutputError, match="a process writing the output stopped"),
    ):
        list(pool.map(_exit_worker, range(4), values=1))
