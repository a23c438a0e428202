"""The real Skybrush fixture (../shared/fixtures/skybrush/test-show.skyc): it imports, verifies
and round-trips. Skipped where ../shared is absent; the file is read, never copied."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from showc.cli import app
from showc.compiled.show import read_compiled
from showc.skyc.file import read_skyc

# ../shared beside the repository; SHOWC_SHARED_DIR names it elsewhere (a git worktree)
SHARED = Path(
    os.environ.get("SHOWC_SHARED_DIR", Path(__file__).resolve().parent.parent.parent / "shared")
)
FIXTURE = SHARED / "fixtures" / "skybrush" / "test-show.skyc"
pytestmark = pytest.mark.skipif(
    not FIXTURE.exists(), reason="../shared (the Skybrush fixture) is absent"
)
runner = CliRunner()
# The fixture's paths are straight lines between points: their velocity jumps (1.44 m/s at
# the start of the climb), which any sampling at 0.1 s turns into ~17 m/s². The import judges
# them against an acceleration limit that admits this; separation, speed and altitude keep
# the defaults.
ARGS = ["--origin", "47.5,19.05,110", "--max-accel", "20", "--workers", "1", "-q"]


@pytest.fixture(scope="module")
def imported(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("fixture") / "out"
    result = runner.invoke(app, ["import", str(FIXTURE), "-o", str(out), *ARGS])
    assert result.exit_code == 0, result.output
    return out


def test_the_fixture_is_what_its_readme_says() -> None:
    show = read_skyc(FIXTURE)
    assert show.title == "Test show for Skybrush Live Demo"
    assert len(show.drones) == 3
    assert show.origin is None  # hence --origin
    assert [d.home_m.tolist() for d in show.drones] == [
        [17.5, 10.0, 0.0],
        [12.5, 10.0, 0.0],
        [7.5, 10.0, 0.0],
    ]
    assert [d.takeoff_s for d in show.drones] == [11.66, 11.94, 12.21]
    assert max(d.lights.end_of_program_ms for d in show.drones) == 204_940


def test_the_fixture_imports_and_verifies(imported: Path) -> None:
    report = json.loads((imported / "report.json").read_text())
    assert report["passed"] and report["drones"] == 3
    assert report["duration_s"] == pytest.approx(205.0)
    assert report["verification"]["min_separation_m"] == pytest.approx(5.0)
    assert report["import"]["skyc_min_separation_lower_bound_m"] >= 3.0
    assert 0.0 < report["import"]["deviation_bound_m"] < 0.1
    compiled = read_compiled(imported)
    assert compiled.heading_deg == 0.0  # NWU
    for name in (
        "show.mcap",
        "show.skyc",
        "drones/drone_001.csv",
        "drones/drone_001.waypoints",
        "drones/drone_001.plan",
        "drones/drone_003.setpoints.csv",
    ):
        assert (imported / name).is_file(), name
    # the CSV colours are the light programs' at the samples
    show = read_skyc(FIXTURE)
    t = compiled.trajectory.times_s
    for i, drone in enumerate(show.drones):
        expected = drone.lights.colour_at(np.rint(t * 1000)) / 255.0
        assert np.abs(compiled.trajectory.colors_rgb[i] - expected).max() < 1e-6


def test_the_fixture_without_a_lenient_acceleration_names_the_jumps(tmp_path: Path) -> None:
    result = runner.invoke(
        app, ["import", str(FIXTURE), "-o", str(tmp_path / "out"), "--origin", "47.5,19.05"]
    )
    assert result.exit_code == 5
    assert "accelerates at 16.70 m/s² at t = 12.20 s" in result.output
    assert not (tmp_path / "out").exists()


def test_import_export_import_keeps_paths_within_1_mm_and_colours_every_20_ms(
    imported: Path, tmp_path: Path
) -> None:
    again = tmp_path / "again"
    result = runner.invoke(app, ["import", str(imported / "show.skyc"), "-o", str(again), *ARGS])
    assert result.exit_code == 0, result.output
    first, second = read_skyc(FIXTURE), read_skyc(again / "show.skyc")
    dense = np.linspace(0.0, 230.0, 230_001)  # every millisecond
    t_ms = np.arange(0, 230_001, 20)
    for a, b in zip(first.drones, second.drones, strict=True):
        assert np.abs(a.trajectory.position(dense) - b.trajectory.position(dense)).max() < 1e-3
        assert np.array_equal(a.lights.colour_at(t_ms), b.lights.colour_at(t_ms))
        assert np.allclose(a.home_m, b.home_m)
    assert second.origin == pytest.approx((47.5, 19.05, 110.0))
    assert (
        np.abs(
            read_compiled(again).trajectory.positions_m
            - read_compiled(imported).trajectory.positions_m
        ).max()
        < 1e-6
    )
