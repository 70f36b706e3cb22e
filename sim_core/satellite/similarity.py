"""The dynamic-similarity map between LVLH (orbit) and the lab, and where a maneuver sits in the lab (docs/DESIGN.md §12).

A lab point is ``p = c + λ_L M (r − r_a)`` at lab time ``t_lab = λ_T t`` (see
:mod:`sim_core.satellite.mapping` for how λ_L and λ_T are chosen). This module needs no vehicle
and no scenario, so the ``satellite`` reference imports it directly.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
from numpy.typing import NDArray

from sim_core import quaternion
from sim_core.errors import ParameterError
from sim_core.satellite.design import emulation_vector, feedback_gain
from sim_core.satellite.in_the_loop import fly_twin
from sim_core.satellite.maneuvers import required_thrust
from sim_core.satellite.specification import LabSpec, SatelliteControllerSettings, SatellitePerturbation, SatelliteSpec

Array = NDArray[np.float64]
FINE_SAMPLES = 2001
"""Samples over the maneuver used for peaks, limits and finite differences."""


# --- the similarity transform ------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class SimilarityMap:
    """The affine space-time map between LVLH (orbit) and the lab, and its inverse.

    Attributes
    ----------
    length_scale, time_scale : float
        λ_L (lab m per orbit m), λ_T (lab s per orbit s).
    anchor_lvlh_m : ndarray (3,)
        LVLH point mapped to the hover centre.
    centre_lab_m : ndarray (3,)
        Hover centre in the lab.
    lab_from_lvlh : ndarray (3, 3)
        Signed permutation, ``lab vector = M @ LVLH vector``.
    held_attitude_lab : ndarray (3, 3)
        The satellite's fixed attitude as a body -> lab rotation.
    """

    length_scale: float
    time_scale: float
    anchor_lvlh_m: Array
    centre_lab_m: Array
    lab_from_lvlh: Array
    held_attitude_lab: Array

    @property
    def held_yaw_rad(self) -> float:
        """Heading of the held attitude about lab z (intrinsic Z-Y-X yaw), the quadrotor's yaw reference."""
        yaw, _, _ = quaternion.to_euler_zyx(quaternion.from_rotation_matrix(self.held_attitude_lab))
        return float(yaw)

    @property
    def unemulated_tilt_deg(self) -> float:
        """Angle between the held attitude's body z and lab z: roll/pitch the quadrotor does not hold."""
        return math.degrees(math.acos(float(np.clip(self.held_attitude_lab[2, 2], -1.0, 1.0))))

    def time_to_lab(self, t_orbit: Array) -> Array:
        """Orbit times (s) -> lab times ``λ_T t``.

        Parameters
        ----------
        t_orbit : ndarray
            Times in orbit seconds, any shape.

        Returns
        -------
        ndarray
            Lab seconds, same shape.
        """
        return np.asarray(t_orbit, dtype=float) * self.time_scale

    def time_to_orbit(self, t_lab: Array) -> Array:
        """Lab times (s) -> orbit times ``t / λ_T``.

        Parameters
        ----------
        t_lab : ndarray
            Times in lab seconds, any shape.

        Returns
        -------
        ndarray
            Orbit seconds, same shape.
        """
        return np.asarray(t_lab, dtype=float) / self.time_scale

    def position_to_lab(self, r: Array) -> Array:
        """LVLH positions (..., 3) -> lab positions (..., 3).

        ``p = c + λ_L M (r − r_a)``, with ``c`` :attr:`centre_lab_m`, ``r_a`` :attr:`anchor_lvlh_m` and
        ``M`` :attr:`lab_from_lvlh`.

        Parameters
        ----------
        r : ndarray, shape (..., 3)
            Relative positions in LVLH (x radial, y along-track, z cross-track), orbit metres.

        Returns
        -------
        ndarray, shape (..., 3)
            Positions in the lab's inertial z-up frame, lab metres.
        """
        return self.centre_lab_m + self.length_scale * (np.asarray(r, dtype=float) - self.anchor_lvlh_m) @ self.lab_from_lvlh.T

    def position_to_orbit(self, p: Array) -> Array:
        """Lab positions (..., 3) -> LVLH positions (..., 3).

        The inverse of :meth:`position_to_lab`: ``r = r_a + Mᵀ (p − c) / λ_L``.

        Parameters
        ----------
        p : ndarray, shape (..., 3)
            Positions in the lab's inertial z-up frame, lab metres.

        Returns
        -------
        ndarray, shape (..., 3)
            Relative positions in LVLH, orbit metres.
        """
        return self.anchor_lvlh_m + (np.asarray(p, dtype=float) - self.centre_lab_m) @ self.lab_from_lvlh / self.length_scale

    def velocity_to_lab(self, v: Array) -> Array:
        """LVLH velocities (..., 3) -> lab velocities, ``(λ_L/λ_T) M v``.

        Parameters
        ----------
        v : ndarray, shape (..., 3)
            Relative velocities in LVLH axes, orbit m/s.

        Returns
        -------
        ndarray, shape (..., 3)
            Velocities in the lab's inertial z-up axes, lab m/s (no offset: velocities are not anchored).
        """
        return (self.length_scale / self.time_scale) * np.asarray(v, dtype=float) @ self.lab_from_lvlh.T

    def velocity_to_orbit(self, v: Array) -> Array:
        """Lab velocities (..., 3) -> LVLH velocities, ``(λ_T/λ_L) Mᵀ v``.

        Parameters
        ----------
        v : ndarray, shape (..., 3)
            Velocities in the lab's inertial z-up axes, lab m/s.

        Returns
        -------
        ndarray, shape (..., 3)
            Relative velocities in LVLH axes, orbit m/s.
        """
        return (self.time_scale / self.length_scale) * np.asarray(v, dtype=float) @ self.lab_from_lvlh

    def acceleration_to_lab(self, a: Array) -> Array:
        """LVLH accelerations (..., 3) -> lab accelerations, ``(λ_L/λ_T²) M a``.

        Parameters
        ----------
        a : ndarray, shape (..., 3)
            Accelerations in LVLH axes, orbit m/s² (gravity excluded).

        Returns
        -------
        ndarray, shape (..., 3)
            Accelerations in the lab's inertial z-up axes, lab m/s² (gravity excluded).
        """
        return (self.length_scale / self.time_scale**2) * np.asarray(a, dtype=float) @ self.lab_from_lvlh.T

    def acceleration_to_orbit(self, a: Array) -> Array:
        """Lab accelerations (..., 3) -> LVLH accelerations, ``(λ_T²/λ_L) Mᵀ a``.

        Parameters
        ----------
        a : ndarray, shape (..., 3)
            Accelerations in the lab's inertial z-up axes, lab m/s² (gravity excluded).

        Returns
        -------
        ndarray, shape (..., 3)
            Accelerations in LVLH axes, orbit m/s².
        """
        return (self.time_scale**2 / self.length_scale) * np.asarray(a, dtype=float) @ self.lab_from_lvlh

    def lab_reference(self, satellite: SatelliteSpec, t_lab: Array) -> dict[str, Array]:
        """Lab position, velocity, acceleration (T, 3) of the scaled maneuver at lab times ``t_lab``.

        Parameters
        ----------
        satellite : SatelliteSpec
            The satellite whose maneuver is mapped (its kinematics, mean motion and duration in orbit
            units).
        t_lab : ndarray, shape (T,)
            Lab times (s) from the maneuver's start; orbit time is ``t_lab / λ_T``.

        Returns
        -------
        dict of str to ndarray
            ``position_m`` (lab m), ``velocity_m_s`` (lab m/s) and ``acceleration_m_s2`` (lab m/s²), each
            (T, 3) in the lab's inertial z-up frame.
        """
        t_orbit = self.time_to_orbit(t_lab)
        r, v, a = satellite.maneuver.kinematics(t_orbit, satellite.mean_motion_rad_s, satellite.maneuver_duration_s)
        return {"position_m": self.position_to_lab(r), "velocity_m_s": self.velocity_to_lab(v),
                "acceleration_m_s2": self.acceleration_to_lab(a)}


