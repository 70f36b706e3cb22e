"""Compiled building blocks shared by the control laws (one vehicle, no allocation)."""
from __future__ import annotations

import math

import numba

from sim_core.vehicle import GRAVITY_M_S2


@numba.njit(cache=True, error_model="numpy")
def desired_force(x, ref, mass, kp, kd, use_acceleration, f_out):
    """Force vector ``m (a_ref + kp ⊙ (p_ref - p) + kd ⊙ (v_ref - v) + g e3)`` (N), inertial."""
    for i in range(3):
        a = kp[i] * (ref[i] - x[i]) + kd[i] * (ref[3 + i] - x[3 + i])
        if use_acceleration:
            a += ref[6 + i]
        f_out[i] = mass * a
    f_out[2] += mass * GRAVITY_M_S2


@numba.njit(cache=True, error_model="numpy")
def limit_tilt(f, tilt_max_rad):
    """Shorten the horizontal part of ``f`` so that its angle from +z is at most ``tilt_max_rad``.

    A force pointing down (free fall commanded) is lifted to a small upward one: a quadrotor
    cannot push downwards. Returns 1 if ``f`` was changed.
    """
    changed = 0
    if f[2] < 1e-9:
        f[2] = 1e-9
        changed = 1
    h = math.sqrt(f[0] * f[0] + f[1] * f[1])
    h_max = f[2] * math.tan(tilt_max_rad)
    if h > h_max:
        scale = h_max / h
        f[0] *= scale
        f[1] *= scale
        changed = 1
    return changed


@numba.njit(cache=True, error_model="numpy")
def attitude_from_force(f, yaw, q_out):
    """Attitude whose body +z is along ``f`` and whose heading is ``yaw``: ``q = q_yaw ⊗ q_tilt``."""
    c = math.cos(yaw)
    s = math.sin(yaw)
    bx = c * f[0] + s * f[1]
    by = -s * f[0] + c * f[1]
    bz = f[2]
    n = math.sqrt(bx * bx + by * by + bz * bz)
    bx /= n
    by /= n
    bz /= n
    # Shortest rotation taking e3 to b: axis e3 × b = (-by, bx, 0), half-angle form.
    t0 = 1.0 + bz
    t1 = -by
    t2 = bx
    tn = math.sqrt(t0 * t0 + t1 * t1 + t2 * t2)
    t0 /= tn
    t1 /= tn
    t2 /= tn
    y0 = math.cos(0.5 * yaw)
    y3 = math.sin(0.5 * yaw)
    # (y0, 0, 0, y3) ⊗ (t0, t1, t2, 0)
    q_out[0] = y0 * t0
    q_out[1] = y0 * t1 - y3 * t2
    q_out[2] = y0 * t2 + y3 * t1
    q_out[3] = y3 * t0


@numba.njit(cache=True, error_model="numpy")
def attitude_error(q, q_ref, e_out):
    """Vector part of ``q_ref* ⊗ q``, sign chosen for the shorter rotation (≈ half the rotation vector)."""
    w = q_ref[0] * q[0] + q_ref[1] * q[1] + q_ref[2] * q[2] + q_ref[3] * q[3]
    ex = q_ref[0] * q[1] - q_ref[1] * q[0] - q_ref[2] * q[3] + q_ref[3] * q[2]
    ey = q_ref[0] * q[2] + q_ref[1] * q[3] - q_ref[2] * q[0] - q_ref[3] * q[1]
    ez = q_ref[0] * q[3] - q_ref[1] * q[2] + q_ref[2] * q[1] - q_ref[3] * q[0]
    sign = 1.0 if w >= 0.0 else -1.0
    e_out[0] = sign * ex
    e_out[1] = sign * ey
    e_out[2] = sign * ez
    return sign * w


@numba.njit(cache=True, error_model="numpy")
def body_z(q, out):
    """Third column of R(q): the body +z axis in the inertial frame."""
    out[0] = 2.0 * (q[1] * q[3] + q[0] * q[2])
    out[1] = 2.0 * (q[2] * q[3] - q[0] * q[1])
    out[2] = 1.0 - 2.0 * (q[1] * q[1] + q[2] * q[2])


@numba.njit(cache=True, error_model="numpy")
def gyroscopic_compensation(w, nominal, out):
    """``ω × I ω`` with the nominal inertia (added to a torque command to cancel it)."""
    hx = nominal[1] * w[0] + nominal[2] * w[1] + nominal[3] * w[2]
    hy = nominal[4] * w[0] + nominal[5] * w[1] + nominal[6] * w[2]
    hz = nominal[7] * w[0] + nominal[8] * w[1] + nominal[9] * w[2]
    out[0] = w[1] * hz - w[2] * hy
    out[1] = w[2] * hx - w[0] * hz
    out[2] = w[0] * hy - w[1] * hx


