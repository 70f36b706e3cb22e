"""Controllers, one module each, all behind the one interface of :mod:`sim_core.controllers.base`.

Each module holds a pydantic settings model (with a ``type`` tag and ``build(nominal, scenario)``
returning a :class:`~sim_core.controllers.base.Controller`) and its compiled ``law``.
To add one: write the module, register it in :mod:`sim_core.controllers.registry` (settings,
kernel kind, label, capabilities) and dispatch its law in :mod:`sim_core.controllers.kernel`.
``CONTROLLER_TYPES`` (the scenario schema's union) is read from the registry.
"""
from __future__ import annotations

from typing import Annotated, Union

from pydantic import Field

from sim_core.controllers.base import Controller
from sim_core.controllers.cascaded_pd import CascadedPDSettings
from sim_core.controllers.open_loop import OpenLoopSettings
from sim_core.controllers.registry import REGISTRY, SETTINGS_MODELS

CONTROLLER_TYPES = SETTINGS_MODELS

ControllerSettings = Annotated[Union[CONTROLLER_TYPES], Field(discriminator="type")]

__all__ = ["CONTROLLER_TYPES", "REGISTRY", "Controller", "ControllerSettings", "CascadedPDSettings", "OpenLoopSettings"]
