"""Shared fixtures: small show scripts written into tmp_path."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import pytest
import yaml

ROOT = Path(__file__).resolve().parent.parent
SHOWS = ROOT / "shows"
SHARED = ROOT.parent / "shared"

BASE_SCRIPT: dict[str, Any] = {
    "showc": 1,
    "show": {
        "name": "test",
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
        },
        {
            "name": "line",
            "shape": {"line": {"count": 4, "spacing_m": 4.0}},
            "offset_m": [2.0, 2.0, 10.0],
            "color": "#ff0000",
        },
    ],
    "timeline": {
        "takeoff": {"altitude_m": 5.0, "duration_s": 4.0},
        "keyframes": [
            {"formation": "square", "transition_s": 4.0, "hold_s": 1.0},
            {"formation": "line", "transition_s": 4.0, "hold_s": 1.0},
        ],
        "landing": {"transition_s": 5.0, "descent_s": 4.0},
    },
}


def base_script() -> dict[str, Any]:
    return copy.deepcopy(BASE_SCRIPT)


@pytest.fixture
def write_script(tmp_path: Path):
    """write_script(data or text, name) -> path of a script file in tmp_path."""

    def write(data: dict[str, Any] | str, name: str = "show.yaml") -> Path:
        path = tmp_path / name
        path.write_text(
            data if isinstance(data, str) else yaml.safe_dump(data, sort_keys=False),
            encoding="utf-8",
        )
        return path

    return write


@pytest.fixture(scope="session")
def compiled_paper(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The bundled paper show compiled once per session (read-only for its users)."""
    from typer.testing import CliRunner

    from showc.cli import app

    out = tmp_path_factory.mktemp("compiled") / "paper"
    result = CliRunner().invoke(
        app, ["compile", str(SHOWS / "paper_grid_to_circle.yaml"), "-o", str(out), "-q"]
    )
    assert result.exit_code == 0, result.output
    return out
