"""Compiled rigid-body math shared by the dynamics and the control laws (numba, one vehicle).

Written once and called by every kernel: the rotation matrix ``R(q)`` of a scalar-first unit
quaternion (body -> inertial), its body-z column, and the gyroscopic term ``ω × J ω``. They take
and return scalars (tuples), which numba keeps in registers, so the per-physics-step dynamics can
use them without allocating; and the rotors' aerodynamics (:func:`aerodynamic_wrench`) and shaft
power (:func:`shaft_power`), which both simulation kernels call so that they compute the same
operations in the same order. :func:`sim_core.quaternion.to_rotation_matrix` is the vectorised
Python form of the same matrix (tested equal).
"""
from __future__ import annotations

import math

from sim_core.compiled import allocation_free
from sim_core.vehicle import V_INERTIA


@allocation_free
def rotation_matrix(q0, q1, q2, q3):
    """``R(q)`` (body -> inertial) of a unit quaternion, as 9 scalars row-major."""
    return (1.0 - 2.0 * (q2 * q2 + q3 * q3), 2.0 * (q1 * q2 - q0 * q3), 2.0 * (q1 * q3 + q0 * q2),
            2.0 * (q1 * q2 + q0 * q3), 1.0 - 2.0 * (q1 * q1 + q3 * q3), 2.0 * (q2 * q3 - q0 * q1),
            2.0 * (q1 * q3 - q0 * q2), 2.0 * (q2 * q3 + q0 * q1), 1.0 - 2.0 * (q1 * q1 + q2 * q2))


@allocation_free
def body_z_axis(q0, q1, q2, q3):
    """Third column of ``R(q)``: the body +z axis in the inertial frame, as 3 scalars."""
    return 2.0 * (q1 * q3 + q0 * q2), 2.0 * (q2 * q3 - q0 * q1), 1.0 - 2.0 * (q1 * q1 + q2 * q2)


@allocation_free
def rate_cross_momentum(w0, w1, w2, vehicle):
    """``ω × (J ω)`` (N·m) with the inertia ``J`` of a vehicle vector (``V_INERTIA``), as 3 scalars."""
    j = V_INERTIA
    h0 = vehicle[j] * w0 + vehicle[j + 1] * w1 + vehicle[j + 2] * w2
    h1 = vehicle[j + 3] * w0 + vehicle[j + 4] * w1 + vehicle[j + 5] * w2
    h2 = vehicle[j + 6] * w0 + vehicle[j + 7] * w1 + vehicle[j + 8] * w2
    return w1 * h2 - w2 * h1, w2 * h0 - w0 * h2, w0 * h1 - w1 * h0


@allocation_free
def body_air_velocity(r00, r01, r02, r10, r11, r12, r20, r21, r22, ax, ay, az):
    """``Rᵀ a``: the air-relative velocity ``a = v - v_wind`` (inertial) in the body frame, as 3 scalars."""
    return (r00 * ax + r10 * ay + r20 * az, r01 * ax + r11 * ay + r21 * az, r02 * ax + r12 * ay + r22 * az)


