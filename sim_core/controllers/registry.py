"""The one list of controllers: each one's settings model, compiled law and kernel kind, label,
capabilities, search space and firmware adapter.

Everything that needs to know which controllers exist reads :data:`REGISTRY`: the scenario
schema's union, the kernel's dispatch (:mod:`sim_core.controllers.kernel` builds it from the
entries' kinds and laws), compare's defaults, tuning's search spaces, the firmware generator,
satellite emulation, ``GET /api/presets`` and through it the web page (its default comparison is
:data:`DEFAULT_COMPARISON`). Adding a controller is one module (settings, law, and what it
declares: ``KIND``, ``SEARCH_SPACE``, ``FIRMWARE``) and one entry here; the template is
:mod:`sim_core.controllers.template`.

What a controller can do is declared as data (:class:`Capabilities`) instead of being guessed
from its field names:

- ``satellite_emulation``: it takes the lab's emulation tilt limit (a ``tilt_max_deg`` setting)
  and can fly a satellite reference;
- ``acceleration_command``: it accepts an acceleration command (the reference acceleration fed
  forward), which is how an emulated satellite's thrust reaches it;
- ``firmware_export``: :mod:`sim_core.firmware` can write it as C (its entry has a ``firmware`` adapter);
- ``integral_action``: it can integrate tracking errors (removes steady offsets);
- ``reference_feedforward``: it can feed the reference's own motion (velocity, acceleration,
  attitude rate) forward; :attr:`ControllerEntry.feedforward_fields` names the switches.
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from typing import Any

from pydantic import BaseModel, ValidationError

from sim_core.controllers import cascaded_pd, fuzzy, geometric, integral_lqr, lqr, open_loop
from sim_core.errors import ParameterError, as_location, from_validation_error
from sim_core.controllers.firmware_adapter import FirmwareAdapter
from sim_core.tuning.space import TunableParameter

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
        Its pydantic settings (with ``build(nominal, context)``).
    kind : int
        Its kernel id, dispatched by :func:`sim_core.controllers.kernel.control_law_into`.
    law : compiled function
        Its law ``law(t, x, ref, nominal, params, memory, dt, u, scratch) -> clipped``.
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
        geometric baseline); the page's default comparison too.
    search_space : tuple of TunableParameter
        What ``quadsat tune`` may vary (empty: it cannot be tuned).
    firmware : FirmwareAdapter or None
        How :mod:`sim_core.firmware` writes it as C (None: it cannot be exported).
    """

    type: str
    settings_model: type[BaseModel]
    kind: int
    law: Callable[..., int]
    label: str
    capabilities: Capabilities
    feedforward_fields: tuple[str, ...] = ()
    shared_fields: tuple[str, ...] = ()
    compared_by_default: bool = False
    search_space: tuple[TunableParameter, ...] = ()
    firmware: FirmwareAdapter | None = None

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
                "search_space": [p.describe() for p in self.search_space]}


