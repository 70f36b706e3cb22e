"""Where the compiled kernels are cached on disk: each function's folder is keyed on the sources it is made of.

numba's own cache checks only the source of the file that defines a function, not the functions
it calls from other files nor the module-level constants (layout offsets, limits) it froze into
its machine code. Here each compiled function of ``sim_core`` gets a cache folder keyed on its
**source closure**, found from the source with :mod:`ast` (nothing is imported):

1. the file defining the function (all of it: any edit there recompiles the module's functions,
   as numba's own check would);
2. for every global name the function's code reads, the module-level statements binding it in
   that file: a ``def``/``class`` (names read in its decorators, defaults and body, and modules
   its body imports), an assignment (names read in its value), or an import; an import
   ``from m import name`` continues at ``name`` in ``m`` (a file of its own in the closure), an
   imported module (``import m``, ``from pkg import m``) brings all of ``m``;
3. names read by module-level statements that bind nothing (calls, loops) count for every name
   of their module, and so does everything when a module rebinds globals from a function
   (``global``) or star-imports;
4. :mod:`sim_core` itself (it sets the compiler's target), this module (the keying rule), and any
   module that registers compiler extensions (``overload``, ``lower_builtin``, …).

A compiled function reaches code and constants only through its module's globals, so any edit
that can change its machine code selects a new folder, and an edit that cannot leaves it where it
was. That is what keeps the edit-compile loop short: after an edit to one control law only that
law, the dispatch in :mod:`sim_core.controllers.kernel` and the loop functions that call the
dispatch compile again; the other laws, the shared math, the mixer and the RK4 lane kernel load
from the cache, and numba links what it loaded into the recompiled functions (it keeps their LLVM
bitcode for that), giving the machine code of a clean build.

Limits of the rule: no constant frozen into a kernel may come from a data file, and no module may
assign another module's globals (``other.CONSTANT = …``).

The folders are ``<root>/<module>-<first 16 hex digits of the key>``, ``<root>`` being
``$NUMBA_CACHE_DIR`` when set, else ``~/.cache/quadsat/numba`` (under ``$XDG_CACHE_HOME`` when
set). :mod:`sim_core` installs :class:`SourceClosureLocator` through numba's
``NUMBA_CACHE_LOCATOR_CLASSES`` (an explicit value wins); functions outside ``sim_core`` keep
numba's own locators. ``tests/test_warmup.py`` checks the keys and that an edited constant in
another module reaches an already cached function.
"""
from __future__ import annotations

import ast
import dataclasses
import functools
import hashlib
import os
import pickle
import tempfile
import types
from collections.abc import Iterable
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent
"""The ``sim_core`` folder these kernels come from."""

NUMBA_LOCATORS = ("UserProvidedCacheLocator", "InTreeCacheLocator", "UserWideCacheLocator", "IPythonCacheLocator",
                  "ZipCacheLocator")
"""numba's own locators, tried after :class:`SourceClosureLocator` (for functions outside ``sim_core``)."""

LOCATOR_SETTING = ",".join((f"{__name__}.SourceClosureLocator", *NUMBA_LOCATORS))
"""The value :mod:`sim_core` gives ``NUMBA_CACHE_LOCATOR_CLASSES``."""

WHOLE = "*"
"""A name standing for every name of a module (an imported module object)."""

EXTENSION_MARKERS = ("overload", "lower_builtin", "type_callable", "register_model", "typeof_impl", "lower_cast")
"""Decorators that register compiler extensions: a module using one is part of every key."""


def cache_root() -> Path:
    """The folder holding every function's cache folder.

    Returns
    -------
    Path
        ``$NUMBA_CACHE_DIR`` when set, else ``~/.cache/quadsat/numba`` (``$XDG_CACHE_HOME/quadsat/numba``
        when that is set).
    """
    if os.environ.get("NUMBA_CACHE_DIR"):
        return Path(os.environ["NUMBA_CACHE_DIR"])
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "quadsat" / "numba"


