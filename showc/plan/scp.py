"""Sequential convex programming for one cluster of drones over one transition.

Each iteration linearizes the separation and no-fly constraints around the current
iterate and solves a sparse conic program (see `build_subproblem`, a pure function):

- Separation |p_i - p_j| >= D is replaced by n . (p_i - p_j) >= D with a unit normal n.
  Since |r| >= n . r, that half-space lies inside the true feasible set: every QP solution
  is safe at the samples (an inner approximation).
- The same normal is imposed at both ends of an interval, with D = d + a_max dt^2 / 4: the
  relative position is a quadratic in time, and a linear function of it dips at most
  |n . delta_a| dt^2 / 8 <= a_max dt^2 / 4 between its end values. So the continuous-time path
  keeps the safety distance d, not only the samples.
- n is the direction of the chord's closest point to the origin. If the previous iterate
  satisfied its own half-spaces, its chord lies in them, so it also satisfies the new ones:
  once feasible, every later iterate is feasible and the weighted cost cannot increase.
- Dynamics are equality constraints (exact zero-order-hold double integrator); horizontal
  speed and acceleration are second-order cones; climb, descent, altitude, geofence and the
  trust region are linear. An L1 slack with a large penalty keeps early subproblems solvable
  when the straight-line start penetrates deeper than the trust region allows.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np
import scipy.sparse as sp

from showc.errors import InfeasibleError, SolverError
from showc.names import drone_name
from showc.plan.conflicts import chord_closest, chord_distances, close_zones
from showc.plan.qp import ConicProblem, QPBackend, SolverSettings, solve
from showc.show.model import CylinderZone, Fence, Show
from showc.show.schema import Limits
from showc.trajectory import integrate_zoh


@dataclass(frozen=True)
class Margins:
    separation_m: float  # D used at samples: d + a_max dt^2 / 4
    separation_check_m: float  # what counts as feasible: the above without the solver buffer
    zone_m: float  # extra clearance for no-fly zones at samples: a_max dt^2 / 8 (one drone's bulge) + buffer
    zone_check_m: float  # what counts as feasible: the above without the solver buffer
    altitude_m: float  # a_max dt^2 / 8
    neighbour_m: float  # pairs within D + this get constraints


@dataclass(frozen=True)
class Cluster:
    """What the SCP needs to know about one cluster and its surroundings."""

    drones: np.ndarray  # (c,) global indices
    dt_s: float
    start_m: np.ndarray  # (c, 3)
    goal_m: np.ndarray  # (c, 3)
    reference_m: np.ndarray  # (c, N+1, 3) tracking reference
    tracking_weight: np.ndarray  # (c,) alpha * Q
    control_weight: np.ndarray  # (c,) alpha * R
    others_m: np.ndarray  # (o, N+1, 3) fixed trajectories of nearby drones outside the cluster
    limits: Limits
    zones: tuple[CylinderZone, ...]
    fence: Fence | None
    margins: Margins
    # Velocities at the two ends (c, 3); None: at rest. A cluster planned over a time window
    # of its transition starts and ends in motion, on the trajectory outside the window.
    start_velocity_mps: np.ndarray | None = None
    goal_velocity_mps: np.ndarray | None = None

    def end_velocities(self) -> tuple[np.ndarray, np.ndarray]:
        rest = np.zeros_like(self.start_m)
        return (
            rest if self.start_velocity_mps is None else self.start_velocity_mps,
            rest if self.goal_velocity_mps is None else self.goal_velocity_mps,
        )

    @property
    def steps(self) -> int:
        return int(self.reference_m.shape[1] - 1)


@dataclass(frozen=True)
class Iterate:
    positions_m: np.ndarray  # (c, N+1, 3)
    velocities_mps: np.ndarray  # (c, N+1, 3)
    accelerations_mps2: np.ndarray  # (c, N, 3)


_ROW_GROUPS = (
    ("pair_a", "pair_b", "pair_k"),
    ("fixed_a", "fixed_o", "fixed_k"),
    ("zone_a", "zone_z", "zone_k"),
)


@dataclass(frozen=True)
class Rows:
    """Linearized rows: pair-intervals inside the cluster, against fixed drones, and zones."""

    pair_a: np.ndarray  # local index
    pair_b: np.ndarray  # local index
    pair_k: np.ndarray
    fixed_a: np.ndarray  # local index
    fixed_o: np.ndarray  # index into others_m
    fixed_k: np.ndarray
    zone_a: np.ndarray
    zone_z: np.ndarray
    zone_k: np.ndarray

    @property
    def slack_count(self) -> int:
        return len(self.pair_k) + len(self.fixed_k) + len(self.zone_k)

    def merged(self, other: Rows) -> Rows:
        """Both row sets, each (drone, partner, interval) once."""
        parts: list[np.ndarray] = []
        for group in _ROW_GROUPS:
            cols = [np.concatenate([getattr(self, name), getattr(other, name)]) for name in group]
            if len(cols[0]):
                stacked = np.unique(np.stack(cols, axis=1), axis=0)
                cols = [stacked[:, i] for i in range(len(group))]
            parts.extend(cols)
        return Rows(*parts)


NEAR_LIMIT_SHARE = 0.8  # limit rows join a subproblem once a value reaches this share of its limit
MAX_ACTIVE_SET_ROUNDS = 8


@dataclass(frozen=True)
class LimitMask:
    """Which limit rows a subproblem carries. Limits far from active are left out (an active
    set): positions cannot leave the trust region, so far altitude and fence rows cannot bind,
    and speed or acceleration rows are added when a solution comes near them."""

    speed_xy: np.ndarray  # (c, N+1) bool: horizontal-speed cone at sample k
    climb: np.ndarray  # (c, N+1) climb and descent rows
    altitude: np.ndarray  # (c, N+1) floor and ceiling rows
    fence: np.ndarray  # (c, N+1) geofence edge rows
    accel: np.ndarray  # (c, N) acceleration cone of step k

    def __or__(self, other: LimitMask) -> LimitMask:
        return LimitMask(*(a | b for a, b in zip(self.parts(), other.parts(), strict=True)))

    def parts(self) -> tuple[np.ndarray, ...]:
        return (self.speed_xy, self.climb, self.altitude, self.fence, self.accel)

    def count(self) -> int:
        return int(sum(int(part.sum()) for part in self.parts()))


def limits_reached(cluster: Cluster, it: Iterate, share: float, reach_m: float) -> LimitMask:
    """Rows whose limit `it` comes within `share` of (speeds, acceleration), or within
    reach_m of (altitude, fence: how far the next subproblem may move a position)."""
    lim = cluster.limits
    v, a, p = it.velocities_mps, it.accelerations_mps2, it.positions_m
    speed = np.linalg.norm(v[..., :2], axis=-1) >= share * lim.max_speed_xy_mps
    climb = (v[..., 2] >= share * lim.max_speed_up_mps) | (
        -v[..., 2] >= share * lim.max_speed_down_mps
    )
    accel = np.linalg.norm(a, axis=-1) >= share * lim.max_accel_mps2
    ceiling = (
        lim.max_altitude_m
        if cluster.fence is None
        else min(lim.max_altitude_m, cluster.fence.ceiling_m)
    )
    slack = reach_m + cluster.margins.altitude_m
    altitude = (p[..., 2] - slack <= lim.min_altitude_m) | (p[..., 2] + slack >= ceiling)
    if cluster.fence is not None and len(cluster.fence.offsets_m):
        inside = cluster.fence.offsets_m[None, None, :] - p[..., :2] @ cluster.fence.normals_xy.T
        fence = inside.min(axis=-1) <= slack
    else:
        fence = np.zeros(p.shape[:2], dtype=bool)
    return LimitMask(speed, climb, altitude, fence, accel)


@dataclass
class ClusterResult:
    drones: np.ndarray
    iterate: Iterate
    cost: list[float] = field(
        default_factory=list
    )  # merit J + penalty * violation per accepted iterate, start first
    objective: list[float] = field(default_factory=list)  # J alone, same indexing
    solve_s: list[float] = field(default_factory=list)  # per accepted iteration
    build_s: list[float] = field(default_factory=list)
    ip_iterations: list[int] = field(default_factory=list)
    trust_radius_m: list[float] = field(default_factory=list)
    status: list[str] = field(default_factory=list)
    rows: list[int] = field(default_factory=list)
    rejected: int = 0
    converged: bool = False


def _unit_normals(closest: np.ndarray, chord: np.ndarray) -> np.ndarray:
    """Normalize closest points; where a chord passes through the origin, use a perpendicular."""
    norm = np.linalg.norm(closest, axis=1)
    out = np.empty_like(closest)
    good = norm > 1e-6
    out[good] = closest[good] / norm[good, None]
    if (~good).any():
        d = chord[~good]
        if closest.shape[1] == 3:
            perp = np.cross(d, np.array([0.0, 0.0, 1.0]))
            flat = np.linalg.norm(perp, axis=1) < 1e-9
            perp[flat] = np.array([1.0, 0.0, 0.0])
        else:
            perp = np.stack([-d[:, 1], d[:, 0]], axis=1)
            flat = np.linalg.norm(perp, axis=1) < 1e-9
            perp[flat] = np.array([1.0, 0.0])
        out[~good] = perp / np.linalg.norm(perp, axis=1)[:, None]
    return out


def _zone_normals(drone: np.ndarray, r0: np.ndarray, r1: np.ndarray, radius_m: float) -> np.ndarray:
    """Horizontal normals for zone rows: (m,) drones, (m, 2) chords relative to the centre.

    Outside the cylinder, the chord's closest point gives the normal. Inside it, that point
    lies along the path for intervals before and after the deepest one, so its normal would
    push the path back along itself; use the chord's own perpendicular instead, on the side
    where the drone's path passes the centre (left when it passes straight through).
    """
    closest = chord_closest(r0, r1)
    normal = _unit_normals(closest, r1 - r0)
    distance = np.linalg.norm(closest, axis=1)
    inside = distance < radius_m
    if not inside.any():
        return normal
    chord = r1 - r0
    length = np.linalg.norm(chord, axis=1)
    left = (
        np.stack([-chord[:, 1], chord[:, 0]], axis=1) / np.where(length > 0, length, 1.0)[:, None]
    )
    side = np.ones(len(drone))
    for d in np.unique(drone[inside]):
        rows = np.nonzero(drone == d)[0]
        deepest = rows[np.argmin(distance[rows])]
        offset = float(left[deepest] @ closest[deepest])
        side[rows] = 1.0 if offset >= -1e-9 else -1.0
    flip = inside & (length > 1e-9)
    normal[flip] = side[flip, None] * left[flip]
    return normal


def find_rows(cluster: Cluster, positions_m: np.ndarray, radius_m: float) -> Rows:
    """Rows for every pair-interval whose chord comes within radius_m, and every zone-interval
    within the zone margin plus the neighbour margin. Vectorized over intervals: clusters are
    small and `others_m` holds only the drones that can reach them."""
    c = len(cluster.drones)
    ia, ib = np.triu_indices(c, k=1)
    inner = (
        chord_distances(positions_m[ia], positions_m[ib])
        if len(ia)
        else np.empty((0, cluster.steps))
    )
    pair, pk = np.nonzero(inner < radius_m)
    o = len(cluster.others_m)
    if o:
        fa, fo = (g.ravel() for g in np.meshgrid(np.arange(c), np.arange(o), indexing="ij"))
        outer = chord_distances(positions_m[fa], cluster.others_m[fo])
        fixed, fk = np.nonzero(outer < radius_m)
    else:
        fa = fo = fixed = fk = np.empty(0, dtype=int)
    zones = close_zones(
        positions_m, cluster.zones, cluster.margins.neighbour_m + cluster.margins.zone_m
    )
    return Rows(ia[pair], ib[pair], pk, fa[fixed], fo[fixed], fk, zones.drone, zones.zone, zones.k)


def violation(cluster: Cluster, positions_m: np.ndarray) -> tuple[float, float]:
    """Total and worst shortfall of chord separation and zone clearance against the feasibility margins."""
    check = cluster.margins.separation_check_m
    rows = find_rows(cluster, positions_m, check)
    everything = (
        np.concatenate([positions_m, cluster.others_m], axis=0)
        if len(cluster.others_m)
        else positions_m
    )
    shortfalls = []
    for a, b, k in (
        (rows.pair_a, rows.pair_b, rows.pair_k),
        (rows.fixed_a, rows.fixed_o + len(positions_m), rows.fixed_k),
    ):
        if len(k):
            closest = chord_closest(
                everything[a, k] - everything[b, k], everything[a, k + 1] - everything[b, k + 1]
            )
            shortfalls.append(np.clip(check - np.linalg.norm(closest, axis=1), 0, None))
    for z, zone in enumerate(cluster.zones):
        sel = rows.zone_z == z
        if sel.any():
            a, k = rows.zone_a[sel], rows.zone_k[sel]
            closest = chord_closest(
                positions_m[a, k, :2] - zone.center_xy_m,
                positions_m[a, k + 1, :2] - zone.center_xy_m,
            )
            need = zone.radius_m + cluster.margins.zone_check_m
            shortfalls.append(np.clip(need - np.linalg.norm(closest, axis=1), 0, None))
    if not shortfalls:
        return 0.0, 0.0
    allv = np.concatenate(shortfalls)
    return float(allv.sum()), float(allv.max(initial=0.0))


def weighted_cost(cluster: Cluster, it: Iterate) -> float:
    """J = sum_i [alpha Q_i dt sum_k |p_ik - ref_ik|^2 + alpha R_i dt sum_k |a_ik|^2]."""
    dt = cluster.dt_s
    track = ((it.positions_m - cluster.reference_m) ** 2).sum(axis=(1, 2))
    control = (it.accelerations_mps2**2).sum(axis=(1, 2))
    return float(dt * (cluster.tracking_weight @ track + cluster.control_weight @ control))


@dataclass(frozen=True)
class Layout:
    """Variable indices: positions, velocities, accelerations per (drone, step, axis), then slacks."""

    drones: int
    steps: int
    slacks: int

    def p(self, a: np.ndarray | int, k: np.ndarray | int, axis: np.ndarray | int) -> np.ndarray:
        return np.asarray((np.asarray(a) * (self.steps + 1) + k) * 3 + axis)

    def v(self, a: np.ndarray | int, k: np.ndarray | int, axis: np.ndarray | int) -> np.ndarray:
        return self.drones * (self.steps + 1) * 3 + self.p(a, k, axis)

    def acc(self, a: np.ndarray | int, k: np.ndarray | int, axis: np.ndarray | int) -> np.ndarray:
        return 2 * self.drones * (self.steps + 1) * 3 + np.asarray(
            (np.asarray(a) * self.steps + k) * 3 + axis
        )

    @property
    def slack0(self) -> int:
        return 2 * self.drones * (self.steps + 1) * 3 + self.drones * self.steps * 3

    @property
    def size(self) -> int:
        return self.slack0 + self.slacks


class RowBlock:
    """Accumulates sparse rows (row, col, value) and right-hand sides."""

    def __init__(self) -> None:
        self.rows: list[np.ndarray] = []
        self.cols: list[np.ndarray] = []
        self.vals: list[np.ndarray] = []
        self.rhs: list[np.ndarray] = []
        self.count = 0

    def add(self, cols: np.ndarray, vals: np.ndarray | float, rhs: np.ndarray) -> None:
        """cols, vals: (m, w) entries of m new rows of width w; rhs: (m,)."""
        m = len(rhs)
        if m == 0:
            return
        cols = np.asarray(cols).reshape(m, -1)
        vals = np.broadcast_to(np.asarray(vals, dtype=float), cols.shape)
        keep = vals != 0.0  # explicit zeros cost real solver time
        row_ids = np.broadcast_to(self.count + np.arange(m)[:, None], cols.shape)
        self.rows.append(row_ids[keep])
        self.cols.append(cols[keep])
        self.vals.append(vals[keep])
        self.rhs.append(np.asarray(rhs, dtype=float))
        self.count += m

    def matrix(self, width: int) -> tuple[sp.csc_matrix, np.ndarray]:
        if not self.rows:
            return sp.csc_matrix((self.count, width)), (
                np.concatenate(self.rhs) if self.rhs else np.zeros(0)
            )
        mat = sp.coo_matrix(
            (np.concatenate(self.vals), (np.concatenate(self.rows), np.concatenate(self.cols))),
            shape=(self.count, width),
        ).tocsc()
        return mat, np.concatenate(self.rhs)


def cost_terms(
    cluster: Cluster, lay: Layout, slack_penalty: float
) -> tuple[sp.csc_matrix, np.ndarray]:
    """P, q of the objective 1/2 x'Px + q'x: the weighted cost J (`weighted_cost`) up to a
    constant, on the interior positions (the ends are fixed) and every acceleration, plus
    slack_penalty per unit of slack."""
    c, n_steps, dt = lay.drones, lay.steps, cluster.dt_s
    drones, axes = np.arange(c), np.arange(3)
    diag = np.zeros(lay.size)
    q = np.zeros(lay.size)
    a_grid, k_grid, x_grid = np.meshgrid(drones, np.arange(1, n_steps), axes, indexing="ij")
    pid = lay.p(a_grid, k_grid, x_grid).ravel()
    wq = np.broadcast_to(cluster.tracking_weight[:, None, None], a_grid.shape).ravel()
    diag[pid] = 2.0 * wq * dt
    q[pid] = -2.0 * wq * dt * cluster.reference_m[:, 1:-1].reshape(-1)
    a_grid2, k_grid2, x_grid2 = np.meshgrid(drones, np.arange(n_steps), axes, indexing="ij")
    aid = lay.acc(a_grid2, k_grid2, x_grid2).ravel()
    diag[aid] = (
        2.0 * np.broadcast_to(cluster.control_weight[:, None, None], a_grid2.shape).ravel() * dt
    )
    q[lay.slack0 :] = slack_penalty
    return sp.diags(diag, format="csc"), q


def add_dynamics(eq: RowBlock, cluster: Cluster, lay: Layout) -> None:
    """Equalities: start and goal positions and velocities (in that order, 3 rows per drone
    each), then the exact ZOH double integrator p' = p + v dt + a dt^2/2, v' = v + a dt."""
    c, n_steps, dt = lay.drones, lay.steps, cluster.dt_s
    drones, axes = np.arange(c), np.arange(3)
    dd, xx = (g.ravel() for g in np.meshgrid(drones, axes, indexing="ij"))
    ones = np.ones((len(dd), 1))
    start_v, goal_v = cluster.end_velocities()
    eq.add(lay.p(dd, 0, xx)[:, None], ones, cluster.start_m.reshape(-1))
    eq.add(lay.v(dd, 0, xx)[:, None], ones, start_v.reshape(-1))
    eq.add(lay.p(dd, n_steps, xx)[:, None], ones, cluster.goal_m.reshape(-1))
    eq.add(lay.v(dd, n_steps, xx)[:, None], ones, goal_v.reshape(-1))
    ad, ak, ax = (g.ravel() for g in np.meshgrid(drones, np.arange(n_steps), axes, indexing="ij"))
    eq.add(
        np.stack(
            [lay.p(ad, ak + 1, ax), lay.p(ad, ak, ax), lay.v(ad, ak, ax), lay.acc(ad, ak, ax)],
            axis=1,
        ),
        np.array([1.0, -1.0, -dt, -0.5 * dt * dt]),
        np.zeros(len(ad)),
    )
    eq.add(
        np.stack([lay.v(ad, ak + 1, ax), lay.v(ad, ak, ax), lay.acc(ad, ak, ax)], axis=1),
        np.array([1.0, -1.0, -dt]),
        np.zeros(len(ad)),
    )


def _interior(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(drone, sample) where mask (c, N+1) is set, the fixed ends left out."""
    inner = np.zeros_like(mask)
    inner[:, 1:-1] = True
    drone, sample = np.nonzero(mask & inner)
    return drone, sample


