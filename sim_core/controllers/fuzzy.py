"""Fuzzy attitude control (paper §4, docs/DESIGN.md §9.5) under a selectable position loop.

Structure
---------
- **position loop** (selectable, ``outer_loop``): the thrust ``U1`` and the attitude reference
  ``q_des`` come from the shared compiled position loop
  (:func:`sim_core.controllers.common.position_loop`), with either

  - ``"lqr"``: the position and velocity gains of the Bryson LQR design (exactly the outer loop
    the LQR controller runs, same ``zeta_max``/``u_max`` overrides), or
  - ``"pd"``: diagonal PD gains ``position_kp_1_s2``, ``position_kd_1_s``: the law of the
    cascaded-PD outer loop (:mod:`sim_core.controllers.common`: ``m (a_ref + kp e_p + kd e_v + g e3)``,
    tilt limited, attitude from the force direction), run through the same shared loop.

  Velocity and acceleration feed-forward are on by default here (the LQR's are off, as in the
  paper): see "Defaults" below.

- **fuzzy attitude loop**, per body axis ``i`` (roll, pitch, yaw):

  - attitude error ``e_i = -2 [q_des* ⊗ q]_i`` (rad; the rotation that takes the vehicle to the
    reference, about body axis i, to first order);
  - its rate ``ė_i = ω_des,i - ω_i`` (rad/s), where ``ω_des`` is the body rate of the attitude
    reference (finite difference of ``q_des`` over one control period, clipped to
    ``body_rate_max_rad_s``; ``rate_feedforward: false`` uses ``ω_des = 0``);
  - normalised inputs ``k_e,i e_i`` and ``k_ė,i ė_i`` (the normalising gains
    ``error_gain_1_rad``, ``rate_gain_s_rad``; beyond ±1 the extreme sets saturate);
  - torque ``U_{1+i} = output_gain_i × U_max,i × S(k_e,i e_i, k_ė,i ė_i)`` where ``S`` is the
    49-rule Mamdani surface of :mod:`sim_core.controllers.fuzzy_surface` (|S| ≤ 1), compiled
    once to a ``surface_grid_size``² table and interpolated bilinearly, and ``U_max,i`` the
    axis limit (:func:`~sim_core.controllers.bryson.effective_input_limits`).

Near zero the surface has slope ≈ 1 (1.39 inside the central cell, exactly 1 between the set
peaks along each axis), so the loop behaves like a PD law with ``Kp ≈ output_gain U_max k_e / I``
and ``Kd ≈ output_gain U_max k_ė / I`` that saturates smoothly at the axis limit.

Memory: the previous attitude reference ``q_des`` (4), a flag saying it is set (1), and the
integrals of the ``integral_lqr`` outer loop (x, y, z and an unused yaw slot).

Design for the motor lag
------------------------
The gains are sized per unit of the axis limit, so the small-signal loop is as stiff as the
vehicle's torque authority is large for its inertia, and nothing in the rule base knows the motor
lag. At build time (:func:`motor_lag_design`, ``motor_lag_design: true`` by default), when the
nominal vehicle has a motor lag ``τ_m``, each axis group (roll and pitch together, yaw) is slowed
in time by its own factor ``s`` (``output_gain × s`` and ``error_gain × s``: stiffness ∝ s²,
damping ∝ s, the axis keeps its own damping ratio) until the linear loop near hover closed through
the lag (:func:`linear_gain`: position loop and rate feed-forward included, at the surface slopes
1 and 1.39 it has near zero) is damped by at least 0.2: the LQR family's rule
(:func:`sim_core.controllers.lqr.motor_lag_damping`). ``info["motor_lag_design"]`` reports the
factors and damping ratios; the flown gains go into the parameters (and the firmware export).

Defaults
--------
Set: ``k_e = 3 /rad`` on every axis (full scale at 19.1°), ``k_ė = 0.4 s/rad`` roll/pitch and
``1 s/rad`` yaw, ``output_gain`` 1. Flown, measured with motor lag on (the presets as they are,
rotor drag included; physics 1 kHz, control 100 Hz):

- **OS4** (τ_m = 0.05 s; 0.379 N·m roll/pitch, 0.079 N·m yaw around hover,
  :func:`sim_core.mixer.hover_torque_authority`): roll/pitch slowed to ``s = 0.9`` (the gains as set
  close the lagged loop at damping 0.18; flown 0.21), yaw as set: small-signal ``Kp ≈ 123 s⁻²``,
  ``Kd ≈ 18 s⁻¹`` (ζ ≈ 0.8 without the lag) in roll and pitch, ``Kp ≈ 18 s⁻²``, ``Kd ≈ 6.1 s⁻¹``
  (ζ ≈ 0.7) in yaw. A 30° heading step (attitude-only mode) reaches 90 % in 0.77 s and settles
  within 2 % in 0.94 s with 0.6 % overshoot (the LQR: 0.78 s, 1.44 s, 2.3 %); a 1 m horizontal
  step settles (2 %) in 4.3 s with 0.01 % overshoot.
- **Crazyflie** (τ_m = 0.072 s against a small inertia): the gains as set damp the lagged loop by
  0.04 only: a hover from (0.1, -0.1, -0.1) m off rings up and flies away at 7.6 s, and a 1 m step
  diverges too. Roll/pitch are slowed to ``s = 0.21``
  (``output_gain`` 0.21, ``k_e`` 0.62 /rad; damping 0.21), yaw as set: ``Kp ≈ 47 s⁻²``,
  ``Kd ≈ 30 s⁻¹`` roll/pitch, ``Kp ≈ 92 s⁻²``, ``Kd ≈ 31 s⁻¹`` yaw. The 30° heading step reaches
  90 % in 0.64 s and settles in 1.08 s without overshoot (the LQR: 1.36 s, 2.85 s, 3.7 %); a 1 m
  horizontal step settles in 5.1 s with 0.02 % overshoot and ends 0.3 mm off after 10 s.
- On the ideal OS4 (``IDEAL_OVERRIDES``: no lag, no aerodynamics) nothing is slowed: ``Kp ≈ 152 s⁻²``,
  ``Kd ≈ 20 s⁻¹`` roll/pitch, and the heading step takes 0.72 s (90 %), 1.4 s (2 %), 3.6 %.

Phase lag on the paper-style circle (r = 1 m, 10 s per lap, 40 s, from a point on the circle;
measured with ``quadsat compare``, which shares the outer-loop settings), motor lag and rotor drag
on: without feed-forward (the paper's LQR setting) the OS4's LQR lags 45.3° at 84.4 % of the
radius using 1382.79 J and the fuzzy attitude loop cannot change that (45.5°, 83.4 %, 1382.71 J):
the attitude loop is much faster than the lap, so the lag is the position loop's. With velocity
and acceleration feed-forward (this controller's defaults) the fuzzy controller lags 2.65° at
95.6 % of the radius using 1384.16 J, the LQR 2.44° at 96.6 % using 1384.33 J; the shortfall is the
rotor drag, which the position loop does not feed forward (with the motor lag alone and no drag:
fuzzy -0.02° at 99.97 %, LQR -0.45° at 100.8 %). The Crazyflie is alike: 47.2° at 83.2 % (LQR
46.9°, 84.5 %) without feed-forward, 2.50° at 95.5 % (LQR 2.20°, 96.9 %) with it, 61.15 J a run.
On the ideal OS4 both track with feed-forward (fuzzy 0.01° at 100.0 %, 1381.28 J; LQR -0.45° at
100.8 %, 1381.39 J).
"""
from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any, Literal

