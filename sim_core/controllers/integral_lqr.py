"""Integral LQR (the paper's "ILQR"; named so because "iLQR" means iterative LQR elsewhere).

The linear model of :mod:`sim_core.controllers.lqr` is augmented with the integrals of the
chosen errors, ``ξ̇ = C ζ - ξ_ref``: position ``x, y, z`` (m·s) and yaw ``2 q3`` (rad·s, the yaw
error to first order); python-control's ``lqr`` solves the augmented Riccati equation with
Bryson weights for the integral states too. Integral action removes the steady-state error a
mass mismatch leaves under plain LQR (paper §5, "the error of ζ11 … can be diminished if an
integral filter is used").

With a motor lag the design is checked on the augmented model closed through the lag, and the
thrust's and the torques' R are raised apart as little as damps it
(:func:`sim_core.controllers.lqr.motor_lag_raises`): the presets' height loops need no raise, so
their height row of ``K`` (z, W and the z integral) is the ideal vehicle's and a 1 m height step
overshoots as on the ideal vehicle (Crazyflie 15 %, not the 32 % of U1's R raised with the
torques'; docs/DESIGN.md §9.4).

The compiled law is the LQR cascade with the integral columns of ``K`` added: position integrals
to the acceleration of the position loop, the yaw integral to the rate reference. The controller's
memory holds ``(ξx, ξy, ξz, ξψ)`` (forward Euler at the control rate; axes not integrated stay 0).

Anti-windup (``anti_windup``, on by default): while an axis's command is saturated — U1 for z;
the tilt limit, U2/U3 or the roll/pitch rate limit for x and y; U4 or the yaw-rate limit for yaw —
its integral is only updated when that shrinks it (conditional integration).
"""
from __future__ import annotations

import math
from typing import Literal

import numpy as np

from pydantic import Field, field_validator

from sim_core.compiled import allocation_free
from sim_core.controllers.base import DEFAULT_CONTEXT, INPUT_LIMITS_SIZE, Controller, DesignContext, clip_inputs
from sim_core.controllers.bryson import POSITION_MAX_M, merge_overrides
from sim_core.controllers.common import SCRATCH_YAW_TRIG, YAW_TRIG_SIZE, attitude_error, law_scratch
from sim_core.controllers import lqr
from sim_core.controllers.lqr import (INNER_LOOP_SIZE, INTEGRAL_AXES, LQR_PARAMETER_SIZE, OUTER_LOOP_SIZE,
                                      P_INNER, P_LIMITS, P_OUTER, P_YAW_RATE_FF, PositionControllerSettings,
                                      attitude_rate_loop, cascade_parameters, design_info, position_loop)
from sim_core.firmware import templates
from sim_core.controllers.firmware_adapter import FirmwareAdapter, c_array
from sim_core.layout import R_POSITION, R_YAW, R_YAW_RATE, X_POSITION, X_QUATERNION, Layout, is_set
from sim_core.tuning.space import INPUT_MAXIMA, INTEGRAL_MAXIMA, bryson_states
from sim_core.vehicle import V_MASS, VehicleParameters

KIND = 3
SEARCH_SPACE = bryson_states() + INPUT_MAXIMA + INTEGRAL_MAXIMA
"""What ``quadsat tune`` may vary: the LQR's Bryson maxima and those of the integrals."""

# Bryson limits of the integral states: the position or attitude limit held for this long.
INTEGRAL_TIME_S = 1.0

