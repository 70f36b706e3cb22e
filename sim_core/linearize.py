"""Jacobian linearisation of the quadrotor about hover, in the paper's state order.

State and input of the linear model (docs/DESIGN.md §9.1):

``ζ = (q1, P, q2, Q, q3, R, x, U, y, V, z, W)``, ``δU = U - (m g, 0, 0, 0)``

with ``(P, Q, R)`` the body rates, ``(x, y, z)`` the inertial position and ``(U, V, W)`` the
inertial velocity. The scalar part ``q0`` is not a state: the unit norm fixes it.

Hover at heading ψ0 is ``q_ψ0 = (cos ψ0/2, 0, 0, sin ψ0/2)``, ``v = ω = 0``, ``U1 = m g``. Two
readings of the quaternion components ``(q1, q2, q3)`` of ζ are offered:

``"relative"`` (the default, used by the controllers)
    the vector part of ``q_ψ0* ⊗ q``, the attitude relative to the hover heading in its own
    frame. At ψ0 = 0 it *is* the paper's ``(q1, q2, q3)``; at any other heading the model is
    the same up to the rotation of the horizontal axes, and every heading is equally controllable.
``"inertial"``
    the paper's literal ``(q1, q2, q3)`` of ``q`` itself, with ``q0 = +sqrt(1 - q1² - q2² - q3²)``.
    Its yaw row is ``q̇3 = ½ cos(ψ0/2) R``: the yaw mode is lost as ψ0 → ±π (rank 11 at π), which is
    why the controllers do not use it.

Linear model (relative reading; ``c = cos ψ0``, ``s = sin ψ0``)::

    q̇1 = P/2    Ṗ, Q̇, Ṙ = I⁻¹ ((U2, U3, U4) - Ω_h l² diag(2 k_z, 2 k_z, 4 k_d) (P, Q, R))
    q̇2 = Q/2    ẋ = U   U̇ = 2g ( s q1 + c q2) - (D v)_x / m
    q̇3 = R/2    ẏ = V   V̇ = 2g (-c q1 + s q2) - (D v)_y / m
                ż = W   Ẇ = δU1 / m           - (D v)_z / m

where ``D = R(q_ψ0) diag(c + 4 Ω_h (k_d, k_d, k_z)) R(q_ψ0)ᵀ`` is the linear body drag plus the
four rotors' drag and induced inflow at hover speed ``Ω_h`` (docs/DESIGN.md §7.1), and the rate
damping is the same H-forces' torque about the arms (the parasitic drag is quadratic in the air
speed, so it has no slope at hover in still air). The body term ``ω × Iω`` and the rotor gyroscopic torque ``J_r Ω_r (ω × e3)`` are
quadratic at hover (ω = 0, and Ω_r = 0 when the four rotors carry equal shares), so they
linearise to zero. The model has no rotor states: a first-order motor lag is left out (the
controllers are checked with it on, docs/DESIGN.md §9).
"""
from __future__ import annotations

import dataclasses
import math
from typing import Literal

import numpy as np

from sim_core import quaternion
from sim_core.dynamics import state_derivative
from sim_core.errors import ParameterError
from sim_core.mixer import mixing_matrix
from sim_core.vehicle import GRAVITY_M_S2, VehicleParameters

STATE_ORDER = ("q1", "P", "q2", "Q", "q3", "R", "x", "U", "y", "V", "z", "W")
INPUT_ORDER = ("U1", "U2", "U3", "U4")

# Indices of ζ.
Z_Q1, Z_P, Z_Q2, Z_Q, Z_Q3, Z_R, Z_X, Z_U, Z_Y, Z_V, Z_Z, Z_W = range(12)
ZETA_QUATERNION = (Z_Q1, Z_Q2, Z_Q3)
ZETA_RATES = (Z_P, Z_Q, Z_R)
ZETA_POSITION = (Z_X, Z_Y, Z_Z)
ZETA_VELOCITY = (Z_U, Z_V, Z_W)

AttitudeCoordinates = Literal["relative", "inertial"]