import numpy as np
from pydantic import Field, field_validator

from sim_core import quaternion
from sim_core.compiled import allocation_free
from sim_core.controllers.base import (DEFAULT_CONTEXT, INPUT_LIMITS_SIZE, L_TORQUE_MAX, Controller, DesignContext,
                                       clip_inputs, input_limits_info)
from sim_core.controllers.bryson import effective_input_limits
from sim_core.controllers.common import (OUTER_ATTITUDE_ONLY, OUTER_LOOP_SIZE, SCRATCH_YAW_TRIG, YAW_TRIG_SIZE,
                                         attitude_error, attitude_only, law_scratch, outer_loop_block, position_loop)
from sim_core.controllers.fuzzy_surface import DEFAULT_GRID_SIZE, SET_NAMES, bilinear, build_rule_base, fuzzy_surface
from sim_core.controllers.integral_lqr import (INTEGRALS_SCRATCH_SIZE, integral_max_by_axis, update_integrals)
from sim_core.controllers.lqr import (INTEGRAL_AXES, MOTOR_LAG_MIN_DAMPING, PositionControllerSettings, cascade_gains,
                                      design_lqr, motor_lag_damping, position_loop_parameters)
from sim_core.firmware import templates
from sim_core.controllers.firmware_adapter import FirmwareAdapter, c_array, c_literal, outer_constants
from sim_core.layout import X_BODY_RATE, X_QUATERNION, Layout, is_set
from sim_core.linearize import ZETA_POSITION, ZETA_QUATERNION, ZETA_RATES, ZETA_VELOCITY, hover_linearization
from sim_core.tuning.space import TunableParameter, bryson_outer, gain
from sim_core.vehicle import GRAVITY_M_S2, V_MASS, VehicleParameters

KIND = 4
SEARCH_SPACE = (
    gain("error_gain.roll_pitch", "error_gain_1_rad", (0, 1), "1/rad", "normalising gain of the roll/pitch error"),
    gain("error_gain.yaw", "error_gain_1_rad", (2,), "1/rad", "normalising gain of the heading error"),
    gain("rate_gain.roll_pitch", "rate_gain_s_rad", (0, 1), "s/rad", "normalising gain of the roll/pitch error rate"),
    gain("rate_gain.yaw", "rate_gain_s_rad", (2,), "s/rad", "normalising gain of the heading error rate"),
    TunableParameter("output_gain.roll_pitch", "output_gain", (0, 1), "1", "roll/pitch torque at full output "
                     "(fraction of the axis limit)", log=False, relative=None, absolute=(0.2, 1.0), limits=(1e-3, 1.0)),
    TunableParameter("output_gain.yaw", "output_gain", (2,), "1", "yaw torque at full output (fraction of the axis "
                     "limit)", log=False, relative=None, absolute=(0.2, 1.0), limits=(1e-3, 1.0)),
    *bryson_outer((("outer_loop", "lqr"),)),
    gain("position_kp.xy", "position_kp_1_s2", (0, 1), "1/s²", "PD outer loop: horizontal stiffness",
         (("outer_loop", "pd"),)),
    gain("position_kp.z", "position_kp_1_s2", (2,), "1/s²", "PD outer loop: height stiffness", (("outer_loop", "pd"),)),
    gain("position_kd.xy", "position_kd_1_s", (0, 1), "1/s", "PD outer loop: horizontal damping",
         (("outer_loop", "pd"),)),
    gain("position_kd.z", "position_kd_1_s", (2,), "1/s", "PD outer loop: height damping", (("outer_loop", "pd"),)),
)
"""What ``quadsat tune`` may vary: the fuzzy gains, and the outer loop's Bryson maxima or PD gains."""
Vector3 = tuple[float, float, float]

# --- parameter layout -----------------------------------------------------------------------------
# Fixed part of the parameter vector; the G*G surface (row-major, error index first) follows at P_TABLE.
PARAMETERS = Layout(("outer", OUTER_LOOP_SIZE),      # position loop block (common.position_loop)
                    ("limits", INPUT_LIMITS_SIZE),   # [U1min, U1max, U2max, U3max, U4max]
                    ("error_gain", 3),               # k_e (1/rad)
                    ("rate_gain", 3),                # k_ė (s/rad)
                    ("output_gain", 3),              # fraction of the axis limit at |S| = 1
                    ("rate_max", 1),                 # body-rate limit of ω_des (rad/s)
                    ("rate_ff", 1),                  # 1.0: ω_des from the attitude reference's motion
                    ("integral_axes", 4),            # 1.0 where x, y, z are integrated (outer_loop integral_lqr)
                    ("anti_windup", 1),              # 1.0: conditional integration while saturated
                    ("grid_size", 1))                # G
