"""A helix: the circle of :mod:`sim_core.trajectories.circle` climbing at a constant rate."""
from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from sim_core.trajectories.base import pack_reference
from sim_core.ranges import POSITION_RANGE, Position3, plausible
from sim_core.trajectories.circle import circle_samples

Vector3 = Position3  # positions (m), bounded (sim_core.ranges)


class HelixReference(BaseModel):
    """Circle about ``center_m`` (its height at t = 0) climbing at ``climb_rate_m_s``."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    type: Literal["helix"] = "helix"
    center_m: Vector3 = Field((0.0, 0.0, 1.0), description="Centre at t = 0 (m), inertial. " + POSITION_RANGE)
    radius_m: float = Field(1.0, strict=True, gt=0, le=1000, description="Radius (m).")
    period_s: float = plausible(10.0, 0.01, 3600, description="Time of one lap (s).",
                                why="a lap in under 10 ms is nothing a vehicle can fly (and 2π/period overflows near zero); an hour is the longest flight")
    climb_rate_m_s: float = Field(0.1, strict=True, ge=-100, le=100, description="Vertical speed (m/s); negative descends.")
    yaw_rad: float = Field(0.0, strict=True, ge=-4 * np.pi, le=4 * np.pi, description="Constant heading (rad).")

    def sample(self, t: np.ndarray) -> np.ndarray:
        """Reference samples on the helix (:func:`circle_samples` with ``climb_rate_m_s``), heading ``yaw_rad``.

        The vertical velocity is the constant climb rate; the acceleration is the circle's
        centripetal one (horizontal); yaw rate is zero.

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
        p, v, a = circle_samples(t, self.center_m, self.radius_m, self.period_s, self.climb_rate_m_s)
        return pack_reference(t, p, v, a, yaw=self.yaw_rad)
