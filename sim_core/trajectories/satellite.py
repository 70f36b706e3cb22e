"""The ``satellite`` reference: a satellite's maneuver scaled into the lab (docs/DESIGN.md §12–§13).

It holds the satellite and lab specifications; ``sample(t)`` returns the scaled trajectory
(position, velocity and the acceleration the controllers use as feed-forward) and the held
attitude's yaw, with the pure-yaw attitude reference, so roll and pitch are left to the
translation (and limited by the controller's tilt limit, which
:func:`sim_core.satellite.emulation.emulation_scenario` sets to the lab's emulation tilt limit).
After a run, ``extra_series(run)`` and ``extra_metrics(run)`` map the flown track back to LVLH
and judge it against the satellite's twin (:mod:`sim_core.satellite.judge`).

The design (similarity map, maneuver size, the GNC's gain) is derived once per reference from its
satellite, lab and GNC settings (``functools.cached_property`` on a
:class:`~sim_core.cached_model.CachedDerivedModel`): Monte Carlo members over the satellite, which
differ only in ``perturbation``, share it.

Build emulation scenarios with :func:`sim_core.satellite.emulation.emulation_scenario`: besides the
tilt limit it starts the quadrotor on the trajectory, which matters for natural motions that start
moving (a hand-written scenario starting from rest shows a start-up transient in the map-back).
"""
from __future__ import annotations

import dataclasses
from functools import cached_property
from typing import TYPE_CHECKING, Any, ClassVar, Literal

import numpy as np
from pydantic import ConfigDict, Field, model_validator

from sim_core.cached_model import CachedDerivedModel
from sim_core.satellite.design import emulation_vector, feedback_gain
from sim_core.satellite.judge import SATELLITE_SERIES_COLUMNS, emulation_metrics, satellite_series
from sim_core.errors import ParameterError
from sim_core.satellite.maneuvers import ZERO_OFFSET_MESSAGE, holds_origin
from sim_core.satellite.similarity import SimilarityMap, judged_size_m, similarity_map
from sim_core.satellite.specification import (LabSpec, SatelliteControllerSettings, SatellitePerturbation,
                                              SatelliteSpec)
from sim_core.trajectories.base import pack_reference

if TYPE_CHECKING:
    from sim_core.simulate import RunResult
    from sim_core.vehicle import VehicleParameters


@dataclasses.dataclass(frozen=True)
class SatelliteDesign:
    """What a satellite reference derives from its satellite, lab and GNC settings.

    Attributes
    ----------
    similarity : SimilarityMap
    maneuver_size_m : float
        Diagonal of the box around the maneuver and the target (orbit m).
    gain : ndarray (3, 6)
        The GNC's LQR gain (zeros with feedback off).
    """

    similarity: SimilarityMap
    maneuver_size_m: float
    gain: np.ndarray


class SatelliteReference(CachedDerivedModel):
    """Fly the satellite's maneuver, scaled by dynamic similarity into the lab, holding its yaw."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    derived_from: ClassVar[dict[str, tuple[str, ...]]] = {"design": ("satellite", "lab", "satellite_controller")}
    type: Literal["satellite"] = "satellite"
    satellite: SatelliteSpec = Field(default_factory=SatelliteSpec, description="The emulated satellite and its maneuver.")
    lab: LabSpec = Field(default_factory=LabSpec, description="Flight volume, hover centre, time budget, tilt limit, emulation mode.")
    satellite_controller: SatelliteControllerSettings = Field(
        default_factory=SatelliteControllerSettings, description="The satellite's GNC (in-the-loop mode).")
    perturbation: SatellitePerturbation = Field(
        default_factory=SatellitePerturbation, description="How the flown satellite differs from its GNC's design (Monte Carlo over the satellite).")

    @model_validator(mode="after")
    def _not_on_the_target(self) -> SatelliteReference:
        if holds_origin(self.satellite.maneuver) and self.lab.formation_size_m is None:
            raise ParameterError(("satellite", "maneuver", "offset_m"), ZERO_OFFSET_MESSAGE)
        return self

    @cached_property
    def design(self) -> SatelliteDesign:
        """The similarity map, the maneuver size (a formation member's: the formation's) and the GNC's gain, derived once."""
        size = judged_size_m(self.satellite, self.lab)
        gain = (feedback_gain(self.satellite, self.satellite_controller, size) if self.satellite_controller.feedback
                else np.zeros((3, 6)))
        gain.flags.writeable = False
        return SatelliteDesign(similarity_map(self.satellite, self.lab, satellite_controller=self.satellite_controller),
                               size, gain)

    def similarity(self) -> SimilarityMap:
        """The length/time scales and lab placement.

        Returns
        -------
        SimilarityMap
        """
        return self.design.similarity

    def emulation_vector(self, nominal: VehicleParameters | None = None) -> np.ndarray:
        """The in-the-loop vector of :mod:`sim_core.satellite.in_the_loop` (``E_MODE`` 0 in replay mode).

        Parameters
        ----------
        nominal : VehicleParameters, optional
            The quadrotor's model (for the disturbance observer); without it lab forces pass.

        Returns
        -------
        ndarray
        """
        d = self.design
        return emulation_vector(self.satellite, self.lab, d.similarity, self.perturbation, d.gain,
                                self.satellite_controller.attitude_control, nominal)

    def sample(self, t: np.ndarray) -> np.ndarray:
        """Reference samples (len(t), 15) at lab times ``t`` (s).

        Parameters
        ----------
        t : ndarray

        Returns
        -------
        ndarray
        """
        t = np.asarray(t, dtype=float)
        sm = self.design.similarity
        lab = sm.lab_reference(self.satellite, t)
        return pack_reference(t, lab["position_m"], lab["velocity_m_s"], lab["acceleration_m_s2"],
                              yaw=sm.held_yaw_rad, yaw_rate=0.0)

    def extra_series(self, run: RunResult) -> tuple[tuple[str, ...], np.ndarray]:
        """Columns :data:`~sim_core.satellite.judge.SATELLITE_SERIES_COLUMNS`: the flown track mapped back to
        LVLH, the satellite's commanded thrust and its twin's track (see :func:`~sim_core.satellite.judge.satellite_series`).

        Parameters
        ----------
        run : RunResult

        Returns
        -------
        (tuple of str, ndarray)
        """
        return SATELLITE_SERIES_COLUMNS, satellite_series(self, run)

    def extra_metrics(self, run: RunResult) -> dict[str, Any]:
        """``{"emulation": {...}}``: the flown track judged against the satellite's twin and plan.

        Parameters
        ----------
        run : RunResult

        Returns
        -------
        dict
        """
        return emulation_metrics(self, run)
