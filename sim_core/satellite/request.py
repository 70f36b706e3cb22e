"""``MappingRequest``: a satellite (or a formation of them), the lab it is emulated in, the quadrotor that flies it and how that quadrotor differs from its model.

It lives apart from :mod:`sim_core.satellite.specification` because its ``plant`` is the scenario
schema's :class:`~sim_core.scenario.PlantSpec`, and the schema imports the specification.

A formation (docs/DESIGN.md §13.6) gives ``satellites`` (2 to 8, all relative to one reference orbit
and with one maneuver duration) instead of ``satellite``, optionally one ``vehicles`` and ``plants``
entry per satellite (default each the request's ``vehicle`` and ``plant``);
:mod:`sim_core.satellite.formation` maps and flies it. A request without ``satellites`` is a single
satellite exactly as before (its dump leaves the formation fields out); a formation's ``satellite``
is unused (its dump holds the default, which validates again).
"""
from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from sim_core.disturbances import DisturbanceSettings
from sim_core.errors import ParameterError
from sim_core.satellite.maneuvers import ZERO_OFFSET_MESSAGE, holds_origin
from sim_core.satellite.specification import LabSpec, SatelliteControllerSettings, SatelliteSpec
from sim_core.scenario import PlantSpec
from sim_core.vehicle import VehicleParameters, VehicleSpec

MAX_FORMATION_MEMBERS = 8
"""Most satellites in one formation (one quadrotor each in one lab)."""


class MappingRequest(BaseModel):
    """What to map: a satellite (or a formation of satellites), the lab it is emulated in, and the quadrotor that flies it."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    satellite: SatelliteSpec = Field(default_factory=SatelliteSpec, description="The satellite (not given for a formation: use satellites).")
    lab: LabSpec = Field(default_factory=LabSpec)
    vehicle: VehicleSpec = Field(default_factory=VehicleSpec, description="Quadrotor preset name or preset plus overrides: the model its controller is designed for.")
    plant: PlantSpec = Field(default_factory=PlantSpec, description="The quadrotor as flown, relative to its model (as in a scenario): the emulation flies it.")
    satellite_controller: SatelliteControllerSettings = Field(default_factory=SatelliteControllerSettings, description="The satellite's GNC in the in-the-loop emulation.")
    disturbances: DisturbanceSettings = Field(default_factory=DisturbanceSettings, description="Lab disturbances on the quadrotor while it emulates (lab.lab_forces decides what reaches orbit).")
    satellites: list[SatelliteSpec] | None = Field(
        None, min_length=2, max_length=MAX_FORMATION_MEMBERS, exclude_if=lambda v: v is None,
        description="A formation: 2 to 8 satellites relative to one reference orbit (equal altitude_km) with one maneuver "
                    "duration, each flown by its own quadrotor in the one lab, under one similarity map. Not with satellite.")
    vehicles: list[VehicleSpec] | None = Field(
        None, exclude_if=lambda v: v is None, description="Formation: the quadrotor of each satellite (preset name or preset plus overrides), as many as "
                          "satellites; default each the request's vehicle.")
    plants: list[PlantSpec] | None = Field(
        None, exclude_if=lambda v: v is None, description="Formation: each quadrotor as flown relative to its model, as many as satellites; default each the "
                          "request's plant.")

    @field_validator("vehicle", mode="before")
    @classmethod
    def _preset_name(cls, v):
        return {"preset": v} if isinstance(v, str) else v

    @field_validator("vehicles", mode="before")
    @classmethod
    def _preset_names(cls, v):
        return [{"preset": x} if isinstance(x, str) else x for x in v] if isinstance(v, list) else v

    @model_validator(mode="after")
    def _formation(self) -> MappingRequest:
        if self.satellites is None:
            for name in ("vehicles", "plants"):
                if getattr(self, name) is not None:
                    raise ParameterError(name, "is for a formation: give satellites too (or use vehicle / plant)")
            if holds_origin(self.satellite.maneuver) and self.lab.formation_size_m is None:  # a formation's member may
                raise ParameterError(("satellite", "maneuver", "offset_m"), ZERO_OFFSET_MESSAGE)
            return self
        if "satellite" in self.model_fields_set and self.satellite != SatelliteSpec():
            # (a formation's dump carries the unused default satellite: that one validates again)
            raise ParameterError("satellite", "give either satellite (one satellite) or satellites (a formation), not both")
        count = len(self.satellites)
        for name in ("vehicles", "plants"):
            given = getattr(self, name)
            if given is not None and len(given) != count:
                raise ParameterError(name, f"needs one entry per satellite: {count} satellites, {len(given)} {name}")
        first = self.satellites[0]
        for i, sat in enumerate(self.satellites[1:], start=1):
            if sat.altitude_km != first.altitude_km:
                raise ParameterError(("satellites", i, "altitude_km"),
                                     f"is {sat.altitude_km:g} km, satellites[0] flies at {first.altitude_km:g} km: a formation's "
                                     "satellites move relative to one reference orbit (give every member the same altitude_km)")
            if sat.maneuver_duration_s != first.maneuver_duration_s:
                raise ParameterError(("satellites", i, "duration_s"),
                                     f"gives a {sat.maneuver_duration_s:.6g} s maneuver, satellites[0] a "
                                     f"{first.maneuver_duration_s:.6g} s one: a formation is flown on one time grid "
                                     "(give every member the same duration_s)")
        return self

    @property
    def is_formation(self) -> bool:
        """Whether the request is a formation (``satellites`` given)."""
        return self.satellites is not None

    def member_satellites(self) -> list[SatelliteSpec]:
        """The satellites: ``satellites`` for a formation, else ``[satellite]``.

        Returns
        -------
        list of SatelliteSpec
        """
        return list(self.satellites) if self.satellites is not None else [self.satellite]

    def member_vehicles(self) -> list[VehicleSpec]:
        """Each satellite's quadrotor model: ``vehicles`` or, for each member, the request's ``vehicle``.

        Returns
        -------
        list of VehicleSpec
        """
        return list(self.vehicles) if self.vehicles is not None else [self.vehicle] * len(self.member_satellites())

    def member_plants(self) -> list[PlantSpec]:
        """Each quadrotor as flown: ``plants`` or, for each member, the request's ``plant``.

        Returns
        -------
        list of PlantSpec
        """
        return list(self.plants) if self.plants is not None else [self.plant] * len(self.member_satellites())

    def quadrotor(self) -> VehicleParameters:
        """The quadrotor's validated parameters (its model, not the plant).

        Returns
        -------
        VehicleParameters
        """
        return self.vehicle.build()
