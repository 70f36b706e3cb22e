"""``MappingRequest``: a satellite, the lab it is emulated in, the quadrotor that flies it and how that quadrotor differs from its model.

It lives apart from :mod:`sim_core.satellite.specification` because its ``plant`` is the scenario
schema's :class:`~sim_core.scenario.PlantSpec`, and the schema imports the specification.
"""
from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field, field_validator

from sim_core.disturbances import DisturbanceSettings
from sim_core.satellite.specification import LabSpec, SatelliteControllerSettings, SatelliteSpec
from sim_core.scenario import PlantSpec
from sim_core.vehicle import VehicleParameters, VehicleSpec


class MappingRequest(BaseModel):
    """What to map: a satellite, the lab it is emulated in, and the quadrotor that flies it."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    satellite: SatelliteSpec = Field(default_factory=SatelliteSpec)
    lab: LabSpec = Field(default_factory=LabSpec)
    vehicle: VehicleSpec = Field(default_factory=VehicleSpec, description="Quadrotor preset name or preset plus overrides: the model its controller is designed for.")
    plant: PlantSpec = Field(default_factory=PlantSpec, description="The quadrotor as flown, relative to its model (as in a scenario): the emulation flies it.")
    satellite_controller: SatelliteControllerSettings = Field(default_factory=SatelliteControllerSettings, description="The satellite's GNC in the in-the-loop emulation.")
    disturbances: DisturbanceSettings = Field(default_factory=DisturbanceSettings, description="Lab disturbances on the quadrotor while it emulates (lab.lab_forces decides what reaches orbit).")

    @field_validator("vehicle", mode="before")
    @classmethod
    def _preset_name(cls, v):
        return {"preset": v} if isinstance(v, str) else v

    def quadrotor(self) -> VehicleParameters:
        """The quadrotor's validated parameters (its model, not the plant).

        Returns
        -------
        VehicleParameters
        """
        return self.vehicle.build()
