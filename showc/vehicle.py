"""A translational multicopter model for closed-loop simulation (numpy only).

The offline plan is the exact zero-order-hold double integrator that the verifier proves; this
model is what flies it: thrust with magnitude and tilt limits, a first-order response of the
thrust to the command, quadratic aerodynamic drag against the air (so wind acts through the
drag), and an additive disturbance acceleration.

State x (9,): position p_m (3,), velocity v_mps (3,), specific thrust T_mps2 (3,) (thrust per
mass, world frame, z up; hover is T = (0, 0, g)). Input u (3,): the commanded acceleration
a_cmd_mps2 (what the controller wants p'' to be without drag), so the thrust asked for is
u + g z, saturated. Continuous dynamics:

    p' = v
    v' = T - g z - k_d |v - w| (v - w) + d
    T' = (sat(u + g z) - T) / tau

with w the wind velocity (m/s) and d an additive disturbance (m/s²). A step holds u, w and d
over dt and integrates with RK4; `linearize` gives its exact Jacobians (chain rule through the
four stages), so x(k+1) ≈ A_k x(k) + B_k u(k) + c_k about a trajectory.

Frames and units: show frame (metres, z up), seconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

GRAVITY_MPS2 = 9.80665
STATE_SIZE = 9
INPUT_SIZE = 3
_UP = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class VehicleParams:
    """Defaults: a 1.5 kg show drone (thrust-to-weight 2, 35° tilt, 0.15 s thrust response)."""

    mass_kg: float = 1.5
    max_thrust_to_weight: float = 2.0  # |T| <= this * g
    min_thrust_to_weight: float = 0.2  # T_z >= this * g (the motors never stop in flight)
    max_tilt_deg: float = 35.0  # angle between the thrust and the vertical
    drag_coefficient_kg_per_m: float = 0.03  # ½ ρ C_d A: drag force = this * |v_air|² (N)
    response_time_s: float = 0.15  # first-order lag of the thrust behind the command

    @property
    def drag_per_mass_per_m(self) -> float:
        """k_d (1/m): drag acceleration = k_d |v_air|²."""
        return self.drag_coefficient_kg_per_m / self.mass_kg

    @property
    def max_thrust_mps2(self) -> float:
        return self.max_thrust_to_weight * GRAVITY_MPS2

    @property
    def min_thrust_mps2(self) -> float:
        return self.min_thrust_to_weight * GRAVITY_MPS2

    def check(self) -> None:
        """Raise ValueError naming the first parameter out of its range."""
        if not (self.mass_kg > 0 and math.isfinite(self.mass_kg)):
            raise ValueError("mass_kg must be a positive number")
        if not (1.0 < self.max_thrust_to_weight < 20):
            raise ValueError("max_thrust_to_weight must lie in (1, 20): the drone must hover")
        if not (0 <= self.min_thrust_to_weight < 1):
            raise ValueError("min_thrust_to_weight must lie in [0, 1)")
        if not (0 < self.max_tilt_deg < 89):
            raise ValueError("max_tilt_deg must lie in (0, 89)")
        if not (0 <= self.drag_coefficient_kg_per_m < 10):
            raise ValueError("drag_coefficient_kg_per_m must lie in [0, 10)")
        if not (0 < self.response_time_s < 5):
            raise ValueError("response_time_s must lie in (0, 5)")

    def hover_state(self, positions_m: np.ndarray, velocities_mps: np.ndarray) -> np.ndarray:
        """States (n, 9) at the given positions and velocities with hover thrust."""
        n = len(positions_m)
        thrust = np.tile(GRAVITY_MPS2 * _UP, (n, 1))
        return np.hstack([positions_m, velocities_mps, thrust])


def saturate_thrust(params: VehicleParams, thrust_mps2: np.ndarray) -> np.ndarray:
    """The achievable thrust (n, 3) closest in spirit to the asked one (n, 3): vertical first
    (clamped to [min, max]), then the horizontal part scaled to the tilt and magnitude limits."""
    out, _ = _saturate(params, np.atleast_2d(thrust_mps2), jacobian=False)
    return out.reshape(np.shape(thrust_mps2))


def _saturate(
    params: VehicleParams, thrust: np.ndarray, jacobian: bool
) -> tuple[np.ndarray, np.ndarray | None]:
    """Saturated thrust (n, 3) and, when asked, its Jacobian (n, 3, 3)."""
    t_max, t_min = params.max_thrust_mps2, params.min_thrust_mps2
    tan_tilt = math.tan(math.radians(params.max_tilt_deg))
    tz_in = thrust[:, 2]
    tz = np.clip(tz_in, t_min, t_max)
    dtz = ((tz_in > t_min) & (tz_in < t_max)).astype(float)
    by_tilt = tz * tan_tilt
    by_norm = np.sqrt(np.maximum(t_max * t_max - tz * tz, 0.0))
    tilt_binds = by_tilt < by_norm
    h_max = np.where(tilt_binds, by_tilt, by_norm)
    dh_max = np.where(tilt_binds, tan_tilt, -tz / np.maximum(by_norm, 1e-12))
    xy = thrust[:, :2]
    h = np.hypot(xy[:, 0], xy[:, 1])
    scaled = h > h_max
    ratio = np.where(scaled, h_max / np.maximum(h, 1e-12), 1.0)
    out = np.column_stack([xy * ratio[:, None], tz])
    if not jacobian:
        return out, None
    n = len(thrust)
    jac = np.zeros((n, 3, 3))
    unit = xy / np.maximum(h, 1e-12)[:, None]
    eye2 = np.eye(2)
    outer = unit[:, :, None] * unit[:, None, :]
    jac[:, :2, :2] = np.where(
        scaled[:, None, None], ratio[:, None, None] * (eye2 - outer), eye2[None]
    )
    jac[:, :2, 2] = np.where(scaled[:, None], unit * (dh_max * dtz)[:, None], 0.0)
    jac[:, 2, 2] = dtz
    return out, jac


def _derivative(
    params: VehicleParams,
    x: np.ndarray,
    u: np.ndarray,
    wind_mps: np.ndarray,
    disturbance_mps2: np.ndarray,
    jacobian: bool,
    saturated: bool = True,
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """x' (n, 9) and, when asked, its Jacobians in x (n, 9, 9) and u (n, 9, 3). Without
    `saturated` the thrust follows the command unclamped (for planners that keep the command
    inside the limits by constraints)."""
    v, thrust = x[:, 3:6], x[:, 6:9]
    air = v - wind_mps
    speed = np.linalg.norm(air, axis=1)
    k_d = params.drag_per_mass_per_m
    asked = u + GRAVITY_MPS2 * _UP
    if saturated:
        achieved, sat_jac = _saturate(params, asked, jacobian)
    else:
        achieved = asked
        sat_jac = np.broadcast_to(np.eye(3), (len(x), 3, 3)) if jacobian else None
    tau = params.response_time_s
    dx = np.empty_like(x)
    dx[:, 0:3] = v
    dx[:, 3:6] = thrust - GRAVITY_MPS2 * _UP - k_d * speed[:, None] * air + disturbance_mps2
    dx[:, 6:9] = (achieved - thrust) / tau
    if not jacobian:
        return dx, None, None
    n = len(x)
    jx = np.zeros((n, STATE_SIZE, STATE_SIZE))
    eye3 = np.eye(3)
    jx[:, 0:3, 3:6] = eye3
    safe = np.maximum(speed, 1e-12)[:, None, None]
    drag_jac = speed[:, None, None] * eye3 + air[:, :, None] * air[:, None, :] / safe
    jx[:, 3:6, 3:6] = -k_d * drag_jac
    jx[:, 3:6, 6:9] = eye3
    jx[:, 6:9, 6:9] = -eye3 / tau
    ju = np.zeros((n, STATE_SIZE, INPUT_SIZE))
    assert sat_jac is not None
    ju[:, 6:9, :] = sat_jac / tau
    return dx, jx, ju


def step(
    params: VehicleParams,
    states: np.ndarray,
    commands_mps2: np.ndarray,
    dt_s: float,
    wind_mps: np.ndarray | None = None,
    disturbance_mps2: np.ndarray | None = None,
    saturated: bool = True,
) -> np.ndarray:
    """States (n, 9) after dt_s, commands (n, 3), wind (n, 3) and disturbance (n, 3) held."""
    return _rk4(params, states, commands_mps2, dt_s, wind_mps, disturbance_mps2, False, saturated)[
        0
    ]


def linearize(
    params: VehicleParams,
    states: np.ndarray,
    commands_mps2: np.ndarray,
    dt_s: float,
    wind_mps: np.ndarray | None = None,
    disturbance_mps2: np.ndarray | None = None,
    saturated: bool = True,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A (n, 9, 9), B (n, 9, 3), c (n, 9)) with step(x, u) ≈ A x + B u + c about each
    (states[i], commands[i]): exact first-order terms of the RK4 step."""
    next_x, a, b = _rk4(
        params, states, commands_mps2, dt_s, wind_mps, disturbance_mps2, True, saturated
    )
    assert a is not None and b is not None
    c = next_x - np.einsum("nij,nj->ni", a, states) - np.einsum("nij,nj->ni", b, commands_mps2)
    return a, b, c