@dataclasses.dataclass(frozen=True)
class _Geometry:
    """Where the maneuver sits: box around maneuver and target, anchor, room to the walls."""

    size_m: float
    anchor: Array
    extent_pos: Array      # per lab axis, farthest excursion towards +axis per unit λ_L (m)
    extent_neg: Array
    room_pos: Array        # distance from hover centre to the + wall (m)
    room_neg: Array
    fit_length_scale: float


def _geometry(r: Array, lab: LabSpec, extra: Array | None = None) -> _Geometry:
    points = np.vstack([r, np.zeros((1, 3))])  # the target is part of the scene
    lo, hi = points.min(axis=0), points.max(axis=0)
    size = float(np.linalg.norm(hi - lo))
    if extra is not None:  # the twin's track is placed too, but errors stay quoted against the maneuver's size
        points = np.vstack([points, extra])
        lo, hi = points.min(axis=0), points.max(axis=0)
    anchor = 0.5 * (lo + hi) if lab.anchor == "maneuver_centre" else np.zeros(3)
    d = (points - anchor) @ lab.lab_from_lvlh.T
    ext_pos = np.maximum(d.max(axis=0), 0.0)
    ext_neg = np.maximum(-d.min(axis=0), 0.0)
    c = lab.centre
    room_pos = np.asarray(lab.volume_max_m) - c
    room_neg = c - np.asarray(lab.volume_min_m)
    with np.errstate(divide="ignore", over="ignore"):  # a subnormal extent gives an infinite ratio, as a zero one
        ratios = np.concatenate([np.where(ext_pos > 0, room_pos / ext_pos, np.inf),
                                 np.where(ext_neg > 0, room_neg / ext_neg, np.inf)])
    fit = float(ratios.min())
    if lab.formation_size_m is not None:
        # A formation's member: its errors are quoted against the formation's size, and a member that
        # holds still (no extent of its own: fit is infinite) is placed by the formation's map.
        return _Geometry(float(lab.formation_size_m), anchor, ext_pos, ext_neg, room_pos, room_neg, fit)
    if not math.isfinite(fit) or size <= 0:
        raise ParameterError("satellite.maneuver", "has no spatial extent to map")
    return _Geometry(size, anchor, ext_pos, ext_neg, room_pos, room_neg, fit)


