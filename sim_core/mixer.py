"""Mixer: collective inputs ``U = (U1, U2, U3, U4)`` <-> rotor speeds ``Ω1..Ω4``.

Plus layout (docs/DESIGN.md §6.2), rotor i at position r_i with thrust T_i = b Ω_i² along body +z:

- ``U1 = Σ T_i``                       total thrust.
- ``U2 = l b (Ω2² - Ω4²)``             roll: r × F of rotor 2 at +y is +l T2 about x, rotor 4 at -y is -l T4.
- ``U3 = l b (Ω3² - Ω1²)``             pitch: rotor 1 at +x gives (l,0,0) × (0,0,T1) = -l T1 about y; rotor 3 the opposite.
- ``U4 = d (Ω1² - Ω2² + Ω3² - Ω4²)``   yaw: rotors 1, 3 spin clockwise seen from above (spin vector -z); the
  air's drag on them points +z and reaches the body; rotors 2, 4 spin counter-clockwise and give -z.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from sim_core.compiled import allocation_free
from sim_core.vehicle import VehicleParameters


def mixing_matrix(vehicle: VehicleParameters) -> np.ndarray:
    """The 4x4 matrix ``M`` with ``U = M @ Ω²`` for the plus layout (docs/DESIGN.md §6.2).

    Parameters
    ----------
    vehicle : VehicleParameters
        Gives the thrust coefficient ``b`` (N·s²/rad²), drag-torque coefficient ``d``
        (N·m·s²/rad²) and arm length ``l`` (m).

    Returns
    -------
    ndarray, shape (4, 4)
        Rows ``U1`` (total thrust, N) and ``U2``, ``U3``, ``U4`` (roll, pitch, yaw torque about
        the body axes, N·m) per squared rotor speed (rad²/s²).
    """
    b, d, l = vehicle.thrust_coefficient, vehicle.drag_coefficient, vehicle.arm_length_m
    return np.array([
        [b, b, b, b],
        [0.0, l * b, 0.0, -l * b],
        [-l * b, 0.0, l * b, 0.0],
        [d, -d, d, -d],
    ])


def rotor_speeds_to_inputs(rotor_speeds_rad_s: ArrayLike, vehicle: VehicleParameters) -> np.ndarray:
    """Collective inputs ``U = M Ω²`` produced by rotor speeds (static thrust and drag torque only).

    Parameters
    ----------
    rotor_speeds_rad_s : array_like, shape (..., 4)
        Rotor speeds ``Ω1..Ω4``, rad/s.
    vehicle : VehicleParameters
        The plant (mixing coefficients, see :func:`mixing_matrix`).

    Returns
    -------
    ndarray, shape (..., 4)
        ``(U1 N, U2 N·m, U3 N·m, U4 N·m)``, body frame.
    """
    omega = np.asarray(rotor_speeds_rad_s, dtype=float)
    return (omega**2) @ mixing_matrix(vehicle).T


def hover_torque_authority(vehicle: VehicleParameters) -> tuple[float, float]:
    """Torque available around hover without giving up thrust: ``(U2max = U3max, U4max)`` (N·m).

    From hover (every rotor at ``Ω_h² = m g / (4 b)``) a torque is made by raising one group of
    rotors' squared speed by ``δ`` and lowering the other group's by ``δ``, which keeps ``U1``;
    ``δ`` is bounded by the nearer speed limit, ``δ_max = min(Ω_max² - Ω_h², Ω_h² - Ω_min²)``.
    Roll uses rotors 2 and 4 (``U2 = l b (Ω2² - Ω4²)``), so ``U2max = 2 l b δ_max`` (pitch the same);
    yaw uses all four (``U4 = d (Ω1² - Ω2² + Ω3² - Ω4²)``), so ``U4max = 4 d δ_max``.
    For the OS4: 0.379 N·m and 0.079 N·m (the opposite-rotor-at-zero figures are 0.556 and 0.116).

    Parameters
    ----------
    vehicle : VehicleParameters
        The plant (hover speed, rotor speed limits, ``b``, ``d``, arm length).

    Returns
    -------
    roll_pitch_torque_nm : float
        ``U2max = U3max``, N·m.
    yaw_torque_nm : float
        ``U4max``, N·m.
    """
    hover = vehicle.hover_rotor_speed_rad_s**2
    delta = min(vehicle.rotor_speed_max_rad_s**2 - hover, hover - vehicle.rotor_speed_min_rad_s**2)
    return (2.0 * vehicle.arm_length_m * vehicle.thrust_coefficient * delta, 4.0 * vehicle.drag_coefficient * delta)


def inputs_to_rotor_speeds(inputs: ArrayLike, vehicle: VehicleParameters) -> tuple[np.ndarray, np.ndarray]:
    """Rotor speeds for collective inputs ``U`` by the thrust-priority allocation of :func:`speeds_from_inputs`.

    Parameters
    ----------
    inputs : array_like, shape (..., 4)
        Requested ``(U1 N, U2 N·m, U3 N·m, U4 N·m)``.
    vehicle : VehicleParameters
        The plant (mixing coefficients and rotor speed limits).

    Returns
    -------
    rotor_speeds_rad_s : ndarray, shape (..., 4)
        Allocated rotor speeds within ``[rotor_speed_min, rotor_speed_max]``, rad/s.
    saturated : ndarray of bool, shape (...)
        True where a speed limit bound (the delivered U then differs from the request).
    """
    u = np.asarray(inputs, dtype=float)
    flat = np.ascontiguousarray(u.reshape(-1, 4))
    speeds = np.empty_like(flat)
    saturated = np.zeros(len(flat), dtype=bool)
    for i in range(len(flat)):
        saturated[i] = speeds_from_inputs(flat[i], vehicle.thrust_coefficient, vehicle.drag_coefficient,
                                          vehicle.arm_length_m, vehicle.rotor_speed_min_rad_s,
                                          vehicle.rotor_speed_max_rad_s, speeds[i]) != 0
    return speeds.reshape(u.shape), saturated.reshape(u.shape[:-1])


@allocation_free
def speeds_from_inputs(u, b, d, arm, speed_min, speed_max, out):
    """Rotor speeds for ``U`` with thrust priority (one vehicle, compiled).

    Within the speed range this is the exact inverse of the mixer. When a rotor would leave the
    range the allocation gives up, in this order (as PX4's multicopter mixer does):

    1. yaw: only the largest fraction ``k ∈ [0, 1]`` of ``U4`` that keeps every rotor in range is
       kept (yaw moves the rotor pairs against each other, so it never changes ``U1``);
    2. collective thrust, only as far as needed to fit roll and pitch: ``U1`` is moved to the
       nearest value at which the roll/pitch spread fits;
    3. roll and pitch, scaled down together, only when their spread alone exceeds the range.

    So a yaw demand never lowers the delivered thrust, and thrust is given up only for attitude.

    Parameters
    ----------
    u : ndarray, shape (4,)
        Requested ``(U1 N, U2 N·m, U3 N·m, U4 N·m)``.
    b : float
        Thrust coefficient, N·s²/rad².
    d : float
        Drag-torque coefficient, N·m·s²/rad².
    arm : float
        Arm length, m.
    speed_min, speed_max : float
        Rotor speed limits, rad/s.
    out : ndarray, shape (4,)
        Written with the rotor speeds, rad/s.

    Returns
    -------
    int
        1 if a speed limit bound (the delivered ``U`` differs from ``u``), else 0.
    """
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
    inside = True
    for i in range(4):
        if out[i] < lo or out[i] > hi:
            inside = False
    if inside:
        for i in range(4):
            out[i] = np.sqrt(out[i])
        return 0
    # Squared speeds as collective + roll/pitch + yaw parts.
    collective = 0.25 * total
    r0 = -0.5 * pitch
    r1 = 0.5 * roll
    r2 = 0.5 * pitch
    r3 = -0.5 * roll
    r_max = max(max(r0, r1), max(r2, r3))
    r_min = min(min(r0, r1), min(r2, r3))
    spread = r_max - r_min
    if spread > hi - lo:
        scale = (hi - lo) / spread
        r0 *= scale
        r1 *= scale
        r2 *= scale
        r3 *= scale
        r_max *= scale
        r_min *= scale
    collective = min(max(collective, lo - r_min), hi - r_max)
    out[0] = collective + r0
    out[1] = collective + r1
    out[2] = collective + r2
    out[3] = collective + r3
    y = 0.25 * yaw
    k = 1.0
    for i in range(4):
        yi = y if i % 2 == 0 else -y
        if yi > 0.0:
            k = min(k, (hi - out[i]) / yi)
        elif yi < 0.0:
            k = min(k, (lo - out[i]) / yi)
    k = max(k, 0.0)
    for i in range(4):
        yi = y if i % 2 == 0 else -y
        s = min(max(out[i] + k * yi, lo), hi)
        out[i] = np.sqrt(s)
    return 1


@allocation_free
def inputs_of_speeds(o1, o2, o3, o4, b, d, arm):
    """Compiled forward mixer for one vehicle: ``U(Ω)`` as 4 scalars.

    Parameters
    ----------
    o1, o2, o3, o4 : float
        Rotor speeds, rad/s.
    b : float
        Thrust coefficient, N·s²/rad².
    d : float
        Drag-torque coefficient, N·m·s²/rad².
    arm : float
        Arm length, m.

    Returns
    -------
    tuple of 4 float
        ``(U1 N, U2 N·m, U3 N·m, U4 N·m)`` as in :func:`mixing_matrix`.
    """
    s1 = o1 * o1
    s2 = o2 * o2
    s3 = o3 * o3
    s4 = o4 * o4
    return b * (s1 + s2 + s3 + s4), arm * b * (s2 - s4), arm * b * (s3 - s1), d * (s1 - s2 + s3 - s4)


@allocation_free
def inputs_from_speeds(omega, b, d, arm, out):
    """Compiled forward mixer for one vehicle, written into ``out``: ``out = U(Ω)``.

    Parameters
    ----------
    omega : ndarray, shape (4,)
        Rotor speeds, rad/s.
    b : float
        Thrust coefficient, N·s²/rad².
    d : float
        Drag-torque coefficient, N·m·s²/rad².
    arm : float
        Arm length, m.
    out : ndarray, shape (4,)
        Written with ``(U1 N, U2 N·m, U3 N·m, U4 N·m)``.
    """
    out[0], out[1], out[2], out[3] = inputs_of_speeds(omega[0], omega[1], omega[2], omega[3], b, d, arm)
