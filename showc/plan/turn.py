"""A turn of the formation as an initial guess: the fleet rotates rigidly about a vertical axis.

When the goal is (nearly) the start turned about a vertical axis, for instance own-home
landing from a formation that was rolled and pitched 180 degrees (every drone above the home
of the drone opposite), the synchronized straight lines all cross at one point at one
instant: no layering within the ceiling separates 100 drones there. Turning the whole
formation instead keeps every pair at its distance in the start formation (a rigid motion),
so the guess is as clear as the formation itself, and the residual (goal minus the turned
start) is flown as a straight line on top of the turn.

Drone i at progress u in [0, 1] of one shared rest-to-rest profile u(t):

    p_i(u) = c_start + u (c_goal - c_start) + R(u theta) (s_i - c_start) + u r_i   (x, y)
    z_i(u) = z_start_i + u (z_goal_i - z_start_i)

with the xy-centroids c, the best-fit angle theta (2-D Kabsch) and residual r_i. The
velocity dp/du u'(t) is exact at the samples; the accelerations are the ZOH ones that meet
those velocities, then the least-norm correction lands every drone on its goal at rest.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from showc.plan.profile import Profile, trapezoid
from showc.plan.scp import exact_from_accelerations

MIN_TURN_RAD = np.deg2rad(10.0)  # below this, the straight lines are the turn already


@dataclass(frozen=True)
class Turn:
    """A rotation about a vertical axis that maps start onto goal, up to residual_m."""

    angle_rad: float  # counter-clockwise seen from above, in (-pi, pi]
    start_centre_m: np.ndarray  # (2,) xy centroid of the start
    goal_centre_m: np.ndarray  # (2,) xy centroid of the goal
    residual_m: np.ndarray  # (n, 2) goal minus the turned start, xy

    @property
    def worst_residual_m(self) -> float:
        return float(np.linalg.norm(self.residual_m, axis=1).max(initial=0.0))

    def hardest(self, start_m: np.ndarray, goal_m: np.ndarray, count: int) -> np.ndarray:
        """Indices of the drones that work hardest in the turn: the `count` longest horizontal
        paths (turn radius x angle + the centres' shift + residual), the `count` longest
        climbs or descents, and the highest and lowest ends."""
        radius = np.linalg.norm(start_m[:, :2] - self.start_centre_m, axis=1)
        shift = float(np.linalg.norm(self.goal_centre_m - self.start_centre_m))
        path = abs(self.angle_rad) * radius + shift + np.linalg.norm(self.residual_m, axis=1)
        climb = np.abs(goal_m[:, 2] - start_m[:, 2])
        ends = [np.argmax(start_m[:, 2]), np.argmin(start_m[:, 2])]
        ends += [np.argmax(goal_m[:, 2]), np.argmin(goal_m[:, 2])]
        picked = np.concatenate([np.argsort(-path)[:count], np.argsort(-climb)[:count], ends])
        return np.unique(picked)


def _rotation(angle_rad: np.ndarray) -> np.ndarray:
    """(..., 2, 2) rotation matrices for angles (...)."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.stack([np.stack([c, -s], axis=-1), np.stack([s, c], axis=-1)], axis=-2)


def fit_turn(start_m: np.ndarray, goal_m: np.ndarray) -> Turn | None:
    """The least-squares turn about a vertical axis from start (n, 3) to goal (n, 3), or None
    when it turns by less than MIN_TURN_RAD (or the fleet is one point)."""
    cs, cg = start_m[:, :2].mean(axis=0), goal_m[:, :2].mean(axis=0)
    ds, dg = start_m[:, :2] - cs, goal_m[:, :2] - cg
    cross = float(np.sum(ds[:, 0] * dg[:, 1] - ds[:, 1] * dg[:, 0]))
    dot = float(np.sum(ds * dg))
    if abs(cross) + abs(dot) < 1e-12:
        return None
    angle = float(np.arctan2(cross, dot))
    if abs(angle) < MIN_TURN_RAD:
        return None
    residual = dg - ds @ _rotation(np.array(angle)).T
    return Turn(angle, cs, cg, residual)


def turned_lines(
    start_m: np.ndarray, goal_m: np.ndarray, turn: Turn, profile: Profile
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Positions, velocities (n, N+1, 3) and accelerations (n, N, 3) of the turn under
    `profile`, exact under zero-order hold, at rest on the goal at the end."""
    dt = profile.dt_s
    u = profile.positions()  # (N+1,)
    rate = np.concatenate([[0.0], np.cumsum(profile.accel) * dt])  # u' at the samples
    ds = start_m[:, :2] - turn.start_centre_m  # (n, 2)
    rot = _rotation(u * turn.angle_rad)  # (N+1, 2, 2)
    turned = np.einsum("kab,nb->nka", rot, ds)  # (n, N+1, 2)
    # d/du of R(u theta) d = theta J R(u theta) d, with J the quarter turn.
    spin = turn.angle_rad * np.stack([-turned[..., 1], turned[..., 0]], axis=-1)
    dxy_du = spin + (turn.goal_centre_m - turn.start_centre_m) + turn.residual_m[:, None, :]
    dz_du = np.broadcast_to((goal_m[:, 2] - start_m[:, 2])[:, None, None], (*turned.shape[:2], 1))
    velocity = np.concatenate([dxy_du, dz_du], axis=2) * rate[None, :, None]
    accel = np.diff(velocity, axis=1) / dt
    it = exact_from_accelerations(start_m, goal_m, accel, dt)
    return it.positions_m, it.velocities_mps, it.accelerations_mps2


def turn_profiles(steps: int, dt_s: float) -> list[Profile]:
    """Rest-to-rest profiles to try, gentlest (longest ramps) first."""
    return [trapezoid(steps, dt_s, m) for m in range(steps // 2, 0, -1)]