def wind_from_hover_thrust(params: VehicleParams, thrust_xy_mps2: np.ndarray) -> np.ndarray:
    """The wind (n, 2) m/s that drones hovering at rest hold against with horizontal specific
    thrusts (n, 2) m/s²: at rest the drag k_d |w| w is all they cancel, so the wind blows
    against the thrust at sqrt(|thrust| / k_d). Any horizontal frame; the thrust's frame."""
    thrust = np.atleast_2d(np.asarray(thrust_xy_mps2, dtype=float))
    magnitude = np.linalg.norm(thrust, axis=1, keepdims=True)
    k_d = max(params.drag_per_mass_per_m, 1e-9)
    speed = np.sqrt(magnitude / k_d)
    return -thrust / np.maximum(magnitude, 1e-12) * speed


def drag_change(
    params: VehicleParams, velocity_mps: np.ndarray, wind_mps: np.ndarray
) -> np.ndarray:
    """The acceleration (n, 3) that cancels the drag a velocity (n, 3) adds in a wind (n, 3)
    to the drag at rest: k_d |v - w| (v - w) - k_d |w| (-w). An autopilot hovering in the
    wind already cancels the drag at rest (its integrator); moving makes the drag grow
    with the airspeed, in a 14 m/s wind by 2 k_d |w| ~ 0.4 /s of the ground speed along it."""
    v = np.atleast_2d(np.asarray(velocity_mps, dtype=float))
    w = np.broadcast_to(np.asarray(wind_mps, dtype=float), v.shape)
    air = v - w
    k_d = params.drag_per_mass_per_m
    at_rest = np.linalg.norm(w, axis=1, keepdims=True) * w
    return k_d * (np.linalg.norm(air, axis=1, keepdims=True) * air + at_rest)


