"""Every public function and class of ``sim_core`` has a numpydoc docstring that documents its parameters.

In the manner of python-control's ``docstrings_test.py``: each public module of ``sim_core`` is
imported, its public functions, classes and their public methods (those defined there, compiled
ones through their Python function) are collected, and each docstring is parsed with numpydoc's
own parser (``numpydoc.docscrape``). A docstring must exist; a function taking parameters (other
than ``self`` / ``cls``) must have a ``Parameters`` section naming every one of them and no other,
and one annotated to return a value must say what in ``Returns`` (or ``Yields``). A one-line
docstring is enough for a function without parameters, and for a property.

The failure lists every offender as ``module:line qualname: problem``, so they can be fixed in one go.
"""
from __future__ import annotations

import importlib
import inspect
import pkgutil
import sys
import warnings
from collections.abc import Iterator
from pathlib import Path

import pytest
from numpydoc.docscrape import NumpyDocString

import sim_core  # noqa: E402

PACKAGE = "sim_core"
SKIP_MODULES: tuple[str, ...] = ()
IGNORED_PARAMETERS = {"self", "cls"}


def public_modules() -> list[str]:
    names = [PACKAGE]
    for info in pkgutil.walk_packages(sim_core.__path__, prefix=f"{PACKAGE}."):
        if not any(part.startswith("_") for part in info.name.split(".")[1:]):
            names.append(info.name)
    return sorted(names)


def _python_function(obj):
    """The Python function of a plain function, a compiled (numba) function or a staticmethod/classmethod."""
    obj = getattr(obj, "py_func", obj)
    obj = getattr(obj, "__func__", obj)
    return obj if inspect.isfunction(obj) else None


def public_callables() -> Iterator[tuple[str, str, object, str]]:
    """``(module, qualname, object, kind)`` of every public function, class and public method."""
    for module_name in public_modules():
        module = importlib.import_module(module_name)
        for name, value in vars(module).items():
            if name.startswith("_"):
                continue
            function = _python_function(value)
            if function is not None and function.__module__ == module_name:
                yield module_name, name, function, "function"
            elif inspect.isclass(value) and value.__module__ == module_name:
                yield module_name, name, value, "class"
                for attr, member in vars(value).items():
                    if attr.startswith("_") or attr in ("model_config", "model_fields", "model_post_init"):  # pydantic's
                        continue
                    if isinstance(member, property) or type(member).__name__ == "cached_property":
                        yield module_name, f"{name}.{attr}", member, "property"
                        continue
                    method = _python_function(member)
                    if method is not None and method.__name__ != "<lambda>":  # a dataclass field's default
                        yield module_name, f"{name}.{attr}", method, "method"


def _documented_names(doc: NumpyDocString, section: str) -> set[str]:
    names = set()
    for param in doc[section]:
        for part in param.name.split(","):
            names.add(part.strip().lstrip("*"))
    return names


def problems_of(obj, kind: str) -> list[str]:
    """What is wrong with the docstring of ``obj`` (empty when nothing)."""
    target = obj.fget if kind == "property" and isinstance(obj, property) else getattr(obj, "func", obj)
    text = inspect.getdoc(target)
    if not text or not text.strip():
        return ["no docstring"]
    if kind in ("property", "class"):
        return []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # numpydoc warns about unknown sections; the checks below decide
        try:
            doc = NumpyDocString(text)
        except Exception as exc:  # noqa: BLE001 - numpydoc's parser error is the finding
            return [f"not numpydoc ({exc})"]
    try:
        signature = inspect.signature(target)
    except (TypeError, ValueError):
        return []
    params = [p.name for p in signature.parameters.values() if p.name not in IGNORED_PARAMETERS]
    found = []
    if params:
        documented = _documented_names(doc, "Parameters") | _documented_names(doc, "Other Parameters")
        missing = [p for p in params if p not in documented]
        if missing:
            found.append("parameters not documented in a numpydoc Parameters section: " + ", ".join(missing))
        extra = sorted(documented - set(params) - {"args", "kwargs"})
        if extra:
            found.append("documents parameters it does not have: " + ", ".join(extra))
    returns = signature.return_annotation
    if returns not in (inspect.Signature.empty, None, "None") and params and not (doc["Returns"] or doc["Yields"]):
        found.append("no Returns section")
    return found


def offenders() -> list[str]:
    out = []
    for module, qualname, obj, kind in public_callables():
        if module in SKIP_MODULES:
            continue
        target = obj.fget if isinstance(obj, property) else getattr(obj, "func", obj)
        try:
            line = inspect.getsourcelines(target)[1]
        except (OSError, TypeError):
            line = 0
        for problem in problems_of(obj, kind):
            out.append(f"{module.replace('.', '/')}.py:{line} {qualname}: {problem}")
    return out


DEBT = Path(__file__).parent / "data" / "docstring_debt.txt"
"""Offenders that predate this test (``module qualname: problem``, no line numbers), to be fixed and
struck off; ``python tests/test_docstrings.py --write-debt`` rewrites it from the tree."""


def _key(offender: str) -> str:
    where, rest = offender.split(" ", 1)
    return f"{where.rsplit(':', 1)[0]} {rest}"


def test_every_public_function_of_sim_core_has_a_numpydoc_docstring_documenting_its_parameters():
    found = offenders()
    debt = {line.strip() for line in DEBT.read_text().splitlines() if line.strip() and not line.startswith("#")}
    new = [o for o in found if _key(o) not in debt]
    assert not new, (f"{len(new)} public functions of sim_core lack a numpydoc docstring (or document parameters "
                     f"they do not have):\n" + "\n".join(new))
    fixed = sorted(debt - {_key(o) for o in found})
    assert not fixed, (f"{len(fixed)} entries of {DEBT.name} are fixed: strike them off (or run "
                       f"`python tests/test_docstrings.py --write-debt`):\n" + "\n".join(fixed))


# --- the checker itself --------------------------------------------------------------------------
def _good(a: int, b: float = 1.0) -> float:
    """Sum.

    Parameters
    ----------
    a : int
        First.
    b : float
        Second.

    Returns
    -------
    float
    """
    return a + b


def _prose(a: int, b: float) -> float:
    """Sum of ``a`` and ``b``, described in prose only."""
    return a + b


def _stale(a: int) -> None:
    """Nothing.

    Parameters
    ----------
    a, c : int
        Inputs.
    """


@pytest.mark.parametrize("function, expected", [
    (_good, []),
    (_prose, ["parameters not documented in a numpydoc Parameters section: a, b", "no Returns section"]),
    (_stale, ["documents parameters it does not have: c"]),
    (lambda: None, ["no docstring"]),
])
def test_the_checker_finds_what_is_missing(function, expected):
    assert problems_of(function, "function") == expected


if __name__ == "__main__" and sys.argv[1:] == ["--write-debt"]:
    DEBT.write_text("# Docstrings tests/test_docstrings.py still asks for (module qualname: problem); strike off when fixed.\n"
                    + "".join(f"{k}\n" for k in sorted({_key(o) for o in offenders()})))
