"""Reading a show script from disk: YAML with line numbers, schema validation, CSV points.

This is the edge between files and the model: every failure becomes a ShowScriptError
naming the file, the line, the field and what was expected.
"""

from __future__ import annotations

import os
import stat
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import yaml
from pydantic import BaseModel, ValidationError

from showc.artwork_file import read_artwork
from showc.errors import InputError, Problem, ShowScriptError
from showc.show.artwork import Artwork
from showc.show.model import Loc, Show, field_path, resolve
from showc.show.schema import MAX_COUNT, MAX_EXTENT_M, ShowScript

# Bounds on what a script may make us read and build. A bundled 1,000-drone script is 2 kB;
# these are far above any script written by hand or generated (use CSV files for large
# point sets), and keep reading, validating and refusing within about a second.
MAX_SCRIPT_BYTES = 4 * 1024 * 1024
MAX_CSV_BYTES = 32 * 1024 * 1024
MAX_DEPTH = 64  # nesting of mappings and lists
MAX_NODES = 1_000_000  # keys, items and values, counting every alias expansion
MAX_INT_DIGITS = 100


class _Refused(Exception):
    """A script over one of the loader's bounds (nesting, alias expansion), at a line."""

    def __init__(self, message: str, event: Any) -> None:
        super().__init__(message)
        self.message = message
        mark = getattr(event, "start_mark", None)
        self.line: int | None = mark.line + 1 if mark is not None else None


def _node_size(node: yaml.Node, sizes: dict[int, int]) -> int:
    """Nodes under `node` with every alias expanded (memoized, so linear in the graph)."""
    key = id(node)
    if key not in sizes:
        if isinstance(node, yaml.MappingNode):
            total = 1 + sum(_node_size(k, sizes) + _node_size(v, sizes) for k, v in node.value)
        elif isinstance(node, yaml.SequenceNode):
            total = 1 + sum(_node_size(item, sizes) for item in node.value)
        else:
            total = 1
        sizes[key] = total
    return sizes[key]


# libyaml's event parser when PyYAML has it (about ten times faster); the composer stays
# PyYAML's own, in Python, so that the bounds apply node by node.
_SafeLoader: Any = yaml.CSafeLoader if yaml.__with_libyaml__ else yaml.SafeLoader


class _BoundedLoader(yaml.composer.Composer, _SafeLoader):
    """PyYAML's safe loader with bounded composition: at most MAX_DEPTH levels of nesting,
    at most MAX_NODES nodes counting alias expansions (billion laughs), no alias to an
    enclosing anchor."""

    def __init__(self, text: str) -> None:
        _SafeLoader.__init__(self, text)
        yaml.composer.Composer.__init__(self)
        self._depth = 0
        self._nodes = 0
        self._open: list[str | None] = []
        self._sizes: dict[int, int] = {}

    def compose_node(self, parent: yaml.Node | None, index: Any) -> Any:
        event = self.peek_event()
        if isinstance(event, yaml.AliasEvent):
            if event.anchor in self._open:
                raise _Refused(f"alias *{event.anchor} refers to its own enclosing anchor", event)
            target = self.anchors.get(event.anchor)
            self._nodes += _node_size(target, self._sizes) if target is not None else 1
        else:
            self._nodes += 1
        if self._nodes > MAX_NODES:
            raise _Refused(
                f"the script has more than {MAX_NODES:,} values once its aliases are expanded",
                event,
            )
        self._depth += 1
        if self._depth > MAX_DEPTH:
            raise _Refused(f"the script nests lists and mappings more than {MAX_DEPTH} deep", event)
        self._open.append(getattr(event, "anchor", None))
        try:
            return super().compose_node(parent, index)
        finally:
            self._open.pop()
            self._depth -= 1

    def _construct_int(self, node: yaml.ScalarNode) -> Any:
        # Python refuses to convert integers of more than 4,300 digits (a ValueError, not a
        # YAML error); no field takes more than a few.
        if len(str(node.value)) > MAX_INT_DIGITS:
            raise _Refused(f"an integer of more than {MAX_INT_DIGITS} digits", node)
        return self.construct_yaml_int(node)


