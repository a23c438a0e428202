"""Model-predictive re-planning with SCP: every control period, re-plan the next seconds of the
drones that need it from their measured states (numpy, scipy and the planner's QP adapter).

Per control instant t (one real-time iteration of sequential convex programming, warm-started
from the previous solution shifted by one period):

1. Prediction of every drone over the horizon: its previous MPC solution, or (a drone that
   tracks) its measured position carried along the plan's displacement.
2. Selection: drones whose predicted paths come within `select_margin_m` of the safety
   distance of another's, or whose tracking error exceeds `tracking_threshold_m`, are
   re-planned; they are grouped into clusters (connected components of near pairs), largest
   first. The rest keep the autopilot-like `track` controller.
3. Per cluster, one convex subproblem: the multicopter model of `showc.vehicle` linearized
   about the warm start (successive linearization, x(k+1) = A_k x(k) + B_k u(k) + c_k) with
   the disturbance estimate d̂ of each drone as its additive term; the command kept inside the
   thrust-magnitude, tilt and minimum-thrust limits (second-order cones); horizontal speed
   (cone) and climb/descent limits; separation from the other drones' predictions as the
   offline planner's inner half-spaces n·(p_i - p_j) >= d + margin with n from the warm start;
   no-fly zones and the fence likewise; a position trust region around the warm start; L1
   slacks on separation and zone rows so an infeasible start still gives a solution (and the
   slack says by how much). Cost: position and velocity tracking of the compiled plan, command
   effort about the plan's acceleration.
4. A cluster's QP that fails (solver status other than Solved) falls back to brake and hold:
   its drones brake to rest where they are and hold that point (`Fallback`). Never an
   exception in the loop.

The disturbance observer compares each measured velocity with the model's one-period
prediction from the previous measurement and command and moves d̂ by `observer_gain` of the
difference (as an acceleration): a constant wind is learned as the drag it causes.

Frames and units: show frame (metres, z up), seconds.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from showc import vehicle as vm
from showc.errors import SolverError
from showc.plan.qp import ConicProblem, SolverSettings, solve
from showc.show.model import CylinderZone, Fence
from showc.simulate import TrackController, TrackGains, planned_state
from showc.trajectory import ShowTrajectory

_UP = np.array([0.0, 0.0, 1.0])
_SWEEP = np.array([1.0, 0.5 * (1 + 5**0.5), 2**0.5])  # an axis no formation lines up with


@dataclass(frozen=True)
class MPCOptions:
    horizon_s: float = 2.0
    step_s: float = 0.1  # prediction step
    # Move blocking: the first `single_steps` commands are free, later ones are held over
    # `block_steps` prediction steps each (fewer variables far ahead, where less is known).
    single_steps: int = 5
    block_steps: int = 3
    select_margin_m: float = 0.5  # predicted distance below safety + this: re-plan both
    tracking_threshold_m: float = 0.05  # tracking error above this: re-plan
    stay_s: float = 1.0  # a drone stays in MPC this long after it last needed it
    replan_all: bool = False  # every drone in MPC (one cluster per connected component)
    row_margin_m: float = 1.5  # separation/zone rows for predicted distances below d + this
    safety_margin_m: float = 0.0  # kept above the safety distance at the prediction steps
    trust_radius_m: float = 2.0
    position_weight: float = 1.0
    velocity_weight: float = 0.1
    command_weight: float = 0.002
    slack_weight: float = 1e4
    observer_gain: float = 0.3
    max_qp_drones: int = 24  # drones of one QP: small clusters packed, large ones split
    limit_share: float = 0.98  # of the fleet's speed limits, as the cones' bounds
    active_share: float = 0.6  # limit rows where the linearization point is past this share
    solver_tolerance: float = 1e-4
    # Generous: in simulation a late re-plan is counted as a deadline miss and still used, so
    # results do not depend on the machine's load; in flight set it to the control period.
    solver_time_limit_s: float = 5.0
    gains: TrackGains = field(default_factory=TrackGains)

    @property
    def steps(self) -> int:
        return max(2, round(self.horizon_s / self.step_s))

    def expansion(self) -> np.ndarray:
        """E (3H, 3B): the commands of every step from the blocked decision variables."""
        starts = list(range(min(self.single_steps, self.steps)))
        starts += list(range(len(starts), self.steps, max(1, self.block_steps)))
        expand = np.zeros((3 * self.steps, 3 * len(starts)))
        for k in range(self.steps):
            b = int(np.searchsorted(starts, k, side="right")) - 1
            expand[3 * k : 3 * k + 3, 3 * b : 3 * b + 3] = np.eye(3)
        return expand


@dataclass(frozen=True)
class FleetLimits:
    """The fleet's limits as the MPC needs them (from the compiled show's limits)."""

    max_speed_xy_mps: float
    max_speed_up_mps: float
    max_speed_down_mps: float
    max_accel_mps2: float  # horizontal


@dataclass
class MPCStats:
    """What the controller did, per control instant."""

    replan_s: list[float] = field(default_factory=list)  # wall time of each MPC instant
    replanned: list[int] = field(default_factory=list)  # drones in MPC at each instant
    clusters: list[int] = field(default_factory=list)
    qp_iterations: list[int] = field(default_factory=list)
    fallbacks: int = 0  # cluster QPs that failed and braked
    max_slack_m: float = 0.0  # largest separation/zone slack used


class DisturbanceObserver:
    """d̂ (n, 3): the additive acceleration that explains measured vs predicted velocity."""

    def __init__(self, n_drones: int, params: vm.VehicleParams, gain: float) -> None:
        self.params = params
        self.gain = gain
        self.estimate_mps2 = np.zeros((n_drones, 3))
        self._last: tuple[np.ndarray, np.ndarray, float] | None = None

    def update(self, states: np.ndarray) -> np.ndarray:
        if self._last is not None:
            x_prev, u_prev, dt = self._last
            predicted = vm.step(self.params, x_prev, u_prev, dt, None, self.estimate_mps2)
            error = states[:, 3:6] - predicted[:, 3:6]
            self.estimate_mps2 = self.estimate_mps2 + self.gain * error / dt
        return self.estimate_mps2

    def applied(self, states: np.ndarray, commands: np.ndarray, dt_s: float) -> None:
        self._last = (states.copy(), commands.copy(), dt_s)

    def forget(self) -> None:
        """The next update only records: its state is too far from the last one to compare
        (a live loop that came late; one command held over that time predicts nothing)."""
        self._last = None


@dataclass(frozen=True)
class DronePlan:
    """One drone's MPC solution: states (H+1, 9) at t_s + k step_s, commands (H, 3) held over
    each step (show frame)."""

    t_s: float
    step_s: float
    states: np.ndarray
    commands: np.ndarray


@dataclass
class _Warm:
    states: np.ndarray  # (H+1, 9)
    commands: np.ndarray  # (H, 3)
    t_s: float


@dataclass(frozen=True)
class _Linearization:
    """A cluster's subproblem data: x = x_bar + g (w - w_bar), u = expand @ w."""

    x_bar: np.ndarray  # (m, H+1, 9) the warm start flown from the measured states
    u_bar: np.ndarray  # (m, H, 3) its commands
    g: np.ndarray  # (m, H+1, 9, W) sensitivity of the states to the decision variables
    w_bar: np.ndarray  # (m, W) the warm start's decision variables
    expand: np.ndarray  # (3H, W)

    @property
    def width(self) -> int:
        return int(self.expand.shape[1])


