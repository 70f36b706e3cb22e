"""Unit-quaternion algebra, vectorised over leading axes.

Quaternions are Hamilton, scalar first, ``q = (q0, q1, q2, q3)``, and rotate body vectors into
the inertial frame: ``v_inertial = q ⊗ (0, v_body) ⊗ q*``. Every function accepts arrays of shape
``(..., 4)`` (and ``(..., 3)`` for vectors) and broadcasts over the leading axes.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]


def multiply(a: ArrayLike, b: ArrayLike) -> Array:
    """Hamilton product ``a ⊗ b``.

    Parameters
    ----------
    a, b : array_like, shape (..., 4)
        Scalar-first quaternions.

    Returns
    -------
    ndarray, shape (..., 4)
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    a0, a1, a2, a3 = np.moveaxis(a, -1, 0)
    b0, b1, b2, b3 = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
            a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
            a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1,
            a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0,
        ],
        axis=-1,
    )


def conjugate(q: ArrayLike) -> Array:
    """Conjugate ``q* = (q0, -q1, -q2, -q3)`` (the inverse of a unit quaternion)."""
    q = np.array(q, dtype=float)
    q[..., 1:] *= -1.0
    return q


def normalize(q: ArrayLike) -> Array:
    """Scale to unit norm.

    Raises
    ------
    ValueError
        If any quaternion has zero or non-finite norm.
    """
    q = np.asarray(q, dtype=float)
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    if not np.all(np.isfinite(norm)) or np.any(norm == 0.0):
        raise ValueError("quaternion has zero or non-finite norm")
    return q / norm


def canonical(q: ArrayLike) -> Array:
    """The same rotation with ``q0 >= 0``."""
    q = np.asarray(q, dtype=float)
    return np.where(q[..., :1] < 0.0, -q, q)


def rotate(q: ArrayLike, v: ArrayLike) -> Array:
    """Rotate body-frame vectors ``v`` (..., 3) into the inertial frame by ``q`` (..., 4)."""
    q = np.asarray(q, dtype=float)
    v = np.asarray(v, dtype=float)
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def to_rotation_matrix(q: ArrayLike) -> Array:
    """Rotation matrix ``R(q)`` (..., 3, 3) with ``v_inertial = R @ v_body``."""
    q0, q1, q2, q3 = np.moveaxis(np.asarray(q, dtype=float), -1, 0)
    r = np.stack(
        [
            1 - 2 * (q2 * q2 + q3 * q3), 2 * (q1 * q2 - q0 * q3), 2 * (q1 * q3 + q0 * q2),
            2 * (q1 * q2 + q0 * q3), 1 - 2 * (q1 * q1 + q3 * q3), 2 * (q2 * q3 - q0 * q1),
            2 * (q1 * q3 - q0 * q2), 2 * (q2 * q3 + q0 * q1), 1 - 2 * (q1 * q1 + q2 * q2),
        ],
        axis=-1,
    )
    return r.reshape(r.shape[:-1] + (3, 3))


