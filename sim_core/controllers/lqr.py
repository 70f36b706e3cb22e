"""LQR about hover with Bryson's rule (paper §3, docs/DESIGN.md §9.3), and the compiled cascade it runs as.

Design (once per controller, at ``build``)
------------------------------------------
1. Linearise the nominal vehicle about hover at the reference's initial heading
   (:func:`sim_core.linearize.hover_linearization`, relative attitude reading, ζ in the paper's
   order ``(q1, P, q2, Q, q3, R, x, U, y, V, z, W)``).
2. Refuse the design unless ``rank [B AB … A^{n-1}B] = n`` (python-control ``ctrb``).
3. Weights by Bryson's rule (:mod:`sim_core.controllers.bryson`), gains ``K`` from the continuous
   Riccati equation (python-control ``lqr``): ``δU = -K (ζ - ζ_ref)``. With a motor lag on the
   nominal vehicle, the R of the thrust and that of the torques are raised by 4x, each no more
   often than it must, until the loop closed through the lag is damped
   (:func:`motor_lag_raises`: :func:`motor_lag_damping` >= :data:`MOTOR_LAG_MIN_DAMPING`).

Law (compiled)
--------------
The paper's law ``U = (m g, 0, 0, 0) - K (ζ - ζ_ref)`` is run as an exactly equivalent three-level
cascade, because the limits of paper §5 act on the levels in between:

- **position loop** (:func:`position_loop`): the columns of ``K`` on position and velocity become
  the acceleration ``a = Kp (p_ref - p) + Kv (v_ref - v)`` (gains ``Kp, Kv`` derived from ``K``,
  in the inertial frame), plus the acceleration the reference's own tilt would give. The force
  ``m (a + g e3)`` (nominal mass: gravity feed-forward) is limited to ``tilt_max_deg`` and turned
  into the attitude reference (heading: the reference yaw) and the thrust ``U1 = f · b3``;
- **attitude loop**: the rate reference ``ω_ref = -Kω⁻¹ Kq e`` with ``e`` the vector part of
  ``q_ref* ⊗ q``, clipped to ``body_rate_max_rad_s``;
- **rate loop**: ``(U2, U3, U4) = -Kω (ω - ω_ref)``.

Unclipped and near hover the cascade reproduces ``-K ζ`` to first order (tested); it only differs
where a limit acts. ``U`` is then clipped to :func:`sim_core.controllers.bryson.effective_input_limits`
(per input the tighter of the paper's limits and the vehicle's).

Feed-forward of the reference velocity and acceleration (``velocity_feedforward``,
``acceleration_feedforward``) is off by default: the paper's LQR regulates to the reference
*position* only, which is what gives it its phase lag on moving references.

The position loop is the reusable part: it lives in :mod:`sim_core.controllers.common`
(:func:`~sim_core.controllers.common.position_loop`, shared with the PD, fuzzy and geometric
controllers); :func:`position_loop_parameters` fills its block from an LQR design.
"""
from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from sim_core.compiled import allocation_free
from sim_core.controllers.base import (DEFAULT_CONTEXT, INPUT_LIMITS_SIZE, Controller, DesignContext, clip_inputs,
                                       input_limits_info)
from sim_core.controllers.bryson import (bryson_weights, default_u_max, default_zeta_max,
                                         effective_input_limits, merge_overrides)
from sim_core.controllers.common import (OUTER_ACCELERATION_FF, OUTER_ATTITUDE_ONLY, OUTER_INTEGRAL_GAIN,  # noqa: F401
                                         OUTER_LOOP_SIZE, OUTER_POSITION_GAIN, OUTER_REFERENCE_TILT_FF, OUTER_TILT_MAX,
                                         OUTER_VELOCITY_FF, OUTER_VELOCITY_GAIN, SCRATCH_YAW_TRIG, YAW_TRIG_SIZE,
                                         attitude_error, attitude_only, law_scratch, outer_loop_block, position_loop)
from sim_core.errors import ParameterError
from sim_core.firmware import templates
from sim_core.controllers.firmware_adapter import FirmwareAdapter, c_array, layout_defines, outer_constants
from sim_core.linearize import (INPUT_ORDER, STATE_ORDER, ZETA_POSITION, ZETA_QUATERNION, ZETA_RATES,
                                ZETA_VELOCITY, hover_linearization)
from sim_core.layout import R_YAW_RATE, X_BODY_RATE, X_QUATERNION, Layout, is_set
from sim_core.tuning.space import INPUT_MAXIMA, bryson_states
from sim_core.vehicle import GRAVITY_M_S2, V_MASS, VehicleParameters

KIND = 2
SEARCH_SPACE = bryson_states() + INPUT_MAXIMA
"""What ``quadsat tune`` may vary: the Bryson maxima of the states (in groups) and of the inputs."""

# --- parameter layout of the compiled laws --------------------------------------------------------
# Position loop block: sim_core.controllers.common.OUTER (OUTER_* offsets), read by position_loop.
# Attitude and rate loop block, read by attitude_rate_loop:
INNER = Layout(("rate_from_attitude", 9),      # Mq = Kω⁻¹ Kq (1/s per unit quaternion vector part)
               ("rate_gain", 9),               # Kω (N·m·s)
               ("rate_max", 1),                # body-rate limit (rad/s)
               ("rate_from_yaw_integral", 3))  # Kω⁻¹ K_ξψ, rate offset per unit yaw-error integral
