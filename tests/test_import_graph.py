"""The import graph of ``sim_core``: no module-level cycle, no web layer, and at every level no upward edge.

The graph is built from the source with :mod:`ast`, not by importing. At **module level** an edge
``a -> b`` means that executing module ``a``'s top level imports ``b`` (imports inside
module-level ``if``/``try``/``with`` blocks and class bodies count; imports inside functions and
``if TYPE_CHECKING:`` blocks do not); that graph has no cycle. At **every level** (module,
function-local, ``TYPE_CHECKING``) the scan finds no edge from ``sim_core.controllers`` to the
scenario (a controller's design sees a small ``DesignContext``), no two modules of
``sim_core.satellite`` or of ``sim_core.trajectories`` importing each other, and no
function-local import of a ``sim_core`` module without a reason stated in
:data:`LOCAL_IMPORT_REASONS` (a lazy import that only dodges a cycle hides a tangle).
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "sim_core"
WEB_LAYER = ("server", "fastapi", "viser", "uvicorn", "sqlalchemy", "starlette")


def module_names(root: Path, package: str) -> dict[str, Path]:
    """Dotted module name -> source file for every module of ``package`` under ``root``."""
    names = {}
    for path in sorted((root / package).rglob("*.py")):
        parts = list(path.relative_to(root).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        names[".".join(parts)] = path
    return names


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def module_level_imports(tree: ast.Module) -> list[ast.Import | ast.ImportFrom]:
    """Import statements executed when the module's top level runs (not in functions, not TYPE_CHECKING)."""
    found: list[ast.Import | ast.ImportFrom] = []

    def visit(statements: list[ast.stmt]) -> None:
        for node in statements:
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                found.append(node)
            elif isinstance(node, ast.If):
                if not _is_type_checking(node.test):
                    visit(node.body)
                visit(node.orelse)
            elif isinstance(node, (ast.Try, ast.TryStar)):
                visit(node.body)
                for handler in node.handlers:
                    visit(handler.body)
                visit(node.orelse)
                visit(node.finalbody)
            elif isinstance(node, (ast.With, ast.AsyncWith, ast.For, ast.While)):
                visit(node.body)
                visit(getattr(node, "orelse", []))
            elif isinstance(node, ast.ClassDef):
                visit(node.body)

    visit(tree.body)
    return found


def _ancestors(name: str) -> list[str]:
    parts = name.split(".")
    return [".".join(parts[:i]) for i in range(1, len(parts))]


def imported_modules(module: str, is_package: bool, node: ast.Import | ast.ImportFrom,
                     known: set[str]) -> tuple[set[str], set[str]]:
    """Absolute names one import statement loads: ``(explicit targets, implicitly run parent packages)``.

    ``from pkg import name`` names the submodule ``pkg.name`` when there is one (then ``pkg`` only
    runs as its parent) and the package ``pkg`` itself otherwise.
    """
    if isinstance(node, ast.Import):
        targets = {alias.name for alias in node.names}
    else:
        if node.level:
            base = module.split(".") if is_package else module.split(".")[:-1]
            base = base[: len(base) - (node.level - 1)]
            source = ".".join(base + ([node.module] if node.module else []))
        else:
            source = node.module or ""
        submodules = {f"{source}.{alias.name}" for alias in node.names} & known
        targets = submodules if len(submodules) == len(node.names) else submodules | {source}
    parents = {parent for target in targets for parent in _ancestors(target)}
    return targets, parents - targets


