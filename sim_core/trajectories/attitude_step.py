"""A step in the attitude reference while holding a position (the paper's Fig. 5)."""
from __future__ import annotations

import math
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator

from sim_core import quaternion
from sim_core.trajectories.base import pack_reference

Vector3 = tuple[float, float, float]


class AttitudeStepReference(BaseModel):
    """Hold ``position_m``; the attitude reference steps from level (heading 0) to ``quaternion``
    at ``at_s``.

    ``quaternion`` is scalar first, body -> inertial, normalised and taken with ``q0 >= 0``. Its
    heading becomes the yaw reference; its tilt is part of the attitude reference, which a
    position controller cannot hold without accelerating: it follows the tilt for a moment and
    then levels out at a shifted position (the LQR's ``ζ_ref`` trade-off). A pure heading step,
    e.g. ``(cos 15°, 0, 0, sin 15°)``, is the case that can be held.
    """

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    type: Literal["attitude_step"] = "attitude_step"
    position_m: Vector3 = Field((0.0, 0.0, 0.0), description="Hover point (m), inertial.")
    at_s: float = Field(1.0, ge=0, le=3600, description="Time of the step (s).")
    quaternion: tuple[float, float, float, float] = Field(
        (math.cos(math.radians(15)), 0.0, 0.0, math.sin(math.radians(15))),
        description="Attitude after the step, scalar first, body -> inertial (normalised); default: heading 30°.")

    @field_validator("quaternion")
    @classmethod
    def _unit(cls, v):
        values = np.asarray(v, dtype=float)
        if not np.all(np.isfinite(values)):
            raise ValueError("quaternion must be finite and non-zero")
        scale = float(np.abs(values).max())  # scale first so huge components cannot overflow the norm
        if scale == 0.0 or float(np.linalg.norm(values / scale)) * scale < 1e-6:
            raise ValueError("quaternion must be finite and non-zero")
        values = quaternion.canonical(values / scale / np.linalg.norm(values / scale))
        return tuple(float(c) for c in values)

    def sample(self, t: np.ndarray) -> np.ndarray:
        """Reference samples (len(t), 15) at times ``t`` (s)."""
        t = np.asarray(t, dtype=float)
        after = t >= self.at_s
        q_after = np.array(self.quaternion)
        yaw_after = float(quaternion.to_euler_zyx(q_after)[0])
        yaw = np.where(after, yaw_after, 0.0)
        attitude = np.where(after[:, None], q_after, np.array([1.0, 0.0, 0.0, 0.0]))
        return pack_reference(t, np.array(self.position_m), yaw=yaw, attitude=attitude)
