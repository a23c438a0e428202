"""Model-predictive re-planning with SCP: every control period, re-plan the next seconds of the
drones that need it from their measured states (numpy, scipy and the planner's QP adapter).

Per control instant t (one real-time iteration of sequential convex programming, warm-started
from the previous solution shifted by one period):

1. Prediction of every drone over the horizon: its previous MPC solution, or (a drone that
   tracks) its measured position carried along the plan's displacement.
2. Selection: drones whose predicted paths come within `select_margin_m` of the safety
   distance of another's (and closer than the plan has them: a pair that the compiled plan
   holds at the safety distance and that follows it needs no re-plan, the plan is proven),
   or likewise near a no-fly zone or the fence, or whose tracking error exceeds
   `tracking_threshold_m`, are re-planned; they are grouped into clusters (connected
   components of near pairs), largest first, packed into QPs of at most `max_qp_drones`
   (a larger cluster split, its parts solved in priority order). The rest keep the
   autopilot-like `track` controller, with no QP.
3. Per QP, one condensed convex subproblem over move-blocked commands: the multicopter model
   of `showc.vehicle` flown from the measured states with the warm-start commands (a drone
   new to MPC: the tracking law's) and linearized about that path (successive linearization,
   x(k+1) = A_k x(k) + B_k u(k) + c_k; one Jacobian per `linearization_steps` steps of a
   command block, for every drone of the instant at once) with the disturbance estimate d̂
   of each drone as its additive term; the
   command kept inside the vehicle's thrust-magnitude, tilt and minimum-thrust limits
   (second-order cones) and the fleet's horizontal acceleration limit kept on the
   acceleration flown, command + d̂ - drag (a cone: wind compensation beyond the limit is
   allowed, a manoeuvre is not); horizontal speed (cone) and climb/descent limits; separation from the other drones' predictions as the
   offline planner's inner half-spaces n·(p_i - p_j) >= d + margin with n from the warm start;
   no-fly zones and the fence likewise; a position trust region around the warm start; limit,
   trust-region and separation rows only where the warm start or a first solution comes near
   them (every candidate pair-step without a row is checked in the solution); L1
   slacks on separation and zone rows so an infeasible start still gives a solution (and the
   slack says by how much). Cost: position and velocity tracking of the compiled plan, command
   effort about the command that flies the plan's acceleration in the estimated disturbance.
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
from functools import partial

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from showc import vehicle as vm
from showc.errors import SolverError
from showc.plan.qp import ConicProblem, SolverSettings, solve
from showc.show.model import CylinderZone, Fence, fence_clearance, zone_clearance
from showc.show.schema import Limits
from showc.simulate import TrackController, TrackGains
from showc.trajectory import ShowTrajectory

_UP = np.array([0.0, 0.0, 1.0])
_SWEEP = np.array([1.0, 0.5 * (1 + 5**0.5), 2**0.5])  # an axis no formation lines up with


@dataclass(frozen=True)
class MPCOptions:
    horizon_s: float = 2.0
    step_s: float = 0.1  # prediction step
    # Move blocking: the first `single_steps` commands are free, later ones are held over
    # blocks of `block_steps`, then `block_steps + block_growth_steps`, ... prediction steps
    # (fewer variables far ahead, where less is known). The defaults give 4 blocks over 20
    # steps (1, 3, 7, 9): 12 variables a drone. The separation rows couple neighbours'
    # variables, so the QP's factorization grows faster than its size: on the paper's 16
    # drones under turbulence the Clarabel time fell by a third against 6 blocks
    # (1, 1, 3, 5, 7, 3); the plan is still reproduced within 9 mm in calm air (6 mm).
    single_steps: int = 1
    block_steps: int = 3
    block_growth_steps: int = 4  # each later block this many steps longer than the one before
    linearization_steps: int = 3  # a Jacobian of the model held over at most this many steps
    select_margin_m: float = 0.5  # predicted distance below safety + this: re-plan both,
    select_tolerance_m: float = 0.005  # if it is also this much below the planned distance
    tracking_threshold_m: float = 0.05  # tracking error above this: re-plan
    stay_s: float = 1.0  # a drone stays in MPC this long after it last needed it
    replan_all: bool = False  # every drone in MPC (one cluster per connected component)
    row_margin_m: float = 1.5  # zone/fence rows where the warm start comes within this
    # separation rows for pair-steps whose warm start is closer than the required distance
    # + this; every other candidate pair-step is checked in the solution, and a second pass
    # adds rows where it comes this close (rows couple two drones' variables: they are what
    # the QP's factorization pays for)
    separation_row_margin_m: float = 0.5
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
        length = max(1, self.block_steps)
        step = len(starts)
        while step < self.steps:
            starts.append(step)
            step += length
            length += max(0, self.block_growth_steps)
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
    max_accel_mps2: float  # horizontal, of the acceleration flown (not of the command)

    @classmethod
    def of(cls, limits: Limits) -> FleetLimits:
        """The MPC's limits from a show's."""
        return cls(
            limits.max_speed_xy_mps,
            limits.max_speed_up_mps,
            limits.max_speed_down_mps,
            limits.max_accel_mps2,
        )


@dataclass
class MPCStats:
    """What the controller did, per control instant."""

    replan_s: list[float] = field(default_factory=list)  # wall time of each MPC instant
    replan_cpu_s: list[float] = field(default_factory=list)  # process CPU time of each instant
    replanned: list[int] = field(default_factory=list)  # drones in MPC at each instant
    clusters: list[int] = field(default_factory=list)
    largest_cluster: list[int] = field(default_factory=list)  # drones, at each instant
    qps: list[int] = field(default_factory=list)  # QPs solved at each instant
    qp_drones: list[int] = field(default_factory=list)  # drones of each QP solved
    qp_iterations: list[int] = field(default_factory=list)
    missed_rows: list[list[bool]] = field(default_factory=list)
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
    """Every drone's last MPC solution (the warm start of the next), NaN time: none."""

    states: np.ndarray  # (n, H+1, 9)
    commands: np.ndarray  # (n, H, 3)
    t_s: np.ndarray  # (n,) when it was planned

    def shifted(self, t_s: float, steps: int, step_s: float, nearest: bool) -> np.ndarray:
        """(n, steps) index into each solution of the steps from t_s on (its last repeated):
        from the step nearest t_s, or (not `nearest`) from the step under way at t_s."""
        ahead = np.floor((t_s - self.t_s) / step_s + (0.5 if nearest else 1e-9))
        ahead = np.where(np.isfinite(ahead), ahead, 0).astype(int)
        return np.minimum(ahead[:, None] + np.arange(steps), self.commands.shape[1])