@dataclasses.dataclass(frozen=True)
class HoverLinearization:
    """``ζ̇ = A ζ + B δU`` about hover.

    Attributes
    ----------
    A : ndarray, shape (12, 12)
    B : ndarray, shape (12, 4)
    yaw_rad : float
        Heading of the hover point.
    attitude : {"relative", "inertial"}
        Reading of the quaternion components of ζ (module docstring).
    hover_thrust_n : float
        ``m g`` of the vehicle linearised.
    state_order, input_order : tuple of str
    """

    A: np.ndarray
    B: np.ndarray
    yaw_rad: float
    attitude: str
    hover_thrust_n: float
    state_order: tuple[str, ...] = STATE_ORDER
    input_order: tuple[str, ...] = INPUT_ORDER


def _check_attitude(attitude: str) -> None:
    if attitude not in ("relative", "inertial"):
        raise ParameterError("attitude", f"must be 'relative' or 'inertial', got {attitude!r}")


def _check_yaw(yaw_rad: float, attitude: str) -> None:
    if not math.isfinite(yaw_rad):
        raise ParameterError("yaw_rad", "must be finite")
    if attitude == "inertial" and math.cos(0.5 * yaw_rad) <= 0.0:
        raise ParameterError("yaw_rad", "the inertial reading needs cos(yaw/2) > 0 (q0 > 0), i.e. |yaw| < π")


def hover_linearization(vehicle: VehicleParameters, yaw_rad: float = 0.0,
                        attitude: AttitudeCoordinates = "relative") -> HoverLinearization:
    """Analytic Jacobians ``A = ∂ζ̇/∂ζ``, ``B = ∂ζ̇/∂U`` at hover with heading ``yaw_rad``.

    Parameters
    ----------
    vehicle : VehicleParameters
        The (nominal) vehicle.
    yaw_rad : float
        Heading of the hover point (rad).
    attitude : {"relative", "inertial"}
        Reading of ``(q1, q2, q3)`` (module docstring).

    Returns
    -------
    HoverLinearization

    Raises
    ------
    ParameterError
        Non-finite yaw, unknown ``attitude``, or ``|yaw| >= π`` with the inertial reading.
    """
    _check_attitude(attitude)
    if not math.isfinite(yaw_rad):
        raise ParameterError("yaw_rad", "must be finite")
    if attitude == "inertial" and math.cos(0.5 * yaw_rad) < -1e-12:
        # Exactly π is allowed (A is finite there: it is where yaw controllability is lost); only
        # the ζ <-> state maps need q0 > 0.
        raise ParameterError("yaw_rad", "the inertial reading needs cos(yaw/2) >= 0, i.e. |yaw| <= π")
    m = vehicle.mass_kg
    g = GRAVITY_M_S2
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    A = np.zeros((12, 12))
    B = np.zeros((12, 4))
    # Quaternion kinematics q̇ = ½ q ⊗ (0, ω) at ω = 0: only the ω columns survive.
    if attitude == "relative":
        # δq = q_ψ0* ⊗ q obeys the same kinematics, δq̇ = ½ δq ⊗ (0, ω), with δq = (1, 0, 0, 0).
        for qi, wi in zip(ZETA_QUATERNION, ZETA_RATES):
            A[qi, wi] = 0.5
        # Horizontal thrust direction R(q_ψ0 ⊗ δq) e3 ≈ Rz(ψ0) (2 δq2, -2 δq1, 1).
        A[Z_U, Z_Q1], A[Z_U, Z_Q2] = 2.0 * g * s, 2.0 * g * c
        A[Z_V, Z_Q1], A[Z_V, Z_Q2] = -2.0 * g * c, 2.0 * g * s
    else:
        ch, sh = math.cos(0.5 * yaw_rad), math.sin(0.5 * yaw_rad)
        # q = (ch, 0, 0, sh): q̇1 = ½(q0 P - q3 Q), q̇2 = ½(q0 Q + q3 P), q̇3 = ½ q0 R.
        A[Z_Q1, Z_P], A[Z_Q1, Z_Q] = 0.5 * ch, -0.5 * sh
        A[Z_Q2, Z_P], A[Z_Q2, Z_Q] = 0.5 * sh, 0.5 * ch
        A[Z_Q3, Z_R] = 0.5 * ch
        # R e3 = (2(q1 q3 + q0 q2), 2(q2 q3 - q0 q1), ·); q0 depends on q only to second order at q1 = q2 = 0.
        A[Z_U, Z_Q1], A[Z_U, Z_Q2] = 2.0 * g * sh, 2.0 * g * ch
        A[Z_V, Z_Q1], A[Z_V, Z_Q2] = -2.0 * g * ch, 2.0 * g * sh
    # Kinematics ṗ = v.
    for pi, vi in zip(ZETA_POSITION, ZETA_VELOCITY):
        A[pi, vi] = 1.0
    # Drag, -R diag(c + 4 Ω_h (k_d, k_d, k_z)) Rᵀ v / m with R = Rz(ψ0): the linear body drag and
    # the four rotors' drag and inflow at hover speed (the parasitic drag is quadratic: zero slope).
    rz = quaternion.to_rotation_matrix(quaternion.from_yaw(yaw_rad))
    hover = vehicle.hover_rotor_speed_rad_s
    k_d, k_z = vehicle.rotor_drag_coefficient_kg_rad, vehicle.inflow_coefficient_kg_rad
    linear = np.asarray(vehicle.body_drag_n_s_m) + 4.0 * hover * np.array([k_d, k_d, k_z])
    drag = rz @ np.diag(linear) @ rz.T / m
    for a, ra in enumerate(ZETA_VELOCITY):
        for b, vb in enumerate(ZETA_VELOCITY):
            A[ra, vb] = -drag[a, b]
    # Rate damping of the H-forces: a rotor at r_i meets the air at ω × r_i, so roll and pitch
    # rates change the inflow of the rotors on their arms and yaw rate the in-plane drag of all four:
    # τ = -Ω_h l² diag(2 k_z, 2 k_z, 4 k_d) ω.
    inertia_inv = np.linalg.inv(vehicle.inertia)
    arm2 = vehicle.arm_length_m**2
    damping = inertia_inv @ np.diag(hover * arm2 * np.array([2.0 * k_z, 2.0 * k_z, 4.0 * k_d]))
    for a, wa in enumerate(ZETA_RATES):
        for b, wb in enumerate(ZETA_RATES):
            A[wa, wb] = -damping[a, b]
    # Inputs: thrust along +z at hover, torques through I⁻¹ (full tensor).
    B[Z_W, 0] = 1.0 / m
    for a, wa in enumerate(ZETA_RATES):
        for b in range(3):
            B[wa, 1 + b] = inertia_inv[a, b]
    return HoverLinearization(A=A, B=B, yaw_rad=float(yaw_rad), attitude=attitude, hover_thrust_n=m * g)