def import_graph(root: Path, package: str) -> dict[str, set[str]]:
    """Module-level import edges between the modules of ``package``.

    An explicit target is always an edge. A parent package that runs only because one of its
    submodules is imported is an edge unless it is a parent of the importing module too (Python
    has already started running it then, as with ``pkg/__init__.py`` importing ``pkg.sub``).
    """
    files = module_names(root, package)
    known = set(files)
    graph: dict[str, set[str]] = {name: set() for name in files}
    for name, path in files.items():
        own_parents = set(_ancestors(name))
        is_package = path.name == "__init__.py"
        for node in module_level_imports(ast.parse(path.read_text(), filename=str(path))):
            targets, parents = imported_modules(name, is_package, node, known)
            edges = targets | (parents - own_parents)
            graph[name] |= {t for t in edges if t in known and t != name}
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle as ``[a, b, …, a]``, or None (depth-first search, deterministic order)."""
    state: dict[str, int] = {}  # 1 on the current path, 2 finished
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return path[path.index(nxt):] + [nxt]
            if nxt not in state:
                cycle = visit(nxt)
                if cycle:
                    return cycle
        path.pop()
        state[node] = 2
        return None

    for start in sorted(graph):
        if start not in state:
            cycle = visit(start)
            if cycle:
                return cycle
    return None


LEVELS = ("module", "function", "type_checking")

REMOVED_BY_ISSUE_25 = "removed by issue 25 (the satellite layer's split)"
LOCAL_IMPORT_REASONS: dict[tuple[str, str], str] = {
    ("sim_core.trajectories.polynomial", "sim_core.flight.piecewise"):
        "start-up time: the fitting module serves only polynomial references, and the scenario schema "
        "imports this module for every run",
    ("sim_core.trajectories.satellite", "sim_core.satellite.mapping"): REMOVED_BY_ISSUE_25,
    ("sim_core.trajectories.satellite", "sim_core.satellite.emulation"): REMOVED_BY_ISSUE_25,
}
"""(importing module, imported module) -> why the import is inside a function."""

MUTUAL_IMPORTS_ALLOWED: dict[frozenset[str], str] = {
    frozenset({"sim_core.satellite.in_the_loop", "sim_core.satellite.mapping"}): REMOVED_BY_ISSUE_25,
    frozenset({"sim_core.satellite.maneuvers", "sim_core.satellite.specification"}): REMOVED_BY_ISSUE_25,
}
"""Pairs of modules of one layer that still import each other (at some level), and why."""


def imports_at_every_level(tree: ast.Module) -> list[tuple[str, ast.Import | ast.ImportFrom]]:
    """Every import statement of a module with its level: ``"module"``, ``"function"`` (inside a
    function or method) or ``"type_checking"`` (inside ``if TYPE_CHECKING:`` at any depth)."""
    found: list[tuple[str, ast.Import | ast.ImportFrom]] = []

    def visit(node: ast.AST, level: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.Import, ast.ImportFrom)):
                found.append((level, child))
            elif isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
                visit(child, "function" if level == "module" else level)
            elif isinstance(child, ast.If) and _is_type_checking(child.test):
                for statement in child.body:
                    visit(ast.Module(body=[statement], type_ignores=[]), "type_checking")
                for statement in child.orelse:
                    visit(ast.Module(body=[statement], type_ignores=[]), level)
            else:
                visit(child, level)

    visit(tree, "module")
    return found


def edges_at_every_level(root: Path, package: str) -> list[tuple[str, str, str, int]]:
    """``(importer, imported, level, line)`` for every import of a module of ``package`` by another
    (explicit targets only: a parent package run on the way is not an edge here)."""
    files = module_names(root, package)
    known = set(files)
    edges = []
    for name, path in files.items():
        is_package = path.name == "__init__.py"
        for level, node in imports_at_every_level(ast.parse(path.read_text(), filename=str(path))):
            targets, _ = imported_modules(name, is_package, node, known)
            edges += [(name, t, level, node.lineno) for t in sorted(targets) if t in known and t != name]
    return edges


def test_no_controller_module_reaches_the_scenario_at_any_level():
    edges = edges_at_every_level(ROOT, PACKAGE)
    assert any(level == "function" for *_, level, _ in [(e[0], e[1], e[2], e[3]) for e in edges])  # the scan sees them
    direct = [e for e in edges if e[0].startswith(f"{PACKAGE}.controllers") and e[1] == f"{PACKAGE}.scenario"]
    assert direct == [], f"controllers import the scenario: {direct}"
    # Nor through another module: what the controllers import, at any level, never leads to it.
    graph: dict[str, set[str]] = {}
    for a, b, _, _ in edges:
        graph.setdefault(a, set()).add(b)
    for start in [m for m in module_names(ROOT, PACKAGE) if m.startswith(f"{PACKAGE}.controllers.")]:
        seen, todo, parent = {start}, [start], {start: None}
        while todo:
            node = todo.pop()
            for nxt in graph.get(node, ()):
                if nxt not in seen:
                    seen.add(nxt)
                    parent[nxt] = node
                    todo.append(nxt)
        if f"{PACKAGE}.scenario" in seen:
            chain, node = [], f"{PACKAGE}.scenario"
            while node is not None:
                chain.append(node)
                node = parent[node]
            raise AssertionError("a controller reaches the scenario: " + " -> ".join(reversed(chain)))


@pytest.mark.parametrize("layer", ["satellite", "trajectories"])
def test_no_two_modules_of_a_layer_import_each_other(layer):
    prefix = f"{PACKAGE}.{layer}."
    edges = {(a, b) for a, b, _, _ in edges_at_every_level(ROOT, PACKAGE) if a.startswith(prefix) and b.startswith(prefix)}
    mutual = {frozenset(e) for e in edges if (e[1], e[0]) in edges}
    unexplained = sorted(sorted(pair) for pair in mutual - set(MUTUAL_IMPORTS_ALLOWED))
    assert unexplained == [], f"modules of sim_core.{layer} import each other: {unexplained}"
    stale = sorted(sorted(pair) for pair in set(MUTUAL_IMPORTS_ALLOWED) - mutual if next(iter(pair)).startswith(prefix))
    assert stale == [], f"MUTUAL_IMPORTS_ALLOWED lists pairs that no longer import each other (drop them): {stale}"


def test_function_local_imports_of_project_modules_state_a_reason():
    local = {(a, b): line for a, b, level, line in edges_at_every_level(ROOT, PACKAGE) if level == "function"}
    unexplained = sorted(f"{a} -> {b} (line {line})" for (a, b), line in local.items() if (a, b) not in LOCAL_IMPORT_REASONS)
    assert unexplained == [], ("function-local imports of sim_core modules without a stated reason (move them to the "
                               "top of the module, or give the reason in LOCAL_IMPORT_REASONS): " + "; ".join(unexplained))
    stale = sorted(f"{a} -> {b}" for a, b in set(LOCAL_IMPORT_REASONS) - set(local))
    assert stale == [], f"LOCAL_IMPORT_REASONS lists imports that are gone (drop them): {stale}"


def test_sim_core_has_no_module_level_import_cycle():
    graph = import_graph(ROOT, PACKAGE)
    assert len(graph) > 30 and any(graph.values())  # the walk found the package and its imports
    cycle = find_cycle(graph)
    assert cycle is None, "import cycle in sim_core: " + " -> ".join(cycle)


def test_sim_core_imports_no_web_layer_at_module_level():
    offenders = []
    for name, path in module_names(ROOT, PACKAGE).items():
        for node in module_level_imports(ast.parse(path.read_text())):
            modules = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module or ""]
            if isinstance(node, ast.ImportFrom) and node.level:
                continue  # relative: inside sim_core
            offenders += [f"{name}: {m}" for m in modules if m.split(".")[0] in WEB_LAYER]
    assert offenders == []


# --- the checker itself --------------------------------------------------------------------------
def _write(root: Path, files: dict[str, str]) -> None:
    for rel, text in files.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)


def test_checker_finds_a_cycle_through_relative_and_from_package_imports(tmp_path):
    _write(tmp_path, {
        "pkg/__init__.py": "",
        "pkg/a.py": "from . import b\n",
        "pkg/b.py": "from pkg.sub import c\n",
        "pkg/sub/__init__.py": "",
        "pkg/sub/c.py": "import os\nif True:\n    from ..a import x\n",
    })
    graph = import_graph(tmp_path, "pkg")
    assert graph["pkg.a"] == {"pkg.b"}
    assert graph["pkg.b"] == {"pkg.sub", "pkg.sub.c"}
    assert find_cycle(graph) == ["pkg.a", "pkg.b", "pkg.sub.c", "pkg.a"]


def test_checker_ignores_function_and_type_checking_imports(tmp_path):
    _write(tmp_path, {
        "pkg/__init__.py": "from pkg.a import A\n",
        "pkg/a.py": ("from typing import TYPE_CHECKING\nimport typing\nfrom pkg import b\n"
                     "if TYPE_CHECKING:\n    from pkg.c import C\n"
                     "if typing.TYPE_CHECKING:\n    import pkg.c\n"
                     "A = 1\n"),
        "pkg/b.py": "def f():\n    from pkg.a import A\n    return A\n",
        "pkg/c.py": "from pkg.a import A\n",
    })
    graph = import_graph(tmp_path, "pkg")
    # pkg/__init__ -> pkg.a -> (pkg runs already: its own parent) b; c -> a is one-way
    assert graph == {"pkg": {"pkg.a"}, "pkg.a": {"pkg.b"}, "pkg.b": set(), "pkg.c": {"pkg.a"}}
    assert find_cycle(graph) is None


@pytest.mark.parametrize("line", ["import fastapi", "from server.app import create_app",
                                  "try:\n    import viser\nexcept ImportError:\n    viser = None"])
def test_checker_sees_web_layer_imports(tmp_path, line):
    _write(tmp_path, {"m.py": line + "\n"})
    nodes = module_level_imports(ast.parse((tmp_path / "m.py").read_text()))
    names = [a.name for n in nodes if isinstance(n, ast.Import) for a in n.names]
    names += [n.module for n in nodes if isinstance(n, ast.ImportFrom)]
    assert any(name.split(".")[0] in WEB_LAYER for name in names)


def test_every_level_scan_sees_function_and_type_checking_imports(tmp_path):
    _write(tmp_path, {
        "pkg/__init__.py": "",
        "pkg/a.py": ("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from pkg.b import B\n"
                     "def f():\n    from pkg import c\n    return c\n"
                     "class K:\n    def m(self):\n        import pkg.b\n"),
        "pkg/b.py": "B = 1\n",
        "pkg/c.py": "",
    })
    edges = {(a, b, level) for a, b, level, _ in edges_at_every_level(tmp_path, "pkg")}
    assert edges == {("pkg.a", "pkg.b", "type_checking"), ("pkg.a", "pkg.c", "function"), ("pkg.a", "pkg.b", "function")}
