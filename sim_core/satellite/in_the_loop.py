"""Satellite-in-the-loop emulation, the compiled law: the satellite's own dynamics and GNC close the loop through the quadrotor.

Every control step the compiled loop calls :func:`satellite_command` (docs/DESIGN.md §13); after a
run :func:`fly_twin` flies the same satellite alone in orbit. Both share the GNC
(:func:`gnc_thrust`) and the CW step (:func:`cw_step`), so with no lab force the satellite of a
model-following emulation *is* its twin, step for step.

What the satellite's state is depends on ``lab.lab_forces`` (``E_LAB_FORCES``):

- ``pass`` (0): the measured quadrotor state mapped back to LVLH, ``r = r_a + Mᵀ (p − c) / λ_L``,
  ``ṙ = (λ_T / λ_L) Mᵀ v``; the satellite's acceleration at it, scaled to the lab, is the
  quadrotor's acceleration command with no position or velocity error of its own. Whatever the
  vehicle does (its mass error, its lag, every lab force) is the satellite's.
- ``calibrate`` (1) and ``reject`` (2), model following: the satellite's state is integrated here
  in orbit time (CW with the GNC's delivered thrust and the satellite-side disturbances) and the
  quadrotor tracks it with its own feedback, its acceleration feed-forward corrected by the thrust
  scale identified over the first ``identify_time`` lab seconds (least squares of the measured
  specific force on the one the vehicle's model gives at its measured rotor speeds, attitude and
  velocity). The model is the vehicle's whole identified model: its thrust and its aerodynamics in
  still air (rotor drag, induced inflow, body and parasitic drag at the measured velocity,
  :func:`_model_aero`), so the drag of the vehicle's own motion is the lab vehicle's, like its
  mass; the feed-forward asks the thrust for that drag at the reference velocity too. A disturbance
  observer compares the measured acceleration with that model ever after: in ``calibrate`` the
  force it finds (a push, wind: what the model does not explain), scaled to orbit, acts on the
  satellite; in ``reject`` it does not, and the feed-forward cancels it instead. The vehicle's lag
  then only delays its tracking; it never enters the satellite's dynamics.

An emulation whose reference or measured position leaves the lab's flight volume holds the
quadrotor where it crossed (clipped into the volume) and stops the satellite (``M_LEFT_AT``).

Everything is a flat float vector per member (layout :data:`EMULATION`) built once in Python by
:func:`sim_core.satellite.design.emulation_vector`; the loop itself runs no Python.
"""
from __future__ import annotations

import math

import numba
import numpy as np

from sim_core.layout import (R_ACCELERATION, R_POSITION, R_QUATERNION, R_VELOCITY, R_YAW, R_YAW_RATE, X_BODY_RATE,
                             X_POSITION, X_QUATERNION, X_ROTOR_SPEED, X_VELOCITY, Layout, is_set)
from sim_core.rigid_body import aerodynamic_wrench, body_air_velocity, rotation_matrix
from sim_core.vehicle import GRAVITY_M_S2

