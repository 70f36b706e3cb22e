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
    """Rotation matrix ``R(q)`` (body -> inertial) of one unit quaternion, as 9 scalars row-major.

    Parameters
    ----------
    q0, q1, q2, q3 : float
        Scalar-first unit quaternion, body -> inertial (not normalised here).

    Returns
    -------
    tuple of 9 float
        ``(r00, r01, r02, r10, r11, r12, r20, r21, r22)`` with ``v_inertial = R @ v_body``; the same
        matrix as :func:`sim_core.quaternion.to_rotation_matrix`.
    """
    return (1.0 - 2.0 * (q2 * q2 + q3 * q3), 2.0 * (q1 * q2 - q0 * q3), 2.0 * (q1 * q3 + q0 * q2),
            2.0 * (q1 * q2 + q0 * q3), 1.0 - 2.0 * (q1 * q1 + q3 * q3), 2.0 * (q2 * q3 - q0 * q1),
            2.0 * (q1 * q3 - q0 * q2), 2.0 * (q2 * q3 + q0 * q1), 1.0 - 2.0 * (q1 * q1 + q2 * q2))


@allocation_free
def body_z_axis(q0, q1, q2, q3):
    """Body +z axis (the thrust direction) in the inertial frame: the third column of ``R(q)``.

    Parameters
    ----------
    q0, q1, q2, q3 : float
        Scalar-first unit quaternion, body -> inertial.

    Returns
    -------
    tuple of 3 float
        ``(r02, r12, r22)``, a unit vector in inertial components (``r22`` is the cosine of the tilt).
    """
    return 2.0 * (q1 * q3 + q0 * q2), 2.0 * (q2 * q3 - q0 * q1), 1.0 - 2.0 * (q1 * q1 + q2 * q2)


@allocation_free
def rate_cross_momentum(w0, w1, w2, vehicle):
    """Gyroscopic term ``ω × (J ω)`` of the rigid body, in the body frame.

    Parameters
    ----------
    w0, w1, w2 : float
        Body rates about body x, y, z, rad/s.
    vehicle : ndarray, shape (VEHICLE.size,)
        A vehicle vector (:meth:`sim_core.vehicle.VehicleParameters.to_vector`); its inertia ``J``
        (kg·m², row-major 3x3) is read at ``V_INERTIA``.

    Returns
    -------
    tuple of 3 float
        ``ω × (J ω)`` in N·m, body frame.
    """
    j = V_INERTIA
    h0 = vehicle[j] * w0 + vehicle[j + 1] * w1 + vehicle[j + 2] * w2
    h1 = vehicle[j + 3] * w0 + vehicle[j + 4] * w1 + vehicle[j + 5] * w2
    h2 = vehicle[j + 6] * w0 + vehicle[j + 7] * w1 + vehicle[j + 8] * w2
    return w1 * h2 - w2 * h1, w2 * h0 - w0 * h2, w0 * h1 - w1 * h0


@allocation_free
def body_air_velocity(r00, r01, r02, r10, r11, r12, r20, r21, r22, ax, ay, az):
    """Air-relative velocity in the body frame, ``u = Rᵀ a``, with ``a = v - v_wind`` inertial.

    Parameters
    ----------
    r00, r01, r02, r10, r11, r12, r20, r21, r22 : float
        ``R(q)`` (body -> inertial) row-major, as returned by :func:`rotation_matrix`.
    ax, ay, az : float
        Air-relative velocity of the centre of mass in the inertial frame, m/s.

    Returns
    -------
    tuple of 3 float
        ``(ux, uy, uz)``, the same velocity in body components, m/s.
    """
    return (r00 * ax + r10 * ay + r20 * az, r01 * ax + r11 * ay + r21 * az, r02 * ax + r12 * ay + r22 * az)


@allocation_free
def aerodynamic_wrench(ux, uy, uz, wx, wy, wz, o1, o2, o3, o4, arm, k_d, k_z, c0, c1, c2, p0, p1, p2):
    """Aerodynamic force and torque on the body (body frame) beyond the rotors' static thrust, as 6 scalars.

    RotorPy's model (``Multirotor.compute_body_wrench``, docs/DESIGN.md §7.1): rotor i at ``r_i``
    (plus layout: rotor 1 on +x, 2 on +y, 3 on -x, 4 on -y) meets the air at ``a_i = u + ω × r_i``
    and feels ``H_i = -Ω_i diag(k_d, k_d, k_z) a_i`` at its hub (the in-plane part is the rotor
    drag, the axial part the induced inflow's thrust change), which also gives the torque
    ``r_i × H_i``; the frame adds ``-|u| diag(p) u`` and ``-diag(c) u``.

    Parameters
    ----------
    ux, uy, uz : float
        Air-relative velocity of the centre of mass in the body frame, m/s
        (:func:`body_air_velocity`).
    wx, wy, wz : float
        Body rates, rad/s.
    o1, o2, o3, o4 : float
        Actual rotor speeds, rad/s.
    arm : float
        Arm length of the plus layout (centre to hub), m.
    k_d : float
        Rotor drag coefficient (in-plane H-force per rotor speed and air speed), kg/rad.
    k_z : float
        Induced inflow coefficient (axial force per rotor speed and axial air speed), kg/rad.
    c0, c1, c2 : float
        Linear body drag per body axis, N·s/m.
    p0, p1, p2 : float
        Parasitic (quadratic) drag ``½ ρ C_d A`` per body axis, N·s²/m².

    Returns
    -------
    tuple of 6 float
        ``(fx, fy, fz, mx, my, mz)``: force in N and torque about the centre of mass in N·m,
        both in body-frame components.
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
    """Shaft power of the four rotors, ``Σ max(0, d Ω_i³ + T_i v_i)``.

    ``d Ω³`` is the torque ``d Ω²`` of a rotor in still air times its speed (profile and induced
    power at hover); ``T_i v_i`` the work of rotor i's thrust ``T_i = b Ω_i² - k_z Ω_i v_i``
    (inflow included) on its axial air-relative velocity ``v_i = u_z + (ω × r_i)_z`` (climbing
    costs it, descending returns it); a motor does not regenerate, so a rotor's power is not
    negative.

    Parameters
    ----------
    r02, r12, r22 : float
        The body z axis in the inertial frame (third column of ``R(q)``).
    ax, ay, az : float
        Air-relative velocity ``v - v_wind`` of the centre of mass, inertial frame, m/s.
    wx, wy : float
        Roll and pitch body rates, rad/s.
    o1, o2, o3, o4 : float
        Actual rotor speeds, rad/s.
    b : float
        Thrust coefficient, N·s²/rad².
    d : float
        Rotor drag-torque coefficient, N·m·s²/rad².
    arm : float
        Arm length of the plus layout, m.
    k_z : float
        Induced inflow coefficient, kg/rad.

    Returns
    -------
    float
        Total shaft power of the four rotors, W (non-negative).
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
