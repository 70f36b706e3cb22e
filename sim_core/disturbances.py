"""Disturbances: constant external force and torque, wind (constant plus gusts), sensor noise."""
from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from sim_core.layout import DISTURBANCES

Vector3 = tuple[float, float, float]


class DisturbanceSettings(BaseModel):
    """External disturbances acting on the plant and noise on what the controller measures."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    force_n: Vector3 = Field((0.0, 0.0, 0.0), description="Constant external force, inertial frame (N).")
    torque_nm: Vector3 = Field((0.0, 0.0, 0.0), description="Constant external torque, body frame (N·m).")
    wind_m_s: Vector3 = Field((0.0, 0.0, 0.0), description="Constant wind velocity, inertial (m/s); acts through the rotor drag, induced inflow and body drag of the vehicle.")
    gust_std_m_s: float = Field(0.0, ge=0, le=50, description="Gust velocity standard deviation per axis (m/s).")
    gust_time_constant_s: float = Field(1.0, gt=0, le=3600, description="Gust correlation time (s).")
    position_noise_m: float = Field(0.0, ge=0, le=10, description="Position sensor noise std (m).")
    velocity_noise_m_s: float = Field(0.0, ge=0, le=10, description="Velocity sensor noise std (m/s).")
    attitude_noise_rad: float = Field(0.0, ge=0, le=1, description="Attitude sensor noise std, small angle (rad).")
    rate_noise_rad_s: float = Field(0.0, ge=0, le=10, description="Gyro noise std (rad/s).")

    def to_vector(self) -> np.ndarray:
        """Flat vector in the ``D_*`` layout of :mod:`sim_core.layout`."""
        return DISTURBANCES.pack(
            force=self.force_n, torque=self.torque_nm, wind=self.wind_m_s, gust_std=self.gust_std_m_s,
            gust_time=self.gust_time_constant_s, noise_position=self.position_noise_m,
            noise_velocity=self.velocity_noise_m_s, noise_attitude=self.attitude_noise_rad,
            noise_rate=self.rate_noise_rad_s)