P_OUTER = PARAMETERS.offset("outer")
P_LIMITS = PARAMETERS.offset("limits")
P_ERROR_GAIN = PARAMETERS.offset("error_gain")
P_RATE_GAIN = PARAMETERS.offset("rate_gain")
P_OUTPUT_GAIN = PARAMETERS.offset("output_gain")
P_RATE_MAX = PARAMETERS.offset("rate_max")
P_RATE_FF = PARAMETERS.offset("rate_ff")
P_INTEGRAL_AXES = PARAMETERS.offset("integral_axes")
P_ANTI_WINDUP = PARAMETERS.offset("anti_windup")
P_GRID_SIZE = PARAMETERS.offset("grid_size")
P_TABLE = PARAMETERS.size
# Memory: the previous attitude reference, whether it is set, and the integrals (x, y, z, yaw slot
# unused) of the integral LQR outer loop.
MEMORY = Layout(("q_des_prev", 4), ("q_des_set", 1), ("integrals", 4))
M_Q_DES_PREV = MEMORY.offset("q_des_prev")
M_Q_DES_SET = MEMORY.offset("q_des_set")
M_INTEGRALS = MEMORY.offset("integrals")
MEMORY_SIZE = MEMORY.size
# Working space of fuzzy_attitude: the attitude error, the reference's rate, that rate in the body frame.
ATTITUDE_SCRATCH = Layout(("attitude_error", 3), ("rate_desired", 3), ("rate_desired_body", 3))
AS_ATTITUDE_ERROR = ATTITUDE_SCRATCH.offset("attitude_error")
AS_RATE_DESIRED = ATTITUDE_SCRATCH.offset("rate_desired")
AS_RATE_DESIRED_BODY = ATTITUDE_SCRATCH.offset("rate_desired_body")
ATTITUDE_SCRATCH_SIZE = ATTITUDE_SCRATCH.size
# Working space of the law: the attitude reference, the position loop's force, then fuzzy_attitude's
# and update_integrals' own.
SCRATCH = law_scratch("fuzzy", ("q_des", 4), ("force", 3), ("attitude", ATTITUDE_SCRATCH_SIZE),
                      ("integrals", INTEGRALS_SCRATCH_SIZE))
S_Q_DES = SCRATCH.offset("q_des")
S_FORCE = SCRATCH.offset("force")
S_ATTITUDE = SCRATCH.offset("attitude")
S_INTEGRALS = SCRATCH.offset("integrals")


@functools.lru_cache(maxsize=4)
def built_rules(universe_points: int = 31) -> tuple[tuple[str, ...], ...]:
    """The rule base as scikit-fuzzy holds it: ``rules[i][j]`` is the torque set of "error is set i AND rate is set j".

    Parameters
    ----------
    universe_points : int
        Points of the universes of the system read back (the rules do not depend on them).

    Returns
    -------
    tuple of tuple of str
        7 x 7 set names, read back from :func:`sim_core.controllers.fuzzy_surface.build_rule_base`
        (once per process).
    """
    index = {name: k for k, name in enumerate(SET_NAMES)}
    rules = [[""] * len(SET_NAMES) for _ in SET_NAMES]
    for rule in build_rule_base(universe_points).rules:
        terms = {t.parent.label: t.label for t in rule.antecedent_terms}
        (consequent,) = rule.consequent
        rules[index[terms["error"]]][index[terms["rate"]]] = consequent.term.label
    return tuple(tuple(row) for row in rules)


