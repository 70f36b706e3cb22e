"""Satellite emulation inputs (pydantic): ``SatelliteSpec``, ``LabSpec``, the GNC settings and the flown satellite's perturbation.

They import nothing from the scenario schema (the trajectory registry imports this module while
the schema is being built); the request that adds the quadrotor and its plant,
:class:`~sim_core.satellite.request.MappingRequest`, lives in :mod:`sim_core.satellite.request`.

Attitude convention. The satellite holds a fixed attitude relative to LVLH (x radial, y
along-track, z cross-track). It is given either as a quaternion (scalar first, body -> LVLH) or as
intrinsic Z-Y-X angles ``yaw, pitch, roll`` (deg) relative to the *level* frame whose axes are
(along-track, cross-track, radial): yaw about the radial (zenith) axis, pitch about the
cross-track axis, roll about the along-track axis, the usual spacecraft axes. With all three zero
the body x axis points along-track and the body z axis radially up, which the quadrotor (body z =
thrust = up) can hold; its yaw becomes the quadrotor's yaw reference.
"""
from __future__ import annotations

import math
from functools import cached_property
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from sim_core import quaternion
from sim_core.cached_model import CachedDerivedModel
from sim_core.errors import ParameterError
from sim_core.ranges import components, plausible, range_text
from sim_core.satellite.maneuvers import Circumnavigation, Maneuver
from sim_core.satellite.presets import SATELLITE_PRESETS
from sim_core.satellite.relative_motion import MIN_ALTITUDE_KM, mean_motion_rad_s, orbit_radius_m

Vector3 = tuple[float, float, float]
Matrix3 = tuple[Vector3, Vector3, Vector3]
MAX_ALTITUDE_KM = 100_000.0
MAX_MANEUVER_DURATION_S = 10 * 86400.0
LAB_MAX_DURATION_S = 3600.0
"""Longest lab flight: the scenario schema's ``MAX_DURATION_S``."""
# Plausible ranges of a satellite (sim_core.ranges): from a 4 g chip satellite (KickSat Sprite) to
# above the ISS (420 t, principal moments about 1e8 kg·m²), with margin.
SATELLITE_MASS_RANGE_KG = (1e-3, 1e6)
SATELLITE_INERTIA_RANGE_KGM2 = (1e-9, 1e10)
MAX_SATELLITE_THRUST_N = 1e6
MAX_SATELLITE_TORQUE_NM = 1e6
MAX_LAB_EXTENT_M = 1e3
_SatelliteEntry = components(-SATELLITE_INERTIA_RANGE_KGM2[1], SATELLITE_INERTIA_RANGE_KGM2[1])
_SatelliteThrust = components(0.0, MAX_SATELLITE_THRUST_N)
_SatelliteForce = components(-1e3, 1e3)
_SatelliteTorque = components(0.0, MAX_SATELLITE_TORQUE_NM)
_LabCoordinate = components(-MAX_LAB_EXTENT_M, MAX_LAB_EXTENT_M)
_LabPoint = tuple[_LabCoordinate, _LabCoordinate, _LabCoordinate]
_SATELLITE_WHY = "from a 4 g chip satellite to above the ISS"
LAB_RANGE = (f"Plausible range of each component {range_text(-MAX_LAB_EXTENT_M, MAX_LAB_EXTENT_M)} m: "
             "larger than any indoor flight hall.")
DEFAULT_DOWNWASH_RATIO = 2.5
"""Vertical over horizontal semi-axis of the formation's separation ellipsoid (as Crazyswarm's collision ellipsoid)."""
LVLH_AXES = {"radial": 0, "along_track": 1, "cross_track": 2}
LEVEL_FROM_LVLH = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
"""Rows: the level frame's axes (along-track, cross-track, radial) in LVLH components."""