def add_climb_limits(le: RowBlock, cluster: Cluster, lay: Layout, mask: np.ndarray) -> None:
    """v_z <= max climb and -v_z <= max descent at the interior samples of mask (c, N+1)."""
    lim = cluster.limits
    ia, ik = _interior(mask)
    vz = lay.v(ia, ik, 2)[:, None]
    le.add(vz, 1.0, np.full(len(ia), lim.max_speed_up_mps))
    le.add(vz, -1.0, np.full(len(ia), lim.max_speed_down_mps))


def ceiling_m(cluster: Cluster) -> float:
    """The lower of the altitude limit and the fence's ceiling."""
    lim = cluster.limits
    return (
        lim.max_altitude_m
        if cluster.fence is None
        else min(lim.max_altitude_m, cluster.fence.ceiling_m)
    )


def add_altitude_limits(le: RowBlock, cluster: Cluster, lay: Layout, mask: np.ndarray) -> None:
    """Floor -z <= -(min altitude + margin) and ceiling z <= ceiling - margin at the interior
    samples of mask (c, N+1), the margin covering the dip between samples; never asking more
    than a drone's own ends give (a slot below the floor margin)."""
    ia, ik = _interior(mask)
    z_id = lay.p(ia, ik, 2)[:, None]
    lowest = np.minimum(cluster.start_m[:, 2], cluster.goal_m[:, 2])
    highest = np.maximum(cluster.start_m[:, 2], cluster.goal_m[:, 2])
    margin = cluster.margins.altitude_m
    floor = np.minimum(cluster.limits.min_altitude_m + margin, lowest)[ia]
    ceiling = np.maximum(ceiling_m(cluster) - margin, highest)[ia]
    le.add(z_id, -1.0, -floor)
    le.add(z_id, 1.0, ceiling)


