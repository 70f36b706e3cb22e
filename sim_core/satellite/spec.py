"""Satellite emulation inputs: ``SatelliteSpec``, ``LabSpec`` and ``MappingRequest``.

``SatelliteSpec`` and ``LabSpec`` live in :mod:`sim_core.satellite.specification` (which the
trajectory registry imports while the scenario schema is still being built); this module adds the
request that also names the quadrotor, whose ``VehicleSpec`` belongs to the scenario schema.
"""
from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field, field_validator

from sim_core.satellite.specification import AttitudeSpec, LabSpec, SatelliteSpec
from sim_core.scenario import VehicleSpec
from sim_core.vehicle import VehicleParameters


class MappingRequest(BaseModel):
    """What to map: a satellite, the lab it is emulated in, and the quadrotor that flies it."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    satellite: SatelliteSpec = Field(default_factory=SatelliteSpec)
    lab: LabSpec = Field(default_factory=LabSpec)
    vehicle: VehicleSpec = Field(default_factory=VehicleSpec, description="Quadrotor preset name or preset plus overrides.")

    @field_validator("vehicle", mode="before")
    @classmethod
    def _preset_name(cls, v):
        return {"preset": v} if isinstance(v, str) else v

    def quadrotor(self) -> VehicleParameters:
        """The quadrotor's validated parameters."""
        return self.vehicle.build()


__all__ = ["AttitudeSpec", "LabSpec", "MappingRequest", "SatelliteSpec"]
