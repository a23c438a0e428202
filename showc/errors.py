"""The one exception tree of showc.

Every error carries its evidence as attributes and a user-facing message; the CLI
(`showc.cli`) is the only place that prints them and chooses the exit code.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path


class ShowcError(Exception):
    """Base of every error showc raises on purpose."""

    exit_code = 1

    def __init__(self, message: str, *, hint: str | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.hint = hint

    def __reduce__(self) -> tuple[object, ...]:
        # Errors cross process boundaries (planner workers); the default pickling re-calls
        # __init__ with the message alone, which drops the evidence or fails on keyword-only
        # arguments, so the instance is rebuilt from its attributes instead.
        return (_rebuild_error, (type(self), self.args, self.__dict__))

    def format_message(self) -> str:
        """The text shown to a person: the message, then the hint if any."""
        if self.hint:
            return f"{self.message}\n  hint: {self.hint}"
        return self.message


def _rebuild_error(
    cls: type[ShowcError], args: tuple[object, ...], state: dict[str, object]
) -> ShowcError:
    error = cls.__new__(cls)
    Exception.__init__(error, *args)
    error.__dict__.update(state)
    return error


@dataclass(frozen=True)
class Problem:
    """One thing wrong with an input file: where it is and what was expected."""

    field: str  # dotted path, e.g. "formations[2].shape.grid.spacing_m"
    message: str
    line: int | None = None  # 1-based line in the file, when known

    def render(self, file: Path | str) -> str:
        where = f"{file}:{self.line}" if self.line is not None else f"{file}"
        return (
            f"{where}: {self.field}: {self.message}" if self.field else f"{where}: {self.message}"
        )


class InputError(ShowcError):
    """A file given to showc is wrong: names the file and, for each problem, line and field."""

    exit_code = 2

    def __init__(
        self, file: Path | str, problems: list[Problem], *, hint: str | None = None
    ) -> None:
        self.file = Path(file)
        self.problems = list(problems)
        lines = [p.render(self.file) for p in self.problems]
        head = f"{self.file}: {len(lines)} problem(s)" if len(lines) > 1 else lines[0]
        body = "\n".join(f"  {line}" for line in lines) if len(lines) > 1 else ""
        super().__init__(head + ("\n" + body if body else ""), hint=hint)


class ShowScriptError(InputError):
    """The show script is not a valid show (syntax, schema or meaning)."""


class InfeasibleError(ShowcError):
    """The show cannot be flown within the fleet's limits as written."""

    exit_code = 3

    def located(self, file: Path | str | None, field: str, line: int | None) -> InfeasibleError:
        """The same error, naming the script file, line and field it comes from."""
        where = (
            Problem(field, self.message, line).render(file)
            if file is not None
            else f"{field}: {self.message}"
        )
        return InfeasibleError(where, hint=self.hint)


class SolverError(ShowcError):
    """The interior-point solver did not return a solution we can use."""

    exit_code = 4

    def __init__(
        self, message: str, *, status: str, iterations: int | None = None, hint: str | None = None
    ) -> None:
        super().__init__(message, hint=hint)
        self.status = status
        self.iterations = iterations


class VerificationError(ShowcError):
    """The planned show failed an independent safety check; nothing was written."""

    exit_code = 5

    def __init__(self, message: str, *, violations: list[str], hint: str | None = None) -> None:
        super().__init__(message, hint=hint)
        self.violations = violations


class OutputError(ShowcError):
    """Writing or reading compiled output failed."""

    exit_code = 6


class LinkError(ShowcError):
    """A MAVLink link, upload or flight failed."""

    exit_code = 7


class FlightAbortedError(LinkError):
    """A flight that had begun was cut short (Ctrl-C, a lost link, a drone that did not follow);
    every reachable drone was told to hold. `result` is what was flown until then (a
    `showc.mavlink.fly.FlightResult`), so that it can still be recorded and summarized."""

    def __init__(self, message: str, *, result: object, hint: str | None = None) -> None:
        super().__init__(message, hint=hint)
        self.result = result


class SeparationError(ShowcError):
    """The drones flew closer together than the operator's --min-separation allows."""

    exit_code = 9

    def __init__(
        self, message: str, *, distance_m: float, pair: tuple[str, str], t_s: float
    ) -> None:
        super().__init__(message)
        self.distance_m = distance_m
        self.pair = pair
        self.t_s = t_s


class LogError(ShowcError):
    """A flight log (MCAP) is corrupt, truncated or not one of ours."""

    exit_code = 8
