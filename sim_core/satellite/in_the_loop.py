"""Satellite-in-the-loop emulation: the satellite's own dynamics and GNC close the loop through the quadrotor.

Every control step the compiled loop calls :func:`satellite_command` (docs/DESIGN.md, "Satellite-in-the-loop
emulation"):

1. the measured quadrotor state is mapped back to the emulated satellite's LVLH state in orbit
   units, ``r = r_a + Mᵀ (p − c) / λ_L`` and ``ṙ = (λ_T / λ_L) Mᵀ v``;
2. the satellite's GNC commands ``F = F_plan − K (s − s_plan)`` (N): the maneuver's planned thrust
   plus an LQR on the Clohessy–Wiltshire model designed from the satellite's own thrust limit by
   Bryson's rule; ``F`` is saturated per body axis at ``F_max`` (body = LVLH rotated by the held
   attitude);
3. the thrust the flown satellite actually delivers (thrust scale and misalignment) and the CW
   acceleration at the *measured* state give the satellite's acceleration
   ``a = a_CW(r, ṙ) + F_true / M_true``, which, scaled to the lab (``λ_L / λ_T²``, lab axes), is
   the acceleration the quadrotor's controller is asked to realise — with no position or velocity
   error of its own, so it neither rejects a lab disturbance nor adds stiffness the satellite does
   not have;
4. the held attitude's heading is a satellite attitude state slewed with the satellite's torque
   authority about the emulated axis (near time-optimal bang-bang, ``2√(θ I / τ_max)``) against the
   gravity-gradient torque about that axis, scaled in time by ``λ_T``.

Everything is a flat float vector per member (layout :data:`EMULATION`) built once in Python by
:func:`emulation_vector`; the loop itself runs no Python.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numba
import numpy as np

from sim_core import quaternion
from sim_core.layout import Layout, is_set
from sim_core.satellite.relative_motion import cw_system_matrix

if TYPE_CHECKING:
    from sim_core.satellite.mapping import SimilarityMap
    from sim_core.satellite.specification import (LabSpec, SatelliteControllerSettings, SatellitePerturbation,
                                                  SatelliteSpec)

EMULATION = Layout(
    ("mode", 1),               # 0: none / replay (the loop leaves the reference alone), 1: in the loop
    ("length_scale", 1),       # λ_L (lab m per orbit m)
    ("time_scale", 1),         # λ_T (lab s per orbit s)
    ("anchor", 3),             # LVLH point at the hover centre (orbit m)
    ("centre", 3),             # hover centre (lab m)
    ("lab_from_lvlh", 9),      # M, row-major: lab vector = M @ LVLH vector
    ("mean_motion", 1),        # n (rad/s, orbit)
    ("mass_model", 1),         # satellite mass the GNC assumes (kg)
    ("mass_true", 1),          # satellite mass flown (kg)
    ("body_to_lvlh", 9),       # held attitude, body -> LVLH, row-major
    ("thrust_max", 3),         # thrust limit per body axis (N)
    ("thrust_true", 9),        # delivered LVLH force per commanded body force: R · R_mis · thrust_scale
    ("feedback", 1),           # 1: LQR feedback on
    ("gain", 18),              # K (3 × 6, N per m and per m/s), row-major
    ("yaw_control", 1),        # 1: the heading is slewed with the satellite's torque authority
    ("yaw_target", 1),         # held heading about lab z (rad)
    ("yaw_alpha_max", 1),      # angular-acceleration authority about the emulated axis (rad/s², orbit, design)
    ("inertia_ratio", 1),      # design / true inertia about the emulated axis
    ("yaw_gg_model", 1),       # gravity-gradient angular acceleration about the axis (rad/s², orbit), design
    ("yaw_gg_true", 1),        # … flown
)
"""Layout of the per-member emulation vector."""
E_MODE = EMULATION.offset("mode")
E_LENGTH_SCALE = EMULATION.offset("length_scale")
E_TIME_SCALE = EMULATION.offset("time_scale")
E_ANCHOR = EMULATION.offset("anchor")
E_CENTRE = EMULATION.offset("centre")
E_LAB_FROM_LVLH = EMULATION.offset("lab_from_lvlh")
E_MEAN_MOTION = EMULATION.offset("mean_motion")
E_MASS_MODEL = EMULATION.offset("mass_model")
E_MASS_TRUE = EMULATION.offset("mass_true")
E_BODY_TO_LVLH = EMULATION.offset("body_to_lvlh")
E_THRUST_MAX = EMULATION.offset("thrust_max")
E_THRUST_TRUE = EMULATION.offset("thrust_true")
E_FEEDBACK = EMULATION.offset("feedback")
E_GAIN = EMULATION.offset("gain")
E_YAW_CONTROL = EMULATION.offset("yaw_control")
E_YAW_TARGET = EMULATION.offset("yaw_target")
E_YAW_ALPHA_MAX = EMULATION.offset("yaw_alpha_max")
E_INERTIA_RATIO = EMULATION.offset("inertia_ratio")
E_YAW_GG_MODEL = EMULATION.offset("yaw_gg_model")
E_YAW_GG_TRUE = EMULATION.offset("yaw_gg_true")
EMULATION_SIZE = EMULATION.size

EMULATION_MEMORY = Layout(
    ("yaw", 1),                # satellite heading about lab z (rad)
    ("yaw_rate", 1),           # its rate (rad/s, orbit time)
    ("started", 1),            # 1 once initialised from the measured heading
)
M_YAW = EMULATION_MEMORY.offset("yaw")
M_YAW_RATE = EMULATION_MEMORY.offset("yaw_rate")
M_STARTED = EMULATION_MEMORY.offset("started")
EMULATION_MEMORY_SIZE = EMULATION_MEMORY.size

YAW_SUBSTEPS = 16
"""Attitude-law iterations per control step (the orbit-time control period can be long)."""

MODE_NONE = 0
MODE_IN_THE_LOOP = 1


# --- the compiled law ------------------------------------------------------------------------------

@numba.njit(cache=True, error_model="numpy")
def _to_orbit(p, v, emu, r_out, v_out):
    """Lab position and velocity -> LVLH position (m) and velocity (m/s), orbit units."""
    lam_l = emu[E_LENGTH_SCALE]
    lam_t = emu[E_TIME_SCALE]
    for j in range(3):
        r = 0.0
        w = 0.0
        for i in range(3):
            m = emu[E_LAB_FROM_LVLH + 3 * i + j]
            r += m * (p[i] - emu[E_CENTRE + i])
            w += m * v[i]
        r_out[j] = emu[E_ANCHOR + j] + r / lam_l
        v_out[j] = w * lam_t / lam_l


@numba.njit(cache=True, error_model="numpy")
def _cw_acceleration(n, r, v, out):
    """Free CW acceleration ``(3n²x + 2nẏ, −2nẋ, −n²z)`` (m/s²)."""
    out[0] = 3.0 * n * n * r[0] + 2.0 * n * v[1]
    out[1] = -2.0 * n * v[0]
    out[2] = -n * n * r[2]


@numba.njit(cache=True, error_model="numpy")
def _wrap(angle):
    return math.atan2(math.sin(angle), math.cos(angle))


@numba.njit(cache=True, error_model="numpy")
def _slew_heading(emu, mem, dt_orbit):
    """Advance the satellite heading one control period (orbit time) under its torque authority."""
    alpha_max = emu[E_YAW_ALPHA_MAX]
    h = dt_orbit / YAW_SUBSTEPS
    for _ in range(YAW_SUBSTEPS):
        e = _wrap(mem[M_YAW] - emu[E_YAW_TARGET])
        w = mem[M_YAW_RATE]
        # Rate on the time-optimal switching curve ω = −sign(e)·√(2 α |e|), with a linear zone of a
        # couple of steps around e = 0 so the discrete law settles instead of chattering.
        c = 2.0 * alpha_max * h
        w_des = -math.copysign(math.sqrt(2.0 * alpha_max * abs(e) + c * c) - c, e)
        alpha = (w_des - w) / h - emu[E_YAW_GG_MODEL]
        alpha = min(max(alpha, -alpha_max), alpha_max)
        alpha = alpha * emu[E_INERTIA_RATIO] + emu[E_YAW_GG_TRUE]
        mem[M_YAW] += w * h + 0.5 * alpha * h * h
        mem[M_YAW_RATE] = w + alpha * h


@numba.njit(cache=True, error_model="numpy")
def satellite_command(seen, ref, emu, mem, dt_control, ref_out, thrust_out, delta_v_out):
    """One control step of the emulated satellite's GNC; writes the quadrotor's reference.

    Parameters
    ----------
    seen : (17,) measured quadrotor state ``[p, v, q, ω, Ω]`` (lab).
    ref : (15,) the planned maneuver at this step, scaled to the lab (reference layout).
    emu : (EMULATION_SIZE,) emulation vector; mem : (EMULATION_MEMORY_SIZE,) updated in place.
    dt_control : control period (lab s).
    ref_out : (15,) reference for the quadrotor's controller: the measured position and velocity
        (no error of its own), the satellite's scaled acceleration, the satellite's heading.
    thrust_out : (3,) commanded satellite thrust in LVLH after saturation (N).
    delta_v_out : (3,) velocity change the delivered thrust gives over this control period (m/s, orbit).

    Returns
    -------
    int
        1 if the thrust saturated on some body axis.
    """
    lam_l = emu[E_LENGTH_SCALE]
    lam_t = emu[E_TIME_SCALE]
    n = emu[E_MEAN_MOTION]
    r = np.empty(3)
    v = np.empty(3)
    r_plan = np.empty(3)
    v_plan = np.empty(3)
    a_cw = np.empty(3)
    a_plan_cw = np.empty(3)
    _to_orbit(seen[0:3], seen[3:6], emu, r, v)
    _to_orbit(ref[0:3], ref[3:6], emu, r_plan, v_plan)
    _cw_acceleration(n, r, v, a_cw)
    _cw_acceleration(n, r_plan, v_plan, a_plan_cw)
    accel_to_orbit = lam_t * lam_t / lam_l
    force = np.empty(3)
    for j in range(3):
        a_plan = 0.0
        for i in range(3):
            a_plan += emu[E_LAB_FROM_LVLH + 3 * i + j] * ref[6 + i]
        force[j] = emu[E_MASS_MODEL] * (a_plan * accel_to_orbit - a_plan_cw[j])
    if is_set(emu[E_FEEDBACK]):
        for j in range(3):
            fb = 0.0
            for i in range(3):
                fb += emu[E_GAIN + 6 * j + i] * (r[i] - r_plan[i]) + emu[E_GAIN + 6 * j + 3 + i] * (v[i] - v_plan[i])
            force[j] -= fb
    # Saturate per body axis: F_body = Rᵀ F.
    body = np.empty(3)
    saturated = 0
    for i in range(3):
        fi = 0.0
        for j in range(3):
            fi += emu[E_BODY_TO_LVLH + 3 * j + i] * force[j]
        limit = emu[E_THRUST_MAX + i]
        if fi > limit:
            fi = limit
            saturated = 1
        elif fi < -limit:
            fi = -limit
            saturated = 1
        body[i] = fi
    for j in range(3):
        cmd = 0.0
        true = 0.0
        for i in range(3):
            cmd += emu[E_BODY_TO_LVLH + 3 * j + i] * body[i]
            true += emu[E_THRUST_TRUE + 3 * j + i] * body[i]
        thrust_out[j] = cmd
        delta_v_out[j] = true / emu[E_MASS_TRUE] * dt_control / lam_t
        a_cw[j] += true / emu[E_MASS_TRUE]       # the satellite's acceleration, orbit units
    accel_to_lab = lam_l / (lam_t * lam_t)
    for i in range(3):
        a = 0.0
        for j in range(3):
            a += emu[E_LAB_FROM_LVLH + 3 * i + j] * a_cw[j]
        ref_out[i] = seen[i]
        ref_out[3 + i] = seen[3 + i]
        ref_out[6 + i] = a * accel_to_lab
    # Heading: the satellite's attitude state about the emulated axis.
    if not is_set(mem[M_STARTED]):
        q = seen[6:10]
        mem[M_YAW] = math.atan2(2.0 * (q[0] * q[3] + q[1] * q[2]), 1.0 - 2.0 * (q[2] * q[2] + q[3] * q[3]))
        mem[M_YAW_RATE] = 0.0
        mem[M_STARTED] = 1.0
    if is_set(emu[E_YAW_CONTROL]):
        _slew_heading(emu, mem, dt_control / lam_t)
        yaw = mem[M_YAW]
        yaw_rate = mem[M_YAW_RATE] / lam_t
    else:
        yaw = emu[E_YAW_TARGET]
        yaw_rate = 0.0
    ref_out[9] = yaw
    ref_out[10] = yaw_rate
    ref_out[11] = math.cos(0.5 * yaw)
    ref_out[12] = 0.0
    ref_out[13] = 0.0
    ref_out[14] = math.sin(0.5 * yaw)
    return saturated


# --- building the vector in Python --------------------------------------------------------------------

def thrust_authority_lvlh(rotation_body_to_lvlh: np.ndarray, thrust_max_n: np.ndarray) -> np.ndarray:
    """Largest thrust (N) along each LVLH axis that per-body-axis limits allow: ``Σ_i |R_ji| F_max,i``."""
    return np.abs(np.asarray(rotation_body_to_lvlh, dtype=float)) @ np.asarray(thrust_max_n, dtype=float)


def emulated_axis_body(similarity: SimilarityMap) -> np.ndarray:
    """Unit vector (3,) of the lab vertical in the satellite's body axes: the axis the heading turns about."""
    return similarity.held_attitude_lab.T @ np.array([0.0, 0.0, 1.0])