def rollout_linearized(
    params: VehicleParams,
    initial_states: np.ndarray,
    commands_mps2: np.ndarray,
    dt_s: float,
    disturbance_mps2: np.ndarray | None = None,
    saturated: bool = True,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fly commands (m, H, 3) from initial states (m, 9) without wind: the states
    (m, H+1, 9) and each step's Jacobians A (m, H, 9, 9) and B (m, H, 9, 3) about them."""
    m, steps = commands_mps2.shape[0], commands_mps2.shape[1]
    states = np.empty((m, steps + 1, STATE_SIZE))
    a = np.empty((m, steps, STATE_SIZE, STATE_SIZE))
    b = np.empty((m, steps, STATE_SIZE, INPUT_SIZE))
    states[:, 0] = initial_states
    for k in range(steps):
        next_x, a_k, b_k = _rk4(
            params,
            states[:, k],
            commands_mps2[:, k],
            dt_s,
            None,
            disturbance_mps2,
            True,
            saturated,
        )
        assert a_k is not None and b_k is not None
        states[:, k + 1], a[:, k], b[:, k] = next_x, a_k, b_k
    return states, a, b


def _rk4(
    params: VehicleParams,
    x: np.ndarray,
    u: np.ndarray,
    h: float,
    wind: np.ndarray | None,
    disturbance: np.ndarray | None,
    jacobian: bool,
    saturated: bool,
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    x = np.atleast_2d(np.asarray(x, dtype=float))
    u = np.atleast_2d(np.asarray(u, dtype=float))
    w = np.zeros((len(x), 3)) if wind is None else np.broadcast_to(wind, (len(x), 3))
    d = np.zeros((len(x), 3)) if disturbance is None else np.broadcast_to(disturbance, (len(x), 3))
    n = len(x)
    k1, j1x, j1u = _derivative(params, x, u, w, d, jacobian, saturated)
    k2, j2x, j2u = _derivative(params, x + 0.5 * h * k1, u, w, d, jacobian, saturated)
    k3, j3x, j3u = _derivative(params, x + 0.5 * h * k2, u, w, d, jacobian, saturated)
    k4, j4x, j4u = _derivative(params, x + h * k3, u, w, d, jacobian, saturated)
    next_x = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    if not jacobian:
        return next_x, None, None
    assert j1x is not None and j2x is not None and j3x is not None and j4x is not None
    assert j1u is not None and j2u is not None and j3u is not None and j4u is not None
    eye = np.broadcast_to(np.eye(STATE_SIZE), (n, STATE_SIZE, STATE_SIZE))
    # d k_i / d x and d k_i / d u through the stage inputs x + c h k_{i-1}.
    d1x, d1u = j1x, j1u
    d2x = j2x @ (eye + 0.5 * h * d1x)
    d2u = j2x @ (0.5 * h * d1u) + j2u
    d3x = j3x @ (eye + 0.5 * h * d2x)
    d3u = j3x @ (0.5 * h * d2u) + j3u
    d4x = j4x @ (eye + h * d3x)
    d4u = j4x @ (h * d3u) + j4u
    a = eye + h / 6.0 * (d1x + 2 * d2x + 2 * d3x + d4x)
    b = h / 6.0 * (d1u + 2 * d2u + 2 * d3u + d4u)
    return next_x, a, b


def attitude_rpy_rad(thrust_mps2: np.ndarray, heading_deg: float) -> np.ndarray:
    """Roll, pitch and yaw (n, 3) of drones whose thrust (n, 3, show frame) points their body
    z axis, all facing the show's +x axis (yaw from north, clockwise: the show heading)."""
    thrust = np.atleast_2d(thrust_mps2)
    yaw_show = 0.0  # body x along the show's +x
    c, s = math.cos(yaw_show), math.sin(yaw_show)
    fwd = thrust[:, 0] * c + thrust[:, 1] * s
    left = -thrust[:, 0] * s + thrust[:, 1] * c
    pitch = np.arctan2(fwd, thrust[:, 2])
    roll = np.arctan2(-left, np.hypot(fwd, thrust[:, 2]))
    yaw = np.full(len(thrust), math.radians(heading_deg % 360.0))
    return np.column_stack([roll, pitch, yaw])
