"""The multicopter model: saturation, hover, drag, and its linearization against finite
differences at seeded random states away from the saturation kinks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from showc import vehicle as vm

PARAMS = vm.VehicleParams()


def _random_points(seed: int, n: int = 12) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    x = np.hstack(
        [
            rng.normal(0, 5, (n, 3)),
            rng.normal(0, 3, (n, 3)),
            rng.normal(0, 2, (n, 3)) + np.array([0.0, 0.0, vm.GRAVITY_MPS2]),
        ]
    )
    u = rng.normal(0, 4, (n, 3))
    wind = rng.normal(0, 4, (n, 3))
    return x, u, wind


def _finite_differences(x, u, wind, dt, eps=1e-6):
    n = len(x)
    a = np.zeros((n, 9, 9))
    b = np.zeros((n, 9, 3))
    for j in range(9):
        dx = np.zeros(9)
        dx[j] = eps
        a[:, :, j] = (
            vm.step(PARAMS, x + dx, u, dt, wind) - vm.step(PARAMS, x - dx, u, dt, wind)
        ) / (2 * eps)
    for j in range(3):
        du = np.zeros(3)
        du[j] = eps
        b[:, :, j] = (
            vm.step(PARAMS, x, u + du, dt, wind) - vm.step(PARAMS, x, u - du, dt, wind)
        ) / (2 * eps)
    return a, b


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("dt", [0.01, 0.1])
def test_linearization_matches_finite_differences(seed: int, dt: float) -> None:
    x, u, wind = _random_points(seed)
    a, b, c = vm.linearize(PARAMS, x, u, dt, wind)
    fd_a, fd_b = _finite_differences(x, u, wind, dt)
    np.testing.assert_allclose(a, fd_a, atol=1e-6)
    np.testing.assert_allclose(b, fd_b, atol=1e-6)
    # The affine model is exact at the linearization point.
    np.testing.assert_allclose(
        np.einsum("nij,nj->ni", a, x) + np.einsum("nij,nj->ni", b, u) + c,
        vm.step(PARAMS, x, u, dt, wind),
        atol=1e-9,
    )


def test_saturated_commands_have_the_saturation_jacobian() -> None:
    # Commands well past the tilt limit and the thrust ceiling: B must see the clamp.
    x = PARAMS.hover_state(np.zeros((3, 3)), np.zeros((3, 3)))
    u = np.array([[30.0, 0.0, 0.0], [1.0, 0.5, 40.0], [5.0, -20.0, -15.0]])
    a, b, _ = vm.linearize(PARAMS, x, u, 0.05)
    fd_a, fd_b = _finite_differences(x, u, np.zeros((3, 3)), 0.05)
    np.testing.assert_allclose(b, fd_b, atol=1e-6)
    np.testing.assert_allclose(a, fd_a, atol=1e-6)


def test_saturation_respects_tilt_and_thrust_limits() -> None:
    rng = np.random.default_rng(3)
    asked = rng.normal(0, 30, (500, 3))
    out = vm.saturate_thrust(PARAMS, asked)
    magnitude = np.linalg.norm(out, axis=1)
    tilt = np.degrees(np.arctan2(np.hypot(out[:, 0], out[:, 1]), out[:, 2]))
    assert magnitude.max() <= PARAMS.max_thrust_mps2 + 1e-9
    assert tilt.max() <= PARAMS.max_tilt_deg + 1e-9
    assert out[:, 2].min() >= PARAMS.min_thrust_mps2 - 1e-12
    inside = np.array([[1.0, -2.0, vm.GRAVITY_MPS2]])
    np.testing.assert_allclose(vm.saturate_thrust(PARAMS, inside), inside)


def test_hover_is_an_equilibrium_and_drag_gives_terminal_speed() -> None:
    x = PARAMS.hover_state(np.zeros((1, 3)), np.zeros((1, 3)))
    after = vm.step(PARAMS, x, np.zeros((1, 3)), 0.1)
    np.testing.assert_allclose(after, x, atol=1e-12)
    # With no command a steady wind drags the drone along: the air speed r obeys
    # r' = -k_d r^2, so r(t) = r0 / (1 + k_d r0 t).
    wind = np.array([[6.0, 0.0, 0.0]])
    for _ in range(600):
        x = vm.step(PARAMS, x, np.zeros((1, 3)), 0.05, wind)
    k_d = PARAMS.drag_per_mass_per_m
    assert 6.0 - x[0, 3] == pytest.approx(6.0 / (1 + k_d * 6.0 * 30.0), rel=1e-6)


def test_attitude_follows_the_thrust() -> None:
    thrust = np.array([[vm.GRAVITY_MPS2 * math.tan(math.radians(20)), 0.0, vm.GRAVITY_MPS2]])
    roll, pitch, yaw = vm.attitude_rpy_rad(thrust, 90.0)[0]
    assert pitch == pytest.approx(math.radians(20))
    assert roll == pytest.approx(0.0)
    assert yaw == pytest.approx(math.radians(90))