EMULATION = Layout(
    ("mode", 1),               # 0: none / replay (the loop leaves the reference alone), 1: in the loop
    ("lab_forces", 1),         # LAB_FORCES_PASS, LAB_FORCES_CALIBRATE or LAB_FORCES_REJECT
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
    ("disturbance", 3),        # satellite-side disturbance acceleration on the flown satellite (m/s², LVLH, orbit)
    ("volume_min", 3),         # flight volume, lower corner (lab m)
    ("volume_max", 3),         # upper corner
    ("specific_thrust", 1),    # the quadrotor model's thrust per Σ Ω² per kg: b_nominal / m_nominal
    ("motor_lag", 1),          # 1: the model's rotors lag their command (rotor speeds change within a step)
    ("motor_time_constant", 1),  # the model's motor lag τ_m (s)
    ("identify_time", 1),      # lab time over which the thrust scale is identified (s)
    ("observer_time", 1),      # time constant of the disturbance observer (lab s)
    ("vehicle_mass", 1),       # the quadrotor model's mass (kg)
    ("arm", 1),                # its arm length (m)
    ("rotor_drag", 1),         # its rotor drag k_d (kg/rad)
    ("inflow", 1),             # its induced inflow k_z (kg/rad)
    ("body_drag", 3),          # its linear body drag per body axis (N s/m)
    ("parasitic_drag", 3),     # its parasitic drag c_D per body axis (N s²/m²)
    ("yaw_control", 1),        # 1: the heading is slewed with the satellite's torque authority
    ("yaw_target", 1),         # held heading about lab z (rad)
    ("yaw_alpha_max", 1),      # angular-acceleration authority about the emulated axis (rad/s², orbit, design)
    ("inertia_ratio", 1),      # design / true inertia about the emulated axis
    ("yaw_gg_model", 1),       # gravity-gradient angular acceleration about the axis (rad/s², orbit), design
    ("yaw_gg_true", 1),        # … flown
)
"""Layout of the per-member emulation vector."""
E_MODE = EMULATION.offset("mode")
E_LAB_FORCES = EMULATION.offset("lab_forces")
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
E_DISTURBANCE = EMULATION.offset("disturbance")
E_VOLUME_MIN = EMULATION.offset("volume_min")
E_VOLUME_MAX = EMULATION.offset("volume_max")
E_SPECIFIC_THRUST = EMULATION.offset("specific_thrust")
E_MOTOR_LAG = EMULATION.offset("motor_lag")
E_MOTOR_TIME_CONSTANT = EMULATION.offset("motor_time_constant")
E_IDENTIFY_TIME = EMULATION.offset("identify_time")
E_OBSERVER_TIME = EMULATION.offset("observer_time")
E_VEHICLE_MASS = EMULATION.offset("vehicle_mass")
E_ARM = EMULATION.offset("arm")
E_ROTOR_DRAG = EMULATION.offset("rotor_drag")
E_INFLOW = EMULATION.offset("inflow")
E_BODY_DRAG = EMULATION.offset("body_drag")
E_PARASITIC_DRAG = EMULATION.offset("parasitic_drag")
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
    ("started", 1),            # 1 once initialised from the measured state
    ("steps", 1),              # control steps flown
    ("state", 6),              # the satellite's LVLH state [r, ṙ] (orbit m, m/s); model following
    ("initial_state", 6),      # … at the first control step (the twin starts there)
    ("initial_yaw", 1),        # heading at the first control step (rad)
    ("thrust_scale", 1),       # identified thrust scale σ̂ of the quadrotor (true / model specific thrust)
    ("identify_num", 1),       # least-squares sums of the identification
    ("identify_den", 1),
    ("force_estimate", 3),     # observer: specific force on the quadrotor its model does not explain (lab m/s²)
    ("last_velocity", 3),      # measured lab velocity at the previous control step (m/s)
    ("last_thrust_axis", 3),   # measured body z in the lab at the previous control step
    ("last_speed_sq", 1),      # Σ Ω² at the previous control step ((rad/s)²)
    ("last_speeds", 4),        # rotor speeds at the previous control step (rad/s)
    ("last_aero", 3),          # the model's still-air aerodynamic specific force at the previous control step (lab m/s²)
    ("held", 1),               # 1 once the emulation left the flight volume and holds
    ("hold_position", 3),      # where it holds (lab m)
    ("left_at", 1),            # lab time it left the volume (s); 0 while it has not
)
M_YAW = EMULATION_MEMORY.offset("yaw")
M_YAW_RATE = EMULATION_MEMORY.offset("yaw_rate")
M_STARTED = EMULATION_MEMORY.offset("started")
M_STEPS = EMULATION_MEMORY.offset("steps")
M_STATE = EMULATION_MEMORY.offset("state")
M_INITIAL_STATE = EMULATION_MEMORY.offset("initial_state")
M_INITIAL_YAW = EMULATION_MEMORY.offset("initial_yaw")
M_THRUST_SCALE = EMULATION_MEMORY.offset("thrust_scale")
M_IDENTIFY_NUM = EMULATION_MEMORY.offset("identify_num")
M_IDENTIFY_DEN = EMULATION_MEMORY.offset("identify_den")
M_FORCE_ESTIMATE = EMULATION_MEMORY.offset("force_estimate")
M_LAST_VELOCITY = EMULATION_MEMORY.offset("last_velocity")
M_LAST_THRUST_AXIS = EMULATION_MEMORY.offset("last_thrust_axis")
M_LAST_SPEED_SQ = EMULATION_MEMORY.offset("last_speed_sq")
M_LAST_AERO = EMULATION_MEMORY.offset("last_aero")
M_LAST_SPEEDS = EMULATION_MEMORY.offset("last_speeds")
M_HELD = EMULATION_MEMORY.offset("held")
M_HOLD_POSITION = EMULATION_MEMORY.offset("hold_position")
M_LEFT_AT = EMULATION_MEMORY.offset("left_at")
EMULATION_MEMORY_SIZE = EMULATION_MEMORY.size

