"""The five maneuver presets of docs/DESIGN.md §11.2, their kinematics in LVLH and the thrust they need.

Every maneuver is a pydantic model with a ``type`` tag and ``kinematics(t, n, duration_s)``
returning position, velocity and acceleration (m, m/s, m/s²) in LVLH (x radial, y along-track,
z cross-track) at times ``t`` (s) from the maneuver's start. The thrust a satellite of mass M needs
to fly it is ``f = M (r̈ − a_CW(r, ṙ))`` (:func:`required_thrust`): zero for the natural motions
(circumnavigation, cross-track oscillation), continuous for station keeping and the forced
straight-line approaches.

The approaches move along a septic smoothstep ``s(τ) = 35τ⁴ − 84τ⁵ + 70τ⁶ − 20τ⁷``, ``τ = t/T``:
velocity, acceleration and jerk are zero at both ends, so the quadrotor's tilt (which follows the
acceleration) starts and ends with zero rate and its angular acceleration stays finite.
"""
from __future__ import annotations

import math
from typing import Annotated, Literal, Union

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, model_validator

from sim_core.errors import ParameterError
from sim_core.satellite.relative_motion import cw_control_acceleration

Array = NDArray[np.float64]
Vector3 = tuple[float, float, float]
Kinematics = tuple[Array, Array, Array]
MAX_OFFSET_M = 1e5
"""Largest relative distance accepted (m): CW is a linearisation for separations ≪ orbit radius."""

_offset = Field(ge=-MAX_OFFSET_M, le=MAX_OFFSET_M)
ZERO_OFFSET_MESSAGE = "must be non-zero (a satellite cannot hold the target's own position)"
"""Why a single satellite's station keeping may not hold the LVLH origin (a formation's member may)."""


def holds_origin(maneuver: object) -> bool:
    """Whether ``maneuver`` is a station keeping at the LVLH origin (allowed only in a formation).

    Parameters
    ----------
    maneuver : Maneuver
        Any maneuver model.

    Returns
    -------
    bool
    """
    return isinstance(maneuver, StationKeeping) and maneuver.holds_origin


def septic_smoothstep(tau: Array) -> tuple[Array, Array, Array]:
    """``s(τ)``, ``s'(τ)``, ``s''(τ)`` of the septic smoothstep, τ clipped to [0, 1].

    Parameters
    ----------
    tau : ndarray
        Normalised time ``τ = t / T`` (dimensionless), any shape; values outside [0, 1] are clipped,
        so the profile rests at 0 before and at 1 after.

    Returns
    -------
    s, ds, dds : ndarray
        ``s = 35τ⁴ − 84τ⁵ + 70τ⁶ − 20τ⁷`` and its first and second derivatives with respect to τ (not
        t: divide by ``T`` and ``T²``), shaped like ``tau``.
    """
    tau = np.clip(tau, 0.0, 1.0)
    t2 = tau * tau
    one = 1.0 - tau
    s = t2 * t2 * (35.0 - 84.0 * tau + 70.0 * t2 - 20.0 * t2 * tau)
    ds = 140.0 * t2 * tau * one**3
    dds = 420.0 * t2 * one * one * (1.0 - 2.0 * tau)
    return s, ds, dds


def _zeros(t: Array) -> Array:
    return np.zeros((t.shape[0], 3))


