"""show.mcap of a really compiled show: positions equal the trajectory files, figures agree."""

from __future__ import annotations

import json

import numpy as np
import pytest
from test_mcap_support import PAPER, log_source, read_back
from typer.testing import CliRunner

from showc.cli import app
from showc.compile import CompileOptions, compile_show
from showc.compiled.show import read_compiled
from showc.mcaplog.writer import write_show_mcap
from showc.script_file import load_show


@pytest.fixture(scope="module")
def compiled(tmp_path_factory):
    """The paper show compiled with show.mcap written by the compile."""
    out = tmp_path_factory.mktemp("paper") / "out"
    compile_show(PAPER, out, CompileOptions(log_rate_hz=10.0))
    return read_compiled(out)


def test_the_compile_writes_show_mcap_and_reports_it(compiled):
    report = json.loads(compiled.report_json_text)
    entry = report["outputs"]["mcap"]
    path = compiled.folder / entry["file"]
    back = read_back(path)
    assert entry["messages"] == sum(len(rows) for rows in back.messages.values())
    assert entry["ticks"] == len(back.messages["/scene"])
    assert back.attachments["show.yaml"][1] == (compiled.folder / "show.yaml").read_bytes()
    # The attached report is the final one: the folder's report.json, byte for byte, with
    # the log's own entry and the emit timing.
    media_type, attached = back.attachments["report.json"]
    assert media_type == "application/json"
    assert attached == (compiled.folder / "report.json").read_bytes()
    assert {"emit_s", "total_s"} <= set(report["timing"])
    assert "bytes" not in entry  # the file's size is not known while it still holds the report
    for target in (path, compiled.folder):  # the folder stands for its show.mcap
        result = CliRunner().invoke(app, ["inspect", str(target)])
        assert result.exit_code == 0, result.output
        assert "planned show of 'Paper scenario: grid to circle'" in result.output
        assert "violations" not in result.output


def test_positions_equal_the_trajectory_files(compiled, tmp_path):
    show = load_show(PAPER)
    path = tmp_path / "show.mcap"
    report = json.loads(compiled.report_json_text)
    write_show_mcap(log_source(show, compiled.trajectory, report), path, start_epoch_s=1.8e9)
    back = read_back(path)
    drones = compiled.folder / "drones"
    tables = [
        np.loadtxt(drones / f"drone_{i + 1:03d}.csv", delimiter=",", skiprows=1)
        for i in range(show.n_drones)
    ]
    assert len(back.messages["/scene"]) == len(tables[0])
    for k, (_, _, scene) in enumerate(back.messages["/scene"]):
        spheres = {e.id: e.spheres[0] for e in scene.entities if e.id.startswith("drone_")}
        for i, table in enumerate(tables):
            p = spheres[f"drone_{i + 1:03d}"].pose.position
            assert np.allclose((p.x, p.y, p.z), table[k, 1:4], atol=1e-8, rtol=0)
    for k, (_, _, state) in enumerate(back.messages["/drones/state"]):
        assert np.allclose(state["velocity_mps"], [t[k, 4:7] for t in tables], atol=1e-8, rtol=0)


def test_sampled_figures_never_beat_the_continuous_verifier(compiled, tmp_path):
    show = load_show(PAPER)
    path = tmp_path / "show.mcap"
    report = json.loads(compiled.report_json_text)
    entry = write_show_mcap(
        log_source(show, compiled.trajectory, report), path, log_rate_hz=20.0, start_epoch_s=1.8e9
    )
    assert entry["mcap"]["file"] == "show.mcap" and path.exists()
    back = read_back(path)
    verify = [m for _, _, m in back.messages["/verify"]]
    continuous = json.loads(compiled.report_json_text)["verification"]["min_separation_m"]
    sampled = min(v["min_separation_m"] for v in verify)
    assert continuous - 1e-9 <= sampled <= continuous + 0.05
    assert all(v["violations"] == [] for v in verify)
    stats = [m for _, _, m in back.messages["/planner/stats"]]
    iterations = json.loads(compiled.report_json_text)["transitions"][0]["scp_iterations"]
    assert [s["iteration"] for s in stats] == list(range(iterations + 1))
    assert all(isinstance(s["cost"], float) for s in stats)
