"""The quadrotor as the satellite's loop sees it: the lag with which its acceleration follows a command.

In ``lab_forces: pass`` the satellite's GNC asks the quadrotor for an acceleration with no position
or velocity error (the reference is the measured state), so what closes the satellite's loop is
the transfer ``G(s) = a / a_cmd`` of the vehicle's attitude loop, motors and control period.
:func:`acceleration_lag_s` computes it from the vehicle's closed-loop model: the hover
linearisation (:mod:`sim_core.linearize`), the controller's own law linearised numerically
through its Python call path (the same compiled law the loop flies), the motor lag ``τ_m`` of the
vehicle's model as a first-order lag on the inputs, and half a control period for the zero-order
hold. The lag is the phase of ``G`` at a low frequency over that frequency (for a first-order lag
``1/(1 + τ s)`` it is τ; for a delay, the delay). A lag inside the attitude loop (the motors) hardly
changes that low-frequency lag (for ``L = k / (s (1 + τ s))`` the closed loop's first moment is
``1/k`` whatever τ) but it does cost phase near the satellite's crossover, so the stability bound
(:func:`sim_core.satellite.design.minimum_stable_time_scale`) uses the whole response, not the lag.
"""
from __future__ import annotations

import math

import numpy as np

from sim_core.controllers.base import Controller
from sim_core.layout import R_ACCELERATION, R_POSITION, R_QUATERNION, R_VELOCITY, REFERENCE_SIZE
from sim_core.linearize import Z_U, ZETA_POSITION, ZETA_VELOCITY, hover_linearization, state_from_zeta
from sim_core.satellite.design import VehicleResponse
from sim_core.scenario import Scenario
from sim_core.simulate import build_controller
from sim_core.vehicle import VehicleParameters

LAG_FREQUENCY_RAD_S = 0.1
"""Frequency at which the lag is read off the phase (lab rad/s): low, where ``phase ≈ −ω τ``."""
_STEP = 1e-6


def _law(controller: Controller, zeta: np.ndarray, acceleration: np.ndarray, dt: float) -> np.ndarray:
    """The controller's inputs at linear state ζ with the pass-mode reference (the measured p, v; ``acceleration`` as feed-forward)."""
    x = state_from_zeta(zeta)
    ref = np.zeros(REFERENCE_SIZE)
    ref[R_POSITION:R_POSITION + 3] = x[0, 0:3]
    ref[R_VELOCITY:R_VELOCITY + 3] = x[0, 3:6]
    ref[R_ACCELERATION:R_ACCELERATION + 3] = acceleration
    ref[R_QUATERNION] = 1.0  # heading 0
    memory = np.tile(controller.initial_memory(), (1, 1))
    return controller(0.0, x, ref, dt, memory)[0]


