"""Rigid-body quadrotor dynamics (docs/DESIGN.md §7), compiled for one vehicle and wrapped for batches.

State ``x = [p(3), v(3), q(4), ω(3), Ω(4)]``: p, v inertial; q body -> inertial, scalar first;
ω body rates; Ω actual rotor speeds (used when a motor lag is set, otherwise equal to the command).

- ``ṗ = v``
- ``v̇ = -g e3 + (U1/m) R(q) e3 + (F_ext + R F_aero)/m``, with ``F_aero`` the body-frame
  aerodynamic force of :func:`sim_core.rigid_body.aerodynamic_wrench` on the air-relative
  velocity ``u = Rᵀ (v - v_wind)``: rotor drag and induced inflow ``Σ -Ω_i diag(k_d, k_d, k_z)
  (u + ω × r_i)``, parasitic drag ``-|u| diag(c_D) u`` and linear body drag ``-diag(c) u``
- ``q̇ = ½ q ⊗ (0, ω)``
- ``ω̇ = I⁻¹ (-ω × Iω + τ_gyro + τ + τ_aero + τ_ext)``, ``τ_aero = Σ r_i × H_i`` of the same H-forces, ``τ_gyro = -J_r Ω_r (ω × e3)``,
  ``Ω_r = Ω2 + Ω4 - Ω1 - Ω3`` (rotors 2, 4 spin about +z). From Euler's equation with the rotors'
  angular momentum ``h_r = J_r Ω_r e3``: ``I ω̇ + ω × (I ω + h_r) = τ``.
- ``Ω̇ = (Ω_cmd - Ω) / τ_motor`` when ``τ_motor > 0``.
"""
from __future__ import annotations

import numba
import numpy as np

from sim_core.layout import (RIGID_BODY_STATE_SIZE, X_BODY_RATE, X_POSITION, X_QUATERNION, X_ROTOR_SPEED, X_VELOCITY,
                             STATE_SIZE as _FULL)
from sim_core.mixer import inputs_of_speeds
from sim_core.rigid_body import aerodynamic_wrench, body_air_velocity, rate_cross_momentum, rotation_matrix
from sim_core.vehicle import (GRAVITY_M_S2, V_ARM, V_BODY_DRAG, V_DRAG_COEFF, V_INERTIA_INV, V_INFLOW, V_MASS,
                              V_MOTOR_TAU, V_PARASITIC_DRAG, V_ROTOR_DRAG, V_ROTOR_INERTIA, V_THRUST_COEFF,
                              VehicleParameters)

STATE_SIZE = RIGID_BODY_STATE_SIZE
FULL_STATE_SIZE = _FULL  # with rotor speeds


