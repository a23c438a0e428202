"""Hostile show scripts through `showc validate` and `showc compile`, each in its own process.

    .venv/bin/python bench/hostile.py                 # every case, validate and compile
    .venv/bin/python bench/hostile.py --only bomb     # cases whose name contains "bomb"

Each case runs in a fresh process of the installed `showc` command, as a user would run it
(the console script beside this Python; `python -c "from showc.cli import app; app()"` when
it is not installed). Prints, per case and command, the exit code, the wall and CPU time and
the peak resident memory of the process (from wait4), and the first line of its error; the
first row is a valid script (compiled in full), for the start-up cost every row includes.
Target (issue 13): every hostile input refused in at most 2 s of wall time and 200 MB, with
exit code 2 (or 3 for a show the fleet's limits cannot fly), never a traceback. On a shared
machine the wall time also counts the waits for a core: the load average is printed before
and after, and the CPU time beside the wall time (what the process itself spent). The script
files are generated in a temporary folder; the 40 MB CSV and the 12.5 MB script are written
there too.
"""

from __future__ import annotations

import argparse
import copy
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import yaml

BASE: dict[str, Any] = {
    "showc": 1,
    "show": {
        "name": "hostile",
        "origin": {"latitude_deg": 47.0, "longitude_deg": 8.0, "altitude_amsl_m": 400.0},
    },
    "fleet": {
        "drones": 4,
        "homes": {"grid": {"rows": 2, "columns": 2, "spacing_m": 4.0}},
        "limits": {
            "max_speed_xy_mps": 5.0,
            "max_speed_up_mps": 3.0,
            "max_speed_down_mps": 2.0,
            "max_accel_mps2": 4.0,
            "min_altitude_m": 2.0,
            "max_altitude_m": 50.0,
        },
        "safety_distance_m": 2.0,
    },
    "formations": [
        {
            "name": "square",
            "shape": {"grid": {"rows": 2, "columns": 2, "spacing_m": 4.0}},
            "offset_m": [2.0, 2.0, 10.0],
        }
    ],
    "timeline": {
        "takeoff": {"altitude_m": 5.0, "duration_s": 4.0},
        "keyframes": [{"formation": "square", "transition_s": 4.0, "hold_s": 1.0}],
        "landing": {"transition_s": 5.0, "descent_s": 4.0},
    },
}


def _dump(data: dict[str, Any]) -> str:
    return yaml.safe_dump(data, sort_keys=False)


def _edit(path: str, value: Any) -> Callable[[Path], str]:
    """A case: the base script with one field (dotted path, list indices as numbers) set."""

    def build(folder: Path) -> str:
        data = copy.deepcopy(BASE)
        node: Any = data
        keys = path.split(".")
        for key in keys[:-1]:
            node = node[int(key)] if key.isdigit() else node[key]
        last = keys[-1]
        node[int(last) if last.isdigit() else last] = value
        return _dump(data)

    return build


def _replace(old: str, new: str) -> Callable[[Path], str]:
    """A case: the base script's text with one piece replaced (for YAML that safe_dump
    cannot write: aliases, .inf, quoted numbers)."""

    def build(folder: Path) -> str:
        text = _dump(BASE)
        assert old in text, old
        return text.replace(old, new, 1)

    return build


