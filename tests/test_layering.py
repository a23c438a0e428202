"""The import layering of README's Layout, kept true: imports parsed with `ast` (module level
and inside functions; `if TYPE_CHECKING:` blocks are not imports at run time).

  cli.py -> commands/ -> compile.py -> emit/ | mavlink/ | mcaplog/ (side by side)
  -> compiled/ -> the core (show/, plan/, verify.py) -> geo, errors, trajectory, names, legs
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "showc"
EDGES = ("emit", "mavlink", "mcaplog", "skyc")
CORE = ("show", "plan", "verify", "vehicle", "wind", "simulate", "mpc")
ABOVE_CONTRACT = ("cli", "commands", "compile", "console", *EDGES)
BOTTOM = ("geo", "errors", "trajectory", "names", "legs")
# Libraries that read or write files, sockets or terminals: never in the numerical core.
IO_LIBRARIES = {
    "csv",
    "dask",
    "distributed",
    "foxglove",
    "io",
    "json",
    "mavsdk",
    "mcap",
    "mcap_protobuf",
    "orjson",
    "PIL",
    "pymavlink",
    "rich",
    "socket",
    "typer",
    "yaml",
    "zstandard",
}


def _module_name(path: Path, root: Path) -> str:
    parts = path.relative_to(root.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _is_type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _imports(tree: ast.AST, package: str) -> Iterator[str]:
    """Every module name an import in `tree` names (a from-import also names its members,
    which may be modules), relative imports resolved against `package`."""
    for node in ast.iter_child_nodes(tree):
        if isinstance(node, ast.If) and _is_type_checking(node):
            yield from (name for child in node.orelse for name in _imports(child, package))
            continue
        if isinstance(node, ast.Import):
            yield from (alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*parts, base] if base else parts)
            yield base
            yield from (f"{base}.{alias.name}" for alias in node.names)
        yield from _imports(node, package)


def import_graph(root: Path = PACKAGE) -> tuple[dict[str, set[str]], dict[str, set[str]]]:
    """(showc module -> showc modules it imports, showc module -> outside top-level packages)."""
    paths = {_module_name(p, root): p for p in root.rglob("*.py")}
    internal: dict[str, set[str]] = {name: set() for name in paths}
    external: dict[str, set[str]] = {name: set() for name in paths}
    for name, path in paths.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for target in _imports(ast.parse(path.read_text(encoding="utf-8")), package):
            if target in paths:
                if target != name:
                    internal[name].add(target)
            elif target.partition(".")[0] != root.name:
                external[name].add(target.partition(".")[0])
    return internal, external


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def layer(module: str) -> str:
    """showc.mcaplog.reader -> mcaplog; showc.verify -> verify; showc -> showc."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else parts[0]


GRAPH, EXTERNAL = import_graph()


def _crossings(sources: tuple[str, ...], forbidden: tuple[str, ...]) -> list[str]:
    return sorted(
        f"{a} -> {b}"
        for a, targets in GRAPH.items()
        for b in targets
        if layer(a) in sources and layer(b) in forbidden and layer(a) != layer(b)
    )


def test_the_graph_sees_the_package():
    assert {"showc.cli", "showc.compiled.show", "showc.mcaplog.reader"} <= set(GRAPH)
    assert "showc.compiled.show" in GRAPH["showc.mcaplog.reader"]
    assert "numpy" in EXTERNAL["showc.verify"]


def test_no_import_cycle():
    assert cycles(GRAPH) == []


def test_the_cycle_finder_finds_a_cycle():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert cycles(graph) == [["a", "b", "c"]]


def test_type_checking_imports_and_function_imports(tmp_path):
    package = tmp_path / "showc"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "a.py").write_text(
        "from typing import TYPE_CHECKING\n"
        "if TYPE_CHECKING:\n    from showc import b\n"
        "def f():\n    from showc.c import thing\n    import json\n"
    )
    (package / "b.py").write_text("from . import a\n")
    (package / "c.py").write_text("")
    internal, external = import_graph(package)
    assert internal["showc.a"] == {"showc.c"}
    assert internal["showc.b"] == {"showc", "showc.a"}  # the package, and its module a
    assert "json" in external["showc.a"]


def test_the_edges_do_not_import_each_other():
    assert _crossings(EDGES, EDGES) == []


def test_mavlink_imports_nothing_from_emit():
    assert _crossings(("mavlink",), ("emit",)) == []


@pytest.mark.parametrize("lower", ["compiled", *CORE, *BOTTOM])
def test_lower_layers_import_nothing_above_the_contract(lower):
    assert _crossings((lower,), ABOVE_CONTRACT) == []


def test_the_core_imports_neither_the_contract_nor_an_io_library():
    assert _crossings(CORE, ("compiled",)) == []
    io = sorted(
        f"{module} imports {library}"
        for module, libraries in EXTERNAL.items()
        if layer(module) in CORE
        for library in libraries & IO_LIBRARIES
    )
    assert io == []


def test_the_bottom_imports_only_the_bottom():
    assert _crossings(BOTTOM, tuple(set(map(layer, GRAPH)) - set(BOTTOM))) == []


def test_only_cli_imports_cli_and_the_commands():
    importers = sorted(
        a
        for a, targets in GRAPH.items()
        for b in targets
        if layer(b) in ("cli", "commands") and layer(a) not in ("cli", "commands")
    )
    assert importers == []
    assert not any(layer(b) == "cli" for a in GRAPH if layer(a) == "commands" for b in GRAPH[a])