class Circumnavigation(BaseModel):
    """Natural-motion circumnavigation: a drift-free 2:1 relative ellipse around the target.

    ``x = A cos θ``, ``y = y_c − 2A sin θ``, ``z = C cos(θ + ψ)``, ``θ = n t + φ``. It needs no thrust:
    the initial along-track velocity ``ẏ0 = −2n x0`` cancels the CW drift.
    """

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    type: Literal["circumnavigation"] = "circumnavigation"
    radial_amplitude_m: float = Field(50.0, gt=0, le=MAX_OFFSET_M / 2, description="Radial semi-axis A (m); the along-track semi-axis is 2A.")
    along_track_centre_m: float = Field(0.0, ge=-MAX_OFFSET_M, le=MAX_OFFSET_M, description="Along-track centre of the ellipse (m).")
    phase_deg: float = Field(0.0, ge=-360, le=360, description="Initial phase φ (deg); 0 starts at the top (x = A).")
    cross_track_amplitude_m: float = Field(0.0, ge=0, le=MAX_OFFSET_M, description="Cross-track amplitude C (m), 0 for an in-plane ellipse.")
    cross_track_phase_deg: float = Field(0.0, ge=-360, le=360, description="Cross-track phase ψ relative to the radial motion (deg).")

    def kinematics(self, t: Array, n: float, duration_s: float) -> Kinematics:
        """Position, velocity, acceleration (T, 3) in LVLH at times ``t``.

        The 2:1 ellipse ``x = A cos θ``, ``y = y_c − 2A sin θ``, ``z = C cos(θ + ψ)``, ``θ = n t + φ``.

        Parameters
        ----------
        t : ndarray, shape (T,)
            Times from the maneuver's start (s), orbit time (not lab time).
        n : float
            Mean motion of the target's orbit (rad/s).
        duration_s : float
            Maneuver duration ``T`` (s), positive.
            Not used: the ellipse is periodic and does not end.

        Returns
        -------
        position, velocity, acceleration : ndarray, shape (T, 3)
            Relative kinematics in LVLH (x radial, y along-track, z cross-track), in m, m/s and m/s²
            (orbit units).
        """
        t = np.asarray(t, dtype=float)
        a = self.radial_amplitude_m
        c = self.cross_track_amplitude_m
        th = n * t + math.radians(self.phase_deg)
        ph = th + math.radians(self.cross_track_phase_deg)
        cs, sn, cz, sz = np.cos(th), np.sin(th), np.cos(ph), np.sin(ph)
        r = np.column_stack([a * cs, self.along_track_centre_m - 2.0 * a * sn, c * cz])
        v = n * np.column_stack([-a * sn, -2.0 * a * cs, -c * sz])
        acc = n * n * np.column_stack([-a * cs, 2.0 * a * sn, -c * cz])
        return r, v, acc


def _rest_to_rest(t: Array, duration_s: float, axis: int, start_m: float, end_m: float) -> Kinematics:
    """Smooth rest-to-rest motion from ``start_m`` to ``end_m`` along one LVLH axis (septic profile)."""
    t = np.asarray(t, dtype=float)
    s, ds, dds = septic_smoothstep(t / duration_s)
    d = end_m - start_m
    r, v, acc = _zeros(t), _zeros(t), _zeros(t)
    r[:, axis] = start_m + d * s
    v[:, axis] = d * ds / duration_s
    acc[:, axis] = d * dds / duration_s**2
    return r, v, acc


class VBarApproach(BaseModel):
    """Forced straight-line approach along the V-bar (the along-track axis) from rest to rest.

    ``y(t) = y0 + (y1 − y0) s(t/T)``; the radial thrust ``f_x = −2nM ẏ`` cancels the Coriolis
    acceleration of the along-track motion, ``f_y = M ÿ`` accelerates and brakes.
    """

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    type: Literal["v_bar_approach"] = "v_bar_approach"
    start_along_track_m: float = Field(-100.0, ge=-MAX_OFFSET_M, le=MAX_OFFSET_M, description="Along-track start y0 (m); negative is behind the target.")
    end_along_track_m: float = Field(-10.0, ge=-MAX_OFFSET_M, le=MAX_OFFSET_M, description="Along-track end y1 (m).")

    @model_validator(mode="after")
    def _moves(self) -> VBarApproach:
        if self.start_along_track_m == self.end_along_track_m:
            raise ParameterError("end_along_track_m", "must differ from start_along_track_m (use station_keeping to hold)")
        return self

    def kinematics(self, t: Array, n: float, duration_s: float) -> Kinematics:
        """Position, velocity, acceleration (T, 3) in LVLH at times ``t``.

        Rest-to-rest along y from ``start_along_track_m`` to ``end_along_track_m`` (septic profile);
        x = z = 0.

        Parameters
        ----------
        t : ndarray, shape (T,)
            Times from the maneuver's start (s), orbit time (not lab time).
        n : float
            Mean motion of the target's orbit (rad/s).
            Not used: the kinematics are imposed; the thrust they need depends on ``n``.
        duration_s : float
            Maneuver duration ``T`` (s), positive.

        Returns
        -------
        position, velocity, acceleration : ndarray, shape (T, 3)
            Relative kinematics in LVLH (x radial, y along-track, z cross-track), in m, m/s and m/s²
            (orbit units).
        """
        return _rest_to_rest(t, duration_s, 1, self.start_along_track_m, self.end_along_track_m)