def add_trust_region(le: RowBlock, lay: Layout, positions_m: np.ndarray, radius_m: float) -> None:
    """|p - p_bar|_inf <= radius_m at every interior position; positions_m (c, N+1, 3)."""
    ta, tk, tx = (
        g.ravel()
        for g in np.meshgrid(
            np.arange(lay.drones), np.arange(1, lay.steps), np.arange(3), indexing="ij"
        )
    )
    tp = lay.p(ta, tk, tx)[:, None]
    centre = positions_m[ta, tk, tx]
    le.add(tp, 1.0, centre + radius_m)
    le.add(tp, -1.0, -centre + radius_m)


def add_fence(le: RowBlock, cluster: Cluster, lay: Layout, mask: np.ndarray) -> None:
    """Geofence edges n_e . p_xy <= offset_e - margin at the interior samples of mask
    (convex: exact as linear rows; the margin covers the dip between samples)."""
    fence = cluster.fence
    if fence is None or not len(fence.offsets_m):
        return
    ia, ik = _interior(mask)
    cols = np.stack([lay.p(ia, ik, 0), lay.p(ia, ik, 1)], axis=1)
    for e in range(len(fence.offsets_m)):
        le.add(
            cols,
            fence.normals_xy[e][None, :],
            np.full(len(ia), fence.offsets_m[e] - cluster.margins.altitude_m),
        )


