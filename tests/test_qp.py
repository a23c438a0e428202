"""The Clarabel adapter: solutions, the shifted step formulation, and statuses as errors."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from showc.errors import SolverError
from showc.plan.qp import ConicProblem, SolverSettings, solve


def _box_qp(upper: float) -> ConicProblem:
    # min (x - 3)^2 + (y + 1)^2  s.t.  x + y = 1,  x <= upper,  ||(x, y)|| <= 10
    P = sp.diags([2.0, 2.0], format="csc")
    q = np.array([-6.0, 2.0])
    A = sp.csc_matrix(np.array([[1.0, 1.0], [1.0, 0.0], [0.0, 0.0], [-1.0, 0.0], [0.0, -1.0]]))
    b = np.array([1.0, upper, 10.0, 0.0, 0.0])
    return ConicProblem(P, q, A, b, zero_rows=1, nonneg_rows=1, soc_sizes=(3,))


def test_solves_and_records_the_solve() -> None:
    solution = solve(_box_qp(10.0), SolverSettings(tolerance=1e-8))
    # Unconstrained by the box: x + y = 1 closest to (3, -1) is (2.5, -1.5).
    assert np.allclose(solution.x, [2.5, -1.5], atol=1e-6)
    assert solution.status == "Solved" and solution.iterations > 0
    assert solution.solve_s >= 0.0 and solution.build_s >= 0.0


def test_step_from_a_point_gives_the_same_solution() -> None:
    problem = _box_qp(1.0)
    direct = solve(problem, SolverSettings(tolerance=1e-8))
    shifted = solve(problem, SolverSettings(tolerance=1e-8), x0=np.array([100.0, -40.0]))
    assert np.allclose(direct.x, [1.0, 0.0], atol=1e-6)
    assert np.allclose(shifted.x, direct.x, atol=1e-6)


def test_an_infeasible_problem_is_an_error_with_its_status() -> None:
    problem = _box_qp(1.0)
    # x + y = 1 with x <= 1 and ||(x, y)|| <= 0.1 has no solution.
    infeasible = ConicProblem(
        problem.P, problem.q, problem.A, np.array([1.0, 1.0, 0.1, 0.0, 0.0]), 1, 1, (3,)
    )
    with pytest.raises(SolverError, match="status PrimalInfeasible") as caught:
        solve(infeasible, SolverSettings())
    assert caught.value.status == "PrimalInfeasible"


def test_cone_sizes_must_cover_the_rows() -> None:
    problem = _box_qp(1.0)
    with pytest.raises(ValueError, match="cone sizes cover"):
        ConicProblem(problem.P, problem.q, problem.A, problem.b, 1, 2, (3,))