class FuzzySettings(PositionControllerSettings):
    """Fuzzy attitude controller: 7 sets per input, 49 Mamdani rules, centroid, lookup surface."""

    type: Literal["fuzzy"] = "fuzzy"
    outer_loop: Literal["lqr", "integral_lqr", "pd"] = Field(
        "lqr", description="Position loop giving thrust and attitude reference: the Bryson LQR's, the integral "
                           "LQR's (integrals of integral_axes, removes steady offsets) or a PD.")
    integral_axes: tuple[Literal["x", "y", "z"], ...] = Field(
        ("z",), min_length=1, description="integral_lqr outer loop: position errors integrated (default z, the "
                                          "paper's); the fuzzy attitude loop has no yaw integral.")
    integral_max: dict[str, float] | None = Field(
        None, description="integral_lqr outer loop: Bryson limits of the integrals (m·s), as integral_lqr's.")
    anti_windup: bool = Field(True, description="integral_lqr outer loop: conditional integration while saturated.")
    position_kp_1_s2: Vector3 = Field((2.25, 2.25, 4.0), description="PD outer loop: position stiffness (1/s²).")
    position_kd_1_s: Vector3 = Field((2.7, 2.7, 4.0), description="PD outer loop: position damping (1/s).")
    error_gain_1_rad: Vector3 = Field(
        (3.0, 3.0, 3.0),
        description="Normalising gain of the attitude error per axis (1/rad): full scale at 1/gain (19.1° by default).")
    rate_gain_s_rad: Vector3 = Field(
        (0.4, 0.4, 1.0),
        description="Normalising gain of the attitude-error rate per axis (s/rad): full scale at 1/gain.")
    output_gain: Vector3 = Field((1.0, 1.0, 1.0), description="Torque at full output, as a fraction of the axis limit (0, 1].")
    velocity_feedforward: bool = Field(True, description="Regulate v - v_ref instead of v (the LQR's default is off).")
    acceleration_feedforward: bool = Field(True, description="Add the reference acceleration (the LQR's default is off).")
    rate_feedforward: bool = Field(True, description="Use the attitude reference's own rate in the error rate.")
    motor_lag_design: bool = Field(
        True, description="With a motor lag on the nominal vehicle, slow the roll/pitch and the yaw loop down "
                          "(output_gain and error_gain × s per group, s = 1, 0.9, 0.81, …) until the loop closed "
                          "through the lag is damped by at least 0.2 (as the LQR raises R); false flies the gains "
                          "as given.")
    surface_grid_size: int = Field(DEFAULT_GRID_SIZE, ge=7, le=201,
                                   description="Breakpoints per input of the lookup surface; (G-1) divisible by 6 "
                                               "puts the set peaks on breakpoints (most accurate).")

    @field_validator("error_gain_1_rad", "rate_gain_s_rad", "position_kp_1_s2", "position_kd_1_s")
    @classmethod
    def _positive(cls, v):
        if any(not math.isfinite(g) or g < 0 for g in v):
            raise ValueError("gains must be finite and non-negative")
        return v

    @field_validator("integral_axes")
    @classmethod
    def _distinct_axes(cls, v):
        if len(set(v)) != len(v):
            raise ValueError("integral_axes must not repeat an axis")
        return tuple(a for a in INTEGRAL_AXES if a in v)

    def resolved_integral_max(self, axes: tuple[str, ...] | None = None) -> dict[str, float]:
        """Integral limits by axis (``integral_lqr`` outer loop), as :class:`IntegralLqrSettings`.

        Parameters
        ----------
        axes : tuple of str, optional
            Axes (default ``integral_axes``).

        Returns
        -------
        dict of str to float
            Limits by axis (m·s).
        """
        return integral_max_by_axis(self.tilt_max_deg, self.integral_max, self.integral_axes if axes is None else axes)

    @field_validator("output_gain")
    @classmethod
    def _fraction(cls, v):
        if any(not math.isfinite(g) or g <= 0 or g > 1 for g in v):
            raise ValueError("each entry must be in (0, 1] (a fraction of the axis torque limit)")
        return v

    def outer_loop_block(self, nominal: VehicleParameters,
                         context: DesignContext = DEFAULT_CONTEXT) -> tuple[np.ndarray, dict[str, Any]]:
        """The position-loop parameter block and its design facts.

        Parameters
        ----------
        nominal : VehicleParameters
            The vehicle the design assumes.
        context : DesignContext
            The reference's heading at t = 0 (LQR outer loops) and type (``attitude_mode="auto"``).

        Returns
        -------
        block : ndarray, shape (OUTER_LOOP_SIZE,)
            :data:`sim_core.controllers.common.OUTER`.
        facts : dict
            Gains (and LQR eigenvalues) reported in the controller's ``info``.
        """
        block, facts, _ = self.outer_loop_design(nominal, context)
        return block, facts

    def outer_loop_design(self, nominal: VehicleParameters, context: DesignContext = DEFAULT_CONTEXT
                          ) -> tuple[np.ndarray, dict[str, Any], PositionLoopModel]:
        """The position-loop block, its design facts and its linear model about hover.

        Parameters
        ----------
        nominal : VehicleParameters
            The vehicle the design assumes.
        context : DesignContext
            The reference's heading at t = 0 (LQR outer loops) and type (``attitude_mode="auto"``).

        Returns
        -------
        block : ndarray, shape (OUTER_LOOP_SIZE,)
            :data:`sim_core.controllers.common.OUTER`.
        facts : dict
            Gains (and LQR eigenvalues) reported in the controller's ``info``.
        model : PositionLoopModel
            The hover model (with the integral states of an ``integral_lqr`` outer loop) and the
            acceleration the loop asks for per state, for :func:`motor_lag_design`.

        Raises
        ------
        ParameterError
            An uncontrollable linearisation or a bad weight override (LQR outer loops).
        """
        block, facts, model = self._outer_loop_design(nominal, context)
        block[OUTER_ATTITUDE_ONLY] = float(attitude_only(self.attitude_mode, context.reference_type))
        return block, facts, model

    def _outer_loop_design(self, nominal: VehicleParameters, context: DesignContext
                           ) -> tuple[np.ndarray, dict[str, Any], PositionLoopModel]:
        if self.outer_loop in ("lqr", "integral_lqr"):
            axes = self.integral_axes if self.outer_loop == "integral_lqr" else ()
            design = design_lqr(nominal, self, context.initial_yaw_rad, integral_axes=axes)
            cascade = cascade_gains(design)
            block = position_loop_parameters(design, self, cascade)
            facts = {"position_gain_1_s2": cascade.position_gain_1_s2.tolist(),
                     "velocity_gain_1_s": cascade.velocity_gain_1_s.tolist(),
                     "lqr_closed_loop_eigenvalues": [[float(e.real), float(e.imag)] for e in design.closed_loop_eigenvalues]}
            if axes:
                facts["integral_axes"] = list(axes)
                facts["integral_gain_1_s3"] = cascade.integral_gain_1_s3.tolist()
            acceleration = _acceleration_rows(design.A.shape[0], cascade.position_gain_1_s2, cascade.velocity_gain_1_s)
            for j, axis in enumerate(axes):
                acceleration[:, 12 + j] = -cascade.integral_gain_1_s3[:, "xyz".index(axis)]
            return block, facts, PositionLoopModel(design.A, design.B, acceleration, float(design.yaw_rad))
        kp = np.diag(self.position_kp_1_s2)
        kd = np.diag(self.position_kd_1_s)
        block = outer_loop_block(kp, kd, math.radians(self.tilt_max_deg), self.velocity_feedforward,
                                 self.acceleration_feedforward, reference_tilt_feedforward=True)
        lin = hover_linearization(nominal, context.initial_yaw_rad, "relative")
        model = PositionLoopModel(lin.A, lin.B, _acceleration_rows(12, kp, kd), float(context.initial_yaw_rad))
        return block, {"position_gain_1_s2": kp.tolist(), "velocity_gain_1_s": kd.tolist()}, model

    def build(self, nominal: VehicleParameters, context: DesignContext = DEFAULT_CONTEXT) -> Controller:
        """The controller for ``nominal``: its position loop, the lookup surface and the gains.

        With a motor lag on ``nominal`` and ``motor_lag_design`` on, the attitude gains flown are
        :func:`motor_lag_design`'s (reported under ``info["motor_lag_design"]``), else the settings'.

        Parameters
        ----------
        nominal : VehicleParameters
            The vehicle the design assumes.
        context : DesignContext
            The reference's heading at t = 0 (LQR outer loops) and type (``attitude_mode="auto"``).

        Returns
        -------
        Controller

        Raises
        ------
        ParameterError
            An uncontrollable linearisation or a bad weight override (LQR outer loops).
        """
        block, outer_facts, model = self.outer_loop_design(nominal, context)
        table = fuzzy_surface(self.surface_grid_size)
        limits = effective_input_limits(nominal)
        lag = motor_lag_design(self, nominal, model, table, limits)
        output_gain, error_gain = lag.output_gain, lag.error_gain_1_rad
        params = np.concatenate([
            PARAMETERS.pack(outer=block, limits=limits, error_gain=error_gain,
                            rate_gain=self.rate_gain_s_rad, output_gain=output_gain,
                            rate_max=self.body_rate_max_rad_s, rate_ff=self.rate_feedforward,
                            integral_axes=[float(self.outer_loop == "integral_lqr" and a in self.integral_axes)
                                           for a in INTEGRAL_AXES],
                            anti_windup=self.anti_windup, grid_size=self.surface_grid_size),
            table.ravel(),
        ])
        inertia = np.diag(nominal.inertia)
        slope = 1.0
        torque_max = output_gain * limits[2:5]
        info = {
            "settings": self.model_dump(mode="json"),
            "outer_loop": {"type": self.outer_loop, **outer_facts},
            "input_limits": input_limits_info(limits),
            "sets": list(SET_NAMES),
            "rules": [list(row) for row in built_rules()],
            "surface_grid_size": self.surface_grid_size,
            "motor_lag_design": lag.info(),
            # Small-signal equivalent PD gains per axis (surface slope 1 between the set peaks).
            "equivalent_attitude_kp_1_s2": (slope * torque_max * error_gain / inertia).tolist(),
            "equivalent_attitude_kd_1_s": (slope * torque_max * np.asarray(self.rate_gain_s_rad) / inertia).tolist(),
            "memory": ["q_des_prev_0", "q_des_prev_1", "q_des_prev_2", "q_des_prev_3", "q_des_prev_set",
                       "integral_x_m_s", "integral_y_m_s", "integral_z_m_s", "unused"],
        }
        return Controller(KIND, nominal, params, memory_size=MEMORY_SIZE, info=info, name="fuzzy")