_BoundedLoader.add_constructor("tag:yaml.org,2002:int", _BoundedLoader._construct_int)


def _line_map(
    node: yaml.Node, loc: Loc, out: dict[Loc, int], problems: list[Problem], seen_nodes: set[int]
) -> None:
    """Record the 1-based line of every key and item; report duplicate keys (YAML would keep
    the last). A node reached again through an alias is not walked again: fields under it
    are located at the alias."""
    out.setdefault(loc, node.start_mark.line + 1)
    if id(node) in seen_nodes:
        return
    seen_nodes.add(id(node))
    if isinstance(node, yaml.MappingNode):
        seen: set[Any] = set()
        for key_node, value_node in node.value:
            key = key_node.value
            if not isinstance(key, str):
                continue  # a complex key: the schema refuses it
            child = (*loc, key)
            if key in seen:
                problems.append(
                    Problem(field_path(child), "key given twice", key_node.start_mark.line + 1)
                )
            seen.add(key)
            out[child] = key_node.start_mark.line + 1
            _line_map(value_node, child, out, problems, seen_nodes)
    elif isinstance(node, yaml.SequenceNode):
        for index, item in enumerate(node.value):
            child = (*loc, index)
            out[child] = item.start_mark.line + 1
            _line_map(item, child, out, problems, seen_nodes)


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
        loader = _BoundedLoader(text)
        try:
            node = loader.get_single_node()
            problems: list[Problem] = []
            lines: dict[Loc, int] = {}
            if node is not None:
                _line_map(node, (), lines, problems, set())
            data = loader.construct_document(node) if node is not None else None
        finally:
            loader.dispose()
    except _Refused as exc:
        raise error(file, [Problem("", f"refused: {exc.message}", exc.line)]) from None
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


def read_bounded(path: Path, limit: int) -> bytes:
    """The bytes of a regular file of at most `limit` bytes; OSError or ValueError (with a
    reason that quotes nothing of the file) otherwise. Reads at most limit + 1 bytes, so a
    file that grows, or a device that lies about its size, cannot make it read more."""
    if not stat.S_ISREG(os.stat(path).st_mode):  # before opening: a FIFO would block
        raise ValueError("not a regular file")
    with open(os.open(path, os.O_RDONLY | os.O_NONBLOCK), "rb") as handle:
        info = os.fstat(handle.fileno())
        if not stat.S_ISREG(info.st_mode):  # replaced since
            raise ValueError("not a regular file")
        if info.st_size > limit:
            raise ValueError(
                f"the file has {info.st_size:,} bytes, more than the {limit:,} allowed"
            )
        data = handle.read(limit + 1)
    if len(data) > limit:
        raise ValueError(f"the file has more than the {limit:,} bytes allowed")
    return data


def _confined(name: str, script_file: Path, data_dir: Path | None) -> Path:
    """The file a script names, resolved relative to the script's folder; it must stay inside
    that folder (or `data_dir`), symbolic links followed. ValueError with the reason otherwise."""
    base = script_file.resolve().parent
    roots = [base] + ([data_dir.resolve()] if data_dir is not None else [])
    candidate = (base / name).resolve()
    if data_dir is not None and not Path(name).is_absolute() and not candidate.exists():
        candidate = (data_dir.resolve() / name).resolve()
    if not any(candidate.is_relative_to(root) for root in roots):
        where = " or ".join(str(root) for root in roots)
        raise ValueError(
            f"'{name}' is outside {where}; data files must lie in the script's folder"
            + ("" if data_dir is not None else " (or give --data-dir)")
        )
    return candidate


