"""Compiled building blocks shared by the control laws (one vehicle, no allocation).

Each piece of position-loop math is written once here and called by every controller that needs
it: the position loop of every position controller (force, tilt limit, attitude from force,
thrust ``U1 = f · b3``) and the attitude error. The rigid-body math the dynamics shares with the
controllers (``R(q)``, body z, ``ω × J ω``) is in :mod:`sim_core.rigid_body`.

Position-loop parameter block (:data:`OUTER`, read by :func:`position_force` and
:func:`position_loop`): gains ``Kp`` (3x3, 1/s²), ``Kv`` (3x3, 1/s), ``Ki`` (3x3, 1/s³) in the
inertial frame, the tilt limit (rad) and switches: velocity and acceleration feed-forward and
the reference attitude's own tilt as an acceleration (the LQR family: part of ``ζ_ref``).
"""
from __future__ import annotations

import math

import numpy as np

from sim_core.compiled import allocation_free
from sim_core.layout import (R_ACCELERATION, R_POSITION, R_QUATERNION, R_VELOCITY, R_YAW, X_POSITION,
                             X_QUATERNION, X_VELOCITY, Layout, is_set)
from sim_core.rigid_body import body_z_axis
from sim_core.vehicle import GRAVITY_M_S2

OUTER = Layout(("position_gain", 9), ("velocity_gain", 9), ("tilt_max", 1), ("velocity_ff", 1),
               ("acceleration_ff", 1), ("integral_gain", 9), ("reference_tilt_ff", 1), ("attitude_only", 1))
OUTER_POSITION_GAIN = OUTER.offset("position_gain")      # 9: Kp, a = Kp (p_ref - p)
OUTER_VELOCITY_GAIN = OUTER.offset("velocity_gain")      # 9: Kv, a += Kv (v_ref - v)
OUTER_TILT_MAX = OUTER.offset("tilt_max")                # rad
OUTER_VELOCITY_FF = OUTER.offset("velocity_ff")          # 1.0: use the reference velocity in the velocity error
OUTER_ACCELERATION_FF = OUTER.offset("acceleration_ff")  # 1.0: add the reference acceleration
OUTER_INTEGRAL_GAIN = OUTER.offset("integral_gain")      # 9: Ki, a -= Ki ∫(p - p_ref) dt
OUTER_REFERENCE_TILT_FF = OUTER.offset("reference_tilt_ff")  # 1.0: add the acceleration of the reference's tilt
OUTER_ATTITUDE_ONLY = OUTER.offset("attitude_only")      # 1.0: track the reference attitude, hold only z
OUTER_LOOP_SIZE = OUTER.size
ATTITUDE_MODES = ("auto", "position", "attitude")
TAN_BOUND_MIN = 1e-3  # rad: tilt limits between these skip the tangent for forces well inside the cone (limit_tilt)
TAN_BOUND_MAX = 1.5
YAW_TRIG_SIZE = 6                        # tag, yaw, cos, sin, cos(yaw/2), sin(yaw/2)
YAW_TRIG_TAG = 1.6180339887498949e-3     # marks slots yaw_trig wrote (uninitialised scratch does not hold it)
LAW_SCRATCH_SIZE = 48
"""Floats of working space a law may lay out for itself (the largest need: geometric's 48)."""
# The scratch every law gets (allocated once per member by the loops): the law's own working space,
# then the heading's cos, sin and half-angle cos, sin, kept by yaw_trig for the next call with the
# same heading (a value that outlives one call: the loops mark it absent at the start).
SCRATCH = Layout(("law", LAW_SCRATCH_SIZE), ("yaw_trig", YAW_TRIG_SIZE))
SCRATCH_YAW_TRIG = SCRATCH.offset("yaw_trig")
SCRATCH_SIZE = SCRATCH.size


