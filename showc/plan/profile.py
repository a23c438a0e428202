"""Synchronized rest-to-rest motion along straight lines: the planner's initial guess.

Every drone flies p_i(t) = a_i + s(t) (b_i - a_i) with one shared profile s(t) from 0 to 1.
With a minimum-squared-distance assignment, that keeps every pair at least 1/sqrt(2) of
the smaller formation spacing apart (the CAPT property). The profile is a trapezoid in
velocity under zero-order-hold acceleration: +q for m steps, coast, -q for m steps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from showc.show.schema import Limits
from showc.trajectory import integrate_zoh


@dataclass(frozen=True)
class Profile:
    steps: int
    dt_s: float
    ramp_steps: int  # m
    accel: np.ndarray  # (N,) s'' per step, 1/s^2
    peak_rate: float  # max s', 1/s

    def positions(self) -> np.ndarray:
        """s at the N+1 samples."""
        s, _ = integrate_zoh(
            np.zeros((1, 3)),
            np.zeros((1, 3)),
            np.repeat(self.accel[None, :, None], 3, axis=2),
            self.dt_s,
        )
        return s[0, :, 0]


def trapezoid(steps: int, dt_s: float, ramp_steps: int) -> Profile:
    m, n = ramp_steps, steps
    q = 1.0 / (m * (n - m) * dt_s * dt_s)
    accel = np.zeros(n)
    accel[:m] = q
    accel[n - m :] = -q
    return Profile(n, dt_s, m, accel, q * m * dt_s)


@dataclass(frozen=True)
class Demand:
    """How hard a displacement works a drone per unit of s' and s''."""

    xy_m: np.ndarray  # (n,) horizontal distance
    up_m: np.ndarray  # (n,) climb
    down_m: np.ndarray  # (n,) descent
    total_m: np.ndarray  # (n,) 3-D distance


def demand(displacement_m: np.ndarray) -> Demand:
    d = displacement_m
    return Demand(
        np.linalg.norm(d[:, :2], axis=1),
        np.clip(d[:, 2], 0, None),
        np.clip(-d[:, 2], 0, None),
        np.linalg.norm(d, axis=1),
    )


def feasible(profile: Profile, need: Demand, limits: Limits, slack: float = 1.0) -> bool:
    q = float(np.abs(profile.accel).max())
    r = profile.peak_rate
    return bool(
        need.xy_m.max(initial=0) * r <= slack * limits.max_speed_xy_mps
        and need.up_m.max(initial=0) * r <= slack * limits.max_speed_up_mps
        and need.down_m.max(initial=0) * r <= slack * limits.max_speed_down_mps
        and need.total_m.max(initial=0) * q <= slack * limits.max_accel_mps2
    )


def min_duration_s(displacement_m: np.ndarray, limits: Limits) -> float:
    """Shortest rest-to-rest straight-line time for one displacement (3,) within the limits."""
    distance = float(np.linalg.norm(displacement_m))
    if distance == 0.0:
        return 0.0
    direction = displacement_m / distance
    caps = [limits.max_speed_xy_mps / max(float(np.linalg.norm(direction[:2])), 1e-12)]
    caps.append(
        (limits.max_speed_up_mps if direction[2] > 0 else limits.max_speed_down_mps)
        / max(float(abs(direction[2])), 1e-12)
    )
    v, a = min(caps), limits.max_accel_mps2
    if distance >= v * v / a:
        return distance / v + v / a
    return 2.0 * np.sqrt(distance / a)


def choose_profile(
    displacement_m: np.ndarray, steps: int, dt_s: float, limits: Limits
) -> Profile | None:
    """The gentlest trapezoid within every drone's limits, or None when none is."""
    need = demand(displacement_m)
    for m in range(steps // 2, 0, -1):
        profile = trapezoid(steps, dt_s, m)
        if feasible(profile, need, limits):
            # Longest ramps first: smooth and low-acceleration; stop at the first that fits.
            return profile
    return None


def straight_lines(
    start_m: np.ndarray, goal_m: np.ndarray, profile: Profile
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Positions, velocities (n, N+1, 3) and accelerations (n, N, 3) along synchronized lines."""
    d = goal_m - start_m
    accel = profile.accel[None, :, None] * d[:, None, :]
    positions, velocities = integrate_zoh(start_m, np.zeros_like(start_m), accel, profile.dt_s)
    # Exact end points (integration rounding would leave ~1e-15 m).
    positions[:, -1] = goal_m
    velocities[:, -1] = 0.0
    return positions, velocities, accel


def layered_lines(
    start_m: np.ndarray,
    goal_m: np.ndarray,
    profile: Profile,
    offsets_m: np.ndarray,
    ramp_steps: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Synchronized lines with drone i lifted by offsets_m[i] (n,) through the middle.

    The lift rises rest-to-rest over the first `ramp_steps`, holds, and falls over the last
    `ramp_steps`, added to the straight line's vertical motion. Drones on one layer keep the
    straight lines' relative geometry exactly; layers one gap apart are that far apart in
    height while the lift holds. Returns positions, velocities (n, N+1, 3), accelerations
    (n, N, 3), exact under zero-order hold.
    """
    steps = profile.steps
    positions, velocities, accel = straight_lines(start_m, goal_m, profile)
    rise = trapezoid(ramp_steps, profile.dt_s, max(ramp_steps // 2, 1)).accel
    lift = np.zeros(steps)
    lift[:ramp_steps] += rise
    lift[steps - ramp_steps :] -= rise
    accel = accel.copy()
    accel[:, :, 2] += offsets_m[:, None] * lift[None, :]
    positions, velocities = integrate_zoh(start_m, np.zeros_like(start_m), accel, profile.dt_s)
    positions[:, -1] = goal_m
    velocities[:, -1] = 0.0
    return positions, velocities, accel


def within_limits(
    velocities_mps: np.ndarray, accel_mps2: np.ndarray, limits: Limits, slack: float = 1.0 + 1e-9
) -> bool:
    """Speeds at the samples and ZOH accelerations inside the fleet's limits (speed is
    extreme at samples under ZOH, the same rule the verifier applies), to a rounding of
    `slack` (a profile built at a limit lands 1e-15 above it)."""
    climb = velocities_mps[..., 2]
    s = slack
    return bool(
        np.linalg.norm(velocities_mps[..., :2], axis=-1).max(initial=0.0)
        <= s * limits.max_speed_xy_mps
        and climb.max(initial=0.0) <= s * limits.max_speed_up_mps
        and -climb.min(initial=0.0) <= s * limits.max_speed_down_mps
        and np.linalg.norm(accel_mps2, axis=-1).max(initial=0.0) <= s * limits.max_accel_mps2
    )
