"""Skybrush .skyc import and export: bytecode, Bézier curves, malformed files, --replan, and
our own export of a compiled show read back."""

from __future__ import annotations

import base64
import io
import json
import re
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

from showc.cli import app
from showc.compiled.show import read_compiled
from showc.errors import SkycError
from showc.skyc.bezier import elevate
from showc.skyc.convert import ImportSettings, plan_from_skyc
from showc.skyc.file import read_skyc
from showc.skyc.lights import (
    FADE_TO_COLOR,
    SET_COLOR,
    SLEEP,
    BytecodeError,
    encode_track,
    execute,
    track_from_samples,
)

ROOT = Path(__file__).resolve().parent.parent
runner = CliRunner()
ORIGIN = ["--origin", "47.5,19.05,110"]


# ---------------------------------------------------------------------------------------------
# Light programs


def test_set_fade_sleep_are_executed_on_the_20_ms_tick() -> None:
    code = bytes([SET_COLOR, 255, 0, 0, 50, FADE_TO_COLOR, 0, 0, 255, 25, SLEEP, 0x81, 0x01, 0])
    track = execute(code)
    colours = track.colour_at(np.array([0, 999, 1000, 1250, 1500, 4000, 10_000]))
    assert colours[0].tolist() == [255, 0, 0]
    assert colours[1].tolist() == [255, 0, 0]
    assert colours[2].tolist() == [255, 0, 0]  # the fade starts from the held colour
    assert np.allclose(colours[3], [127.5, 0, 127.5])
    assert colours[4].tolist() == [0, 0, 255]
    assert track.end_of_program_ms == 1500 + 129 * 20  # varint 0x81 0x01 = 129 ticks
    assert colours[6].tolist() == [0, 0, 255]  # held after the end


def test_loops_repeat_their_body_and_gray_black_white_shortcuts() -> None:
    # LOOP_BEGIN 3 { SET_WHITE 5, SET_BLACK 5 } LOOP_END, SET_GRAY 40 10, FADE_TO_BLACK 10
    code = bytes([0x0C, 3, 0x07, 5, 0x06, 5, 0x0D, 0x05, 40, 10, 0x0A, 10, 0x00])
    track = execute(code)
    assert track.end_of_program_ms == 3 * 200 + 200 + 200
    t = np.array([0, 100, 200, 500, 600, 700, 800, 900, 1000])
    got = track.colour_at(t)[:, 0].tolist()
    assert got == [255, 0, 255, 0, 40, 40, 40, 20, 0]


@pytest.mark.parametrize(
    ("code", "offset", "reason"),
    [
        (bytes([0x04, 255, 0, 0, 5, 0x1F]), 5, "unknown opcode 0x1f"),
        (bytes([0x04, 255, 0]), 3, "inside the instruction at byte 0 (blue missing)"),
        (bytes([0x08, 1, 2, 3, 0x85]), 5, "inside the instruction at byte 0 (duration missing)"),
        (bytes([0x02, 5, 0x10, 0, 1, 2, 5]), 2, "SET_COLOR_FROM_CHANNELS"),
        (bytes([0x0D]), 0, "LOOP_END without a LOOP_BEGIN"),
        (bytes([0x0C, 0, 0x01, 0x0D]), 3, "would never end"),
        (bytes([0x12, 40]), 0, "past the program"),
    ],
)
def test_bad_bytecode_names_its_byte_offset(code: bytes, offset: int, reason: str) -> None:
    with pytest.raises(BytecodeError, match=re.escape(reason)) as info:
        execute(code)
    assert info.value.offset == offset


def test_samples_become_fades_and_holds_that_match_every_20_ms() -> None:
    times = np.arange(0, 101) * 0.1
    colours = np.zeros((101, 3))
    colours[:20] = [1.0, 0.0, 0.0]  # hold red
    colours[20:40, 2] = np.linspace(0.0, 1.0, 20)  # a fade to blue
    colours[40:] = [0.2, 0.4, 0.6]  # a jump, then hold
    code = encode_track(track_from_samples(times, colours))
    assert len(code) < 40  # three pieces, not a hundred samples
    track = execute(code)
    t_ms = np.arange(0, 10_001, 20)
    expected = np.stack([np.interp(t_ms / 1000.0, times, colours[:, c]) for c in range(3)], axis=1)
    assert np.abs(track.colour_at(t_ms) / 255.0 - expected).max() <= 0.75 / 255 + 1e-9