def from_rotation_matrix(r: ArrayLike) -> Array:
    """Unit quaternion (canonical, ``q0 >= 0``) of rotation matrices (..., 3, 3).

    Uses Shepperd's method: the largest of the four candidate pivots is chosen per matrix, so it
    is accurate for every rotation, including 180° ones.
    """
    r = np.asarray(r, dtype=float)
    m00, m11, m22 = r[..., 0, 0], r[..., 1, 1], r[..., 2, 2]
    trace = m00 + m11 + m22
    pivots = np.stack([trace, m00, m11, m22], axis=-1)
    k = np.argmax(pivots, axis=-1)
    q = np.empty(r.shape[:-2] + (4,))
    # Each branch: s = 4 * (the largest component).
    s0 = np.sqrt(np.maximum(1.0 + trace, 0.0)) * 2.0
    s1 = np.sqrt(np.maximum(1.0 + m00 - m11 - m22, 0.0)) * 2.0
    s2 = np.sqrt(np.maximum(1.0 - m00 + m11 - m22, 0.0)) * 2.0
    s3 = np.sqrt(np.maximum(1.0 - m00 - m11 + m22, 0.0)) * 2.0
    with np.errstate(divide="ignore", invalid="ignore"):
        c0 = np.stack([0.25 * s0, (r[..., 2, 1] - r[..., 1, 2]) / s0,
                       (r[..., 0, 2] - r[..., 2, 0]) / s0, (r[..., 1, 0] - r[..., 0, 1]) / s0], -1)
        c1 = np.stack([(r[..., 2, 1] - r[..., 1, 2]) / s1, 0.25 * s1,
                       (r[..., 0, 1] + r[..., 1, 0]) / s1, (r[..., 0, 2] + r[..., 2, 0]) / s1], -1)
        c2 = np.stack([(r[..., 0, 2] - r[..., 2, 0]) / s2, (r[..., 0, 1] + r[..., 1, 0]) / s2,
                       0.25 * s2, (r[..., 1, 2] + r[..., 2, 1]) / s2], -1)
        c3 = np.stack([(r[..., 1, 0] - r[..., 0, 1]) / s3, (r[..., 0, 2] + r[..., 2, 0]) / s3,
                       (r[..., 1, 2] + r[..., 2, 1]) / s3, 0.25 * s3], -1)
    for index, candidate in enumerate((c0, c1, c2, c3)):
        q = np.where((k == index)[..., None], candidate, q)
    return canonical(normalize(q))


def from_euler_zyx(yaw: ArrayLike, pitch: ArrayLike, roll: ArrayLike) -> Array:
    """Quaternion of the intrinsic Z-Y-X (yaw, pitch, roll) sequence, angles in rad.

    ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``.
    """
    yaw, pitch, roll = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (yaw, pitch, roll)))
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
    cr, sr = np.cos(roll / 2), np.sin(roll / 2)
    return np.stack(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ],
        axis=-1,
    )


def to_euler_zyx(q: ArrayLike) -> tuple[Array, Array, Array]:
    """Intrinsic Z-Y-X angles ``(yaw, pitch, roll)`` in rad of quaternions (..., 4).

    Pitch is in [-π/2, π/2]; at gimbal lock (|pitch| = π/2) roll is set to 0.
    """
    q0, q1, q2, q3 = np.moveaxis(np.asarray(q, dtype=float), -1, 0)
    sin_pitch = np.clip(2.0 * (q0 * q2 - q1 * q3), -1.0, 1.0)
    pitch = np.arcsin(sin_pitch)
    yaw = np.arctan2(2.0 * (q0 * q3 + q1 * q2), 1.0 - 2.0 * (q2 * q2 + q3 * q3))
    roll = np.arctan2(2.0 * (q0 * q1 + q2 * q3), 1.0 - 2.0 * (q1 * q1 + q2 * q2))
    return yaw, pitch, roll


def error(q: ArrayLike, q_ref: ArrayLike) -> Array:
    """Error quaternion ``q_e = q_ref* ⊗ q``: the rotation from the reference to the actual attitude,
    expressed in the reference body frame, canonical (``q0 >= 0``, the shorter way round)."""
    return canonical(multiply(conjugate(q_ref), q))


def angle(q: ArrayLike) -> Array:
    """Rotation angle in rad, in [0, π], of (not necessarily canonical) unit quaternions."""
    q = np.asarray(q, dtype=float)
    return 2.0 * np.arctan2(np.linalg.norm(q[..., 1:], axis=-1), np.abs(q[..., 0]))


def from_yaw(yaw: ArrayLike) -> Array:
    """Pure yaw rotation about inertial z (rad)."""
    yaw = np.asarray(yaw, dtype=float)
    z = np.zeros_like(yaw)
    return np.stack([np.cos(yaw / 2), z, z, np.sin(yaw / 2)], axis=-1)


def to_scipy(q: ArrayLike) -> Array:
    """Scalar-first (ours) to scalar-last (scipy ``Rotation.from_quat``)."""
    return np.roll(np.asarray(q, dtype=float), -1, axis=-1)


def from_scipy(q_xyzw: ArrayLike) -> Array:
    """Scalar-last (scipy) to scalar-first (ours)."""
    return np.roll(np.asarray(q_xyzw, dtype=float), 1, axis=-1)