@dataclass(frozen=True)
class _Linearization:
    """Drones' subproblem data: x = x_bar + g (w - w_bar), u = expand @ w."""

    x_bar: np.ndarray  # (m, H+1, 9) the warm start flown from the measured states
    u_bar: np.ndarray  # (m, H, 3) its commands
    g: np.ndarray  # (m, H+1, 9, W) sensitivity of the states to the decision variables
    w_bar: np.ndarray  # (m, W) the warm start's decision variables
    expand: np.ndarray  # (3H, W)
    d_hat: np.ndarray  # (m, 3) the disturbance estimate (m/s²) the path was flown with

    @property
    def width(self) -> int:
        return int(self.expand.shape[1])

    def take(self, rows: slice) -> _Linearization:
        """The same data for a subset of the drones."""
        return _Linearization(
            self.x_bar[rows],
            self.u_bar[rows],
            self.g[rows],
            self.w_bar[rows],
            self.expand,
            self.d_hat[rows],
        )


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
        o = self.options
        n = trajectory.n_drones
        self.track = TrackController(n, o.gains)
        self.observer = DisturbanceObserver(n, params, o.observer_gain)
        self.stats = MPCStats()
        self._warm = _Warm(
            np.zeros((n, o.steps + 1, vm.STATE_SIZE)), np.zeros((n, o.steps, 3)), np.full(n, np.nan)
        )
        self._hold: dict[int, np.ndarray] = {}  # drones braking to a held point
        self._needed_at = np.full(n, -np.inf)  # when each drone last needed re-planning
        # The constant parts of every subproblem: the move blocking and what follows from it.
        self._expand = o.expansion()  # (3H, W)
        self._units = self._expand.reshape(o.steps, 3, -1)  # u_k = units[k] @ w
        self._block_first = np.argmax(self._expand != 0, axis=0)[::3] // 3  # first step a block
        block_of_step = np.argmax(self._units[:, 0] != 0, axis=1) // 3
        self._block_of_step = block_of_step  # (H,)
        # the steps whose Jacobians are taken (each held until the next): every block's first
        # step, and every `linearization_steps` steps within a long block
        first_of_block = np.zeros(o.steps, dtype=bool)
        first_of_block[self._block_first] = True
        since = np.arange(o.steps) - self._block_first[block_of_step]
        self._jacobian_of_step = (
            np.cumsum(first_of_block | (since % max(1, o.linearization_steps) == 0)) - 1
        )  # (H,) which taken Jacobian step k uses
        self._jacobian_steps = np.flatnonzero(np.diff(np.append(-1, self._jacobian_of_step)))
        gains = o.gains
        self._track_kp = np.array([gains.position_xy_per_s] * 2 + [gains.position_z_per_s])
        self._track_kv = np.array([gains.velocity_xy_per_s] * 2 + [gains.velocity_z_per_s])
        # the trust region is checked at the last step of every block: positions in between
        # move with the same decision variables
        self._trust_steps = 1 + np.flatnonzero(np.diff(np.append(block_of_step, -1)) != 0)
        effort = self._expand.T @ self._expand
        self._effort_hessian = 2 * o.command_weight * effort  # (W, W)
        # separation rows: the required distance at the prediction steps (see _separation_rows)
        self._required_m = (
            safety_distance_m + o.safety_margin_m + limits.max_accel_mps2 * o.step_s**2 / 4
        )
        self._candidates = np.zeros((0, 2), dtype=int)  # this instant's pairs within reach

    # --- the loop's interface ---------------------------------------------------------------

    def command(
        self,
        t_s: float,
        states: np.ndarray,
        period_s: float,
        start: np.ndarray | None = None,
    ) -> np.ndarray:
        """Commands (n, 3) for the control instant t_s from the measured states (n, 9).

        `start` (n, 9), default the measured states: the states each drone's re-plan starts
        from. `showc fly --replan` gives the nominal ones (where the solution being streamed
        has each drone now): the autopilot tracks that solution with its own loops, and a
        re-plan that started from the measured state would move its target onto the drone,
        throwing away the autopilot's position error and integrator. The measured states
        still decide the rest: the observer, who needs re-planning (tracking error, predicted
        conflicts) and the predictions of drones outside this instant's QPs."""
        started, started_cpu = time.perf_counter(), time.process_time()
        start = states if start is None else start
        disturbance = self.observer.update(states)
        horizon = self._reference(t_s)
        now = (horizon[0][:, 0], horizon[1][:, 0], horizon[2][:, 0])
        commands = self.track.command(states, now, period_s)
        predicted = self._predictions(t_s, states, horizon)
        clusters = self._clusters(t_s, states, predicted, horizon)
        replanned = sum(len(c) for c in clusters)
        batches = self._batches(clusters, states)
        lin_all = (
            self._linearize(np.concatenate(batches), t_s, start, horizon, disturbance)
            if batches
            else None
        )
        first = 0
        for batch in batches:
            assert lin_all is not None
            lin = lin_all.take(slice(first, first + len(batch)))
            first += len(batch)
            self.stats.qp_drones.append(len(batch))
            try:
                solution = self._solve_cluster(batch, lin, predicted, horizon)
            except SolverError:
                self.stats.fallbacks += 1
                self._warm.t_s[batch] = np.nan
                for drone in batch:
                    self._hold.setdefault(drone, states[drone, 0:3].copy())
                continue
            for drone in batch:
                self._hold.pop(drone, None)  # a held drone that re-plans again flies on
            x_pred, u_pred = solution
            self._warm.states[batch], self._warm.commands[batch] = x_pred, u_pred
            self._warm.t_s[batch] = t_s
            predicted[batch] = x_pred[:, :, 0:3]  # later clusters see the new plan
            commands[batch] = u_pred[:, 0]
        in_mpc = np.zeros(len(states), dtype=bool)
        in_mpc[[d for c in clusters for d in c]] = True
        left = ~in_mpc & np.isfinite(self._warm.t_s)
        self._warm.t_s[left] = np.nan
        # bumpless hand-back: the autopilot's integrator starts by cancelling the wind learned
        limit = self.options.gains.integral_limit_mps2
        self.track.integral[left] = np.clip(-disturbance[left], -limit, limit)
        for drone, point in self._hold.items():
            commands[drone] = self._brake(states[drone], point)
        self.observer.applied(states, commands, period_s)
        self.stats.replan_s.append(time.perf_counter() - started)
        self.stats.replan_cpu_s.append(time.process_time() - started_cpu)
        self.stats.replanned.append(replanned)
        self.stats.clusters.append(len(clusters))
        self.stats.largest_cluster.append(max((len(c) for c in clusters), default=0))
        self.stats.qps.append(len(batches))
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
        warm = self._warm
        if not np.isfinite(warm.t_s[drone]):
            return None
        return DronePlan(
            float(warm.t_s[drone]),
            self.options.step_s,
            warm.states[drone].copy(),
            warm.commands[drone].copy(),
        )

    # --- prediction and selection -----------------------------------------------------------

    def _reference(self, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The plan at the horizon's steps (exact, as `planned_state`): positions, velocities
        (n, H+1, 3), accelerations (n, H+1, 3), zero from the plan's end on."""
        o = self.options
        traj = self.trajectory
        times_s = traj.times_s
        t = t_s + o.step_s * np.arange(o.steps + 1)
        last = len(times_s) - 2
        clamped = np.clip(t, times_s[0], times_s[-1])
        k = np.clip(np.searchsorted(times_s, clamped, side="right") - 1, 0, last)
        tau = (clamped - times_s[k])[None, :, None]
        a = traj.accelerations_mps2[:, k]
        p = traj.positions_m[:, k] + traj.velocities_mps[:, k] * tau + 0.5 * a * tau * tau
        v = traj.velocities_mps[:, k] + a * tau
        k_unclamped = np.clip(np.searchsorted(times_s, t, side="right") - 1, 0, last)
        accel = np.where(
            (t < times_s[-1])[None, :, None], traj.accelerations_mps2[:, k_unclamped], 0.0
        )
        return p, v, accel

    def _predictions(self, t_s: float, states: np.ndarray, horizon) -> np.ndarray:
        """(n, H+1, 3) where each drone is expected along the horizon."""
        p_ref = horizon[0]
        predicted = states[:, None, 0:3] + (p_ref - p_ref[:, :1])
        warm = np.flatnonzero(np.isfinite(self._warm.t_s))
        if len(warm):
            steps = self._warm.shifted(t_s, p_ref.shape[1], self.options.step_s, True)[warm]
            path = self._warm.states[warm[:, None], steps, 0:3]  # (w, H+1, 3)
            predicted[warm] = path - path[:, :1] + states[warm, None, 0:3]
        for drone, point in self._hold.items():
            predicted[drone] = point
        return predicted

    def _clusters(
        self, t_s: float, states: np.ndarray, predicted: np.ndarray, horizon
    ) -> list[list[int]]:
        """Selects the drones to re-plan and groups them; also keeps this instant's candidate
        pairs for the separation rows (every pair within reach of a row at some step)."""
        o = self.options
        n = len(states)
        reach = self._required_m + o.row_margin_m + o.trust_radius_m
        select = self.safety_m + o.select_margin_m
        candidates, distance = self._close_pairs(predicted, max(reach, select))
        self._candidates = candidates
        planned = horizon[0][candidates[:, 0]] - horizon[0][candidates[:, 1]]
        closer = distance < np.sqrt(np.einsum("pka,pka->pk", planned, planned)) - (
            o.select_tolerance_m
        )
        near = candidates[((distance < select) & closer).any(axis=1)]
        error = np.linalg.norm(states[:, 0:3] - horizon[0][:, 0], axis=1)
        needed = (error > o.tracking_threshold_m) | self._near_obstacles(predicted, horizon[0])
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

    def _near_obstacles(self, predicted: np.ndarray, planned: np.ndarray) -> np.ndarray:
        """(n,) drones predicted within `select_margin_m` of a no-fly zone or the fence at
        some step, and nearer to it than the plan (the rule of the pairs)."""
        o = self.options
        n, steps = predicted.shape[0], predicted.shape[1]
        measures = [partial(zone_clearance, zone) for zone in self.zones]
        if self.fence is not None:
            measures.append(partial(fence_clearance, self.fence))
        near = np.zeros(n, dtype=bool)
        for clearance in measures:
            ahead = clearance(predicted.reshape(-1, 3)).reshape(n, steps)
            plan = clearance(planned.reshape(-1, 3)).reshape(n, steps)
            near |= ((ahead < o.select_margin_m) & (ahead < plan - o.select_tolerance_m)).any(1)
        return near

    @staticmethod
    def _close_pairs(predicted: np.ndarray, radius_m: float) -> tuple[np.ndarray, np.ndarray]:
        """Pairs (P, 2), i < j, closer than radius_m at some horizon step, and their predicted
        distances (P, H+1). One k-d tree for all steps: the points (p, k s) with
        s > 2 radius_m pair only within a step."""
        n, steps = predicted.shape[0], predicted.shape[1]
        spacing = 2.0 * radius_m + 1.0
        points = np.concatenate(
            [predicted, np.broadcast_to(spacing * np.arange(steps)[:, None], (n, steps, 1))],
            axis=2,
        ).reshape(-1, 4)
        found = np.sort(cKDTree(points).query_pairs(radius_m, output_type="ndarray") // steps, 1)
        keys = np.unique(found[found[:, 0] != found[:, 1]] @ np.array([n, 1]))  # i n + j
        pairs = np.column_stack([keys // n, keys % n])
        gaps = predicted[pairs[:, 0]] - predicted[pairs[:, 1]]
        return pairs, np.sqrt(np.einsum("pka,pka->pk", gaps, gaps))

    def _brake(self, state: np.ndarray, point: np.ndarray) -> np.ndarray:
        """Brake and hold: to rest at `point` (position and velocity feedback only)."""
        g = self.options.gains
        v_cmd = g.position_xy_per_s * (point - state[0:3])
        return g.velocity_xy_per_s * (v_cmd - state[3:6])

    # --- the subproblems --------------------------------------------------------------------

    def _warm_commands(self, drones: np.ndarray, t_s: float, horizon) -> np.ndarray:
        """ū (m, H, 3): the previous solutions' commands at this horizon's steps (their last
        one repeated), or the plan's accelerations with the disturbance estimate cancelled."""
        o = self.options
        steps = np.minimum(self._warm.shifted(t_s, o.steps, o.step_s, False)[drones], o.steps - 1)
        commands = self._warm.commands[drones[:, None], steps]
        fresh = ~np.isfinite(self._warm.t_s[drones])
        commands[fresh] = (
            horizon[2][drones[fresh], :-1] - self.observer.estimate_mps2[drones[fresh], None]
        )
        return commands

    def _linearize(
        self, drones: list[int] | np.ndarray, t_s: float, states: np.ndarray, horizon, disturbance
    ) -> _Linearization:
        """The linearization of every drone re-planned this instant, in one pass: the
        warm-start commands flown from the measured states (the model without its thrust
        saturation, the QP keeping the commands inside the limits), the Jacobians at all
        of its points at once, and the sensitivities to the blocked decision variables by
        G_{k+1} = A_k G_k + B_k E_k (E_k: the rows of the expansion for step k)."""
        o = self.options
        steps, h = o.steps, o.step_s
        drones = np.asarray(drones)
        m, width = len(drones), self._expand.shape[1]
        warm = self._warm_commands(drones, t_s, horizon)  # (m, H, 3)
        w_bar = warm[:, self._block_first].reshape(m, width)  # each block: its first command
        u_bar = (w_bar @ self._expand.T).reshape(m, steps, 3)
        d_hat = disturbance[drones]
        x_bar = np.empty((m, steps + 1, vm.STATE_SIZE))
        x_bar[:, 0] = states[drones]
        # A drone new to MPC has no previous solution: its warm start is the tracking law
        # flown over the horizon (each block holding the command of its first step, the
        # disturbance estimate cancelled), which brings it back towards the plan as the QP's
        # solution will, rather than the plan's accelerations from where the wind put it.
        fresh = np.flatnonzero(~np.isfinite(self._warm.t_s[drones]))
        p_ref, v_ref = horizon[0][drones[fresh]], horizon[1][drones[fresh]]
        starts = set(self._block_first.tolist())
        for k in range(steps):
            if len(fresh) and k in starts:
                x = x_bar[fresh, k]
                v_cmd = v_ref[:, k] + self._track_kp * (p_ref[:, k] - x[:, 0:3])
                # u_bar holds the plan's acceleration less the disturbance estimate here
                command = u_bar[fresh, k] + self._track_kv * (v_cmd - x[:, 3:6])
                block = np.flatnonzero(self._block_of_step == self._block_of_step[k])
                u_bar[fresh[:, None], block] = command[:, None]
            x_bar[:, k + 1] = vm.step(
                self.params, x_bar[:, k], u_bar[:, k], h, None, d_hat, saturated=False
            )
        w_bar = u_bar[:, self._block_first].reshape(m, width)
        # The Jacobians at the first step of every block, and every `linearization_steps`
        # within a long one, each held until the next: the model's one nonlinearity is its
        # drag (k_d |v| ~ 0.1/s), whose Jacobian changes little over a few steps, but a block
        # holds its command for up to ten (tests/test_mpc_parts.py: with one Jacobian a block
        # 3.6 % of a perturbation's move is missed, with one every 3 steps 0.9 %).
        taken = self._jacobian_steps
        a_j, b_j, _ = vm.linearize(
            self.params,
            x_bar[:, taken].reshape(-1, vm.STATE_SIZE),
            u_bar[:, taken].reshape(-1, 3),
            h,
            None,
            np.repeat(d_hat, len(taken), axis=0),
            saturated=False,
        )
        a_j = a_j.reshape(m, len(taken), vm.STATE_SIZE, vm.STATE_SIZE)
        b_j = b_j.reshape(m, len(taken), vm.STATE_SIZE, 3)
        g = np.zeros((m, steps + 1, vm.STATE_SIZE, width))
        for k in range(steps):
            j = self._jacobian_of_step[k]
            g[:, k + 1] = a_j[:, j] @ g[:, k] + b_j[:, j] @ self._units[k]
        return _Linearization(x_bar, u_bar, g, w_bar, self._expand, d_hat)

    def _solve_cluster(
        self, cluster: list[int], lin: _Linearization, predicted: np.ndarray, horizon
    ) -> tuple[np.ndarray, np.ndarray]:
        """One condensed QP over the commands of the cluster's drones (module docstring):
        their planned states (m, H+1, 9) and commands (m, H, 3).

        Limit and trust-region rows only where a point of `near` comes close to them (at
        first the warm start, which is at the trust region's centre); a second pass, when the
        solution passes a limit that had no row, adds the ones it comes near."""
        o = self.options
        m, steps, width = len(cluster), o.steps, lin.width
        near = [self._near_limits(lin.x_bar, lin.u_bar, lin.x_bar, lin.d_hat)]
        pairs = self._cluster_pairs(cluster, predicted)
        required = self._required_m
        row_below = required + o.separation_row_margin_m
        gaps_bar = self._pair_gaps(pairs, lin.x_bar, predicted)  # the rows' linearization
        paired = np.linalg.norm(gaps_bar, axis=-1) < row_below
        hessian, gradient = self._cost(lin, horizon, cluster)
        for attempt in range(2):
            rows = _Rows(m, width)
            rows.cost(hessian, gradient)
            self._limit_rows(rows, lin, near, horizon[1][cluster, 1:])
            self._separation_rows(rows, pairs, paired, gaps_bar, lin)
            self._zone_and_fence_rows(rows, lin)
            problem = rows.problem(o.slack_weight)
            x0 = np.concatenate([lin.w_bar.ravel(), np.zeros(rows.slacks)])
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
            w = solution.x[: rows.width].reshape(m, width)
            u = (w @ self._expand.T).reshape(m, steps, 3)
            x = lin.x_bar + np.einsum("mkij,mj->mki", lin.g, w - lin.w_bar)
            # Rows left out that the solution satisfies would not have changed it (it is the
            # optimum with them too): a second pass only for a limit it passes (to within
            # `limit_share`) where no row held it, with the rows of every point it comes near.
            passed = self._near_limits(x, u, lin.x_bar, lin.d_hat, o.limit_share)
            chosen = [np.logical_or.reduce([mask[i] for mask in near]) for i in range(8)]
            missed = [bool(np.any(passed[i] & ~chosen[i])) for i in range(8)]
            # the same for separation: a candidate pair-step without a row that the solution
            # brings closer than the required distance
            distance = np.linalg.norm(self._pair_gaps(pairs, x, predicted), axis=-1)
            missed.append(bool(np.any((distance < required) & ~paired)))
            if attempt == 0:
                self.stats.missed_rows.append(missed)
            if not any(missed):
                break
            near.append(self._near_limits(x, u, lin.x_bar, lin.d_hat))
            paired |= distance < row_below
        if rows.slacks:
            self.stats.max_slack_m = max(
                self.stats.max_slack_m, float(solution.x[rows.width :].max())
            )
        return x, u

    def _near_limits(
        self,
        x: np.ndarray,
        u: np.ndarray,
        x_bar: np.ndarray,
        d_hat: np.ndarray,
        share: float | None = None,
    ) -> tuple[np.ndarray, ...]:
        """Masks of the steps where states x (m, H+1, 9) and commands u (m, H, 3) pass
        `share` (default `active_share`) of a limit: climb (m, H), descent, horizontal speed, then (m, H) of the
        commands: minimum thrust, thrust magnitude, tilt, horizontal acceleration flown (the
        command with the disturbance estimates d_hat (m, 3), less drag); and last
        (m, blocks) the trust region about x_bar at the blocks' last steps."""
        o = self.options
        share = o.active_share if share is None else share
        lim, params = self.limits, self.params
        tan_tilt = math.tan(math.radians(params.max_tilt_deg))
        thrust = u + vm.GRAVITY_MPS2 * _UP
        moved = np.abs(x[:, self._trust_steps, 0:3] - x_bar[:, self._trust_steps, 0:3])
        return (
            x[:, 1:, 5] > share * lim.max_speed_up_mps,
            -x[:, 1:, 5] > share * lim.max_speed_down_mps,
            np.hypot(x[:, 1:, 3], x[:, 1:, 4]) > share * lim.max_speed_xy_mps,
            thrust[..., 2] < params.min_thrust_mps2 / share,
            np.linalg.norm(thrust, axis=-1) > share * params.max_thrust_mps2,
            np.hypot(thrust[..., 0], thrust[..., 1]) > share * tan_tilt * thrust[..., 2],
            np.linalg.norm(_ground_acceleration(params, x, u, d_hat), axis=-1)
            > share * lim.max_accel_mps2,
            moved.max(axis=-1) > share * o.trust_radius_m,
        )

    def _cost(self, lin: _Linearization, horizon, cluster) -> tuple[np.ndarray, np.ndarray]:
        """Tracking of the plan's positions and velocities, commands about the ones that fly
        its accelerations:
        Σ weight |r_bar + G (w - w_bar)|² per drone, as ½ wᵀ H w + qᵀ w: H (m, W, W), q (m, W)."""
        o = self.options
        p_ref, v_ref, a_ref = (r[cluster] for r in horizon)
        m, width = len(cluster), lin.width
        gp = lin.g[:, 1:, 0:3].reshape(m, -1, width)
        gv = lin.g[:, 1:, 3:6].reshape(m, -1, width)
        rp = (lin.x_bar[:, 1:, 0:3] - p_ref[:, 1:]).reshape(m, -1, 1)
        rv = (lin.x_bar[:, 1:, 3:6] - v_ref[:, 1:]).reshape(m, -1, 1)
        # about the command that flies the plan's acceleration in the estimated disturbance
        # (a wind's compensation is no effort to save)
        drag, _ = _drag(self.params, v_ref[:, :-1])
        flies_plan = a_ref[:, :-1] - lin.d_hat[:, None] + drag
        ru = (lin.u_bar - flies_plan).reshape(m, -1)
        gpt, gvt = gp.transpose(0, 2, 1), gv.transpose(0, 2, 1)
        hessian = (
            2 * o.position_weight * (gpt @ gp)
            + 2 * o.velocity_weight * (gvt @ gv)
            + self._effort_hessian
        )
        gradient = (
            2 * o.position_weight * (gpt @ rp)[..., 0]
            + 2 * o.velocity_weight * (gvt @ rv)[..., 0]
            + 2 * o.command_weight * ru @ lin.expand
        )
        return hessian, gradient - (hessian @ lin.w_bar[..., None])[..., 0]

    def _limit_rows(self, rows: _Rows, lin: _Linearization, near, v_ref: np.ndarray) -> None:
        """Trust region, climb/descent and horizontal speed (softened by one slack per drone:
        a drone measured above a limit cannot be back under it at once), and the thrust
        magnitude, tilt and minimum-thrust cones on the commands and the fleet's horizontal
        acceleration cone on the acceleration they fly, each where one of the masks
        `near` (of `_near_limits`) has it. The speed bounds are `limit_share` of the fleet's
        limits, or the plan's own speed at the step (v_ref (m, H, 3)) where the plan, proven
        within the limits, flies faster: a take-off at the climb limit is not braked."""
        o = self.options
        lim = self.limits

        def bound(limit: float, plan_speed: np.ndarray) -> np.ndarray:
            return np.clip(plan_speed, limit * o.limit_share, limit)

        x_bar, g, w_bar = lin.x_bar, lin.g, lin.w_bar
        width = lin.width
        units = self._units
        tan_tilt = math.tan(math.radians(self.params.max_tilt_deg))
        up, down, fast, low, strong, tilted, accelerating, trust = (
            np.logical_or.reduce([mask[i] for mask in near]) for i in range(8)
        )
        if math.isfinite(o.trust_radius_m):
            c, b = np.nonzero(trust)
            gp = g[c, self._trust_steps[b], 0:3]  # (P, 3, W)
            centre = np.einsum("paw,pw->pa", gp, w_bar[c])
            drones = np.repeat(c, 3)
            rows.at_most(drones, gp.reshape(-1, width), (centre + o.trust_radius_m).ravel())
            rows.at_most(drones, -gp.reshape(-1, width), (o.trust_radius_m - centre).ravel())
        # climb and descent: v_z = vz + gz w
        gz = g[:, 1:, 5]  # (m, H, W)
        vz = x_bar[:, 1:, 5] - np.einsum("mkw,mw->mk", gz, w_bar)
        c, k = np.nonzero(up)
        rows.at_most(
            c,
            gz[c, k],
            bound(lim.max_speed_up_mps, v_ref[c, k, 2]) - vz[c, k],
            rows.slacks_for("speed", c),
        )
        c, k = np.nonzero(down)
        rows.at_most(
            c,
            -gz[c, k],
            bound(lim.max_speed_down_mps, -v_ref[c, k, 2]) + vz[c, k],
            rows.slacks_for("speed", c),
        )
        c, k = np.nonzero(fast)
        if len(c):
            gxy = g[c, 1 + k, 3:5]  # (P, 2, W)
            vxy = x_bar[c, 1 + k, 3:5] - np.einsum("paw,pw->pa", gxy, w_bar[c])
            plan_xy = np.hypot(v_ref[c, k, 0], v_ref[c, k, 1])
            rhs = np.column_stack([bound(lim.max_speed_xy_mps, plan_xy), vxy])
            matrix = np.concatenate([np.zeros((len(c), 1, width)), -gxy], axis=1)
            rows.cones(c, matrix, rhs, rows.slacks_for("speed", c))
        c, k = np.nonzero(low)
        rows.at_most(
            c, -units[k, 2], np.full(len(c), vm.GRAVITY_MPS2 - self.params.min_thrust_mps2)
        )
        c, k = np.nonzero(strong)
        rows.cones(
            c,
            np.concatenate([np.zeros((len(c), 1, width)), -units[k]], axis=1),
            np.tile([self.params.max_thrust_mps2, 0.0, 0.0, vm.GRAVITY_MPS2], (len(c), 1)),
        )
        c, k = np.nonzero(tilted)
        rows.cones(
            c,
            np.concatenate([-tan_tilt * units[k, 2:3], -units[k, 0:2]], axis=1),
            np.tile([tan_tilt * vm.GRAVITY_MPS2, 0.0, 0.0], (len(c), 1)),
        )
        # the fleet's acceleration limit on what the drone does, not on what it is told:
        # a_xy = u_xy + d̂_xy - drag(v_k)_xy (the model's drag is against the ground, d̂ holds
        # the wind's), the drag linearized about the warm start's velocity at the step's start
        c, k = np.nonzero(accelerating)
        if len(c):
            v_bar = x_bar[c, k, 3:6]  # (P, 3)
            gv = g[c, k, 3:6]  # (P, 3, W)
            drag, drag_jac = _drag(self.params, v_bar)
            moved = -np.einsum("pab,pbw->paw", drag_jac[:, 0:2], gv)  # (P, 2, W)
            matrix = units[k, 0:2] + moved
            offset = lin.d_hat[c, 0:2] - drag[:, 0:2] - np.einsum("paw,pw->pa", moved, w_bar[c])
            rows.cones(
                c,
                np.concatenate([np.zeros((len(c), 1, width)), -matrix], axis=1),
                np.column_stack([np.full(len(c), lim.max_accel_mps2), offset]),
            )

    def _cluster_pairs(self, cluster, predicted) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """This instant's candidate pairs (within reach of a row) with a drone of the cluster:
        that drone i (P,), the other j (P,) and j's index in the cluster or -1 (P,)."""
        index = np.full(len(predicted), -1)
        index[cluster] = np.arange(len(cluster))
        a, b = self._candidates[:, 0], self._candidates[:, 1]
        in_a, in_b = index[a] >= 0, index[b] >= 0
        ours = in_a | in_b
        i = np.where(in_a, a, b)[ours]
        j = np.where(in_a, b, a)[ours]
        return index[i], j, index[j]

    @staticmethod
    def _pair_gaps(pairs, x: np.ndarray, predicted: np.ndarray) -> np.ndarray:
        """(P, H, 3) p_i - p_j at steps 1..H of `pairs` (of `_cluster_pairs`), the cluster's
        drones at states x (m, H+1, 9), the others at their predictions (n, H+1, 3)."""
        ci, j, cj = pairs
        other = predicted[j, 1:].copy()
        inside = cj >= 0
        other[inside] = x[cj[inside], 1:, 0:3]
        return x[ci, 1:, 0:3] - other

    def _separation_rows(
        self, rows: _Rows, pairs, paired: np.ndarray, gaps_bar: np.ndarray, lin
    ) -> None:
        """n·(p_i - p_j) + s >= D at the pair-steps `paired` (P, H) of `pairs`, n from their
        gaps at the linearization point `gaps_bar` (P, H, 3) (of `_pair_gaps`)."""
        # Between two prediction steps a pair's relative path dips at most |Δa| h²/8 below
        # its chord's ends (the offline planner's inner approximation); |Δa| <= 2 a_max, each
        # drone's horizontal acceleration (its command with the disturbance estimate, less
        # drag: `_limit_rows`) being kept within the fleet's limit. Within a step the thrust
        # moves from its value at the step's start towards the held command (first-order
        # lag), so the acceleration stays between two values that are both within it (from
        # step 1 on; the measured start is what it is).
        required = self._required_m
        p, k = np.nonzero(paired)
        if len(p) == 0:
            return
        ci, _, cj = (part[p] for part in pairs)
        inside = cj >= 0
        gap = gaps_bar[p, k]
        distance = np.linalg.norm(gap, axis=-1)
        normal = np.where(
            distance[:, None] > 1e-9, gap / np.maximum(distance, 1e-9)[:, None], [1.0, 0, 0]
        )
        # -n·p_i + n·p_j - s <= -D with p = p_bar + G (w - w_bar) for cluster drones
        gi = np.einsum("pa,paw->pw", normal, lin.g[ci, 1 + k, 0:3])
        rhs = (
            -required
            + np.einsum("pa,pa->p", normal, gap)
            - np.einsum("pw,pw->p", gi, lin.w_bar[ci])
        )
        gj = np.zeros_like(gi)
        gj[inside] = np.einsum("pa,paw->pw", normal[inside], lin.g[cj[inside], 1 + k[inside], 0:3])
        rhs[inside] += np.einsum("pw,pw->p", gj[inside], lin.w_bar[cj[inside]])
        rows.at_most_pairs(ci, -gi, cj, gj, rhs, rows.slacks_for("separation", ci))

    def _zone_and_fence_rows(self, rows: _Rows, lin: _Linearization) -> None:
        """No-fly zones as n·(p_xy - c) + s >= r + dip (n from the warm start) and the fence's
        edges and ceiling, each only where the warm start comes within reach of it."""
        o = self.options
        reach = o.row_margin_m + o.trust_radius_m
        # a drone's path leaves its chord by at most a_max h²/8 between two steps
        dip = self.limits.max_accel_mps2 * o.step_s**2 / 8
        w_bar = lin.w_bar
        p = lin.x_bar[:, 1:, 0:3]  # (m, H, 3) steps 1..H
        g_xy = lin.g[:, 1:, 0:2]  # (m, H, 2, W)
        for zone in self.zones:
            gap = p[..., :2] - zone.center_xy_m
            distance = np.hypot(gap[..., 0], gap[..., 1])
            c, k = np.nonzero(
                (p[..., 2] <= zone.z_max_m + self.safety_m)
                & (p[..., 2] >= zone.z_min_m - self.safety_m)
                & (distance - zone.radius_m <= reach)
            )
            if len(c) == 0:
                continue
            normal = gap[c, k] / np.maximum(distance[c, k], 1e-9)[:, None]
            gn = np.einsum("pa,paw->pw", normal, g_xy[c, k])
            rhs = (
                distance[c, k]
                - np.einsum("pw,pw->p", gn, w_bar[c])
                - (zone.radius_m + o.safety_margin_m + dip)
            )
            rows.at_most(c, -gn, rhs, rows.slacks_for("separation", c))
        fence = self.fence
        if fence is None:
            return
        if len(fence.offsets_m):
            inside = fence.offsets_m - p[..., :2] @ fence.normals_xy.T  # (m, H, E)
            c, k, e = np.nonzero(inside <= reach)
            if len(c):
                gf = np.einsum("pa,paw->pw", fence.normals_xy[e], g_xy[c, k])
                rows.at_most(
                    c,
                    gf,
                    inside[c, k, e] - dip + np.einsum("pw,pw->p", gf, w_bar[c]),
                )
        if math.isfinite(fence.ceiling_m):
            c, k = np.nonzero(fence.ceiling_m - p[..., 2] <= reach)
            if len(c):
                gz = lin.g[c, 1 + k, 2]
                rows.at_most(
                    c, gz, fence.ceiling_m - dip - p[c, k, 2] + np.einsum("pw,pw->p", gz, w_bar[c])
                )


def _drag(params: vm.VehicleParams, v_mps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The model's drag acceleration k_d |v| v (P, 3) at ground velocities v (P, 3) (no wind:
    the MPC's model leaves it to the disturbance estimate) and its Jacobian (P, 3, 3)."""
    k_d = params.drag_per_mass_per_m
    speed = np.linalg.norm(v_mps, axis=-1)[..., None]
    outer = v_mps[..., :, None] * v_mps[..., None, :] / np.maximum(speed, 1e-12)[..., None]
    return k_d * speed * v_mps, k_d * (speed[..., None] * np.eye(3) + outer)


def _ground_acceleration(
    params: vm.VehicleParams, x: np.ndarray, u: np.ndarray, d_hat: np.ndarray
) -> np.ndarray:
    """(m, H, 2) the horizontal acceleration the model flies towards over each step of states
    x (m, H+1, 9) under commands u (m, H, 3) and disturbances d_hat (m, 3): the thrust's once
    it has followed the command, plus d_hat, less the drag at the step's start."""
    drag, _ = _drag(params, x[:, :-1, 3:6])
    return u[..., 0:2] + d_hat[:, None, 0:2] - drag[..., 0:2]


class _Rows:
    """The condensed QP over z = (w of drone 0, ..., w of drone m-1, slacks): cost blocks per
    drone, rows G z <= h (nonnegative cone) and second-order cones s = b - A z, collected as
    arrays of rows (each row with its drone) and assembled once."""

    def __init__(self, drones: int, per_drone: int) -> None:
        self.drones, self.per_drone = drones, per_drone
        self.width = drones * per_drone
        self.slacks = 0
        self._hessian = np.zeros((drones, per_drone, per_drone))
        self._gradient = np.zeros((drones, per_drone))
        # (drone (r,), matrix (r, per_drone), rhs (r,), slack column per row or -1)
        self._single: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
        # (drone a (r,), rows (r, per_drone), drone b or -1 (r,), rows (r, per_drone), rhs, slacks)
        self._pairs: list[tuple[np.ndarray, ...]] = []
        # (drone (c,), matrix (c, size, per_drone), rhs (c, size), slack in s[0] per cone or -1)
        self._cones: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
        self._slack_of: dict[str, np.ndarray] = {}

    def slacks_for(self, kind: str, drones: np.ndarray) -> np.ndarray:
        """The slack column (one per drone and kind, created when first asked) of each row's
        drone: drones (r,) -> columns (r,)."""
        table = self._slack_of.setdefault(kind, np.full(self.drones, -1))
        new = np.unique(drones[table[drones] < 0])
        table[new] = self.width + self.slacks + np.arange(len(new))
        self.slacks += len(new)
        return table[drones]

    def cost(self, hessian: np.ndarray, gradient: np.ndarray) -> None:
        """½ wᵀ H w + qᵀ w per drone: hessian (m, W, W), gradient (m, W)."""
        self._hessian = hessian
        self._gradient = gradient

    def at_most(self, drones, matrix: np.ndarray, rhs, slacks=None) -> None:
        """matrix[r] · w_drones[r] (- slack[r]) <= rhs[r]."""
        drones = np.asarray(drones)
        if len(drones) == 0:
            return
        slack = np.full(len(drones), -1) if slacks is None else np.asarray(slacks)
        self._single.append((drones, matrix, np.asarray(rhs, dtype=float), slack))

    def at_most_pairs(self, a, rows_a, b, rows_b, rhs, slacks) -> None:
        """rows_a[r] · w_a[r] + rows_b[r] · w_b[r] - slack[r] <= rhs[r]; b[r] = -1: no w_b."""
        self._pairs.append((a, rows_a, b, rows_b, rhs, slacks))

    def cones(self, drones, matrix: np.ndarray, rhs: np.ndarray, slacks=None) -> None:
        """For each i, s = rhs[i] - matrix[i] · w_drones[i] in a second-order cone
        (+ slack[i] in s[0])."""
        drones = np.asarray(drones)
        if len(drones) == 0:
            return
        slack = np.full(len(drones), -1) if slacks is None else np.asarray(slacks)
        self._cones.append((drones, matrix, rhs, slack))

    def problem(self, slack_weight: float) -> ConicProblem:
        per, m = self.per_drone, self.drones
        width = self.width + self.slacks
        block = np.arange(per)
        first = (np.arange(m) * per)[:, None, None]
        h_rows = np.broadcast_to(first + block[:, None], (m, per, per))
        h_cols = np.broadcast_to(first + block[None, :], (m, per, per))
        hessian = sp.csc_matrix(
            (self._hessian.ravel(), (h_rows.ravel(), h_cols.ravel())), shape=(width, width)
        )
        q = np.concatenate([self._gradient.ravel(), np.full(self.slacks, slack_weight)])
        rows_i: list[np.ndarray] = []
        cols_i: list[np.ndarray] = []
        vals_i: list[np.ndarray] = []
        rhs: list[np.ndarray] = []
        count = 0

        def dense(drones: np.ndarray, matrix: np.ndarray, first_row: int) -> None:
            values = matrix.ravel()
            keep = values != 0
            rows_i.append(np.repeat(first_row + np.arange(len(matrix)), per)[keep])
            cols_i.append((drones[:, None] * per + block).ravel()[keep])
            vals_i.append(values[keep])

        def slack_entries(row_ids: np.ndarray, slack_cols: np.ndarray) -> None:
            has = slack_cols >= 0
            rows_i.append(row_ids[has])
            cols_i.append(slack_cols[has])
            vals_i.append(np.full(int(has.sum()), -1.0))

        for drones, matrix, b, slacks in self._single:
            dense(drones, matrix, count)
            slack_entries(count + np.arange(len(b)), slacks)
            rhs.append(b)
            count += len(b)
        for a, rows_a, b_drone, rows_b, values, slacks in self._pairs:
            ids = count + np.arange(len(values))
            dense(a, rows_a, count)
            both = b_drone >= 0
            rows_i.append(np.repeat(ids[both], per))
            cols_i.append((b_drone[both, None] * per + block).ravel())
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
        for drones, matrix, b, slacks in self._cones:
            number, size = b.shape
            dense(np.repeat(drones, size), matrix.reshape(number * size, per), count)
            slack_entries(count + size * np.arange(number), slacks)
            rhs.append(b.ravel())
            soc_sizes += [size] * number
            count += number * size
        a_matrix = sp.csc_matrix(
            (np.concatenate(vals_i), (np.concatenate(rows_i), np.concatenate(cols_i))),
            shape=(count, width),
        )
        return ConicProblem(hessian, q, a_matrix, np.concatenate(rhs), 0, nonneg, tuple(soc_sizes))