INNER_RATE_FROM_ATTITUDE = INNER.offset("rate_from_attitude")
INNER_RATE_GAIN = INNER.offset("rate_gain")
INNER_RATE_MAX = INNER.offset("rate_max")
INNER_RATE_FROM_YAW_INTEGRAL = INNER.offset("rate_from_yaw_integral")
INNER_LOOP_SIZE = INNER.size
# Whole LQR vector: [outer | inner | U limits (5) | yaw-rate feed-forward flag].
LQR_PARAMETERS = Layout(("outer", OUTER_LOOP_SIZE), ("inner", INNER_LOOP_SIZE), ("limits", INPUT_LIMITS_SIZE),
                        ("yaw_rate_ff", 1))
P_OUTER = LQR_PARAMETERS.offset("outer")
P_INNER = LQR_PARAMETERS.offset("inner")
P_LIMITS = LQR_PARAMETERS.offset("limits")
P_YAW_RATE_FF = LQR_PARAMETERS.offset("yaw_rate_ff")
LQR_PARAMETER_SIZE = LQR_PARAMETERS.size
# Working space of the law: the attitude reference, the position loop's force, the attitude error.
SCRATCH = law_scratch("lqr", ("q_des", 4), ("force", 3), ("attitude_error", 3))
S_Q_DES = SCRATCH.offset("q_des")
S_FORCE = SCRATCH.offset("force")
S_ATTITUDE_ERROR = SCRATCH.offset("attitude_error")


# --- settings ---------------------------------------------------------------------------------------
class PositionControllerSettings(BaseModel):
    """Settings every position controller built on the LQR design shares."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    tilt_max_deg: float = Field(30.0, ge=0.1, lt=90, description="Tilt limit of the attitude reference (deg); paper: 30.")
    body_rate_max_rad_s: float = Field(math.pi, ge=1e-3, le=100, description="Body-rate limit of the rate reference (rad/s); paper: π.")
    velocity_feedforward: bool = Field(False, description="Regulate v - v_ref instead of v (off: the paper).")
    acceleration_feedforward: bool = Field(False, description="Add the reference acceleration (off: the paper).")
    attitude_mode: Literal["auto", "position", "attitude"] = Field(
        "auto", description="attitude: track the reference quaternion and hold only the height (the paper's "
                            "attitude step); position: the position loop sets the attitude; auto: attitude on "
                            "attitude_step references.")
    zeta_max: dict[str, float] | None = Field(
        None, description=f"Bryson ζmax overrides by state name {list(STATE_ORDER)}; defaults: "
                          "q: sin(tilt_max/2), rates: body_rate_max_rad_s, position 1 m, velocity 1 m/s.")
    u_max: dict[str, float] | None = Field(
        None, description="Bryson Umax overrides by input name U1..U4 (N, N·m); defaults: the clipping limits.")

    def resolved_zeta_max(self) -> dict[str, float]:
        """ζmax by state name, defaults merged with the overrides."""
        return merge_overrides(default_zeta_max(self.tilt_max_deg, self.body_rate_max_rad_s), self.zeta_max,
                               "controller.zeta_max")

    def resolved_u_max(self, nominal: VehicleParameters) -> dict[str, float]:
        """Umax by input name, defaults merged with the overrides.

        Parameters
        ----------
        nominal : VehicleParameters

        Returns
        -------
        dict of str to float
            Umax by input name (N, N·m).
        """
        return merge_overrides(default_u_max(nominal), self.u_max, "controller.u_max")


class LqrSettings(PositionControllerSettings):
    """LQR about hover, weights by Bryson's rule (paper §3)."""

    type: Literal["lqr"] = "lqr"

    def build(self, nominal: VehicleParameters, context: DesignContext = DEFAULT_CONTEXT) -> Controller:
        """The controller for ``nominal``: Bryson weights, Riccati gains, their cascade.

        Parameters
        ----------
        nominal : VehicleParameters
            The vehicle the design linearises.
        context : DesignContext
            The reference's heading at t = 0 (the linearisation's) and its type (``attitude_mode="auto"``).

        Returns
        -------
        Controller

        Raises
        ------
        ParameterError
            An uncontrollable linearisation or a bad weight override.
        """
        params, design, cascade = cascade_parameters(self, nominal, context, LQR_PARAMETER_SIZE)
        return Controller(KIND, nominal, params, info=design_info(design, cascade, self, nominal), name="lqr")


def cascade_parameters(settings: PositionControllerSettings, nominal: VehicleParameters, context: DesignContext,
                       size: int) -> tuple[np.ndarray, LqrDesign, Any]:
    """Design about the reference's initial yaw and fill the cascade's part of a parameter vector.

    Parameters
    ----------
    settings : PositionControllerSettings
        The LQR family's settings.
    nominal : VehicleParameters
        The vehicle the design linearises.
    context : DesignContext
        Heading at t = 0 and reference type.
    size : int
        Length of the parameter vector.

    Returns
    -------
    params : ndarray, shape (size,)
        Outer loop, inner loop, input limits and the yaw-rate feed-forward switch filled in; the
        rest (e.g. integral LQR's axes) zero for the caller.
    design : LqrDesign
    cascade : the cascade gains derived from the design's K
    """
    design = design_lqr(nominal, settings, context.initial_yaw_rad)
    cascade = cascade_gains(design)
    params = np.zeros(size)
    params[P_OUTER:P_OUTER + OUTER_LOOP_SIZE] = position_loop_parameters(design, settings, cascade)
    params[P_OUTER + OUTER_ATTITUDE_ONLY] = float(attitude_only(settings.attitude_mode, context.reference_type))
    params[P_INNER:P_INNER + INNER_LOOP_SIZE] = attitude_loop_parameters(cascade, settings)
    params[P_LIMITS:P_LIMITS + INPUT_LIMITS_SIZE] = effective_input_limits(nominal)
    params[P_YAW_RATE_FF] = float(settings.velocity_feedforward)
    return params, design, cascade