def law_scratch(law: str, *fields: tuple[str, int]) -> Layout:
    """The named working space of a law, in the first :data:`LAW_SCRATCH_SIZE` floats of its scratch.

    Parameters
    ----------
    law : str
        Whose layout it is (for the error message).
    *fields : tuple of (str, int)
        ``(name, size)`` of each piece, as :class:`~sim_core.layout.Layout` takes them.

    Returns
    -------
    Layout

    Raises
    ------
    ValueError
        At import, when the pieces need more than :data:`LAW_SCRATCH_SIZE` floats.
    """
    layout = Layout(*fields)
    if layout.size > LAW_SCRATCH_SIZE:
        raise ValueError(f"{law}: its scratch needs {layout.size} floats, more than LAW_SCRATCH_SIZE = {LAW_SCRATCH_SIZE}")
    return layout


def attitude_only(mode: str, reference_type: str) -> bool:
    """Whether a position controller runs attitude-only.

    The attitude reference is then the reference's quaternion and only the height is held, so an
    attitude step is tracked as the paper's Fig. 5 shows.

    Parameters
    ----------
    mode : {"auto", "position", "attitude"}
        The controller's ``attitude_mode``.
    reference_type : str
        The reference's ``type`` (:attr:`sim_core.controllers.base.DesignContext.reference_type`).

    Returns
    -------
    bool
        True for ``"attitude"``, and for ``"auto"`` on an ``attitude_step`` reference.
    """
    if mode == "attitude":
        return True
    return mode == "auto" and reference_type == "attitude_step"


def outer_loop_block(position_gain_1_s2: np.ndarray, velocity_gain_1_s: np.ndarray, tilt_max_rad: float,
                     velocity_feedforward: bool, acceleration_feedforward: bool,
                     integral_gain_1_s3: np.ndarray | None = None, reference_tilt_feedforward: bool = True,
                     attitude_only: bool = False) -> np.ndarray:
    """The :data:`OUTER` block of a position loop.

    Parameters
    ----------
    position_gain_1_s2, velocity_gain_1_s : array_like, shape (3,) or (3, 3)
        Diagonal (per axis) or full inertial gains.
    tilt_max_rad : float
    velocity_feedforward, acceleration_feedforward : bool
    integral_gain_1_s3 : array_like (3, 3), optional
        Gains on the position-error integrals (zero without integral action).
    reference_tilt_feedforward : bool
        Add ``g (b_x, b_y) / b_z`` of the reference attitude (the LQR family's ``ζ_ref``).
    attitude_only : bool
        Attitude-only mode (:func:`attitude_only`).

    Returns
    -------
    ndarray, shape (OUTER_LOOP_SIZE,)
    """
    def full(g):
        g = np.asarray(g, dtype=float)
        return np.diag(g) if g.ndim == 1 else g

    return OUTER.pack(position_gain=full(position_gain_1_s2), velocity_gain=full(velocity_gain_1_s),
                      tilt_max=tilt_max_rad, velocity_ff=velocity_feedforward,
                      acceleration_ff=acceleration_feedforward,
                      integral_gain=np.zeros((3, 3)) if integral_gain_1_s3 is None else integral_gain_1_s3,
                      reference_tilt_ff=reference_tilt_feedforward, attitude_only=attitude_only)


@allocation_free
def limit_tilt(f, tilt_max_rad):
    """Shorten the horizontal part of ``f`` so that its angle from +z is at most ``tilt_max_rad``.

    A force pointing down (free fall commanded) is lifted to a small upward one: a quadrotor
    cannot push downwards. Returns 1 if ``f`` was changed.

    Parameters
    ----------
    f : ndarray, shape (3,)
        Force, changed in place.
    tilt_max_rad : float
        Tilt limit (rad).

    Returns
    -------
    int
        1 if ``f`` was changed.
    """
    changed = 0
    if f[2] < 1e-9:
        f[2] = 1e-9
        changed = 1
    h = math.sqrt(f[0] * f[0] + f[1] * f[1])
    # tan t >= t on [0, π/2): a force within the cone of slope t (h <= f_z t, rounded) is within the
    # limit f_z tan t (rounded; rounding is monotonic) and needs no tangent. On [TAN_BOUND_MIN,
    # TAN_BOUND_MAX] tan t - t >= t³/3 is far above the library tangent's error (< 1 ulp), so the
    # computed tangent is >= t too; NaNs fail the test and take the full path. Same results.
    if TAN_BOUND_MIN <= tilt_max_rad <= TAN_BOUND_MAX and h <= f[2] * tilt_max_rad:
        return changed
    h_max = f[2] * math.tan(tilt_max_rad)
    if h > h_max:
        scale = h_max / h
        f[0] *= scale
        f[1] *= scale
        changed = 1
    return changed


