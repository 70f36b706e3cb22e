"""What ``quadsat tune`` may vary for each controller, and how a point becomes settings.

A controller's registry entry carries its tunable parameters (``ControllerEntry.search_space``,
published as ``sim_core.controllers.registry.search_space``), so the registry stays the one place
that says what a controller is and can do. Each :class:`TunableParameter` names a group
of settings that move together (``zeta_max.position_xy`` sets the Bryson maxima of ``x`` and ``y``)
and its default range, relative to the value the untuned design uses (the scenario's own setting
when the scenario flies that controller, else the registry's default) or absolute.

- LQR / integral LQR: the Bryson maxima (docs/DESIGN.md §9.2) per state group and per input, log
  scale, from a quarter to four times the default; integral LQR adds its integral maxima per axis;
- fuzzy: error, rate and output gains (roll/pitch together, yaw apart) and the outer loop's Bryson
  maxima (``outer_loop: "lqr"``) or PD gains (``"pd"``);
- geometric: its four gains.

Each controller module declares its own ``SEARCH_SPACE`` from the building blocks here
(:func:`bryson_states`, :data:`INPUT_MAXIMA`, :func:`gain`, …) and its registry entry carries it.

The user can fix any parameter or narrow (or move) its range within the values the settings
accept (:func:`resolve_space`). This module imports no controller code: the controllers import it.
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import Any

from sim_core.errors import ParameterError, ParameterErrors

BRYSON_RANGE = (0.25, 4.0)  # default range of a Bryson maximum, as factors of its default
GAIN_RANGE = (0.25, 4.0)     # default range of a gain, as factors of its default
BRYSON_LIMITS = (1e-6, 1e6)  # what sim_core.controllers.bryson.merge_overrides accepts


@dataclasses.dataclass(frozen=True)
class TunableParameter:
    """One searched quantity of a controller's settings.

    Attributes
    ----------
    name : str
        Name users give (``zeta_max.position_z``, ``error_gain.yaw``, ``position_gain``).
    target : str
        The settings field it writes: a Bryson dictionary (``zeta_max``, ``u_max``,
        ``integral_max``), a vector field (with ``keys`` its indices) or a scalar field.
    keys : tuple
        Dictionary keys or vector indices set to the same value; empty for a scalar field.
    unit : str
    description : str
    log : bool
        Searched on a log scale.
    relative : (float, float) or None
        Default range as factors of the default value.
    absolute : (float, float) or None
        Default range in the parameter's unit (instead of ``relative``).
    limits : (float, float)
        Values the settings accept (a range outside them is refused).
    when : dict
        Settings values the parameter needs (``{"outer_loop": "lqr"}``); for ``integral_max`` the
        axis must also be integrated.
    """

    name: str
    target: str
    keys: tuple[Any, ...]
    unit: str
    description: str
    log: bool = True
    relative: tuple[float, float] | None = BRYSON_RANGE
    absolute: tuple[float, float] | None = None
    limits: tuple[float, float] = BRYSON_LIMITS
    when: tuple[tuple[str, Any], ...] = ()

    def applies_to(self, settings: Any) -> bool:
        """Whether the settings (a controller settings model) have this parameter.

        Parameters
        ----------
        settings : BaseModel
            The controller settings.

        Returns
        -------
        bool
            Whether its ``when`` conditions hold.
        """
        if any(getattr(settings, field, None) != value for field, value in self.when):
            return False
        if self.target == "integral_max":
            return all(k in getattr(settings, "integral_axes", ()) for k in self.keys)
        return True

    def default_value(self, settings: Any, nominal: Any) -> float:
        """The value the untuned settings use (the Bryson default when not overridden).

        Parameters
        ----------
        settings : BaseModel
            The untuned settings.
        nominal : VehicleParameters
            The nominal vehicle (for defaults derived from it).

        Returns
        -------
        float
        """
        key = self.keys[0] if self.keys else None
        if self.target == "zeta_max":
            return float(settings.resolved_zeta_max()[key])
        if self.target == "u_max":
            return float(settings.resolved_u_max(nominal)[key])
        if self.target == "integral_max":
            return float(settings.resolved_integral_max()[key])
        value = getattr(settings, self.target)
        return float(value[key] if self.keys else value)

    def write(self, data: dict[str, Any], value: float) -> None:
        """Set ``value`` in a settings dictionary (``model_dump()`` of the settings), in place.

        Parameters
        ----------
        data : dict
            Settings data, updated in place.
        value : float
        """
        if self.target in ("zeta_max", "u_max", "integral_max"):
            block = dict(data.get(self.target) or {})
            block.update({k: float(value) for k in self.keys})
            data[self.target] = block
        elif self.keys:
            vector = list(data[self.target])
            for k in self.keys:
                vector[k] = float(value)
            data[self.target] = vector
        else:
            data[self.target] = float(value)

    def describe(self) -> dict[str, Any]:
        """JSON-ready declaration."""
        return {"name": self.name, "unit": self.unit, "description": self.description, "log": self.log,
                "relative_range": list(self.relative) if self.relative and not self.absolute else None,
                "absolute_range": list(self.absolute) if self.absolute else None, "limits": list(self.limits),
                "requires": dict(self.when)}


def bryson_states(prefix: str = "zeta_max", when: tuple = ()) -> tuple[TunableParameter, ...]:
    """The Bryson maxima of the LQR state, in groups that move together (roll/pitch, heading, …).

    Parameters
    ----------
    prefix : str
        The settings field (a Bryson dictionary) and the name prefix.
    when : tuple of (str, value)
        Settings values the parameters need (:attr:`TunableParameter.when`).

    Returns
    -------
    tuple of TunableParameter
        Log scale, a quarter to four times the default.
    """
    groups = (("tilt", ("q1", "q2"), "1", "roll/pitch attitude (quaternion vector part)"),
              ("heading", ("q3",), "1", "heading (quaternion vector part)"),
              ("roll_pitch_rate", ("P", "Q"), "rad/s", "roll and pitch rates"),
              ("yaw_rate", ("R",), "rad/s", "yaw rate"),
              ("position_xy", ("x", "y"), "m", "horizontal position error"),
              ("position_z", ("z",), "m", "height error"),
              ("velocity_xy", ("U", "V"), "m/s", "horizontal velocity"),
              ("velocity_z", ("W",), "m/s", "vertical velocity"))
    return tuple(TunableParameter(f"{prefix}.{name}", prefix, keys, unit, f"Bryson maximum of the {text}", when=when)
                 for name, keys, unit, text in groups)


def bryson_outer(when: tuple) -> tuple[TunableParameter, ...]:
    """The Bryson maxima of the position and velocity states only (an LQR position loop).

    Parameters
    ----------
    when : tuple of (str, value)
        Settings values the parameters need.

    Returns
    -------
    tuple of TunableParameter
    """
    return tuple(p for p in bryson_states(when=when) if p.keys[0] in ("x", "z", "U", "W"))


INPUT_MAXIMA = tuple(TunableParameter(f"u_max.{u}", "u_max", (u,), unit, f"Bryson maximum of {u} ({text})")
                     for u, unit, text in (("U1", "N", "thrust"), ("U2", "N·m", "roll torque"),
                                           ("U3", "N·m", "pitch torque"), ("U4", "N·m", "yaw torque")))
"""The Bryson maxima of the four inputs."""
INTEGRAL_MAXIMA = (TunableParameter("integral_max.xy", "integral_max", ("x", "y"), "m·s",
                                    "Bryson maximum of the horizontal position-error integrals"),
                   TunableParameter("integral_max.z", "integral_max", ("z",), "m·s",
                                    "Bryson maximum of the height-error integral"),
                   TunableParameter("integral_max.yaw", "integral_max", ("yaw",), "rad·s",
                                    "Bryson maximum of the heading-error integral"))
"""The Bryson maxima of the integral states (an axis that is not integrated is skipped)."""


def gain(name: str, target: str, keys: tuple, unit: str, text: str, when: tuple = (),
         limits: tuple[float, float] = (1e-6, 1e6)) -> TunableParameter:
    """A gain searched on a log scale from a quarter to four times its default.

    Parameters
    ----------
    name, target, keys, unit : see :class:`TunableParameter`
    text : str
        Its description.
    when : tuple of (str, value)
        Settings values it needs.
    limits : (float, float)
        Values the settings accept.

    Returns
    -------
    TunableParameter
    """
    return TunableParameter(name, target, keys, unit, text, relative=GAIN_RANGE, limits=limits, when=when)


@dataclasses.dataclass(frozen=True)
class ResolvedParameter:
    """A parameter of one tuning run: its range (or fixed value) and the untuned design's value."""

    parameter: TunableParameter
    default: float
    low: float
    high: float
    fixed: float | None = None

    @property
    def name(self) -> str:
        """The parameter's name."""
        return self.parameter.name

    def describe(self) -> dict[str, Any]:
        """JSON-ready ``{name, unit, log, default, low, high, fixed}``."""
        return {"name": self.name, "unit": self.parameter.unit, "log": self.parameter.log, "default": self.default,
                "low": self.low, "high": self.high, "fixed": self.fixed, "description": self.parameter.description}


