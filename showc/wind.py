"""Wind for closed-loop simulation (numpy only): steady wind, a sudden gust and seeded
turbulence, per drone.

Directions are compass bearings the wind blows FROM (meteorological convention: a wind "from
90°" blows from the east toward the west), turned into the show frame through the show's
heading. Turbulence is the first-order (Dryden-type) Gauss-Markov model per axis: each
component has standard deviation `intensity_mps` (half of it vertically) and correlation time
length_scale_m / V, V the mean wind speed (at least 1 m/s); each step draws exactly from its
transition, so the statistics do not depend on the step. With `correlation` c in [0, 1],
every drone's noise is √c of a fleet-wide draw plus √(1 - c) of its own: c = 1 gives the
whole fleet the same gusts, c = 0 independent ones. Seeded: the same seed, the same wind.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Gust:
    """A gust that ramps linearly from 0 to `speed_mps` over `rise_s` from `onset_s`, then
    holds for `duration_s` (and ramps down over `rise_s`)."""

    speed_mps: float
    from_deg: float  # compass bearing the gust blows from
    onset_s: float
    rise_s: float = 0.5
    duration_s: float = math.inf

    def factor(self, t_s: float) -> float:
        """Share (0-1) of the gust's speed blowing at show time t_s."""
        rise = max(self.rise_s, 1e-9)
        up = (t_s - self.onset_s) / rise
        down = (self.onset_s + rise + self.duration_s + rise - t_s) / rise
        return float(min(max(min(up, down), 0.0), 1.0))


@dataclass(frozen=True)
class Turbulence:
    intensity_mps: float  # standard deviation of each horizontal component
    length_scale_m: float = 30.0
    correlation: float = 0.0  # 0: each drone its own gusts, 1: the whole fleet the same
    seed: int = 0


@dataclass(frozen=True)
class WindSpec:
    speed_mps: float = 0.0  # steady wind
    from_deg: float = 0.0  # compass bearing the steady wind blows from
    gust: Gust | None = None
    turbulence: Turbulence | None = None

    def check(self) -> None:
        """Raise ValueError naming the first value out of its range."""
        values = {"speed_mps": self.speed_mps, "from_deg": self.from_deg}
        if self.gust is not None:
            values |= {
                "gust.speed_mps": self.gust.speed_mps,
                "gust.from_deg": self.gust.from_deg,
                "gust.onset_s": self.gust.onset_s,
                "gust.rise_s": self.gust.rise_s,
            }
        if self.turbulence is not None:
            values |= {
                "turbulence.intensity_mps": self.turbulence.intensity_mps,
                "turbulence.length_scale_m": self.turbulence.length_scale_m,
            }
        for name, value in values.items():
            if not math.isfinite(value):
                raise ValueError(f"{name} must be a finite number, got {value}")
        for name in ("speed_mps", "gust.speed_mps", "turbulence.intensity_mps"):
            if values.get(name, 0.0) < 0 or values.get(name, 0.0) > 60:
                raise ValueError(f"{name} must lie in [0, 60] m/s, got {values[name]}")
        if self.gust is not None and (self.gust.rise_s < 0 or self.gust.duration_s < 0):
            raise ValueError("gust.rise_s and gust.duration_s must not be negative")
        if self.turbulence is not None:
            if not self.turbulence.length_scale_m > 0:
                raise ValueError("turbulence.length_scale_m must be positive")
            if not 0.0 <= self.turbulence.correlation <= 1.0:
                raise ValueError("turbulence.correlation must lie in [0, 1]")

    @property
    def calm(self) -> bool:
        return (
            self.speed_mps == 0
            and (self.gust is None or self.gust.speed_mps == 0)
            and (self.turbulence is None or self.turbulence.intensity_mps == 0)
        )


def blowing_toward_show(from_deg: float, heading_deg: float) -> np.ndarray:
    """Unit vector (3,) in the show frame along which a wind from compass bearing `from_deg`
    blows, the show's +x axis lying at compass bearing `heading_deg` (+y 90° to its left)."""
    toward = math.radians(from_deg + 180.0 - heading_deg)
    return np.array([math.cos(toward), -math.sin(toward), 0.0])


class WindField:
    """The wind each of n drones feels, advanced step by step (not thread-safe)."""

    def __init__(self, spec: WindSpec, n_drones: int, heading_deg: float) -> None:
        spec.check()
        self.spec = spec
        self.n_drones = n_drones
        self._steady = spec.speed_mps * blowing_toward_show(spec.from_deg, heading_deg)
        self._gust = (
            np.zeros(3)
            if spec.gust is None
            else spec.gust.speed_mps * blowing_toward_show(spec.gust.from_deg, heading_deg)
        )
        turbulence = spec.turbulence
        self._rng = np.random.default_rng(turbulence.seed if turbulence else 0)
        self._sigma = (
            np.zeros(3)
            if turbulence is None
            else turbulence.intensity_mps * np.array([1.0, 1.0, 0.5])
        )
        self._state = self._draw() * self._sigma  # stationary start
        self.t_s = 0.0

    def _draw(self) -> np.ndarray:
        """Standard normal noise (n, 3), correlated across drones as the spec says."""
        c = self.spec.turbulence.correlation if self.spec.turbulence else 0.0
        common = self._rng.standard_normal((1, 3))
        own = self._rng.standard_normal((self.n_drones, 3))
        return math.sqrt(c) * common + math.sqrt(1.0 - c) * own

    def mean_mps(self, t_s: float) -> np.ndarray:
        """Steady wind plus gust (3,) at show time t_s (the same for every drone)."""
        gust = self.spec.gust
        return self._steady + (0.0 if gust is None else gust.factor(t_s)) * self._gust

    def at(self, t_s: float) -> np.ndarray:
        """The wind (n, 3) at the current state, mean evaluated at t_s."""
        return self.mean_mps(t_s)[None, :] + self._state

    def advance(self, dt_s: float) -> None:
        """Move the turbulence on by dt_s (exact Gauss-Markov transition)."""
        self.t_s += dt_s
        turbulence = self.spec.turbulence
        if turbulence is None or turbulence.intensity_mps == 0:
            return
        speed = max(float(np.linalg.norm(self.mean_mps(self.t_s))), 1.0)
        length = np.array([1.0, 1.0, 0.5]) * turbulence.length_scale_m
        phi = np.exp(-speed * dt_s / length)
        self._state = phi * self._state + self._sigma * np.sqrt(1.0 - phi * phi) * self._draw()
