"""The ``satellite`` reference: a satellite's maneuver scaled into the lab (docs/DESIGN.md §12).

It holds the satellite and lab specifications; ``sample(t)`` returns the scaled trajectory
(position, velocity and the acceleration the controllers use as feed-forward) and the held
attitude's yaw, with the pure-yaw attitude reference, so roll and pitch are left to the
translation (and limited by the controller's tilt limit, which
:func:`sim_core.satellite.emulation.emulation_scenario` sets to the lab's emulation tilt limit).
After a run, ``extra_metrics(run)`` maps the flown track back to LVLH.

Build emulation scenarios with :func:`sim_core.satellite.emulation.emulation_scenario`: besides the
tilt limit it starts the quadrotor on the trajectory, which matters for natural motions that start
moving (a hand-written scenario starting from rest shows a start-up transient in the map-back).
"""
from __future__ import annotations

import functools
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, PrivateAttr

from sim_core.satellite.in_the_loop import emulation_vector, feedback_gain
from sim_core.satellite.specification import (LabSpec, SatelliteControllerSettings, SatellitePerturbation,
                                              SatelliteSpec)
from sim_core.trajectories.base import pack_reference

if TYPE_CHECKING:
    from sim_core.satellite.mapping import SimilarityMap
    from sim_core.simulate import RunResult


SATELLITE_SERIES_COLUMNS = ("t_orbit_s", "lvlh_x_m", "lvlh_y_m", "lvlh_z_m", "sat_thrust_x_n", "sat_thrust_y_n",
                            "sat_thrust_z_n")


@functools.lru_cache(maxsize=64)
def _similarity_of(reference_json: str) -> SimilarityMap:
    """The similarity map of a reference given as JSON (cached: the members of a batch share one)."""
    # lazy: the mapping (~25 ms to import, with its maneuver kinematics and result models) serves only
    # satellite references; the scenario schema imports this module for every run (quadsat simulate)
    from sim_core.satellite.mapping import similarity_map

    ref = SatelliteReference.model_validate_json(reference_json)
    return similarity_map(ref.satellite, ref.lab)


@functools.lru_cache(maxsize=64)
def _design_of(reference_json: str) -> tuple[SimilarityMap, np.ndarray]:
    """Similarity map and the satellite GNC's feedback gain of a reference whose perturbation is
    the default (cached: Monte Carlo members over the satellite share one design)."""
    from sim_core.satellite.mapping import maneuver_size_m  # lazy, as in _similarity_of

    ref = SatelliteReference.model_validate_json(reference_json)
    scale = ref.lab.fidelity_tolerance_percent / 100.0 * maneuver_size_m(ref.satellite)
    gain = feedback_gain(ref.satellite, ref.satellite_controller, scale) if ref.satellite_controller.feedback else np.zeros((3, 6))
    return _similarity_of(reference_json), gain


@functools.lru_cache(maxsize=4096)
def _emulation_of(reference_json: str) -> np.ndarray:
    """The in-the-loop emulation vector of a reference given as JSON."""
    ref = SatelliteReference.model_validate_json(reference_json)
    design = ref.model_copy(update={"perturbation": SatellitePerturbation()}).model_dump_json()
    similarity, gain = _design_of(design)
    vector = emulation_vector(ref.satellite, ref.lab, similarity, ref.perturbation, gain,
                              ref.satellite_controller.attitude_control)
    vector.flags.writeable = False
    return vector


class SatelliteReference(BaseModel):
    """Fly the satellite's maneuver, scaled by dynamic similarity into the lab, holding its yaw."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    type: Literal["satellite"] = "satellite"
    satellite: SatelliteSpec = Field(default_factory=SatelliteSpec, description="The emulated satellite and its maneuver.")
    lab: LabSpec = Field(default_factory=LabSpec, description="Flight volume, hover centre, time budget, tilt limit, emulation mode.")
    satellite_controller: SatelliteControllerSettings = Field(
        default_factory=SatelliteControllerSettings, description="The satellite's GNC (in-the-loop mode).")
    perturbation: SatellitePerturbation = Field(
        default_factory=SatellitePerturbation, description="How the flown satellite differs from its GNC's design (Monte Carlo over the satellite).")
    _cache: tuple[str, Any] | None = PrivateAttr(None)

    def similarity(self) -> SimilarityMap:
        """The length/time scales and lab placement (recomputed if the specs changed)."""
        key = self.model_dump_json()
        if self._cache is None or self._cache[0] != key:
            self._cache = (key, _similarity_of(key))
        return self._cache[1]

    def emulation_vector(self) -> np.ndarray:
        """The in-the-loop vector of :mod:`sim_core.satellite.in_the_loop` (``E_MODE`` 0 in replay mode)."""
        return _emulation_of(self.model_dump_json())

    def sample(self, t: np.ndarray) -> np.ndarray:
        """Reference samples (len(t), 15) at lab times ``t`` (s)."""
        t = np.asarray(t, dtype=float)
        sm = self.similarity()
        lab = sm.lab_reference(self.satellite, t)
        return pack_reference(t, lab["position_m"], lab["velocity_m_s"], lab["acceleration_m_s2"],
                              yaw=sm.held_yaw_rad, yaw_rate=0.0)

    def extra_series(self, run: RunResult) -> tuple[tuple[str, ...], np.ndarray]:
        """Columns ``t_orbit_s, lvlh_x_m, lvlh_y_m, lvlh_z_m`` (the flown track mapped back to LVLH, orbit
        units) and ``sat_thrust_x_n, sat_thrust_y_n, sat_thrust_z_n`` (commanded satellite thrust in
        LVLH after saturation; zero in replay mode, where the satellite's GNC does not fly)."""
        sm = self.similarity()
        values = np.column_stack([sm.time_to_orbit(run.time_s), sm.position_to_orbit(run.states[:, 0:3]),
                                  run.satellite_thrust])
        return SATELLITE_SERIES_COLUMNS, values

    def extra_metrics(self, run: RunResult) -> dict[str, Any]:
        """``{"emulation": {...}}``: the flown track mapped back to LVLH and compared with the satellite's."""
        # local: the emulation builds scenarios (sim_core.scenario), whose schema imports this module
        from sim_core.satellite.emulation import emulation_metrics

        return emulation_metrics(self.satellite, self.lab, run, self.similarity())
