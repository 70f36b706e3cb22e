"""Mixer: collective inputs ``U = (U1, U2, U3, U4)`` <-> rotor speeds ``Ω1..Ω4``.

Plus layout (docs/DESIGN.md §6.2), rotor i at position r_i with thrust T_i = b Ω_i² along body +z:

- ``U1 = Σ T_i``                       total thrust.
- ``U2 = l b (Ω2² - Ω4²)``             roll: r × F of rotor 2 at +y is +l T2 about x, rotor 4 at -y is -l T4.
- ``U3 = l b (Ω3² - Ω1²)``             pitch: rotor 1 at +x gives (l,0,0) × (0,0,T1) = -l T1 about y; rotor 3 the opposite.
- ``U4 = d (Ω1² - Ω2² + Ω3² - Ω4²)``   yaw: rotors 1, 3 spin clockwise seen from above (spin vector -z); the
  air's drag on them points +z and reaches the body; rotors 2, 4 spin counter-clockwise and give -z.
"""
from __future__ import annotations

import numba
import numpy as np
from numpy.typing import ArrayLike

from sim_core.vehicle import VehicleParameters


def mixing_matrix(vehicle: VehicleParameters) -> np.ndarray:
    """The 4x4 matrix ``M`` with ``U = M @ Ω²``."""
    b, d, l = vehicle.thrust_coefficient, vehicle.drag_coefficient, vehicle.arm_length_m
    return np.array([
        [b, b, b, b],
        [0.0, l * b, 0.0, -l * b],
        [-l * b, 0.0, l * b, 0.0],
        [d, -d, d, -d],
    ])


def rotor_speeds_to_inputs(rotor_speeds_rad_s: ArrayLike, vehicle: VehicleParameters) -> np.ndarray:
    """``U`` (..., 4) produced by rotor speeds (..., 4) in rad/s."""
    omega = np.asarray(rotor_speeds_rad_s, dtype=float)
    return (omega**2) @ mixing_matrix(vehicle).T


def inputs_to_rotor_speeds(inputs: ArrayLike, vehicle: VehicleParameters) -> tuple[np.ndarray, np.ndarray]:
    """Rotor speeds (..., 4) that produce ``U`` (..., 4), clipped to the vehicle's speed range.

    Returns
    -------
    rotor_speeds_rad_s : ndarray, shape (..., 4)
    saturated : ndarray of bool, shape (...)
        True where any rotor had to be clipped (the delivered U then differs from the request).
    """
    u = np.asarray(inputs, dtype=float)
    squares = u @ np.linalg.inv(mixing_matrix(vehicle)).T
    lo, hi = vehicle.rotor_speed_min_rad_s**2, vehicle.rotor_speed_max_rad_s**2
    saturated = np.any((squares < lo) | (squares > hi), axis=-1)
    return np.sqrt(np.clip(squares, lo, hi)), saturated


@numba.njit(cache=True, error_model="numpy")
def speeds_from_inputs(u, b, d, arm, speed_min, speed_max, out):
    """Compiled closed-form inverse of the mixer for one vehicle; writes ``out`` and returns 1 if clipped."""
    total = u[0] / b
    yaw = u[3] / d
    pair13 = 0.5 * (total + yaw)
    pair24 = 0.5 * (total - yaw)
    roll = u[1] / (arm * b)
    pitch = u[2] / (arm * b)
    out[0] = 0.5 * (pair13 - pitch)
    out[2] = 0.5 * (pair13 + pitch)
    out[1] = 0.5 * (pair24 + roll)
    out[3] = 0.5 * (pair24 - roll)
    lo = speed_min * speed_min
    hi = speed_max * speed_max
    clipped = 0
    for i in range(4):
        s = out[i]
        if s < lo:
            s = lo
            clipped = 1
        elif s > hi:
            s = hi
            clipped = 1
        out[i] = np.sqrt(s)
    return clipped


@numba.njit(cache=True, error_model="numpy")
def inputs_of_speeds(o1, o2, o3, o4, b, d, arm):
    """Compiled forward mixer for one vehicle: ``U(Ω)`` as 4 scalars."""
    s1 = o1 * o1
    s2 = o2 * o2
    s3 = o3 * o3
    s4 = o4 * o4
    return b * (s1 + s2 + s3 + s4), arm * b * (s2 - s4), arm * b * (s3 - s1), d * (s1 - s2 + s3 - s4)


@numba.njit(cache=True, error_model="numpy")
def inputs_from_speeds(omega, b, d, arm, out):
    """Compiled forward mixer for one vehicle: ``out = U(Ω)``."""
    out[0], out[1], out[2], out[3] = inputs_of_speeds(omega[0], omega[1], omega[2], omega[3], b, d, arm)
