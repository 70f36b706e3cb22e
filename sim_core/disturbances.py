"""Disturbances: constant external force and torque, wind (constant plus gusts), sensor noise."""
from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from sim_core.layout import DISTURBANCES
from sim_core.ranges import components, plausible, range_text

Vector3 = tuple[float, float, float]
MAX_FORCE_N = 1e5      # the weight of the heaviest vehicle the schema admits (1e4 kg)
MAX_TORQUE_NM = 1e5    # that force at the longest arm the schema admits, and more
MAX_WIND_M_S = 150.0   # above the strongest tornado winds measured (about 135 m/s)
_Force = components(-MAX_FORCE_N, MAX_FORCE_N)
_Torque = components(-MAX_TORQUE_NM, MAX_TORQUE_NM)
_Wind = components(-MAX_WIND_M_S, MAX_WIND_M_S)


class DisturbanceSettings(BaseModel):
    """External disturbances acting on the plant and noise on what the controller measures."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    force_n: tuple[_Force, _Force, _Force] = Field(
        (0.0, 0.0, 0.0), description="Constant external force, inertial frame (N). Plausible range of each component "
                                     f"{range_text(-MAX_FORCE_N, MAX_FORCE_N)}: the weight of the heaviest vehicle "
                                     "the schema admits (1e4 kg).")
    torque_nm: tuple[_Torque, _Torque, _Torque] = Field(
        (0.0, 0.0, 0.0), description="Constant external torque, body frame (N·m). Plausible range of each component "
                                     f"{range_text(-MAX_TORQUE_NM, MAX_TORQUE_NM)}: that force at the longest arm "
                                     "and more.")
    wind_m_s: tuple[_Wind, _Wind, _Wind] = Field(
        (0.0, 0.0, 0.0), description="Constant wind velocity, inertial (m/s); acts through the rotor drag, induced inflow and body drag of the vehicle. Plausible range "
                                     f"of each component {range_text(-MAX_WIND_M_S, MAX_WIND_M_S)}: above the "
                                     "strongest tornado winds measured.")
    gust_std_m_s: float = plausible(0.0, 0, 50, description="Gust velocity standard deviation per axis (m/s).",
                                    why="a third of the strongest winds measured")
    gust_time_constant_s: float = plausible(1.0, 0, 3600, low_open=True, description="Gust correlation time (s).",
                                            why="positive; an hour is the longest flight")
    position_noise_m: float = plausible(0.0, 0, 10, description="Position sensor noise std (m).",
                                        why="beyond ten metres it is no position sensor")
    velocity_noise_m_s: float = plausible(0.0, 0, 10, description="Velocity sensor noise std (m/s).",
                                          why="beyond ten m/s it is no velocity sensor")
    attitude_noise_rad: float = plausible(0.0, 0, 1, description="Attitude sensor noise std, small angle (rad).",
                                          why="the small-angle noise model holds to about a radian")
    rate_noise_rad_s: float = plausible(0.0, 0, 10, description="Gyro noise std (rad/s).",
                                        why="beyond ten rad/s it is no gyro")

    def to_vector(self) -> np.ndarray:
        """Flat vector in the ``D_*`` layout of :mod:`sim_core.layout`."""
        return DISTURBANCES.pack(
            force=self.force_n, torque=self.torque_nm, wind=self.wind_m_s, gust_std=self.gust_std_m_s,
            gust_time=self.gust_time_constant_s, noise_position=self.position_noise_m,
            noise_velocity=self.velocity_noise_m_s, noise_attitude=self.attitude_noise_rad,
            noise_rate=self.rate_noise_rad_s)
