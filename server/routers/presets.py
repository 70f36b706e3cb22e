"""``GET /api/presets``: vehicles, satellites, maneuvers, controllers and trajectories the server knows.

``controllers`` is the controller registry (:func:`sim_core.controllers.registry.describe`: type, label,
kernel kind, capabilities, default settings), which the page reads its controller lists from.
"""
from __future__ import annotations

from functools import lru_cache
from typing import Any

from fastapi import APIRouter
from pydantic import BaseModel

from server.routers.deps import ERRORS
from server.schemas import ControllerPreset, ModelPreset, PresetsOut, json_safe
from sim_core.controllers.registry import REGISTRY, describe
from sim_core.satellite.maneuvers import MANEUVER_TYPES
from sim_core.satellite.presets import SATELLITE_PRESETS
from sim_core.trajectories import REFERENCE_TYPES
from sim_core.vehicle import PRESETS

router = APIRouter(prefix="/api", tags=["presets"], responses={401: ERRORS[401]})


def _model_preset(cls: type[BaseModel]) -> ModelPreset:
    tag = cls.model_fields["type"].default
    doc = (cls.__doc__ or tag).strip().splitlines()[0]
    try:
        defaults = json_safe(cls().model_dump(mode="json"))
    except Exception:  # a type whose fields have no defaults: its schema says what to give
        defaults = None
    return ModelPreset(type=tag, title=doc, defaults=defaults, json_schema=cls.model_json_schema())


def _controller_presets() -> list[ControllerPreset]:
    """The controller registry's rows (``describe()``), each with its model's title and JSON schema."""
    out = []
    for row in describe():
        model = REGISTRY[row["type"]].settings_model
        out.append(ControllerPreset(**{**_model_preset(model).model_dump(), **json_safe(row)}))
    return out


def _satellite_presets() -> tuple[dict[str, Any], dict[str, Any]]:
    maneuvers = {p.type: p.model_dump() for p in (_model_preset(cls) for cls in MANEUVER_TYPES)}
    return json_safe(SATELLITE_PRESETS), maneuvers


@lru_cache(maxsize=1)
def presets() -> PresetsOut:
    """The presets (computed once: they are constants of the installed code)."""
    satellites, maneuvers = _satellite_presets()
    return PresetsOut(
        vehicles={name: json_safe(v.to_dict()) for name, v in PRESETS.items()},
        controllers=_controller_presets(),
        trajectories=[_model_preset(cls) for cls in REFERENCE_TYPES],
        satellites=satellites,
        maneuvers=maneuvers,
    )


@router.get("/presets", response_model=PresetsOut, summary="Vehicles, satellites, maneuvers, controllers, trajectories")
def get_presets() -> PresetsOut:
    return presets()