YAW_SUBSTEPS = 16
"""Attitude-law iterations per control step (the orbit-time control period can be long)."""

MODE_NONE = 0
MODE_IN_THE_LOOP = 1
LAB_FORCES_PASS = 0
LAB_FORCES_CALIBRATE = 1
LAB_FORCES_REJECT = 2
LAB_FORCES = {"pass": LAB_FORCES_PASS, "calibrate": LAB_FORCES_CALIBRATE, "reject": LAB_FORCES_REJECT}
TWIN_STATE_SIZE = 6


# --- shared pieces ---------------------------------------------------------------------------------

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
def _lab_vector(emu, vector, scale, out, offset):
    """``out[offset:offset+3] = scale · M @ vector`` (an LVLH vector in lab axes)."""
    for i in range(3):
        a = 0.0
        for j in range(3):
            a += emu[E_LAB_FROM_LVLH + 3 * i + j] * vector[j]
        out[offset + i] = a * scale


@numba.njit(cache=True, error_model="numpy")
def _cw_acceleration(n, r, v, out):
    """Free CW acceleration ``(3n²x + 2nẏ, −2nẋ, −n²z)`` (m/s²)."""
    out[0] = 3.0 * n * n * r[0] + 2.0 * n * v[1]
    out[1] = -2.0 * n * v[0]
    out[2] = -n * n * r[2]


@numba.njit(cache=True, error_model="numpy")
def cw_step(n, s, u, h):
    """Advance the CW state ``s = [r, ṙ]`` (6,) in place over ``h`` (s) under a constant acceleration ``u`` (3,): one RK4 step.

    With ``n h`` of a control period (≈ 2e-3) its relative error, ``(n h)⁵ / 120``, is below rounding.

    Parameters
    ----------
    n : float
        Mean motion (rad/s).
    s : ndarray, shape (6,)
        LVLH relative state ``[x, y, z, ẋ, ẏ, ż]`` (orbit m, m/s); overwritten with the state at
        ``t + h``.
    u : ndarray, shape (3,)
        Acceleration other than the CW terms (thrust / mass plus disturbances), LVLH, orbit m/s²,
        held constant over the step.
    h : float
        Step length in orbit time (s).
    """
    k = np.empty((4, 6))
    tmp = np.empty(6)
    a = np.empty(3)
    for stage in range(4):
        if stage == 0:
            for j in range(6):
                tmp[j] = s[j]
        else:
            c = 0.5 * h if stage < 3 else h
            for j in range(6):
                tmp[j] = s[j] + c * k[stage - 1, j]
        _cw_acceleration(n, tmp[0:3], tmp[3:6], a)
        for j in range(3):
            k[stage, j] = tmp[3 + j]
            k[stage, 3 + j] = a[j] + u[j]
    for j in range(6):
        s[j] += h / 6.0 * (k[0, j] + 2.0 * k[1, j] + 2.0 * k[2, j] + k[3, j])


