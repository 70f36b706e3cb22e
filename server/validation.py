"""Turn validation failures into messages that name the field — one place for the CLI and the API."""
from __future__ import annotations

import re
from typing import Any

from pydantic import ValidationError

from sim_core.errors import ParameterError

_LEADING_FIELD = re.compile(r"^([A-Za-z_]\w*(?:\.\w+)*): (.+)$", re.S)
_LEADING_NAME = re.compile(r"^([a-z]+_[a-z0-9_]+) ")


def field_path(loc: tuple[Any, ...]) -> str:
    """Dotted path of an error location: ``("vehicle", "inertia_kgm2", 2)`` -> ``vehicle.inertia_kgm2[2]``."""
    parts: list[str] = []
    for item in loc:
        if isinstance(item, int):
            parts.append(f"[{item}]")
        else:
            parts.append(("." if parts else "") + str(item))
    return "".join(parts)


def drop_union_tags(loc: tuple[Any, ...], body: Any) -> tuple[Any, ...]:
    """``controller.pd.tilt_max_deg`` -> ``controller.tilt_max_deg``: pydantic puts the tag of a
    discriminated union into the location; the submitted document has no such key."""
    out: list[Any] = []
    node = body
    for item in loc:
        if isinstance(node, dict) and item not in node and node.get("type") == item:
            continue
        out.append(item)
        if isinstance(node, dict):
            node = node.get(item)
        elif isinstance(node, list) and isinstance(item, int) and -len(node) <= item < len(node):
            node = node[item]
        else:
            node = None
    return tuple(out)


def describe_error(err: dict[str, Any], body: Any = None) -> dict[str, str]:
    """``{"field", "message"}`` of one pydantic error dict.

    Union tags are dropped from the path (when the submitted ``body`` is known), and model-level
    checks that name their field first (``"inertia_kgm2: must be ..."``) get that field in the path.
    """
    loc = tuple(err.get("loc", ()))
    if body is not None:
        loc = drop_union_tags(loc, body)
    message = str(err.get("msg", "invalid"))
    if message.startswith("Value error, "):
        message = message[len("Value error, "):]
    if err.get("type") == "value_error":
        named = _LEADING_FIELD.match(message)
        leading = _LEADING_NAME.match(message)
        if named and named.group(1).split(".")[0] not in loc:
            loc, message = loc + tuple(named.group(1).split(".")), named.group(2)
        elif leading and leading.group(1) not in loc:
            loc = loc + (leading.group(1),)
    return {"field": field_path(loc) or "(body)", "message": message}


def error_list(exc: Exception, body: Any = None) -> list[dict[str, str]]:
    """``[{"field": "vehicle.mass_kg", "message": "..."}]`` for a validation or parameter error.

    ``body`` is the submitted document, when known, so that paths match its keys.
    """
    if isinstance(exc, ValidationError):
        return [describe_error(err, body) for err in exc.errors(include_url=False)]
    if isinstance(exc, ParameterError):
        return [{"field": exc.field, "message": exc.reason}]
    return [{"field": "(input)", "message": str(exc)}]


def format_errors(exc: Exception, body: Any = None) -> str:
    """One line per error: ``field: message``."""
    return "\n".join(f"{e['field']}: {e['message']}" for e in error_list(exc, body))