def heading_authority(satellite: SatelliteSpec, similarity: SimilarityMap, inertia_scale: float = 1.0) -> dict[str, float]:
    """Angular-acceleration authority, inertia and gravity-gradient torque about the emulated axis (orbit units).

    The torque that turns the body about unit axis ``e`` at ``α`` is ``I e α``; per-body-axis limits
    ``|τ_i| ≤ τ_max,i`` allow ``α_max = min_i τ_max,i / |(I e)_i|``. The gravity-gradient torque is
    ``3n² r̂ × I r̂`` (``r̂`` the radial direction in body axes); its component about ``e`` acts on
    the heading.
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


def feedback_gain(satellite: SatelliteSpec, settings: SatelliteControllerSettings, error_scale_m: float) -> np.ndarray:
    """LQR gain K (3, 6) of the satellite's GNC on the CW model, Bryson weights (N per m, N per m/s).

    ``Q = diag(1/x_max², 1/v_max²)``, ``R = diag(1/F_max²)`` per LVLH axis with ``F_max`` the thrust
    authority along it; an axis with no thrust gets no feedback. Solved with python-control.
    """
    import control

    thrust = thrust_authority_lvlh(satellite.rotation_body_to_lvlh(), satellite.thrust_max_n)
    axes = np.flatnonzero(thrust > 0)
    gain = np.zeros((3, 6))
    if axes.size == 0:
        return gain
    x_max = settings.position_error_max_m or error_scale_m
    a_max = float(thrust[axes].min()) / satellite.mass_kg
    v_max = settings.velocity_error_max_m_s or math.sqrt(a_max * x_max)
    n = satellite.mean_motion_rad_s
    a = cw_system_matrix(n)
    b = np.zeros((6, 3))
    b[3:6] = np.eye(3) / satellite.mass_kg
    b = b[:, axes]
    q = np.diag([1.0 / x_max**2] * 3 + [1.0 / v_max**2] * 3)
    r = np.diag(1.0 / thrust[axes] ** 2)
    k, _, _ = control.lqr(a, b, q, r)
    gain[axes] = np.asarray(k)
    return gain


def emulation_vector(satellite: SatelliteSpec, lab: LabSpec, similarity: SimilarityMap,
                     perturbation: SatellitePerturbation, gain: np.ndarray, attitude_control: bool = True) -> np.ndarray:
    """The ``E_*`` vector of one member (zeros, ``E_MODE = 0``, in replay mode).

    Parameters
    ----------
    satellite, lab : the satellite as its GNC was designed for, and the lab.
    similarity : the length/time scales and placement.
    perturbation : how the flown satellite differs from the design.
    gain : (3, 6) the GNC's feedback gain (:func:`feedback_gain`; zeros for feedback off).
    attitude_control : slew the heading with the satellite's torque authority.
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
    return EMULATION.pack(
        mode=MODE_IN_THE_LOOP, length_scale=sm.length_scale, time_scale=sm.time_scale, anchor=sm.anchor_lvlh_m,
        centre=sm.centre_lab_m, lab_from_lvlh=sm.lab_from_lvlh, mean_motion=satellite.mean_motion_rad_s,
        mass_model=satellite.mass_kg, mass_true=satellite.mass_kg * perturbation.mass_scale, body_to_lvlh=rotation,
        thrust_max=satellite.thrust_max_n,
        thrust_true=rotation @ quaternion.to_rotation_matrix(q_mis) * perturbation.thrust_scale,
        feedback=bool(np.any(gain != 0.0)), gain=gain, yaw_control=attitude_control, yaw_target=sm.held_yaw_rad,
        yaw_alpha_max=design["alpha_max_rad_s2"],
        inertia_ratio=design["axis_inertia_kgm2"] / flown["axis_inertia_kgm2"],
        yaw_gg_model=design["gravity_gradient_alpha_rad_s2"], yaw_gg_true=flown["gravity_gradient_alpha_rad_s2"])