# Parameter vector: the LQR's, then 1.0 where the axis (x, y, z, yaw) is integrated, then the switch.
INTEGRAL_LQR_PARAMETERS = Layout(("lqr", LQR_PARAMETER_SIZE), ("axes", 4), ("anti_windup", 1))
P_AXES = INTEGRAL_LQR_PARAMETERS.offset("axes")
P_ANTI_WINDUP = INTEGRAL_LQR_PARAMETERS.offset("anti_windup")
INTEGRAL_LQR_PARAMETER_SIZE = INTEGRAL_LQR_PARAMETERS.size
# Memory: the integrals (ξx, ξy, ξz in m·s, ξψ in rad·s).
MEMORY = Layout(("integral_x", 1), ("integral_y", 1), ("integral_z", 1), ("integral_yaw", 1))
M_INTEGRAL_X = MEMORY.offset("integral_x")
M_INTEGRAL_YAW = MEMORY.offset("integral_yaw")
MEMORY_SIZE = MEMORY.size
# Working space of update_integrals: the heading reference as a quaternion and its attitude error.
INTEGRALS_SCRATCH = Layout(("q_yaw", 4), ("yaw_error", 3))
IS_Q_YAW = INTEGRALS_SCRATCH.offset("q_yaw")
IS_YAW_ERROR = INTEGRALS_SCRATCH.offset("yaw_error")
INTEGRALS_SCRATCH_SIZE = INTEGRALS_SCRATCH.size
# Working space of the law: the attitude reference, the position loop's force, the attitude error,
# then update_integrals' own.
SCRATCH = law_scratch("integral_lqr", ("q_des", 4), ("force", 3), ("attitude_error", 3),
                      ("integrals", INTEGRALS_SCRATCH_SIZE))
S_Q_DES = SCRATCH.offset("q_des")
S_FORCE = SCRATCH.offset("force")
S_ATTITUDE_ERROR = SCRATCH.offset("attitude_error")
S_INTEGRALS = SCRATCH.offset("integrals")


def integral_max_by_axis(tilt_max_deg: float, overrides: dict[str, float] | None,
                         axes: tuple[str, ...]) -> dict[str, float]:
    """Bryson limits of the integral states by axis: 1 m (x, y, z) or the tilt limit (yaw) held for

    Parameters
    ----------
    tilt_max_deg : float
        Tilt limit (deg).
    overrides : dict or None
        ``controller.integral_max``.
    axes : tuple of str
        The integrated axes.

    Returns
    -------
    dict of str to float
        m·s for x, y, z; rad·s for yaw.
    """
    defaults = {a: POSITION_MAX_M * INTEGRAL_TIME_S for a in ("x", "y", "z")}
    defaults["yaw"] = math.radians(tilt_max_deg) * INTEGRAL_TIME_S
    chosen = merge_overrides(defaults, overrides, "controller.integral_max")
    return {a: chosen[a] for a in axes}