def test_degree_elevation_is_exact() -> None:
    rng = np.random.default_rng(3)
    q = rng.normal(size=(3, 3))
    cubic = elevate(list(q))
    s = np.linspace(0, 1, 11)[:, None]
    quadratic = (1 - s) ** 2 * q[0] + 2 * (1 - s) * s * q[1] + s**2 * q[2]
    bernstein = (
        (1 - s) ** 3 * cubic[0]
        + 3 * (1 - s) ** 2 * s * cubic[1]
        + 3 * (1 - s) * s**2 * cubic[2]
        + s**3 * cubic[3]
    )
    assert np.abs(quadratic - bernstein).max() < 1e-14


# ---------------------------------------------------------------------------------------------
# Malformed files: exit 2 with a precise reason


def _drone(
    points: list[Any], lights: bytes = bytes([0x04, 0, 255, 0, 50, 0]), home=None
) -> dict[str, Any]:
    return {
        "type": "generic",
        "settings": {
            "home": home or [points[0][1][0], points[0][1][1], 0.0],
            "trajectory": {"version": 1, "points": points, "takeoffTime": 0.0},
            "lights": {"version": 1, "data": base64.b64encode(lights).decode()},
        },
    }


def _line(x: float, y: float, z: float = 10.0) -> list[Any]:
    return [[0.0, [x, y, 0.0], []], [5.0, [x, y, z], []], [20.0, [x, y, z], []]]


def _write(path: Path, doc: Any, extra: dict[str, bytes] | None = None) -> Path:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        if doc is not None:
            archive.writestr("show.json", doc if isinstance(doc, str) else json.dumps(doc))
        for name, data in (extra or {}).items():
            archive.writestr(name, data)
    path.write_bytes(buffer.getvalue())
    return path


def _show(drones: list[dict[str, Any]], **extra: Any) -> dict[str, Any]:
    return {"version": 1, "meta": {"title": "synthetic"}, "swarm": {"drones": drones}, **extra}


def _good() -> dict[str, Any]:
    return _show([_drone(_line(0, 0)), _drone(_line(5, 0))])


def _bad_cases() -> list[tuple[str, Any, str]]:
    version = _good()
    version["version"] = 2
    back = _good()
    back["swarm"]["drones"][1]["settings"]["trajectory"]["points"][2][0] = 1.0
    point = _good()
    point["swarm"]["drones"][0]["settings"]["trajectory"]["points"][1][1] = [1.0, "x", 2.0]
    controls = _good()
    controls["swarm"]["drones"][0]["settings"]["trajectory"]["points"][1][2] = [[0, 0, 1]] * 3
    opcode = _show(
        [_drone(_line(0, 0)), _drone(_line(5, 0), bytes([0x04, 1, 2, 3, 5, 0x02, 5, 0x42]))]
    )
    truncated = _show([_drone(_line(0, 0), bytes([0x08, 1, 2]))])
    ref = _good()
    ref["swarm"]["drones"][0]["settings"]["lights"] = {"$ref": "./drones/missing.json#"}
    return [
        ("not-json", "{not json", "show.json' line 1: not JSON"),
        ("version", version, "version: unknown format version 2 (showc reads version 1)"),
        (
            "time-back",
            back,
            "swarm.drones[1] (drone 2).settings.trajectory.points[2][0]: time 1 s goes back",
        ),
        ("bad-point", point, "points[1][1][1]: expected a finite numbe"),
        ("controls", controls, "points[1][2]: expected at most 2 control points"),
        (
            "opcode",
            opcode,
            "swarm.drones[1] (drone 2).settings.lights.data: light program byte 7: unknown opcode 0x42",
        ),
        (
            "truncated",
            truncated,
            "lights.data: light program byte 3: the program ends inside the instruction at byte 0 (blue missing)",
        ),
        ("ref", ref, "the archive has no member 'drones/missing.json'"),
        ("no-drones", _show([]), "swarm.drones: expected a non-empty list"),
    ]


