"""The satellite layer's design in Python: thrust and heading authority, the GNC's gain, its loop with the vehicle, the emulation vector.

The compiled law (:mod:`sim_core.satellite.in_the_loop`) reads only the flat vector
:func:`emulation_vector` builds here; everything that needs python-control or pydantic models is
in this module.
"""
from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING

import control
import numpy as np

from sim_core import quaternion
from sim_core.satellite.in_the_loop import EMULATION, EMULATION_SIZE, LAB_FORCES, MODE_IN_THE_LOOP
from sim_core.satellite.relative_motion import cw_system_matrix

if TYPE_CHECKING:
    from sim_core.satellite.similarity import SimilarityMap
    from sim_core.satellite.specification import (LabSpec, SatelliteControllerSettings, SatellitePerturbation,
                                                  SatelliteSpec)
    from sim_core.vehicle import VehicleParameters

DEFAULT_POSITION_ERROR_FRACTION = 0.05
"""Default Bryson position-error scale of the GNC as a share of the maneuver size (it does not follow the lab's fidelity tolerance)."""
IDENTIFY_TIME_S = 0.2
"""Lab time over which the quadrotor's thrust scale is identified at the start of a model-following emulation."""
OBSERVER_TIME_S = 0.05
"""Time constant of the disturbance observer (lab s)."""
LAG_MARGIN = 2.0
"""The pass-mode loop must stay stable with the vehicle this many times slower: λ_T ≥ LAG_MARGIN × the smallest stable λ_T."""


def thrust_authority_lvlh(rotation_body_to_lvlh: np.ndarray, thrust_max_n: np.ndarray) -> np.ndarray:
    """Largest thrust (N) along each LVLH axis that per-body-axis limits allow: ``Σ_i |R_ji| F_max,i``.

    Parameters
    ----------
    rotation_body_to_lvlh : ndarray (3, 3)
    thrust_max_n : ndarray (3,)

    Returns
    -------
    ndarray (3,)
    """
    return np.abs(np.asarray(rotation_body_to_lvlh, dtype=float)) @ np.asarray(thrust_max_n, dtype=float)


def emulated_axis_body(similarity: SimilarityMap) -> np.ndarray:
    """Unit vector (3,) of the lab vertical in the satellite's body axes: the axis the heading turns about.

    Parameters
    ----------
    similarity : SimilarityMap

    Returns
    -------
    ndarray (3,)
    """
    return similarity.held_attitude_lab.T @ np.array([0.0, 0.0, 1.0])


