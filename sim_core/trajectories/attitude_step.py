"""A step in the attitude reference while holding a position (the paper's Fig. 5)."""
from __future__ import annotations

import math
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator

from sim_core import quaternion
from sim_core.ranges import POSITION_RANGE, Position3
from sim_core.trajectories.base import pack_reference

Vector3 = Position3  # positions (m), bounded (sim_core.ranges)
SETTLING_BAND = 0.02     # settled: within 2 % of the step angle
RISE_FRACTION = 0.9      # rise time: first reaching 90 % of the step angle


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
    position_m: Vector3 = Field((0.0, 0.0, 0.0), description="Hover point (m), inertial. " + POSITION_RANGE)
    at_s: float = Field(1.0, strict=True, ge=0, le=3600, description="Time of the step (s).")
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
        """Reference samples: hold ``position_m``, level at heading 0 before ``at_s``, ``quaternion`` from ``at_s`` on.

        Velocity, acceleration and yaw rate are zero; the yaw reference jumps at ``at_s`` to the Z-Y-X
        yaw of ``quaternion``.

        Parameters
        ----------
        t : ndarray, shape (S,)
            Times, s (simulation time from the start of the run).

        Returns
        -------
        ndarray, shape (S, 15)
            Reference samples ``[p (m), v (m/s), a (m/s²), yaw (rad), yaw rate (rad/s), q_ref]`` in
            the inertial frame, ``q_ref`` scalar first, body -> inertial (see
            :mod:`sim_core.trajectories.base`).
        """
        t = np.asarray(t, dtype=float)
        after = t >= self.at_s
        q_after = np.array(self.quaternion)
        yaw_after = float(quaternion.to_euler_zyx(q_after)[0])
        yaw = np.where(after, yaw_after, 0.0)
        attitude = np.where(after[:, None], q_after, np.array([1.0, 0.0, 0.0, 0.0]))
        return pack_reference(t, np.array(self.position_m), yaw=yaw, attitude=attitude)

    def extra_metrics(self, run: Any) -> dict[str, Any]:
        """``{"attitude_step": {...}}``: the step response of the attitude.

        The step is the rotation ``q_step = q_before* ⊗ q_after`` (angle ``Θ`` about the unit axis
        ``n``); the response is the flown rotation from level projected on that axis,
        ``φ(t) = 2 atan2(n · vec(q_before* ⊗ q(t)), scalar part)``.

        Parameters
        ----------
        run : RunResult
            One flown run of this reference (its ``time_s`` and ``states``; the quaternion sign of each
            recorded row is taken with ``q0 >= 0``).

        Returns
        -------
        dict
            ``{"attitude_step": {...}}`` with ``step_deg`` (Θ, deg), ``rise_time_s`` (from the step to
            the first ``φ ≥ 0.9 Θ``), ``overshoot_percent`` (``max φ`` beyond Θ, in % of Θ),
            ``settling_time_s`` (from the step until ``φ`` stays within 2 % of Θ; None if it never
            does) and ``final_deg`` (φ at the last row, deg); all but ``step_deg`` are None for a step
            under 1e-6 rad or a run that ends before the step.
        """
        q_after = np.array(self.quaternion)
        step = quaternion.canonical(q_after)        # q_before is level, heading 0
        angle = 2.0 * math.atan2(float(np.linalg.norm(step[1:])), float(step[0]))
        none = {"step_deg": math.degrees(angle), "rise_time_s": None, "overshoot_percent": None,
                "settling_time_s": None, "final_deg": None}
        t = run.time_s
        q = run.states[:, 6:10]
        if angle < 1e-6 or len(t) == 0 or t[-1] <= self.at_s:
            return {"attitude_step": none}
        axis = step[1:] / np.linalg.norm(step[1:])
        sign = np.where(q[:, :1] < 0.0, -1.0, 1.0)
        q = q * sign
        phi = 2.0 * np.arctan2(q[:, 1:] @ axis, q[:, 0])
        after = t >= self.at_s
        ta, pa = t[after], phi[after]
        reached = np.nonzero(pa >= RISE_FRACTION * angle)[0]
        outside = np.nonzero(np.abs(pa - angle) > SETTLING_BAND * angle)[0]
        settled = None
        if len(outside) == 0:
            settled = 0.0
        elif outside[-1] < len(pa) - 1:
            settled = float(ta[outside[-1] + 1] - self.at_s)
        return {"attitude_step": {
            "step_deg": math.degrees(angle),
            "rise_time_s": float(ta[reached[0]] - self.at_s) if len(reached) else None,
            "overshoot_percent": float(100.0 * max(0.0, pa.max() - angle) / angle),
            "settling_time_s": settled,
            "final_deg": math.degrees(float(pa[-1])),
        }}