def _billion_laughs(folder: Path) -> str:
    lines = ['a0: &a0 ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    for level in range(1, 10):
        refs = ",".join([f"*a{level - 1}"] * 9)
        lines.append(f"a{level}: &a{level} [{refs}]")
    return "\n".join(lines) + "\n" + _dump(BASE)


def _bomb_in_field(folder: Path) -> str:
    """points_m of a formation: an alias of a list of 2^25 points built from 25 anchors."""
    bomb = ["x-points:", "  - &b0 [[1.0, 2.0, 3.0], [1.0, 2.0, 3.0]]"]
    bomb += [f"  - &b{k} [*b{k - 1}, *b{k - 1}]" for k in range(1, 25)]
    field = "formations:\n- name: bomb\n  shape:\n    points_m: *b24\n"
    return "\n".join(bomb) + "\n" + _dump(BASE).replace("formations:\n", field, 1)


def _nested(folder: Path) -> str:
    return _dump(BASE).replace("  name: hostile", "  name: " + "[" * 50_000 + "]" * 50_000, 1)


def _huge_script(folder: Path) -> str:
    """12.5 MB: the base script and a long list of home points."""
    rows = "".join(f"  - [{i}.0, 0.0]\n" for i in range(0, 3 * 700_000, 3))
    return _dump(BASE).replace("showc: 1", "x-padding:\n" + rows + "showc: 1", 1)


def _csv(name: str) -> Callable[[Path], str]:
    return _edit("formations.0.shape", {"csv": name})


def _big_csv(folder: Path) -> str:
    row = "1.000000,2.000000,3.000000\n"
    with open(folder / "big.csv", "w", encoding="ascii") as handle:
        for _ in range(40 * 1024 * 1024 // len(row) // 1024):
            handle.write(row * 1024)
    return _csv("big.csv")(folder)


def _symlink_to_device(folder: Path) -> str:
    link = folder / "zero.csv"
    if not link.exists():
        link.symlink_to("/dev/zero")
    return _csv("zero.csv")(folder)


def _fleet(drones: int, transition_s: float) -> Callable[[Path], str]:
    """A large fleet whose transition is obviously too short (refused before assignment)."""

    def build(folder: Path) -> str:
        data = copy.deepcopy(BASE)
        side = round(drones**0.5)
        data["fleet"]["drones"] = side * side
        data["fleet"]["homes"] = {"grid": {"rows": side, "columns": side, "spacing_m": 3.0}}
        data["formations"] = [
            {
                "name": "carpet",
                "shape": {"grid": {"rows": side, "columns": side, "spacing_m": 3.0}},
                "offset_m": [1.5 * (side - 1), 1.5 * (side - 1), 20.0],
            },
            {
                "name": "far",
                "shape": {"grid": {"rows": side, "columns": side, "spacing_m": 3.0}},
                "offset_m": [5000.0, 0.0, 20.0],
            },
        ]
        data["fleet"]["limits"]["max_altitude_m"] = 100.0
        data["timeline"] = {
            "takeoff": {"altitude_m": 20.0, "duration_s": 10.0},
            "keyframes": [
                {"formation": "carpet", "transition_s": 20.0},
                {"formation": "far", "transition_s": transition_s},
            ],
        }
        return _dump(data)

    return build


def _dump_base(folder: Path) -> str:
    """Not hostile: the start-up and checks of a valid 4-drone script, for comparison."""
    return _dump(BASE)


def _day_of_100_000(folder: Path) -> str:
    text = _fleet(100_000, 5.0)(folder)
    return text.replace("transition_s: 20.0", "transition_s: 20.0\n    hold_s: 86400.0", 1)


CASES: dict[str, Callable[[Path], str]] = {
    "baseline: a valid script": _dump_base,
    "billion laughs": _billion_laughs,
    "alias bomb in a field": _bomb_in_field,
    "recursive alias": _replace("  name: hostile", "  name: &n [*n]"),
    "50,000 nested brackets": _nested,
    "12.5 MB script": _huge_script,
    "script is /dev/zero": lambda folder: "",
    "csv: /etc/shadow": _csv("/etc/shadow"),
    "csv: ../ escape": _csv("../../etc/passwd"),
    "csv: /dev/zero": _csv("/dev/zero"),
    "csv: symlink to /dev/zero": _symlink_to_device,
    "csv: 40 MB": _big_csv,
    "speed .inf": _replace("max_speed_xy_mps: 5.0", "max_speed_xy_mps: .inf"),
    "altitude .nan": _replace("altitude_amsl_m: 400.0", "altitude_amsl_m: .nan"),
    "offset .nan": _replace("- 10.0\n", "- .nan\n"),
    "radius 1e308": _edit(
        "obstacles", {"no_fly_zones": [{"name": "z", "center_m": [90.0, 0.0], "radius_m": 1e308}]}
    ),
    "hold_s .inf": _replace("hold_s: 1.0", "hold_s: .inf"),
    "step_s 1e-9": _edit("timeline.step_s", 1e-9),
    "hold_s 1e9": _edit("timeline.keyframes.0.hold_s", 1e9),
    "count 2e9": _edit("formations.0.shape", {"circle": {"count": 2e9, "radius_m": 10.0}}),
    "count 999,999 of 4 drones": _edit(
        "formations.0.shape", {"sphere": {"count": 999_999, "radius_m": 10.0}}
    ),
    "home grid 1e6 x 1e6": _edit(
        "fleet.homes", {"grid": {"rows": 1_000_000, "columns": 1_000_000, "spacing_m": 3.0}}
    ),
    "group range 0-999999999": _edit("groups", [{"name": "g", "drones": ["0-999999999"]}]),
    'speed "2.0"': _replace("max_speed_xy_mps: 5.0", "max_speed_xy_mps: '2.0'"),
    "speed true": _replace("max_speed_xy_mps: 5.0", "max_speed_xy_mps: true"),
    "100,000 drones x 1 day": _day_of_100_000,
    "100,000 drones, 5 km in 5 s": _fleet(100_000, 5.0),
}


def run(command: list[str]) -> tuple[int, float, float, float, str]:
    """(exit code, wall seconds, CPU seconds, peak RSS in MB, first line of stderr) of one
    process. CPU time (user + system) is what the process itself spent: on a shared machine
    the wall time also counts the waits for a core."""
    t0 = time.perf_counter()
    process = subprocess.Popen(
        command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
    )
    assert process.stderr is not None
    err = process.stderr.read()
    _, status, usage = os.wait4(process.pid, 0)
    elapsed = time.perf_counter() - t0
    process.returncode = os.waitstatus_to_exitcode(status)
    first = next((line for line in err.splitlines() if line.strip()), "")
    if "Traceback" in err:
        first = "TRACEBACK: " + err.strip().splitlines()[-1]
    cpu = usage.ru_utime + usage.ru_stime
    return process.returncode, elapsed, cpu, usage.ru_maxrss / 1024.0, first


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", default="", help="run the cases whose name contains this")
    args = parser.parse_args()
    installed = Path(sys.executable).parent / "showc"
    showc = (
        [str(installed)]
        if installed.exists()
        else [sys.executable, "-c", "from showc.cli import app; app()"]
    )
    print(f"load average before (1, 5, 15 min): {_load()}")
    worst_s, worst_cpu, worst_mb, failures = 0.0, 0.0, 0.0, 0
    print(f"{'case':30} {'command':9} {'exit':>4} {'wall s':>7} {'cpu s':>6} {'peak MB':>8}  error")
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "shows"
        root.mkdir()
        for name, build in CASES.items():
            if args.only not in name:
                continue
            folder = root / name.replace(" ", "_").replace("/", "_").replace('"', "")
            folder.mkdir()
            script = folder / "show.yaml"
            if name == "script is /dev/zero":
                script = Path("/dev/zero")
            else:
                script.write_text(build(folder), encoding="utf-8")
            for verb in ("validate", "compile"):
                extra = ["-o", str(folder / "out"), "--workers", "1"] if verb == "compile" else []
                code, seconds, cpu, peak_mb, first = run([*showc, verb, str(script), *extra])
                expected = (0,) if name == "baseline: a valid script" else (2, 3)
                ok = code in expected and seconds <= 2.0 and peak_mb <= 200.0
                failures += not ok
                worst_s, worst_mb = max(worst_s, seconds), max(worst_mb, peak_mb)
                worst_cpu = max(worst_cpu, cpu)
                print(
                    f"{name:30} {verb:9} {code:>4} {seconds:7.2f} {cpu:6.2f} {peak_mb:8.0f}  "
                    f"{'' if ok else 'OVER TARGET '}{first[:110]}"
                )
    print(
        f"worst: {worst_s:.2f} s wall, {worst_cpu:.2f} s CPU, {worst_mb:.0f} MB; {failures} over "
        "target (exit 2/3, 2 s wall, 200 MB; wall time also counts waits for a core)"
    )
    print(f"load average after (1, 5, 15 min): {_load()}")


def _load() -> str:
    return ", ".join(f"{x:.1f}" for x in os.getloadavg())


if __name__ == "__main__":
    main()