# --- design for the motor lag ------------------------------------------------------------------------
MOTOR_LAG_TIME_STEP = 0.9     # each slow-down multiplies an axis group's time scale s by this
MOTOR_LAG_MAX_STEPS = 30      # s >= 0.9³⁰ ≈ 0.042 (an attitude axis at most ~24 x slower)
AXIS_GROUPS = ((0, 1), (2,))  # slowed together: roll and pitch; yaw (as quadsat tune groups them)


@dataclasses.dataclass(frozen=True)
class PositionLoopModel:
    """The hover model a fuzzy controller's position loop is designed on, and what that loop asks for.

    Attributes
    ----------
    A, B : ndarray, shape (n, n), (n, 4)
        Linear model in the paper's ζ order (:mod:`sim_core.linearize`), with the integral states of
        an ``integral_lqr`` outer loop after the 12 (n = 12 + their number).
    acceleration : ndarray, shape (3, n)
        Inertial acceleration (x, y, z; m/s²) the position loop asks for per unit state, about a
        still hover reference: ``a = acceleration @ x``.
    yaw_rad : float
        Heading of the hover point (rad).
    """

    A: np.ndarray
    B: np.ndarray
    acceleration: np.ndarray
    yaw_rad: float


def _acceleration_rows(n: int, position_gain: np.ndarray, velocity_gain: np.ndarray) -> np.ndarray:
    """``a = -Kp p - Kv v`` as rows on an ``n``-state ζ vector."""
    rows = np.zeros((3, n))
    rows[:, list(ZETA_POSITION)] = -np.asarray(position_gain)
    rows[:, list(ZETA_VELOCITY)] = -np.asarray(velocity_gain)
    return rows


def surface_slopes_at_zero(table: np.ndarray) -> tuple[float, float]:
    """Slopes ``∂S/∂error`` and ``∂S/∂rate`` of the interpolated surface at the origin.

    Parameters
    ----------
    table : ndarray, shape (G, G)
        The surface (:func:`sim_core.controllers.fuzzy_surface.fuzzy_surface`).

    Returns
    -------
    tuple of float
        The slopes the compiled law's bilinear interpolation has at (0, 0) (1.39 on the default
        97 × 97 table: the central cell; the surface's slope is 1 between the set peaks).
    """
    size = table.shape[0]
    flat = np.ascontiguousarray(table, dtype=float).ravel()
    delta = 1e-6
    interpolate = bilinear.py_func
    error = (interpolate(flat, size, delta, 0.0) - interpolate(flat, size, -delta, 0.0)) / (2.0 * delta)
    rate = (interpolate(flat, size, 0.0, delta) - interpolate(flat, size, 0.0, -delta)) / (2.0 * delta)
    return float(error), float(rate)


def linear_gain(model: PositionLoopModel, mass_kg: float, attitude_gain_nm_rad: np.ndarray,
                rate_gain_nm_s: np.ndarray, rate_feedforward: bool) -> np.ndarray:
    """The fuzzy controller near hover as ``δU = -K x``: position loop, then a PD law per body axis.

    Near hover the law is: thrust ``δU1 = m a_z``; attitude reference (relative quaternion vector
    part) ``e_des = G⁻¹ a_xy`` with ``a_xy = G e`` the horizontal acceleration a tilt ``e`` gives
    (heading held); torque ``U_{1+i} = k_q,i 2 (e_des,i - q_i) + k_ω,i (ω_des,i - ω_i)`` with
    ``ω_des = 2 ė_des`` (the finite difference of the law, in the continuous limit; zero without
    rate feed-forward), where ``ė_des = G⁻¹ ȧ_xy`` and ``ȧ = acceleration @ A x`` (at hover the
    inputs do not move the horizontal velocity, so ``B`` adds nothing).

    Parameters
    ----------
    model : PositionLoopModel
        The hover model and the position loop's acceleration rows.
    mass_kg : float
        Nominal mass (the law's gravity feed-forward mass).
    attitude_gain_nm_rad, rate_gain_nm_s : ndarray, shape (3,)
        Torque per radian of attitude error and per rad/s of rate error, per body axis: the
        surface's slope × ``output_gain`` × axis limit × ``error_gain`` (``rate_gain``).
    rate_feedforward : bool
        Whether ``ω_des`` is the attitude reference's rate.

    Returns
    -------
    ndarray, shape (4, n)
        ``K`` on the model's state.
    """
    A = model.A
    n = A.shape[0]
    c, s = math.cos(model.yaw_rad), math.sin(model.yaw_rad)
    tilt_to_acceleration = GRAVITY_M_S2 * 2.0 * np.array([[s, c], [-c, s]])
    acceleration_to_tilt = np.linalg.inv(tilt_to_acceleration)
    acceleration = model.acceleration
    attitude_reference = np.zeros((3, n))
    attitude_reference[0:2] = acceleration_to_tilt @ acceleration[0:2]
    attitude_reference_rate = np.zeros((3, n))
    if rate_feedforward:
        attitude_reference_rate[0:2] = acceleration_to_tilt @ (acceleration[0:2] @ A)
    attitude = np.zeros((3, n))
    rate = np.zeros((3, n))
    for i in range(3):
        attitude[i, ZETA_QUATERNION[i]] = 1.0
        rate[i, ZETA_RATES[i]] = 1.0
    torque = (np.asarray(attitude_gain_nm_rad)[:, None] * 2.0 * (attitude_reference - attitude)
              + np.asarray(rate_gain_nm_s)[:, None] * (2.0 * attitude_reference_rate - rate))
    K = np.zeros((4, n))
    K[0] = -mass_kg * acceleration[2]
    K[1:4] = -torque
    return K