# --- design -----------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class LqrDesign:
    """An LQR design about hover.

    Attributes
    ----------
    A, B : ndarray
        Linear model (augmented with the integral states for integral LQR).
    Q, R : ndarray
        Bryson weights.
    K : ndarray, shape (4, n)
        Gains, ``δU = -K (ζ - ζ_ref)``.
    closed_loop_eigenvalues : ndarray of complex, shape (n,)
        Eigenvalues of ``A - B K``.
    controllability_rank : int
        Rank of ``[B AB … A^{n-1}B]``.
    state_order, input_order : tuple of str
    yaw_rad : float
        Heading of the hover point linearised about.
    hover_thrust_n : float
        Nominal ``m g`` (the gravity feed-forward).
    zeta_max, u_max : dict
        The Bryson limits used.
    integral_axes : tuple of str
        Integrated errors (empty for plain LQR), in the order of the integral states.
    motor_lag_raises : tuple of int
        How often the R of each of :data:`MOTOR_LAG_INPUT_GROUPS` (thrust, torques) was raised by
        4x for the motor lag (``(0, 0)`` without one).
    motor_lag_damping_ratio : float or None
        :func:`motor_lag_damping` of ``K`` (None without a motor lag).
    """

    A: np.ndarray
    B: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    K: np.ndarray
    closed_loop_eigenvalues: np.ndarray
    controllability_rank: int
    state_order: tuple[str, ...]
    input_order: tuple[str, ...]
    yaw_rad: float
    hover_thrust_n: float
    zeta_max: dict[str, float]
    u_max: dict[str, float]
    integral_axes: tuple[str, ...] = ()
    motor_lag_raises: tuple[int, ...] = (0, 0)
    motor_lag_damping_ratio: float | None = None


def controllability_rank(A: np.ndarray, B: np.ndarray) -> int:
    """Rank of the controllability matrix ``[B AB … A^{n-1}B]`` (python-control ``ctrb``).

    Parameters
    ----------
    A, B : ndarray
        The linear model.

    Returns
    -------
    int
        Rank of ``[B AB … A^{n-1}B]``.
    """
    import control  # lazy: python-control takes ~2 s to import and only LQR design needs it

    return int(np.linalg.matrix_rank(control.ctrb(A, B)))


def lqr_gain(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray,
             state_order: tuple[str, ...] | None = None) -> tuple[np.ndarray, np.ndarray, int]:
    """Continuous-time LQR gain after a controllability check.

    Parameters
    ----------
    A, B, Q, R : ndarray
        ``ẋ = A x + B u``, cost ``∫ xᵀQx + uᵀRu dt``.
    state_order : tuple of str, optional
        State names, used to say which states cannot be controlled.

    Returns
    -------
    K : ndarray, shape (m, n)
        ``u = -K x``.
    closed_loop_eigenvalues : ndarray, shape (n,)
    rank : int

    Raises
    ------
    ParameterError
        If ``(A, B)`` is not controllable.
    """
    import control  # lazy: python-control takes ~2 s to import and only LQR design needs it

    n = A.shape[0]
    rank = controllability_rank(A, B)
    if rank < n:
        # The uncontrollable directions: the left null space of the controllability matrix.
        u, _, _ = np.linalg.svd(control.ctrb(A, B))
        directions = u[:, rank:]
        names = state_order or tuple(f"x{i}" for i in range(n))
        weight = np.sum(directions**2, axis=1)
        involved = [names[i] for i in np.argsort(-weight) if weight[i] > 1e-6]
        raise ParameterError("controller", f"the linearised model is not controllable (rank {rank} of {n}); "
                                           f"uncontrollable directions involve {involved}: no LQR design exists")
    K, eigenvalues = _riccati_gain(A, B, Q, R)
    return K, eigenvalues, rank