def add_separation(
    le: RowBlock,
    lay: Layout,
    a: np.ndarray,
    k: np.ndarray,
    own_m: np.ndarray,
    partner_m: np.ndarray,
    slack0: int,
    sep: float,
    partner: np.ndarray | None,
) -> None:
    """Rows n . (p_a - p_partner) + s >= sep at both ends of interval k, one normal per interval.

    own_m, partner_m: (m, N+1, 3) trajectories around which to linearize; `partner` gives
    the partner's local drone index when it is a variable, None when it is fixed. Row m uses
    slack column slack0 + m.
    """
    rows = np.arange(len(k))
    r0 = own_m[rows, k] - partner_m[rows, k]
    r1 = own_m[rows, k + 1] - partner_m[rows, k + 1]
    normal = _unit_normals(chord_closest(r0, r1), r1 - r0)
    axes = np.arange(3)
    s_id = slack0 + rows
    for end, r_end in ((0, r0), (1, r1)):
        kk = k + end
        cols = [lay.p(a[:, None], kk[:, None], axes[None, :])]
        vals = [-normal]
        if partner is not None:
            cols.append(lay.p(partner[:, None], kk[:, None], axes[None, :]))
            vals.append(normal)
            offset = np.zeros(len(k))
        else:
            offset = np.einsum("ij,ij->i", normal, partner_m[rows, kk])
        cols.append(s_id[:, None])
        vals.append(-np.ones((len(k), 1)))
        # Ends are fixed formation slots: never ask more there than they already give.
        fixed_end = (kk == 0) | (kk == lay.steps)
        need = np.where(fixed_end, np.minimum(sep, np.einsum("ij,ij->i", normal, r_end)), sep)
        le.add(np.concatenate(cols, axis=1), np.concatenate(vals, axis=1), -need - offset)


