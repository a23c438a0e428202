"""Flown against planned: the figures `showc fly` and `showc inspect` both report.

Numpy only, so the fly command and the log reader share one definition of "deviation"
and "separation". Positions are in the show frame (metres); times in seconds from show start.
"""

from __future__ import annotations

import numpy as np

from showc.telemetry import FlownTelemetry
from showc.trajectory import ShowTrajectory

# Projection axis for the separation sweep: an irrational direction, so that drones lined up
# on grid rows or columns do not project onto the same value (which would defeat the pruning).
_SWEEP_AXIS = np.array([1.0, 0.5 * (1 + 5**0.5), 2**0.5])
_SWEEP_AXIS /= np.linalg.norm(_SWEEP_AXIS)


def finite_track(telemetry: FlownTelemetry, drone: int) -> tuple[np.ndarray, np.ndarray]:
    """One drone's reports (times (m,), positions (m, 3)) sorted by time, without the reports
    whose time or position is not finite (e.g. no position fix yet)."""
    times, positions = telemetry.track(drone)
    keep = np.isfinite(times) & np.isfinite(positions).all(axis=1)
    return times[keep], positions[keep]


def planned_positions(trajectory: ShowTrajectory, drone: int, times_s: np.ndarray) -> np.ndarray:
    """Exact ZOH positions (m, 3) of one drone at times_s (m,), clamped to the show's span."""
    t = np.clip(np.asarray(times_s, dtype=float), trajectory.times_s[0], trajectory.times_s[-1])
    last_interval = len(trajectory.times_s) - 2
    k = np.clip(np.searchsorted(trajectory.times_s, t, side="right") - 1, 0, max(last_interval, 0))
    if last_interval < 0:  # a single sample: the drone stands still
        return np.repeat(trajectory.positions_m[drone, :1], len(t), axis=0)
    tau = (t - trajectory.times_s[k])[:, None]
    a = trajectory.accelerations_mps2[drone, k]
    return (
        trajectory.positions_m[drone, k]
        + trajectory.velocities_mps[drone, k] * tau
        + 0.5 * a * tau**2
    )


def deviation_from_plan(
    trajectory: ShowTrajectory, telemetry: FlownTelemetry
) -> tuple[float, int, float]:
    """Largest distance between a reported position and the plan at the report's time.

    Returns (max_m, drone, t_s); (nan, -1, nan) when there is no telemetry of a planned drone.
    Reports before the show's start or after its end are compared with the first or last
    planned position (the drone should be standing there).
    """
    worst = (float("nan"), -1, float("nan"))
    for drone in range(min(telemetry.drones, trajectory.n_drones)):
        times, flown = finite_track(telemetry, drone)
        if len(times) == 0:
            continue
        distance = np.linalg.norm(flown - planned_positions(trajectory, drone, times), axis=1)
        k = int(np.argmax(distance))
        if not distance[k] <= worst[0]:  # also true while worst is still nan
            worst = (float(distance[k]), drone, float(times[k]))
    return worst


def min_separation(positions_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Smallest centre distance at each instant: positions (T, n, 3) -> min_m (T,), pairs (T, 2).

    Exact at the given instants, without all n^2 pairs: drones are sorted along one axis and
    compared with their s-th neighbour for s = 1, 2, ...; the gap along the axis bounds the
    distance from below and grows with s, so the sweep stops once it exceeds the best found.
    With fewer than two drones the distance is +inf and the pair (-1, -1).
    """
    p = np.asarray(positions_m, dtype=float)
    steps, n = p.shape[0], p.shape[1]
    best = np.full(steps, np.inf)
    pairs = np.full((steps, 2), -1, dtype=int)
    if n < 2:
        return best, pairs
    projected = p @ _SWEEP_AXIS
    order = np.argsort(projected, axis=1)
    sorted_p = np.take_along_axis(p, order[:, :, None], axis=1)
    sorted_proj = np.take_along_axis(projected, order, axis=1)
    rows = np.arange(steps)
    active = rows  # instants whose sweep may still improve
    for shift in range(1, n):
        gap = sorted_proj[active, shift:] - sorted_proj[active, :-shift]
        still = gap.min(axis=1) < best[active]
        active = active[still]
        if len(active) == 0:
            break
        current = (
            sorted_p if len(active) == steps else sorted_p[active]
        )  # a view while all are active
        diff = current[:, shift:] - current[:, :-shift]
        d2 = np.einsum("tij,tij->ti", diff, diff)
        i = np.argmin(d2, axis=1)
        d_min = np.sqrt(d2[np.arange(len(active)), i])
        better = d_min < best[active]
        hit = active[better]
        best[hit] = d_min[better]
        pairs[hit, 0] = order[hit, i[better]]
        pairs[hit, 1] = order[hit, i[better] + shift]
    pairs.sort(axis=1)
    return best, pairs


def resample_tracks(telemetry: FlownTelemetry) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every reporting drone's track linearly interpolated onto one time grid.

    Returns (times_s (T,), positions_m (d, T, 3), drones (d,)): the grid spans the time all
    reporting drones were reporting, at the median interval between their reports.
    """
    tracks = {drone: finite_track(telemetry, drone) for drone in range(telemetry.drones)}
    tracks = {d: tr for d, tr in tracks.items() if len(tr[0]) > 0}
    if not tracks:
        return np.empty(0), np.empty((0, 0, 3)), np.empty(0, dtype=int)
    t_first = max(float(times[0]) for times, _ in tracks.values())
    t_last = min(float(times[-1]) for times, _ in tracks.values())
    intervals = np.concatenate([np.diff(times) for times, _ in tracks.values()])
    intervals = intervals[intervals > 0]
    step = float(np.median(intervals)) if len(intervals) else 0.0
    if t_last < t_first:
        grid = np.empty(0)
    elif step <= 0 or t_last == t_first:
        grid = np.array([t_first])
    else:
        grid = np.linspace(t_first, t_last, int(np.floor((t_last - t_first) / step + 1e-9)) + 1)
    drones = np.array(sorted(tracks), dtype=int)
    positions = np.empty((len(drones), len(grid), 3))
    for row, drone in enumerate(drones):
        times, flown = tracks[int(drone)]
        for axis in range(3):
            positions[row, :, axis] = np.interp(grid, times, flown[:, axis])
    return grid, positions, drones


def min_flown_separation(telemetry: FlownTelemetry) -> tuple[float, int, int, float]:
    """Smallest distance between two drones over the flight: (min_m, drone_a, drone_b, t_s).

    Tracks are resampled onto a common grid (see `resample_tracks`), so the figure is exact at
    the grid's instants and linear between reports. (inf, -1, -1, nan) with fewer than two
    drones reporting at the same time.
    """
    grid, positions, drones = resample_tracks(telemetry)
    if len(drones) < 2 or len(grid) == 0:
        return float("inf"), -1, -1, float("nan")
    per_time, pairs = min_separation(positions.transpose(1, 0, 2))
    k = int(np.argmin(per_time))
    a, b = (int(drones[j]) for j in pairs[k])
    return float(per_time[k]), a, b, float(grid[k])
