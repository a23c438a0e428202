"""Re-planning only the conflicting parts of an imported show with showc's SCP.

Each pair of drones the verifier finds too close is one conflict; its time window is the
stretch of samples where the pair is within the safety distance plus a margin, widened by
`pad_s` on both sides. Conflicts that share a drone or overlap in time are merged into one
cluster. Each cluster's drones are re-planned over their window from their state at its
start by `showc.plan.window.plan_window` (the imported path is the reference, the window ends
on it with its position and velocity, every other drone is a moving obstacle), and the
result is spliced in. The caller verifies the whole show again; rounds repeat with wider
windows while conflicts remain.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from showc.errors import InfeasibleError
from showc.plan.scp import exact_from_accelerations
from showc.plan.window import plan_window
from showc.show.model import Show
from showc.trajectory import ShowTrajectory
from showc.verify import Verification

WINDOW_MARGIN_M = 1.0  # a pair closer than safety + this is inside its conflict's window


@dataclass(frozen=True)
class RepairedCluster:
    drones: tuple[int, ...]
    start_s: float
    stop_s: float
    iterations: int
    cost: float | None

    def to_report(self) -> dict[str, object]:
        return {
            "drones": list(self.drones),
            "t_start_s": self.start_s,
            "t_stop_s": self.stop_s,
            "scp_iterations": self.iterations,
            "cost": self.cost,
        }


def _conflict_window(
    traj: ShowTrajectory, i: int, j: int, t_s: float, distance_m: float, pad_steps: int
) -> tuple[int, int]:
    """Samples [k0, k1] around time t_s where drones i and j are within distance_m."""
    d = np.linalg.norm(traj.positions_m[i] - traj.positions_m[j], axis=1)
    last = len(traj.times_s) - 1
    k = int(np.clip(np.searchsorted(traj.times_s, t_s), 0, last))
    close = d <= distance_m
    k0 = k
    while k0 > 0 and close[k0 - 1]:
        k0 -= 1
    k1 = k
    while k1 < last and close[k1 + 1]:
        k1 += 1
    return max(k0 - pad_steps, 0), min(k1 + pad_steps, last)


def _clusters(windows: list[tuple[set[int], int, int]]) -> list[tuple[set[int], int, int]]:
    """Merge conflicts that share a drone and overlap in time, until none do."""
    merged = [(set(d), a, b) for d, a, b in windows]
    changed = True
    while changed:
        changed = False
        out: list[tuple[set[int], int, int]] = []
        for drones, a, b in merged:
            for index, (d2, a2, b2) in enumerate(out):
                if drones & d2 and a <= b2 and a2 <= b:
                    out[index] = (d2 | drones, min(a, a2), max(b, b2))
                    changed = True
                    break
            else:
                out.append((drones, a, b))
        merged = out
    return merged


def repair_conflicts(
    show: Show, traj: ShowTrajectory, verification: Verification, pad_s: float
) -> tuple[ShowTrajectory, list[RepairedCluster]]:
    """One round: re-plan every separation conflict's cluster over its window."""
    dt = float(traj.times_s[1] - traj.times_s[0])
    pad = max(round(pad_s / dt), 1)
    reach = show.safety_distance_m + WINDOW_MARGIN_M
    windows: list[tuple[set[int], int, int]] = []
    for v in verification.violations:
        if v.kind != "separation":
            continue
        i, j = v.drones
        k0, k1 = _conflict_window(traj, i, j, v.t_s, reach, pad)
        windows.append(({i, j}, k0, k1))
    if not windows:
        raise InfeasibleError(
            "the imported show fails verification for reasons other than separation; "
            "--replan re-plans separation conflicts only",
            hint="see the violations above: speed, acceleration or altitude limits are the file's own paths",
        )
    positions = traj.positions_m.copy()
    velocities = traj.velocities_mps.copy()
    accelerations = traj.accelerations_mps2.copy()
    done: list[RepairedCluster] = []
    for drone_set, k0, k1 in _clusters(windows):
        if k1 - k0 < 2:
            k1 = min(k0 + 2, len(traj.times_s) - 1)
            k0 = max(k1 - 2, 0)
        drones = np.array(sorted(drone_set))
        window = slice(k0, k1 + 1)
        others = np.setdiff1d(np.arange(traj.n_drones), drones)
        plan = plan_window(
            show,
            drones,
            positions[drones, k0],
            velocities[drones, k0],
            positions[drones, window],
            velocities[drones, window],
            dt,
            positions[others, window],
        )
        # The solver meets the window's end only to its tolerance: correct its accelerations
        # by the least-norm change that lands exactly on the imported state there, so the
        # path after the window continues as a ZOH integration, bit for bit as imported.
        exact = exact_from_accelerations(
            positions[drones, k0],
            traj.positions_m[drones, k1],
            plan.accelerations_mps2,
            dt,
            velocities[drones, k0],
            traj.velocities_mps[drones, k1],
        )
        positions[drones, k0:k1] = exact.positions_m[:, :-1]
        velocities[drones, k0:k1] = exact.velocities_mps[:, :-1]
        accelerations[drones, k0:k1] = exact.accelerations_mps2
        result = plan.result
        done.append(
            RepairedCluster(
                tuple(int(d) for d in drones),
                float(traj.times_s[k0]),
                float(traj.times_s[k1]),
                max(len(result.cost) - 1, 0),
                float(result.cost[-1]) if result.cost else None,
            )
        )
    return replace(
        traj, positions_m=positions, velocities_mps=velocities, accelerations_mps2=accelerations
    ), done
