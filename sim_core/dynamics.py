"""Rigid-body quadrotor dynamics (docs/DESIGN.md §7), compiled for one vehicle and wrapped for batches.

State ``x = [p(3), v(3), q(4), ω(3), Ω(4)]``: p, v inertial; q body -> inertial, scalar first;
ω body rates; Ω actual rotor speeds (used when a motor lag is set, otherwise equal to the command).

- ``ṗ = v``
- ``v̇ = -g e3 + (U1/m) R(q) e3 + (F_ext - F_drag)/m``, ``F_drag = R diag(c) Rᵀ (v - v_wind)``
- ``q̇ = ½ q ⊗ (0, ω)``
- ``ω̇ = I⁻¹ (-ω × Iω + τ_gyro + τ + τ_ext)``, ``τ_gyro = -J_r Ω_r (ω × e3)``,
  ``Ω_r = Ω2 + Ω4 - Ω1 - Ω3`` (rotors 2, 4 spin about +z). From Euler's equation with the rotors'
  angular momentum ``h_r = J_r Ω_r e3``: ``I ω̇ + ω × (I ω + h_r) = τ``.
- ``Ω̇ = (Ω_cmd - Ω) / τ_motor`` when ``τ_motor > 0``.
"""
from __future__ import annotations

import numba
import numpy as np

from sim_core.vehicle import GRAVITY_M_S2, VehicleParameters

STATE_SIZE = 13
FULL_STATE_SIZE = 17  # with rotor speeds


@numba.njit(cache=True, error_model="numpy")
def derivative(x, omega_cmd, veh, force_ext, torque_ext, wind, out):
    """Time derivative of one vehicle's 17-state ``x`` into ``out`` (compiled)."""
    m = veh[0]
    b = veh[20]
    d = veh[21]
    arm = veh[22]
    jr = veh[19]
    tau_m = veh[25]
    q0, q1, q2, q3 = x[6], x[7], x[8], x[9]
    wx, wy, wz = x[10], x[11], x[12]
    o1, o2, o3, o4 = x[13], x[14], x[15], x[16]
    s1, s2, s3, s4 = o1 * o1, o2 * o2, o3 * o3, o4 * o4
    u1 = b * (s1 + s2 + s3 + s4)
    u2 = arm * b * (s2 - s4)
    u3 = arm * b * (s3 - s1)
    u4 = d * (s1 - s2 + s3 - s4)
    # Rotation matrix R(q), body -> inertial.
    r00 = 1.0 - 2.0 * (q2 * q2 + q3 * q3)
    r01 = 2.0 * (q1 * q2 - q0 * q3)
    r02 = 2.0 * (q1 * q3 + q0 * q2)
    r10 = 2.0 * (q1 * q2 + q0 * q3)
    r11 = 1.0 - 2.0 * (q1 * q1 + q3 * q3)
    r12 = 2.0 * (q2 * q3 - q0 * q1)
    r20 = 2.0 * (q1 * q3 - q0 * q2)
    r21 = 2.0 * (q2 * q3 + q0 * q1)
    r22 = 1.0 - 2.0 * (q1 * q1 + q2 * q2)
    # Linear drag in the body frame on the air-relative velocity.
    ax = x[3] - wind[0]
    ay = x[4] - wind[1]
    az = x[5] - wind[2]
    bx = (r00 * ax + r10 * ay + r20 * az) * veh[26]
    by = (r01 * ax + r11 * ay + r21 * az) * veh[27]
    bz = (r02 * ax + r12 * ay + r22 * az) * veh[28]
    fdx = r00 * bx + r01 * by + r02 * bz
    fdy = r10 * bx + r11 * by + r12 * bz
    fdz = r20 * bx + r21 * by + r22 * bz
    out[0] = x[3]
    out[1] = x[4]
    out[2] = x[5]
    out[3] = (u1 * r02 + force_ext[0] - fdx) / m
    out[4] = (u1 * r12 + force_ext[1] - fdy) / m
    out[5] = (u1 * r22 + force_ext[2] - fdz) / m - GRAVITY_M_S2
    out[6] = 0.5 * (-q1 * wx - q2 * wy - q3 * wz)
    out[7] = 0.5 * (q0 * wx + q2 * wz - q3 * wy)
    out[8] = 0.5 * (q0 * wy - q1 * wz + q3 * wx)
    out[9] = 0.5 * (q0 * wz + q1 * wy - q2 * wx)
    # Angular momentum I ω and the net torque.
    hx = veh[1] * wx + veh[2] * wy + veh[3] * wz
    hy = veh[4] * wx + veh[5] * wy + veh[6] * wz
    hz = veh[7] * wx + veh[8] * wy + veh[9] * wz
    omega_r = o2 + o4 - o1 - o3
    tx = -(wy * hz - wz * hy) - jr * omega_r * wy + u2 + torque_ext[0]
    ty = -(wz * hx - wx * hz) + jr * omega_r * wx + u3 + torque_ext[1]
    tz = -(wx * hy - wy * hx) + u4 + torque_ext[2]
    out[10] = veh[10] * tx + veh[11] * ty + veh[12] * tz
    out[11] = veh[13] * tx + veh[14] * ty + veh[15] * tz
    out[12] = veh[16] * tx + veh[17] * ty + veh[18] * tz
    if tau_m > 0.0:
        for i in range(4):
            out[13 + i] = (omega_cmd[i] - x[13 + i]) / tau_m
    else:
        for i in range(4):
            out[13 + i] = 0.0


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
    vehicle : VehicleParameters or ndarray (N, 29)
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
        full[:, 13:] = omega_cmd
    veh = vehicle.to_vector() if isinstance(vehicle, VehicleParameters) else np.asarray(vehicle, dtype=float)
    veh = np.broadcast_to(veh, (n, veh.shape[-1])).copy()
    zeros = np.zeros((n, 3))

    def batch3(a):
        return zeros if a is None else np.broadcast_to(np.asarray(a, dtype=float), (n, 3)).copy()

    out = np.empty_like(full)
    _derivative_batch(full, omega_cmd, veh, batch3(force_n), batch3(torque_nm), batch3(wind_m_s), out)
    return out[:, : state.shape[1]]