@allocation_free
def aerodynamic_wrench(ux, uy, uz, wx, wy, wz, o1, o2, o3, o4, arm, k_d, k_z, c0, c1, c2, p0, p1, p2):
    """Aerodynamic force and torque on the body (body frame) beyond the rotors' static thrust, as 6 scalars.

    ``(ux, uy, uz)`` the body-frame air-relative velocity of the centre of mass, ``(wx, wy, wz)``
    the body rates, ``o1..o4`` the rotor speeds, ``arm`` the arm length of the plus layout (rotor 1
    on +x, 2 on +y, 3 on -x, 4 on -y), ``k_d``/``k_z`` the rotor drag and inflow coefficients,
    ``c0..c2`` the linear body drag and ``p0..p2`` the parasitic (quadratic) drag per body axis.
    RotorPy's model (``Multirotor.compute_body_wrench``, docs/DESIGN.md §7.1): rotor i at ``r_i``
    meets the air at ``a_i = u + ω × r_i`` and feels ``H_i = -Ω_i diag(k_d, k_d, k_z) a_i`` at its
    hub (the in-plane part is the rotor drag, the axial part the induced inflow's thrust change),
    which also gives the torque ``r_i × H_i``; the frame adds ``-|u| diag(p) u`` and ``-diag(c) u``.
    """
    # Air velocity at each hub: u + ω × r_i.
    a1y = uy + wz * arm
    a1z = uz - wy * arm
    a2x = ux - wz * arm
    a2z = uz + wx * arm
    a3y = uy - wz * arm
    a3z = uz + wy * arm
    a4x = ux + wz * arm
    a4z = uz - wx * arm
    # H-forces (rotors 1, 3 keep ux as their x part, rotors 2, 4 keep uy as their y part).
    h1x = -o1 * (k_d * ux)
    h1y = -o1 * (k_d * a1y)
    h1z = -o1 * (k_z * a1z)
    h2x = -o2 * (k_d * a2x)
    h2y = -o2 * (k_d * uy)
    h2z = -o2 * (k_z * a2z)
    h3x = -o3 * (k_d * ux)
    h3y = -o3 * (k_d * a3y)
    h3z = -o3 * (k_z * a3z)
    h4x = -o4 * (k_d * a4x)
    h4y = -o4 * (k_d * uy)
    h4z = -o4 * (k_z * a4z)
    speed = math.sqrt(ux * ux + uy * uy + uz * uz)
    fx = (h1x + h2x + h3x + h4x) - speed * (p0 * ux) - c0 * ux
    fy = (h1y + h2y + h3y + h4y) - speed * (p1 * uy) - c1 * uy
    fz = (h1z + h2z + h3z + h4z) - speed * (p2 * uz) - c2 * uz
    # Σ r_i × H_i for r_1 = (l, 0, 0), r_2 = (0, l, 0), r_3 = (-l, 0, 0), r_4 = (0, -l, 0).
    mx = arm * (h2z - h4z)
    my = arm * (h3z - h1z)
    mz = arm * ((h1y - h3y) - (h2x - h4x))
    return fx, fy, fz, mx, my, mz


@allocation_free
def shaft_power(r02, r12, r22, ax, ay, az, wx, wy, o1, o2, o3, o4, b, d, arm, k_z):
    """Shaft power (W) of the four rotors: ``Σ max(0, d Ω_i³ + T_i v_i)``.

    ``r02, r12, r22`` the body z axis in the inertial frame, ``a`` the air-relative velocity
    (inertial), ``wx, wy`` the roll and pitch rates, ``o1..o4`` the rotor speeds. ``d Ω³`` is the
    torque ``d Ω²`` of a rotor in still air times its speed (profile and induced power at hover);
    ``T_i v_i`` the work of rotor i's thrust ``T_i = b Ω_i² - k_z Ω_i v_i`` (inflow included) on its
    axial air-relative velocity ``v_i = u_z + (ω × r_i)_z`` (climbing costs it, descending returns
    it); a motor does not regenerate, so a rotor's power is not negative.
    """
    uz = r02 * ax + r12 * ay + r22 * az
    v1 = uz - wy * arm
    v2 = uz + wx * arm
    v3 = uz + wy * arm
    v4 = uz - wx * arm
    p1 = d * o1 * o1 * o1 + (b * o1 * o1 - k_z * o1 * v1) * v1
    p2 = d * o2 * o2 * o2 + (b * o2 * o2 - k_z * o2 * v2) * v2
    p3 = d * o3 * o3 * o3 + (b * o3 * o3 - k_z * o3 * v3) * v3
    p4 = d * o4 * o4 * o4 + (b * o4 * o4 - k_z * o4 * v4) * v4
    return (max(p1, 0.0) + max(p2, 0.0)) + (max(p3, 0.0) + max(p4, 0.0))