@pytest.mark.parametrize(("name", "doc", "reason"), _bad_cases(), ids=[c[0] for c in _bad_cases()])
def test_malformed_skyc_exits_2_with_its_reason(
    tmp_path: Path, name: str, doc: Any, reason: str
) -> None:
    path = _write(tmp_path / f"{name}.skyc", doc)
    with pytest.raises(SkycError, match=re.escape(reason)):
        read_skyc(path)
    out = tmp_path / "out"
    result = runner.invoke(app, ["import", str(path), "-o", str(out), *ORIGIN])
    assert result.exit_code == 2, result.output
    assert str(path) in result.output
    assert not out.exists()


def test_not_a_zip_and_no_show_json_exit_2(tmp_path: Path) -> None:
    text = tmp_path / "plain.skyc"
    text.write_text("hello")
    empty = _write(tmp_path / "empty.skyc", None, {"other.json": b"{}"})
    for path, reason in (
        (text, "not a ZIP archive"),
        (empty, "the archive has no member 'show.json'"),
    ):
        result = runner.invoke(app, ["import", str(path), "-o", str(tmp_path / "out"), *ORIGIN])
        assert result.exit_code == 2
        assert reason in result.output
        assert str(path) in result.output


def test_a_show_without_origin_needs_one(tmp_path: Path) -> None:
    path = _write(tmp_path / "good.skyc", _good())
    result = runner.invoke(app, ["import", str(path), "-o", str(tmp_path / "out")])
    assert result.exit_code == 2
    assert "no geographic origin" in result.output and "--origin" in result.output


# ---------------------------------------------------------------------------------------------
# A planted conflict: exit 5 naming the pair and the time, repaired by --replan


def _crossing() -> dict[str, Any]:
    """Drones 1 and 2 cross at (10, 0, 10) at t = 12.5 s; drones 3 and 4 stay far away."""

    def flight(start: list[float], end: list[float]) -> list[Any]:
        """Rest to rest on every leg (cubic ease: the inner control points on the ends)."""
        ground = [start[0], start[1], 0.0]
        up = [start[0], start[1], 10.0]
        down = [end[0], end[1], 10.0]
        return [
            [0.0, ground, []],
            [6.0, up, [ground, up]],
            [7.0, up, []],
            [18.0, down, [up, down]],
            [25.0, down, []],
        ]

    drones = [
        _drone(flight([0.0, 0.0], [20.0, 0.0]), home=[0.0, 0.0, 0.0]),
        _drone(flight([10.0, -10.0], [10.0, 10.0]), home=[10.0, -10.0, 0.0]),
        _drone(flight([40.0, 0.0], [40.0, 10.0]), home=[40.0, 0.0, 0.0]),
        _drone(flight([50.0, 0.0], [50.0, 10.0]), home=[50.0, 0.0, 0.0]),
    ]
    return _show(
        drones,
        environment={
            "type": "outdoor",
            "location": {"origin": [47.5, 19.05, 110.0], "orientation": 30.0},
        },
    )


def test_a_conflict_fails_with_the_pair_and_time_and_replan_repairs_it(tmp_path: Path) -> None:
    path = _write(tmp_path / "crossing.skyc", _crossing())
    out = tmp_path / "out"
    failed = runner.invoke(app, ["import", str(path), "-o", str(out)])
    assert failed.exit_code == 5, failed.output
    assert "drone_001 & drone_002: 0.000 m apart at t = 12.50 s (limit 3 m)" in failed.output
    assert not out.exists()

    fixed = runner.invoke(app, ["import", str(path), "-o", str(out), "--replan", "--workers", "1"])
    assert fixed.exit_code == 0, fixed.output
    report = json.loads((out / "report.json").read_text())
    assert report["passed"] and report["verification"]["min_separation_m"] >= 3.0
    assert report["import"]["first_verification_passed"] is False
    clusters = report["import"]["replan_rounds"][0]["clusters"]
    assert clusters[0]["drones"] == [0, 1]
    compiled = read_compiled(out)
    assert compiled.heading_deg == pytest.approx(30.0)
    # drones 3 and 4 fly exactly as imported, within the stated bound of the file's paths
    original = read_skyc(path)
    sampled = plan_from_skyc(original, ImportSettings()).trajectory
    t = compiled.trajectory.times_s
    bound = report["import"]["deviation_bound_m"]
    assert 0 < bound < 1e-3
    for i in (2, 3):
        assert (
            np.abs(compiled.trajectory.positions_m[i] - sampled.positions_m[i]).max() < 1e-6
        )  # CSV digits
        assert (
            np.abs(sampled.positions_m[i] - original.drones[i].trajectory.position(t)).max()
            <= bound
        )
    assert np.abs(compiled.trajectory.positions_m[:2] - sampled.positions_m[:2]).max() > 1.0
    again = read_skyc(out / "show.skyc")  # the repaired plan, exported exactly
    for i in range(4):
        assert (
            np.abs(
                again.drones[i].trajectory.position(t) - compiled.trajectory.positions_m[i]
            ).max()
            < 1e-8
        )
    # and the written show verifies on its own, imported as a file like any other
    second = runner.invoke(app, ["import", str(out / "show.skyc"), "-o", str(tmp_path / "second")])
    assert second.exit_code == 0, second.output