def _triple(value: Any) -> Any:
    """Accept a scalar for a per-axis quantity (the same on every axis)."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):  # true is no thrust
        return (float(value),) * 3
    return value


class AttitudeSpec(BaseModel):
    """The satellite's fixed attitude in LVLH: a quaternion or yaw/pitch/roll (see module docstring)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    quaternion: tuple[float, float, float, float] | None = Field(
        None, description="Scalar first, body -> LVLH (x radial, y along-track, z cross-track); normalised.")
    yaw_deg: float = Field(0.0, strict=True, ge=-360, le=360, description="About the radial axis (deg).")
    pitch_deg: float = Field(0.0, strict=True, ge=-90, le=90, description="About the cross-track axis (deg).")
    roll_deg: float = Field(0.0, strict=True, ge=-360, le=360, description="About the along-track axis (deg).")

    @field_validator("quaternion")
    @classmethod
    def _unit(cls, v):
        if v is None:
            return v
        if not all(math.isfinite(c) for c in v):
            raise ValueError("quaternion must be finite")
        norm = math.sqrt(sum(c * c for c in v))
        if norm < 1e-6:
            raise ValueError("quaternion must be non-zero")
        return tuple(c / norm for c in v)

    @model_validator(mode="after")
    def _one_form(self) -> AttitudeSpec:
        if self.quaternion is not None and (self.yaw_deg or self.pitch_deg or self.roll_deg):
            raise ValueError("give either quaternion or yaw_deg/pitch_deg/roll_deg, not both")
        return self

    def rotation_body_to_lvlh(self) -> np.ndarray:
        """Rotation matrix (3, 3) taking body vectors to LVLH."""
        if self.quaternion is not None:
            return quaternion.to_rotation_matrix(self.quaternion)
        q_level = quaternion.from_euler_zyx(math.radians(self.yaw_deg), math.radians(self.pitch_deg),
                                            math.radians(self.roll_deg))
        return LEVEL_FROM_LVLH.T @ quaternion.to_rotation_matrix(q_level)