@dataclasses.dataclass(frozen=True)
class MotorLagDesign:
    """The attitude gains a fuzzy controller flies, and how the motor lag chose them.

    Attributes
    ----------
    time_scale : ndarray, shape (3,)
        ``s`` per body axis in (0, 1] (roll and pitch alike): the axis runs ``1/s`` times slower than
        the settings' (1: unchanged).
    output_gain : ndarray, shape (3,)
        ``output_gain × s`` (fraction of the axis limit).
    error_gain_1_rad : ndarray, shape (3,)
        ``error_gain_1_rad × s`` (1/rad).
    damping_ratio : float or None
        Least damping ratio of the linear loop closed through the lag with these gains, the least
        over the surface's slopes near zero (None without a lag).
    damping_ratio_as_set : float or None
        The same with the settings' gains.
    motor_time_constant_s : float
        The nominal vehicle's ``τ_m``.
    slopes : tuple of float
        Surface slopes the damping was checked at.
    """

    time_scale: np.ndarray
    output_gain: np.ndarray
    error_gain_1_rad: np.ndarray
    damping_ratio: float | None
    damping_ratio_as_set: float | None
    motor_time_constant_s: float
    slopes: tuple[float, ...]

    def info(self) -> dict[str, Any]:
        """The design as JSON-ready facts for the controller's ``info``.

        Returns
        -------
        dict
        """
        return {"time_scale": self.time_scale.tolist(), "output_gain": self.output_gain.tolist(),
                "error_gain_1_rad": self.error_gain_1_rad.tolist(), "damping_ratio": self.damping_ratio,
                "damping_ratio_as_set": self.damping_ratio_as_set, "min_damping_ratio": MOTOR_LAG_MIN_DAMPING,
                "motor_time_constant_s": self.motor_time_constant_s, "surface_slopes": list(self.slopes)}


def lagged_damping(settings: FuzzySettings, nominal: VehicleParameters, model: PositionLoopModel,
                   limits: np.ndarray, output_gain: np.ndarray, error_gain_1_rad: np.ndarray,
                   slopes: tuple[float, ...]) -> float:
    """Least damping ratio of the linear fuzzy loop closed through the nominal motor lag.

    Parameters
    ----------
    settings : FuzzySettings
        Rate gains and the rate feed-forward switch.
    nominal : VehicleParameters
        The vehicle (mass, ``τ_m`` > 0).
    model : PositionLoopModel
    limits : ndarray, shape (5,)
        :func:`~sim_core.controllers.bryson.effective_input_limits`.
    output_gain, error_gain_1_rad : ndarray, shape (3,)
        The gains checked.
    slopes : tuple of float
        Slopes of the surface the loop is checked at (the least damping over them).

    Returns
    -------
    float
        :func:`sim_core.controllers.lqr.motor_lag_damping` of :func:`linear_gain` (negative when
        unstable).
    """
    torque_max = np.asarray(output_gain) * limits[2:5]
    worst = math.inf
    for slope in slopes:
        K = linear_gain(model, nominal.mass_kg, slope * torque_max * np.asarray(error_gain_1_rad),
                        slope * torque_max * np.asarray(settings.rate_gain_s_rad), settings.rate_feedforward)
        worst = min(worst, motor_lag_damping(model.A, model.B, K, nominal.motor_time_constant_s))
    return worst


def motor_lag_design(settings: FuzzySettings, nominal: VehicleParameters, model: PositionLoopModel,
                     table: np.ndarray, limits: np.ndarray) -> MotorLagDesign:
    """Slow the attitude loop down in time until the loop closed through the motor lag is damped.

    The fuzzy gains are sized per unit of the axis limit, so on a vehicle with much authority for
    its inertia and a slow motor (the Crazyflie: τ_m = 0.072 s) the settings' loop rings against
    the lag and diverges. With ``τ_m > 0`` (and ``motor_lag_design`` on), each axis group (roll
    and pitch together, yaw) is slowed by its own ``s`` = 1, 0.9, 0.81, … (``output_gain × s`` and
    ``error_gain × s``: stiffness ∝ s², damping ∝ s, so the axis keeps its own damping ratio and
    its frequencies scale by ``s``; the rate's full scale is kept, the error's widens and the torque
    used shrinks to ``s`` of the limit) until the linear loop (:func:`linear_gain`, position loop
    included) closed through the lag ``U̇_a = (U - U_a)/τ_m`` has a least damping ratio of at least
    :data:`~sim_core.controllers.lqr.MOTOR_LAG_MIN_DAMPING` (0.2, the LQR's rule) at every slope
    the surface has near zero (1 between the set peaks, :func:`surface_slopes_at_zero` at the
    origin). The pairs of slow-downs are tried by their total number of steps, fewest first, and
    of the first total that reaches it the best-damped pair is kept; if none down to 0.9³⁰ does,
    the best-damped pair seen.

    Parameters
    ----------
    settings : FuzzySettings
    nominal : VehicleParameters
        The vehicle the design assumes.
    model : PositionLoopModel
        From :meth:`FuzzySettings.outer_loop_design`.
    table : ndarray, shape (G, G)
        The surface flown.
    limits : ndarray, shape (5,)
        :func:`~sim_core.controllers.bryson.effective_input_limits` of ``nominal``.

    Returns
    -------
    MotorLagDesign
    """
    output_gain = np.asarray(settings.output_gain, dtype=float)
    error_gain = np.asarray(settings.error_gain_1_rad, dtype=float)
    tau = nominal.motor_time_constant_s
    slopes = tuple(sorted({1.0, *surface_slopes_at_zero(table)}))
    if tau <= 0.0 or not settings.motor_lag_design:
        damping = lagged_damping(settings, nominal, model, limits, output_gain, error_gain, slopes) if tau > 0.0 else None
        return MotorLagDesign(np.ones(3), output_gain, error_gain, damping, damping, tau, slopes)
    as_set = lagged_damping(settings, nominal, model, limits, output_gain, error_gain, slopes)
    best_scale, best_damping = np.ones(3), as_set
    for total in range(1, len(AXIS_GROUPS) * MOTOR_LAG_MAX_STEPS + 1):
        if best_damping >= MOTOR_LAG_MIN_DAMPING:
            break
        for first in range(max(0, total - MOTOR_LAG_MAX_STEPS), min(total, MOTOR_LAG_MAX_STEPS) + 1):
            scale = np.ones(3)
            for group, steps in zip(AXIS_GROUPS, (first, total - first)):
                scale[list(group)] = MOTOR_LAG_TIME_STEP ** steps
            damping = lagged_damping(settings, nominal, model, limits, output_gain * scale, error_gain * scale, slopes)
            if damping > best_damping:
                best_scale, best_damping = scale, damping
    return MotorLagDesign(best_scale, output_gain * best_scale, error_gain * best_scale, best_damping, as_set, tau,
                          slopes)


