"""Hold a position and yaw."""
from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from sim_core.trajectories.base import pack_reference
from sim_core.ranges import POSITION_RANGE, Position3


class HoverReference(BaseModel):
    """Hover at ``position_m`` with heading ``yaw_rad``."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    type: Literal["hover"] = "hover"
    position_m: Position3 = Field((0.0, 0.0, 0.0), description="Hover point (m), inertial. " + POSITION_RANGE)
    yaw_rad: float = Field(0.0, strict=True, ge=-4 * np.pi, le=4 * np.pi, description="Heading (rad).")

    def sample(self, t: np.ndarray) -> np.ndarray:
        """Reference samples holding ``position_m`` at heading ``yaw_rad``.

        Velocity, acceleration and yaw rate are zero; ``q_ref`` is the pure yaw rotation.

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
        return pack_reference(t, np.array(self.position_m), yaw=self.yaw_rad)