def resolve_space(declared: Sequence[TunableParameter], settings: Any, nominal: Any,
                  overrides: Mapping[str, Any] | None = None, search: Sequence[str] | None = None,
                  controller: str = "controller") -> list[ResolvedParameter]:
    """The search space of one tuning run.

    Parameters
    ----------
    declared : sequence of TunableParameter
        The controller's declaration (its registry entry's ``search_space``).
    settings : controller settings model
        The untuned design (defaults of the ranges, and which parameters apply).
    nominal : VehicleParameters
        The design vehicle (default input maxima).
    overrides : mapping, optional
        ``{name: {"low", "high"} | {"fixed"}}`` (objects with those attributes also work).
    search : sequence of str, optional
        Parameters to search; the others are fixed at the untuned value. None: all.
    controller : str
        The controller's type, for messages.

    Returns
    -------
    list of ResolvedParameter
        Every applicable parameter, searched ones with ``fixed = None``.

    Raises
    ------
    ParameterErrors
        Naming each bad entry: ``parameters.<name>`` or ``search[i]`` for a parameter the controller
        does not have, ``parameters.<name>.low`` for a bound with low > high or outside what the
        settings accept, ``parameters`` when nothing is left to search.
    """
    available = {p.name: p for p in declared if p.applies_to(settings)}
    errors: list[ParameterError] = []
    known = sorted(available)
    if not declared:
        raise ParameterError("controller", f"{controller!r} has no tunable parameters")
    for i, name in enumerate(search or ()):
        if name not in available:
            errors.append(ParameterError(("search", i), f"{controller!r} has no tunable parameter {name!r}; known: {known}"))
    given = dict(overrides or {})
    for name in given:
        if name not in available:
            errors.append(ParameterError(("parameters", name), f"{controller!r} has no tunable parameter {name!r}; known: {known}"))
    if errors:
        raise ParameterErrors(errors)
    out: list[ResolvedParameter] = []
    for name, p in available.items():
        default = p.default_value(settings, nominal)
        lo_lim, hi_lim = p.limits
        if p.absolute is not None:
            low, high = p.absolute
        else:
            low, high = default * p.relative[0], default * p.relative[1]
        low, high = max(low, lo_lim), min(high, hi_lim)
        fixed = None
        entry = given.get(name)
        if entry is not None:
            get = (lambda k: entry.get(k)) if isinstance(entry, Mapping) else (lambda k: getattr(entry, k, None))
            fixed = get("fixed")
            low = get("low") if get("low") is not None else low
            high = get("high") if get("high") is not None else high
            for field, value in (("fixed", fixed), ("low", low), ("high", high)):
                if value is not None and not (math.isfinite(value) and lo_lim <= value <= hi_lim):
                    errors.append(ParameterError(("parameters", name, field),
                                                 f"must lie in [{lo_lim:g}, {hi_lim:g}] ({p.unit}), got {value!r}"))
            if low > high:
                errors.append(ParameterError(("parameters", name, "low"), f"lower bound {low:g} is above the upper "
                                                                          f"bound {high:g}"))
        if search is not None and name not in search and fixed is None:
            fixed = default
        out.append(ResolvedParameter(p, default, float(low), float(high), None if fixed is None else float(fixed)))
    if errors:
        raise ParameterErrors(errors)
    if not any(r.fixed is None for r in out):
        raise ParameterError("parameters", "the search space is empty: every parameter is fixed"
                                           + (" (search names none)" if search is not None and not search else ""))
    return out


def settings_data(default_data: Mapping[str, Any], space: Sequence[ResolvedParameter],
                  values: Mapping[str, float]) -> dict[str, Any]:
    """A settings dictionary: the untuned design with each parameter set (fixed ones at their value).

    Parameters
    ----------
    default_data : mapping
        ``settings.model_dump()`` of the untuned design.
    space : sequence of ResolvedParameter
    values : mapping
        Searched parameters' values by name.

    Returns
    -------
    dict
        Settings data that validate into the controller's settings model.
    """
    data = {k: (dict(v) if isinstance(v, dict) else v) for k, v in default_data.items()}
    for r in space:
        value = r.fixed if r.fixed is not None else values[r.name]
        r.parameter.write(data, value)
    return data