def add_zone_rows(
    le: RowBlock, cluster: Cluster, lay: Layout, positions_m: np.ndarray, rows: Rows, slack0: int
) -> None:
    """No-fly cylinders, linearized around positions_m (c, N+1, 3): for each zone row
    (drone a, zone z, interval k), above or below the zone when the interval is, else
    n . (p_xy - centre) + s >= radius + margin at both ends with the horizontal normal of
    `_zone_normals`. Zone row m uses slack column slack0 + m."""
    margin = cluster.margins.zone_m
    for z, zone in enumerate(cluster.zones):
        sel = rows.zone_z == z
        if not sel.any():
            continue
        a, k = rows.zone_a[sel], rows.zone_k[sel]
        s_id = slack0 + np.nonzero(sel)[0]
        need = zone.radius_m + margin
        z0, z1 = positions_m[a, k, 2], positions_m[a, k + 1, 2]
        above = np.minimum(z0, z1) > zone.z_max_m
        below = np.maximum(z0, z1) < zone.z_min_m
        side = ~(above | below)
        r0 = positions_m[a, k, :2] - zone.center_xy_m
        r1 = positions_m[a, k + 1, :2] - zone.center_xy_m
        normal = _zone_normals(a, r0, r1, zone.radius_m)
        for end in (0, 1):
            kk = k + end
            h = side
            cols = np.concatenate(
                [lay.p(a[h, None], kk[h, None], np.arange(2)[None, :]), s_id[h, None]], axis=1
            )
            vals = np.concatenate([-normal[h], -np.ones((int(h.sum()), 1))], axis=1)
            rhs = -need - normal[h] @ zone.center_xy_m
            fixed_end = (kk[h] == 0) | (kk[h] == lay.steps)
            if fixed_end.any():
                value = np.einsum("ij,ij->i", normal[h], (r0 if end == 0 else r1)[h])
                rhs = np.where(
                    fixed_end,
                    -np.minimum(need, value + zone.radius_m) - normal[h] @ zone.center_xy_m,
                    rhs,
                )
            le.add(cols, vals, rhs)
            for mask, sign, bound in (
                (above, -1.0, zone.z_max_m + margin),
                (below, 1.0, zone.z_min_m - margin),
            ):
                if mask.any():
                    cols = np.stack([lay.p(a[mask], kk[mask], 2), s_id[mask]], axis=1)
                    le.add(cols, np.array([sign, -1.0]), np.full(int(mask.sum()), sign * bound))


