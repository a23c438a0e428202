"""Synthetic planned shows and helpers for the MAVLink-edge tests (no tests of its own)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from showc.script_file import load_show
from showc.show.model import Show
from showc.trajectory import Segment, ShowTrajectory, integrate_zoh

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "shows" / "paper_grid_to_circle.yaml"


def rest_to_rest(start_m: np.ndarray, stop_m: np.ndarray, steps: int, dt_s: float) -> np.ndarray:
    """Bang-bang accelerations (n, steps, 3) that move start -> stop along straight lines, at rest
    at both ends (steps must be even)."""
    half = steps // 2
    tau = half * dt_s
    # Distance covered by +a for tau then -a for tau is a tau^2.
    accel = (stop_m - start_m) / (tau * tau)
    return np.concatenate(
        [np.repeat(accel[:, None], half, axis=1), np.repeat(-accel[:, None], half, axis=1)], axis=1
    )


def straight_show(
    show: Show,
    *,
    takeoff: bool = False,
    hold_s: float = 1.0,
    dt_s: float = 0.1,
    transition_s: float = 5.0,
) -> ShowTrajectory:
    """first formation -> hold -> last formation along straight rest-to-rest lines; with
    `takeoff`, a vertical climb from home to half the first formation's height comes first."""
    names = list(show.formations)
    a = show.formations[names[0]].slots_m
    b = show.formations[names[-1]].slots_m
    pieces_p, pieces_v, pieces_a, segments = [], [], [], []
    n = show.n_drones
    k = 0

    def add(start: np.ndarray, accel: np.ndarray, kind, source, target) -> np.ndarray:
        nonlocal k
        p, v = integrate_zoh(start, np.zeros((n, 3)), accel, dt_s)
        if not pieces_p:
            pieces_p.append(p)
            pieces_v.append(v)
        else:
            pieces_p.append(p[:, 1:])
            pieces_v.append(v[:, 1:])
        pieces_a.append(accel)
        segments.append(Segment(kind, k, k + accel.shape[1], source, target))
        k += accel.shape[1]
        return p[:, -1]

    position = a
    if takeoff:
        above = show.homes_m + np.array([0.0, 0.0, a[0, 2] / 2])
        position = add(
            show.homes_m, rest_to_rest(show.homes_m, above, 40, dt_s), "takeoff", "homes", "above"
        )
        position = add(
            position, rest_to_rest(position, a, 40, dt_s), "transition", "above", names[0]
        )
    hold_steps = round(hold_s / dt_s)
    if hold_steps:
        position = add(position, np.zeros((n, hold_steps, 3)), "hold", names[0], names[0])
    steps = round(transition_s / dt_s)
    position = add(
        position, rest_to_rest(position, b, steps, dt_s), "transition", names[0], names[-1]
    )
    positions = np.concatenate(pieces_p, axis=1)
    velocities = np.concatenate(pieces_v, axis=1)
    accels = np.concatenate(pieces_a, axis=1)
    times = np.arange(positions.shape[1]) * dt_s
    colors = np.ones((n, positions.shape[1], 3))
    return ShowTrajectory(times, positions, velocities, accels, colors, tuple(segments))


def paper_show() -> Show:
    return load_show(PAPER)


def compile_with_missions(script: Path, out: Path) -> Path:
    """`showc compile` of a script (which writes the missions and setpoints too)."""
    from showc.compile import compile_show

    compile_show(script, out)
    return out


def endpoints_for(fleet) -> list:
    """Upload endpoints of a FakeFleet bound to free ports."""
    from showc.mavlink.upload import Endpoint
    from showc.names import drone_name

    return [
        Endpoint(i, drone_name(i), f"udpout:127.0.0.1:{port}", i + 1)
        for i, port in enumerate(fleet.ports)
    ]
