"""The one adapter to Clarabel, the interior-point solver.

A problem is  min 1/2 x'Px + q'x  s.t.  A x + s = b,  s in K  with K a product of a zero
cone (equalities), a nonnegative cone (inequalities) and second-order cones, all as
scipy.sparse matrices. Clarabel errors and non-optimal statuses become SolverError
carrying the status and iteration count, so nothing unsolved is used silently.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import clarabel
import numpy as np
import scipy.sparse as sp

from showc.errors import SolverError

# Measured (DESIGN.md): qdldl wins on small KKT systems, faer on large coupled ones.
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
    time_limit_s: float = 600.0


@dataclass(frozen=True)
class Solution:
    x: np.ndarray
    status: str
    iterations: int
    build_s: float
    solve_s: float
    objective: float


def solve(
    problem: ConicProblem, settings: SolverSettings, x0: np.ndarray | None = None
) -> Solution:
    """Solve with Clarabel; raise SolverError unless it reports Solved.

    With x0, Clarabel solves for the step x - x0 instead (P symmetric): the objective is then
    measured from x0, so the relative duality-gap tolerance is relative to the cost change,
    not to large constants (tracking terms far from the origin made it meaningless).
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
    opts.time_limit = settings.time_limit_s
    opts.input_sparse_dropzeros = True
    # Measured on the paper's subproblems: refinement costs a third of the solve time and the
    # accuracy it buys is below the planner's solver buffer; the verifier checks the result.
    opts.iterative_refinement_enable = False
    nnz = problem.A.nnz + problem.P.nnz
    opts.direct_solve_method = "faer" if nnz >= FAER_FROM_NONZEROS else "qdldl"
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
            f"Clarabel stopped with status {status} after {result.iterations} interior-point iterations",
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