class RBarApproach(BaseModel):
    """Forced straight-line approach along the R-bar (the radial axis) from rest to rest.

    ``x(t) = x0 + (x1 − x0) s(t/T)``; holding a radial offset needs ``f_x = −3n²M x`` (the tidal
    acceleration), and the along-track thrust ``f_y = 2nM ẋ`` cancels Coriolis.
    """

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    type: Literal["r_bar_approach"] = "r_bar_approach"
    start_radial_m: float = Field(-100.0, ge=-MAX_OFFSET_M, le=MAX_OFFSET_M, description="Radial start x0 (m); negative is below the target.")
    end_radial_m: float = Field(-10.0, ge=-MAX_OFFSET_M, le=MAX_OFFSET_M, description="Radial end x1 (m).")

    @model_validator(mode="after")
    def _moves(self) -> RBarApproach:
        if self.start_radial_m == self.end_radial_m:
            raise ParameterError("end_radial_m", "must differ from start_radial_m (use station_keeping to hold)")
        return self

    def kinematics(self, t: Array, n: float, duration_s: float) -> Kinematics:
        """Position, velocity, acceleration (T, 3) in LVLH at times ``t``.

        Rest-to-rest along x from ``start_radial_m`` to ``end_radial_m`` (septic profile); y = z = 0.

        Parameters
        ----------
        t : ndarray, shape (T,)
            Times from the maneuver's start (s), orbit time (not lab time).
        n : float
            Mean motion of the target's orbit (rad/s).
            Not used: the kinematics are imposed; the thrust they need depends on ``n``.
        duration_s : float
            Maneuver duration ``T`` (s), positive.

        Returns
        -------
        position, velocity, acceleration : ndarray, shape (T, 3)
            Relative kinematics in LVLH (x radial, y along-track, z cross-track), in m, m/s and m/s²
            (orbit units).
        """
        return _rest_to_rest(t, duration_s, 0, self.start_radial_m, self.end_radial_m)


class StationKeeping(BaseModel):
    """Hold a fixed LVLH offset from the target.

    Only points on the V-bar are natural equilibria; any radial offset needs the continuous thrust
    ``f_x = −3n²M x``, any cross-track offset ``f_z = n²M z``. A zero offset holds the reference
    orbit's point itself: a formation's target may (:mod:`sim_core.satellite.formation`); a single
    satellite may not, the virtual target is there (:data:`ZERO_OFFSET_MESSAGE`, checked by the
    mapping request and the ``satellite`` reference).
    """

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    type: Literal["station_keeping"] = "station_keeping"
    offset_m: Vector3 = Field((-20.0, -50.0, 0.0), description="Held offset (x radial, y along-track, z cross-track) (m).")

    @model_validator(mode="after")
    def _valid(self) -> StationKeeping:
        r = np.asarray(self.offset_m, dtype=float)
        if not np.all(np.isfinite(r)) or np.any(np.abs(r) > MAX_OFFSET_M):
            raise ParameterError("offset_m", f"components must be finite and within ±{MAX_OFFSET_M:g} m")
        return self

    @property
    def holds_origin(self) -> bool:
        """Whether the held offset is zero (the reference orbit's point)."""
        return not any(c != 0.0 for c in self.offset_m)

    def kinematics(self, t: Array, n: float, duration_s: float) -> Kinematics:
        """Position, velocity, acceleration (T, 3) in LVLH at times ``t``.

        The constant ``offset_m``, with zero velocity and acceleration.

        Parameters
        ----------
        t : ndarray, shape (T,)
            Times from the maneuver's start (s), orbit time (not lab time).
        n : float
            Mean motion of the target's orbit (rad/s).
            Not used: this motion does not depend on it.
        duration_s : float
            Maneuver duration ``T`` (s), positive.
            Not used: this motion does not depend on it.

        Returns
        -------
        position, velocity, acceleration : ndarray, shape (T, 3)
            Relative kinematics in LVLH (x radial, y along-track, z cross-track), in m, m/s and m/s²
            (orbit units).
        """
        t = np.asarray(t, dtype=float)
        return np.broadcast_to(np.asarray(self.offset_m, dtype=float), (t.shape[0], 3)).copy(), _zeros(t), _zeros(t)


