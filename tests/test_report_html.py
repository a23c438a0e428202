"""OUT/report.html: written by every compile, self-contained, and every plot renders in
headless Chromium (Debian's `chromium`; installed here when missing and we are root)."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

from showc.cli import app
from showc.emit.html import PLOTS, TABLES

runner = CliRunner()
WIDTH = 1100  # CSS pixels of the headless window (device scale factor 1)

# Appended to a copy of the page: writes each plot's box and element counts into the DOM,
# which `--dump-dom` returns after the page ran.
_PROBE = """
<pre id="probe"></pre><script>
const out = {height: document.documentElement.scrollHeight, items: {}};
for (const id of %s) {
  const e = document.getElementById(id);
  if (!e) continue;
  const r = e.getBoundingClientRect();
  out.items[id] = {x: r.left + scrollX, y: r.top + scrollY, w: r.width, h: r.height,
    svg: e.querySelectorAll("svg").length,
    shapes: e.querySelectorAll("path, line, rect, circle, polygon, polyline, image, use").length,
    rows: e.querySelectorAll("tr").length};
}
document.getElementById("probe").textContent = JSON.stringify(out);
</script>
"""


@pytest.fixture(scope="module")
def chromium() -> str:
    found = shutil.which("chromium")
    if found is None and hasattr(os, "geteuid") and os.geteuid() == 0:
        install = subprocess.run(
            ["apt-get", "install", "-y", "chromium"],
            capture_output=True,
            text=True,
            timeout=900,
            check=False,
        )
        if install.returncode != 0:
            pytest.skip(f"chromium could not be installed: {install.stderr.strip()[-300:]}")
        found = shutil.which("chromium")
    if found is None:
        pytest.skip("chromium is not installed and we are not root to install it")
    return found


def _headless(chromium: str, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [
            chromium,
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--hide-scrollbars",
            "--force-device-scale-factor=1",
            "--virtual-time-budget=5000",
            *args,
        ],
        capture_output=True,
        text=True,
        timeout=180,
        check=True,
    )


def test_every_compile_writes_a_self_contained_report(compiled_paper: Path) -> None:
    text = (compiled_paper / "report.html").read_text(encoding="utf-8")
    report = json.loads((compiled_paper / "report.json").read_text())
    assert report["outputs"]["report_html"] == "report.html"
    for plot in PLOTS:
        assert re.search(rf'<figure id="{plot}" class="plot"><svg', text), plot
    for table in TABLES:
        assert f'<table id="{table}">' in text
    # Nothing to fetch: no scripts, stylesheets, images or fonts from anywhere.
    assert "<script" not in text and "<link" not in text and "<img" not in text
    assert not re.search(r'(src|href)="(https?:)?//', text)
    assert "url(http" not in text
    # The figures of report.json, in the table.
    v = report["verification"]
    assert f"{v['min_separation_m']:.3f} m" in text
    assert all(d in text for d in v["min_separation_at"]["drones"])


def test_report_renders_every_plot_in_headless_chromium(
    compiled_paper: Path, chromium: str, tmp_path: Path
) -> None:
    probe = tmp_path / "probe.html"
    page = (compiled_paper / "report.html").read_text(encoding="utf-8")
    ids = json.dumps([*PLOTS, *TABLES])
    probe.write_text(page.replace("</body>", _PROBE % ids + "</body>"), encoding="utf-8")
    dom = _headless(chromium, f"--window-size={WIDTH},1000", "--dump-dom", probe.as_uri()).stdout
    found = re.search(r'<pre id="probe">(.*?)</pre>', dom, re.S)
    assert found, dom[-2000:]
    layout = json.loads(found.group(1))
    items = layout["items"]
    assert set(items) == {*PLOTS, *TABLES}
    for plot in PLOTS:
        box = items[plot]
        assert box["svg"] == 1 and box["shapes"] > 20, (plot, box)
        assert box["w"] > 300 and box["h"] > 150, (plot, box)
    assert items["table-verification"]["rows"] >= 10
    assert items["table-pairs"]["rows"] >= 2
    # The screenshot at the same width (so the same layout), tall enough for the whole page.
    height = int(layout["height"]) + 10
    shot = tmp_path / "report.png"
    _headless(chromium, f"--window-size={WIDTH},{height}", f"--screenshot={shot}", probe.as_uri())
    image = np.asarray(Image.open(shot).convert("RGB")).astype(int)
    assert image.shape[1] == WIDTH and image.shape[0] >= layout["height"] - 20
    for plot in PLOTS:
        box = items[plot]
        x0, y0 = int(box["x"]) + 2, int(box["y"]) + 2
        x1, y1 = int(box["x"] + box["w"]) - 2, int(box["y"] + box["h"]) - 2
        crop = image[y0:y1, x0:x1]
        drawn = np.abs(crop - 255).sum(axis=2) > 30  # not the white background
        colours = len(np.unique(crop.reshape(-1, 3), axis=0))
        assert drawn.mean() > 0.02, (plot, drawn.mean())
        assert colours > 10, (plot, colours)
    # report.png stays in pytest's tmp_path for a person to look at.


def test_large_fleets_get_envelopes_and_rasterized_paths(tmp_path: Path, write_script) -> None:
    from tests.conftest import base_script

    data = base_script()
    data["fleet"]["drones"] = 121
    data["fleet"]["homes"] = {"grid": {"rows": 11, "columns": 11, "spacing_m": 4.0}}
    data["formations"] = [
        {"name": "low", "shape": {"grid": {"rows": 11, "columns": 11, "spacing_m": 4.0}},
         "offset_m": [20.0, 20.0, 10.0]},
        {"name": "high", "shape": {"grid": {"rows": 11, "columns": 11, "spacing_m": 5.0}},
         "offset_m": [20.0, 20.0, 20.0], "color": "#00ff00"},
    ]  # fmt: skip
    data["timeline"]["keyframes"] = [
        {"formation": "low", "transition_s": 4.0, "hold_s": 1.0},
        {"formation": "high", "transition_s": 6.0, "hold_s": 1.0},
    ]
    data["timeline"]["landing"] = {"transition_s": "auto", "descent_s": 4.0, "homes": "any"}
    out = tmp_path / "big"
    result = runner.invoke(app, ["compile", str(write_script(data)), "-o", str(out), "-q"])
    assert result.exit_code == 0, result.output
    text = (out / "report.html").read_text(encoding="utf-8")
    assert text.count("min-max of 121") == 4  # speed, climb, acceleration, altitude
    assert "each of 121 drones" not in text
    for view in ("plot-top", "plot-side"):
        figure = text[text.index(f'<figure id="{view}"') :]
        figure = figure[: figure.index("</figure>")]
        assert "<image" in figure and "data:image/png;base64," in figure
    assert len(text) < 2_000_000
