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
    """Conjugate ``q* = (q0, -q1, -q2, -q3)``, the inverse rotation of a unit quaternion.

    Parameters
    ----------
    q : array_like, shape (..., 4)
        Scalar-first quaternions (a copy is made; the input is not changed).

    Returns
    -------
    ndarray, shape (..., 4)
        The conjugates; for unit quaternions, ``q ⊗ q* = (1, 0, 0, 0)``.
    """
    q = np.array(q, dtype=float)
    q[..., 1:] *= -1.0
    return q


def normalize(q: ArrayLike) -> Array:
    """Scale quaternions to unit norm.

    Parameters
    ----------
    q : array_like, shape (..., 4)
        Scalar-first quaternions of any non-zero, finite norm.

    Returns
    -------
    ndarray, shape (..., 4)
        ``q / |q|`` per quaternion (the sign is kept; see :func:`canonical`).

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
    """The same rotations written with a non-negative scalar part ``q0 >= 0``.

    ``q`` and ``-q`` are the same rotation; this picks the one that turns the shorter way round.

    Parameters
    ----------
    q : array_like, shape (..., 4)
        Scalar-first quaternions.

    Returns
    -------
    ndarray, shape (..., 4)
        ``-q`` where ``q0 < 0``, else ``q`` (``q0 == 0`` is left as it is).
    """
    q = np.asarray(q, dtype=float)
    return np.where(q[..., :1] < 0.0, -q, q)


def rotate(q: ArrayLike, v: ArrayLike) -> Array:
    """Rotate body-frame vectors into the inertial frame: ``v_inertial = q ⊗ (0, v) ⊗ q*``.

    Computed as ``v + 2 w (u × v) + 2 u × (u × v)`` with ``q = (w, u)``, which assumes ``q`` has
    unit norm (it is not normalised here).

    Parameters
    ----------
    q : array_like, shape (..., 4)
        Scalar-first unit quaternions, body -> inertial.
    v : array_like, shape (..., 3)
        Vectors in body-frame components (any unit); broadcasts against ``q``.

    Returns
    -------
    ndarray, shape (..., 3)
        The same vectors in inertial-frame components, in the unit of ``v``.
    """
    q = np.asarray(q, dtype=float)
    v = np.asarray(v, dtype=float)
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def to_rotation_matrix(q: ArrayLike) -> Array:
    """Rotation matrix of unit quaternions, with ``v_inertial = R @ v_body``.

    Parameters
    ----------
    q : array_like, shape (..., 4)
        Scalar-first unit quaternions, body -> inertial (not normalised here).

    Returns
    -------
    ndarray, shape (..., 3, 3)
        ``R(q)``; its columns are the body x, y, z axes in inertial components.
    """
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
    """Unit quaternion (canonical, ``q0 >= 0``) of rotation matrices.

    Uses Shepperd's method: the largest of the four candidate pivots is chosen per matrix, so it
    is accurate for every rotation, including 180° ones.

    Parameters
    ----------
    r : array_like, shape (..., 3, 3)
        Rotation matrices with ``v_inertial = r @ v_body``.

    Returns
    -------
    ndarray, shape (..., 4)
        Scalar-first unit quaternions with ``to_rotation_matrix(q) ≈ r`` and ``q0 >= 0``.

    Raises
    ------
    ValueError
        If a matrix is so far from a rotation that its quaternion has zero or non-finite norm
        (e.g. NaN entries); raised by :func:`normalize`.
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
    """Quaternion of the intrinsic Z-Y-X (yaw, pitch, roll) sequence: ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``.

    Parameters
    ----------
    yaw : array_like
        Rotation about the inertial z axis (up), rad.
    pitch : array_like
        Rotation about the once-turned y axis, rad.
    roll : array_like
        Rotation about the body x axis, rad. The three angles broadcast against each other.

    Returns
    -------
    ndarray, shape (..., 4)
        Scalar-first unit quaternions, body -> inertial (``q0`` may be negative for angles
        beyond ±π).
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
    """Intrinsic Z-Y-X angles ``(yaw, pitch, roll)`` of quaternions, the inverse of :func:`from_euler_zyx`.

    Pitch is in [-π/2, π/2]; at gimbal lock (|pitch| = π/2) roll is set to 0.

    Parameters
    ----------
    q : array_like, shape (..., 4)
        Scalar-first unit quaternions, body -> inertial.

    Returns
    -------
    yaw : ndarray, shape (...)
        Rad, in [-π, π].
    pitch : ndarray, shape (...)
        Rad, in [-π/2, π/2].
    roll : ndarray, shape (...)
        Rad, in [-π, π].
    """
    q0, q1, q2, q3 = np.moveaxis(np.asarray(q, dtype=float), -1, 0)
    sin_pitch = np.clip(2.0 * (q0 * q2 - q1 * q3), -1.0, 1.0)
    pitch = np.arcsin(sin_pitch)
    yaw = np.arctan2(2.0 * (q0 * q3 + q1 * q2), 1.0 - 2.0 * (q2 * q2 + q3 * q3))
    roll = np.arctan2(2.0 * (q0 * q1 + q2 * q3), 1.0 - 2.0 * (q1 * q1 + q2 * q2))
    return yaw, pitch, roll


def error(q: ArrayLike, q_ref: ArrayLike) -> Array:
    """Error quaternion ``q_e = q_ref* ⊗ q``, canonical (``q0 >= 0``, the shorter way round).

    It is the rotation from the reference to the actual attitude, expressed in the reference
    body frame; the identity when ``q`` equals ``q_ref`` (or ``-q_ref``).

    Parameters
    ----------
    q : array_like, shape (..., 4)
        Actual attitudes, scalar-first unit quaternions, body -> inertial.
    q_ref : array_like, shape (..., 4)
        Reference attitudes, same convention; broadcasts against ``q``.

    Returns
    -------
    ndarray, shape (..., 4)
        Scalar-first error quaternions with ``q0 >= 0``.
    """
    return canonical(multiply(conjugate(q_ref), q))


def angle(q: ArrayLike) -> Array:
    """Rotation angle of (not necessarily canonical) unit quaternions, ``2 atan2(|q_vec|, |q0|)``.

    Parameters
    ----------
    q : array_like, shape (..., 4)
        Scalar-first quaternions; ``q`` and ``-q`` give the same angle.

    Returns
    -------
    ndarray, shape (...)
        Angle in rad, in [0, π] (the shorter way round).
    """
    q = np.asarray(q, dtype=float)
    return 2.0 * np.arctan2(np.linalg.norm(q[..., 1:], axis=-1), np.abs(q[..., 0]))


def from_yaw(yaw: ArrayLike) -> Array:
    """Quaternion of a pure yaw rotation about the inertial z axis (up).

    Parameters
    ----------
    yaw : array_like
        Yaw angle in rad (positive turns body x towards inertial y).

    Returns
    -------
    ndarray, shape yaw.shape + (4,)
        Scalar-first unit quaternions ``(cos(yaw/2), 0, 0, sin(yaw/2))``.
    """
    yaw = np.asarray(yaw, dtype=float)
    z = np.zeros_like(yaw)
    return np.stack([np.cos(yaw / 2), z, z, np.sin(yaw / 2)], axis=-1)


def to_scipy(q: ArrayLike) -> Array:
    """Reorder scalar-first quaternions (ours) to scalar-last (scipy ``Rotation.from_quat``).

    Parameters
    ----------
    q : array_like, shape (..., 4)
        Scalar-first quaternions ``(q0, q1, q2, q3)``.

    Returns
    -------
    ndarray, shape (..., 4)
        The same quaternions as ``(q1, q2, q3, q0)``.
    """
    return np.roll(np.asarray(q, dtype=float), -1, axis=-1)


def from_scipy(q_xyzw: ArrayLike) -> Array:
    """Reorder scalar-last quaternions (scipy ``Rotation.as_quat``) to scalar-first (ours).

    Parameters
    ----------
    q_xyzw : array_like, shape (..., 4)
        Scalar-last quaternions ``(x, y, z, w)``.

    Returns
    -------
    ndarray, shape (..., 4)
        The same quaternions as ``(w, x, y, z)``.
    """
    return np.roll(np.asarray(q_xyzw, dtype=float), 1, axis=-1)
