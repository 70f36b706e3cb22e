"""Plausible ranges of physical quantities: the one place that turns "this value is physically
impossible" into schema constraints.

Every physical quantity of the scenario, vehicle, disturbance and satellite schemas is declared
with :func:`plausible` (a scalar) or :func:`components` (the elements of a vector), so that

- pydantic refuses a value outside its range with a message naming the field (422 over HTTP,
  exit 2 on the command line);
- the range and the reason for it are in the field's JSON schema (``minimum``/``maximum``,
  ``exclusiveMinimum``/``exclusiveMaximum`` and the ``description``), which the OpenAPI document,
  generated clients and the web form read;
- the number is *strict*: a JSON ``true`` or ``"10"`` is refused instead of flying 1 s or 10 s.

The ranges are wide (they must admit every real vehicle and satellite) and exist to refuse
values no physical body has: a 1e-300 kg mass, a 1e308 N force.
"""
from __future__ import annotations

from typing import Annotated, Any

from pydantic import BeforeValidator, Field, Strict

Real = Annotated[float, Strict()]
"""A JSON number (an int or a float): booleans and numeric strings are refused."""


def _interval(low: float | None, high: float | None, low_open: bool, high_open: bool) -> tuple[dict[str, float], str]:
    bounds: dict[str, float] = {}
    if low is not None:
        bounds["gt" if low_open else "ge"] = low
    if high is not None:
        bounds["lt" if high_open else "le"] = high
    left = "(" if low_open or low is None else "["
    right = ")" if high_open or high is None else "]"
    text = f"{left}{'-inf' if low is None else f'{low:g}'}, {'inf' if high is None else f'{high:g}'}{right}"
    return bounds, text


def plausible(default: Any, low: float | None, high: float | None, *, description: str, why: str,
              low_open: bool = False, high_open: bool = False, **kwargs: Any) -> Any:
    """A pydantic ``Field`` for a scalar physical quantity with a documented plausible range.

    Parameters
    ----------
    default : Any
        The field's default (``...`` for a required field).
    low, high : float or None
        The range's ends (None: unbounded on that side).
    description : str
        What the quantity is, with its unit.
    why : str
        Why the range is what it is; appended to the description so the OpenAPI shows it.
    low_open, high_open : bool
        Exclude that end (``gt``/``lt`` instead of ``ge``/``le``).
    **kwargs
        Passed on to :func:`pydantic.Field`.

    Returns
    -------
    pydantic.fields.FieldInfo
        A strict-number field: ``true`` and ``"1.0"`` are refused.
    """
    bounds, text = _interval(low, high, low_open, high_open)
    return Field(default, strict=True, description=f"{description} Plausible range {text}: {why}",
                 **bounds, **kwargs)


def components(low: float | None, high: float | None, *, low_open: bool = False, high_open: bool = False) -> Any:
    """The type of one component of a vector quantity whose every element lies in a range.

    Use as ``tuple[C, C, C]`` with ``C = components(-1e5, 1e5)``; put the range's reason in the
    vector field's description (:func:`range_text` spells the interval).

    Parameters
    ----------
    low, high : float or None
        The range's ends, in the quantity's unit (None: unbounded on that side).
    low_open, high_open : bool
        Exclude that end (``gt``/``lt`` instead of ``ge``/``le``).

    Returns
    -------
    typing.Annotated
        A strict float with the range's bounds.
    """
    bounds, _ = _interval(low, high, low_open, high_open)
    return Annotated[float, Strict(), Field(**bounds)]


def range_text(low: float | None, high: float | None, *, low_open: bool = False, high_open: bool = False) -> str:
    """The interval as the field descriptions spell it, e.g. ``[-100000, 100000]`` or ``(0, inf)``.

    Parameters
    ----------
    low, high : float or None
        The range's ends, in the quantity's unit (None: unbounded on that side).
    low_open, high_open : bool
        Exclude that end (``gt``/``lt`` instead of ``ge``/``le``).

    Returns
    -------
    str
        Brackets for closed ends, parentheses for open or unbounded ones, the ends in ``:g`` format
        (``-inf`` / ``inf`` when unbounded).
    """
    return _interval(low, high, low_open, high_open)[1]


# --- quantities several schemas share ------------------------------------------------------------
MAX_POSITION_M = 1e4
"""Largest position component (m) of a quadrotor, its start or its reference: 10 km, farther than
any lab or outdoor flight of a quadrotor."""
POSITION_RANGE = (f"Plausible range of each component {range_text(-MAX_POSITION_M, MAX_POSITION_M)} m: "
                  "farther than any lab or outdoor quadrotor flight.")
"""The sentence a position field's description ends with."""
PositionComponent = components(-MAX_POSITION_M, MAX_POSITION_M)
Position3 = tuple[PositionComponent, PositionComponent, PositionComponent]
"""A position (m), each component within ±:data:`MAX_POSITION_M`."""


def _json_integer(value: Any) -> Any:
    """A JSON integer: ``true``/``false`` and strings are refused; ``3.0`` is the integer 3 (JSON
    Schema's ``integer`` includes numbers with a zero fraction)."""
    if isinstance(value, (bool, str, bytes)):
        raise ValueError("must be an integer number, not a boolean or a string")
    if isinstance(value, float) and value.is_integer():
        return int(value)
    return value


Integer = Annotated[int, BeforeValidator(_json_integer)]
"""An integer field that refuses booleans and strings (pydantic's lax ``int`` takes ``true`` as 1)."""