def maneuver_size_m(satellite: SatelliteSpec) -> float:
    """Diagonal of the box around the maneuver and the target (orbit m): the size errors are quoted against.

    Parameters
    ----------
    satellite : SatelliteSpec

    Returns
    -------
    float
    """
    points = np.vstack([satellite_samples(satellite)["position_m"], np.zeros((1, 3))])
    return float(np.linalg.norm(points.max(axis=0) - points.min(axis=0)))


def judged_size_m(satellite: SatelliteSpec, lab: LabSpec) -> float:
    """The size (orbit m) a satellite's errors are quoted against and its GNC's default Bryson scales use.

    :func:`maneuver_size_m` for a single satellite; a formation's member (``lab.formation_size_m``
    set by :func:`sim_core.satellite.formation.member_requests`) uses the formation's size.

    Parameters
    ----------
    satellite : SatelliteSpec
    lab : LabSpec

    Returns
    -------
    float
    """
    return float(lab.formation_size_m) if lab.formation_size_m is not None else maneuver_size_m(satellite)


TWIN_CONTROL_PERIOD_S = 0.01
"""Lab control period of the twin the mapping places in the volume (the emulation's default 100 Hz)."""


def planned_twin_track_m(satellite: SatelliteSpec, lab: LabSpec, settings: SatelliteControllerSettings) -> Array:
    """Positions (K + 1, 3) (LVLH, orbit m) of the satellite's twin flying its maneuver from the plan's start.

    What the satellite itself would do (its GNC, saturation and satellite-side disturbances, no lab):
    the in-the-loop mapping fits this track into the flight volume as well as the plan, so a
    satellite that misses its maneuver is still emulated inside the lab.

    Parameters
    ----------
    satellite : SatelliteSpec
    lab : LabSpec
    settings : SatelliteControllerSettings

    Returns
    -------
    ndarray
    """
    n = satellite.mean_motion_rad_s
    duration = satellite.maneuver_duration_s
    time_scale = lab.time_scale if lab.time_scale is not None else lab.flight_time_budget_s / duration
    provisional = SimilarityMap(1.0, float(time_scale), np.zeros(3), lab.centre, lab.lab_from_lvlh,
                                lab.lab_from_lvlh @ satellite.rotation_body_to_lvlh())
    size = judged_size_m(satellite, lab)
    gain = feedback_gain(satellite, settings, size) if settings.feedback else np.zeros((3, 6))
    emu = emulation_vector(satellite, lab, provisional, SatellitePerturbation(), gain, settings.attitude_control)
    dt_orbit = TWIN_CONTROL_PERIOD_S / time_scale
    k = int(math.floor(duration / dt_orbit + 1e-9))
    t = np.arange(k) * dt_orbit
    r, v, a = satellite.maneuver.kinematics(t, n, duration)
    plan = np.ascontiguousarray(np.column_stack([r, v, a]))
    states = np.empty((k + 1, 6))
    yaw = np.empty(k + 1)
    thrust = np.empty((k, 3))
    start = np.concatenate([r[0], v[0]]) if k else np.zeros(6)
    fly_twin(emu, plan, dt_orbit, start, 0.0, states, yaw, thrust)
    return states[:, 0:3]


