"""The one error type for physically impossible or malformed parameters, and the one conversion of
pydantic's validation errors into located messages.

A location is a tuple of keys and list indices into the submitted document, e.g.
``("vehicle", "inertia_kgm2")`` or ``("controllers", 0, "type")``. Every error a user sees, from the
CLI or the API, is a ``{"loc": tuple, "msg": str}`` built here.
"""
from __future__ import annotations

import re
from collections.abc import Iterable, Sequence
from typing import Any

from pydantic import ValidationError

Location = tuple[str | int, ...]

_PART = re.compile(r"([^.\[\]]+)|\[(-?\d+)\]")


def as_location(location: Location | str | Sequence[str | int]) -> Location:
    """A location tuple from a tuple or a dotted string.

    Parameters
    ----------
    location : tuple, str or sequence of str and int
        ``("controllers", 0, "type")`` or ``"controllers[0].type"``; list indices are written
        ``[i]`` in the string form.

    Returns
    -------
    tuple of str and int
        ``("controllers", 0, "type")`` for either example (a sequence is only turned into a tuple).
    """
    if isinstance(location, str):
        return tuple(int(index) if index else name for name, index in _PART.findall(location))
    return tuple(location)


def field_path(location: Sequence[str | int]) -> str:
    """Dotted path of a location, the inverse of :func:`as_location` on strings.

    Parameters
    ----------
    location : sequence of str and int
        Keys and list indices, e.g. ``("vehicle", "inertia_kgm2", 2)``.

    Returns
    -------
    str
        ``"vehicle.inertia_kgm2[2]"``; the empty string for the empty location.
    """
    parts: list[str] = []
    for item in location:
        if isinstance(item, int):
            parts.append(f"[{item}]")
        else:
            parts.append(("." if parts else "") + str(item))
    return "".join(parts)


class ParameterError(ValueError):
    """A parameter is invalid.

    Parameters
    ----------
    location : tuple or str
        Where the offending value is: a tuple of keys and indices, ``("vehicle", "mass_kg")``, or
        the same as a dotted string, ``"vehicle.mass_kg"``.
    message : str
        What is wrong with it, in words a user can act on.
    depends_on : tuple of str, optional
        For a rule over several fields (the thrust-to-weight ratio needs mass, thrust coefficient
        and top rotor speed): the fields it reads, most likely culprit first, so that a caller who
        knows which of them the user set can name that one (see :func:`relocate`).

    Attributes
    ----------
    location : tuple
    field : str
        The location as a dotted string.
    message, reason : str
        What is wrong (``reason`` is the older name).
    """

    def __init__(self, location: Location | str, message: str, depends_on: Sequence[str] = ()) -> None:
        self.location = as_location(location)
        self.message = message
        self.depends_on = tuple(depends_on)
        super().__init__(f"{self.field}: {message}" if self.location else message)

    @property
    def field(self) -> str:
        """The location as a dotted string (:func:`field_path`), e.g. ``"vehicle.mass_kg"``."""
        return field_path(self.location)

    @property
    def reason(self) -> str:
        """What is wrong, the same as ``message`` (the older name)."""
        return self.message

    @property
    def errors(self) -> list[dict[str, Any]]:
        """Every error carried, as ``{"loc", "msg"}`` (one here; several for :class:`ParameterErrors`)."""
        return [{"loc": self.location, "msg": self.message}]

    def within(self, *prefix: str | int) -> ParameterError:
        """The same error located under ``prefix`` (a parent object names its member's error).

        Parameters
        ----------
        *prefix : str or int
            Keys and indices of the parent, outermost first, e.g. ``"controllers", 0``.

        Returns
        -------
        ParameterError
            A new error at ``prefix + self.location`` with the same message and ``depends_on``.
        """
        return ParameterError(tuple(prefix) + self.location, self.message, self.depends_on)

    def __reduce__(self):  # picklable across process pools (the default would call __init__(str))
        return (type(self), (self.location, self.message, self.depends_on))


