"""Disturbances: constant external force and torque, wind (constant plus gusts), sensor noise."""
from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from sim_core.integrate import (D_FORCE, D_GUST_STD, D_GUST_TIME, D_NOISE_ATTITUDE, D_NOISE_POSITION,
                                D_NOISE_RATE, D_NOISE_VELOCITY, D_TORQUE, D_WIND, DISTURBANCE_SIZE)

Vector3 = tuple[float, float, float]


class DisturbanceSettings(BaseModel):
    """External disturbances acting on the plant and noise on what the controller measures."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    force_n: Vector3 = Field((0.0, 0.0, 0.0), description="Constant external force, inertial frame (N).")
    torque_nm: Vector3 = Field((0.0, 0.0, 0.0), description="Constant external torque, body frame (N·m).")
    wind_m_s: Vector3 = Field((0.0, 0.0, 0.0), description="Constant wind velocity, inertial (m/s); acts through body drag.")
    gust_std_m_s: float = Field(0.0, ge=0, le=50, description="Gust velocity standard deviation per axis (m/s).")
    gust_time_constant_s: float = Field(1.0, gt=0, le=3600, description="Gust correlation time (s).")
    position_noise_m: float = Field(0.0, ge=0, le=10, description="Position sensor noise std (m).")
    velocity_noise_m_s: float = Field(0.0, ge=0, le=10, description="Velocity sensor noise std (m/s).")
    attitude_noise_rad: float = Field(0.0, ge=0, le=1, description="Attitude sensor noise std, small angle (rad).")
    rate_noise_rad_s: float = Field(0.0, ge=0, le=10, description="Gyro noise std (rad/s).")

    def to_vector(self) -> np.ndarray:
        """Flat vector in the ``D_*`` layout of :mod:`sim_core.integrate`."""
        v = np.zeros(DISTURBANCE_SIZE)
        v[D_FORCE] = self.force_n
        v[D_TORQUE] = self.torque_nm
        v[D_WIND] = self.wind_m_s
        v[D_GUST_STD] = self.gust_std_m_s
        v[D_GUST_TIME] = self.gust_time_constant_s
        v[D_NOISE_POSITION] = self.position_noise_m
        v[D_NOISE_VELOCITY] = self.velocity_noise_m_s
        v[D_NOISE_ATTITUDE] = self.attitude_noise_rad
        v[D_NOISE_RATE] = self.rate_noise_rad_s
        return v
