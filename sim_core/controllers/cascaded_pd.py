"""Cascaded PD: position PD -> thrust vector -> attitude reference -> attitude PD.

The simple baseline of the sim_core issue; the outer loop is the shared position loop of every
position controller (:func:`sim_core.controllers.common.position_loop`) with diagonal gains.
"""
from __future__ import annotations

import math
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from sim_core.compiled import allocation_free
from sim_core.controllers.base import (DEFAULT_CONTEXT, INPUT_LIMITS_SIZE, Controller, DesignContext, clip_inputs,
                                       default_input_limits)
from sim_core.controllers.common import (OUTER_LOOP_SIZE, SCRATCH_YAW_TRIG, YAW_TRIG_SIZE, attitude_error,
                                         attitude_only, law_scratch, outer_loop_block, position_loop)
from sim_core.errors import ParameterError
from sim_core.layout import X_BODY_RATE, X_QUATERNION, Layout
from sim_core.rigid_body import rate_cross_momentum
from sim_core.vehicle import V_INERTIA, V_MASS, VehicleParameters

KIND = 1
Vector3 = tuple[float, float, float]

# Parameter vector: the shared position loop (diagonal gains, reference velocity always used, no
# reference-tilt term), then the attitude PD and the input limits.
PARAMETERS = Layout(("outer", OUTER_LOOP_SIZE), ("attitude_kp", 3), ("attitude_kd", 3), ("limits", INPUT_LIMITS_SIZE))
P_OUTER = PARAMETERS.offset("outer")
P_ATTITUDE_KP = PARAMETERS.offset("attitude_kp")
P_ATTITUDE_KD = PARAMETERS.offset("attitude_kd")
P_LIMITS = PARAMETERS.offset("limits")
# Working space of the law: the attitude reference, the position loop's force, the attitude error.
SCRATCH = law_scratch("pd", ("q_des", 4), ("force", 3), ("attitude_error", 3))
S_Q_DES = SCRATCH.offset("q_des")
S_FORCE = SCRATCH.offset("force")
S_ATTITUDE_ERROR = SCRATCH.offset("attitude_error")


class CascadedPDSettings(BaseModel):
    """Gains of the cascaded PD controller (per axis x, y, z)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    type: Literal["pd"] = "pd"
    position_kp_1_s2: Vector3 = Field((2.25, 2.25, 4.0), description="Position stiffness (1/s²).")
    position_kd_1_s: Vector3 = Field((2.7, 2.7, 4.0), description="Position damping (1/s).")
    attitude_kp_1_s2: Vector3 = Field((144.0, 144.0, 36.0), description="Attitude stiffness (1/s², per rad of 2·q_e).")
    attitude_kd_1_s: Vector3 = Field((21.6, 21.6, 12.0), description="Body-rate damping (1/s).")
    tilt_max_deg: float = Field(30.0, ge=0.1, lt=90, description="Tilt limit of the attitude reference (deg).")
    acceleration_feedforward: bool = Field(True, description="Add the reference acceleration.")
    attitude_mode: Literal["auto", "position", "attitude"] = Field(
        "auto", description="attitude: track the reference quaternion and hold only the height (the paper's "
                            "attitude step); position: the position loop sets the attitude; auto: attitude on "
                            "attitude_step references.")

    def build(self, nominal: VehicleParameters, context: DesignContext = DEFAULT_CONTEXT) -> Controller:
        """The controller for ``nominal``.

        Parameters
        ----------
        nominal : VehicleParameters
            The vehicle the design assumes (its mass, inertia and input limits).
        context : DesignContext
            The reference's type (``attitude_mode="auto"``).

        Returns
        -------
        Controller

        Raises
        ------
        ParameterError
            A gain that is negative or not finite.
        """
        for field in ("position_kp_1_s2", "position_kd_1_s", "attitude_kp_1_s2", "attitude_kd_1_s"):
            if any(g < 0 or not math.isfinite(g) for g in getattr(self, field)):
                raise ParameterError(field, "gains must be finite and non-negative")
        outer = outer_loop_block(self.position_kp_1_s2, self.position_kd_1_s, math.radians(self.tilt_max_deg),
                                 velocity_feedforward=True, acceleration_feedforward=self.acceleration_feedforward,
                                 reference_tilt_feedforward=False,
                                 attitude_only=attitude_only(self.attitude_mode, context.reference_type))
        params = PARAMETERS.pack(outer=outer, attitude_kp=self.attitude_kp_1_s2, attitude_kd=self.attitude_kd_1_s,
                                 limits=default_input_limits(nominal))
        return Controller(KIND, nominal, params, info=self.model_dump(), name="pd")


@allocation_free
def law(t, x, ref, nominal, params, memory, dt, u, scratch):
    """Shared position loop, then attitude PD with ``ω × Iω`` cancelled; 1 if U was clipped.

    ``scratch``: :data:`sim_core.controllers.common.SCRATCH` (this law's :data:`SCRATCH`, then the
    heading's sines and cosines kept at ``SCRATCH_YAW_TRIG``).

    Parameters
    ----------
    t, x, ref, nominal, params, memory, dt, u, scratch
        The law signature (:func:`sim_core.controllers.kernel.control_law_into`): time (s), state
        (17,), reference sample (15,), nominal vehicle vector, this controller's parameter vector
        (:data:`PARAMETERS`), its memory (none), control period (s), output ``U`` (4,), and the scratch
        (:data:`sim_core.controllers.common.SCRATCH`, this law's :data:`SCRATCH` first).

    Returns
    -------
    int
        1 if the command was clipped (or the tilt limited), else 0.
    """
    q_des = scratch[S_Q_DES:S_Q_DES + 4]
    u[0], _ = position_loop(x, ref, nominal[V_MASS], params[P_OUTER:P_OUTER + OUTER_LOOP_SIZE], 0.0, 0.0, 0.0, q_des,
                            scratch[S_FORCE:S_FORCE + 3], scratch[SCRATCH_YAW_TRIG:SCRATCH_YAW_TRIG + YAW_TRIG_SIZE])
    e = scratch[S_ATTITUDE_ERROR:S_ATTITUDE_ERROR + 3]
    attitude_error(x[X_QUATERNION:X_QUATERNION + 4], q_des, e)
    w = X_BODY_RATE
    gyro = rate_cross_momentum(x[w], x[w + 1], x[w + 2], nominal)
    for i in range(3):
        inertia = nominal[V_INERTIA + 4 * i]
        u[1 + i] = inertia * (-params[P_ATTITUDE_KP + i] * 2.0 * e[i] - params[P_ATTITUDE_KD + i] * x[w + i]) + gyro[i]
    return clip_inputs(u, params[P_LIMITS:P_LIMITS + INPUT_LIMITS_SIZE])