@numba.njit(cache=True, error_model="numpy")
def derivative(x, omega_cmd, veh, force_ext, torque_ext, wind, out):
    """Time derivative of one vehicle's 17-state ``x`` into ``out`` (compiled, allocation-free).

    Evaluates the equations of the module docstring (docs/DESIGN.md §7): translational dynamics in
    the inertial frame (z up, gravity ``-g e3``), quaternion kinematics, Euler's equation with the
    rotors' gyroscopic torque and the aerodynamic wrench of
    :func:`sim_core.rigid_body.aerodynamic_wrench`, and first-order motor lag. The collective
    inputs ``U`` come from the *actual* rotor speeds ``x[X_ROTOR_SPEED:]``, not the command.

    Parameters
    ----------
    x : ndarray, shape (17,)
        State ``[p (m), v (m/s), q (body -> inertial, scalar first), ω (body, rad/s), Ω (rad/s)]``,
        inertial frame for ``p`` and ``v``.
    omega_cmd : ndarray, shape (4,)
        Commanded rotor speeds, rad/s (only used through the motor lag).
    veh : ndarray, shape (VEHICLE.size,)
        Vehicle vector (:meth:`sim_core.vehicle.VehicleParameters.to_vector`).
    force_ext : ndarray, shape (3,)
        External force on the centre of mass, inertial frame, N.
    torque_ext : ndarray, shape (3,)
        External torque, body frame, N·m.
    wind : ndarray, shape (3,)
        Wind velocity, inertial frame, m/s.
    out : ndarray, shape (17,)
        Written with ``ẋ``; the rotor-speed rows are 0 when the motor time constant is 0
        (the caller then holds ``Ω`` at the command).
    """
    m = veh[V_MASS]
    b = veh[V_THRUST_COEFF]
    d = veh[V_DRAG_COEFF]
    arm = veh[V_ARM]
    jr = veh[V_ROTOR_INERTIA]
    tau_m = veh[V_MOTOR_TAU]
    q = X_QUATERNION
    w = X_BODY_RATE
    o = X_ROTOR_SPEED
    q0, q1, q2, q3 = x[q], x[q + 1], x[q + 2], x[q + 3]
    wx, wy, wz = x[w], x[w + 1], x[w + 2]
    o1, o2, o3, o4 = x[o], x[o + 1], x[o + 2], x[o + 3]
    u1, u2, u3, u4 = inputs_of_speeds(o1, o2, o3, o4, b, d, arm)
    # Rotation matrix R(q), body -> inertial.
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = rotation_matrix(q0, q1, q2, q3)
    # Aerodynamics on the air-relative velocity: rotor drag, induced inflow, body and parasitic drag.
    v = X_VELOCITY
    ux, uy, uz = body_air_velocity(r00, r01, r02, r10, r11, r12, r20, r21, r22,
                                   x[v] - wind[0], x[v + 1] - wind[1], x[v + 2] - wind[2])
    c = V_BODY_DRAG
    pd = V_PARASITIC_DRAG
    fbx, fby, fbz, max_, may, maz = aerodynamic_wrench(ux, uy, uz, wx, wy, wz, o1, o2, o3, o4, arm, veh[V_ROTOR_DRAG],
                                                       veh[V_INFLOW], veh[c], veh[c + 1], veh[c + 2], veh[pd],
                                                       veh[pd + 1], veh[pd + 2])
    fax = r00 * fbx + r01 * fby + r02 * fbz
    fay = r10 * fbx + r11 * fby + r12 * fbz
    faz = r20 * fbx + r21 * fby + r22 * fbz
    p = X_POSITION
    out[p] = x[v]
    out[p + 1] = x[v + 1]
    out[p + 2] = x[v + 2]
    out[v] = (u1 * r02 + force_ext[0] + fax) / m
    out[v + 1] = (u1 * r12 + force_ext[1] + fay) / m
    out[v + 2] = (u1 * r22 + force_ext[2] + faz) / m - GRAVITY_M_S2
    out[q] = 0.5 * (-q1 * wx - q2 * wy - q3 * wz)
    out[q + 1] = 0.5 * (q0 * wx + q2 * wz - q3 * wy)
    out[q + 2] = 0.5 * (q0 * wy - q1 * wz + q3 * wx)
    out[q + 3] = 0.5 * (q0 * wz + q1 * wy - q2 * wx)
    # Net torque: -ω × Iω, the rotors' gyroscopic torque, U2..U4 and the external torque.
    gx, gy, gz = rate_cross_momentum(wx, wy, wz, veh)
    omega_r = o2 + o4 - o1 - o3
    tx = -gx - jr * omega_r * wy + u2 + max_ + torque_ext[0]
    ty = -gy + jr * omega_r * wx + u3 + may + torque_ext[1]
    tz = -gz + u4 + maz + torque_ext[2]
    j = V_INERTIA_INV
    out[w] = veh[j] * tx + veh[j + 1] * ty + veh[j + 2] * tz
    out[w + 1] = veh[j + 3] * tx + veh[j + 4] * ty + veh[j + 5] * tz
    out[w + 2] = veh[j + 6] * tx + veh[j + 7] * ty + veh[j + 8] * tz
    if tau_m > 0.0:
        for i in range(4):
            out[o + i] = (omega_cmd[i] - x[o + i]) / tau_m
    else:
        for i in range(4):
            out[o + i] = 0.0


@numba.njit(cache=True, error_model="numpy")
def _derivative_batch(x, omega_cmd, veh, force_ext, torque_ext, wind, out):
    for i in range(x.shape[0]):
        derivative(x[i], omega_cmd[i], veh[i], force_ext[i], torque_ext[i], wind[i], out[i])


def state_derivative(
    state: np.ndarray,
    rotor_speeds_rad_s: np.ndarray,
    vehicle: VehicleParameters | np.ndarray,
    force_n: np.ndarray | None = None,
    torque_nm: np.ndarray | None = None,
    wind_m_s: np.ndarray | None = None,
) -> np.ndarray:
    """Derivative of a batch of states.

    Parameters
    ----------
    state : ndarray, shape (N, 13) or (N, 17)
        Without the rotor columns, the rotors are taken to run at ``rotor_speeds_rad_s``.
    rotor_speeds_rad_s : ndarray, shape (N, 4)
        Rotor speed commands (rad/s).
    vehicle : VehicleParameters or ndarray, shape (N, VEHICLE.size = 34) or (VEHICLE.size,)
        The plant.
    force_n, torque_nm, wind_m_s : ndarray, shape (N, 3), optional
        External inertial force, external body torque, wind velocity.

    Returns
    -------
    ndarray, same shape as ``state``
    """
    state = np.atleast_2d(np.asarray(state, dtype=float))
    n = state.shape[0]
    omega_cmd = np.broadcast_to(np.asarray(rotor_speeds_rad_s, dtype=float), (n, 4)).copy()
    full = np.empty((n, FULL_STATE_SIZE))
    full[:, : state.shape[1]] = state
    if state.shape[1] == STATE_SIZE:
        full[:, X_ROTOR_SPEED:] = omega_cmd
    veh = vehicle.to_vector() if isinstance(vehicle, VehicleParameters) else np.asarray(vehicle, dtype=float)
    veh = np.broadcast_to(veh, (n, veh.shape[-1])).copy()
    zeros = np.zeros((n, 3))

    def batch3(a):
        return zeros if a is None else np.broadcast_to(np.asarray(a, dtype=float), (n, 3)).copy()

    out = np.empty_like(full)
    _derivative_batch(full, omega_cmd, veh, batch3(force_n), batch3(torque_nm), batch3(wind_m_s), out)
    return out[:, : state.shape[1]]