@numba.njit(cache=True, error_model="numpy")
def gnc_thrust(emu, r, v, r_plan, v_plan, a_plan, thrust_out, delivered_out):
    """The satellite's GNC: planned thrust plus LQR feedback, saturated per body axis.

    ``F = M (r̈_p − a_CW(r_p, ṙ_p)) − K [r − r_p; ṙ − ṙ_p]``, ``F_b = clip(Rᵀ F, ±F_max)``.
    Writes the commanded LVLH thrust after saturation ``R F_b`` and the force the flown satellite
    delivers ``R R_mis s_F F_b`` (N, LVLH); returns 1 if some body axis saturated.

    Parameters
    ----------
    emu : ndarray, shape (EMULATION_SIZE,)
        The member's emulation vector (layout :data:`EMULATION`): mean motion, the model mass ``M``,
        held attitude ``R`` (body -> LVLH), thrust limits ``F_max``, feedback switch and gain ``K``, and
        the delivered-thrust matrix.
    r, v : ndarray, shape (3,)
        The satellite's LVLH position and velocity (orbit m, m/s).
    r_plan, v_plan, a_plan : ndarray, shape (3,)
        Planned LVLH position, velocity and acceleration at this step (orbit m, m/s, m/s²).
    thrust_out : ndarray, shape (3,)
        Filled with the commanded thrust after saturation, ``R F_b`` (N, LVLH).
    delivered_out : ndarray, shape (3,)
        Filled with the force the flown satellite delivers (N, LVLH), which differs from the command
        by the thrust misalignment and scale errors of the perturbation.

    Returns
    -------
    int
        1 if the thrust saturated on some body axis, else 0.
    """
    n = emu[E_MEAN_MOTION]
    a_cw_plan = np.empty(3)
    _cw_acceleration(n, r_plan, v_plan, a_cw_plan)
    force = np.empty(3)
    for j in range(3):
        force[j] = emu[E_MASS_MODEL] * (a_plan[j] - a_cw_plan[j])
    if is_set(emu[E_FEEDBACK]):
        for j in range(3):
            fb = 0.0
            for i in range(3):
                fb += emu[E_GAIN + 6 * j + i] * (r[i] - r_plan[i]) + emu[E_GAIN + 6 * j + 3 + i] * (v[i] - v_plan[i])
            force[j] -= fb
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
        delivered_out[j] = true
    return saturated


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
def _thrust_axis(q, out):
    """Body z of the scalar-first quaternion ``q`` in the lab (the thrust direction)."""
    out[0] = 2.0 * (q[1] * q[3] + q[0] * q[2])
    out[1] = 2.0 * (q[2] * q[3] - q[0] * q[1])
    out[2] = 1.0 - 2.0 * (q[1] * q[1] + q[2] * q[2])


@numba.njit(cache=True, error_model="numpy")
def _outside(emu, p):
    for i in range(3):
        if p[i] < emu[E_VOLUME_MIN + i] or p[i] > emu[E_VOLUME_MAX + i]:
            return True
    return False


@numba.njit(cache=True, error_model="numpy")
def lagged_mean_square(before, after, tau, h):
    """Mean of Ω² over a control period ``h`` of a rotor lagging a constant command with time constant ``tau``.

    ``Ω(t) = c + (Ω₀ − c) e^{−t/τ}`` passes from ``before`` to ``after``, so its command is
    ``c = (Ω₁ − Ω₀ e) / (1 − e)`` with ``e = e^{−h/τ}``, and
    ``⟨Ω²⟩ = c² + 2 c d (τ/h)(1 − e) + d² (τ/2h)(1 − e²)``, ``d = Ω₀ − c``: exact, where the
    trapezoid ``(Ω₀² + Ω₁²)/2`` is off by ``O((h/τ)²)`` of the change.

    Parameters
    ----------
    before, after : float
        The rotor's measured speed at the start and the end of the period (rad/s).
    tau : float
        The motor's time constant (s), positive.
    h : float
        The control period (s), positive.

    Returns
    -------
    float
        ``⟨Ω²⟩`` over the period ((rad/s)²).
    """
    e = math.exp(-h / tau)
    c = (after - before * e) / (1.0 - e)
    d = before - c
    return c * c + 2.0 * c * d * (tau / h) * (1.0 - e) + d * d * (0.5 * tau / h) * (1.0 - e * e)


@numba.njit(cache=True, error_model="numpy")
def _model_aero(emu, q, v, w, speeds, out):
    """The quadrotor model's aerodynamic specific force (lab m/s²) at lab velocity ``v`` in still air.

    :func:`sim_core.rigid_body.aerodynamic_wrench` with the model's coefficients (rotor drag, induced
    inflow, body and parasitic drag) at attitude ``q``, body rates ``w`` and rotor speeds ``speeds``,
    divided by the model's mass: what the vehicle's own motion through still air costs it, which a
    lab knows from its vehicle's identification (wind is what it does not know).
    """
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = rotation_matrix(q[0], q[1], q[2], q[3])
    ux, uy, uz = body_air_velocity(r00, r01, r02, r10, r11, r12, r20, r21, r22, v[0], v[1], v[2])
    fx, fy, fz, _, _, _ = aerodynamic_wrench(ux, uy, uz, w[0], w[1], w[2], speeds[0], speeds[1], speeds[2], speeds[3],
                                             emu[E_ARM], emu[E_ROTOR_DRAG], emu[E_INFLOW], emu[E_BODY_DRAG],
                                             emu[E_BODY_DRAG + 1], emu[E_BODY_DRAG + 2], emu[E_PARASITIC_DRAG],
                                             emu[E_PARASITIC_DRAG + 1], emu[E_PARASITIC_DRAG + 2])
    m = emu[E_VEHICLE_MASS]
    if m > 0.0:
        out[0] = (r00 * fx + r01 * fy + r02 * fz) / m
        out[1] = (r10 * fx + r11 * fy + r12 * fz) / m
        out[2] = (r20 * fx + r21 * fy + r22 * fz) / m
    else:
        out[0] = 0.0
        out[1] = 0.0
        out[2] = 0.0


