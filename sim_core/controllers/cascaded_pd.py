"""Cascaded PD: position PD -> thrust vector -> attitude reference -> attitude PD.

The simple baseline of the sim_core issue; the outer loop is the same thrust-vector construction
the other position controllers use (:mod:`sim_core.controllers.common`).
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING, Literal

import numba
import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from sim_core.controllers.base import Controller, clip_inputs, default_input_limits
from sim_core.controllers.common import (attitude_error, attitude_from_force, body_z, desired_force,
                                         gyroscopic_compensation, limit_tilt)
from sim_core.vehicle import VehicleParameters

if TYPE_CHECKING:
    from sim_core.scenario import Scenario

KIND = 1
Vector3 = tuple[float, float, float]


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

    def build(self, nominal: VehicleParameters, scenario: Scenario | None = None) -> Controller:
        for field in ("position_kp_1_s2", "position_kd_1_s", "attitude_kp_1_s2", "attitude_kd_1_s"):
            if any(g < 0 or not math.isfinite(g) for g in getattr(self, field)):
                raise ValueError(f"controller.{field}: gains must be finite and non-negative")
        params = np.concatenate([
            self.position_kp_1_s2, self.position_kd_1_s, self.attitude_kp_1_s2, self.attitude_kd_1_s,
            [math.radians(self.tilt_max_deg), float(self.acceleration_feedforward)],
            default_input_limits(nominal),
        ])
        c = Controller(KIND, nominal, params, info=self.model_dump())
        c.name = "pd"
        return c


@numba.njit(cache=True, error_model="numpy")
def law(t, x, ref, nominal, params, memory, dt, u):
    f = np.empty(3)
    desired_force(x, ref, nominal[0], params[0:3], params[3:6], params[13] > 0.5, f)
    limit_tilt(f, params[12])
    q_des = np.empty(4)
    attitude_from_force(f, ref[9], q_des)
    b3 = np.empty(3)
    body_z(x[6:10], b3)
    u[0] = f[0] * b3[0] + f[1] * b3[1] + f[2] * b3[2]
    e = np.empty(3)
    attitude_error(x[6:10], q_des, e)
    gyro = np.empty(3)
    gyroscopic_compensation(x[10:13], nominal, gyro)
    for i in range(3):
        inertia = nominal[1 + 4 * i]
        u[1 + i] = inertia * (-params[6 + i] * 2.0 * e[i] - params[9 + i] * x[10 + i]) + gyro[i]
    return clip_inputs(u, params[14:19])