def module_name(path: Path, package: Path = PACKAGE_DIR) -> str | None:
    """Dotted name of the module in file ``path`` of ``package`` (None outside it).

    Parameters
    ----------
    path : Path
        A ``.py`` file.
    package : Path
        The package folder (default: this ``sim_core``).

    Returns
    -------
    str or None
        e.g. ``"sim_core.controllers.lqr"``; a package's ``__init__.py`` gives the package's name.
    """
    try:
        parts = list(Path(path).resolve().relative_to(Path(package).resolve()).with_suffix("").parts)
    except ValueError:
        return None
    if parts and parts[-1] == "__init__":
        parts.pop()
    return ".".join([Path(package).name, *parts])


def module_file(name: str, package: Path = PACKAGE_DIR) -> Path | None:
    """The source file of dotted module ``name`` in ``package`` (None when it is not one of its modules).

    Parameters
    ----------
    name : str
        Dotted module name, e.g. ``"sim_core.layout"``.
    package : Path
        The package folder (default: this ``sim_core``).

    Returns
    -------
    Path or None
    """
    parts = name.split(".")
    if parts[0] != Path(package).name:
        return None
    base = Path(package).joinpath(*parts[1:])
    for candidate in (base.with_suffix(".py"), base / "__init__.py"):
        if candidate.is_file():
            return candidate
    return None


@dataclasses.dataclass(frozen=True)
class ModuleBindings:
    """What the module-level statements of one file bind, and what they read.

    Attributes
    ----------
    reads : dict
        Bound name -> the names its binding statements read in this file.
    imports : dict
        Bound name -> ``(file, name)`` pairs it comes from (``name`` is :data:`WHOLE` for a module).
    files : dict
        Bound name -> files a function or class body imports.
    unbound_reads : frozenset of str
        Names read by statements that bind nothing (they count for every name).
    """

    reads: dict[str, frozenset[str]]
    imports: dict[str, frozenset[tuple[str, str]]]
    files: dict[str, frozenset[str]]
    unbound_reads: frozenset[str]


def _names_read(node: ast.AST) -> set[str]:
    """Names ``node`` reads: ``"x"`` for a bare ``x``, ``"x.attr"`` where ``x`` is only read as ``x.attr``."""
    return _scan(node)[0]


def _scan(node: ast.AST) -> tuple[set[str], list[ast.Import | ast.ImportFrom]]:
    """:func:`_names_read` of ``node`` and the import statements in it (one walk)."""
    qualified: dict[int, str] = {}
    names: list[ast.Name] = []
    imports: list[ast.Import | ast.ImportFrom] = []
    for n in ast.walk(node):
        if isinstance(n, ast.Name):
            names.append(n)
        elif isinstance(n, ast.Attribute):
            if isinstance(n.value, ast.Name):
                qualified[id(n.value)] = f"{n.value.id}.{n.attr}"
        elif isinstance(n, (ast.Import, ast.ImportFrom)):
            imports.append(n)
    return {qualified.get(id(n), n.id) for n in names}, imports


def _import_pairs(node: ast.Import | ast.ImportFrom, module: str, is_package: bool,
                  package: Path) -> dict[str, set[tuple[str, str]]]:
    """Bound name -> ``(file, name)`` for one import statement (only modules of ``package``)."""
    out: dict[str, set[tuple[str, str]]] = {}
    if isinstance(node, ast.Import):
        for alias in node.names:
            file = module_file(alias.name, package)
            if file is not None:
                out.setdefault(alias.asname or alias.name.split(".")[0], set()).add((str(file), WHOLE))
        return out
    if node.level:
        base = module.split(".") if is_package else module.split(".")[:-1]
        base = base[: len(base) - (node.level - 1)]
        source = ".".join(base + ([node.module] if node.module else []))
    else:
        source = node.module or ""
    for alias in node.names:
        submodule = module_file(f"{source}.{alias.name}", package)
        if submodule is not None:
            out.setdefault(alias.asname or alias.name, set()).add((str(submodule), WHOLE))
            continue
        file = module_file(source, package)
        if file is not None:
            out.setdefault(alias.asname or alias.name, set()).add((str(file), alias.name))
    return out