def hover_state(yaw_rad: float = 0.0) -> np.ndarray:
    """13-state ``[p, v, q, ω]`` of hover at the origin with heading ``yaw_rad``.

    Parameters
    ----------
    yaw_rad : float
        Heading of the hover point (rad, about inertial z up).

    Returns
    -------
    ndarray, shape (13,)
        Zero position (m), velocity (m/s) and body rates (rad/s); ``q = (cos ψ0/2, 0, 0, sin ψ0/2)``
        (body -> inertial, scalar first).
    """
    x = np.zeros(13)
    x[6:10] = quaternion.from_yaw(yaw_rad)
    return x


def state_from_zeta(zeta: np.ndarray, yaw_rad: float = 0.0, attitude: AttitudeCoordinates = "relative") -> np.ndarray:
    """13-states ``[p, v, q, ω]`` of linear states ζ (exact map, not linearised).

    The quaternion is rebuilt with ``q0 = +sqrt(1 - q1² - q2² - q3²)``; in the ``"relative"``
    reading it is then turned back to the inertial attitude, ``q = q_ψ0 ⊗ δq``.

    Parameters
    ----------
    zeta : ndarray, shape (N, 12) or (12,)
        Linear states ``ζ = (q1, P, q2, Q, q3, R, x, U, y, V, z, W)``: quaternion components
        (dimensionless), body rates (rad/s), inertial position (m) and velocity (m/s).
    yaw_rad : float
        Heading ψ0 of the hover point the reading refers to (rad).
    attitude : {"relative", "inertial"}
        Reading of ``(q1, q2, q3)`` (module docstring).

    Returns
    -------
    ndarray, shape (N, 13)
        ``[p (m), v (m/s), q (body -> inertial, scalar first), ω (body, rad/s)]``.

    Raises
    ------
    ParameterError
        If a quaternion part has norm >= 1, the reading is unknown, ``yaw_rad`` is not finite, or
        the inertial reading is asked for with ``|yaw_rad| >= π``.
    """
    _check_attitude(attitude)
    _check_yaw(yaw_rad, attitude)
    zeta = np.atleast_2d(np.asarray(zeta, dtype=float))
    vec = zeta[:, list(ZETA_QUATERNION)]
    norm2 = np.sum(vec * vec, axis=1)
    if np.any(norm2 >= 1.0):
        raise ParameterError("zeta", "quaternion part must have norm < 1")
    q = np.column_stack([np.sqrt(1.0 - norm2), vec])
    if attitude == "relative":
        q = quaternion.multiply(quaternion.from_yaw(yaw_rad), q)
    x = np.zeros((zeta.shape[0], 13))
    x[:, 0:3] = zeta[:, list(ZETA_POSITION)]
    x[:, 3:6] = zeta[:, list(ZETA_VELOCITY)]
    x[:, 6:10] = q
    x[:, 10:13] = zeta[:, list(ZETA_RATES)]
    return x


