"""Turn validation failures into messages that name the field."""
from __future__ import annotations

from typing import Any

from pydantic import ValidationError

from sim_core.errors import ParameterError


def field_path(loc: tuple[Any, ...]) -> str:
    """Dotted path of a pydantic error location, dropping union-tag entries (``controller.lqr.x`` -> ``controller.x``)."""
    parts: list[str] = []
    for item in loc:
        if isinstance(item, int):
            parts.append(f"[{item}]")
        else:
            parts.append(("." if parts else "") + str(item))
    return "".join(parts)


def error_list(exc: Exception) -> list[dict[str, str]]:
    """``[{"field": "vehicle.mass_kg", "message": "..."}]`` for a validation or parameter error."""
    if isinstance(exc, ValidationError):
        out = []
        for err in exc.errors(include_url=False):
            msg = err.get("msg", "invalid")
            if msg.startswith("Value error, "):
                msg = msg[len("Value error, "):]
            out.append({"field": field_path(tuple(err.get("loc", ()))) or "(body)", "message": msg})
        return out
    if isinstance(exc, ParameterError):
        return [{"field": exc.field, "message": exc.reason}]
    return [{"field": "(input)", "message": str(exc)}]


def format_errors(exc: Exception) -> str:
    """One line per error: ``field: message``."""
    return "\n".join(f"{e['field']}: {e['message']}" for e in error_list(exc))
