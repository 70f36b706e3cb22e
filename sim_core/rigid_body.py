"""Compiled rigid-body math shared by the dynamics and the control laws (numba, one vehicle).

Written once and called by every kernel: the rotation matrix ``R(q)`` of a scalar-first unit
quaternion (body -> inertial), its body-z column, and the gyroscopic term ``ω × J ω``. They take
and return scalars (tuples), which numba keeps in registers, so the per-physics-step dynamics can
use them without allocating. :func:`sim_core.quaternion.to_rotation_matrix` is the vectorised
Python form of the same matrix (tested equal).
"""
from __future__ import annotations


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
