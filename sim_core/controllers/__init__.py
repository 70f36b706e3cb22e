"""Controllers, one module each, all behind the one interface of :mod:`sim_core.controllers.base`.

Each module holds a pydantic settings model (with a ``type`` tag and ``build(nominal, scenario)``
returning a :class:`~sim_core.controllers.base.Controller`) and its compiled ``law``.
To add one: write the module, list its settings in ``CONTROLLER_TYPES`` and its law in
:mod:`sim_core.controllers.kernel`.
"""
from __future__ import annotations

from typing import Annotated, Union

from pydantic import Field

from sim_core.controllers.base import Controller
from sim_core.controllers.cascaded_pd import CascadedPDSettings
from sim_core.controllers.fuzzy import FuzzySettings
from sim_core.controllers.geometric import GeometricSettings
from sim_core.controllers.integral_lqr import IntegralLqrSettings
from sim_core.controllers.lqr import LqrSettings
from sim_core.controllers.open_loop import OpenLoopSettings

CONTROLLER_TYPES = (OpenLoopSettings, CascadedPDSettings, LqrSettings, IntegralLqrSettings, FuzzySettings,
                    GeometricSettings)

ControllerSettings = Annotated[Union[CONTROLLER_TYPES], Field(discriminator="type")]

__all__ = ["CONTROLLER_TYPES", "Controller", "ControllerSettings", "CascadedPDSettings", "OpenLoopSettings"]
