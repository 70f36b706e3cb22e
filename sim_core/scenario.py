"""The one scenario schema: the form, the REST API, the CLI and batch runs all use it.

A scenario says which vehicle flies (a preset plus overrides), how the plant differs from it
(parametric uncertainty), which controller flies it, what it tracks, from where, for how long,
at which rates, and under which disturbances.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from functools import cached_property
from typing import Any, ClassVar

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from sim_core.cached_model import CachedDerivedModel
from sim_core.controllers import ControllerSettings, OpenLoopSettings
from sim_core.controllers.base import DesignContext
from sim_core.disturbances import DisturbanceSettings
from sim_core.errors import ParameterError
from sim_core.layout import R_YAW
from sim_core.ranges import (MAX_POSITION_M, POSITION_RANGE, Integer, Position3, Real, components, plausible,
                             range_text)
from sim_core.trajectories import HoverReference, ReferenceSettings
from sim_core.vehicle import VEHICLE, VehicleParameters, VehicleSpec

Vector3 = tuple[float, float, float]
MAX_DURATION_S = 3600.0
MAX_PHYSICS_RATE_HZ = 20000.0
MAX_STEPS = 5_000_000
# Vehicle parameter -> the plant field that scales it.
PLANT_SCALE_OF = {"mass_kg": "mass_scale", "inertia_kgm2": "inertia_scale",
                  "thrust_coefficient": "thrust_coefficient_scale", "drag_coefficient": "drag_coefficient_scale"}


def _finite(value: Any) -> None:
    values = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(values)):
        raise ValueError("must be finite")


MAX_PLANT_SCALE = 10.0
_PlantScale = components(0.0, MAX_PLANT_SCALE, low_open=True)
_PLANT_WHY = "a plant ten times off its nominal is another vehicle, not an uncertain one"
MAX_SPEED_M_S = 1e3         # three times the speed of sound: no multirotor flies it
MAX_BODY_RATE_RAD_S = 1e3   # 160 turns a second: beyond what any airframe survives
_Speed = components(-MAX_SPEED_M_S, MAX_SPEED_M_S)
_BodyRate = components(-MAX_BODY_RATE_RAD_S, MAX_BODY_RATE_RAD_S)
_RotorSpeed = components(0.0, 1e5)
_QuaternionComponent = Real  # any scale: the quaternion is normalised


class PlantSpec(BaseModel):
    """How the flown plant differs from the nominal vehicle the controller was designed for."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    mass_scale: float = plausible(1.0, 0, MAX_PLANT_SCALE, low_open=True, description="Plant mass / nominal mass.",
                                  why=_PLANT_WHY)
    inertia_scale: _PlantScale | tuple[_PlantScale, _PlantScale, _PlantScale] = Field(
        1.0, description="Plant inertia / nominal (scalar or per axis). Plausible range of each "
                         f"{range_text(0, MAX_PLANT_SCALE, low_open=True)}: {_PLANT_WHY}.")
    thrust_coefficient_scale: float = plausible(1.0, 0, MAX_PLANT_SCALE, low_open=True,
                                                description="Plant b / nominal b.", why=_PLANT_WHY)
    drag_coefficient_scale: float = plausible(1.0, 0, MAX_PLANT_SCALE, low_open=True,
                                              description="Plant d / nominal d.", why=_PLANT_WHY)


class InitialState(BaseModel):
    """State at t = 0; rotor speeds default to the nominal hover speed."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    position_m: Position3 = Field((0.0, 0.0, 0.0), description="Position (m), inertial. " + POSITION_RANGE)
    velocity_m_s: tuple[_Speed, _Speed, _Speed] = Field(
        (0.0, 0.0, 0.0), description="Velocity (m/s), inertial. Plausible range of each component "
                                     f"{range_text(-MAX_SPEED_M_S, MAX_SPEED_M_S)}: three times the speed of sound.")
    quaternion: tuple[_QuaternionComponent, _QuaternionComponent, _QuaternionComponent, _QuaternionComponent] = Field(
        (1.0, 0.0, 0.0, 0.0), description="Scalar first, body -> inertial; normalised (so any non-zero scale will do).")
    body_rates_rad_s: tuple[_BodyRate, _BodyRate, _BodyRate] = Field(
        (0.0, 0.0, 0.0), description="Body rates (rad/s). Plausible range of each component "
                                     f"{range_text(-MAX_BODY_RATE_RAD_S, MAX_BODY_RATE_RAD_S)}: 160 turns a second.")
    rotor_speeds_rad_s: tuple[_RotorSpeed, _RotorSpeed, _RotorSpeed, _RotorSpeed] | None = Field(
        None, description="Rotor speeds (rad/s); default the nominal hover speed. Plausible range of each "
                          f"{range_text(0, 1e5)}: rotors spin one way, at most about 1e6 rpm.")

    @field_validator("position_m", "velocity_m_s", "body_rates_rad_s", "quaternion", "rotor_speeds_rad_s")
    @classmethod
    def _finite_values(cls, v):
        if v is not None:
            _finite(v)
        return v

    @field_validator("quaternion")
    @classmethod
    def _unit(cls, v):
        scale = max(abs(c) for c in v)  # scale first so huge components cannot overflow the norm
        if scale == 0.0 or math.hypot(*(c / scale for c in v)) * scale < 1e-6:
            raise ValueError("must be non-zero")
        scaled = [c / scale for c in v]
        norm = math.hypot(*scaled)
        return tuple(c / norm for c in scaled)


class DivergenceLimits(BaseModel):
    """When a run counts as diverged and stops."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    max_distance_m: float = plausible(100.0, 0, 2 * MAX_POSITION_M, low_open=True,
                                      description="Fly-away: distance from the reference (m).",
                                      why="twice the farthest position the schema admits")
    max_body_rate_rad_s: float = plausible(50.0, 0, MAX_BODY_RATE_RAD_S, low_open=True,
                                           description="Over-spin: any body rate (rad/s).",
                                           why="the fastest body rate the schema admits")


