"""Skybrush .skyc import and export: the figures the README quotes.

    .venv/bin/python bench/skyc.py [--shared ../shared]

Prints what the real fixture holds (drones, duration, separation by showc's verifier, the
sampling bound), the fixture's import -> export -> import differences, the 64-drone show's
export read back against its CSVs, and the export's CPU time.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
from typer.testing import CliRunner

from showc.cli import app
from showc.compiled.show import read_compiled
from showc.script_file import load_show
from showc.skyc.convert import skyc_from_plan
from showc.skyc.file import read_skyc, skyc_bytes

ROOT = Path(__file__).resolve().parent.parent
runner = CliRunner()


def _run(*args: str) -> None:
    result = runner.invoke(app, list(args))
    if result.exit_code != 0:
        raise SystemExit(f"showc {' '.join(args)}: exit {result.exit_code}\n{result.output}")


def fixture(shared: Path, work: Path) -> None:
    path = shared / "fixtures" / "skybrush" / "test-show.skyc"
    if not path.exists():
        print(f"fixture: {path} absent, skipped")
        return
    common = ["--origin", "47.5,19.05,110", "--max-accel", "20", "--workers", "1", "-q"]
    _run("import", str(path), "-o", str(work / "fixture"), *common)
    report = json.loads((work / "fixture" / "report.json").read_text())
    imp = report["import"]
    print(
        f"fixture: {report['drones']} drones, {report['duration_s']:.2f} s, min separation "
        f"{report['verification']['min_separation_m']:.3f} m at "
        f"{report['verification']['min_separation_at']['t_s']:.2f} s, max acceleration "
        f"{report['verification']['max_accel_mps2']:.2f} m/s², sampled within "
        f"{imp['deviation_bound_m'] * 1000:.1f} mm (per drone "
        f"{', '.join(f'{b * 1000:.1f}' for b in imp['deviation_bound_per_drone_m'])} mm)"
    )
    _run("import", str(work / "fixture" / "show.skyc"), "-o", str(work / "again"), *common)
    a, b = read_skyc(path), read_skyc(work / "again" / "show.skyc")
    dense = np.linspace(0.0, 230.0, 230_001)
    t_ms = np.arange(0, 230_001, 20)
    dp = max(
        float(np.abs(x.trajectory.position(dense) - y.trajectory.position(dense)).max())
        for x, y in zip(a.drones, b.drones, strict=True)
    )
    dc = max(
        float(np.abs(x.lights.colour_at(t_ms) - y.lights.colour_at(t_ms)).max())
        for x, y in zip(a.drones, b.drones, strict=True)
    )
    print(
        f"fixture import -> export -> import: paths differ by {dp:.3g} m (every ms), colours by {dc:.3g}/255 (every 20 ms)"
    )


def ours(work: Path) -> None:
    script = ROOT / "shows" / "full_show_64.yaml"
    out = work / "64"
    _run("compile", str(script), "-o", str(out), "-q", "--workers", "1")
    compiled = read_compiled(out)
    traj = compiled.trajectory
    skyc = read_skyc(out / "show.skyc")
    at_samples = dense_err = colour_err = 0.0
    probe = np.linspace(traj.times_s[0], traj.times_s[-1], 10 * len(traj.times_s))
    exact = np.stack([traj.state_at(t)[0] for t in probe], axis=1)  # (n, m, 3)
    t_ms = np.arange(0, int(traj.times_s[-1] * 1000) + 1, 20)
    for i, drone in enumerate(skyc.drones):
        at_samples = max(
            at_samples,
            float(np.abs(drone.trajectory.position(traj.times_s) - traj.positions_m[i]).max()),
        )
        dense_err = max(dense_err, float(np.abs(drone.trajectory.position(probe) - exact[i]).max()))
        expected = np.stack(
            [np.interp(t_ms / 1000.0, traj.times_s, traj.colors_rgb[i, :, c]) for c in range(3)],
            axis=1,
        )
        colour_err = max(
            colour_err, float(np.abs(drone.lights.colour_at(t_ms) / 255.0 - expected).max()) * 255
        )
    print(
        f"64-drone export read back: {at_samples:.3g} m at the CSV rows, {dense_err:.3g} m at 10 points "
        f"per step, colours within {colour_err:.3f}/255 every 20 ms; {len((out / 'show.skyc').read_bytes())} bytes"
    )
    _run("import", str(out / "show.skyc"), "-o", str(work / "64again"), "--workers", "1", "-q")
    again = read_compiled(work / "64again").trajectory
    print(
        f"64-drone export -> import: CSV positions differ by {np.abs(again.positions_m - traj.positions_m).max():.3g} m"
    )
    show = load_show(script)
    t0 = time.process_time()
    skyc_bytes(skyc_from_plan(show, traj))
    cpu = time.process_time() - t0
    samples = traj.n_drones * len(traj.times_s)
    print(
        f"export CPU time: {cpu:.3f} s for {samples} drone-samples ({cpu / samples * 1e6:.2f} µs each)"
    )


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--shared", type=Path, default=ROOT.parent / "shared")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        fixture(args.shared, Path(folder))
        ours(Path(folder))


if __name__ == "__main__":
    main()