def zeta_from_state(state: np.ndarray, yaw_rad: float = 0.0, attitude: AttitudeCoordinates = "relative") -> np.ndarray:
    """Linear states ζ of simulator states, the inverse of :func:`state_from_zeta`.

    The quaternion sign is taken with ``q0 >= 0`` (in the relative reading, of ``q_ψ0* ⊗ q``), so
    a state and its sign-flipped quaternion map to the same ζ.

    Parameters
    ----------
    state : ndarray, shape (N, 13) or (N, 17) or (13,)
        ``[p (m), v (m/s), q (body -> inertial), ω (body, rad/s)]``, rotor speeds (if any) ignored.
    yaw_rad : float
        Heading ψ0 of the hover point the reading refers to (rad).
    attitude : {"relative", "inertial"}
        Reading of ``(q1, q2, q3)`` (module docstring).

    Returns
    -------
    ndarray, shape (N, 12)
        ``ζ = (q1, P, q2, Q, q3, R, x, U, y, V, z, W)``.

    Raises
    ------
    ParameterError
        If ``attitude`` is unknown.
    """
    _check_attitude(attitude)
    state = np.atleast_2d(np.asarray(state, dtype=float))
    q = state[:, 6:10]
    if attitude == "relative":
        q = quaternion.multiply(quaternion.conjugate(quaternion.from_yaw(yaw_rad)), q)
    q = quaternion.canonical(q)
    zeta = np.zeros((state.shape[0], 12))
    zeta[:, list(ZETA_QUATERNION)] = q[:, 1:4]
    zeta[:, list(ZETA_RATES)] = state[:, 10:13]
    zeta[:, list(ZETA_POSITION)] = state[:, 0:3]
    zeta[:, list(ZETA_VELOCITY)] = state[:, 3:6]
    return zeta