class Scenario(CachedDerivedModel):
    """One simulated flight. See the README for a worked example."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    name: str = Field("scenario", max_length=200)
    vehicle: VehicleSpec = Field(default_factory=VehicleSpec, description="Preset name or preset plus overrides.")
    plant: PlantSpec = Field(default_factory=PlantSpec)
    controller: ControllerSettings = Field(default_factory=OpenLoopSettings)
    reference: ReferenceSettings = Field(default_factory=HoverReference)
    initial_state: InitialState = Field(default_factory=InitialState)
    duration_s: float = plausible(10.0, 0, MAX_DURATION_S, low_open=True, description="Simulated time (s).",
                                  why="an hour, longer than any quadrotor flies on one charge")
    physics_rate_hz: float = plausible(1000.0, 0, MAX_PHYSICS_RATE_HZ, low_open=True, description="RK4 rate (Hz).",
                                       why="above 20 kHz the rotor and motor dynamics gain nothing")
    control_rate_hz: float = plausible(100.0, 0.1, MAX_PHYSICS_RATE_HZ,
                                       description="Controller rate (Hz); divides the physics rate.",
                                       why="at most the physics rate; below 0.1 Hz nothing is controlled")
    disturbances: DisturbanceSettings = Field(default_factory=DisturbanceSettings)
    divergence: DivergenceLimits = Field(default_factory=DivergenceLimits)
    seed: Integer = Field(0, ge=0, lt=2**63, description="Random seed (gusts, sensor noise).")
    # What each cached vehicle is derived from: a copy that changes none of these keeps it.
    derived_from: ClassVar[dict[str, tuple[str, ...]]] = {"nominal_vehicle": ("vehicle",),
                                                          "plant_vehicle": ("vehicle", "plant"),
                                                          "design_context": ("reference",)}

    @field_validator("vehicle", mode="before")
    @classmethod
    def _preset_name(cls, v):
        return {"preset": v} if isinstance(v, str) else v

    @model_validator(mode="after")
    def _rates(self) -> Scenario:
        ratio = self.physics_rate_hz / self.control_rate_hz
        if self.control_rate_hz > self.physics_rate_hz:
            raise ParameterError("control_rate_hz", "must not exceed physics_rate_hz")
        if abs(ratio - round(ratio)) > 1e-9 * ratio:
            raise ParameterError("control_rate_hz", f"must divide physics_rate_hz (ratio {ratio:g} is not whole)")
        if self.steps > MAX_STEPS:
            raise ParameterError("duration_s", f"duration_s × physics_rate_hz = {self.steps} steps exceeds the limit of {MAX_STEPS}")
        if self.control_steps < 1:
            raise ParameterError("duration_s", "is shorter than one control period")
        return self

    # --- derived ------------------------------------------------------------------------------
    @property
    def substeps(self) -> int:
        """Physics steps per control step."""
        return int(round(self.physics_rate_hz / self.control_rate_hz))

    @property
    def control_steps(self) -> int:
        """Number of control steps (the run's duration rounded down to whole control periods)."""
        return int(math.floor(self.duration_s * self.control_rate_hz + 1e-9))

    @property
    def steps(self) -> int:
        """Number of physics steps."""
        return self.control_steps * self.substeps

    @property
    def physics_dt_s(self) -> float:
        """Physics step (s)."""
        return 1.0 / self.physics_rate_hz

    @cached_property
    def nominal_vehicle(self) -> VehicleParameters:
        """The vehicle the controller is designed for."""
        return self.vehicle.build()

    @cached_property
    def plant_vehicle(self) -> VehicleParameters:
        """The vehicle actually flown: the nominal one scaled by ``plant``."""
        p = self.plant
        try:
            return self.nominal_vehicle.scaled(p.mass_scale, p.inertia_scale, p.thrust_coefficient_scale, p.drag_coefficient_scale)
        except ParameterError as exc:
            scaled = [PLANT_SCALE_OF[f] for f in (*exc.depends_on, *exc.location[-1:])
                      if f in PLANT_SCALE_OF and getattr(p, PLANT_SCALE_OF[f]) != 1.0]
            where = ("plant", scaled[0]) if scaled else ("plant",)
            raise ParameterError(where, f"the plant's {exc.field} is impossible: {exc.message}") from None

    @cached_property
    def design_context(self) -> DesignContext:
        """What the controller's design needs to know of this flight besides the nominal vehicle.

        Returns
        -------
        DesignContext
            The reference's ``type`` and its heading at t = 0 (rad).

        Raises
        ------
        ParameterError
            A reference whose heading at t = 0 is not finite.
        """
        yaw = float(self.reference.sample(np.zeros(1))[0, R_YAW])
        return DesignContext(reference_type=str(getattr(self.reference, "type", "")), initial_yaw_rad=yaw)

    def initial_vector(self) -> np.ndarray:
        """Initial 17-state ``[p, v, q, ω, Ω]``."""
        s = self.initial_state
        speeds = s.rotor_speeds_rad_s or (self.nominal_vehicle.hover_rotor_speed_rad_s,) * 4
        return np.concatenate([s.position_m, s.velocity_m_s, s.quaternion, s.body_rates_rad_s, speeds])

    def time_grid(self) -> np.ndarray:
        """Physics-step times (s), ``steps + 1`` values from 0."""
        return np.arange(self.steps + 1) * self.physics_dt_s


SCALE_AT_ONCE_MIN = 8  # members sharing a vehicle specification from which plant_vectors scales them at once


def plant_vectors(scenarios: Sequence[Scenario]) -> np.ndarray:
    """Each scenario's plant vehicle as rows of the compiled loop's vehicle layout.

    The values ``VehicleParameters.to_vectors([s.plant_vehicle for s in scenarios])`` gives, bit
    for bit, without building a :class:`~sim_core.vehicle.VehicleParameters` per member: members
    with equal vehicle specifications scale their one nominal vehicle at once
    (:meth:`~sim_core.vehicle.VehicleParameters.scaled_vectors`), and only members near a limit
    are validated one by one. Members whose plant vehicle is already derived, and groups of fewer
    than :data:`SCALE_AT_ONCE_MIN` members (a single run), pack their own ``plant_vehicle``.

    Parameters
    ----------
    scenarios : sequence of Scenario

    Returns
    -------
    ndarray, shape (N, V)

    Raises
    ------
    ParameterError
        The first impossible plant, as :attr:`Scenario.plant_vehicle` reports it.
    """
    spec_keys: dict[int, str] = {}
    groups: dict[str, list[int]] = {}
    derived: list[int] = []  # members whose plant vehicle exists already: their own rows are cheaper
    for i, s in enumerate(scenarios):
        if s.is_derived("plant_vehicle"):
            derived.append(i)
            continue
        key = spec_keys.get(id(s.vehicle))
        if key is None:
            key = spec_keys[id(s.vehicle)] = s.vehicle.model_dump_json()
        groups.setdefault(key, []).append(i)
    out = np.empty((len(scenarios), VEHICLE.size))
    for members in groups.values():
        if len(members) < SCALE_AT_ONCE_MIN:  # numpy's per-call cost outweighs a few VehicleParameters
            derived.extend(members)
            continue
        plants = [scenarios[i].plant for i in members]
        inertia_scales = [p.inertia_scale for p in plants]
        if not all(isinstance(v, float) for v in inertia_scales):
            inertia_scales = [np.broadcast_to(np.asarray(v, dtype=float), (3,)) for v in inertia_scales]
        rows, doubtful = scenarios[members[0]].nominal_vehicle.scaled_vectors(
            [p.mass_scale for p in plants], inertia_scales, [p.thrust_coefficient_scale for p in plants],
            [p.drag_coefficient_scale for p in plants])
        for j in np.flatnonzero(doubtful):
            scenarios[members[j]].plant_vehicle  # noqa: B018 (raises naming the field, or accepts the member)
        out[members] = rows
    if derived:
        derived.sort()  # validated in member order
        out[derived] = VehicleParameters.to_vectors([scenarios[i].plant_vehicle for i in derived])
    return out


def load_scenario(data: dict[str, Any] | str) -> Scenario:
    """Validate a scenario from a dict or a JSON string (raises ``pydantic.ValidationError``).

    Parameters
    ----------
    data : dict or str
        The scenario, or its JSON text.

    Returns
    -------
    Scenario
    """
    if isinstance(data, str):
        return Scenario.model_validate_json(data)
    return Scenario.model_validate(data)