def _local_import_files(nodes: list[ast.Import | ast.ImportFrom], module: str, is_package: bool,
                        package: Path) -> set[str]:
    return {f for n in nodes for pairs in _import_pairs(n, module, is_package, package).values() for f, _ in pairs}


def _targets(node: ast.AST) -> set[str]:
    return {n.id for n in ast.walk(node) if isinstance(n, ast.Name)}


BINDINGS_VERSION = 1
"""Version of the :class:`ModuleBindings` kept on disk (bump when :func:`_parse_bindings` changes)."""


@functools.lru_cache(maxsize=1024)
def _bindings(path: str, package: str, stamp: tuple[int, int]) -> ModuleBindings:
    # ``stamp`` (mtime, size) keeps an edited file from answering with its old bindings. Parsing
    # the modules a kernel reaches takes about a second, so the bindings are kept on disk under the
    # digest of the file's text (and of this module's, which says how they are found).
    del stamp
    text = Path(path).read_bytes()
    key = hashlib.sha256(b"%d\0%s\0%s\0" % (BINDINGS_VERSION, package.encode(), path.encode())
                         + _digest(__file__, _stamp(__file__)) + text).hexdigest()
    kept = cache_root() / "bindings" / f"{key}.pickle"
    try:
        return pickle.loads(kept.read_bytes())
    except (OSError, pickle.UnpicklingError, EOFError, AttributeError, TypeError):
        pass
    found = _parse_bindings(path, package, text)
    try:
        kept.parent.mkdir(parents=True, exist_ok=True)
        partial = kept.with_suffix(f".{os.getpid()}.tmp")
        partial.write_bytes(pickle.dumps(found))
        os.replace(partial, kept)
    except OSError:
        pass
    return found


def _parse_bindings(path: str, package: str, text: bytes) -> ModuleBindings:
    file, root = Path(path), Path(package)
    tree = ast.parse(text, filename=path)
    module = module_name(file, root) or ""
    is_package = file.name == "__init__.py"
    reads: dict[str, set[str]] = {}
    imports: dict[str, set[tuple[str, str]]] = {}
    files: dict[str, set[str]] = {}
    unbound: set[str] = set()
    everything = b"global " in text and any(isinstance(n, ast.Global) for n in ast.walk(tree))

    def visit(statements: list[ast.stmt]) -> None:
        nonlocal everything
        for node in statements:
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                if isinstance(node, ast.ImportFrom) and any(a.name == "*" for a in node.names):
                    everything = True
                for name, pairs in _import_pairs(node, module, is_package, root).items():
                    imports.setdefault(name, set()).update(pairs)
            elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                names, local_imports = _scan(node)
                reads.setdefault(node.name, set()).update(names - {node.name})
                files.setdefault(node.name, set()).update(_local_import_files(local_imports, module, is_package, root))
            elif isinstance(node, (ast.Assign, ast.AnnAssign, ast.AugAssign)):
                targets = node.targets if isinstance(node, ast.Assign) else [node.target]
                bound = set().union(*(_targets(t) for t in targets))
                value = _names_read(node.value) if node.value is not None else set()
                if not all(isinstance(t, (ast.Name, ast.Tuple, ast.List)) for t in targets):
                    unbound.update(value | bound)  # attribute or item assignment: a side effect
                for name in bound:
                    reads.setdefault(name, set()).update(value - {name} if not isinstance(node, ast.AugAssign)
                                                         else value)
            elif isinstance(node, ast.If):
                unbound.update(_names_read(node.test))
                visit(node.body)
                visit(node.orelse)
            elif isinstance(node, (ast.Try, ast.TryStar)):
                visit(node.body)
                for handler in node.handlers:
                    if handler.type is not None:
                        unbound.update(_names_read(handler.type))
                    visit(handler.body)
                visit(node.orelse)
                visit(node.finalbody)
            elif isinstance(node, (ast.With, ast.AsyncWith)):
                for item in node.items:
                    unbound.update(_names_read(item.context_expr))
                visit(node.body)
            elif isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant):
                continue  # a docstring
            else:  # loops, calls, deletions: whatever they read may shape any global
                names, local_imports = _scan(node)
                unbound.update(names)
                files.setdefault("", set()).update(_local_import_files(local_imports, module, is_package, root))

    visit(tree.body)
    if everything:
        unbound.update(reads, imports)
    return ModuleBindings({k: frozenset(v) for k, v in reads.items()},
                          {k: frozenset(v) for k, v in imports.items()},
                          {k: frozenset(v) for k, v in files.items()}, frozenset(unbound))