class SatelliteDisturbances(BaseModel):
    """Forces on the satellite itself (orbit units): they act in the loop and in the twin exactly."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    force_lvlh_n: tuple[_SatelliteForce, _SatelliteForce, _SatelliteForce] = Field(
        (0.0, 0.0, 0.0), description="Constant force on the satellite in LVLH (x radial, y along-track, z cross-track) (N), "
                                     "e.g. differential drag along-track (negative y). Plausible range of each component "
                                     f"{range_text(-1e3, 1e3)}: far above drag and radiation pressure on any satellite.")


class SatelliteSpec(BaseModel):
    """A satellite in a circular orbit flying a maneuver relative to a target at a fixed attitude.

    Fields missing from the input are taken from ``preset`` (see :mod:`sim_core.satellite.presets`);
    with ``preset: null`` every physical field must be given.
    """

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    name: str = Field("satellite", max_length=200)
    preset: str | None = Field("cubesat_3u", description=f"Satellite preset filling missing fields: one of {sorted(SATELLITE_PRESETS)}, or null.",
                               json_schema_extra={"enum": [*sorted(SATELLITE_PRESETS), None]})
    mass_kg: float = plausible(..., *SATELLITE_MASS_RANGE_KG, description="Mass M (kg).", why=_SATELLITE_WHY)
    inertia_kgm2: tuple[tuple[_SatelliteEntry, _SatelliteEntry, _SatelliteEntry],
                        tuple[_SatelliteEntry, _SatelliteEntry, _SatelliteEntry],
                        tuple[_SatelliteEntry, _SatelliteEntry, _SatelliteEntry]] = Field(
        description="Inertia tensor about the centre of mass in body axes (kg·m²): 3 principal moments or 3×3. "
                    f"Plausible range of each principal moment {range_text(*SATELLITE_INERTIA_RANGE_KGM2)}: "
                    f"{_SATELLITE_WHY}.")
    thrust_max_n: tuple[_SatelliteThrust, _SatelliteThrust, _SatelliteThrust] = Field(
        description="Largest thrust along each body axis, either sign (N); a scalar means all three (0: none, "
                    "enough for a natural motion). Plausible range of each "
                    f"{range_text(0, MAX_SATELLITE_THRUST_N)}: more than a launcher's first stage is no thruster.")
    torque_max_nm: tuple[_SatelliteTorque, _SatelliteTorque, _SatelliteTorque] = Field(
        description="Largest torque about each body axis, either sign (N·m); a scalar means all three. Plausible "
                    f"range of each {range_text(0, MAX_SATELLITE_TORQUE_NM)}: far above any attitude actuator.")
    altitude_km: float = Field(strict=True, json_schema_extra={"minimum": MIN_ALTITUDE_KM, "maximum": MAX_ALTITUDE_KM},
                               description=f"Circular-orbit altitude of the target (km), at least {MIN_ALTITUDE_KM:g}.")
    attitude: AttitudeSpec = Field(default_factory=AttitudeSpec, description="Fixed attitude held in LVLH.")
    maneuver: Maneuver = Field(default_factory=Circumnavigation, description="What the satellite flies relative to the target.")
    duration_s: float | None = Field(None, strict=True, gt=0, le=MAX_MANEUVER_DURATION_S, description="Maneuver duration (s); default one orbital period.")
    disturbances: SatelliteDisturbances = Field(
        default_factory=SatelliteDisturbances, description="Forces on the satellite (orbit units), in the loop and in its twin.")
    isp_s: float = Field(220.0, strict=True, gt=0, le=1e5, description="Specific impulse of the thrusters (s), for the propellant mass of the emulated flight (hydrazine monopropellant ≈ 220 s, cold gas ≈ 70 s, electric ≈ 1500+ s).")

    @model_validator(mode="before")
    @classmethod
    def _fill_from_preset(cls, data: Any) -> Any:
        if not isinstance(data, dict):
            return data
        preset = data.get("preset", cls.model_fields["preset"].default)
        if preset is None:
            return data
        if not isinstance(preset, str) or preset not in SATELLITE_PRESETS:
            raise ParameterError("preset", f"unknown satellite preset {preset!r}; known: {sorted(SATELLITE_PRESETS)}")
        merged = dict(data)
        for key, value in SATELLITE_PRESETS[preset].items():
            if merged.get(key) is None:
                merged[key] = value
        return merged

    @field_validator("thrust_max_n", "torque_max_nm", mode="before")
    @classmethod
    def _scalar_per_axis(cls, v):
        return _triple(v)

    @field_validator("thrust_max_n", "torque_max_nm")
    @classmethod
    def _non_negative(cls, v, info):
        if not all(math.isfinite(c) and c >= 0 for c in v):
            raise ValueError(f"{info.field_name} must be finite and non-negative on every axis, got {list(v)}")
        return v

    @field_validator("inertia_kgm2", mode="before")
    @classmethod
    def _principal_to_matrix(cls, v):
        if isinstance(v, (list, tuple)) and any(isinstance(c, bool) for c in v):
            return v  # booleans are no moments: the strict type check refuses them
        try:
            values = np.asarray(v, dtype=float) if isinstance(v, (list, tuple)) else None
        except (TypeError, ValueError):
            return v  # not numbers: the type check that follows names what is wrong
        if values is not None and values.shape == (3,):
            return tuple(tuple(float(c) for c in row) for row in np.diag(values))
        return v

    @field_validator("inertia_kgm2")
    @classmethod
    def _rigid_body(cls, v):
        with np.errstate(over="ignore", invalid="ignore"):  # absurd magnitudes fail the checks, quietly
            return cls._check_rigid_body(v)

    @staticmethod
    def _check_rigid_body(v):
        inertia = np.asarray(v, dtype=float)
        if not np.all(np.isfinite(inertia)):
            raise ValueError("inertia_kgm2 must be finite")
        if not np.allclose(inertia, inertia.T, rtol=1e-9, atol=1e-15):
            raise ValueError("inertia_kgm2 must be symmetric")
        eig = np.sort(np.linalg.eigvalsh(inertia))
        if eig[0] <= 0:
            raise ValueError(f"inertia_kgm2 must be positive definite (eigenvalues {eig.tolist()})")
        if eig[0] + eig[1] < eig[2] * (1 - 1e-9):
            raise ValueError(f"principal moments {eig.tolist()} violate the triangle inequality "
                             "I1 + I2 >= I3 (no rigid body has them)")
        low, high = SATELLITE_INERTIA_RANGE_KGM2
        if eig[0] < low or eig[-1] > high:
            raise ValueError(f"principal moments {eig.tolist()} are outside the plausible range "
                             f"{range_text(low, high)} kg·m² ({_SATELLITE_WHY})")
        return v

    @field_validator("altitude_km")
    @classmethod
    def _orbit(cls, v):
        if not math.isfinite(v) or v < MIN_ALTITUDE_KM:
            raise ValueError(f"altitude_km must be at least {MIN_ALTITUDE_KM:g} km (below it the atmosphere "
                             f"allows no circular orbit), got {v}")
        if v > MAX_ALTITUDE_KM:
            raise ValueError(f"altitude_km must be at most {MAX_ALTITUDE_KM:g} km, got {v}")
        return v

    # --- derived ------------------------------------------------------------------------------
    @property
    def inertia(self) -> np.ndarray:
        """Inertia tensor (3, 3) in body axes (kg·m²)."""
        return np.asarray(self.inertia_kgm2, dtype=float)

    @property
    def orbit_radius_m(self) -> float:
        """Target's orbit radius ``a = R_E + altitude`` (m)."""
        return orbit_radius_m(self.altitude_km)

    @property
    def mean_motion_rad_s(self) -> float:
        """Mean motion ``n = sqrt(μ / a³)`` (rad/s)."""
        return mean_motion_rad_s(self.altitude_km)

    @property
    def orbital_period_s(self) -> float:
        """Orbital period ``2π / n`` (s)."""
        return 2.0 * math.pi / self.mean_motion_rad_s

    @property
    def maneuver_duration_s(self) -> float:
        """Maneuver duration (s): ``duration_s`` or one orbital period."""
        return float(self.duration_s) if self.duration_s is not None else self.orbital_period_s

    def rotation_body_to_lvlh(self) -> np.ndarray:
        """Rotation (3, 3) from body to LVLH axes of the fixed attitude."""
        return self.attitude.rotation_body_to_lvlh()