@allocation_free
def yaw_trig(yaw, cache):
    """``cos(yaw), sin(yaw), cos(yaw/2), sin(yaw/2)``, from ``cache`` (:data:`YAW_TRIG_SIZE` floats) when it
    holds them for this very ``yaw`` (same value and sign; a NaN never matches), else computed and kept there.

    A reference's heading changes seldom (a Monte Carlo block's lanes share one, a hover keeps one),
    so most control steps skip four library calls; the values are those the same calls gave.

    Parameters
    ----------
    yaw : float
        Heading (rad).
    cache : ndarray, shape (YAW_TRIG_SIZE,)
        Kept values, updated.

    Returns
    -------
    tuple of float
        ``cos(yaw), sin(yaw), cos(yaw/2), sin(yaw/2)``.
    """
    if (cache[0] == YAW_TRIG_TAG and cache[1] == yaw
            and (yaw != 0.0 or math.copysign(1.0, yaw) == math.copysign(1.0, cache[1]))):
        return cache[2], cache[3], cache[4], cache[5]
    c = math.cos(yaw)
    s = math.sin(yaw)
    y0 = math.cos(0.5 * yaw)
    y3 = math.sin(0.5 * yaw)
    cache[0] = YAW_TRIG_TAG
    cache[1] = yaw
    cache[2] = c
    cache[3] = s
    cache[4] = y0
    cache[5] = y3
    return c, s, y0, y3


@allocation_free
def attitude_from_force(f, yaw, q_out, trig=None):
    """Attitude whose body +z is along ``f`` and whose heading is ``yaw``: ``q = q_yaw ⊗ q_tilt``.

    ``trig``: optional :func:`yaw_trig` cache (the heading's sines and cosines are kept there).

    Parameters
    ----------
    f : ndarray, shape (3,)
        Force (N, inertial).
    yaw : float
        Heading (rad).
    q_out : ndarray, shape (4,)
        Output attitude.
    trig : ndarray, shape (YAW_TRIG_SIZE,), optional
        :func:`yaw_trig` cache.
    """
    if trig is None:
        c = math.cos(yaw)
        s = math.sin(yaw)
        y0 = math.cos(0.5 * yaw)
        y3 = math.sin(0.5 * yaw)
    else:
        c, s, y0, y3 = yaw_trig(yaw, trig)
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
    # (y0, 0, 0, y3) ⊗ (t0, t1, t2, 0)
    q_out[0] = y0 * t0
    q_out[1] = y0 * t1 - y3 * t2
    q_out[2] = y0 * t2 + y3 * t1
    q_out[3] = y3 * t0


@allocation_free
def attitude_error(q, q_ref, e_out):
    """Vector part of ``q_ref* ⊗ q``, sign chosen for the shorter rotation (≈ half the rotation vector).

    Parameters
    ----------
    q, q_ref : ndarray, shape (4,)
        Attitude and reference attitude (scalar first).
    e_out : ndarray, shape (3,)
        Output: the error's vector part.

    Returns
    -------
    float
        The error's scalar part (non-negative).
    """
    w = q_ref[0] * q[0] + q_ref[1] * q[1] + q_ref[2] * q[2] + q_ref[3] * q[3]
    ex = q_ref[0] * q[1] - q_ref[1] * q[0] - q_ref[2] * q[3] + q_ref[3] * q[2]
    ey = q_ref[0] * q[2] + q_ref[1] * q[3] - q_ref[2] * q[0] - q_ref[3] * q[1]
    ez = q_ref[0] * q[3] - q_ref[1] * q[2] + q_ref[2] * q[1] - q_ref[3] * q[0]
    sign = 1.0 if w >= 0.0 else -1.0
    e_out[0] = sign * ex
    e_out[1] = sign * ey
    e_out[2] = sign * ez
    return sign * w