@numba.njit(cache=True, error_model="numpy")
def _observe(seen, emu, mem, dt_control):
    """Update the thrust-scale identification and the disturbance observer from the measured state."""
    axis = np.empty(3)
    _thrust_axis(seen[X_QUATERNION:X_QUATERNION + 4], axis)
    speed_sq = 0.0
    for j in range(4):
        speed_sq += seen[X_ROTOR_SPEED + j] ** 2
    # Σ Ω² over the last control period: the measured one now (instant motors reach their command at
    # once) or, with lagged motors, the exact mean of each rotor's first-order approach to its
    # command between the two measured ends (the thrust axis taken as the mean of both ends).
    mean_sq = speed_sq
    lagged = is_set(emu[E_MOTOR_LAG]) and emu[E_MOTOR_TIME_CONSTANT] > 0.0
    if lagged:
        mean_sq = 0.0
        for j in range(4):
            mean_sq += lagged_mean_square(mem[M_LAST_SPEEDS + j], seen[X_ROTOR_SPEED + j], emu[E_MOTOR_TIME_CONSTANT],
                                          dt_control)
    c = emu[E_SPECIFIC_THRUST] * mean_sq
    # The model's aerodynamics at the measured motion in still air, averaged over the period's ends.
    aero = np.empty(3)
    _model_aero(emu, seen[X_QUATERNION:X_QUATERNION + 4], seen[X_VELOCITY:X_VELOCITY + 3],
                seen[X_BODY_RATE:X_BODY_RATE + 3], seen[X_ROTOR_SPEED:X_ROTOR_SPEED + 4], aero)
    model = np.empty(3)
    measured = np.empty(3)
    for j in range(3):
        thrust_axis = 0.5 * (mem[M_LAST_THRUST_AXIS + j] + axis[j]) if lagged else axis[j]
        model[j] = c * thrust_axis + 0.5 * (mem[M_LAST_AERO + j] + aero[j])
        measured[j] = (seen[X_VELOCITY + j] - mem[M_LAST_VELOCITY + j]) / dt_control
    measured[2] += GRAVITY_M_S2
    if mem[M_STEPS] * dt_control <= emu[E_IDENTIFY_TIME]:
        num = 0.0
        den = 0.0
        for j in range(3):
            num += measured[j] * model[j]
            den += model[j] * model[j]
        mem[M_IDENTIFY_NUM] += num
        mem[M_IDENTIFY_DEN] += den
        if mem[M_IDENTIFY_DEN] > 0.0:
            mem[M_THRUST_SCALE] = mem[M_IDENTIFY_NUM] / mem[M_IDENTIFY_DEN]
    else:
        gain = dt_control / (emu[E_OBSERVER_TIME] + dt_control)
        for j in range(3):
            residual = measured[j] - mem[M_THRUST_SCALE] * model[j]
            mem[M_FORCE_ESTIMATE + j] += gain * (residual - mem[M_FORCE_ESTIMATE + j])
    for j in range(3):
        mem[M_LAST_VELOCITY + j] = seen[X_VELOCITY + j]
        mem[M_LAST_THRUST_AXIS + j] = axis[j]
        mem[M_LAST_AERO + j] = aero[j]
    for j in range(4):
        mem[M_LAST_SPEEDS + j] = seen[X_ROTOR_SPEED + j]
    mem[M_LAST_SPEED_SQ] = speed_sq