class MPCController:
    """The `mpc` controller: command(t_s, states, period_s) -> commands (n, 3)."""

    def __init__(
        self,
        trajectory: ShowTrajectory,
        params: vm.VehicleParams,
        limits: FleetLimits,
        safety_distance_m: float,
        zones: tuple[CylinderZone, ...],
        fence: Fence | None,
        options: MPCOptions | None = None,
    ) -> None:
        self.trajectory = trajectory
        self.params = params
        self.limits = limits
        self.safety_m = safety_distance_m
        self.zones = zones
        self.fence = fence
        self.options = options or MPCOptions()
        n = trajectory.n_drones
        self.track = TrackController(n, self.options.gains)
        self.observer = DisturbanceObserver(n, params, self.options.observer_gain)
        self.stats = MPCStats()
        self._warm: dict[int, _Warm] = {}
        self._hold: dict[int, np.ndarray] = {}  # drones braking to a held point
        self._needed_at = np.full(n, -np.inf)  # when each drone last needed re-planning
        self._trees: list[cKDTree] = []  # this instant's predictions, one tree per step

    # --- the loop's interface ---------------------------------------------------------------

    def command(self, t_s: float, states: np.ndarray, period_s: float) -> np.ndarray:
        started = time.perf_counter()
        disturbance = self.observer.update(states)
        commands = self.track.command(states, planned_state(self.trajectory, t_s), period_s)
        horizon = self._reference(t_s)
        predicted = self._predictions(t_s, states, horizon)
        self._trees = [cKDTree(predicted[:, k]) for k in range(predicted.shape[1])]
        clusters = self._clusters(t_s, states, predicted, horizon)
        replanned = sum(len(c) for c in clusters)
        for batch in self._batches(clusters, states):
            try:
                solution = self._solve_cluster(batch, t_s, states, predicted, horizon, disturbance)
            except SolverError:
                self.stats.fallbacks += 1
                for drone in batch:
                    self._warm.pop(drone, None)
                    self._hold.setdefault(drone, states[drone, 0:3].copy())
                continue
            for drone, (x_pred, u_pred) in solution.items():
                self._hold.pop(drone, None)  # a held drone that re-plans again flies on
                self._warm[drone] = _Warm(x_pred, u_pred, t_s)
                predicted[drone] = x_pred[:, 0:3]  # later clusters see the new plan
                commands[drone] = u_pred[0]
        in_mpc = {d for c in clusters for d in c}
        for drone in list(self._warm):
            if drone not in in_mpc:
                del self._warm[drone]
                # bumpless hand-back: the autopilot's integrator starts by cancelling the wind learned
                self.track.integral[drone] = np.clip(
                    -disturbance[drone],
                    -self.options.gains.integral_limit_mps2,
                    self.options.gains.integral_limit_mps2,
                )
        for drone, point in self._hold.items():
            commands[drone] = self._brake(states[drone], point)
        self.observer.applied(states, commands, period_s)
        self.stats.replan_s.append(time.perf_counter() - started)
        self.stats.replanned.append(replanned)
        self.stats.clusters.append(len(clusters))
        return commands

    def _batches(self, clusters: list[list[int]], states: np.ndarray) -> list[list[int]]:
        """QPs of up to `max_qp_drones`: small clusters packed together (first fit, largest
        first; they stay independent, but one QP costs less than many), a larger cluster split
        into spatially contiguous parts solved in turn, each later part planning against the
        earlier parts' new predictions (priority order), so a QP never grows with the fleet."""
        batches: list[list[int]] = []
        cap = self.options.max_qp_drones
        pieces: list[list[int]] = []
        for cluster in clusters:
            if len(cluster) <= cap:
                pieces.append(cluster)
                continue
            order = np.asarray(cluster)[np.argsort(states[cluster, 0:3] @ _SWEEP)]
            pieces += [order[i : i + cap].tolist() for i in range(0, len(order), cap)]
        for cluster in pieces:
            for batch in batches:
                if len(batch) + len(cluster) <= cap:
                    batch.extend(cluster)
                    break
            else:
                batches.append(list(cluster))
        return batches

    def plan_for(self, drone: int) -> DronePlan | np.ndarray | None:
        """What the last `command` intends for one drone: its MPC solution (a DronePlan), the
        point (3,) it brakes to and holds after a failed re-plan, or None when it tracks the
        compiled plan (for `showc fly --replan`, which streams these to the autopilot)."""
        if drone in self._hold:
            return self._hold[drone].copy()
        warm = self._warm.get(drone)
        if warm is None:
            return None
        return DronePlan(warm.t_s, self.options.step_s, warm.states, warm.commands)

    # --- prediction and selection -----------------------------------------------------------

    def _reference(self, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The plan at the horizon's steps: positions, velocities (n, H+1, 3), accels (n, H, 3)."""
        o = self.options
        times = t_s + o.step_s * np.arange(o.steps + 1)
        refs = [planned_state(self.trajectory, float(t)) for t in times]
        p = np.stack([r[0] for r in refs], axis=1)
        v = np.stack([r[1] for r in refs], axis=1)
        a = np.stack([r[2] for r in refs[:-1]], axis=1)
        return p, v, a

    def _predictions(self, t_s: float, states: np.ndarray, horizon) -> np.ndarray:
        """(n, H+1, 3) where each drone is expected along the horizon."""
        p_ref = horizon[0]
        predicted = states[:, None, 0:3] + (p_ref - p_ref[:, :1])
        for drone, warm in self._warm.items():
            shift = round((t_s - warm.t_s) / self.options.step_s)
            path = warm.states[min(shift, len(warm.states) - 1) :, 0:3]
            path = np.concatenate([path, np.repeat(path[-1:], len(p_ref[0]) - len(path), 0)])
            predicted[drone] = path - path[0] + states[drone, 0:3]
        for drone, point in self._hold.items():
            predicted[drone] = point
        return predicted

    def _clusters(
        self, t_s: float, states: np.ndarray, predicted: np.ndarray, horizon
    ) -> list[list[int]]:
        o = self.options
        n = len(states)
        near = self._near_pairs(self._trees, self.safety_m + o.select_margin_m)
        error = np.linalg.norm(states[:, 0:3] - horizon[0][:, 0], axis=1)
        needed = error > o.tracking_threshold_m
        if len(near):
            needed[near.ravel()] = True
        self._needed_at[needed] = t_s
        selected = self._needed_at >= t_s - o.stay_s  # needed now or within stay_s
        if o.replan_all:
            selected[:] = True
        if not selected.any():
            return []
        keep = near[selected[near[:, 0]] & selected[near[:, 1]]] if len(near) else near
        graph = sp.coo_matrix(
            (np.ones(len(keep)), (keep[:, 0], keep[:, 1])) if len(keep) else ([], ([], [])),
            shape=(n, n),
        )
        _, labels = connected_components(graph, directed=False)
        groups: dict[int, list[int]] = {}
        for index in np.flatnonzero(selected):
            groups.setdefault(int(labels[index]), []).append(int(index))
        return sorted(groups.values(), key=len, reverse=True)

    @staticmethod
    def _near_pairs(trees: list[cKDTree], radius_m: float) -> np.ndarray:
        """Pairs (m, 2), i < j, closer than radius_m at any horizon step (one tree a step)."""
        found = [tree.query_pairs(radius_m, output_type="ndarray") for tree in trees]
        return np.unique(np.concatenate(found).reshape(-1, 2), axis=0)

    def _brake(self, state: np.ndarray, point: np.ndarray) -> np.ndarray:
        """Brake and hold: to rest at `point` (position and velocity feedback only)."""
        g = self.options.gains
        v_cmd = g.position_xy_per_s * (point - state[0:3])
        return g.velocity_xy_per_s * (v_cmd - state[3:6])

    # --- one cluster's subproblem -----------------------------------------------------------

    def _warm_commands(self, drone: int, t_s: float, horizon) -> np.ndarray:
        """ū (H, 3): the previous solution's commands at this horizon's steps (its last one
        repeated), or the plan's accelerations with the disturbance estimate cancelled."""
        o = self.options
        warm = self._warm.get(drone)
        if warm is None:
            return horizon[2][drone] - self.observer.estimate_mps2[drone]
        times = t_s + o.step_s * np.arange(o.steps)
        j = np.clip(np.floor((times - warm.t_s) / o.step_s + 1e-9).astype(int), 0, o.steps - 1)
        return warm.commands[j].copy()

    def _solve_cluster(
        self,
        cluster: list[int],
        t_s: float,
        states: np.ndarray,
        predicted: np.ndarray,
        horizon,
        disturbance: np.ndarray,
    ) -> dict[int, tuple[np.ndarray, np.ndarray]]:
        """One condensed QP over the commands of the cluster's drones (module docstring)."""
        o = self.options
        steps, h = o.steps, o.step_s
        m = len(cluster)
        expand = o.expansion()
        warm = np.stack([self._warm_commands(d, t_s, horizon) for d in cluster])  # (m, H, 3)
        # the blocked warm start: each block takes its first step's command
        first = np.argmax(expand != 0, axis=0)[::3] // 3
        w_bar = warm[:, first].reshape(m, -1)
        u_bar = (w_bar @ expand.T).reshape(m, steps, 3)
        d_hat = disturbance[cluster]
        # The linearization point: the warm-start commands flown from the measured states.
        x_bar, a_k, b_k = vm.rollout_linearized(
            self.params, states[cluster], u_bar, h, d_hat, saturated=False
        )
        # x_k = x_bar_k + G_k (u - u_bar): G (m, H+1, 9, 3H) by the recursion G_{k+1} = A_k G_k
        # plus B_k in the columns of u_k; then in the blocked variables, G E.
        g = np.zeros((m, steps + 1, 9, 3 * steps))
        for k in range(steps):
            g[:, k + 1] = a_k[:, k] @ g[:, k]
            g[:, k + 1, :, 3 * k : 3 * k + 3] += b_k[:, k]
        lin = _Linearization(x_bar, u_bar, g @ expand, w_bar, expand)
        near = [(x_bar, u_bar)]
        for _ in range(2):  # a second pass when the solution reaches a row left out
            rows = _Rows(m, lin.width)
            self._cost(rows, lin, horizon, cluster)
            self._limit_rows(rows, lin, near)
            self._separation_rows(rows, cluster, lin, predicted)
            self._zone_and_fence_rows(rows, lin)
            problem = rows.problem(o.slack_weight)
            x0 = np.concatenate([w_bar.ravel(), np.zeros(rows.slacks)])
            solution = solve(
                problem,
                SolverSettings(
                    tolerance=o.solver_tolerance,
                    max_iterations=60,
                    time_limit_s=o.solver_time_limit_s,
                    presolve=False,
                ),
                x0,
            )
            self.stats.qp_iterations.append(solution.iterations)
            w = solution.x[: rows.width].reshape(m, lin.width)
            u = (w @ expand.T).reshape(m, steps, 3)
            x = x_bar + np.einsum("mkij,mj->mki", lin.g, w - w_bar)
            chosen = [self._near_limits(*point) for point in near]
            reached = self._near_limits(x, u)
            left_out = any(
                np.any(reached[i] & ~np.logical_or.reduce([mask[i] for mask in chosen]))
                for i in range(7)
            )
            if not left_out:
                break
            near.append((x, u))
        if rows.slacks:
            self.stats.max_slack_m = max(
                self.stats.max_slack_m, float(solution.x[rows.width :].max())
            )
        return {drone: (x[c], u[c]) for c, drone in enumerate(cluster)}

    def _near_limits(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, ...]:
        """Masks of the steps where states x (m, H+1, 9) and commands u (m, H, 3) pass
        `active_share` of a limit: climb (m, H), descent, horizontal speed, then (m, H) of the
        commands: minimum thrust, thrust magnitude, tilt, horizontal acceleration."""
        share = self.options.active_share
        lim, params = self.limits, self.params
        tan_tilt = math.tan(math.radians(params.max_tilt_deg))
        thrust = u + vm.GRAVITY_MPS2 * _UP
        return (
            x[:, 1:, 5] > share * lim.max_speed_up_mps,
            -x[:, 1:, 5] > share * lim.max_speed_down_mps,
            np.hypot(x[:, 1:, 3], x[:, 1:, 4]) > share * lim.max_speed_xy_mps,
            thrust[..., 2] < params.min_thrust_mps2 / share,
            np.linalg.norm(thrust, axis=-1) > share * params.max_thrust_mps2,
            np.hypot(thrust[..., 0], thrust[..., 1]) > share * tan_tilt * thrust[..., 2],
            np.hypot(u[..., 0], u[..., 1]) > share * lim.max_accel_mps2,
        )

    def _cost(self, rows: _Rows, lin: _Linearization, horizon, cluster) -> None:
        """Tracking of the plan's positions and velocities, commands about its accelerations:
        Σ weight |r_bar + G (w - w_bar)|² per drone, as ½ wᵀ H w + qᵀ w."""
        o = self.options
        p_ref, v_ref, a_ref = (r[cluster] for r in horizon)
        width = lin.width
        for c in range(len(cluster)):
            terms = (
                (
                    lin.g[c, 1:, 0:3].reshape(-1, width),
                    (lin.x_bar[c, 1:, 0:3] - p_ref[c, 1:]).ravel(),
                    o.position_weight,
                ),
                (
                    lin.g[c, 1:, 3:6].reshape(-1, width),
                    (lin.x_bar[c, 1:, 3:6] - v_ref[c, 1:]).ravel(),
                    o.velocity_weight,
                ),
                (lin.expand, (lin.u_bar[c] - a_ref[c]).ravel(), o.command_weight),
            )
            hessian = sum(2 * weight * jac.T @ jac for jac, _, weight in terms)
            gradient = sum(2 * weight * jac.T @ residual for jac, residual, weight in terms)
            rows.cost(c, hessian, gradient - hessian @ lin.w_bar[c])

    def _limit_rows(self, rows: _Rows, lin: _Linearization, near) -> None:
        """Trust region, climb/descent and horizontal speed (softened by one slack per drone:
        a drone measured above a limit cannot be back under it at once), and the thrust
        magnitude, tilt and minimum-thrust cones on the commands."""
        o = self.options
        lim = self.limits
        x_bar, g = lin.x_bar, lin.g
        m, steps = lin.u_bar.shape[0], lin.u_bar.shape[1]
        width = lin.width
        tan_tilt = math.tan(math.radians(self.params.max_tilt_deg))
        units = lin.expand.reshape(steps, 3, width)  # u_k = units[k] @ w
        block_of_step = np.argmax(units[:, 0] != 0, axis=1) // 3
        trust_steps = 1 + np.flatnonzero(np.diff(np.append(block_of_step, -1)) != 0)
        zeros = np.zeros((steps, 1, width))
        # the rows are chosen where any of the points `near` [(x, u), ...] comes near a limit
        masks = [self._near_limits(x, u) for x, u in near]
        up, down, fast, low, strong, tilted, accelerating = (
            np.logical_or.reduce([mask[i] for mask in masks]) for i in range(7)
        )
        for c in range(m):
            ub = lin.w_bar[c]
            slack = rows.new_slack()
            # Rows only where the warm start comes near them (active sets, as offline); the
            # loop in `_solve_cluster` adds any that the solution then breaks.
            # the trust region at the last step of every command block: positions in between
            # move with the same decision variables
            gp = g[c, trust_steps, 0:3].reshape(-1, width)
            if math.isfinite(o.trust_radius_m):
                rows.at_most(
                    c,
                    np.vstack([gp, -gp]),
                    np.concatenate([gp @ ub, -gp @ ub]) + o.trust_radius_m,
                )
            gz = g[c, 1:, 5]
            vz = x_bar[c, 1:, 5] - gz @ ub  # v_z = vz + gz u
            rows.at_most(
                c,
                np.vstack([gz[up[c]], -gz[down[c]]]),
                np.concatenate(
                    [
                        lim.max_speed_up_mps * o.limit_share - vz[up[c]],
                        lim.max_speed_down_mps * o.limit_share + vz[down[c]],
                    ]
                ),
                slack,
            )
            gxy = g[c, 1:, 3:5]
            vxy = x_bar[c, 1:, 3:5] - gxy @ ub
            speed_rhs = np.concatenate(
                [np.full((steps, 1), lim.max_speed_xy_mps * o.limit_share), vxy], 1
            )
            rows.cones(c, np.concatenate([zeros, -gxy], axis=1)[fast[c]], speed_rhs[fast[c]], slack)
            rows.at_most(
                c,
                -units[low[c], 2],
                np.full(int(low[c].sum()), vm.GRAVITY_MPS2 - self.params.min_thrust_mps2),
            )
            thrust_rhs = np.tile(
                [self.params.max_thrust_mps2, 0.0, 0.0, vm.GRAVITY_MPS2], (int(strong[c].sum()), 1)
            )
            rows.cones(c, np.concatenate([zeros, -units], axis=1)[strong[c]], thrust_rhs)
            tilt_rhs = np.tile([tan_tilt * vm.GRAVITY_MPS2, 0.0, 0.0], (int(tilted[c].sum()), 1))
            rows.cones(
                c,
                np.concatenate([-tan_tilt * units[:, 2:3], -units[:, 0:2]], axis=1)[tilted[c]],
                tilt_rhs,
            )
            accel_rhs = np.tile([lim.max_accel_mps2, 0.0, 0.0], (int(accelerating[c].sum()), 1))
            rows.cones(
                c, np.concatenate([zeros, -units[:, 0:2]], axis=1)[accelerating[c]], accel_rhs
            )

    def _separation_rows(self, rows: _Rows, cluster, lin: _Linearization, predicted) -> None:
        """n·(p_i - p_j) + s >= D at every step for pairs predicted closer than D + margin."""
        o = self.options
        # Between two prediction steps a pair's relative path dips at most |Δa| h²/8 below
        # its chord's ends (the offline planner's inner approximation); |Δa| <= 2 a_max, the
        # commands being kept within the fleet's acceleration limit.
        a_max = self.limits.max_accel_mps2
        required = self.safety_m + o.safety_margin_m + a_max * o.step_s**2 / 4
        index = np.full(len(predicted), -1)
        index[cluster] = np.arange(len(cluster))
        positions = predicted.copy()
        positions[cluster] = lin.x_bar[:, :, 0:3]
        radius = required + o.row_margin_m
        for k in range(1, lin.u_bar.shape[1] + 1):
            # candidates from this instant's tree of the predictions (built once for every
            # QP), widened by how far a new plan may be from them; then the exact distances
            near = cKDTree(positions[cluster, k]).query_ball_tree(
                self._trees[k], radius + o.trust_radius_m
            )
            i = np.repeat(np.asarray(cluster), [len(n) for n in near])
            j = np.fromiter((x for n in near for x in n), dtype=int, count=len(i))
            keep = (i != j) & ~((index[j] >= 0) & (index[j] < index[i]))
            i, j = i[keep], j[keep]
            close = np.linalg.norm(positions[i, k] - positions[j, k], axis=1) < radius
            pairs = np.column_stack([i[close], j[close]])
            if len(pairs) == 0:
                continue
            i, j = pairs[:, 0], pairs[:, 1]
            gap = positions[i, k] - positions[j, k]
            distance = np.linalg.norm(gap, axis=1)
            normal = np.where(
                distance[:, None] > 1e-9, gap / np.maximum(distance, 1e-9)[:, None], [1, 0, 0]
            )
            ci, cj = index[i], index[j]
            # -n·p_i + n·p_j - s <= -D with p = p_bar + G (w - w_bar) for cluster drones
            gi = np.einsum("pa,paw->pw", normal, lin.g[ci, k, 0:3])
            rhs = (
                -required
                + np.einsum("pa,pa->p", normal, positions[i, k] - positions[j, k])
                - np.einsum("pw,pw->p", gi, lin.w_bar[ci])
            )
            inside = cj >= 0
            gj = np.zeros_like(gi)
            gj[inside] = np.einsum("pa,paw->pw", normal[inside], lin.g[cj[inside], k, 0:3])
            rhs[inside] += np.einsum("pw,pw->p", gj[inside], lin.w_bar[cj[inside]])
            slacks = np.array([rows.drone_slack(int(c)) for c in ci])
            rows.at_most_pairs(ci, -gi, cj, gj, rhs, slacks)

    def _zone_and_fence_rows(self, rows: _Rows, lin: _Linearization) -> None:
        """No-fly zones as n·(p_xy - c) + s >= r + dip (n from the warm start) and the fence's
        edges and ceiling, each only where the warm start comes within reach of it."""
        o = self.options
        reach = o.row_margin_m + o.trust_radius_m
        # a drone's path leaves its chord by at most a_max h²/8 between two steps
        dip = self.limits.max_accel_mps2 * o.step_s**2 / 8
        width = lin.width
        for c in range(lin.u_bar.shape[0]):
            ub = lin.w_bar[c]
            p = lin.x_bar[c, 1:, 0:3]  # (H, 3) steps 1..H
            g_xy = lin.g[c, 1:, 0:2]  # (H, 2, W)
            for zone in self.zones:
                gap = p[:, :2] - zone.center_xy_m
                distance = np.linalg.norm(gap, axis=1)
                near = (
                    (p[:, 2] <= zone.z_max_m + self.safety_m)
                    & (p[:, 2] >= zone.z_min_m - self.safety_m)
                    & (distance - zone.radius_m <= reach)
                )
                if not near.any():
                    continue
                normal = gap[near] / np.maximum(distance[near], 1e-9)[:, None]
                gn = np.einsum("ka,kaw->kw", normal, g_xy[near])
                rhs = distance[near] - gn @ ub - (zone.radius_m + o.safety_margin_m + dip)
                rows.at_most(c, -gn, rhs, rows.drone_slack(c))
            fence = self.fence
            if fence is None:
                continue
            if len(fence.offsets_m):
                inside = fence.offsets_m[None, :] - p[:, :2] @ fence.normals_xy.T  # (H, E)
                k, e = np.nonzero(inside <= reach)
                if len(k):
                    gf = np.einsum("ka,kaw->kw", fence.normals_xy[e], g_xy[k])
                    rows.at_most(
                        c,
                        gf,
                        fence.offsets_m[e]
                        - dip
                        - np.einsum("ka,ka->k", fence.normals_xy[e], p[k, :2])
                        + gf @ ub,
                    )
            if math.isfinite(fence.ceiling_m):
                k = np.flatnonzero(fence.ceiling_m - p[:, 2] <= reach)
                if len(k):
                    gz = lin.g[c, 1 + k, 2].reshape(len(k), width)
                    rows.at_most(c, gz, fence.ceiling_m - dip - p[k, 2] + gz @ ub)


class _Rows:
    """The condensed QP over z = (u of drone 0, ..., u of drone m-1, slacks): cost blocks per
    drone, rows G z <= h (nonnegative cone) and second-order cones s = b - A z, kept as dense
    blocks per drone and assembled once."""

    def __init__(self, drones: int, per_drone: int) -> None:
        self.drones, self.per_drone = drones, per_drone
        self.width = drones * per_drone
        self.slacks = 0
        self._hessians: list[np.ndarray] = []
        self._gradients: list[np.ndarray] = []
        # (drone, matrix (r, per_drone), rhs (r,), slack column per row or -1)
        self._single: list[tuple[int, np.ndarray, np.ndarray, np.ndarray]] = []
        # (drone a (r,), rows (r, per_drone), drone b or -1 (r,), rows (r, per_drone), rhs, slacks)
        self._pairs: list[tuple[np.ndarray, ...]] = []
        # (drone, matrix (count, size, per_drone), rhs (count, size), slack in s[0] or -1)
        self._cones: list[tuple[int, np.ndarray, np.ndarray, int]] = []
        self._drone_slacks: dict[int, int] = {}

    def new_slack(self) -> int:
        self.slacks += 1
        return self.width + self.slacks - 1

    def drone_slack(self, drone: int) -> int:
        """The one slack (m) of all separation and zone rows of a drone."""
        if drone not in self._drone_slacks:
            self._drone_slacks[drone] = self.new_slack()
        return self._drone_slacks[drone]

    def cost(self, drone: int, hessian: np.ndarray, gradient: np.ndarray) -> None:
        self._hessians.append(hessian)
        self._gradients.append(gradient)

    def at_most(self, drone: int, matrix: np.ndarray, rhs, slack: int | None = None) -> None:
        """matrix (r, per_drone) · u_drone (- slack) <= rhs (r,)."""
        matrix = np.atleast_2d(matrix)
        if matrix.size == 0:
            return
        slacks = np.full(len(matrix), -1 if slack is None else slack)
        self._single.append((drone, matrix, np.atleast_1d(np.asarray(rhs, dtype=float)), slacks))

    def at_most_pairs(self, a, rows_a, b, rows_b, rhs, slacks) -> None:
        """rows_a[r] · u_a[r] + rows_b[r] · u_b[r] - slack[r] <= rhs[r]; b[r] = -1: no u_b."""
        self._pairs.append((a, rows_a, b, rows_b, rhs, slacks))

    def cones(
        self, drone: int, matrix: np.ndarray, rhs: np.ndarray, slack_in_first: int | None = None
    ) -> None:
        """For each i, s = rhs[i] - matrix[i] · u_drone in a second-order cone (+ slack in s[0])."""
        if len(rhs) == 0:
            return
        self._cones.append((drone, matrix, rhs, -1 if slack_in_first is None else slack_in_first))

    def problem(self, slack_weight: float) -> ConicProblem:
        width = self.width + self.slacks
        hessian = sp.block_diag(
            [*self._hessians, sp.csc_matrix((self.slacks, self.slacks))], format="csc"
        )
        q = np.concatenate([*self._gradients, np.full(self.slacks, slack_weight)])
        rows_i: list[np.ndarray] = []
        cols_i: list[np.ndarray] = []
        vals_i: list[np.ndarray] = []
        rhs: list[np.ndarray] = []
        count = 0

        def dense(drone: int, matrix: np.ndarray, first_row: int) -> None:
            r, c = np.nonzero(matrix)
            rows_i.append(first_row + r)
            cols_i.append(drone * self.per_drone + c)
            vals_i.append(matrix[r, c])

        def slack_entries(row_ids: np.ndarray, slack_cols: np.ndarray) -> None:
            has = slack_cols >= 0
            rows_i.append(row_ids[has])
            cols_i.append(slack_cols[has])
            vals_i.append(np.full(int(has.sum()), -1.0))

        for drone, matrix, b, slacks in self._single:
            dense(drone, matrix, count)
            slack_entries(count + np.arange(len(b)), slacks)
            rhs.append(b)
            count += len(b)
        for a, rows_a, b_drone, rows_b, values, slacks in self._pairs:
            ids = count + np.arange(len(values))
            per = self.per_drone
            rows_i.append(np.repeat(ids, per))
            cols_i.append((a[:, None] * per + np.arange(per)).ravel())
            vals_i.append(rows_a.ravel())
            both = b_drone >= 0
            rows_i.append(np.repeat(ids[both], per))
            cols_i.append((b_drone[both, None] * per + np.arange(per)).ravel())
            vals_i.append(rows_b[both].ravel())
            slack_entries(ids, slacks)
            rhs.append(values)
            count += len(values)
        slack_ids = self.width + np.arange(self.slacks)  # slacks >= 0
        rows_i.append(count + np.arange(self.slacks))
        cols_i.append(slack_ids)
        vals_i.append(np.full(self.slacks, -1.0))
        rhs.append(np.zeros(self.slacks))
        count += self.slacks
        nonneg = count
        soc_sizes: list[int] = []
        for drone, matrix, b, slack in self._cones:
            number, size = b.shape
            dense(drone, matrix.reshape(number * size, -1), count)
            if slack >= 0:
                slack_entries(count + size * np.arange(number), np.full(number, slack))
            rhs.append(b.ravel())
            soc_sizes += [size] * number
            count += number * size
        a_matrix = sp.csc_matrix(
            (np.concatenate(vals_i), (np.concatenate(rows_i), np.concatenate(cols_i))),
            shape=(count, width),
        )
        return ConicProblem(hessian, q, a_matrix, np.concatenate(rhs), 0, nonneg, tuple(soc_sizes))