def zeta_derivative(vehicle: VehicleParameters, zeta: np.ndarray, inputs: np.ndarray, yaw_rad: float = 0.0,
                    attitude: AttitudeCoordinates = "relative") -> np.ndarray:
    """``ζ̇`` of the full nonlinear dynamics (:func:`sim_core.dynamics.state_derivative`).

    The inputs U are turned into rotor speeds with the vehicle's exact mixer inverse (no
    clipping, so they must be reachable); the quaternion part of ζ is linear in ``q``, so its rate
    is the same map applied to ``q̇``. No wind, external force or torque; the rotors run at the
    commanded speed (no motor lag state).

    Parameters
    ----------
    vehicle : VehicleParameters
        The plant.
    zeta : ndarray, shape (N, 12) or (12,)
        Linear states ``ζ = (q1, P, q2, Q, q3, R, x, U, y, V, z, W)``: quaternion components
        (dimensionless), body rates (rad/s), inertial position (m) and velocity (m/s).
    inputs : ndarray, shape (N, 4) or (4,)
        Collective inputs ``U`` (not ``δU``): ``(U1 N, U2 N·m, U3 N·m, U4 N·m)``.
    yaw_rad : float
        Heading ψ0 of the hover point the reading refers to (rad).
    attitude : {"relative", "inertial"}
        Reading of ``(q1, q2, q3)`` (module docstring).

    Returns
    -------
    ndarray, shape (N, 12)
        ``ζ̇`` in the order of ζ (per second).

    Raises
    ------
    ParameterError
        If a ``U`` needs a negative squared rotor speed, or as :func:`state_from_zeta`.
    """
    zeta = np.atleast_2d(np.asarray(zeta, dtype=float))
    inputs = np.broadcast_to(np.asarray(inputs, dtype=float), (zeta.shape[0], 4))
    squares = inputs @ np.linalg.inv(mixing_matrix(vehicle)).T
    if np.any(squares < 0):
        raise ParameterError("inputs", "U is not reachable with non-negative rotor speeds")
    x = state_from_zeta(zeta, yaw_rad, attitude)
    xdot = state_derivative(x, np.sqrt(squares), vehicle)
    qdot = xdot[:, 6:10]
    if attitude == "relative":
        qdot = quaternion.multiply(quaternion.conjugate(quaternion.from_yaw(yaw_rad)), qdot)
    # The sign convention of zeta_from_state (q0 >= 0) holds near hover, where q0 > 0.
    out = np.zeros_like(zeta)
    out[:, list(ZETA_QUATERNION)] = qdot[:, 1:4]
    out[:, list(ZETA_RATES)] = xdot[:, 10:13]
    out[:, list(ZETA_POSITION)] = xdot[:, 0:3]
    out[:, list(ZETA_VELOCITY)] = xdot[:, 3:6]
    return out


def numerical_linearization(vehicle: VehicleParameters, yaw_rad: float = 0.0,
                            attitude: AttitudeCoordinates = "relative",
                            step: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """Central finite-difference Jacobians ``(A, B)`` of :func:`zeta_derivative` at hover.

    Used to check :func:`hover_linearization`; each column costs two evaluations of the compiled
    dynamics. The input steps are ``step`` times each input's limit (and ``m g`` for U1).

    Parameters
    ----------
    vehicle : VehicleParameters
        The plant.
    yaw_rad : float
        Heading of the hover point (rad).
    attitude : {"relative", "inertial"}
        Reading of ``(q1, q2, q3)`` (module docstring).
    step : float
        Relative finite-difference step: the absolute step on each ζ component, and the fraction
        of each input's scale for the ``B`` columns.

    Returns
    -------
    A : ndarray, shape (12, 12)
        ``∂ζ̇/∂ζ`` at hover.
    B : ndarray, shape (12, 4)
        ``∂ζ̇/∂U`` at hover, per N (U1) and per N·m (U2..U4).

    Raises
    ------
    ParameterError
        If ``yaw_rad`` is not finite, or ``|yaw_rad| >= π`` with the inertial reading.
    """
    _check_yaw(yaw_rad, attitude)
    zeta0 = np.zeros(12)
    if attitude == "inertial":
        zeta0[Z_Q3] = math.sin(0.5 * yaw_rad)
    u0 = np.array([vehicle.mass_kg * GRAVITY_M_S2, 0.0, 0.0, 0.0])
    eye = np.eye(12)
    zetas = np.concatenate([zeta0 + step * eye, zeta0 - step * eye])
    f = zeta_derivative(vehicle, zetas, u0, yaw_rad, attitude)
    A = (f[:12] - f[12:]).T / (2.0 * step)
    u_steps = step * np.maximum(np.abs(u0), vehicle.input_limits)
    inputs = np.concatenate([u0 + np.diag(u_steps), u0 - np.diag(u_steps)])
    g = zeta_derivative(vehicle, np.tile(zeta0, (8, 1)), inputs, yaw_rad, attitude)
    B = (g[:4] - g[4:]).T / (2.0 * u_steps)
    return A, B
