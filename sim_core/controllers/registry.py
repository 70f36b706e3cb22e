"""The one list of controllers: settings model, kernel kind, label and capabilities of each.

Everything that needs to know which controllers exist reads :data:`REGISTRY` (the scenario
schema's union, compare's defaults, the firmware generator and its command, satellite emulation,
``GET /api/presets`` and through it the web page), so adding a controller is one entry here, one
module, and one branch in :mod:`sim_core.controllers.kernel`.

What a controller can do is declared as data (:class:`Capabilities`) instead of being guessed
from its field names:

- ``satellite_emulation``: it takes the lab's emulation tilt limit (a ``tilt_max_deg`` setting)
  and can fly a satellite reference;
- ``acceleration_command``: it accepts an acceleration command (the reference acceleration fed
  forward), which is how an emulated satellite's thrust reaches it;
- ``firmware_export``: :mod:`sim_core.firmware` can write it as C;
- ``integral_action``: it can integrate tracking errors (removes steady offsets);
- ``reference_feedforward``: it can feed the reference's own motion (velocity, acceleration,
  attitude rate) forward; :attr:`ControllerEntry.feedforward_fields` names the switches.
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

from pydantic import BaseModel, ValidationError

from sim_core.controllers import cascaded_pd, fuzzy, geometric, integral_lqr, lqr, open_loop
from sim_core.errors import ParameterError, as_location, from_validation_error
from sim_core.tuning.space import SEARCH_SPACES, TunableParameter

TILT_FIELD = "tilt_max_deg"


@dataclasses.dataclass(frozen=True)
class Capabilities:
    """What a controller can do (see the module docstring)."""

    satellite_emulation: bool = False
    acceleration_command: bool = False
    firmware_export: bool = False
    integral_action: bool = False
    reference_feedforward: bool = False

    def to_dict(self) -> dict[str, bool]:
        """``{capability: bool}``."""
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class ControllerEntry:
    """One registered controller.

    Attributes
    ----------
    type : str
        The settings' ``type`` tag.
    settings_model : type of BaseModel
        Its pydantic settings (with ``build(nominal, scenario)``).
    kind : int
        Its kernel id, dispatched by :func:`sim_core.controllers.kernel.control_law`.
    label : str
        Name for people.
    capabilities : Capabilities
    feedforward_fields : tuple of str
        The boolean settings that switch reference feed-forward on (satellite emulation sets them).
    shared_fields : tuple of str
        The outer-loop settings (limits, feed-forward switches) that mean the same for every
        controller that has them; a comparison flies every controller with the same values.
    compared_by_default : bool
        Flown by a comparison that names no controllers (the paper's controllers and the
        geometric baseline).
    """

    type: str
    settings_model: type[BaseModel]
    kind: int
    label: str
    capabilities: Capabilities
    feedforward_fields: tuple[str, ...] = ()
    shared_fields: tuple[str, ...] = ()
    compared_by_default: bool = False

    def default_settings(self) -> BaseModel:
        """The settings with every default."""
        return self.settings_model()

    def describe(self) -> dict[str, Any]:
        """JSON-ready ``{"type", "label", "kind", "capabilities", "default_settings", ...}``."""
        return {"type": self.type, "label": self.label, "kind": self.kind,
                "capabilities": self.capabilities.to_dict(),
                "default_settings": self.default_settings().model_dump(mode="json"),
                "feedforward_fields": list(self.feedforward_fields),
                "shared_fields": list(self.shared_fields), "compared_by_default": self.compared_by_default,
                "search_space": [p.describe() for p in SEARCH_SPACES.get(self.type, ())]}


_POSITION_LIMITS = (TILT_FIELD, "body_rate_max_rad_s")
_ENTRIES = (
    ControllerEntry("open_loop", open_loop.OpenLoopSettings, open_loop.KIND, "Open loop (constant rotor speeds)",
                    Capabilities()),
    ControllerEntry("pd", cascaded_pd.CascadedPDSettings, cascaded_pd.KIND, "Cascaded PD",
                    Capabilities(satellite_emulation=True, acceleration_command=True, reference_feedforward=True),
                    feedforward_fields=("acceleration_feedforward",),
                    shared_fields=(TILT_FIELD, "acceleration_feedforward")),
    ControllerEntry("lqr", lqr.LqrSettings, lqr.KIND, "LQR (Bryson weights)",
                    Capabilities(satellite_emulation=True, acceleration_command=True, firmware_export=True,
                                 reference_feedforward=True),
                    feedforward_fields=("velocity_feedforward", "acceleration_feedforward"),
                    shared_fields=_POSITION_LIMITS + ("velocity_feedforward", "acceleration_feedforward"),
                    compared_by_default=True),
    ControllerEntry("integral_lqr", integral_lqr.IntegralLqrSettings, integral_lqr.KIND, "Integral LQR",
                    Capabilities(satellite_emulation=True, acceleration_command=True, firmware_export=True,
                                 integral_action=True, reference_feedforward=True),
                    feedforward_fields=("velocity_feedforward", "acceleration_feedforward"),
                    shared_fields=_POSITION_LIMITS + ("velocity_feedforward", "acceleration_feedforward"),
                    compared_by_default=True),
    ControllerEntry("fuzzy", fuzzy.FuzzySettings, fuzzy.KIND, "Fuzzy attitude",
                    Capabilities(satellite_emulation=True, acceleration_command=True, firmware_export=True,
                                 integral_action=True, reference_feedforward=True),
                    feedforward_fields=("velocity_feedforward", "acceleration_feedforward", "rate_feedforward"),
                    shared_fields=_POSITION_LIMITS + ("velocity_feedforward", "acceleration_feedforward"),
                    compared_by_default=True),
    ControllerEntry("geometric", geometric.GeometricSettings, geometric.KIND, "Geometric (SE(3))",
                    Capabilities(satellite_emulation=True, acceleration_command=True, reference_feedforward=True),
                    feedforward_fields=("rate_feedforward",),
                    shared_fields=_POSITION_LIMITS, compared_by_default=True),
)

REGISTRY: dict[str, ControllerEntry] = {e.type: e for e in _ENTRIES}
"""Controller type -> entry, in the order the page lists them."""


def _check(entries: tuple[ControllerEntry, ...]) -> None:
    kinds: dict[int, str] = {}
    for e in entries:
        if e.kind in kinds:
            raise RuntimeError(f"controllers {kinds[e.kind]!r} and {e.type!r} share kernel kind {e.kind}")
        kinds[e.kind] = e.type
        if e.settings_model.model_fields["type"].default != e.type:
            raise RuntimeError(f"controller entry {e.type!r} names settings of type "
                               f"{e.settings_model.model_fields['type'].default!r}")
        fields = e.settings_model.model_fields
        for name in e.feedforward_fields + e.shared_fields:
            if name not in fields:
                raise RuntimeError(f"controller {e.type!r} declares {name!r}, which its settings do not have")
        if e.capabilities.satellite_emulation and TILT_FIELD not in fields:
            raise RuntimeError(f"controller {e.type!r} claims satellite emulation without a {TILT_FIELD} setting")
        for p in SEARCH_SPACES.get(e.type, ()):
            if p.target not in fields:
                raise RuntimeError(f"controller {e.type!r}: tunable {p.name!r} writes {p.target!r}, which its settings do not have")
    for name in SEARCH_SPACES:
        if name not in {e.type for e in entries}:
            raise RuntimeError(f"search space declared for unknown controller {name!r}")


_check(_ENTRIES)
KNOWN_TYPES: tuple[str, ...] = tuple(REGISTRY)
SETTINGS_MODELS: tuple[type[BaseModel], ...] = tuple(e.settings_model for e in _ENTRIES)
DEFAULT_COMPARISON: tuple[str, ...] = tuple(e.type for e in _ENTRIES if e.compared_by_default)


def entry(name: str, location: str = "controller.type") -> ControllerEntry:
    """The entry of controller type ``name``.

    Raises
    ------
    ParameterError
        At ``location`` for an unknown type.
    """
    if name not in REGISTRY:
        raise ParameterError(location, f"unknown controller type {name!r}; known: {list(KNOWN_TYPES)}")
    return REGISTRY[name]


def with_capability(capability: str) -> tuple[str, ...]:
    """Types of the controllers that have ``capability`` (a :class:`Capabilities` field)."""
    if capability not in {f.name for f in dataclasses.fields(Capabilities)}:
        raise KeyError(f"no capability {capability!r}")
    return tuple(t for t, e in REGISTRY.items() if getattr(e.capabilities, capability))


def resolve(controller: str | Mapping[str, Any] | BaseModel, location: str = "controller") -> BaseModel:
    """Validated settings of a controller given by type name, settings dict or settings model.

    Parameters
    ----------
    controller : str, dict or settings model
        ``"lqr"`` (default settings), ``{"type": "lqr", ...}`` or an already validated model
        (returned as it is).
    location : str
        Where the controller sits in the caller's input, for error messages.

    Returns
    -------
    BaseModel
        An instance of the registered settings model.

    Raises
    ------
    ParameterError
        At ``location`` (and the field) for an unknown type, a missing type or bad settings.
    """
    if isinstance(controller, BaseModel):
        if type(controller) in SETTINGS_MODELS:
            return controller
        controller = controller.model_dump()
    if isinstance(controller, str):
        return entry(controller.strip(), location).settings_model()
    if not isinstance(controller, Mapping):
        raise ParameterError(location, f"must be a controller type name or settings, got {type(controller).__name__}")
    data = dict(controller)
    if "type" not in data:
        raise ParameterError(f"{location}.type", f"missing; known: {list(KNOWN_TYPES)}")
    if not isinstance(data["type"], str):
        raise ParameterError(f"{location}.type", f"must be a string; known: {list(KNOWN_TYPES)}")
    model = entry(data["type"], f"{location}.type").settings_model
    try:
        return model.model_validate(data)
    except ValidationError as exc:  # every error, each at its field under ``location``
        raise from_validation_error(exc, as_location(location), body=data) from None


def search_space(name: str) -> tuple[TunableParameter, ...]:
    """What ``quadsat tune`` may vary for controller ``name`` (:mod:`sim_core.tuning.space`); empty when
    it cannot be tuned.

    Raises
    ------
    ParameterError
        At ``controller.type`` for an unknown type.
    """
    return SEARCH_SPACES.get(entry(name).type, ())


def describe() -> list[dict[str, Any]]:
    """Every controller as ``{"type", "label", "kind", "capabilities", "default_settings", ...}`` (JSON-ready)."""
    return [e.describe() for e in _ENTRIES]


def emulation_settings(controller: str | Mapping[str, Any] | BaseModel, tilt_limit_deg: float) -> BaseModel:
    """Settings for satellite emulation: the lab's tilt limit and every feed-forward switch on.

    Parameters
    ----------
    controller : str, dict or settings model
    tilt_limit_deg : float
        The lab's emulation tilt limit (deg).

    Returns
    -------
    BaseModel
        Validated settings with ``tilt_max_deg = tilt_limit_deg`` and the entry's
        ``feedforward_fields`` set to True (the reference acceleration is the satellite's thrust).

    Raises
    ------
    ParameterError
        Unknown controller, bad settings, or one without the ``satellite_emulation`` capability.
    """
    settings = resolve(controller)
    e = REGISTRY[settings.type]
    if not e.capabilities.satellite_emulation:
        raise ParameterError("controller", f"{e.type!r} cannot emulate a satellite: it has no {TILT_FIELD}, so the "
                                           f"emulation tilt limit cannot reach it; use one of "
                                           f"{list(with_capability('satellite_emulation'))}")
    if not (isinstance(tilt_limit_deg, (int, float)) and math.isfinite(tilt_limit_deg)):
        raise ParameterError("lab.emulation_tilt_limit_deg", f"must be a finite number, got {tilt_limit_deg!r}")
    update: dict[str, Any] = {TILT_FIELD: float(tilt_limit_deg)}
    update.update({name: True for name in e.feedforward_fields})
    return resolve({**settings.model_dump(), **update})
