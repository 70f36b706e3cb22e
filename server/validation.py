"""Validation failures as ``{"field", "message"}`` entries — one place for the CLI and the API.

The errors and their locations come from :mod:`sim_core.errors` (``{"loc": tuple, "msg": str}``);
this module only spells a location as the dotted field path users see.
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from pydantic import ValidationError

from sim_core.errors import ParameterError, error_locations, field_path, validation_errors

__all__ = ["check_members", "describe_error", "describe_errors", "error_list", "field_path", "format_errors",
           "member_errors"]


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


PLANTS_AT_ONCE = 256  # a sweep's plants checked together; one by one only in a group with an impossible one


def check_members(spec: Any) -> None:
    """Check every member of a batch before any is flown, as ``POST /api/batches`` and ``quadsat
    batch`` both do: the controller can be designed, every member is a valid scenario (a Monte
    Carlo draws no impossible plant, a sweep value makes a valid scenario) and all share the
    batch's time grid and divergence limits. A sweep re-checks the plant only when it sweeps a
    vehicle or plant field, and then :data:`PLANTS_AT_ONCE` members' plants at once
    (:func:`sim_core.scenario.plant_vectors`; one by one only to name the first impossible one), so
    10,000 values validate in about a second.

    Parameters
    ----------
    spec : sim_core.uncertainty.BatchSpec

    Raises
    ------
    ParameterError
        Every error, located in the batch document (``scenario.…``, ``monte_carlo.…``,
        ``sweep.values[i]``, ``sweep.parameter``).
    """
    from sim_core.errors import ParameterErrors
    from sim_core.scenario import plant_vectors
    from sim_core.simulate import build_controller
    from sim_core.uncertainty import check_draws, expand

    try:
        build_controller(spec.scenario)
        spec.scenario.plant_vehicle  # noqa: B018
        if spec.monte_carlo is not None:  # draws change the plant (and the satellite) only, never the time grid
            check_draws(spec)
            return
        members = expand(spec)
    except ParameterError as exc:  # every error, located in the batch document
        items = exc.items if isinstance(exc, ParameterErrors) else [exc]
        located = [e if e.location[:1] in (("sweep",), ("monte_carlo",)) else e.within("scenario") for e in items]
        raise ParameterErrors(located) from None
    base = spec.scenario
    grid = (base.steps, base.physics_rate_hz, base.control_rate_hz, base.divergence)
    sweeps_plant = spec.sweep is not None and spec.sweep.parameter.split(".")[0] in ("vehicle", "plant")
    for i, member in enumerate(members):
        if (member.steps, member.physics_rate_hz, member.control_rate_hz, member.divergence) != grid:
            raise ParameterError("sweep.parameter", f"member {i} changes the time grid or the divergence limits; "
                                                    "members of one batch share duration_s, physics_rate_hz, "
                                                    "control_rate_hz and divergence")
    if not sweeps_plant:
        return
    for start in range(0, len(members), PLANTS_AT_ONCE):
        group = members[start:start + PLANTS_AT_ONCE]
        try:
            plant_vectors(group)  # the group's plants at once, bit for bit the checks of plant_vehicle
        except ParameterError:
            for i, member in enumerate(group, start):  # name the first impossible member
                try:
                    member.plant_vehicle  # noqa: B018
                except ParameterError as exc:
                    raise ParameterError(("sweep", "values", i), f"{exc.field}: {exc.reason}") from None
            raise


def member_errors(spec: Any) -> list[dict[str, str]] | None:
    """:func:`check_members` as ``{"field", "message"}`` entries (:func:`error_list`): None when every
    member is valid. Plain data, so that a worker process can check a batch and send the answer back.

    Parameters
    ----------
    spec : sim_core.uncertainty.BatchSpec

    Returns
    -------
    list of dict or None
    """
    try:
        check_members(spec)
    except ParameterError as exc:
        return error_list(exc)
    return None
