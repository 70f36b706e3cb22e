"""A position step: hold ``from_m`` until ``at_s``, then ``to_m``."""
from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from sim_core.trajectories.base import pack_reference
from sim_core.ranges import POSITION_RANGE, Position3

Vector3 = Position3  # positions (m), bounded (sim_core.ranges)


class StepReference(BaseModel):
    """Position step at ``at_s`` from ``from_m`` to ``to_m`` with heading ``yaw_rad``.

    The reference velocity and acceleration are zero: an ideal step (its derivative is an impulse
    at ``at_s`` that no feed-forward could follow).
    """

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    type: Literal["step"] = "step"
    from_m: Vector3 = Field((0.0, 0.0, 0.0), description="Position before the step (m), inertial. " + POSITION_RANGE)
    to_m: Vector3 = Field((0.0, 0.0, 1.0), description="Position after the step (m), inertial. " + POSITION_RANGE)
    at_s: float = Field(1.0, strict=True, ge=0, le=3600, description="Time of the step (s).")
    yaw_rad: float = Field(0.0, strict=True, ge=-4 * np.pi, le=4 * np.pi, description="Heading (rad).")

    def sample(self, t: np.ndarray) -> np.ndarray:
        """Reference samples of the ideal position step: ``from_m`` before ``at_s``, ``to_m`` from ``at_s`` on.

        Velocity, acceleration and yaw rate are zero (no feed-forward of the impulse); heading
        ``yaw_rad`` throughout.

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
        after = (t >= self.at_s)[:, None]
        position = np.where(after, np.array(self.to_m), np.array(self.from_m))
        return pack_reference(t, position, yaw=self.yaw_rad)

    def commanded_step_m(self) -> np.ndarray:
        """``to_m - from_m`` (m)."""
        return np.array(self.to_m) - np.array(self.from_m)