@numba.njit(cache=True, error_model="numpy")
def _start(seen, emu, mem):
    """First control step: the satellite starts where the measured quadrotor is."""
    q = seen[X_QUATERNION:X_QUATERNION + 4]
    mem[M_YAW] = math.atan2(2.0 * (q[0] * q[3] + q[1] * q[2]), 1.0 - 2.0 * (q[2] * q[2] + q[3] * q[3]))
    mem[M_YAW_RATE] = 0.0
    mem[M_INITIAL_YAW] = mem[M_YAW]
    r = np.empty(3)
    v = np.empty(3)
    _to_orbit(seen[X_POSITION:X_POSITION + 3], seen[X_VELOCITY:X_VELOCITY + 3], emu, r, v)
    for j in range(3):
        mem[M_STATE + j] = r[j]
        mem[M_STATE + 3 + j] = v[j]
        mem[M_INITIAL_STATE + j] = r[j]
        mem[M_INITIAL_STATE + 3 + j] = v[j]
        mem[M_LAST_VELOCITY + j] = seen[X_VELOCITY + j]
        mem[M_FORCE_ESTIMATE + j] = 0.0
    axis = np.empty(3)
    _thrust_axis(q, axis)
    speed_sq = 0.0
    for j in range(4):
        speed_sq += seen[X_ROTOR_SPEED + j] ** 2
    aero = np.empty(3)
    _model_aero(emu, q, seen[X_VELOCITY:X_VELOCITY + 3], seen[X_BODY_RATE:X_BODY_RATE + 3],
                seen[X_ROTOR_SPEED:X_ROTOR_SPEED + 4], aero)
    for j in range(3):
        mem[M_LAST_THRUST_AXIS + j] = axis[j]
        mem[M_LAST_AERO + j] = aero[j]
    for j in range(4):
        mem[M_LAST_SPEEDS + j] = seen[X_ROTOR_SPEED + j]
    mem[M_LAST_SPEED_SQ] = speed_sq
    mem[M_THRUST_SCALE] = 1.0
    mem[M_IDENTIFY_NUM] = 0.0
    mem[M_IDENTIFY_DEN] = 0.0
    mem[M_STARTED] = 1.0


@numba.njit(cache=True, error_model="numpy")
def _heading(emu, mem, dt_control, ref_out):
    """The satellite's attitude state about the emulated axis -> the quadrotor's yaw reference."""
    lam_t = emu[E_TIME_SCALE]
    if is_set(emu[E_YAW_CONTROL]):
        _slew_heading(emu, mem, dt_control / lam_t)
        yaw = mem[M_YAW]
        yaw_rate = mem[M_YAW_RATE] / lam_t
    else:
        yaw = emu[E_YAW_TARGET]
        yaw_rate = 0.0
    ref_out[R_YAW] = yaw
    ref_out[R_YAW_RATE] = yaw_rate
    ref_out[R_QUATERNION] = math.cos(0.5 * yaw)
    ref_out[R_QUATERNION + 1] = 0.0
    ref_out[R_QUATERNION + 2] = 0.0
    ref_out[R_QUATERNION + 3] = math.sin(0.5 * yaw)


# --- the compiled law ------------------------------------------------------------------------------