def add_linearized_rows(
    le: RowBlock, cluster: Cluster, lay: Layout, positions_m: np.ndarray, rows: Rows
) -> None:
    """Every linearized row of `rows` around positions_m (c, N+1, 3), each with its own
    slack (pairs in the cluster, pairs with fixed drones, zones: in that order), then the
    slacks' bounds s >= 0."""
    slack = lay.slack0
    sep = cluster.margins.separation_m
    if len(rows.pair_k):
        a, b, k = rows.pair_a, rows.pair_b, rows.pair_k
        add_separation(le, lay, a, k, positions_m[a], positions_m[b], slack, sep, partner=b)
        slack += len(k)
    if len(rows.fixed_k):
        a, o, k = rows.fixed_a, rows.fixed_o, rows.fixed_k
        add_separation(le, lay, a, k, positions_m[a], cluster.others_m[o], slack, sep, partner=None)
        slack += len(k)
    if len(rows.zone_k):
        add_zone_rows(le, cluster, lay, positions_m, rows, slack)
    s_all = lay.slack0 + np.arange(rows.slack_count)
    le.add(s_all[:, None], -1.0, np.zeros(len(s_all)))


def cone_rows(
    cluster: Cluster, lay: Layout, active: LimitMask
) -> tuple[sp.csc_matrix, np.ndarray, tuple[int, ...]]:
    """Second-order cones: per drone and interior sample of active.speed_xy (v_max; v_x, v_y),
    then per step of active.accel (a_max; a_x, a_y, a_z). Rows are [0; -v_x; -v_y] so that
    s = b - A x = (v_max, v_x, v_y). Returns A, b and the cone sizes."""
    lim = cluster.limits
    sa, sk = _interior(active.speed_xy)
    ga, gk = np.nonzero(active.accel)
    speed_base = np.arange(len(sa)) * 3
    accel_base = 3 * len(sa) + np.arange(len(ga)) * 4
    soc_rows = [speed_base + 1, speed_base + 2] + [accel_base + j for j in (1, 2, 3)]
    soc_cols = [lay.v(sa, sk, 0), lay.v(sa, sk, 1)] + [lay.acc(ga, gk, j) for j in (0, 1, 2)]
    soc_count = 3 * len(sa) + 4 * len(ga)
    all_cols = np.concatenate(soc_cols)
    A_soc = sp.coo_matrix(
        (-np.ones(len(all_cols)), (np.concatenate(soc_rows), all_cols)), shape=(soc_count, lay.size)
    ).tocsc()
    b_soc = np.zeros(soc_count)
    b_soc[speed_base] = lim.max_speed_xy_mps
    b_soc[accel_base] = lim.max_accel_mps2
    return A_soc, b_soc, (3,) * len(sa) + (4,) * len(ga)


def every_limit(c: int, steps: int) -> LimitMask:
    """A mask with every limit row of c drones over `steps` steps."""
    full = np.ones((c, steps + 1), dtype=bool)
    return LimitMask(full, full, full, full, np.ones((c, steps), dtype=bool))


def build_subproblem(
    cluster: Cluster,
    iterate: Iterate,
    rows: Rows,
    trust_radius_m: float,
    slack_penalty: float,
    active: LimitMask | None = None,
) -> tuple[ConicProblem, Layout]:
    """The convex subproblem around `iterate`: pure, inspectable without a solver. One
    builder per constraint kind (each tested on its own), stacked as equalities, then
    inequalities, then second-order cones. Limit rows only where `active` says (all of them
    by default)."""
    lay = Layout(len(cluster.drones), cluster.steps, rows.slack_count)
    active = active or every_limit(lay.drones, lay.steps)
    P, q = cost_terms(cluster, lay, slack_penalty)
    eq = RowBlock()
    add_dynamics(eq, cluster, lay)
    le = RowBlock()
    add_climb_limits(le, cluster, lay, active.climb)
    add_altitude_limits(le, cluster, lay, active.altitude)
    add_trust_region(le, lay, iterate.positions_m, trust_radius_m)
    add_fence(le, cluster, lay, active.fence)
    add_linearized_rows(le, cluster, lay, iterate.positions_m, rows)
    A_soc, b_soc, cone_sizes = cone_rows(cluster, lay, active)
    A_eq, b_eq = eq.matrix(lay.size)
    A_le, b_le = le.matrix(lay.size)
    A = sp.vstack([A_eq, A_le, A_soc], format="csc")
    b = np.concatenate([b_eq, b_le, b_soc])
    return ConicProblem(P, q, A, b, eq.count, le.count, cone_sizes), lay