def _riccati_gain(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """python-control's ``lqr`` gain and closed-loop eigenvalues, failures as a ParameterError."""
    import control  # lazy: python-control takes ~2 s to import and only LQR design needs it

    try:
        K, _, eigenvalues = control.lqr(A, B, Q, R)
    except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:  # python-control's own errors are ValueErrors
        raise ParameterError("controller", f"the Riccati equation has no usable solution for these weights ({exc})") from None
    if not np.all(np.isfinite(K)):
        raise ParameterError("controller", "the LQR gains are not finite for these weights")
    return np.asarray(K, dtype=float), np.asarray(eigenvalues, dtype=complex)


INTEGRAL_AXES = ("x", "y", "z", "yaw")
MOTOR_LAG_MIN_DAMPING = 0.2   # least damping ratio of the closed loop with the motor lag
MOTOR_LAG_MAX_RAISES = 8      # each group's R is raised by 4x at most this often (4⁸ = 65536)
MOTOR_LAG_RAISE = 4.0         # factor of one raise
MOTOR_LAG_INPUT_GROUPS = (("U1",), ("U2", "U3", "U4"))
"""Inputs whose R is raised together for the motor lag: the thrust (the height loop) and the torques
(the attitude loops, and through them the horizontal position)."""


def motor_lag_damping(A: np.ndarray, B: np.ndarray, K: np.ndarray, motor_time_constant_s: float) -> float:
    """Least damping ratio of ``u = -K x`` on ``ẋ = A x + B u_a`` with a first-order lag ``u̇_a = (u - u_a) / τ``.

    A rotor speed lag ``Ω̇ = (Ω_cmd - Ω) / τ`` passes ``Ω²``, so U, through the same lag to first order.

    Parameters
    ----------
    A, B, K : ndarray
        The linear model and its gains (``u = -K x``).
    motor_time_constant_s : float
        ``τ`` (s), positive.

    Returns
    -------
    float
        ``min -Re λ / |λ|`` over the closed loop's non-zero eigenvalues (negative when unstable).
    """
    m = B.shape[1]
    closed = np.block([[A, B], [-K / motor_time_constant_s, -np.eye(m) / motor_time_constant_s]])
    eigenvalues = np.linalg.eigvals(closed)
    eigenvalues = eigenvalues[np.abs(eigenvalues) > 1e-9]
    return float(np.min(-eigenvalues.real / np.abs(eigenvalues)))


def integral_selector(axes: tuple[str, ...]) -> np.ndarray:
    """Rows ``C`` (k, 12) of the integrated errors: position ``x, y, z`` and yaw angle ``2 q3``.

    Parameters
    ----------
    axes : tuple of str
        Integrated axes.

    Returns
    -------
    ndarray
        ``C`` of ``ξ̇ = C ζ``, one row per axis.
    """
    rows = []
    for axis in axes:
        row = np.zeros(12)
        if axis == "yaw":
            row[ZETA_QUATERNION[2]] = 2.0  # yaw error ≈ 2 q3 of the relative attitude
        else:
            row[ZETA_POSITION["xyz".index(axis)]] = 1.0
        rows.append(row)
    return np.array(rows).reshape(len(axes), 12)


def design_lqr(nominal: VehicleParameters, settings: PositionControllerSettings, yaw_rad: float = 0.0,
               integral_axes: tuple[str, ...] | None = None) -> LqrDesign:
    """LQR (or, for settings with ``integral_axes``, integral LQR) about hover at heading ``yaw_rad``.

    Parameters
    ----------
    nominal : VehicleParameters
        The vehicle the design assumes.
    settings : LqrSettings or IntegralLqrSettings
        Bryson limits and (integral LQR) the integrated axes and their limits.
    yaw_rad : float
        Heading of the hover point (the reference's initial yaw).
    integral_axes : tuple of str, optional
        Integrated errors; by default the settings' ``integral_axes`` (none for plain LQR).

    Returns
    -------
    LqrDesign

    Raises
    ------
    ParameterError
        Bad Bryson overrides or an uncontrollable model.
    """
    lin = hover_linearization(nominal, yaw_rad, "relative")
    zeta_max = settings.resolved_zeta_max()
    u_max = settings.resolved_u_max(nominal)
    Q, R = bryson_weights(zeta_max, u_max)
    A, B = lin.A, lin.B
    axes = tuple(getattr(settings, "integral_axes", ()) or ()) if integral_axes is None else tuple(integral_axes)
    order = STATE_ORDER
    if axes:
        C = integral_selector(axes)
        k = len(axes)
        A = np.block([[lin.A, np.zeros((12, k))], [C, np.zeros((k, k))]])
        B = np.vstack([lin.B, np.zeros((k, 4))])
        integral_max = settings.resolved_integral_max(axes)
        Q = np.block([[Q, np.zeros((12, k))], [np.zeros((k, 12)), np.zeros((k, k))]])
        for j, axis in enumerate(axes):
            Q[12 + j, 12 + j] = 1.0 / integral_max[axis] ** 2
        order = STATE_ORDER + tuple(f"integral_{a}" for a in axes)
    # The model has no rotor states (sim_core.linearize); with a motor lag the gains are checked on the
    # model with the lag and made gentler where they must be (docs/DESIGN.md §9.3).
    lag = motor_lag_raises(A, B, Q, R, nominal.motor_time_constant_s, order)
    return LqrDesign(A=A, B=B, Q=Q, R=lag.R, K=lag.K, closed_loop_eigenvalues=lag.closed_loop_eigenvalues,
                     controllability_rank=lag.controllability_rank, state_order=order, input_order=INPUT_ORDER,
                     yaw_rad=float(yaw_rad), hover_thrust_n=lin.hover_thrust_n, zeta_max=zeta_max, u_max=u_max,
                     integral_axes=axes, motor_lag_raises=lag.raises, motor_lag_damping_ratio=lag.damping_ratio)


@dataclasses.dataclass(frozen=True)
class MotorLagDesign:
    """The gains :func:`motor_lag_raises` chose.

    Attributes
    ----------
    R : ndarray, shape (4, 4)
        The input weight flown: Bryson's with each group's entries times ``4^raises``.
    K : ndarray, shape (4, n)
        Its gains.
    closed_loop_eigenvalues : ndarray of complex, shape (n,)
        Eigenvalues of ``A - B K`` (without the lag).
    controllability_rank : int
    raises : tuple of int
        Raises per :data:`MOTOR_LAG_INPUT_GROUPS` (thrust, torques).
    damping_ratio : float or None
        :func:`motor_lag_damping` of ``K``; None without a motor lag.
    """

    R: np.ndarray
    K: np.ndarray
    closed_loop_eigenvalues: np.ndarray
    controllability_rank: int
    raises: tuple[int, ...]
    damping_ratio: float | None


def motor_lag_raises(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, motor_time_constant_s: float,
                     state_order: tuple[str, ...] | None = None) -> MotorLagDesign:
    """LQR gains damped through a first-order motor lag: the fewest 4x raises of the thrust's and the torques' R.

    The design is a function of its inputs alone, so the last :data:`MOTOR_LAG_DESIGNS_KEPT` are
    kept (by the inputs' values) and one asked for again is not solved again: a Crazyflie's takes
    16 Riccati solves (about 25 ms, five times its 10 s simulation) and the page flies the same
    vehicle and weights run after run. The kept arrays are read-only.

    The Riccati design has no rotor states. With ``τ_m > 0`` the loop ``u = -K x`` closed through
    ``u̇_a = (u - u_a) / τ_m`` (:func:`motor_lag_damping`) must have a least damping ratio of at least
    :data:`MOTOR_LAG_MIN_DAMPING`. The R entries of each group of :data:`MOTOR_LAG_INPUT_GROUPS`
    (thrust U1; torques U2..U4) are raised by :data:`MOTOR_LAG_RAISE` together, each group at most
    :data:`MOTOR_LAG_MAX_RAISES` times: the design is the first with the fewest raises in all that
    meets the damping (among as few, the best damped); if none does, the best damped of all.

    Raising the groups apart slows only the loop the lag needs slowed: on the Crazyflie (72 ms
    against a small inertia) it is the attitude loop, while its height loop keeps Bryson's gains.
    Raising U1 with the torques would slow the height loop fourfold and leave an integral of the
    height error (integral LQR, whose weight stays) relatively strong: a 1 m height step then
    overshoots twice as much as on the ideal vehicle (docs/DESIGN.md §9.3, §9.4).

    Parameters
    ----------
    A, B : ndarray
        The linear model (with the integral states of integral LQR), inputs in :data:`INPUT_ORDER`.
    Q, R : ndarray
        Bryson weights (R, shape (4, 4), before any raise).
    motor_time_constant_s : float
        ``τ_m`` (s); 0 for instant motors (Bryson's gains are returned).
    state_order : tuple of str, optional
        State names, for the controllability error.

    Returns
    -------
    MotorLagDesign

    Raises
    ------
    ParameterError
        If ``(A, B)`` is not controllable or a Riccati equation has no usable solution.
    """
    arrays = [np.ascontiguousarray(x, dtype=float) for x in (A, B, Q, R)]
    key = tuple((x.shape, x.tobytes()) for x in arrays)
    return _motor_lag_raises_kept(key, float(motor_time_constant_s), None if state_order is None else tuple(state_order))


MOTOR_LAG_DESIGNS_KEPT = 64
"""Designs :func:`motor_lag_raises` keeps (least recently used dropped first)."""


@functools.lru_cache(maxsize=MOTOR_LAG_DESIGNS_KEPT)
def _motor_lag_raises_kept(key: tuple, motor_time_constant_s: float, state_order: tuple[str, ...] | None
                           ) -> MotorLagDesign:
    A, B, Q, R = (np.frombuffer(data, dtype=float).reshape(shape) for shape, data in key)
    design = _motor_lag_raises(A, B, Q, R, motor_time_constant_s, state_order)
    for array in (design.R, design.K, design.closed_loop_eigenvalues):
        array.setflags(write=False)
    return design


def _motor_lag_raises(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, motor_time_constant_s: float,
                      state_order: tuple[str, ...] | None) -> MotorLagDesign:
    group_masks = [np.array([name in group for name in INPUT_ORDER]) for group in MOTOR_LAG_INPUT_GROUPS]
    _, _, rank = lqr_gain(A, B, Q, R, state_order)   # refuses an uncontrollable model once, for every raise

    def design(raises: tuple[int, ...]) -> MotorLagDesign:
        scale = np.ones(len(INPUT_ORDER))
        for mask, count in zip(group_masks, raises):
            scale[mask] *= MOTOR_LAG_RAISE ** count
        R_raised = R * np.sqrt(np.outer(scale, scale))   # a diagonal R: its entries times the scale
        K, eigenvalues = _riccati_gain(A, B, Q, R_raised)
        damping = motor_lag_damping(A, B, K, motor_time_constant_s) if motor_time_constant_s > 0.0 else None
        return MotorLagDesign(R=R_raised, K=K, closed_loop_eigenvalues=eigenvalues, controllability_rank=rank,
                              raises=tuple(raises), damping_ratio=damping)

    groups = len(MOTOR_LAG_INPUT_GROUPS)
    first = design((0,) * groups)
    if motor_time_constant_s <= 0.0 or first.damping_ratio >= MOTOR_LAG_MIN_DAMPING:
        return first
    best_of_all = first
    for total in range(1, groups * MOTOR_LAG_MAX_RAISES + 1):
        candidates = [design(raises) for raises in _raise_splits(total, groups, MOTOR_LAG_MAX_RAISES)]
        best = max(candidates, key=lambda d: d.damping_ratio)
        if best.damping_ratio >= MOTOR_LAG_MIN_DAMPING:
            return best
        if best.damping_ratio > best_of_all.damping_ratio:
            best_of_all = best
    return best_of_all


def _raise_splits(total: int, groups: int, most: int) -> list[tuple[int, ...]]:
    """Every way to share ``total`` raises among ``groups`` groups, none over ``most`` (first groups first)."""
    if groups == 1:
        return [(total,)] if total <= most else []
    out = []
    for first in range(min(total, most), -1, -1):
        out += [(first, *rest) for rest in _raise_splits(total - first, groups - 1, most)]
    return out[::-1]


# --- the cascade form of K ---------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class CascadeGains:
    """``K`` rewritten as position → attitude → rate loops (module docstring).

    Attributes
    ----------
    position_gain_1_s2, velocity_gain_1_s, integral_gain_1_s3 : ndarray (3, 3)
        Acceleration per unit position error, velocity error, position-error integral (inertial).
    rate_from_attitude_1_s : ndarray (3, 3)
        ``Mq = Kω⁻¹ Kq``.
    rate_gain_nm_s : ndarray (3, 3)
        ``Kω``.
    rate_from_yaw_integral : ndarray (3,)
        ``Kω⁻¹ K_ξψ`` (zero without a yaw integral).
    equivalent_gain : ndarray (4, n)
        The ``K`` the cascade realises near hover.
    mismatch : float
        ``max |equivalent_gain - K| / max |K|``: the couplings the cascade leaves out (thrust from
        attitude, heading from position); zero up to rounding for vehicles symmetric about z.
    """

    position_gain_1_s2: np.ndarray
    velocity_gain_1_s: np.ndarray
    integral_gain_1_s3: np.ndarray
    rate_from_attitude_1_s: np.ndarray
    rate_gain_nm_s: np.ndarray
    rate_from_yaw_integral: np.ndarray
    equivalent_gain: np.ndarray
    mismatch: float


def cascade_gains(design: LqrDesign) -> CascadeGains:
    """Rewrite the design's ``K`` as the cascade run by the compiled law.

    Parameters
    ----------
    design : LqrDesign

    Returns
    -------
    CascadeGains

    Raises
    ------
    ParameterError
        If the attitude or rate blocks of ``K`` are singular (no cascade form exists).
    """
    K = design.K
    m = design.hover_thrust_n / GRAVITY_M_S2
    g = GRAVITY_M_S2
    q_cols, w_cols = list(ZETA_QUATERNION), list(ZETA_RATES)
    torque = K[1:4]
    kq = torque[:, q_cols]
    kw = torque[:, w_cols]
    if abs(np.linalg.det(kq)) < 1e-300 or abs(np.linalg.det(kw)) < 1e-300:
        raise ParameterError("controller", "the LQR attitude or rate gains are singular: no cascade form")
    mq = np.linalg.solve(kw, kq)
    c, s = math.cos(design.yaw_rad), math.sin(design.yaw_rad)
    # Horizontal acceleration per unit relative tilt (q1, q2) at hover: a_h = g G e_h.
    tilt_to_acc = g * 2.0 * np.array([[s, c], [-c, s]])

    def acceleration_per_state(cols: list[int]) -> np.ndarray:
        """a = M s̃ of the columns ``cols`` of K (x, y, z rows)."""
        attitude_offset = -np.linalg.solve(kq, torque[:, cols])   # e_ref shift per unit state
        out = np.zeros((3, len(cols)))
        out[0:2] = tilt_to_acc @ attitude_offset[0:2]
        out[2] = -K[0, cols] / m
        return out

    kp = -acceleration_per_state(list(ZETA_POSITION))
    kv = -acceleration_per_state(list(ZETA_VELOCITY))
    ki = np.zeros((3, 3))
    rate_yaw = np.zeros(3)
    integral_cols: dict[str, int] = {}
    for j, axis in enumerate(design.integral_axes):
        integral_cols[axis] = 12 + j
    pos_int = [a for a in ("x", "y", "z") if a in integral_cols]
    if pos_int:
        m_int = acceleration_per_state([integral_cols[a] for a in pos_int])
        for j, a in enumerate(pos_int):
            ki[:, "xyz".index(a)] = -m_int[:, j]
    if "yaw" in integral_cols:
        rate_yaw = np.linalg.solve(kw, torque[:, integral_cols["yaw"]])

    # The gain the cascade realises to first order, column by column.
    equivalent = np.zeros_like(K)
    acc_to_tilt = np.linalg.inv(tilt_to_acc)

    def put(col: int, acc_gain: np.ndarray) -> None:
        # acc_gain: a = -acc_gain s̃ for this state (3,)
        equivalent[0, col] = m * acc_gain[2]
        equivalent[1:4, col] = kq[:, 0:2] @ (acc_to_tilt @ acc_gain[0:2])

    for j, col in enumerate(ZETA_POSITION):
        put(col, kp[:, j])
    for j, col in enumerate(ZETA_VELOCITY):
        put(col, kv[:, j])
    for a in pos_int:
        put(integral_cols[a], ki[:, "xyz".index(a)])
    equivalent[1:4, q_cols] = kw @ mq
    equivalent[1:4, w_cols] = kw
    if "yaw" in integral_cols:
        equivalent[1:4, integral_cols["yaw"]] = kw @ rate_yaw
    scale = float(np.max(np.abs(K))) or 1.0
    mismatch = float(np.max(np.abs(equivalent - K)) / scale)
    return CascadeGains(position_gain_1_s2=kp, velocity_gain_1_s=kv, integral_gain_1_s3=ki,
                        rate_from_attitude_1_s=mq, rate_gain_nm_s=kw, rate_from_yaw_integral=rate_yaw,
                        equivalent_gain=equivalent, mismatch=mismatch)


def position_loop_parameters(design: LqrDesign, settings: PositionControllerSettings,
                             cascade: CascadeGains | None = None) -> np.ndarray:
    """The ``OUTER_LOOP_SIZE`` block :func:`position_loop` reads, from an LQR design and settings

    Parameters
    ----------
    design : LqrDesign
    settings : PositionControllerSettings
    cascade : CascadeGains

    Returns
    -------
    ndarray, shape (OUTER_LOOP_SIZE,)
        :data:`~sim_core.controllers.common.OUTER` block.
    """
    cascade = cascade or cascade_gains(design)
    return outer_loop_block(cascade.position_gain_1_s2, cascade.velocity_gain_1_s, math.radians(settings.tilt_max_deg),
                            settings.velocity_feedforward, settings.acceleration_feedforward,
                            cascade.integral_gain_1_s3, reference_tilt_feedforward=True)


def attitude_loop_parameters(cascade: CascadeGains, settings: PositionControllerSettings) -> np.ndarray:
    """The ``INNER_LOOP_SIZE`` block :func:`attitude_rate_loop` reads.

    Parameters
    ----------
    cascade : CascadeGains
    settings : PositionControllerSettings

    Returns
    -------
    ndarray, shape (INNER_LOOP_SIZE,)
        :data:`INNER` block.
    """
    return INNER.pack(rate_from_attitude=cascade.rate_from_attitude_1_s, rate_gain=cascade.rate_gain_nm_s,
                      rate_max=settings.body_rate_max_rad_s, rate_from_yaw_integral=cascade.rate_from_yaw_integral)


def _pairs(values: np.ndarray) -> list[list[float]]:
    return [[float(v.real), float(v.imag)] for v in values]


def design_info(design: LqrDesign, cascade: CascadeGains, settings: BaseModel,
                nominal: VehicleParameters) -> dict[str, Any]:
    """JSON-ready design facts for ``Controller.info``.

    Parameters
    ----------
    design : LqrDesign
    cascade : CascadeGains
    settings : BaseModel
    nominal : VehicleParameters

    Returns
    -------
    dict
        JSON-ready design facts.
    """
    limits = effective_input_limits(nominal)
    return {
        "gains": design.K.tolist(),
        "closed_loop_eigenvalues": _pairs(design.closed_loop_eigenvalues),
        "controllability_rank": design.controllability_rank,
        "state_order": list(design.state_order),
        "input_order": list(design.input_order),
        "Q_diag": np.diag(design.Q).tolist(),
        "R_diag": np.diag(design.R).tolist(),
        "zeta_max": design.zeta_max,
        "u_max": design.u_max,
        "A": design.A.tolist(),
        "B": design.B.tolist(),
        "linearized_yaw_rad": design.yaw_rad,
        "hover_thrust_n": design.hover_thrust_n,
        "input_limits": input_limits_info(limits),
        "input_limits_source": "per input the tighter of the paper's (0 <= U1 <= 9.67 N, |U2|,|U3| <= 0.57 N·m, "
                               "|U4| <= 0.11 N·m) and the vehicle's torque authority around hover (sim_core.mixer.hover_torque_authority)",
        "cascade": {
            "position_gain_1_s2": cascade.position_gain_1_s2.tolist(),
            "velocity_gain_1_s": cascade.velocity_gain_1_s.tolist(),
            "integral_gain_1_s3": cascade.integral_gain_1_s3.tolist(),
            "rate_from_attitude_1_s": cascade.rate_from_attitude_1_s.tolist(),
            "rate_gain_nm_s": cascade.rate_gain_nm_s.tolist(),
            "rate_from_yaw_integral": cascade.rate_from_yaw_integral.tolist(),
            "mismatch": cascade.mismatch,
        },
        "integral_axes": list(design.integral_axes),
        "motor_lag_design": {
            "motor_time_constant_s": nominal.motor_time_constant_s,
            "groups": [list(group) for group in MOTOR_LAG_INPUT_GROUPS],
            "R_raises": list(design.motor_lag_raises),
            "R_scale": [MOTOR_LAG_RAISE ** k for k in design.motor_lag_raises],
            "damping_ratio": design.motor_lag_damping_ratio,
            "min_damping_ratio": MOTOR_LAG_MIN_DAMPING,
        },
        "settings": settings.model_dump(mode="json"),
    }


# --- compiled loops -----------------------------------------------------------------------------------
@allocation_free
def attitude_rate_loop(x, q_des, inner, yaw_rate_ff, yaw_integral, u, e):
    """Attitude and rate loops: torques ``u[1:4] = -Kω (ω - ω_ref)``, ``ω_ref = -Mq e - M_ξψ ξψ``,
    ``e`` the vector part of ``q_des* ⊗ q``, ``ω_ref`` plus ``yaw_rate_ff`` about z, clipped to
    ``inner[18]``. Returns a 3-bit mask of the clipped rate components (1 roll, 2 pitch, 4 yaw).

    Parameters
    ----------
    x : ndarray, shape (17,)
        State.
    q_des : ndarray, shape (4,)
        Attitude reference.
    inner : ndarray
        :data:`INNER` block.
    yaw_rate_ff : float
        Yaw-rate feed-forward (rad/s).
    yaw_integral : float
        Yaw-error integral (rad·s).
    u : ndarray, shape (4,)
        Output: ``u[1:4]``.
    e : ndarray, shape (3,)
        Scratch: the attitude error.
    """
    attitude_error(x[X_QUATERNION:X_QUATERNION + 4], q_des, e)
    rate_max = inner[INNER_RATE_MAX]
    w0 = 0.0
    w1 = 0.0
    w2 = 0.0
    mask = 0
    for i in range(3):
        k = INNER_RATE_FROM_ATTITUDE + 3 * i
        w = -(inner[k] * e[0] + inner[k + 1] * e[1] + inner[k + 2] * e[2])
        w -= inner[INNER_RATE_FROM_YAW_INTEGRAL + i] * yaw_integral
        if i == 2:
            w += yaw_rate_ff
        if w > rate_max:
            w = rate_max
            mask |= 1 << i
        elif w < -rate_max:
            w = -rate_max
            mask |= 1 << i
        if i == 0:
            w0 = w
        elif i == 1:
            w1 = w
        else:
            w2 = w
    d0 = x[X_BODY_RATE] - w0
    d1 = x[X_BODY_RATE + 1] - w1
    d2 = x[X_BODY_RATE + 2] - w2
    for i in range(3):
        k = INNER_RATE_GAIN + 3 * i
        u[1 + i] = -(inner[k] * d0 + inner[k + 1] * d1 + inner[k + 2] * d2)
    return mask


@allocation_free
def law(t, x, ref, nominal, params, memory, dt, u, scratch):
    """LQR as the cascade of the module docstring; returns 1 if anything was clipped.

    ``scratch``: :data:`sim_core.controllers.common.SCRATCH` (this law's :data:`SCRATCH`, then the
    heading's sines and cosines kept at ``SCRATCH_YAW_TRIG``).

    Parameters
    ----------
    t, x, ref, nominal, params, memory, dt, u, scratch
        The law signature (:func:`sim_core.controllers.kernel.control_law_into`): time (s), state
        (17,), reference sample (15,), nominal vehicle vector, this controller's parameter vector
        (:data:`LQR_PARAMETERS`), its memory (none), control period (s), output ``U`` (4,), and the scratch
        (:data:`sim_core.controllers.common.SCRATCH`, this law's :data:`SCRATCH` first).

    Returns
    -------
    int
        1 if the command was clipped (or the tilt limited), else 0.
    """
    q_des = scratch[S_Q_DES:S_Q_DES + 4]
    thrust, tilt_limited = position_loop(x, ref, nominal[V_MASS], params[P_OUTER:P_OUTER + OUTER_LOOP_SIZE],
                                         0.0, 0.0, 0.0, q_des, scratch[S_FORCE:S_FORCE + 3],
                                         scratch[SCRATCH_YAW_TRIG:SCRATCH_YAW_TRIG + YAW_TRIG_SIZE])
    u[0] = thrust
    yaw_rate_ff = ref[R_YAW_RATE] if is_set(params[P_YAW_RATE_FF]) else 0.0
    rate_mask = attitude_rate_loop(x, q_des, params[P_INNER:P_INNER + INNER_LOOP_SIZE], yaw_rate_ff, 0.0, u,
                                   scratch[S_ATTITUDE_ERROR:S_ATTITUDE_ERROR + 3])
    clipped = clip_inputs(u, params[P_LIMITS:P_LIMITS + INPUT_LIMITS_SIZE])
    if clipped or tilt_limited or rate_mask:
        return 1
    return 0


# --- firmware export ---------------------------------------------------------------------------------
def firmware_constants(c: Controller) -> str:
    """The C constants of an LQR-family controller: its cascade blocks, the yaw-rate switch and ``K``.

    Parameters
    ----------
    c : Controller
        A built LQR (or integral LQR: :func:`sim_core.controllers.integral_lqr.firmware_constants` adds its part).

    Returns
    -------
    str
    """
    p = c.parameters
    inner = p[P_INNER:P_INNER + INNER_LOOP_SIZE]
    layout = {name.upper(): offset for name, offset in INNER.offsets().items()}
    comment = (f"attitude/rate loop block: Mq = Kw^-1 Kq 3x3 at {INNER_RATE_FROM_ATTITUDE}, Kw 3x3 (N m s) at "
               f"{INNER_RATE_GAIN}, rate limit (rad/s) at {INNER_RATE_MAX}, yaw-integral rate gains at "
               f"{INNER_RATE_FROM_YAW_INTEGRAL}")
    out = [
        outer_constants(p, P_OUTER),
        "/* --- attitude and rate loops (inner) -------------------------------------------------------- */",
        layout_defines("INNER", layout),
        c_array("qs_inner_loop", "qs_real", inner, 6, comment),
        f"#define QS_YAW_RATE_FEEDFORWARD {int(p[P_YAW_RATE_FF] > 0.5)}",
        "/* LQR gain K (4 x 12, zeta order q1 P q2 Q q3 R x U y V z W), for reference; the law runs its",
        " * cascade form above. */",
    ]
    gains = np.asarray(c.info.get("gains", []), dtype=float)
    if gains.size:
        out.append(c_array("qs_lqr_gain", "qs_real", gains.ravel(), gains.shape[1] if gains.ndim == 2 else 6,
                           f"K, {gains.shape[0]} x {gains.shape[1]} row-major"))
    return "\n".join(out)


FIRMWARE = FirmwareAdapter(title="LQR (Bryson weights) as its position/attitude/rate cascade",
                           laws=templates.LQR_LAW, constants=firmware_constants)
"""How :mod:`sim_core.firmware` writes this controller as C."""
