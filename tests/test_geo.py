import numpy as np
import pymap3d
import pytest

from showc import geo

ORIGIN = (47.397742, 8.545594, 488.0)


@pytest.mark.parametrize("heading", [90.0, 0.0, 37.5, -120.0])
def test_show_enu_round_trip(heading: float) -> None:
    rng = np.random.default_rng(1)
    points = rng.normal(scale=50.0, size=(20, 3))
    back = geo.enu_to_show(geo.show_to_enu(points, heading), heading)
    assert np.allclose(back, points, atol=1e-12)


def test_heading_rotates_x_to_its_bearing() -> None:
    # +x at bearing 0 points north, at 90 east, at 180 south.
    assert np.allclose(geo.show_to_enu(np.array([1.0, 0.0, 0.0]), 0.0), [0.0, 1.0, 0.0])
    assert np.allclose(geo.show_to_enu(np.array([1.0, 0.0, 0.0]), 90.0), [1.0, 0.0, 0.0])
    assert np.allclose(geo.show_to_enu(np.array([1.0, 0.0, 0.0]), 180.0), [0.0, -1.0, 0.0])
    # +y is 90 degrees counter-clockwise of +x (right-handed with z up).
    assert np.allclose(geo.show_to_enu(np.array([0.0, 1.0, 0.0]), 90.0), [0.0, 1.0, 0.0])


def test_geodetic_matches_pymap3d_and_inverts() -> None:
    points = np.array([[10.0, -20.0, 5.0], [0.0, 0.0, 0.0], [300.0, 150.0, 60.0]])
    lla = geo.show_to_geodetic(points, ORIGIN, 90.0)
    expected = np.stack(
        pymap3d.enu2geodetic(points[:, 0], points[:, 1], points[:, 2], *ORIGIN), axis=-1
    )
    assert np.allclose(lla, expected, atol=1e-12)
    assert np.allclose(geo.geodetic_to_show(lla, ORIGIN, 90.0), points, atol=1e-6)
    rotated = geo.show_to_geodetic(points, ORIGIN, 30.0)
    assert np.allclose(geo.geodetic_to_show(rotated, ORIGIN, 30.0), points, atol=1e-6)


def test_home_ned_frame() -> None:
    home_show = np.array([12.0, -8.0, 0.0])
    home = tuple(float(v) for v in geo.show_to_geodetic(home_show, ORIGIN, 90.0))
    above = geo.show_to_home_ned(home_show + np.array([0.0, 0.0, 10.0]), ORIGIN, 90.0, home)  # type: ignore[arg-type]
    # the tangent planes of origin and home differ by ~2e-6 rad 14 m apart: tens of micrometres
    assert np.allclose(above, [0.0, 0.0, -10.0], atol=1e-4)
    east_of = geo.show_to_home_ned(home_show + np.array([3.0, 4.0, 0.0]), ORIGIN, 90.0, home)  # type: ignore[arg-type]
    assert np.allclose(east_of, [4.0, 3.0, 0.0], atol=1e-5)
    back = geo.home_ned_to_show(east_of, ORIGIN, 90.0, home)  # type: ignore[arg-type]
    assert np.allclose(back, home_show + np.array([3.0, 4.0, 0.0]), atol=1e-6)
    velocity = np.array([1.0, 2.0, 3.0])
    ned = geo.show_vectors_to_home_ned(velocity, ORIGIN, 90.0, home)  # type: ignore[arg-type]
    assert np.allclose(ned, [2.0, 1.0, -3.0], atol=1e-5)
    assert np.allclose(geo.home_ned_vectors_to_show(ned, ORIGIN, 90.0, home), velocity, atol=1e-12)  # type: ignore[arg-type]
