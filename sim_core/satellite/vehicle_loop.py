"""The quadrotor as the satellite's loop sees it: the lag with which its acceleration follows a command.

In ``lab_forces: pass`` the satellite's GNC asks the quadrotor for an acceleration with no position
or velocity error (the reference is the measured state), so what closes the satellite's loop is
the transfer ``G(s) = a / a_cmd`` of the vehicle's attitude loop, motors and control period.
:func:`acceleration_lag_s` computes it from the vehicle's closed-loop model: the hover
linearisation (:mod:`sim_core.linearize`), the controller's own law linearised numerically
through its Python call path (the same compiled law the loop flies), the motor lag ``τ_m`` of the
vehicle's model as a first-order lag on the inputs, and half a control period for the zero-order
hold. The lag is the phase of ``G`` at a low frequency over that frequency (for a first-order lag
``1/(1 + τ s)`` it is τ; for a delay, the delay).
"""
from __future__ import annotations

import math

import numpy as np

from sim_core.controllers.base import Controller
from sim_core.linearize import Z_U, hover_linearization, state_from_zeta
from sim_core.scenario import Scenario
from sim_core.simulate import build_controller
from sim_core.vehicle import VehicleParameters

LAG_FREQUENCY_RAD_S = 0.1
"""Frequency at which the lag is read off the phase (lab rad/s): low, where ``phase ≈ −ω τ``."""
_STEP = 1e-6


def _law(controller: Controller, zeta: np.ndarray, acceleration: np.ndarray, dt: float) -> np.ndarray:
    """The controller's inputs at linear state ζ with the pass-mode reference (the measured p, v; ``acceleration`` as feed-forward)."""
    x = state_from_zeta(zeta)
    ref = np.zeros(15)
    ref[0:3] = x[0, 0:3]
    ref[3:6] = x[0, 3:6]
    ref[6:9] = acceleration
    ref[11] = 1.0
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
    tau_m = vehicle.motor_time_constant_s
    if tau_m > 0.0:
        a = np.zeros((16, 16))
        a[:12, :12] = lin.A
        a[:12, 12:] = lin.B
        a[12:, :12] = k_state / tau_m
        a[12:, 12:] = -np.eye(4) / tau_m
        b = np.zeros((16, 1))
        b[12:, 0] = k_acc / tau_m
    else:
        a = lin.A + lin.B @ k_state
        b = (lin.B @ k_acc)[:, None]
    return a, b, a[Z_U:Z_U + 1, :], b[Z_U:Z_U + 1, :]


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


def scenario_acceleration_lag_s(scenario: Scenario) -> float:
    """:func:`acceleration_lag_s` of a scenario's controller on its nominal vehicle at its control period.

    Parameters
    ----------
    scenario : Scenario

    Returns
    -------
    float
    """
    return acceleration_lag_s(build_controller(scenario), scenario.nominal_vehicle, 1.0 / scenario.control_rate_hz)