class ParameterErrors(ParameterError):
    """Several invalid parameters reported together; ``location`` and ``message`` are the first's."""

    def __init__(self, errors: Iterable[ParameterError | dict[str, Any]]) -> None:
        items = [e if isinstance(e, ParameterError) else ParameterError(e["loc"], e["msg"]) for e in errors]
        if not items:
            raise ValueError("ParameterErrors needs at least one error")
        self.items = items
        super().__init__(items[0].location, items[0].message, items[0].depends_on)
        self.args = ("\n".join(str(e) for e in items),)

    @property
    def errors(self) -> list[dict[str, Any]]:
        """Every error carried, as ``{"loc": tuple, "msg": str}``, in the order given."""
        return [{"loc": e.location, "msg": e.message} for e in self.items]

    def within(self, *prefix: str | int) -> ParameterErrors:
        """All the errors located under ``prefix`` (as :meth:`ParameterError.within` for each).

        Parameters
        ----------
        *prefix : str or int
            Keys and indices of the parent, outermost first.

        Returns
        -------
        ParameterErrors
            The moved errors, in the same order.
        """
        return ParameterErrors(e.within(*prefix) for e in self.items)

    def __reduce__(self):
        return (type(self), (self.items,))


def relocate(error: ParameterError, set_fields: Iterable[str]) -> ParameterError:
    """Name the field the user actually set among those a cross-field rule depends on.

    ``error.depends_on`` lists the fields the failed rule reads; the first of them in
    ``set_fields`` becomes the location. Errors without ``depends_on`` are returned unchanged.

    Parameters
    ----------
    error : ParameterError
        The error a validator raised.
    set_fields : iterable of str
        Names of the fields the user set (e.g. the overrides of a vehicle preset).

    Returns
    -------
    ParameterError
        A new error located at ``(name,)`` with the same message (and no ``depends_on``) when one
        of the fields the rule reads was set; else ``error`` itself.
    """
    chosen = set(set_fields)
    for name in error.depends_on:
        if name in chosen:
            return ParameterError((name,), error.message)
    return error


# --- pydantic --------------------------------------------------------------------------------------
def _strip(message: str) -> str:
    return message.removeprefix("Value error, ").removeprefix("Assertion failed, ")


def _walk(loc: Location, body: Any, named: int = 0) -> tuple[Location, Location | None]:
    """``(location in the submitted document, union member tag path or None)``.

    Pydantic puts union members into locations: the tag of a discriminated union
    (``controller.pd.tilt_max_deg``) and the type of a member of a plain union
    (``vehicle.inertia_kgm2.tuple[float, float, float][2]``); the document has neither. A
    discriminated tag is dropped and the path goes on; at a plain union the path stops (the error
    is about the union's value as a whole) and the rest is returned as the member's detail. The
    last ``named`` items are field names the error itself gives (a missing field, the fields of a
    model-level :class:`ParameterError`): they stay even where the document lacks them.
    """
    out: list[str | int] = []
    node = body
    tagged = None  # the node whose discriminated tag was just dropped
    for i, item in enumerate(loc):
        if i >= len(loc) - named:
            out.extend(loc[i:])
            break
        if isinstance(node, dict):
            if isinstance(item, str) and node.get("type") == item and tagged is not node:
                tagged = node  # discriminated union tag: always precedes the member's own fields
                continue
            if item in node:
                out.append(item)
                node = node[item]
                continue
            return tuple(out), tuple(loc[i:])  # a plain union member's tag (a type or class name)
        if isinstance(node, list) and isinstance(item, int) and -len(node) <= item < len(node):
            out.append(item)
            node = node[item]
            continue
        if isinstance(item, str) and node is not None:
            return tuple(out), tuple(loc[i:])  # a plain union at a list or a scalar
        out.append(item)
        node = None
    return tuple(out), None


def _raw(err: dict[str, Any]) -> list[tuple[Location, str, int]]:
    """``(location, message, named)`` of one pydantic error: a model-level :class:`ParameterError`'s
    fields moved into the path; ``named`` counts the trailing items the error names itself."""
    loc = tuple(err.get("loc", ()))
    cause = (err.get("ctx") or {}).get("error")
    if isinstance(cause, ParameterError):
        return [(loc + tuple(e["loc"]), e["msg"], len(e["loc"])) for e in cause.errors]
    return [(loc, _strip(str(err.get("msg", "invalid"))), 1 if err.get("type") == "missing" else 0)]


