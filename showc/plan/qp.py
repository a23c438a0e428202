"""The seam between the planner and a conic solver, and its one implementation: Clarabel.

A problem is  min 1/2 x'Px + q'x  s.t.  A x + s = b,  s in K  with K a product of a zero
cone (equalities), a nonnegative cone (inequalities) and second-order cones, all as
scipy.sparse matrices (`ConicProblem`). A backend (`QPBackend`) solves one and returns a
`Solution`, or raises SolverError carrying the status and iteration count, so nothing
unsolved is used silently. The planner only calls `solve`, which goes to `DEFAULT_BACKEND`
unless it is given another backend.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Protocol

import clarabel
import numpy as np
import scipy.sparse as sp

from showc.errors import SolverError

# Measured on the planner's own subproblems (bench/hard.py, 2 cores): qdldl wins on small KKT
# systems (a 2,900-variable cluster QP: 0.11 s against faer's 0.51 s) and faer on large
# coupled ones (5,000 variables: 0.75 s against 1.2 s; 15,000 variables: 2.5 s against 11 s).
# The size that decides is the number of variables: the factor's fill grows with the drones
# coupled at each step, which the nonzero count does not show.
FAER_FROM_VARIABLES = 4_500
FAER_FROM_NONZEROS = 400_000


@dataclass(frozen=True)
class ConicProblem:
    P: sp.csc_matrix  # (nx, nx) symmetric
    q: np.ndarray  # (nx,)
    A: sp.csc_matrix  # (rows, nx)
    b: np.ndarray  # (rows,)
    zero_rows: int
    nonneg_rows: int
    soc_sizes: tuple[
        int, ...
    ]  # sizes of the second-order cones, in row order after the nonneg rows

    def __post_init__(self) -> None:
        rows = self.zero_rows + self.nonneg_rows + sum(self.soc_sizes)
        if self.A.shape[0] != rows or len(self.b) != rows:
            raise ValueError(f"cone sizes cover {rows} rows but A has {self.A.shape[0]}")


@dataclass(frozen=True)
class SolverSettings:
    tolerance: float = 1e-4  # gap (absolute and relative) and feasibility
    regularization: float = 1e-8  # static KKT regularization
    max_iterations: int = 200
    time_limit_s: float = 600.0  # checked by the solver between its own iterations
    # Clarabel's presolve drops redundant rows; on the MPC's small condensed QPs it cost a
    # third of the solve (measured: 39.8 -> 25.6 ms CPU on a 509-variable re-plan).
    presolve: bool = True


@dataclass(frozen=True)
class Solution:
    x: np.ndarray
    status: str
    iterations: int
    build_s: float
    solve_s: float
    objective: float


class QPBackend(Protocol):
    """What the planner needs of a solver: one call, a solution or a SolverError.

    x0 is a point near the expected solution (the current iterate); a backend may use it
    or ignore it. The returned x is in the problem's own variables.
    """

    name: str

    def solve(
        self, problem: ConicProblem, settings: SolverSettings, x0: np.ndarray | None = None
    ) -> Solution: ...


class ClarabelBackend:
    """Clarabel, the interior-point solver (qdldl or faer for the linear systems)."""

    name = "clarabel"

    def solve(
        self, problem: ConicProblem, settings: SolverSettings, x0: np.ndarray | None = None
    ) -> Solution:
        """Solve with Clarabel; raise SolverError unless it reports Solved.

        With x0, Clarabel solves for the step x - x0 instead (P symmetric): the objective is
        then measured from x0, so the relative duality-gap tolerance is relative to the cost
        change, not to large constants (tracking terms far from the origin made it
        meaningless).
        """
        start = time.perf_counter()
        q, b = problem.q, problem.b
        if x0 is not None:
            q = q + problem.P @ x0
            b = b - problem.A @ x0
        opts = clarabel.DefaultSettings()
        opts.verbose = False
        opts.tol_gap_abs = settings.tolerance
        opts.tol_gap_rel = settings.tolerance
        opts.tol_feas = settings.tolerance
        opts.static_regularization_constant = settings.regularization
        opts.max_iter = settings.max_iterations
        opts.time_limit = max(settings.time_limit_s, 1e-3)
        opts.input_sparse_dropzeros = True
        opts.presolve_enable = settings.presolve
        # Measured on the paper's subproblems: refinement costs a third of the solve time and
        # the accuracy it buys is below the planner's solver buffer; the verifier checks the
        # result.
        opts.iterative_refinement_enable = False
        opts.direct_solve_method = _linear_solver(problem)
        cones: list[object] = []
        if problem.zero_rows:
            cones.append(clarabel.ZeroConeT(problem.zero_rows))
        if problem.nonneg_rows:
            cones.append(clarabel.NonnegativeConeT(problem.nonneg_rows))
        cones.extend(clarabel.SecondOrderConeT(size) for size in problem.soc_sizes)
        P = sp.triu(problem.P, format="csc")
        A = sp.csc_matrix(problem.A)
        A.eliminate_zeros()
        P.eliminate_zeros()
        try:
            solver = clarabel.DefaultSolver(P, q, A, b, cones, opts)
            built = time.perf_counter()
            result = solver.solve()
        except Exception as exc:  # Clarabel raises plain exceptions from Rust
            raise SolverError(
                f"Clarabel could not solve the subproblem: {exc}", status="Error"
            ) from exc
        finished = time.perf_counter()
        status = str(result.status)
        if status != "Solved":
            raise SolverError(
                f"Clarabel stopped with status {status} after {result.iterations} "
                "interior-point iterations",
                status=status,
                iterations=int(result.iterations),
            )
        x = np.asarray(result.x)
        return Solution(
            x if x0 is None else x + x0,
            status,
            int(result.iterations),
            built - start,
            finished - built,
            float(result.obj_val),
        )


def _linear_solver(problem: ConicProblem) -> str:
    nnz = problem.A.nnz + problem.P.nnz
    large = problem.A.shape[1] >= FAER_FROM_VARIABLES or nnz >= FAER_FROM_NONZEROS
    return "faer" if large else "qdldl"


DEFAULT_BACKEND: QPBackend = ClarabelBackend()


def solve(
    problem: ConicProblem,
    settings: SolverSettings,
    x0: np.ndarray | None = None,
    backend: QPBackend | None = None,
) -> Solution:
    """Solve with `backend` (Clarabel by default); raise SolverError unless solved."""
    return (backend or DEFAULT_BACKEND).solve(problem, settings, x0)