@numba.njit(cache=True, error_model="numpy")
def satellite_command(seen, ref, emu, mem, dt_control, ref_out, thrust_out, delta_v_out):
    """One control step of the emulated satellite's GNC; writes the quadrotor's reference.

    Parameters
    ----------
    seen : ndarray, shape (17,)
        Measured quadrotor state ``[p, v, q, ω, Ω]`` (lab inertial z-up, lab units).
    ref : ndarray, shape (15,)
        The planned maneuver at this step, scaled to the lab (reference layout).
    emu : ndarray, shape (EMULATION_SIZE,)
        The member's emulation vector (layout :data:`EMULATION`).
    mem : ndarray, shape (EMULATION_MEMORY_SIZE,)
        The emulation's memory (layout :data:`EMULATION_MEMORY`: satellite state, heading,
        identification and observer sums, hold); zeros before the first step, updated in place.
    dt_control : float
        Control period (lab s); the satellite advances ``dt_control / λ_T`` of orbit time.
    ref_out : ndarray, shape (15,)
        Filled with the reference for the quadrotor's controller (see the module docstring).
    thrust_out : ndarray, shape (3,)
        Filled with the commanded satellite thrust in LVLH after saturation (N).
    delta_v_out : ndarray, shape (3,)
        Filled with the velocity change the delivered thrust gives over this control period (m/s, orbit).

    Returns
    -------
    int
        1 if the thrust saturated on some body axis.
    """
    lam_l = emu[E_LENGTH_SCALE]
    lam_t = emu[E_TIME_SCALE]
    n = emu[E_MEAN_MOTION]
    dt_orbit = dt_control / lam_t
    accel_to_orbit = lam_t * lam_t / lam_l
    accel_to_lab = lam_l / (lam_t * lam_t)
    following = emu[E_LAB_FORCES] > LAB_FORCES_PASS + 0.5
    if not is_set(mem[M_STARTED]):
        _start(seen, emu, mem)
    elif following:
        _observe(seen, emu, mem, dt_control)
    t_lab = mem[M_STEPS] * dt_control
    mem[M_STEPS] += 1.0
    sigma = mem[M_THRUST_SCALE]
    identified = t_lab > emu[E_IDENTIFY_TIME]

    r_plan = np.empty(3)
    v_plan = np.empty(3)
    a_plan = np.empty(3)
    _to_orbit(ref[R_POSITION:R_POSITION + 3], ref[R_VELOCITY:R_VELOCITY + 3], emu, r_plan, v_plan)
    for j in range(3):
        a = 0.0
        for i in range(3):
            a += emu[E_LAB_FROM_LVLH + 3 * i + j] * ref[R_ACCELERATION + i]
        a_plan[j] = a * accel_to_orbit
    state = mem[M_STATE:M_STATE + 6]
    if not following:
        _to_orbit(seen[X_POSITION:X_POSITION + 3], seen[X_VELOCITY:X_VELOCITY + 3], emu, state[0:3], state[3:6])
    delivered = np.empty(3)
    saturated = gnc_thrust(emu, state[0:3], state[3:6], r_plan, v_plan, a_plan, thrust_out, delivered)
    # The satellite's own acceleration (thrust and satellite-side disturbances) and, in calibrate, the
    # lab force the observer measured, in orbit units.
    own = np.empty(3)
    u = np.empty(3)
    lab_force_orbit = np.empty(3)
    for j in range(3):
        f = 0.0
        for i in range(3):
            f += emu[E_LAB_FROM_LVLH + 3 * i + j] * mem[M_FORCE_ESTIMATE + i]
        lab_force_orbit[j] = f * accel_to_orbit
    pass_force = emu[E_LAB_FORCES] > LAB_FORCES_CALIBRATE - 0.5 and emu[E_LAB_FORCES] < LAB_FORCES_CALIBRATE + 0.5
    for j in range(3):
        u[j] = delivered[j] / emu[E_MASS_TRUE] + emu[E_DISTURBANCE + j]
        if pass_force and identified:
            u[j] += lab_force_orbit[j]
        delta_v_out[j] = delivered[j] / emu[E_MASS_TRUE] * dt_orbit
    a_cw = np.empty(3)
    _cw_acceleration(n, state[0:3], state[3:6], a_cw)
    for j in range(3):
        own[j] = a_cw[j] + delivered[j] / emu[E_MASS_TRUE] + emu[E_DISTURBANCE + j]

    if following:
        # The quadrotor tracks the satellite: its position, velocity and the acceleration its thrust
        # must give (the satellite's own; in reject, less the lab force it must cancel).
        r_lab = np.empty(3)
        for j in range(3):
            r_lab[j] = state[j] - emu[E_ANCHOR + j]
        _lab_vector(emu, r_lab, lam_l, ref_out, R_POSITION)
        for i in range(3):
            ref_out[R_POSITION + i] += emu[E_CENTRE + i]
        _lab_vector(emu, state[3:6], lam_l / lam_t, ref_out, R_VELOCITY)
        _lab_vector(emu, own, accel_to_lab, ref_out, R_ACCELERATION)
        reject = emu[E_LAB_FORCES] > LAB_FORCES_REJECT - 0.5
        for i in range(3):
            if reject and identified:
                ref_out[R_ACCELERATION + i] -= mem[M_FORCE_ESTIMATE + i]
        cw_step(n, state, u, dt_orbit)
    else:
        for i in range(3):
            ref_out[R_POSITION + i] = seen[X_POSITION + i]
            ref_out[R_VELOCITY + i] = seen[X_VELOCITY + i]
        _lab_vector(emu, own, accel_to_lab, ref_out, R_ACCELERATION)
    # The identified thrust scale: the controller computes thrust for its model, so ask for
    # (a + g e3) / σ̂ − g e3 to get a.
    if sigma > 0.0:
        for i in range(3):
            ref_out[R_ACCELERATION + i] /= sigma
        ref_out[R_ACCELERATION + 2] += GRAVITY_M_S2 * (1.0 / sigma - 1.0)
    if following:
        # The model's own aerodynamics at the reference velocity (still air) are asked of the thrust
        # too: the controller's feed-forward knows thrust only, and the vehicle must not lag the
        # satellite by the drag its motion costs. (The model's drag scales with σ as its thrust does:
        # both are forces on the same mass, so it is removed after the division.)
        aero_ff = np.empty(3)
        still = np.zeros(3)
        _model_aero(emu, seen[X_QUATERNION:X_QUATERNION + 4], ref_out[R_VELOCITY:R_VELOCITY + 3], still,
                    seen[X_ROTOR_SPEED:X_ROTOR_SPEED + 4], aero_ff)
        for i in range(3):
            ref_out[R_ACCELERATION + i] -= aero_ff[i]

    # The flight volume: hold where the emulation leaves it.
    if not is_set(mem[M_HELD]) and (_outside(emu, seen[X_POSITION:X_POSITION + 3]) or _outside(emu, ref_out[R_POSITION:R_POSITION + 3])):
        mem[M_HELD] = 1.0
        mem[M_LEFT_AT] = t_lab
        for i in range(3):
            mem[M_HOLD_POSITION + i] = min(max(seen[X_POSITION + i], emu[E_VOLUME_MIN + i]), emu[E_VOLUME_MAX + i])
    if is_set(mem[M_HELD]):
        for i in range(3):
            ref_out[R_POSITION + i] = mem[M_HOLD_POSITION + i]
            ref_out[R_VELOCITY + i] = 0.0
            ref_out[R_ACCELERATION + i] = 0.0
            thrust_out[i] = 0.0
            delta_v_out[i] = 0.0
        if sigma > 0.0:
            ref_out[R_ACCELERATION + 2] = GRAVITY_M_S2 * (1.0 / sigma - 1.0)
        saturated = 0
    _heading(emu, mem, dt_control, ref_out)
    return saturated