class CrossTrackOscillation(BaseModel):
    """Natural cross-track oscillation ``z = Z cos(n t + φ)`` at a V-bar station ``y = y0``.

    The cross-track motion is a harmonic oscillator at the orbit rate (two orbits in slightly
    different planes); it needs no thrust.
    """

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    type: Literal["cross_track_oscillation"] = "cross_track_oscillation"
    amplitude_m: float = Field(50.0, gt=0, le=MAX_OFFSET_M, description="Cross-track amplitude Z (m).")
    phase_deg: float = Field(0.0, ge=-360, le=360, description="Initial phase φ (deg); 0 starts at z = Z at rest.")
    along_track_offset_m: float = Field(0.0, ge=-MAX_OFFSET_M, le=MAX_OFFSET_M, description="V-bar station y0 (m).")

    def kinematics(self, t: Array, n: float, duration_s: float) -> Kinematics:
        """Position, velocity, acceleration (T, 3) in LVLH at times ``t``.

        ``z = Z cos(n t + φ)`` at ``y = along_track_offset_m``, x = 0.

        Parameters
        ----------
        t : ndarray, shape (T,)
            Times from the maneuver's start (s), orbit time (not lab time).
        n : float
            Mean motion of the target's orbit (rad/s).
        duration_s : float
            Maneuver duration ``T`` (s), positive.
            Not used: the oscillation is periodic and does not end.

        Returns
        -------
        position, velocity, acceleration : ndarray, shape (T, 3)
            Relative kinematics in LVLH (x radial, y along-track, z cross-track), in m, m/s and m/s²
            (orbit units).
        """
        t = np.asarray(t, dtype=float)
        th = n * t + math.radians(self.phase_deg)
        z = self.amplitude_m
        r, v, acc = _zeros(t), _zeros(t), _zeros(t)
        r[:, 1] = self.along_track_offset_m
        r[:, 2] = z * np.cos(th)
        v[:, 2] = -n * z * np.sin(th)
        acc[:, 2] = -n * n * z * np.cos(th)
        return r, v, acc


MANEUVER_TYPES = (Circumnavigation, VBarApproach, RBarApproach, StationKeeping, CrossTrackOscillation)
Maneuver = Annotated[Union[MANEUVER_TYPES], Field(discriminator="type")]
NATURAL_MANEUVERS = frozenset({"circumnavigation", "cross_track_oscillation"})


def required_thrust(maneuver: Maneuver, n: float, duration_s: float, mass_kg: float, rotation_body_to_lvlh: Array,
                    t: Array) -> dict[str, Array]:
    """Kinematics and the thrust a satellite must produce to fly a maneuver.

    Parameters
    ----------
    maneuver : Maneuver
    n : float
        Mean motion (rad/s).
    duration_s : float
        Maneuver duration (s).
    mass_kg : float
        Satellite mass.
    rotation_body_to_lvlh : ndarray (3, 3)
        The held attitude.
    t : ndarray, shape (T,)
        Times (s) from the maneuver's start.

    Returns
    -------
    dict
        ``position_m``, ``velocity_m_s``, ``acceleration_m_s2`` (T, 3) LVLH kinematics;
        ``control_acceleration_m_s2`` (T, 3) thrust acceleration in LVLH; ``force_lvlh_n`` and
        ``force_body_n`` (T, 3) the thrust in LVLH and in the satellite's body axes (the attitude is
        fixed in LVLH, so the rotation between them is constant).
    """
    r, v, a = maneuver.kinematics(t, n, duration_s)
    u = cw_control_acceleration(n, r, v, a)
    if maneuver.type in NATURAL_MANEUVERS:
        # Analytically zero; what is left is rounding of terms ~ n² × size.
        u[np.abs(u) <= 1e-12 * n * n * (np.abs(r).max() + 1.0)] = 0.0
    force = mass_kg * u
    body = force @ np.asarray(rotation_body_to_lvlh, dtype=float)  # f_body = Rᵀ f_lvlh, row-wise
    return {
        "position_m": r,
        "velocity_m_s": v,
        "acceleration_m_s2": a,
        "control_acceleration_m_s2": u,
        "force_lvlh_n": force,
        "force_body_n": body,
    }