def heading_authority(satellite: SatelliteSpec, similarity: SimilarityMap, inertia_scale: float = 1.0) -> dict[str, float]:
    """Angular-acceleration authority, inertia and gravity-gradient torque about the emulated axis (orbit units).

    The torque that turns the body about unit axis ``e`` at ``α`` is ``I e α``; per-body-axis limits
    ``|τ_i| ≤ τ_max,i`` allow ``α_max = min_i τ_max,i / |(I e)_i|``. The gravity-gradient torque is
    ``3n² r̂ × I r̂`` (``r̂`` the radial direction in body axes); its component about ``e`` acts on
    the heading.

    Parameters
    ----------
    satellite : SatelliteSpec
    similarity : SimilarityMap
    inertia_scale : float
        True / design inertia.

    Returns
    -------
    dict
        ``alpha_max_rad_s2``, ``axis_inertia_kgm2``, ``axis_torque_max_nm``,
        ``gravity_gradient_torque_nm``, ``gravity_gradient_alpha_rad_s2``.
    """
    e = emulated_axis_body(similarity)
    inertia = satellite.inertia * inertia_scale
    ie = inertia @ e
    torque_max = np.asarray(satellite.torque_max_nm, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratios = np.where(np.abs(ie) > 1e-15 * np.abs(ie).max(), torque_max / np.abs(ie), np.inf)
    alpha_max = float(ratios.min())
    n = satellite.mean_motion_rad_s
    radial = satellite.rotation_body_to_lvlh().T @ np.array([1.0, 0.0, 0.0])
    gg = 3.0 * n * n * np.cross(radial, inertia @ radial)
    axis_inertia = float(e @ inertia @ e)
    return {"alpha_max_rad_s2": alpha_max, "axis_inertia_kgm2": axis_inertia,
            "axis_torque_max_nm": alpha_max * axis_inertia,
            "gravity_gradient_torque_nm": float(e @ gg),
            "gravity_gradient_alpha_rad_s2": float(e @ gg) / axis_inertia}


def bryson_scales(satellite: SatelliteSpec, settings: SatelliteControllerSettings, maneuver_size_m: float) -> tuple[float, float]:
    """The GNC's Bryson maxima ``(x_max, v_max)`` (orbit m, m/s).

    ``x_max`` is ``position_error_max_m`` or :data:`DEFAULT_POSITION_ERROR_FRACTION` of the maneuver
    size; ``v_max`` is ``velocity_error_max_m_s`` or ``√(a_max x_max)`` with ``a_max`` the smallest
    thrust acceleration along an LVLH axis. Neither depends on the lab's fidelity tolerance.

    Parameters
    ----------
    satellite : SatelliteSpec
    settings : SatelliteControllerSettings
    maneuver_size_m : float

    Returns
    -------
    (float, float)
    """
    thrust = thrust_authority_lvlh(satellite.rotation_body_to_lvlh(), satellite.thrust_max_n)
    x_max = settings.position_error_max_m or DEFAULT_POSITION_ERROR_FRACTION * maneuver_size_m
    positive = thrust[thrust > 0]
    a_max = float(positive.min()) / satellite.mass_kg if positive.size else 0.0
    v_max = settings.velocity_error_max_m_s or math.sqrt(a_max * x_max) or 1.0
    return float(x_max), float(v_max)


def feedback_gain(satellite: SatelliteSpec, settings: SatelliteControllerSettings, maneuver_size_m: float) -> np.ndarray:
    """LQR gain K (3, 6) of the satellite's GNC on the CW model, Bryson weights (N per m, N per m/s).

    ``Q = diag(1/x_max², 1/v_max²)`` (:func:`bryson_scales`), ``R = diag(1/F_max²)`` per LVLH axis
    with ``F_max`` the thrust authority along it (:func:`thrust_authority_lvlh`); an axis with no
    thrust gets no feedback. Solved with python-control.

    Parameters
    ----------
    satellite : SatelliteSpec
    settings : SatelliteControllerSettings
    maneuver_size_m : float
        Diagonal of the box around the maneuver and the target (orbit m).

    Returns
    -------
    ndarray (3, 6)
    """
    thrust = thrust_authority_lvlh(satellite.rotation_body_to_lvlh(), satellite.thrust_max_n)
    axes = np.flatnonzero(thrust > 0)
    gain = np.zeros((3, 6))
    if axes.size == 0:
        return gain
    x_max, v_max = bryson_scales(satellite, settings, maneuver_size_m)
    a = cw_system_matrix(satellite.mean_motion_rad_s)
    b = np.zeros((6, 3))
    b[3:6] = np.eye(3) / satellite.mass_kg
    b = b[:, axes]
    q = np.diag([1.0 / x_max**2] * 3 + [1.0 / v_max**2] * 3)
    r = np.diag(1.0 / thrust[axes] ** 2)
    k, _, _ = control.lqr(a, b, q, r)
    gain[axes] = np.asarray(k)
    return gain


def closed_loop_bandwidth_rad_s(n: float, gain: np.ndarray, mass_kg: float) -> float:
    """Largest closed-loop pole magnitude ``max |eig(A − B K)|`` of the GNC on the CW model (rad/s, orbit).

    Parameters
    ----------
    n : float
        Mean motion (rad/s).
    gain : ndarray (3, 6)
    mass_kg : float

    Returns
    -------
    float
        0 for no feedback (the open-loop CW poles are at most n: then n).
    """
    a = cw_system_matrix(n)
    b = np.zeros((6, 3))
    b[3:6] = np.eye(3) / mass_kg
    return float(np.abs(np.linalg.eigvals(a - b @ np.asarray(gain, dtype=float))).max())


def _lagged_loop(n: float, gain: np.ndarray, mass_kg: float, lag_s: float) -> np.ndarray:
    """Pass-mode loop with a first-order lag ``1/(1 + τ s)`` on the acceleration the vehicle realises.

    State ``[r, ṙ, a]``: ``ṙ' = a``, ``τ ȧ = a_CW(r, ṙ) − K s / M − a`` (the commanded acceleration
    is computed from the measured state, which the lagged acceleration drives).
    """
    a_cw = cw_system_matrix(n)
    out = np.zeros((9, 9))
    out[0:3, 3:6] = np.eye(3)
    out[3:6, 6:9] = np.eye(3)
    out[6:9, 0:6] = (a_cw[3:6] - np.asarray(gain, dtype=float) / mass_kg) / lag_s
    out[6:9, 6:9] = -np.eye(3) / lag_s
    return out


def critical_lag_s(n: float, gain: np.ndarray, mass_kg: float) -> float:
    """Largest first-order acceleration lag (orbit s) with which the pass-mode GNC loop stays stable.

    Bisection on the largest real part of the eigenvalues of :func:`_lagged_loop`. For a double
    integrator with ``K = [k_p, k_d]`` (``n → 0``) the characteristic polynomial
    ``τ s³ + s² + (k_d/M) s + k_p/M`` is stable iff ``τ < k_d / k_p`` (Routh), the closed form the
    tests check.

    Parameters
    ----------
    n : float
    gain : ndarray (3, 6)
    mass_kg : float

    Returns
    -------
    float
        ``inf`` when no lag destabilises it (no feedback).
    """
    if not np.any(np.asarray(gain) != 0.0):
        return math.inf

    def stable(tau: float) -> bool:
        return float(np.linalg.eigvals(_lagged_loop(n, gain, mass_kg, tau)).real.max()) < -1e-12 * max(n, 1e-30)

    bandwidth = closed_loop_bandwidth_rad_s(n, gain, mass_kg)
    lo, hi = 1e-6 / bandwidth, 1.0 / bandwidth
    while stable(hi):
        lo, hi = hi, 2.0 * hi
        if hi > 1e6 / bandwidth:
            return math.inf
    if not stable(lo):
        return 0.0
    while hi / lo > 1.0 + 1e-6:
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if stable(mid) else (lo, mid)
    return lo


@dataclasses.dataclass(frozen=True)
class VehicleResponse:
    """How the quadrotor's acceleration follows its command, ``ẋ = A x + B a_cmd``, ``a = C x + D a_cmd`` (lab time).

    Attributes
    ----------
    a, b, c, d : ndarray
        (k, k), (k, 1), (1, k), (1, 1).
    lag_s : float
        Its low-frequency lag ``−arg G(jω)/ω`` plus half a control period (lab s).
    """

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray
    lag_s: float


def first_order_response(lag_s: float) -> VehicleResponse:
    """The response ``1/(1 + τ s)`` of a vehicle that is a first-order lag τ (lab s).

    Parameters
    ----------
    lag_s : float

    Returns
    -------
    VehicleResponse
    """
    return VehicleResponse(np.array([[-1.0 / lag_s]]), np.array([[1.0 / lag_s]]), np.array([[1.0]]), np.array([[0.0]]), lag_s)


def coupled_loop(n: float, gain: np.ndarray, mass_kg: float, vehicle: VehicleResponse, time_scale: float) -> np.ndarray:
    """System matrix of the pass-mode loop: the GNC on CW closed through the vehicle's response on each LVLH axis (orbit time).

    State ``[r, ṙ, x_v,1, x_v,2, x_v,3]``; the command is ``a_cmd = a_CW(s) − K s / M``, each axis
    realised through the vehicle's response, slowed by λ_T in orbit time
    (``dx_v/dt = λ_T (A x_v + B a_cmd)``, as ``t_lab = λ_T t``); the lab scaling of accelerations cancels.

    Parameters
    ----------
    n, gain, mass_kg : the CW model and the GNC.
    vehicle : VehicleResponse
    time_scale : float
        λ_T.

    Returns
    -------
    ndarray
    """
    k = vehicle.a.shape[0]
    size = 6 + 3 * k
    command = cw_system_matrix(n)[3:6] - np.asarray(gain, dtype=float) / mass_kg  # (3, 6): a_cmd = command @ s
    out = np.zeros((size, size))
    out[0:3, 3:6] = np.eye(3)
    for j in range(3):
        block = slice(6 + j * k, 6 + (j + 1) * k)
        out[block, block] = vehicle.a * time_scale
        out[block, 0:6] = vehicle.b @ command[j:j + 1] * time_scale
        out[3 + j, block] = vehicle.c[0]
        out[3 + j, 0:6] += vehicle.d[0, 0] * command[j]
    return out


def _is_stable(matrix: np.ndarray, scale: float) -> bool:
    return float(np.linalg.eigvals(matrix).real.max()) < -1e-9 * scale


def minimum_stable_time_scale(n: float, gain: np.ndarray, mass_kg: float, vehicle: VehicleResponse) -> float:
    """Smallest λ_T at which the pass-mode loop of :func:`coupled_loop` is stable (bisection on log λ_T).

    Compressing time (smaller λ_T) slows the vehicle in orbit time (its lag τ is τ/λ_T there); for a
    vehicle that is a first-order lag τ it is ``τ / τ*`` with τ* of :func:`critical_lag_s`.

    Parameters
    ----------
    n, gain, mass_kg, vehicle

    Returns
    -------
    float
        0 with no feedback.
    """
    if not np.any(np.asarray(gain) != 0.0):
        return 0.0
    def stable(time_scale: float) -> bool:
        return _is_stable(coupled_loop(n, gain, mass_kg, vehicle, time_scale), n)

    lo, hi = 1e-9, 1e3
    if stable(lo):
        return lo
    if not stable(hi):
        return math.inf
    while hi / lo > 1.0 + 1e-6:
        mid = math.sqrt(lo * hi)
        lo, hi = (lo, mid) if stable(mid) else (mid, hi)
    return hi


def emulation_vector(satellite: SatelliteSpec, lab: LabSpec, similarity: SimilarityMap, perturbation: SatellitePerturbation,
                     gain: np.ndarray, attitude_control: bool = True, nominal: VehicleParameters | None = None) -> np.ndarray:
    """The ``E_*`` vector of one member (zeros, ``E_MODE = 0``, in replay mode).

    Parameters
    ----------
    satellite, lab : the satellite as its GNC was designed for, and the lab.
    similarity : the length/time scales and placement.
    perturbation : how the flown satellite differs from the design.
    gain : (3, 6) the GNC's feedback gain (:func:`feedback_gain`; zeros for feedback off).
    attitude_control : slew the heading with the satellite's torque authority.
    nominal : the quadrotor's model (the vehicle its controller was designed for): its specific
        thrust and motor lag for the disturbance observer; without it the emulation passes lab forces.

    Returns
    -------
    ndarray (EMULATION_SIZE,)
    """
    if lab.emulation_mode != "in_the_loop":
        return np.zeros(EMULATION_SIZE)
    sm = similarity
    rotation = satellite.rotation_body_to_lvlh()
    misalignment = np.radians(np.asarray(perturbation.thrust_misalignment_deg, dtype=float))
    angle = float(np.linalg.norm(misalignment))
    q_mis = (np.array([1.0, 0.0, 0.0, 0.0]) if angle == 0.0 else
             np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * misalignment / angle]))
    design = heading_authority(satellite, sm)
    flown = heading_authority(satellite, sm, perturbation.inertia_scale)
    mass_true = satellite.mass_kg * perturbation.mass_scale
    lab_forces = LAB_FORCES[lab.lab_forces] if nominal is not None else LAB_FORCES["pass"]
    specific = nominal.thrust_coefficient / nominal.mass_kg if nominal is not None else 0.0
    motor_lag = nominal is not None and nominal.motor_time_constant_s > 0.0
    return EMULATION.pack(
        mode=MODE_IN_THE_LOOP, lab_forces=lab_forces, length_scale=sm.length_scale, time_scale=sm.time_scale,
        anchor=sm.anchor_lvlh_m, centre=sm.centre_lab_m, lab_from_lvlh=sm.lab_from_lvlh,
        mean_motion=satellite.mean_motion_rad_s, mass_model=satellite.mass_kg, mass_true=mass_true,
        body_to_lvlh=rotation, thrust_max=satellite.thrust_max_n,
        thrust_true=rotation @ quaternion.to_rotation_matrix(q_mis) * perturbation.thrust_scale,
        feedback=bool(np.any(gain != 0.0)), gain=gain,
        disturbance=np.asarray(satellite.disturbances.force_lvlh_n, dtype=float) / mass_true,
        volume_min=lab.volume_min_m, volume_max=lab.volume_max_m, specific_thrust=specific, motor_lag=motor_lag,
        identify_time=IDENTIFY_TIME_S, observer_time=OBSERVER_TIME_S,
        yaw_control=attitude_control, yaw_target=sm.held_yaw_rad,
        yaw_alpha_max=design["alpha_max_rad_s2"],
        inertia_ratio=design["axis_inertia_kgm2"] / flown["axis_inertia_kgm2"],
        yaw_gg_model=design["gravity_gradient_alpha_rad_s2"], yaw_gg_true=flown["gravity_gradient_alpha_rad_s2"])