@numba.njit(cache=True, error_model="numpy")
def fly_twin(emu, plan, dt_orbit, initial_state, initial_yaw, states_out, yaw_out, thrust_out):
    """Fly the satellite alone in orbit: the same GNC, saturation, perturbation and satellite-side disturbances, no lab.

    Parameters
    ----------
    emu : ndarray, shape (EMULATION_SIZE,)
        The member's emulation vector (layout :data:`EMULATION`).
    plan : ndarray, shape (K, 9)
        Planned ``[r, ṙ, r̈]`` (LVLH, orbit units) at the K control steps.
    dt_orbit : float
        Control period in orbit time (s).
    initial_state : ndarray, shape (6,)
        LVLH state ``[r, ṙ]`` (orbit m, m/s) at the start; not modified.
    initial_yaw : float
        Satellite heading about lab z at the start (rad).
    states_out : ndarray, shape (K + 1, 6)
        Filled with the LVLH state at the start and after each step.
    yaw_out : ndarray, shape (K + 1,)
        Filled with the heading (rad) at the start and after each step: slewed under the torque
        authority when yaw control is on, else the target heading.
    thrust_out : ndarray, shape (K, 3)
        Filled with the commanded LVLH thrust after saturation (N) at each step.

    Returns
    -------
    (float, int)
        Δv of the delivered thrust (m/s) and the number of control steps with saturated thrust.
    """
    n = emu[E_MEAN_MOTION]
    s = initial_state.copy()
    mem = np.zeros(EMULATION_MEMORY_SIZE)
    mem[M_YAW] = initial_yaw
    delivered = np.empty(3)
    u = np.empty(3)
    delta_v = 0.0
    saturated = 0
    for j in range(6):
        states_out[0, j] = s[j]
    yaw_out[0] = initial_yaw
    for k in range(plan.shape[0]):
        saturated += gnc_thrust(emu, s[0:3], s[3:6], plan[k, 0:3], plan[k, 3:6], plan[k, 6:9], thrust_out[k], delivered)
        norm = 0.0
        for j in range(3):
            u[j] = delivered[j] / emu[E_MASS_TRUE] + emu[E_DISTURBANCE + j]
            norm += delivered[j] * delivered[j]
        delta_v += math.sqrt(norm) / emu[E_MASS_TRUE] * dt_orbit
        cw_step(n, s, u, dt_orbit)
        if is_set(emu[E_YAW_CONTROL]):
            _slew_heading(emu, mem, dt_orbit)
        else:
            mem[M_YAW] = emu[E_YAW_TARGET]
        for j in range(6):
            states_out[k + 1, j] = s[j]
        yaw_out[k + 1] = mem[M_YAW]
    return delta_v, saturated
