"""Reference vector layout shared by every trajectory and controller.

A reference sample is a float64 vector of ``REFERENCE_SIZE`` entries:
``[p(3) m, v(3) m/s, a(3) m/s², yaw rad, yaw rate rad/s, q_ref(4)]``; ``q_ref`` is the
attitude reference (scalar first), the pure yaw rotation unless the trajectory prescribes one.
"""
from __future__ import annotations

import numpy as np

from sim_core import quaternion

REF_POSITION = slice(0, 3)
REF_VELOCITY = slice(3, 6)
REF_ACCELERATION = slice(6, 9)
REF_YAW = 9
REF_YAW_RATE = 10
REF_QUATERNION = slice(11, 15)
REFERENCE_SIZE = 15


def pack_reference(t: np.ndarray, position, velocity=None, acceleration=None, yaw=None, yaw_rate=None,
                   attitude=None) -> np.ndarray:
    """Assemble reference samples from per-quantity arrays broadcast over the times ``t``.

    Parameters
    ----------
    t : ndarray, shape (S,)
        Sample times, s (only their number is used).
    position : array_like, shape (3,) or (S, 3)
        Reference position, inertial, m.
    velocity : array_like, shape (3,) or (S, 3), optional
        Reference velocity, inertial, m/s (default zero).
    acceleration : array_like, shape (3,) or (S, 3), optional
        Reference acceleration, inertial, m/s² (default zero).
    yaw : array_like, shape () or (S,), optional
        Heading, rad (default zero).
    yaw_rate : array_like, shape () or (S,), optional
        Heading rate, rad/s (default zero).
    attitude : array_like, shape (4,) or (S, 4), optional
        Attitude reference, scalar first, body -> inertial (default: the pure yaw rotation of
        ``yaw``).

    Returns
    -------
    ndarray, shape (S, 15)
        Rows ``[p, v, a, yaw, yaw_rate, q_ref]`` in the layout of this module.
    """
    t = np.asarray(t, dtype=float)
    s = t.shape[0]
    out = np.zeros((s, REFERENCE_SIZE))
    out[:, REF_POSITION] = np.broadcast_to(position, (s, 3))
    if velocity is not None:
        out[:, REF_VELOCITY] = np.broadcast_to(velocity, (s, 3))
    if acceleration is not None:
        out[:, REF_ACCELERATION] = np.broadcast_to(acceleration, (s, 3))
    yaw_values = np.zeros(s) if yaw is None else np.broadcast_to(np.asarray(yaw, dtype=float), (s,))
    out[:, REF_YAW] = yaw_values
    if yaw_rate is not None:
        out[:, REF_YAW_RATE] = np.broadcast_to(yaw_rate, (s,))
    if attitude is None:
        out[:, REF_QUATERNION] = quaternion.from_yaw(yaw_values)
    else:
        out[:, REF_QUATERNION] = np.broadcast_to(attitude, (s, 4))
    return out
