"""Errors keep their evidence across processes (planner workers pickle them)."""

from __future__ import annotations

import pickle

from showc.errors import (
    InfeasibleError,
    InputError,
    Problem,
    SolverError,
    VerificationError,
)


def _round_trip(error):
    return pickle.loads(pickle.dumps(error))


def test_solver_error_keeps_status_iterations_and_hint():
    error = _round_trip(
        SolverError("cluster 3 failed", status="MaxIterations", iterations=50, hint="h")
    )
    assert type(error) is SolverError
    assert (error.message, error.status, error.iterations, error.hint) == (
        "cluster 3 failed",
        "MaxIterations",
        50,
        "h",
    )
    assert error.exit_code == 4


def test_infeasible_and_verification_errors_keep_their_evidence():
    infeasible = _round_trip(InfeasibleError("1.4 m short", hint="slower"))
    assert (infeasible.message, infeasible.hint, infeasible.format_message()) == (
        "1.4 m short",
        "slower",
        "1.4 m short\n  hint: slower",
    )
    verification = _round_trip(VerificationError("unsafe", violations=["a", "b"]))
    assert verification.violations == ["a", "b"]


def test_input_error_keeps_file_and_problems():
    error = _round_trip(InputError("show.yaml", [Problem("fleet.drones", "must be > 0", 4)]))
    assert str(error.file) == "show.yaml"
    assert error.problems == [Problem("fleet.drones", "must be > 0", 4)]
    assert str(error) == "show.yaml:4: fleet.drones: must be > 0"
