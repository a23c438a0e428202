"""Reading a show script from disk: YAML with line numbers, schema validation, CSV points.

This is the edge between files and the model: every failure becomes a ShowScriptError
naming the file, the line, the field and what was expected.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import yaml
from pydantic import BaseModel, ValidationError

from showc.errors import InputError, Problem, ShowScriptError
from showc.show.model import Loc, Show, field_path, resolve
from showc.show.schema import ShowScript

MAX_SCRIPT_BYTES = 16 * 1024 * 1024


def _line_map(node: yaml.Node, loc: Loc, out: dict[Loc, int], problems: list[Problem]) -> None:
    """Record the 1-based line of every key and item; report duplicate keys (YAML would keep the last)."""
    out.setdefault(loc, node.start_mark.line + 1)
    if isinstance(node, yaml.MappingNode):
        seen: set[Any] = set()
        for key_node, value_node in node.value:
            key = key_node.value
            child = (*loc, key)
            if key in seen:
                problems.append(
                    Problem(field_path(child), "key given twice", key_node.start_mark.line + 1)
                )
            seen.add(key)
            out[child] = key_node.start_mark.line + 1
            _line_map(value_node, child, out, problems)
    elif isinstance(node, yaml.SequenceNode):
        for index, item in enumerate(node.value):
            child = (*loc, index)
            out[child] = item.start_mark.line + 1
            _line_map(item, child, out, problems)


def _locator(lines: dict[Loc, int]) -> Callable[[Loc], int | None]:
    def locate(loc: Loc) -> int | None:
        probe = tuple(loc)
        while probe:
            if probe in lines:
                return lines[probe]
            probe = probe[:-1]
        return lines.get((), None)

    return locate


def _describe(error: dict[str, Any]) -> str:
    kind = error.get("type", "")
    if kind == "extra_forbidden":
        return "unknown key (check the spelling; see the show-script reference in README.md)"
    if kind == "missing":
        return "required field is missing"
    message = str(error.get("msg", "invalid value"))
    message = message.removeprefix("Value error, ")
    given = error.get("input")
    if kind not in ("missing",) and not isinstance(given, dict | list):
        message += f" (got {given!r})"
    return message


M = TypeVar("M", bound=BaseModel)


def read_yaml(
    text: str, file: Path | str, error: type[InputError] = InputError
) -> tuple[Any, dict[Loc, int]]:
    """Parse YAML text, keeping the line of every key and item; syntax errors and duplicate
    keys become `error` naming the file and line."""
    try:
        loader = yaml.SafeLoader(text)
        try:
            node = loader.get_single_node()
            problems: list[Problem] = []
            lines: dict[Loc, int] = {}
            if node is not None:
                _line_map(node, (), lines, problems)
            data = loader.construct_document(node) if node is not None else None
        finally:
            loader.dispose()
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = mark.line + 1 if mark is not None else None
        message = f"YAML syntax error: {exc.problem or exc}"
        if exc.context and exc.context_mark is not None and exc.context_mark.line + 1 != line:
            message += f" ({exc.context} that starts at line {exc.context_mark.line + 1})"
        raise error(file, [Problem("", message, line)]) from exc
    except yaml.YAMLError as exc:
        raise error(file, [Problem("", f"YAML error: {exc}")]) from exc
    if problems:
        raise error(file, problems)
    return data, lines


def validate_model(
    model: type[M],
    data: Any,
    file: Path | str,
    lines: dict[Loc, int],
    error: type[InputError] = InputError,
) -> M:
    """Validate parsed YAML against a pydantic model; each problem names its field and line."""
    locate = _locator(lines)
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        found = [
            Problem(field_path(tuple(err["loc"])), _describe(dict(err)), locate(tuple(err["loc"])))
            for err in exc.errors()
        ]
        raise error(file, found) from exc


def parse_script(text: str, file: Path | str) -> tuple[ShowScript, dict[Loc, int]]:
    """Parse and validate the script text; no files other than the script are read."""
    data, lines = read_yaml(text, file, ShowScriptError)
    if not isinstance(data, dict):
        raise ShowScriptError(
            file,
            [
                Problem(
                    "",
                    "a show script is a YAML mapping with keys showc, show, "
                    "fleet, formations, timeline",
                    1,
                )
            ],
        )
    return validate_model(ShowScript, data, file, lines, ShowScriptError), lines


def _read_csv_points(path: Path, script_file: Path, loc: Loc, line: int | None) -> np.ndarray:
    try:
        rows = path.read_text(encoding="utf-8").splitlines()
    except OSError as exc:
        raise ShowScriptError(
            script_file, [Problem(field_path(loc), f"cannot read {path}: {exc.strerror}", line)]
        ) from exc
    points: list[list[float]] = []
    header_seen = False
    for number, row in enumerate(rows, start=1):
        stripped = row.strip()
        if not stripped or stripped.startswith("#"):
            continue
        cells = [c.strip() for c in stripped.split(",")]
        try:
            values = [float(c) for c in cells]
        except ValueError:
            if not points and not header_seen:
                header_seen = True  # the first non-comment row may name the columns
                continue
            raise ShowScriptError(
                path, [Problem("", f"expected numbers x,y,z, got '{stripped}'", number)]
            ) from None
        if len(values) != 3:
            raise ShowScriptError(
                path, [Problem("", f"expected 3 columns x,y,z, got {len(values)}", number)]
            )
        if not all(np.isfinite(values)):
            raise ShowScriptError(path, [Problem("", "coordinates must be finite", number)])
        points.append(values)
    if not points:
        raise ShowScriptError(path, [Problem("", "no points in the file", None)])
    return np.asarray(points, dtype=float)


def load_show(path: Path | str) -> Show:
    """Read, validate and resolve a show script."""
    file = Path(path)
    try:
        if file.stat().st_size > MAX_SCRIPT_BYTES:
            raise ShowScriptError(
                file, [Problem("", f"the file is larger than {MAX_SCRIPT_BYTES} bytes")]
            )
        text = file.read_text(encoding="utf-8")
    except FileNotFoundError as exc:
        raise ShowScriptError(file, [Problem("", "no such file")]) from exc
    except UnicodeDecodeError as exc:
        raise ShowScriptError(file, [Problem("", "the file is not UTF-8 text")]) from exc
    except OSError as exc:
        raise ShowScriptError(file, [Problem("", f"cannot read: {exc.strerror}")]) from exc
    script, lines = parse_script(text, file)
    locate = _locator(lines)
    csv_points: dict[int, np.ndarray] = {}
    for i, formation in enumerate(script.formations):
        if formation.shape.csv is not None:
            loc: Loc = ("formations", i, "shape", "csv")
            csv_path = (file.parent / formation.shape.csv).resolve()
            csv_points[i] = _read_csv_points(csv_path, file, loc, locate(loc))
    return resolve(
        script, file=file, locate=locate, csv_points=csv_points, script_text=text, lines=lines
    )
