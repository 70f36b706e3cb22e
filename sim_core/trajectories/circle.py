"""A horizontal circle flown at constant speed."""
from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from sim_core.trajectories.base import pack_reference
from sim_core.ranges import POSITION_RANGE, Position3, plausible

Vector3 = Position3  # positions (m), bounded (sim_core.ranges)


def circle_samples(t: np.ndarray, center_m, radius_m: float, period_s: float, climb_rate_m_s: float = 0.0):
    """Position, velocity and acceleration of ``center + r (cos ωt, sin ωt, 0) + c t e3``, ``ω = 2π / period``.

    Counter-clockwise seen from above (inertial z up), starting at ``center + (r, 0, 0)``.

    Parameters
    ----------
    t : ndarray, shape (S,)
        Times, s.
    center_m : array_like, shape (3,)
        Centre at t = 0, inertial, m.
    radius_m : float
        Radius, m.
    period_s : float
        Time of one lap, s.
    climb_rate_m_s : float
        Vertical speed ``c``, m/s (0: a circle; negative descends).

    Returns
    -------
    position : ndarray, shape (S, 3)
        m, inertial.
    velocity : ndarray, shape (S, 3)
        m/s, the exact derivative.
    acceleration : ndarray, shape (S, 3)
        m/s², the exact second derivative (horizontal, centripetal).
    """
    t = np.asarray(t, dtype=float)
    w = 2.0 * np.pi / period_s
    c, s = np.cos(w * t), np.sin(w * t)
    zero = np.zeros_like(t)
    position = np.asarray(center_m, dtype=float) + np.column_stack([radius_m * c, radius_m * s, climb_rate_m_s * t])
    velocity = np.column_stack([-radius_m * w * s, radius_m * w * c, zero + climb_rate_m_s])
    acceleration = np.column_stack([-radius_m * w * w * c, -radius_m * w * w * s, zero])
    return position, velocity, acceleration


class CircleReference(BaseModel):
    """Circle of ``radius_m`` about ``center_m`` in the horizontal plane, counter-clockwise seen
    from above, one lap per ``period_s``; starts at ``center + (radius, 0, 0)`` at full speed."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    type: Literal["circle"] = "circle"
    center_m: Vector3 = Field((0.0, 0.0, 1.0), description="Centre (m), inertial. " + POSITION_RANGE)
    radius_m: float = Field(1.0, strict=True, gt=0, le=1000, description="Radius (m).")
    period_s: float = plausible(10.0, 0.01, 3600, description="Time of one lap (s).",
                                why="a lap in under 10 ms is nothing a vehicle can fly (and 2π/period overflows near zero); an hour is the longest flight")
    yaw_rad: float = Field(0.0, strict=True, ge=-4 * np.pi, le=4 * np.pi, description="Constant heading (rad).")

    def sample(self, t: np.ndarray) -> np.ndarray:
        """Reference samples on the circle (:func:`circle_samples` with no climb), heading ``yaw_rad``.

        Velocity and the centripetal acceleration ``-r ω² (cos ωt, sin ωt, 0)`` are the exact
        derivatives, so a controller with feed-forward can follow them; yaw rate is zero.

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
        p, v, a = circle_samples(t, self.center_m, self.radius_m, self.period_s)
        return pack_reference(t, p, v, a, yaw=self.yaw_rad)