# --- compiled law ------------------------------------------------------------------------------------
@allocation_free
def desired_rate(q_des, memory, dt, rate_max, w_out):
    """Body rate of the attitude reference (its own frame) from the previous reference in ``memory``.

    ``ω_des = 2 vec(q_prev* ⊗ q_des) / dt`` (shorter way round), each component clipped to
    ``rate_max``; zero on the first call. Stores ``q_des`` for the next call.

    Parameters
    ----------
    q_des : ndarray, shape (4,)
        Attitude reference.
    memory : ndarray
        The controller's memory (:data:`MEMORY`), updated.
    dt : float
        Control period (s).
    rate_max : float
        Rate limit (rad/s).
    w_out : ndarray, shape (3,)
        Output rate (rad/s).
    """
    m = M_Q_DES_PREV
    if is_set(memory[M_Q_DES_SET]) and dt > 0.0:
        p0, p1, p2, p3 = memory[m], memory[m + 1], memory[m + 2], memory[m + 3]
        d0 = p0 * q_des[0] + p1 * q_des[1] + p2 * q_des[2] + p3 * q_des[3]
        d1 = p0 * q_des[1] - p1 * q_des[0] - p2 * q_des[3] + p3 * q_des[2]
        d2 = p0 * q_des[2] + p1 * q_des[3] - p2 * q_des[0] - p3 * q_des[1]
        d3 = p0 * q_des[3] - p1 * q_des[2] + p2 * q_des[1] - p3 * q_des[0]
        sign = 1.0 if d0 >= 0.0 else -1.0
        w_out[0] = 2.0 * sign * d1 / dt
        w_out[1] = 2.0 * sign * d2 / dt
        w_out[2] = 2.0 * sign * d3 / dt
        for i in range(3):
            if w_out[i] > rate_max:
                w_out[i] = rate_max
            elif w_out[i] < -rate_max:
                w_out[i] = -rate_max
    else:
        w_out[0] = 0.0
        w_out[1] = 0.0
        w_out[2] = 0.0
    for i in range(4):
        memory[m + i] = q_des[i]
    memory[M_Q_DES_SET] = 1.0


@allocation_free
def fuzzy_attitude(x, q_des, params, memory, dt, u, scratch):
    """The fuzzy attitude loop: writes ``u[1:4]`` for the attitude reference ``q_des``

    Parameters
    ----------
    x : ndarray, shape (17,)
        State.
    q_des : ndarray, shape (4,)
        Attitude reference.
    params : ndarray
        :data:`PARAMETERS` and the surface.
    memory : ndarray
        :data:`MEMORY`, updated.
    dt : float
        Control period (s).
    u : ndarray, shape (4,)
        Output: ``u[1:4]``.
    scratch : ndarray
        :data:`ATTITUDE_SCRATCH`.
    """
    e = scratch[AS_ATTITUDE_ERROR:AS_ATTITUDE_ERROR + 3]
    w_des = scratch[AS_RATE_DESIRED:AS_RATE_DESIRED + 3]
    w_body = scratch[AS_RATE_DESIRED_BODY:AS_RATE_DESIRED_BODY + 3]
    qe0 = attitude_error(x[X_QUATERNION:X_QUATERNION + 4], q_des, e)
    if is_set(params[P_RATE_FF]):
        desired_rate(q_des, memory, dt, params[P_RATE_MAX], w_des)
    else:
        for i in range(3):
            w_des[i] = 0.0
    # ω_des in the body frame: rotate by the error quaternion q_e = (qe0, e), ω_b = q_e* ⊗ ω ⊗ q_e.
    ex, ey, ez = e[0], e[1], e[2]
    # t = 2 (e × ω); ω_b = ω - qe0 t + e × t  (rotation by the conjugate of q_e)
    tx = 2.0 * (ey * w_des[2] - ez * w_des[1])
    ty = 2.0 * (ez * w_des[0] - ex * w_des[2])
    tz = 2.0 * (ex * w_des[1] - ey * w_des[0])
    w_body[0] = w_des[0] - qe0 * tx + (ey * tz - ez * ty)
    w_body[1] = w_des[1] - qe0 * ty + (ez * tx - ex * tz)
    w_body[2] = w_des[2] - qe0 * tz + (ex * ty - ey * tx)
    size = int(params[P_GRID_SIZE])
    table = params[P_TABLE:P_TABLE + size * size]
    for i in range(3):
        error = -2.0 * e[i]
        rate = w_body[i] - x[X_BODY_RATE + i]
        s = bilinear(table, size, params[P_ERROR_GAIN + i] * error, params[P_RATE_GAIN + i] * rate)
        u[1 + i] = params[P_OUTPUT_GAIN + i] * params[P_LIMITS + L_TORQUE_MAX + i] * s