_POSITION_LIMITS = (TILT_FIELD, "body_rate_max_rad_s")
_ENTRIES = (
    ControllerEntry("open_loop", open_loop.OpenLoopSettings, open_loop.KIND, open_loop.law, "Open loop (constant rotor speeds)",
                    Capabilities()),
    ControllerEntry("pd", cascaded_pd.CascadedPDSettings, cascaded_pd.KIND, cascaded_pd.law, "Cascaded PD",
                    Capabilities(satellite_emulation=True, acceleration_command=True, reference_feedforward=True),
                    feedforward_fields=("acceleration_feedforward",),
                    shared_fields=(TILT_FIELD, "acceleration_feedforward")),
    ControllerEntry("lqr", lqr.LqrSettings, lqr.KIND, lqr.law, "LQR (Bryson weights)",
                    Capabilities(satellite_emulation=True, acceleration_command=True, firmware_export=True,
                                 reference_feedforward=True),
                    feedforward_fields=("velocity_feedforward", "acceleration_feedforward"),
                    shared_fields=_POSITION_LIMITS + ("velocity_feedforward", "acceleration_feedforward"),
                    compared_by_default=True, search_space=lqr.SEARCH_SPACE, firmware=lqr.FIRMWARE),
    ControllerEntry("integral_lqr", integral_lqr.IntegralLqrSettings, integral_lqr.KIND, integral_lqr.law,
                    "Integral LQR",
                    Capabilities(satellite_emulation=True, acceleration_command=True, firmware_export=True,
                                 integral_action=True, reference_feedforward=True),
                    feedforward_fields=("velocity_feedforward", "acceleration_feedforward"),
                    shared_fields=_POSITION_LIMITS + ("velocity_feedforward", "acceleration_feedforward"),
                    compared_by_default=True, search_space=integral_lqr.SEARCH_SPACE, firmware=integral_lqr.FIRMWARE),
    ControllerEntry("fuzzy", fuzzy.FuzzySettings, fuzzy.KIND, fuzzy.law, "Fuzzy attitude",
                    Capabilities(satellite_emulation=True, acceleration_command=True, firmware_export=True,
                                 integral_action=True, reference_feedforward=True),
                    feedforward_fields=("velocity_feedforward", "acceleration_feedforward", "rate_feedforward"),
                    shared_fields=_POSITION_LIMITS + ("velocity_feedforward", "acceleration_feedforward"),
                    compared_by_default=True, search_space=fuzzy.SEARCH_SPACE, firmware=fuzzy.FIRMWARE),
    ControllerEntry("geometric", geometric.GeometricSettings, geometric.KIND, geometric.law, "Geometric (SE(3))",
                    Capabilities(satellite_emulation=True, acceleration_command=True, reference_feedforward=True),
                    feedforward_fields=("rate_feedforward",),
                    shared_fields=_POSITION_LIMITS, compared_by_default=True, search_space=geometric.SEARCH_SPACE),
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
        for p in e.search_space:
            if p.target not in fields:
                raise RuntimeError(f"controller {e.type!r}: tunable {p.name!r} writes {p.target!r}, which its settings do not have")
        if e.capabilities.firmware_export != (e.firmware is not None):
            raise RuntimeError(f"controller {e.type!r}: the firmware_export capability and its firmware adapter disagree")


_check(_ENTRIES)
KNOWN_TYPES: tuple[str, ...] = tuple(REGISTRY)
SETTINGS_MODELS: tuple[type[BaseModel], ...] = tuple(e.settings_model for e in _ENTRIES)
DEFAULT_COMPARISON: tuple[str, ...] = tuple(e.type for e in _ENTRIES if e.compared_by_default)


def entry(name: str, location: str = "controller.type") -> ControllerEntry:
    """The entry of controller type ``name``.

    Parameters
    ----------
    name : str
        Controller type.
    location : str
        Where it sits in the input.

    Returns
    -------
    ControllerEntry

    Raises
    ------
    ParameterError
        At ``location`` for an unknown type.
    """
    if name not in REGISTRY:
        raise ParameterError(location, f"unknown controller type {name!r}; known: {list(KNOWN_TYPES)}")
    return REGISTRY[name]


def with_capability(capability: str) -> tuple[str, ...]:
    """Types of the controllers that have ``capability`` (a :class:`Capabilities` field).

    Parameters
    ----------
    capability : str
        A :class:`Capabilities` field.

    Returns
    -------
    tuple of str
        Controller types.
    """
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
    """What ``quadsat tune`` may vary for controller ``name`` (its entry's ``search_space``).

    Parameters
    ----------
    name : str
        A controller type.

    Returns
    -------
    tuple of TunableParameter
        Empty when it cannot be tuned.

    Raises
    ------
    ParameterError
        At ``controller.type`` for an unknown type.
    """
    return entry(name).search_space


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