def _stamp(path: Path | str) -> tuple[int, int]:
    st = os.stat(path)
    return st.st_mtime_ns, st.st_size


def bindings(path: Path, package: Path = PACKAGE_DIR) -> ModuleBindings:
    """The :class:`ModuleBindings` of the file ``path`` (parsed once per version of the file).

    Parameters
    ----------
    path : Path
        A module of ``package``.
    package : Path
        The package folder (default: this ``sim_core``).

    Returns
    -------
    ModuleBindings
    """
    path = Path(path).resolve()
    return _bindings(str(path), str(Path(package).resolve()), _stamp(path))


def code_names(code: types.CodeType) -> set[str]:
    """Every global (and attribute) name a code object and the code nested in it read.

    Parameters
    ----------
    code : code object
        e.g. ``function.__code__``.

    Returns
    -------
    set of str
    """
    names = set(code.co_names)
    for const in code.co_consts:
        if isinstance(const, types.CodeType):
            names |= code_names(const)
    return names


def source_closure(path: Path, names: Iterable[str], package: Path = PACKAGE_DIR) -> tuple[Path, ...]:
    """The files code of module ``path`` reading ``names`` can depend on (see the module docstring).

    Parameters
    ----------
    path : Path
        A module of ``package``.
    names : iterable of str
        Global names the code reads (a module-level name, :func:`code_names` of a function, or
        ``"module.attribute"``); :data:`WHOLE` for all of the module.
    package : Path
        The package folder (default: this ``sim_core``).

    Returns
    -------
    tuple of Path
        Sorted; always holds ``path``, the package's ``__init__.py`` and this module's counterpart.
    """
    package = Path(package).resolve()
    start = str(Path(path).resolve())
    found: dict[str, ModuleBindings] = {}

    def bound(file: str) -> ModuleBindings:
        b = found.get(file)
        if b is None:
            b = found[file] = _bindings(file, str(package), _stamp(file))
        return b

    seen: set[tuple[str, str]] = set()
    todo = [(start, name) for name in names]
    todo += [(str(extra), WHOLE) for extra in (package / "__init__.py", package / Path(__file__).name) if extra.is_file()]
    while todo:
        file, name = todo.pop()
        if (file, name) in seen:
            continue
        seen.add((file, name))
        b = found.get(file)
        if b is None:
            b = bound(file)
            todo.extend((file, n) for n in b.unbound_reads)
            todo.extend((f, WHOLE) for f in b.files.get("", ()))
        if name == WHOLE:
            wanted = set(b.reads) | set(b.imports)
        elif "." in name:  # ``x.attr``: an attribute of an imported module is that module's name ``attr``
            head, attr = name.split(".", 1)
            for f, n in b.imports.get(head, ()):
                todo.append((f, attr if n == WHOLE and attr in _names_bound(bound(f)) else n))
            wanted = {head} - set(b.imports)
        else:
            wanted = {name}
        for n in wanted:
            todo.extend((file, m) for m in b.reads.get(n, ()))
            todo.extend(b.imports.get(n, ()))
            todo.extend((f, WHOLE) for f in b.files.get(n, ()))
    files = {file for file, _ in seen}
    files.update(p for p in _package_files(str(package)) if _registers_extensions(p))
    return tuple(sorted(Path(f) for f in files))


def _names_bound(b: ModuleBindings) -> set[str]:
    return set(b.reads) | set(b.imports)


@functools.lru_cache(maxsize=64)
def _package_files(package: str) -> tuple[str, ...]:
    return tuple(str(p) for p in sorted(Path(package).rglob("*.py")))


def _registers_extensions(path: str) -> bool:
    try:
        return _registers_extensions_at(path, _stamp(path))
    except FileNotFoundError:  # removed since the package was listed
        return False