def validation_errors(errors: Any, body: Any = None) -> list[dict[str, Any]]:
    """Every pydantic error as ``{"loc": tuple, "msg": str}``, located in the submitted document.

    Parameters
    ----------
    errors : pydantic.ValidationError or list of pydantic error dicts
        What pydantic reported.
    body : optional
        The submitted document. With it, union tags are dropped from locations and the errors of
        a plain union's members become one error at the union, saying what each member needed.

    Returns
    -------
    list of dict
        ``{"loc": tuple, "msg": str}`` per distinct error, in pydantic's order (duplicates dropped).

    Notes
    -----
    A model-level validator that raises :class:`ParameterError` puts its location under the
    model's (``vehicle`` + ``rotor_speed_max_rad_s``); its message is the error's message.
    """
    if isinstance(errors, ValidationError):
        errors = errors.errors(include_url=False)
    walked = [(*(_walk(raw, body, named) if body is not None else (raw, None)), msg)
              for err in errors for raw, msg, named in _raw(err)]
    tags: dict[Location, set[str]] = {}
    for loc, member, _ in walked:
        if member is not None:
            tags.setdefault(loc, set()).add(str(member[0]))
    out: list[dict[str, Any]] = []
    unions: dict[Location, list[tuple[Location, str]]] = {}
    for loc, member, msg in walked:
        if member is not None and len(tags[loc]) < 2:
            # not a union (its members each report): the input was reshaped by a validator, e.g.
            # the vehicle given as a preset name -> {"preset": name}; keep the whole path
            loc, member = loc + member, None
        if member is None:
            out.append({"loc": loc, "msg": msg})
            continue
        if loc not in unions:
            unions[loc] = []
            out.append({"loc": loc, "msg": None})
        unions[loc].append((member, msg))
    for item in out:
        if item["msg"] is None:
            item["msg"] = _union_message(unions[item["loc"]])
    return _unique(out)


def _union_message(members: list[tuple[Location, str]]) -> str:
    first: dict[str, str] = {}
    for member, msg in members:
        tag, detail = str(member[0]), field_path(member[1:])
        first.setdefault(tag, f"{detail} {msg}" if detail else msg)
    if len(first) == 1:
        return next(iter(first.values()))
    return "matches none of its accepted forms: " + "; ".join(f"{tag}: {msg}" for tag, msg in first.items())


def _unique(errors: list[dict[str, Any]]) -> list[dict[str, Any]]:
    seen = set()
    out = []
    for e in errors:
        key = (e["loc"], e["msg"])
        if key not in seen:
            seen.add(key)
            out.append(e)
    return out


def error_locations(exc: BaseException, body: Any = None) -> list[dict[str, Any]]:
    """The located errors of any exception, as the CLI and API report them.

    Parameters
    ----------
    exc : BaseException
        A :class:`ParameterError` (its :attr:`~ParameterError.errors`), a pydantic
        ``ValidationError`` (:func:`validation_errors`) or anything else.
    body : optional
        The submitted document, passed to :func:`validation_errors`.

    Returns
    -------
    list of dict
        ``[{"loc": tuple, "msg": str}, ...]``; other exceptions give one entry with an empty
        location and ``str(exc)``.
    """
    if isinstance(exc, ParameterError):
        return exc.errors
    if isinstance(exc, ValidationError):
        return validation_errors(exc, body)
    return [{"loc": (), "msg": str(exc)}]


def from_validation_error(exc: Any, prefix: Location = (), body: Any = None) -> ParameterErrors:
    """All of a pydantic ``ValidationError``'s errors as one :class:`ParameterErrors` under ``prefix``.

    Parameters
    ----------
    exc : pydantic.ValidationError or list of pydantic error dicts
        What pydantic reported.
    prefix : tuple of str and int
        Location of the validated object in the enclosing document.
    body : optional
        The submitted document (see :func:`validation_errors`).

    Returns
    -------
    ParameterErrors
        One :class:`ParameterError` per located error, at ``prefix + loc``.

    Raises
    ------
    ValueError
        If ``exc`` carries no errors (:class:`ParameterErrors` needs at least one).
    """
    return ParameterErrors(ParameterError(tuple(prefix) + e["loc"], e["msg"]) for e in validation_errors(exc, body))