def similarity_map(satellite: SatelliteSpec, lab: LabSpec, fine: dict[str, Array] | None = None,
                   satellite_controller: SatelliteControllerSettings | None = None) -> SimilarityMap:
    """The length and time scales and the lab placement for a satellite's maneuver (vehicle independent).

    In the loop (``lab.emulation_mode``) the box placed in the volume holds the twin's track too
    (:func:`planned_twin_track_m`, flown with ``satellite_controller``, by default the default GNC).

    Parameters
    ----------
    satellite, lab : SatelliteSpec, LabSpec
    fine : dict, optional
        Precomputed :func:`satellite_samples` (saves recomputing them).
    satellite_controller : SatelliteControllerSettings, optional
        The satellite's GNC (default: the default settings).

    Returns
    -------
    SimilarityMap
    """
    fine = fine if fine is not None else satellite_samples(satellite)
    extra = (planned_twin_track_m(satellite, lab, satellite_controller or SatelliteControllerSettings())
             if lab.emulation_mode == "in_the_loop" else None)
    geo = _geometry(fine["position_m"], lab, extra)
    length_scale = lab.length_scale if lab.length_scale is not None else lab.fill_fraction * geo.fit_length_scale
    time_scale = lab.time_scale if lab.time_scale is not None else lab.flight_time_budget_s / satellite.maneuver_duration_s
    return SimilarityMap(
        length_scale=float(length_scale),
        time_scale=float(time_scale),
        anchor_lvlh_m=geo.anchor,
        centre_lab_m=lab.centre,
        lab_from_lvlh=lab.lab_from_lvlh,
        held_attitude_lab=lab.lab_from_lvlh @ satellite.rotation_body_to_lvlh(),
    )


def satellite_samples(satellite: SatelliteSpec, samples: int = FINE_SAMPLES) -> dict[str, Array]:
    """The maneuver's kinematics and thrust on a uniform grid over its duration (see :func:`required_thrust`).

    Parameters
    ----------
    satellite : SatelliteSpec
        The satellite: maneuver, orbit (mean motion), mass and held attitude.
    samples : int, optional
        Number of grid points, both ends included (``np.linspace(0, T, samples)``).

    Returns
    -------
    dict of str to ndarray
        The entries of :func:`required_thrust` (LVLH kinematics in orbit m, m/s, m/s²; thrust
        acceleration; force in LVLH and body axes, N), each (samples, 3), plus ``time_s`` (samples,),
        the orbit times (s).
    """
    t = np.linspace(0.0, satellite.maneuver_duration_s, samples)
    out = required_thrust(satellite.maneuver, satellite.mean_motion_rad_s, satellite.maneuver_duration_s,
                          satellite.mass_kg, satellite.rotation_body_to_lvlh(), t)
    out["time_s"] = t
    return out