@functools.lru_cache(maxsize=4096)
def _registers_extensions_at(path: str, stamp: tuple[int, int]) -> bool:
    del stamp
    text = Path(path).read_bytes()
    return Path(path).name != Path(__file__).name and any(marker.encode() in text for marker in EXTENSION_MARKERS)


@functools.lru_cache(maxsize=4096)
def _digest(path: str, stamp: tuple[int, int]) -> bytes:
    del stamp
    return hashlib.sha256(Path(path).read_bytes()).digest()


def cache_key(path: Path, names: Iterable[str], package: Path = PACKAGE_DIR) -> str:
    """Hash of the relative paths and texts of :func:`source_closure` (hex).

    Parameters
    ----------
    path : Path
        A module of ``package``.
    names : iterable of str
        Global names the code reads.
    package : Path
        The package folder (default: this ``sim_core``).

    Returns
    -------
    str
        40 hex digits; an edit to any file of the closure changes it.
    """
    package = Path(package).resolve()
    digest = hashlib.sha1()
    for file in source_closure(path, names, package):
        digest.update(file.relative_to(package).as_posix().encode() + b"\0" + _digest(str(file), _stamp(file)))
    return digest.hexdigest()


def function_cache_key(function: types.FunctionType, package: Path = PACKAGE_DIR) -> str:
    """:func:`cache_key` of a Python function of ``package`` (a compiled function's ``py_func``).

    Parameters
    ----------
    function : function
        Defined in a module of ``package``.
    package : Path
        The package folder (default: this ``sim_core``).

    Returns
    -------
    str
    """
    return cache_key(Path(function.__code__.co_filename), _start_names(function), package)


def _start_names(function: types.FunctionType) -> set[str]:
    # A module-level function starts at its own binding (which knows ``module.attribute`` reads);
    # a nested one at the names its code reads.
    if "<locals>" not in function.__qualname__:
        return {function.__name__}
    return code_names(function.__code__)


class SourceClosureLocator:
    """numba cache locator of the functions of ``sim_core``: a folder keyed on :func:`function_cache_key`.

    It has the methods of numba's ``_CacheLocator`` (numba calls them; this module needs no numba).

    Parameters
    ----------
    py_func : function
        The compiled function's Python function.
    py_file : str
        Its file.
    """

    def __init__(self, py_func: types.FunctionType, py_file: str) -> None:
        self._py_file = py_file
        self._lineno = py_func.__code__.co_firstlineno
        self._key = cache_key(Path(py_file), _start_names(py_func))
        self._cache_path = str(cache_root() / f"{module_name(Path(py_file))}-{self._key[:16]}")

    def ensure_cache_path(self) -> None:
        """Create the folder; raises OSError when it cannot be written."""
        os.makedirs(self._cache_path, exist_ok=True)
        tempfile.TemporaryFile(dir=self._cache_path).close()

    def get_cache_path(self) -> str:
        """The folder of this function's index and data files."""
        return self._cache_path

    def get_source_stamp(self) -> str:
        """The source closure key: an index written for other sources is ignored."""
        return self._key

    def get_disambiguator(self) -> str:
        """The first line of the function (two functions of one name in one module stay apart)."""
        return str(self._lineno)

    @classmethod
    def from_function(cls, py_func: types.FunctionType, py_file: str) -> SourceClosureLocator | None:
        """The locator of ``py_func`` when it belongs to ``sim_core`` and its folder is writable, else None.

        numba tries its locator classes in order with this constructor; None passes the function on
        to the next one.

        Parameters
        ----------
        py_func : function
            The compiled function's Python function.
        py_file : str
            Its source file.

        Returns
        -------
        SourceClosureLocator or None
            None for a function outside ``sim_core``, a file that does not exist (e.g. an interactive
            session) or a cache folder that cannot be written.
        """
        if module_name(Path(py_file)) is None or not os.path.isfile(py_file):
            return None
        self = cls(py_func, py_file)
        try:
            self.ensure_cache_path()
        except OSError:
            return None
        return self
