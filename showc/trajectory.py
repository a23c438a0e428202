"""The planned show as data: sampled states under zero-order-hold acceleration.

Between samples k and k+1 each drone flies p(tau) = p_k + v_k tau + a_k tau^2 / 2, tau in
[0, t_{k+1} - t_k], so the trajectory is exact at every instant, not only at the samples.
Frame: the show frame (metres, ENU before the show heading), times in seconds from show start.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

SegmentKind = Literal["takeoff", "transition", "hold", "landing", "descent"]


@dataclass(frozen=True)
class Segment:
    """A stretch of the show between two sample indices (both inclusive)."""

    kind: SegmentKind
    start: int
    stop: int
    source: str | None  # formation (or "homes") it starts from
    target: str | None  # formation (or "homes") it ends in

    @property
    def label(self) -> str:
        if self.kind == "hold":
            return f"hold {self.target}"
        return f"{self.kind}: {self.source} -> {self.target}"


@dataclass(frozen=True)
class ShowTrajectory:
    times_s: np.ndarray  # (K+1,) increasing
    positions_m: np.ndarray  # (n, K+1, 3)
    velocities_mps: np.ndarray  # (n, K+1, 3)
    accelerations_mps2: np.ndarray  # (n, K, 3), constant over [t_k, t_{k+1})
    colors_rgb: np.ndarray  # (n, K+1, 3) floats 0-1, LED colour at each sample
    segments: tuple[Segment, ...]

    @property
    def n_drones(self) -> int:
        return int(self.positions_m.shape[0])

    @property
    def duration_s(self) -> float:
        return float(self.times_s[-1] - self.times_s[0])

    def state_at(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Exact positions (n, 3) and velocities (n, 3) at time t_s (clamped to the show)."""
        t = float(np.clip(t_s, self.times_s[0], self.times_s[-1]))
        k = int(
            np.clip(np.searchsorted(self.times_s, t, side="right") - 1, 0, len(self.times_s) - 2)
        )
        tau = t - self.times_s[k]
        a = self.accelerations_mps2[:, k]
        p = self.positions_m[:, k] + self.velocities_mps[:, k] * tau + 0.5 * a * tau * tau
        v = self.velocities_mps[:, k] + a * tau
        return p, v

    def accel_rows(self) -> np.ndarray:
        """Accelerations aligned with the samples (n, K+1, 3): row k holds the interval starting at k."""
        n = self.n_drones
        return np.concatenate([self.accelerations_mps2, np.zeros((n, 1, 3))], axis=1)


def integrate_zoh(
    p0_m: np.ndarray, v0_mps: np.ndarray, accel_mps2: np.ndarray, dt_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH integration: p0, v0 (n, 3), accel (n, N, 3) -> positions, velocities (n, N+1, 3)."""
    dv = accel_mps2 * dt_s
    velocities = np.concatenate(
        [v0_mps[:, None, :], v0_mps[:, None, :] + np.cumsum(dv, axis=1)], axis=1
    )
    dp = velocities[:, :-1] * dt_s + 0.5 * accel_mps2 * dt_s * dt_s
    positions = np.concatenate([p0_m[:, None, :], p0_m[:, None, :] + np.cumsum(dp, axis=1)], axis=1)
    return positions, velocities
