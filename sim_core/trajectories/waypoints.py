"""Waypoints joined by rest-to-rest minimum-jerk segments."""
from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator

from sim_core.trajectories.base import pack_reference
from sim_core.ranges import POSITION_RANGE, Position3

Vector3 = Position3  # positions (m), bounded (sim_core.ranges)
SEGMENT_MIN_M = 1e-100
"""Segments shorter than this count as repeated points (their squared duration would underflow to 0)."""


class WaypointsReference(BaseModel):
    """Fly through ``points_m`` in order, stopping at each.

    Each segment is the minimum-jerk path ``p = p_i + (p_{i+1} - p_i) s(τ)``,
    ``s = 10τ³ - 15τ⁴ + 6τ⁵``, ``τ = (t - t_i) / T_i``, which starts and ends at rest with zero
    acceleration. ``speed_m_s`` is each segment's *mean* speed, ``T_i = |p_{i+1} - p_i| / speed``
    (the peak speed is 15/8 of it). The reference holds the first point until ``start_s`` and the
    last point after the last segment; repeated points are skipped.
    """

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    type: Literal["waypoints"] = "waypoints"
    points_m: list[Vector3] = Field(
        [(0.0, 0.0, 0.0), (0.0, 0.0, 1.0), (1.0, 0.0, 1.0), (1.0, 1.0, 1.0)], min_length=1, max_length=10000,
        description="Waypoints (m), inertial, in flying order. " + POSITION_RANGE)
    speed_m_s: float = Field(0.5, strict=True, gt=0, le=100, description="Mean speed along each segment (m/s).")
    start_s: float = Field(0.0, strict=True, ge=0, le=3600, description="Time the first segment starts (s).")
    yaw_rad: float = Field(0.0, strict=True, ge=-4 * np.pi, le=4 * np.pi, description="Constant heading (rad).")

    @field_validator("points_m")
    @classmethod
    def _finite(cls, v):
        if not np.all(np.isfinite(np.asarray(v, dtype=float))):
            raise ValueError("points_m must be finite")
        return v

    def segments(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Segment start points (K, 3), displacements (K, 3) and start times (K + 1,), last = end time."""
        points = np.asarray(self.points_m, dtype=float)
        delta = np.diff(points, axis=0)
        length = np.linalg.norm(delta, axis=1)
        ends = self.start_s + np.cumsum(length / self.speed_m_s)
        # A segment counts as a repeated point when it is shorter than SEGMENT_MIN_M or so short that
        # its end time rounds to its start time (a zero duration would divide by zero).
        keep = (length > SEGMENT_MIN_M) & (np.diff(np.concatenate([[self.start_s], ends])) > 0.0)
        times = np.concatenate([[self.start_s], ends[keep]])
        return points[:-1][keep], delta[keep], times

    @property
    def end_s(self) -> float:
        """Time the last segment ends (s)."""
        return float(self.segments()[2][-1])

    def sample(self, t: np.ndarray) -> np.ndarray:
        """Reference samples along the minimum-jerk segments, with their exact velocity and acceleration.

        Before ``start_s`` the first point is held, after :attr:`end_s` the last one (velocity and
        acceleration zero there); heading ``yaw_rad``, yaw rate zero.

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
        points = np.asarray(self.points_m, dtype=float)
        starts, delta, times = self.segments()
        if len(delta) == 0:
            return pack_reference(t, points[0], yaw=self.yaw_rad)
        k = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(delta) - 1)
        duration = times[k + 1] - times[k]
        tau = np.clip((t - times[k]) / duration, 0.0, 1.0)
        moving = ((t >= times[0]) & (t <= times[-1]))[:, None]
        s = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)
        ds = 30.0 * tau**2 * (1.0 - tau) ** 2 / duration
        dds = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau) / duration**2
        position = starts[k] + delta[k] * s[:, None]
        velocity = np.where(moving, delta[k] * ds[:, None], 0.0)
        acceleration = np.where(moving, delta[k] * dds[:, None], 0.0)
        return pack_reference(t, position, velocity, acceleration, yaw=self.yaw_rad)
