"""The module-level import graph of ``sim_core`` has no cycle, and the core imports no web layer.

The graph is built from the source with :mod:`ast`, not by importing: an edge ``a -> b`` means
that executing module ``a``'s top level imports ``b``. Imports inside functions (deliberately lazy
ones, such as python-control or matplotlib) and inside ``if TYPE_CHECKING:`` blocks are not
edges; imports inside module-level ``if``/``try``/``with`` blocks and class bodies are.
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
