"""A horizontal figure eight (lemniscate of Gerono)."""
from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from sim_core.trajectories.base import pack_reference
from sim_core.ranges import POSITION_RANGE, Position3, plausible

Vector3 = Position3  # positions (m), bounded (sim_core.ranges)


class FigureEightReference(BaseModel):
    """``p = center + (L/2 sin ωt, L/4 sin 2ωt, 0)``, ``ω = 2π / period_s``, ``L = size_m``.

    The eight is ``size_m`` long along x and ``size_m / 2`` wide along y, crosses itself at the
    centre (where it starts, heading +x), and takes ``period_s`` for the whole eight; y runs at
    twice the frequency of x.
    """

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    type: Literal["figure_eight"] = "figure_eight"
    center_m: Vector3 = Field((0.0, 0.0, 1.0), description="Crossing point (m), inertial. " + POSITION_RANGE)
    size_m: float = Field(2.0, strict=True, gt=0, le=1000, description="Length along x (m).")
    period_s: float = plausible(12.0, 0.01, 3600, description="Time of one whole eight (s).",
                                why="a lap in under 10 ms is nothing a vehicle can fly (and 2π/period overflows near zero); an hour is the longest flight")
    yaw_rad: float = Field(0.0, strict=True, ge=-4 * np.pi, le=4 * np.pi, description="Constant heading (rad).")

    def sample(self, t: np.ndarray) -> np.ndarray:
        """Reference samples on the eight, with the exact velocity and acceleration, heading ``yaw_rad``.

        ``p = center + (L/2 sin ωt, L/4 sin 2ωt, 0)``, ``v = (L/2 ω cos ωt, L/2 ω cos 2ωt, 0)``,
        ``a = (-L/2 ω² sin ωt, -L ω² sin 2ωt, 0)``; yaw rate is zero.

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
        w = 2.0 * np.pi / self.period_s
        ax, ay = 0.5 * self.size_m, 0.25 * self.size_m
        zero = np.zeros_like(t)
        s1, c1 = np.sin(w * t), np.cos(w * t)
        s2, c2 = np.sin(2 * w * t), np.cos(2 * w * t)
        position = np.asarray(self.center_m, dtype=float) + np.column_stack([ax * s1, ay * s2, zero])
        velocity = np.column_stack([ax * w * c1, 2 * ay * w * c2, zero])
        acceleration = np.column_stack([-ax * w * w * s1, -4 * ay * w * w * s2, zero])
        return pack_reference(t, position, velocity, acceleration, yaw=self.yaw_rad)