# ---------------------------------------------------------------------------------------------
# Our own export, read back


@pytest.fixture(scope="module")
def compiled_64(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("skyc64") / "out"
    result = runner.invoke(
        app,
        [
            "compile",
            str(ROOT / "shows" / "full_show_64.yaml"),
            "-o",
            str(out),
            "-q",
            "--workers",
            "1",
        ],
    )
    assert result.exit_code == 0, result.output
    return out


def test_our_export_reads_back_as_our_csvs_within_1_mm(compiled_64: Path) -> None:
    compiled = read_compiled(compiled_64)
    skyc = read_skyc(compiled_64 / "show.skyc")
    traj = compiled.trajectory
    assert len(skyc.drones) == traj.n_drones == 64
    assert skyc.orientation_deg == pytest.approx(compiled.heading_deg % 360)
    o = compiled.origin
    assert skyc.origin == pytest.approx((o.latitude_deg, o.longitude_deg, o.altitude_amsl_m))
    dense = np.linspace(traj.times_s[0], traj.times_s[-1], 20 * len(traj.times_s))
    worst = worst_colour = 0.0
    for i, drone in enumerate(skyc.drones):
        assert np.allclose(drone.home_m, compiled.homes_m[i])
        exact = np.stack([traj.state_at(t)[0][i] for t in dense[::37]])
        worst = max(worst, float(np.abs(drone.trajectory.position(dense[::37]) - exact).max()))
        worst = max(
            worst,
            float(np.abs(drone.trajectory.position(traj.times_s) - traj.positions_m[i]).max()),
        )
        t_ms = np.arange(0, int(traj.times_s[-1] * 1000) + 1, 20)
        expected = np.stack(
            [np.interp(t_ms / 1000.0, traj.times_s, traj.colors_rgb[i, :, c]) for c in range(3)],
            axis=1,
        )
        worst_colour = max(
            worst_colour, float(np.abs(drone.lights.colour_at(t_ms) / 255.0 - expected).max())
        )
    assert worst < 1e-3
    assert worst < 1e-8  # in fact the nanometre rounding of the control points
    assert worst_colour <= 0.75 / 255 + 1e-9


def test_our_export_imports_back_to_the_same_csvs(compiled_64: Path, tmp_path: Path) -> None:
    out = tmp_path / "again"
    result = runner.invoke(
        app, ["import", str(compiled_64 / "show.skyc"), "-o", str(out), "--workers", "1", "-q"]
    )
    assert result.exit_code == 0, result.output
    before, after = read_compiled(compiled_64).trajectory, read_compiled(out).trajectory
    assert np.allclose(after.times_s, before.times_s)
    assert np.abs(after.positions_m - before.positions_m).max() < 1e-3
    assert np.abs(after.colors_rgb - before.colors_rgb).max() <= 0.75 / 255 + 1e-6
    report = json.loads((out / "report.json").read_text())
    assert report["passed"]
    assert report["import"]["deviation_bound_m"] < 1e-3
    assert report["import"]["limits_from"]["safety_distance_m"] == "file"
