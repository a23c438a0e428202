"""Flown against planned: the figures `showc fly` and `showc inspect` both report.

Numpy and scipy only, so the fly command and the log reader share one definition of "deviation"
and "separation". Positions are in the show frame (metres); times in seconds from show start.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from showc.errors import SeparationError
from showc.names import drone_name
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


def finite_tracks(telemetry: FlownTelemetry) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """`finite_track` of every drone that has a finite report, in one pass over the samples."""
    out = {}
    for drone, (times, positions) in telemetry.tracks().items():
        keep = np.isfinite(times) & np.isfinite(positions).all(axis=1)
        if keep.any():
            out[drone] = (times[keep], positions[keep])
    return out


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
    for drone, (times, flown) in sorted(finite_tracks(telemetry).items()):
        if not 0 <= drone < min(telemetry.drones, trajectory.n_drones):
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


def _instant_positions(
    tracks: dict[int, tuple[np.ndarray, np.ndarray]],
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every reporting drone at the union of all report times: (times_s (T,), positions_m
    (T, d, 3), drones (d,)). A drone's position between two of its own reports is the straight
    line between them (exact for the piecewise-linear track); NaN outside its first and last report.
    """
    drones = np.array(sorted(tracks), dtype=int)
    times = np.unique(np.concatenate([tracks[int(d)][0] for d in drones]))
    positions = np.full((len(times), len(drones), 3), np.nan)
    for column, drone in enumerate(drones):
        own_t, own_p = tracks[int(drone)]
        inside = (times >= own_t[0]) & (times <= own_t[-1])
        for axis in range(3):
            positions[inside, column, axis] = np.interp(times[inside], own_t, own_p[:, axis])
    return times, positions, drones


_CHUNK = 16  # union intervals per pruning window


def _closest_at_instants(positions_m: np.ndarray) -> tuple[float, int]:
    """Smallest distance between two reporting drones at the instants (T, d, 3) that start a
    pruning window or where some drone starts or stops reporting (an upper bound on the flight's
    minimum, and exact at the only instants that may stand alone), and the instant;
    (inf, -1) when none of them has two drones reporting."""
    reporting = np.isfinite(positions_m[:, :, 0])
    changes = np.flatnonzero((reporting[1:] != reporting[:-1]).any(axis=1))
    chosen = np.unique(
        np.concatenate([np.arange(0, len(positions_m), _CHUNK), changes, changes + 1])
    )
    chosen = chosen[chosen < len(positions_m)]
    p = positions_m[chosen].copy()
    absent = ~np.isfinite(p[:, :, 0])
    # drones not reporting are parked far apart and far from everything (never a pair)
    far = 1e12 * (1.0 + np.arange(p.shape[1]))
    p[absent] = 0.0
    p[:, :, 0] = np.where(absent, far[None, :], p[:, :, 0])
    per_instant, _ = min_separation(p)
    per_instant[per_instant > 1e11] = np.inf
    k = int(np.argmin(per_instant)) if len(per_instant) else -1
    if k < 0 or not math.isfinite(per_instant[k]):
        return math.inf, -1
    return float(per_instant[k]), int(chosen[k])


def _candidate_intervals(positions_m: np.ndarray, bound_m: float) -> np.ndarray:
    """Rows (k, i, j), i < j: every interval k (instants k, k+1) in which drones i and j, both
    reporting, may come closer than bound_m. Without loss: per window of intervals each drone
    stays within `spread` of its mean position there (its track is a polyline through points
    within that ball, which is convex), so a pair whose means are farther apart than bound_m plus
    twice the largest spread never comes that close in the window."""
    steps = positions_m.shape[0] - 1
    rows: list[np.ndarray] = []
    for k0 in range(0, steps, _CHUNK):
        k1 = min(k0 + _CHUNK, steps)
        window = positions_m[k0 : k1 + 1]
        present = np.isfinite(window[:, :, 0]).any(axis=0)
        columns = np.flatnonzero(present)
        if len(columns) < 2:
            continue
        mean = np.nanmean(window[:, columns], axis=0)
        spread = float(np.nanmax(np.linalg.norm(window[:, columns] - mean, axis=2)))
        pairs = cKDTree(mean).query_pairs(bound_m + 2 * spread + 1e-9, output_type="ndarray")
        if not len(pairs):
            continue
        i, j = columns[pairs[:, 0]], columns[pairs[:, 1]]
        ks = np.arange(k0, k1)
        rows.append(
            np.column_stack([np.repeat(ks, len(i)), np.tile(i, len(ks)), np.tile(j, len(ks))])
        )
    if not rows:
        return np.empty((0, 3), dtype=int)
    out = np.concatenate(rows)
    k, i, j = out[:, 0], out[:, 1], out[:, 2]
    valid = (
        np.isfinite(positions_m[k, i, 0])
        & np.isfinite(positions_m[k + 1, i, 0])
        & np.isfinite(positions_m[k, j, 0])
        & np.isfinite(positions_m[k + 1, j, 0])
    )
    return out[valid]