@allocation_free
def law(t, x, ref, nominal, params, memory, dt, u, scratch):
    """Position loop, then the fuzzy attitude loop; returns 1 if anything was clipped.

    ``scratch``: :data:`sim_core.controllers.common.SCRATCH` (this law's :data:`SCRATCH`, then the
    heading's sines and cosines kept at ``SCRATCH_YAW_TRIG``).

    Parameters
    ----------
    t, x, ref, nominal, params, memory, dt, u, scratch
        The law signature (:func:`sim_core.controllers.kernel.control_law_into`): time (s), state
        (17,), reference sample (15,), nominal vehicle vector, this controller's parameter vector
        (:data:`PARAMETERS`), its memory (:data:`MEMORY`, updated), control period (s), output ``U`` (4,), and the scratch
        (:data:`sim_core.controllers.common.SCRATCH`, this law's :data:`SCRATCH` first).

    Returns
    -------
    int
        1 if the command was clipped (or the tilt limited), else 0.
    """
    q_des = scratch[S_Q_DES:S_Q_DES + 4]
    m = M_INTEGRALS
    thrust, tilt_limited = position_loop(x, ref, nominal[V_MASS], params[P_OUTER:P_OUTER + OUTER_LOOP_SIZE],
                                         memory[m], memory[m + 1], memory[m + 2], q_des, scratch[S_FORCE:S_FORCE + 3],
                                         scratch[SCRATCH_YAW_TRIG:SCRATCH_YAW_TRIG + YAW_TRIG_SIZE])
    u[0] = thrust
    fuzzy_attitude(x, q_des, params, memory, dt, u, scratch[S_ATTITUDE:S_ATTITUDE + ATTITUDE_SCRATCH_SIZE])
    u1 = u[0]
    u2 = u[1]
    u3 = u[2]
    clipped = clip_inputs(u, params[P_LIMITS:P_LIMITS + INPUT_LIMITS_SIZE])
    sat_xy = tilt_limited != 0 or u[1] != u2 or u[2] != u3
    update_integrals(x, ref, params[P_INTEGRAL_AXES:P_INTEGRAL_AXES + 4], is_set(params[P_ANTI_WINDUP]), dt, sat_xy,
                     u[0] != u1, False, memory[m:m + 4], scratch[S_INTEGRALS:S_INTEGRALS + INTEGRALS_SCRATCH_SIZE])
    if clipped or tilt_limited:
        return 1
    return 0


# --- firmware export ---------------------------------------------------------------------------------
def firmware_constants(c: Controller) -> str:
    """The C constants: the position loop, the fuzzy gains and switches, and the lookup surface.

    Parameters
    ----------
    c : Controller
        A built fuzzy controller.

    Returns
    -------
    str
    """
    p = c.parameters
    size = int(p[P_GRID_SIZE])
    table = p[P_TABLE:P_TABLE + size * size]
    return "\n".join([
        outer_constants(p, P_OUTER),
        "/* --- fuzzy attitude loop -------------------------------------------------------------------- */",
        c_array("qs_error_gain", "qs_real", p[P_ERROR_GAIN:P_ERROR_GAIN + 3], 3,
                "normalising gain of the attitude error per axis (1/rad)"),
        c_array("qs_rate_gain", "qs_real", p[P_RATE_GAIN:P_RATE_GAIN + 3], 3,
                "normalising gain of the error rate per axis (s/rad)"),
        c_array("qs_output_gain", "qs_real", p[P_OUTPUT_GAIN:P_OUTPUT_GAIN + 3], 3,
                "torque at full output as a fraction of the axis limit"),
        f"#define QS_RATE_MAX_RAD_S {c_literal(p[P_RATE_MAX])}",
        f"#define QS_RATE_FEEDFORWARD {int(p[P_RATE_FF] > 0.5)}",
        f"#define QS_FUZZY_GRID_SIZE {size}",
        f"#define QS_ANTI_WINDUP {int(p[P_ANTI_WINDUP] > 0.5)}",
        f"#define QS_MEMORY_INTEGRALS {M_INTEGRALS}",
        c_array("qs_integral_axes", "qs_real", p[P_INTEGRAL_AXES:P_INTEGRAL_AXES + 4], 4,
                "1 where the axis (x, y, z; yaw unused) is integrated by the integral LQR outer loop"),
        c_array("qs_fuzzy_table", "QS_TABLE_REAL", table, 8,
                f"fuzzy surface S(error, rate) on [-1, 1]^2, {size} x {size} breakpoints "
                "linspace(-1, 1), row-major, error index first (49 Mamdani rules, centroid; scikit-fuzzy)"),
    ])


def firmware_test_memory(c: Controller, state: np.ndarray, reference: np.ndarray, scale: np.ndarray,
                         rng: np.random.Generator, run) -> np.ndarray:
    """Memory the test inputs start from: the previous attitude reference and the integrals.

    The previous attitude reference is this step's own (from one run of the law), turned slightly
    (rates within and beyond the rate limit), or not yet set; the integrals are normal, 0.05 m·s
    times ``scale``, on the integrated axes.

    Parameters
    ----------
    c : Controller
    state : ndarray, shape (P, 13)
    reference : ndarray, shape (P, 15)
    scale : ndarray, shape (P,)
    rng : numpy.random.Generator
    run : callable
        ``run(c, full_state (17,), reference (15,), memory)`` runs the compiled law once.

    Returns
    -------
    ndarray, shape (P, memory_size)
    """
    n = len(state)
    memory = np.zeros((n, c.memory_size))
    full = np.zeros(17)
    for i in range(n):
        probe = np.zeros(c.memory_size)
        full[:13] = state[i]
        run(c, full, reference[i], probe)
        turn = rng.normal(0, 0.005, 3) * (20.0 if rng.random() < 0.2 else 1.0)
        small = np.concatenate([[1.0], 0.5 * turn])
        memory[i, M_Q_DES_PREV:M_Q_DES_PREV + 4] = quaternion.normalize(
            quaternion.multiply(probe[M_Q_DES_PREV:M_Q_DES_PREV + 4], small))
        memory[i, M_Q_DES_SET] = 0.0 if rng.random() < 0.15 else 1.0
    if np.any(c.parameters[P_INTEGRAL_AXES:P_INTEGRAL_AXES + 4] > 0.5):
        memory[:, M_INTEGRALS:M_INTEGRALS + 3] = rng.normal(0, 0.05, (n, 3)) * scale[:, None]
    return memory


FIRMWARE = FirmwareAdapter(title="fuzzy attitude controller (49 Mamdani rules as a lookup surface) under the "
                                 "position loop", laws=templates.FUZZY_LAW, constants=firmware_constants,
                           test_memory=firmware_test_memory)
"""How :mod:`sim_core.firmware` writes this controller as C."""