def closed_loop_model(controller: Controller, vehicle: VehicleParameters, control_period_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Linear closed loop ``ẋ = A x + B a_cmd``, ``a_x = C x + D a_cmd`` of the vehicle under its controller in pass mode.

    Parameters
    ----------
    controller : Controller
        Built for ``vehicle``.
    vehicle : VehicleParameters
        The vehicle's model (its motor time constant adds four input-lag states).
    control_period_s : float

    Returns
    -------
    (A, B, C, D)
        With ``B`` (n, 1) for the along-x acceleration command and ``C`` (1, n) the x acceleration.
    """
    lin = hover_linearization(vehicle)
    zero = np.zeros(12)
    a0 = np.zeros(3)
    k_state = np.zeros((4, 12))
    for i in range(12):
        d = np.zeros(12)
        d[i] = _STEP
        k_state[:, i] = (_law(controller, zero + d, a0, control_period_s) - _law(controller, zero - d, a0, control_period_s)) / (2 * _STEP)
    da = np.array([_STEP, 0.0, 0.0])
    k_acc = (_law(controller, zero, da, control_period_s) - _law(controller, zero, -da, control_period_s)) / (2 * _STEP)
    # The pass-mode reference is the measured position and velocity: the law does not depend on them,
    # and the acceleration does not either, so their integrator modes are left out (a minimal model).
    keep = [i for i in range(12) if i not in ZETA_POSITION + ZETA_VELOCITY]
    if np.abs(k_state[:, list(ZETA_POSITION + ZETA_VELOCITY)]).max() > 1e-6 * max(np.abs(k_state).max(), 1e-300) \
            or np.abs(lin.A[np.ix_(keep, list(ZETA_POSITION + ZETA_VELOCITY))]).max() > 0.0:
        keep = list(range(12))  # a law or model that does depend on them: keep every state
    out_row = lin.A[Z_U, keep]
    lin_a, lin_b, k_state = lin.A[np.ix_(keep, keep)], lin.B[keep], k_state[:, keep]
    m = len(keep)
    tau_m = vehicle.motor_time_constant_s
    if tau_m > 0.0:
        a = np.zeros((m + 4, m + 4))
        a[:m, :m] = lin_a
        a[:m, m:] = lin_b
        a[m:, :m] = k_state / tau_m
        a[m:, m:] = -np.eye(4) / tau_m
        b = np.zeros((m + 4, 1))
        b[m:, 0] = k_acc / tau_m
        c = np.concatenate([out_row, lin.B[Z_U]])[None, :]
        d = np.zeros((1, 1))
    else:
        a = lin_a + lin_b @ k_state
        b = (lin_b @ k_acc)[:, None]
        c = (out_row + lin.B[Z_U] @ k_state)[None, :]
        d = np.array([[lin.B[Z_U] @ k_acc]])
    return a, b, c, d


def acceleration_response(controller: Controller, vehicle: VehicleParameters, control_period_s: float) -> VehicleResponse:
    """The vehicle's acceleration response (:func:`closed_loop_model`), with half a control period of zero-order hold as a
    first-order Padé delay in series, and its lag (:func:`acceleration_lag_s`).

    Parameters
    ----------
    controller : Controller
    vehicle : VehicleParameters
    control_period_s : float

    Returns
    -------
    VehicleResponse
    """
    a, b, c, d = closed_loop_model(controller, vehicle, control_period_s)
    # e^{-s T/2} ≈ (1 − s T/4) / (1 + s T/4) ahead of the vehicle: state z, ż = (u − z)·4/T, u_v = 2 z − u.
    h = 4.0 / control_period_s
    k = a.shape[0]
    big_a = np.zeros((k + 1, k + 1))
    big_a[0, 0] = -h
    big_a[1:, 0] = 2.0 * b[:, 0]
    big_a[1:, 1:] = a
    big_b = np.zeros((k + 1, 1))
    big_b[0, 0] = h
    big_b[1:, 0] = -b[:, 0]
    big_c = np.zeros((1, k + 1))
    big_c[0, 0] = 2.0 * d[0, 0]
    big_c[0, 1:] = c[0]
    big_d = -d
    return VehicleResponse(big_a, big_b, big_c, big_d, acceleration_lag_s(controller, vehicle, control_period_s))


def acceleration_lag_s(controller: Controller, vehicle: VehicleParameters, control_period_s: float,
                       frequency_rad_s: float = LAG_FREQUENCY_RAD_S) -> float:
    """Lag (lab s) with which the vehicle's horizontal acceleration follows its command: ``−arg G(jω) / ω + T/2``.

    Parameters
    ----------
    controller : Controller
    vehicle : VehicleParameters
    control_period_s : float
        The controller's period T (its zero-order hold adds T/2).
    frequency_rad_s : float

    Returns
    -------
    float
    """
    a, b, c, d = closed_loop_model(controller, vehicle, control_period_s)
    w = frequency_rad_s
    g = (c @ np.linalg.solve(1j * w * np.eye(a.shape[0]) - a, b) + d)[0, 0]
    return float(-math.atan2(g.imag, g.real) / w + 0.5 * control_period_s)


def scenario_acceleration_response(scenario: Scenario) -> VehicleResponse:
    """:func:`acceleration_response` of a scenario's controller on its nominal vehicle at its control period.

    This is the one place the emulation builds the controller to model the vehicle.

    Parameters
    ----------
    scenario : Scenario

    Returns
    -------
    VehicleResponse
    """
    return acceleration_response(build_controller(scenario), scenario.nominal_vehicle, 1.0 / scenario.control_rate_hz)