@allocation_free
def height_force(x, ref, mass, outer, integral_z, use_v, use_a, f):
    """Attitude-only mode: a force along the reference attitude's body z whose vertical part holds the height.

    ``f_z = m (Kp_zz e_z + Kv_zz e_vz - Ki_zz ξz [+ a_ref,z] + g)`` and ``f = f_z b3_ref / b3_ref,z``;
    horizontal position is not held. Returns 0 (no tilt limit: the reference sets the attitude).

    Parameters
    ----------
    x : ndarray, shape (17,)
        State.
    ref : ndarray, shape (15,)
        Reference sample.
    mass : float
        Nominal mass (kg).
    outer : ndarray, shape (OUTER_LOOP_SIZE,)
        Position-loop block.
    integral_z : float
        Height-error integral (m·s).
    use_v, use_a : bool
        Velocity and acceleration feed-forward.
    f : ndarray, shape (3,)
        Output force (N, inertial).

    Returns
    -------
    int
        0.
    """
    k = 3 * 2 + 2   # the z-z entry of the 3x3 gains
    a = (outer[OUTER_POSITION_GAIN + k] * (ref[R_POSITION + 2] - x[X_POSITION + 2])
         + outer[OUTER_VELOCITY_GAIN + k] * ((ref[R_VELOCITY + 2] if use_v else 0.0) - x[X_VELOCITY + 2])
         - outer[OUTER_INTEGRAL_GAIN + k] * integral_z)
    if use_a:
        a += ref[R_ACCELERATION + 2]
    f_z = mass * (a + GRAVITY_M_S2)
    r = R_QUATERNION
    bx, by, bz = body_z_axis(ref[r], ref[r + 1], ref[r + 2], ref[r + 3])
    if bz > 1e-6:
        f[0] = f_z * bx / bz
        f[1] = f_z * by / bz
        f[2] = f_z
    else:
        f[0] = 0.0
        f[1] = 0.0
        f[2] = f_z
    return 0