class IntegralLqrSettings(PositionControllerSettings):
    """LQR augmented with integrals of position and yaw errors (Bryson weights for all states)."""

    type: Literal["integral_lqr"] = "integral_lqr"
    integral_axes: tuple[Literal["x", "y", "z", "yaw"], ...] = Field(
        ("z",), min_length=1,
        description="Errors integrated: any of x, y, z, yaw; default z only, the paper's ILQR (it integrates ζ11).")
    integral_max: dict[str, float] | None = Field(
        None, description="Bryson limits of the integrals by axis (m·s for x, y, z; rad·s for yaw); defaults: "
                          f"1 m × {INTEGRAL_TIME_S:g} s and tilt_max × {INTEGRAL_TIME_S:g} s.")
    anti_windup: bool = Field(True, description="Conditional integration while the axis is saturated.")

    @field_validator("integral_axes")
    @classmethod
    def _distinct(cls, v):
        if len(set(v)) != len(v):
            raise ValueError("integral_axes must not repeat an axis")
        return tuple(a for a in INTEGRAL_AXES if a in v)

    def resolved_integral_max(self, axes: tuple[str, ...] | None = None) -> dict[str, float]:
        """Integral limits by axis (of ``axes``, default ``integral_axes``), defaults merged with the overrides.

        Parameters
        ----------
        axes : tuple of str, optional
            Axes (default ``integral_axes``).

        Returns
        -------
        dict of str to float
            Limits by axis.
        """
        return integral_max_by_axis(self.tilt_max_deg, self.integral_max, self.integral_axes if axes is None else axes)

    def build(self, nominal: VehicleParameters, context: DesignContext = DEFAULT_CONTEXT) -> Controller:
        """The controller for ``nominal``: the augmented Bryson design and its cascade.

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
        params, design, cascade = cascade_parameters(self, nominal, context, INTEGRAL_LQR_PARAMETER_SIZE)
        for j, axis in enumerate(INTEGRAL_AXES):
            params[P_AXES + j] = float(axis in self.integral_axes)
        params[P_ANTI_WINDUP] = float(self.anti_windup)
        info = design_info(design, cascade, self, nominal)
        info["integral_max"] = self.resolved_integral_max()
        info["memory"] = ["integral_x_m_s", "integral_y_m_s", "integral_z_m_s", "integral_yaw_rad_s"]
        return Controller(KIND, nominal, params, memory_size=MEMORY_SIZE, info=info, name="integral_lqr")


@allocation_free
def _integrate(value, error, dt, saturated, anti_windup):
    """Forward-Euler step; while saturated only a step towards zero is taken."""
    step = error * dt
    if anti_windup and saturated and step * value >= 0.0:
        return value
    return value + step


@allocation_free
def update_integrals(x, ref, axes, anti_windup, dt, sat_xy, sat_z, sat_yaw, memory, scratch):
    """Advance the integrals ``memory[M_INTEGRAL_X..]`` of ``p - p_ref`` and of the yaw error
    (``memory``: the controller's memory, or a view of the 4 integral slots of another's).

    ``axes`` (4,) says which of x, y, z, yaw are integrated (1.0); ``sat_*`` whether that axis's
    command is saturated (anti-windup, when ``anti_windup``); ``scratch``: :data:`INTEGRALS_SCRATCH`.

    Parameters
    ----------
    x : ndarray, shape (17,)
        State.
    ref : ndarray, shape (15,)
        Reference sample.
    axes : ndarray, shape (4,)
        1.0 where x, y, z, yaw are integrated.
    anti_windup : bool
        Conditional integration.
    dt : float
        Control period (s).
    sat_xy, sat_z, sat_yaw : bool
        Whether the axis's command is saturated.
    memory : ndarray
        The integrals, updated.
    scratch : ndarray
        :data:`INTEGRALS_SCRATCH`.
    """
    for j in range(3):
        if is_set(axes[j]):
            memory[M_INTEGRAL_X + j] = _integrate(memory[M_INTEGRAL_X + j], x[X_POSITION + j] - ref[R_POSITION + j], dt,
                                                  sat_z if j == 2 else sat_xy, anti_windup)
    if is_set(axes[3]):
        # Yaw error: twice the z part of the error from the heading reference (pure yaw of ref[R_YAW]).
        c = math.cos(0.5 * ref[R_YAW])
        s = math.sin(0.5 * ref[R_YAW])
        q_yaw = scratch[IS_Q_YAW:IS_Q_YAW + 4]
        q_yaw[0] = c
        q_yaw[1] = 0.0
        q_yaw[2] = 0.0
        q_yaw[3] = s
        e = scratch[IS_YAW_ERROR:IS_YAW_ERROR + 3]
        attitude_error(x[X_QUATERNION:X_QUATERNION + 4], q_yaw, e)
        memory[M_INTEGRAL_YAW] = _integrate(memory[M_INTEGRAL_YAW], 2.0 * e[2], dt, sat_yaw, anti_windup)


@allocation_free
def law(t, x, ref, nominal, params, memory, dt, u, scratch):
    """Integral LQR cascade; updates ``memory = (ξx, ξy, ξz, ξψ)``; returns 1 if anything was clipped.

    ``scratch``: :data:`sim_core.controllers.common.SCRATCH` (this law's :data:`SCRATCH`, then the
    heading's sines and cosines kept at ``SCRATCH_YAW_TRIG``).

    Parameters
    ----------
    t, x, ref, nominal, params, memory, dt, u, scratch
        The law signature (:func:`sim_core.controllers.kernel.control_law_into`): time (s), state
        (17,), reference sample (15,), nominal vehicle vector, this controller's parameter vector
        (:data:`INTEGRAL_LQR_PARAMETERS`), its memory (:data:`MEMORY`, updated), control period (s), output ``U`` (4,), and the scratch
        (:data:`sim_core.controllers.common.SCRATCH`, this law's :data:`SCRATCH` first).

    Returns
    -------
    int
        1 if the command was clipped (or the tilt limited), else 0.
    """
    q_des = scratch[S_Q_DES:S_Q_DES + 4]
    m = M_INTEGRAL_X
    thrust, tilt_limited = position_loop(x, ref, nominal[V_MASS], params[P_OUTER:P_OUTER + OUTER_LOOP_SIZE],
                                         memory[m], memory[m + 1], memory[m + 2], q_des, scratch[S_FORCE:S_FORCE + 3],
                                         scratch[SCRATCH_YAW_TRIG:SCRATCH_YAW_TRIG + YAW_TRIG_SIZE])
    u[0] = thrust
    yaw_rate_ff = ref[R_YAW_RATE] if is_set(params[P_YAW_RATE_FF]) else 0.0
    rate_mask = attitude_rate_loop(x, q_des, params[P_INNER:P_INNER + INNER_LOOP_SIZE], yaw_rate_ff,
                                   memory[M_INTEGRAL_YAW], u, scratch[S_ATTITUDE_ERROR:S_ATTITUDE_ERROR + 3])
    u1 = u[0]
    u2 = u[1]
    u3 = u[2]
    u4 = u[3]
    clipped = clip_inputs(u, params[P_LIMITS:P_LIMITS + INPUT_LIMITS_SIZE])
    sat_z = u[0] != u1
    sat_xy = tilt_limited != 0 or u[1] != u2 or u[2] != u3 or (rate_mask & 3) != 0
    sat_yaw = u[3] != u4 or (rate_mask & 4) != 0
    update_integrals(x, ref, params[P_AXES:P_AXES + 4], is_set(params[P_ANTI_WINDUP]), dt, sat_xy, sat_z, sat_yaw,
                     memory, scratch[S_INTEGRALS:S_INTEGRALS + INTEGRALS_SCRATCH_SIZE])
    if clipped or tilt_limited or rate_mask:
        return 1
    return 0


# --- firmware export ---------------------------------------------------------------------------------
def firmware_constants(c: Controller) -> str:
    """The C constants: the LQR's (:func:`sim_core.controllers.lqr.firmware_constants`), the anti-windup
    switch and the integrated axes.

    Parameters
    ----------
    c : Controller
        A built integral LQR.

    Returns
    -------
    str
    """
    p = c.parameters
    return "\n".join([
        lqr.firmware_constants(c),
        f"#define QS_ANTI_WINDUP {int(p[P_ANTI_WINDUP] > 0.5)}",
        c_array("qs_integral_axes", "qs_real", p[P_AXES:P_AXES + 4], 4, "1 where the axis (x, y, z, yaw) is integrated"),
    ])


def firmware_test_memory(c: Controller, state: np.ndarray, reference: np.ndarray, scale: np.ndarray,
                         rng: np.random.Generator, run=None) -> np.ndarray:
    """Integrals the test inputs start from: normal, 0.05 (m·s, rad·s) times ``scale``.

    Parameters
    ----------
    c : Controller
    state : ndarray, shape (P, 13)
    reference : ndarray, shape (P, 15)
    scale : ndarray, shape (P,)
    rng : numpy.random.Generator
    run : callable, optional
        Unused.

    Returns
    -------
    ndarray, shape (P, memory_size)
    """
    return rng.normal(0, 0.05, (len(state), c.memory_size)) * scale[:, None]


FIRMWARE = FirmwareAdapter(title="integral LQR (Bryson weights) as its position/attitude/rate cascade",
                           laws=templates.INTEGRAL_LQR_LAW, constants=firmware_constants,
                           test_memory=firmware_test_memory)
"""How :mod:`sim_core.firmware` writes this controller as C."""