def min_flown_separation(telemetry: FlownTelemetry) -> tuple[float, int, int, float]:
    """Smallest distance between two drones over the flight: (min_m, drone_a, drone_b, t_s).

    Exact for the tracks the reports describe: each drone moves in a straight line between two
    of its own reports (at their own timestamps), and a pair counts while both are reporting.
    Between consecutive instants of the union of every drone's report times each drone is
    linear, so a pair's distance there has its minimum in closed form. Pairs are pruned without
    loss against the smallest distance at the instants (an upper bound; see
    `_candidate_intervals`). (inf, -1, -1, nan) with fewer than two drones reporting at the
    same time.
    """
    tracks = {}
    for drone, (times, positions) in finite_tracks(telemetry).items():
        if 0 <= drone < telemetry.drones:
            unique, first = np.unique(times, return_index=True)  # one position per instant
            tracks[drone] = (unique, positions[first])
    none = (float("inf"), -1, -1, float("nan"))
    if len(tracks) < 2:
        return none
    times, positions, drones = _instant_positions(tracks)
    bound, k_bound = _closest_at_instants(positions)
    if k_bound < 0:
        return none
    rows = _candidate_intervals(positions, bound)
    if len(rows):
        k, i, j = rows[:, 0], rows[:, 1], rows[:, 2]
        r0 = positions[k, i] - positions[k, j]
        d = (positions[k + 1, i] - positions[k + 1, j]) - r0
        dd = np.einsum("ij,ij->i", d, d)
        s = np.clip(-np.einsum("ij,ij->i", r0, d) / np.where(dd > 0, dd, 1.0), 0.0, 1.0)
        distance = np.linalg.norm(r0 + s[:, None] * d, axis=1)
        m = int(np.argmin(distance))
        if distance[m] <= bound:
            t = float(times[k[m]] + s[m] * (times[k[m] + 1] - times[k[m]]))
            return float(distance[m]), int(drones[i[m]]), int(drones[j[m]]), t
    # the minimum is at an isolated instant (a pair reporting together only there)
    row = positions[k_bound]
    present = np.flatnonzero(np.isfinite(row[:, 0]))
    gaps = np.linalg.norm(row[present, None] - row[None, present], axis=2)
    np.fill_diagonal(gaps, np.inf)
    row_a, row_b = np.unravel_index(int(np.argmin(gaps)), gaps.shape)
    pair = sorted((int(drones[present[row_a]]), int(drones[present[row_b]])))
    return bound, pair[0], pair[1], float(times[k_bound])


def judge_separation(
    separation: tuple[float, int, int, float],
    safety_distance_m: float,
    min_separation_m: float | None = None,
) -> str | None:
    """The verdict on a flown separation (min_m, drone_a, drone_b, t_s) from
    `min_flown_separation`: a warning naming the pair and the time when it is below the show's
    safety distance (None otherwise); a SeparationError when it is below min_separation_m."""
    distance, a, b, t_s = separation
    if a < 0:
        return None
    pair = (drone_name(a), drone_name(b))
    where = f"{pair[0]} and {pair[1]} at t = {t_s:.2f} s"
    if min_separation_m is not None and distance < min_separation_m:
        raise SeparationError(
            f"flown separation {distance:.3f} m between {where} is below --min-separation "
            f"{min_separation_m:g} m",
            distance_m=distance,
            pair=pair,
            t_s=t_s,
        )
    if distance < safety_distance_m:
        return (
            f"warning: flown separation {distance:.3f} m between {where} is below the show's "
            f"safety distance {safety_distance_m:g} m"
        )
    return None
