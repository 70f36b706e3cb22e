"""Validation failures as ``{"field", "message"}`` entries — one place for the CLI and the API.

The errors and their locations come from :mod:`sim_core.errors` (``{"loc": tuple, "msg": str}``);
this module only spells a location as the dotted field path users see.
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from pydantic import ValidationError

from sim_core.errors import ParameterError, error_locations, field_path, validation_errors

__all__ = ["describe_error", "describe_errors", "error_list", "field_path", "format_errors"]


def _entry(error: dict[str, Any]) -> dict[str, str]:
    return {"field": field_path(error["loc"]) or "(body)", "message": str(error["msg"])}


def describe_errors(errors: Sequence[dict[str, Any]], body: Any = None) -> list[dict[str, str]]:
    """``{"field", "message"}`` of every pydantic error dict (``body``: the submitted document, if known)."""
    return [_entry(e) for e in validation_errors(list(errors), body)]


def describe_error(err: dict[str, Any], body: Any = None) -> dict[str, str]:
    """``{"field", "message"}`` of one pydantic error dict (see :func:`describe_errors`)."""
    return describe_errors([err], body)[0]


def error_list(exc: Exception, body: Any = None) -> list[dict[str, str]]:
    """``[{"field": "vehicle.mass_kg", "message": "..."}]``: every error of a validation or parameter error.

    ``body`` is the submitted document, when known, so that paths match its keys. Any other
    exception is one entry for the field ``(input)``.
    """
    if not isinstance(exc, (ValidationError, ParameterError)):
        return [{"field": "(input)", "message": str(exc)}]
    return [_entry(e) for e in error_locations(exc, body)]


def format_errors(exc: Exception, body: Any = None) -> str:
    """One line per error: ``field: message``."""
    return "\n".join(f"{e['field']}: {e['message']}" for e in error_list(exc, body))