class LabSpec(CachedDerivedModel):
    """The lab where the quadrotor flies: volume, hover centre, time budget and emulation limits."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    volume_min_m: _LabPoint = Field((-2.0, -2.0, 0.3), description="Lower corner of the flight volume (m), lab frame (z up). " + LAB_RANGE)
    volume_max_m: _LabPoint = Field((2.0, 2.0, 3.0), description="Upper corner of the flight volume (m). " + LAB_RANGE)
    hover_centre_m: _LabPoint | None = Field(None, description="Lab point the anchor maps to (m); default the volume's centre. " + LAB_RANGE)
    flight_time_budget_s: float = Field(60.0, strict=True, gt=0, le=LAB_MAX_DURATION_S, description="Longest allowed lab flight (s).")
    emulation_tilt_limit_deg: float = Field(10.0, strict=True, gt=0, le=60, description="Roll/pitch limit while emulating (deg).")
    capability_margin: float = Field(0.7, strict=True, gt=0, le=1, description="Share of the quadrotor's horizontal, climb, descent and angular acceleration a maneuver may use (the rest is headroom for feedback).")
    fill_fraction: float = Field(0.9, strict=True, gt=0, le=1, description="Share of the distance to the walls the automatic length scale uses.")
    max_speed_m_s: float = Field(2.0, strict=True, gt=0, le=50, description="Highest lab speed allowed (m/s).")
    # Lower bounds keep 1/λ² finite in every scaled quantity (a 1e-300 time scale divided by zero).
    length_scale: float | None = Field(None, strict=True, ge=1e-9, le=1e3, description="λ_L (lab m per orbit m); default the largest that fits the volume.")
    time_scale: float | None = Field(None, strict=True, ge=1e-6, le=1e3, description="λ_T (lab s per orbit s); default the flight-time budget over the maneuver duration.")
    anchor: Literal["maneuver_centre", "target"] = Field(
        "maneuver_centre", description="Orbit point placed at the hover centre: the centre of the box around the maneuver and the target, or the target.")
    emulation_mode: Literal["in_the_loop", "replay"] = Field(
        "in_the_loop", description="in_the_loop: the satellite's own GNC and CW dynamics close the loop through the quadrotor (its mass, thrust and torque limits act); replay: the quadrotor tracks the scaled planned trajectory (the satellite's limits do not act).")
    fidelity_tolerance_percent: float = Field(
        5.0, strict=True, gt=0, le=100, description="Largest distance of the flown track from the satellite's twin (% of the maneuver size) for which "
                                       "the emulation is called faithful, and of the twin from the plan for which the maneuver is "
                                       "achieved. It judges only: the flight does not depend on it.")
    lab_forces: Literal["calibrate", "pass", "reject"] = Field(
        "calibrate", description="What happens to forces on the quadrotor its model does not explain. calibrate: the satellite's "
                                 "state is integrated in orbit and the quadrotor tracks it; its thrust scale is identified at "
                                 "the start and its lag is kept out of the satellite, while the forces its observer measures "
                                 "beyond its model (a push, wind, rotor drag) reach the satellite, scaled. reject: the same, but "
                                 "no lab force reaches the satellite (the quadrotor cancels them). pass: the quadrotor's "
                                 "measured state is the satellite's (its mass error, lag and every lab force reach orbit).")
    initial_heading_deg: float | None = Field(
        None, strict=True, ge=-360, le=360, description="Quadrotor heading about lab z at the start (deg); default the held heading. "
                                           "Another value emulates a re-acquisition of the held attitude.")
    lab_axes: tuple[str, str, str] = Field(
        ("along_track", "cross_track", "radial"),
        description="LVLH axis along lab x, y, z: 'radial', 'along_track', 'cross_track', each optionally prefixed with '-'; must be right-handed.")
    # The formation fields are left out of a dump at their defaults (exclude_if), so a single satellite's
    # lab, and every scenario, stored run and cache key that holds it, dumps exactly as before they existed.
    min_separation_m: float | None = Field(
        None, strict=True, gt=0, le=MAX_LAB_EXTENT_M, exclude_if=lambda v: v is None,
        description="Formation: the closest two quadrotors may come (lab m, in the separation ellipsoid's metric "
                    "sqrt(dx² + dy² + (dz/downwash_ratio)²)); default two rotor-tip radii of the largest member's "
                    "quadrotor, 3 × its arm length (sim_core.satellite.formation.default_min_separation_m). "
                    "A single satellite ignores it.")
    downwash_ratio: float = Field(
        DEFAULT_DOWNWASH_RATIO, strict=True, ge=1, le=10, exclude_if=lambda v: v == DEFAULT_DOWNWASH_RATIO,
        description="Formation: vertical over horizontal semi-axis of the separation ellipsoid (a quadrotor's downwash "
                    "reaches farther below it than beside it; Crazyswarm's collision ellipsoid uses about 2.5).")
    formation_size_m: float | None = Field(
        None, strict=True, gt=0, le=1e6, exclude_if=lambda v: v is None,
        description="Set by a formation for each member (sim_core.satellite.formation.member_requests): the size of the "
                    "formation (orbit m, the diagonal of the box around every member's maneuver and the LVLH origin). "
                    "When set, the member's errors are quoted against it (fidelity_tolerance_percent), its GNC's default "
                    "Bryson scales use it, and a member that holds still can be mapped. Leave it unset for one satellite.")

    @field_validator("volume_min_m", "volume_max_m", "hover_centre_m")
    @classmethod
    def _finite(cls, v, info):
        if v is not None and not all(math.isfinite(c) for c in v):
            raise ValueError(f"{info.field_name} must be finite")
        return v

    @field_validator("lab_axes")
    @classmethod
    def _axes(cls, v):
        matrix = np.zeros((3, 3))
        for row, name in enumerate(v):
            sign = -1.0 if name.startswith("-") else 1.0
            key = name.lstrip("-+")
            if key not in LVLH_AXES:
                raise ParameterError((row,), f"unknown axis {name!r}; use {sorted(LVLH_AXES)} with an optional '-'")
            matrix[row, LVLH_AXES[key]] = sign
        if abs(np.linalg.det(matrix) - 1.0) > 1e-9:
            raise ValueError(f"must name each LVLH axis once and form a right-handed frame, got {list(v)}")
        return v

    @model_validator(mode="after")
    def _volume(self) -> LabSpec:
        lo, hi = np.asarray(self.volume_min_m), np.asarray(self.volume_max_m)
        if np.any(hi <= lo):
            raise ParameterError("volume_max_m", "must exceed volume_min_m on every axis")
        c = self.centre
        if np.any(c <= lo) or np.any(c >= hi):
            raise ParameterError("hover_centre_m", f"{c.tolist()} must lie inside the flight volume")
        return self

    @property
    def centre(self) -> np.ndarray:
        """Hover centre (3,) (m), lab frame."""
        if self.hover_centre_m is None:
            return 0.5 * (np.asarray(self.volume_min_m) + np.asarray(self.volume_max_m))
        return np.asarray(self.hover_centre_m, dtype=float)

    @cached_property
    def lab_from_lvlh(self) -> np.ndarray:
        """Signed permutation (3, 3): ``lab vector = M @ LVLH vector``."""
        matrix = np.zeros((3, 3))
        for row, name in enumerate(self.lab_axes):
            matrix[row, LVLH_AXES[name.lstrip("-+")]] = -1.0 if name.startswith("-") else 1.0
        return matrix


class SatelliteControllerSettings(BaseModel):
    """The satellite's own GNC in the in-the-loop emulation: planned thrust plus LQR feedback on the CW model.

    The feedback is designed by Bryson's rule from the maneuver and the satellite's thrust limit:
    the state weights are ``1/position_error_max_m²`` and ``1/velocity_error_max_m_s²``, the input
    weight per LVLH axis ``1/F_max²`` with ``F_max`` the thrust the body-axis limits give along that
    axis. The defaults do not depend on the lab's fidelity tolerance (which only judges).
    """

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    feedback: bool = Field(True, description="Close the loop on the measured relative state (off: open-loop planned thrust only).")
    position_error_max_m: float | None = Field(
        None, strict=True, gt=0, le=1e7, description="Bryson position-error scale (orbit m); default 5 % of the maneuver size.")
    velocity_error_max_m_s: float | None = Field(
        None, strict=True, gt=0, le=1e5, description="Bryson velocity-error scale (orbit m/s); default sqrt(F_max/M × position_error_max_m).")
    attitude_control: bool = Field(True, description="Slew the held attitude's yaw with the satellite's torque authority (off: the quadrotor holds the held yaw directly).")


class SatellitePerturbation(BaseModel):
    """The flown satellite as it differs from the one its GNC was designed for (Monte Carlo over the satellite)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    mass_scale: float = Field(1.0, strict=True, gt=0, le=100, description="True mass / design mass.")
    inertia_scale: float = Field(1.0, strict=True, gt=0, le=100, description="True inertia / design inertia.")
    thrust_scale: float = Field(1.0, strict=True, ge=0, le=100, description="Delivered thrust / commanded thrust.")
    thrust_misalignment_deg: Vector3 = Field(
        (0.0, 0.0, 0.0), description="Thrust misalignment as a small rotation vector in body axes (deg), each component within ±90.")

    @field_validator("thrust_misalignment_deg")
    @classmethod
    def _within_90(cls, v):
        if any(abs(c) > 90.0 for c in v):
            raise ValueError(f"thrust_misalignment_deg must be within ±90 deg on every axis, got {list(v)}")
        return v