def pack(it: Iterate, lay: Layout) -> np.ndarray:
    """The iterate as a variable vector of `lay`, slacks zero."""
    return np.concatenate(
        [
            it.positions_m.ravel(),
            it.velocities_mps.ravel(),
            it.accelerations_mps2.ravel(),
            np.zeros(lay.slacks),
        ]
    )


def unpack(solution_x: np.ndarray, lay: Layout) -> tuple[Iterate, np.ndarray]:
    c, n = lay.drones, lay.steps
    size = c * (n + 1) * 3
    p = solution_x[:size].reshape(c, n + 1, 3)
    v = solution_x[size : 2 * size].reshape(c, n + 1, 3)
    a = solution_x[2 * size : 2 * size + c * n * 3].reshape(c, n, 3)
    return Iterate(p, v, a), solution_x[lay.slack0 :]


def exact_from_accelerations(
    start_m: np.ndarray,
    goal_m: np.ndarray,
    accel_mps2: np.ndarray,
    dt_s: float,
    start_velocity_mps: np.ndarray | None = None,
    goal_velocity_mps: np.ndarray | None = None,
) -> Iterate:
    """Integrate the accelerations exactly, then correct them by the least-norm change that
    lands every drone on its goal with its goal velocity, at rest by default (the solver
    meets equalities only to its tolerance)."""
    v0 = np.zeros_like(start_m) if start_velocity_mps is None else start_velocity_mps
    v_end = np.zeros_like(start_m) if goal_velocity_mps is None else goal_velocity_mps
    n_steps = accel_mps2.shape[1]
    k = np.arange(n_steps)
    m_pos = (n_steps - k - 0.5) * dt_s * dt_s  # effect of a_k on p_N
    m_vel = np.full(n_steps, dt_s)  # effect of a_k on v_N
    M = np.stack([m_pos, m_vel])  # (2, N)
    gram_inv = np.linalg.inv(M @ M.T)
    positions, velocities = integrate_zoh(start_m, v0, accel_mps2, dt_s)
    error = np.stack([goal_m - positions[:, -1], v_end - velocities[:, -1]], axis=1)  # (c, 2, 3)
    correction = np.einsum("kn,nm,cmx->ckx", M.T, gram_inv, error)
    accel = accel_mps2 + correction
    positions, velocities = integrate_zoh(start_m, v0, accel, dt_s)
    return Iterate(positions, velocities, accel)


@dataclass(frozen=True)
class SCPOptions:
    """How the SCP iterates: the trust region (m), iterations, the convergence tolerance (a
    share of the cost), the L1 penalty on linearized-row slack, and the QP solver's settings."""

    trust_radius_m: float
    trust_min_m: float
    trust_max_m: float
    max_iterations: int
    tolerance: float
    slack_penalty: float
    solver: SolverSettings

    @staticmethod
    def of(show: Show) -> SCPOptions:
        p = show.planner
        return SCPOptions(
            p.trust_region_m,
            p.trust_region_min_m,
            p.trust_region_max_m,
            p.max_iterations,
            p.convergence_tolerance,
            p.slack_penalty,
            SolverSettings(tolerance=p.ip_tolerance, regularization=p.regularization),
        )


def _drone_list(drones: np.ndarray) -> str:
    names = ", ".join(drone_name(d) for d in drones[:8])
    return names + (" ..." if len(drones) > 8 else "")


def time_limit_error(cluster: Cluster, it: Iterate, iterations: int, limit_s: float) -> SolverError:
    """The planning time limit was reached: name the drones, what was reached, what to change."""
    _, worst = violation(cluster, it.positions_m)
    reached = (
        f"still {worst:.3f} m short of the required clearance"
        if worst > 0.0
        else "clear, but not yet converged"
    )
    return SolverError(
        f"the planning time limit ({limit_s:.1f} s) was reached for drones "
        f"{_drone_list(cluster.drones)} after {iterations} SCP iterations: {reached}",
        status="TimeLimit",
        iterations=iterations,
        hint="raise --time-limit or planner.transition_time_limit_s, lengthen the transition, "
        "or increase formation spacing",
    )


