"""Reference trajectories. Each one is a pydantic model with a ``type`` tag and a ``sample(t)``
method that returns ``(len(t), REFERENCE_SIZE)`` samples (see :mod:`sim_core.trajectories.base`).

To add one: write its model in its own module and list it in ``REFERENCE_TYPES``.
"""
from __future__ import annotations

from typing import Annotated, Union

from pydantic import Field

from sim_core.trajectories.base import REFERENCE_SIZE, pack_reference
from sim_core.trajectories.attitude_step import AttitudeStepReference
from sim_core.trajectories.circle import CircleReference
from sim_core.trajectories.figure_eight import FigureEightReference
from sim_core.trajectories.helix import HelixReference
from sim_core.trajectories.hover import HoverReference
from sim_core.trajectories.step import StepReference
from sim_core.trajectories.waypoints import WaypointsReference
from sim_core.trajectories.satellite import SatelliteReference
from sim_core.trajectories.polynomial import PolynomialReference

REFERENCE_TYPES = (HoverReference, StepReference, AttitudeStepReference, CircleReference, HelixReference,
                   FigureEightReference, WaypointsReference, SatelliteReference, PolynomialReference,)

ReferenceSettings = Annotated[Union[REFERENCE_TYPES], Field(discriminator="type")]

__all__ = ["REFERENCE_SIZE", "REFERENCE_TYPES", "ReferenceSettings", "HoverReference", "pack_reference"]
