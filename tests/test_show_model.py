"""Formation generators and the resolved show model."""

from __future__ import annotations

import numpy as np
import pytest

from showc.script_file import load_show
from showc.show.formations import (
    circle_slots,
    grid_slots,
    line_slots,
    min_spacing,
    rotation_matrix,
    sphere_slots,
)
from showc.show.model import fence_clearance
from showc.show.schema import CircleShape, GridShape, LineShape, SphereShape
from tests.conftest import base_script


def test_grid_is_centred_and_evenly_spaced() -> None:
    slots = grid_slots(GridShape(rows=3, columns=4, layers=2, spacing_m=2.5))
    assert slots.shape == (24, 3)
    assert np.allclose(slots.mean(axis=0), 0.0)
    assert min_spacing(slots) == pytest.approx(2.5)
    vertical = grid_slots(GridShape(rows=3, columns=4, spacing_m=2.0, plane="vertical"))
    assert np.ptp(vertical[:, 1]) == 0 and np.ptp(vertical[:, 2]) == pytest.approx(4.0)


def test_circle_line_and_sphere() -> None:
    circle = circle_slots(CircleShape(count=12, radius_m=6.0))
    assert np.allclose(np.linalg.norm(circle[:, :2], axis=1), 6.0)
    assert min_spacing(circle) == pytest.approx(2 * 6.0 * np.sin(np.pi / 12))
    line = line_slots(LineShape(count=5, spacing_m=3.0, direction=(0.0, 2.0, 0.0)))
    assert np.allclose(line[:, 1], [-6, -3, 0, 3, 6])
    sphere = sphere_slots(SphereShape(count=200, radius_m=10.0))
    assert np.allclose(np.linalg.norm(sphere, axis=1), 10.0)
    # Even spacing: the closest pair is not far below the ideal 3.5 r / sqrt(n).
    assert min_spacing(sphere) > 0.75 * 3.5 * 10.0 / np.sqrt(200)


def test_rotation_is_proper() -> None:
    r = rotation_matrix((10.0, -20.0, 30.0))
    assert np.allclose(r @ r.T, np.eye(3)) and np.linalg.det(r) == pytest.approx(1.0)
    assert np.allclose(rotation_matrix(90.0) @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])


def test_polygon_fence_closed_by_its_first_vertex(write_script) -> None:
    data = base_script()
    data["obstacles"] = {
        "geofence": {
            "polygon_m": [[-20, -20], [30, -20], [30, 30], [-20, 30], [-20, -20]],
            "ceiling_m": 45.0,
        }
    }
    show = load_show(write_script(data))
    assert show.fence is not None and len(show.fence.offsets_m) == 4
    clearance = fence_clearance(show.fence, np.array([[0.0, 0.0, 10.0], [40.0, 0.0, 10.0]]))
    assert clearance[0] == pytest.approx(20.0) and clearance[1] == pytest.approx(-10.0)


def test_concave_fence_is_refused(write_script) -> None:
    from showc.errors import ShowScriptError

    data = base_script()
    data["obstacles"] = {
        "geofence": {"polygon_m": [[-20, -20], [30, -20], [0, 0], [30, 30], [-20, 30]]}
    }
    with pytest.raises(ShowScriptError, match="must be convex"):
        load_show(write_script(data))


def test_groups_weight_the_objective(write_script) -> None:
    data = base_script()
    data["groups"] = [
        {
            "name": "leaders",
            "drones": ["0-1"],
            "weight": 2.0,
            "tracking_weight": 3.0,
            "control_weight": 0.5,
        }
    ]
    show = load_show(write_script(data))
    assert show.tracking_weight.tolist() == [6.0, 6.0, 1.0, 1.0]
    assert show.control_weight.tolist() == [1.0, 1.0, 0.1, 0.1]
    assert show.groups == {"leaders": [0, 1]}