@allocation_free
def position_force(x, ref, mass, outer, integral_x, integral_y, integral_z, f):
    """The force the position loop asks for (N, inertial) into ``f``, tilt limited.

    ``f = m (Kp e_p + Kv e_v - Ki ξ [+ a_ref] [+ g b_xy/b_z of q_ref] + g e3)``, with
    ``e_p = p_ref - p``, ``e_v = v_ref - v`` (``v_ref`` only with velocity feed-forward) and
    ``ξ`` the integrals of ``p - p_ref``; then limited to ``outer[OUTER_TILT_MAX]`` from vertical
    (:func:`limit_tilt`). Returns 1 if the limit changed ``f``.

    Parameters
    ----------
    x : ndarray, shape (17,)
        State.
    ref : ndarray, shape (15,)
        Reference sample.
    mass : float
        Nominal mass (kg).
    outer : ndarray, shape (OUTER_LOOP_SIZE,)
        Position-loop block.
    integral_x, integral_y, integral_z : float
        Integrals of ``p - p_ref`` (m·s).
    f : ndarray, shape (3,)
        Output force (N, inertial).

    Returns
    -------
    int
        1 if the tilt limit changed ``f``.
    """
    use_v = is_set(outer[OUTER_VELOCITY_FF])
    use_a = is_set(outer[OUTER_ACCELERATION_FF])
    if is_set(outer[OUTER_ATTITUDE_ONLY]):
        return height_force(x, ref, mass, outer, integral_z, use_v, use_a, f)
    ep0 = ref[R_POSITION] - x[X_POSITION]
    ep1 = ref[R_POSITION + 1] - x[X_POSITION + 1]
    ep2 = ref[R_POSITION + 2] - x[X_POSITION + 2]
    ev0 = (ref[R_VELOCITY] if use_v else 0.0) - x[X_VELOCITY]
    ev1 = (ref[R_VELOCITY + 1] if use_v else 0.0) - x[X_VELOCITY + 1]
    ev2 = (ref[R_VELOCITY + 2] if use_v else 0.0) - x[X_VELOCITY + 2]
    for i in range(3):
        kp = OUTER_POSITION_GAIN + 3 * i
        kv = OUTER_VELOCITY_GAIN + 3 * i
        ki = OUTER_INTEGRAL_GAIN + 3 * i
        a = (outer[kp] * ep0 + outer[kp + 1] * ep1 + outer[kp + 2] * ep2
             + outer[kv] * ev0 + outer[kv + 1] * ev1 + outer[kv + 2] * ev2
             - outer[ki] * integral_x - outer[ki + 1] * integral_y - outer[ki + 2] * integral_z)
        if use_a:
            a += ref[R_ACCELERATION + i]
        f[i] = a
    if is_set(outer[OUTER_REFERENCE_TILT_FF]):
        # The reference attitude's own tilt (zero for a pure-yaw reference): the horizontal
        # acceleration that tilt gives at hover thrust, part of ζ_ref in the paper's law.
        r = R_QUATERNION
        bx, by, bz = body_z_axis(ref[r], ref[r + 1], ref[r + 2], ref[r + 3])
        if bz > 1e-6:
            f[0] += GRAVITY_M_S2 * bx / bz
            f[1] += GRAVITY_M_S2 * by / bz
    for i in range(3):
        f[i] *= mass
    f[2] += mass * GRAVITY_M_S2
    return limit_tilt(f, outer[OUTER_TILT_MAX])


@allocation_free
def thrust_along_body_z(f, x):
    """``U1 = f · b3`` (N): the part of the force ``f`` the rotors of attitude ``x[q]`` can give.

    Parameters
    ----------
    f : ndarray, shape (3,)
        Force (N, inertial).
    x : ndarray, shape (17,)
        State (its attitude).

    Returns
    -------
    float
        ``U1`` (N).
    """
    q = X_QUATERNION
    b3x, b3y, b3z = body_z_axis(x[q], x[q + 1], x[q + 2], x[q + 3])
    return f[0] * b3x + f[1] * b3y + f[2] * b3z


@allocation_free
def position_loop(x, ref, mass, outer, integral_x, integral_y, integral_z, q_des, f, trig=None):
    """Position loop shared by the position controllers: thrust and attitude reference.

    Parameters
    ----------
    x : (≥13,) state ``[p, v, q, ω, …]``.
    ref : (15,) reference sample (:data:`sim_core.layout.REFERENCE`).
    mass : nominal mass (kg): gravity feed-forward and force scale.
    outer : (OUTER_LOOP_SIZE,) block (:func:`outer_loop_block`).
    integral_x, integral_y, integral_z : integrals of the position error ``p - p_ref`` (m·s);
        pass zeros without integral action.
    q_des : (4,) output: attitude reference, heading ``ref[R_YAW]``, tilt within the limit (in
        attitude-only mode the reference's quaternion).
    f : (3,) scratch: the force (N, inertial) of :func:`position_force`, left in it.
    trig : (YAW_TRIG_SIZE,) optional scratch: the :func:`yaw_trig` cache of the heading's sines and cosines.

    Returns
    -------
    thrust : float
        ``U1 = f · b3`` (N), unclipped.
    tilt_limited : int
        1 if the tilt limit (or the no-push-down rule) shortened the force.
    """
    limited = position_force(x, ref, mass, outer, integral_x, integral_y, integral_z, f)
    if is_set(outer[OUTER_ATTITUDE_ONLY]):
        for i in range(4):
            q_des[i] = ref[R_QUATERNION + i]
    else:
        attitude_from_force(f, ref[R_YAW], q_des, trig)
    return thrust_along_body_z(f, x), limited