def read_data_file(
    name: str, script_file: Path, loc: Loc, line: int | None, data_dir: Path | None, limit: int
) -> tuple[Path, bytes]:
    """The path and bytes of a data file the script names at `loc` (confined to the script's
    folder or `data_dir`, a regular file of at most `limit` bytes); problems with the path or
    the file are reported at the script's field."""
    try:
        path = _confined(name, script_file, data_dir)
        return path, read_bounded(path, limit)
    except (OSError, ValueError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise ShowScriptError(
            script_file, [Problem(field_path(loc), f"cannot use '{name}': {reason}", line)]
        ) from None


def _read_csv_points(
    name: str, script_file: Path, loc: Loc, line: int | None, data_dir: Path | None
) -> np.ndarray:
    """Points (m, 3) of a formation's CSV file. Problems with the path or the file itself are
    reported at the script's field; problems with its rows at the row, by position only
    (never the row's text)."""
    path, data = read_data_file(name, script_file, loc, line, data_dir, MAX_CSV_BYTES)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise ShowScriptError(path, [Problem("", "the file is not UTF-8 text")]) from None
    points: list[list[float]] = []
    header_seen = False
    for number, row in enumerate(text.splitlines(), start=1):
        stripped = row.strip()
        if not stripped or stripped.startswith("#"):
            continue
        cells = stripped.split(",")
        if len(cells) != 3:
            if not points and not header_seen:
                header_seen = True  # the first non-comment row may name the columns
                continue
            raise ShowScriptError(
                path, [Problem("", f"expected 3 columns x,y,z, got {len(cells)}", number)]
            )
        try:
            values = [float(c) for c in cells]
        except ValueError:
            if not points and not header_seen:
                header_seen = True
                continue
            raise ShowScriptError(
                path, [Problem("", "expected numbers x,y,z (metres) in every column", number)]
            ) from None
        if not all(np.isfinite(values)) or max(abs(v) for v in values) > MAX_EXTENT_M:
            raise ShowScriptError(
                path,
                [
                    Problem(
                        "", f"coordinates must be finite and within +-{MAX_EXTENT_M:g} m", number
                    )
                ],
            )
        points.append(values)
        if len(points) > MAX_COUNT:
            raise ShowScriptError(path, [Problem("", f"more than {MAX_COUNT:,} points", number)])
    if not points:
        raise ShowScriptError(path, [Problem("", "no points in the file", None)])
    return np.asarray(points, dtype=float)


def read_script_text(file: Path) -> str:
    """The text of a script file: a regular file of at most MAX_SCRIPT_BYTES, UTF-8."""
    try:
        data = read_bounded(file, MAX_SCRIPT_BYTES)
    except FileNotFoundError:
        raise ShowScriptError(file, [Problem("", "no such file")]) from None
    except OSError as exc:
        raise ShowScriptError(file, [Problem("", f"cannot read: {exc.strerror}")]) from None
    except ValueError as exc:
        raise ShowScriptError(file, [Problem("", f"refused: {exc}")]) from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        raise ShowScriptError(file, [Problem("", "the file is not UTF-8 text")]) from None


def _reader(
    file: Path, locate: Callable[[Loc], int | None], folder: Path | None
) -> Callable[[str, Loc, int], tuple[Path, bytes]]:
    """read(name, loc, limit): a data file the script names at `loc`, as `read_data_file`."""

    def read(name: str, loc: Loc, limit: int) -> tuple[Path, bytes]:
        return read_data_file(name, file, loc, locate(loc), folder, limit)

    return read


def load_show(path: Path | str, data_dir: Path | str | None = None) -> Show:
    """Read, validate and resolve a show script. Data files it names (CSV formations,
    artwork: fonts, PNG, SVG, meshes) are read relative to its folder and must lie inside it, or inside `data_dir`."""
    file = Path(path)
    text = read_script_text(file)
    script, lines = parse_script(text, file)
    locate = _locator(lines)
    csv_points: dict[int, np.ndarray] = {}
    folder = Path(data_dir) if data_dir is not None else None
    artwork: dict[int, Artwork] = {}
    for i, formation in enumerate(script.formations):
        if formation.shape.csv is not None:
            loc: Loc = ("formations", i, "shape", "csv")
            csv_points[i] = _read_csv_points(formation.shape.csv, file, loc, locate(loc), folder)
        art = read_artwork(
            formation.shape, ("formations", i, "shape"), _reader(file, locate, folder)
        )
        if art is not None:
            artwork[i] = art
    return resolve(
        script,
        file=file,
        locate=locate,
        csv_points=csv_points,
        artwork=artwork,
        script_text=text,
        lines=lines,
    )