def solve_cluster(
    cluster: Cluster,
    initial: Iterate,
    options: SCPOptions,
    *,
    strict: bool = True,
    deadline_s: float | None = None,
    time_limit_s: float | None = None,
    backend: QPBackend | None = None,
) -> ClusterResult:
    """SCP with a trust region accepted or shrunk on actual versus predicted merit decrease.

    strict=False returns the best iterate even when it is not clear yet (a cluster planned
    over a time window: the caller re-checks and widens the window). deadline_s is a
    time.time() by which to stop (checked before every QP, and handed to the solver as its
    own limit); past it, a SolverError with status "TimeLimit" names the drones and the
    clearance still missing; time_limit_s is only quoted in that message."""
    trust_radius_m, trust_min_m, trust_max_m = (
        options.trust_radius_m,
        options.trust_min_m,
        options.trust_max_m,
    )
    tolerance, slack_penalty = options.tolerance, options.slack_penalty
    limit_s = time_limit_s if time_limit_s is not None else float("inf")
    it = initial
    total, _ = violation(cluster, it.positions_m)
    merit = weighted_cost(cluster, it) + slack_penalty * total
    result = ClusterResult(cluster.drones, it, cost=[merit], objective=[weighted_cost(cluster, it)])
    radius = trust_radius_m
    radius_rows = cluster.margins.separation_m + cluster.margins.neighbour_m
    last_error: SolverError | None = None
    empty = np.zeros(it.positions_m.shape[:2], dtype=bool)
    active = LimitMask(
        empty, empty, empty, empty, np.zeros(it.accelerations_mps2.shape[:2], dtype=bool)
    )
    timed_out = False
    for _ in range(options.max_iterations):
        if deadline_s is not None and time.time() >= deadline_s:
            timed_out = True
            break
        rows = find_rows(cluster, it.positions_m, radius_rows)
        t0 = time.perf_counter()
        solved = None
        build_s = solve_s = 0.0
        ip_iters = 0
        active = active | limits_reached(cluster, it, NEAR_LIMIT_SHARE, radius)
        for _active in range(MAX_ACTIVE_SET_ROUNDS):
            problem, lay = build_subproblem(cluster, it, rows, radius, slack_penalty, active)
            build_s += time.perf_counter() - t0
            solver = options.solver
            if deadline_s is not None:
                left = deadline_s - time.time()
                if left <= 0.0:
                    timed_out = True
                    break
                solver = replace(solver, time_limit_s=min(solver.time_limit_s, left))
            try:
                sol = solve(problem, solver, pack(it, lay), backend)
            except SolverError as exc:
                timed_out = deadline_s is not None and time.time() >= deadline_s
                last_error = exc
                solved = None
                break
            solve_s += sol.solve_s
            build_s += sol.build_s
            ip_iters += sol.iterations
            candidate, slacks = unpack(sol.x, lay)
            candidate = exact_from_accelerations(
                cluster.start_m,
                cluster.goal_m,
                candidate.accelerations_mps2,
                cluster.dt_s,
                *cluster.end_velocities(),
            )
            solved = (candidate, slacks, sol)
            # Pairs or limits that were not in the subproblem may have come close: add them,
            # and solve again if any is actually broken.
            grown = rows.merged(
                find_rows(cluster, candidate.positions_m, cluster.margins.separation_m)
            )
            broken = limits_reached(cluster, candidate, 1.0 + 1e-9, 0.0)
            near = limits_reached(cluster, candidate, NEAR_LIMIT_SHARE, 0.0)
            missing_limit = any(
                (b & ~a).any() for b, a in zip(broken.parts(), active.parts(), strict=True)
            )
            active = active | near | broken
            if grown.slack_count == rows.slack_count and not missing_limit:
                break
            rows = grown
            t0 = time.perf_counter()
        if timed_out:
            break
        if solved is None:
            radius *= 0.5
            result.rejected += 1
            if radius < trust_min_m:
                break
            continue
        candidate, slacks, sol = solved
        new_total, _ = violation(cluster, candidate.positions_m)
        new_cost = weighted_cost(cluster, candidate)
        new_merit = new_cost + slack_penalty * new_total
        predicted = merit - (new_cost + slack_penalty * float(np.clip(slacks, 0, None).sum()))
        actual = merit - new_merit
        small = tolerance * max(1.0, abs(merit))
        if actual < 0.0 or (predicted > small and actual / predicted < 0.1):
            radius *= 0.5
            result.rejected += 1
            if radius < trust_min_m or (total == 0.0 and predicted <= small):
                break
            continue
        step = float(np.abs(candidate.positions_m - it.positions_m).max())
        it, merit, total = candidate, new_merit, new_total
        result.cost.append(merit)
        result.objective.append(new_cost)
        result.solve_s.append(solve_s)
        result.build_s.append(build_s)
        result.ip_iterations.append(ip_iters)
        result.trust_radius_m.append(radius)
        result.status.append(sol.status)
        result.rows.append(rows.slack_count)
        if new_total == 0.0 and actual <= small:
            result.converged = True
            break
        if step >= 0.9 * radius:
            radius = min(2.0 * radius, trust_max_m)
    result.iterate = it
    final_total, worst = violation(cluster, it.positions_m)
    if timed_out and final_total > 0.0 and strict:
        # The best iterate so far is returned when it is clear (the verifier checks it).
        raise time_limit_error(cluster, it, len(result.cost) - 1, limit_s)
    if final_total > 0.0 and strict:
        if last_error is not None and len(result.cost) == 1:
            raise last_error
        raise InfeasibleError(
            f"the planner could not separate drones {_drone_list(cluster.drones)}: "
            f"still {worst:.3f} m short of the required clearance "
            f"after {len(result.cost) - 1} SCP iterations",
            hint="lengthen the transition, increase formation spacing, or move the no-fly zone",
        )
    return result