def exceedance_intervals(t: Array, values: Array, limits: Array, axis_names=("x", "y", "z")) -> list[dict]:
    """Intervals where ``|values[:, i]|`` exceeds ``limits[i]``.

    A sample counts as over the limit when it exceeds it by more than a relative 1e-9, so values
    clipped exactly at the limit do not show up.

    Parameters
    ----------
    t : ndarray, shape (T,)
        Sample times (s).
    values : ndarray, shape (T, K)
        Samples of a K-component signal (e.g. thrust in body axes, N), one row per time.
    limits : array_like, shape (K,)
        Non-negative bound on the magnitude of each component, in the units of ``values``.
    axis_names : sequence of str, optional
        Name of each component reported as ``"axis"``; its length K sets how many columns are checked.

    Returns
    -------
    list of dict
        ``{"axis", "start_s", "end_s", "peak", "limit"}`` per contiguous run of samples over the limit;
        ``start_s`` / ``end_s`` are the times of the first and last samples over it, ``peak`` the
        largest magnitude in the run. Empty when nothing exceeds.
    """
    out = []
    for i, name in enumerate(axis_names):
        mag = np.abs(values[:, i])
        over = mag > limits[i] * (1.0 + 1e-9)
        if not over.any():
            continue
        edges = np.flatnonzero(np.diff(np.concatenate([[0], over.astype(np.int8), [0]])))
        for start, stop in zip(edges[0::2], edges[1::2]):
            out.append({
                "axis": name,
                "start_s": float(t[start]),
                "end_s": float(t[stop - 1]),
                "peak": float(mag[start:stop].max()),
                "limit": float(limits[i]),
            })
    return out


def attitude_hold_torque(inertia: Array, rotation_body_to_lvlh: Array, n: float) -> Array:
    """Body torque (3,) (N·m) that holds an attitude fixed in LVLH on a circular orbit.

    Fixed in LVLH means rotating inertially at the orbit rate: ``ω = n ẑ`` (constant in body axes,
    so ``ω̇ = 0``). Euler's equation ``I ω̇ + ω × Iω = τ + τ_gg`` with the gravity-gradient torque
    ``τ_gg = 3n² r̂ × I r̂`` (r̂ the radial unit vector in body axes) gives
    ``τ = ω × Iω − 3n² r̂ × I r̂``. It is zero when the body's principal axes lie along LVLH.

    Parameters
    ----------
    inertia : ndarray, shape (3, 3)
        Satellite's inertia tensor about its centre of mass, in body axes (kg·m²).
    rotation_body_to_lvlh : ndarray, shape (3, 3)
        Held attitude: rotation matrix taking body-axis vectors to LVLH axes.
    n : float
        Mean motion (rad/s).

    Returns
    -------
    ndarray, shape (3,)
        Control torque ``τ`` in body axes (N·m).
    """
    r = np.asarray(rotation_body_to_lvlh, dtype=float)
    inertia = np.asarray(inertia, dtype=float)
    w = r.T @ np.array([0.0, 0.0, n])
    radial = r.T @ np.array([1.0, 0.0, 0.0])
    return np.cross(w, inertia @ w) - 3.0 * n * n * np.cross(radial, inertia @ radial)
