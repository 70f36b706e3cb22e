"""Geometric tracking control on SE(3) (Lee, Leok and McClamroch, CDC 2010), the baseline most
quadrotor simulators ship.

Written for this project's frames (inertial z up, thrust along body +z, docs/DESIGN.md §3); the paper's
frame has z down, which only flips the sign of gravity and thrust. With ``R = R(q)`` and
``R_d = [b1d, b2d, b3d]``:

- ``e_x = p - p_ref``, ``e_v = v - v_ref``
- ``F = -k_x e_x - k_v e_v + m g e3 + m a_ref`` (nominal mass), thrust ``f = F · R e3``
- ``b3d = F / |F|``; heading ``b1c = (cos ψ_ref, sin ψ_ref, 0)``; ``b2d = b3d × b1c / |b3d × b1c|``;
  ``b1d = b2d × b3d``
- ``e_R = ½ (R_dᵀ R - Rᵀ R_d)^∨``, ``e_Ω = Ω - Rᵀ R_d Ω_d``
- ``M = -k_R e_R - k_Ω e_Ω + Ω × J Ω - J (Ω̂ Rᵀ R_d Ω_d - Rᵀ R_d Ω̇_d)``

``Ω_d`` and ``Ω̇_d`` (the body rate and acceleration of ``R_d``) are taken by finite differences of
``R_d`` over the control period (the controller's memory holds the previous ``R_d`` and ``Ω_d``),
clipped to ``body_rate_max_rad_s`` and to the angular acceleration the torque limit allows, so a
step in the reference cannot kick the vehicle. ``F`` is limited to ``tilt_max_deg`` from vertical
like every position controller here (the paper has no tilt limit; 89.9° reproduces it).

Gains
-----
The paper's gains (§V: ``m = 4.34 kg``, ``J = diag(0.0820, 0.0845, 0.1377) kg·m²``) are
``k_x = 16 m``, ``k_v = 5.6 m``, ``k_R = 8.81``, ``k_Ω = 2.54``. They are kept as the same
*per-mass* and *per-inertia* gains, which keeps every closed-loop frequency and damping of the
paper: translational ``s² + 5.6 s + 16`` (ω_n = 4 rad/s, ζ = 0.7), rotational
``k_R / J_min = 107.4 s⁻²``, ``k_Ω / J_min = 31.0 s⁻¹`` with ``J_min`` the smallest principal moment
(the paper's ``J_xx``). For the OS4 that is ``k_x = 10.4 N/m``, ``k_v = 3.64 N·s/m``,
``k_R = 0.806 N·m``, ``k_Ω = 0.232 N·m·s``.

The paper proves (Prop. 3) exponential stability of the zero tracking error for initial attitude
errors ``Ψ(R(0), R_d(0)) < 1`` (under 90°) and a bounded desired acceleration, in continuous time
with exact ``Ω_d, Ω̇_d``. Sampled at the control rate ``h`` with finite-difference feed-forward,
what remains on a circle of radius ``r`` and angular rate ``w`` is a forced error of the order of
the command's hold delay, bounded by ``|e_x| ≤ r w³ (h/2) / |k_x/m - w² + j w k_v/m|``
(:func:`circle_error_bound`); on the OS4 at 100 Hz the measured steady error is 0.2 to 0.4 of it
(r = 0.5 to 2 m, periods 4 to 10 s) and halves when the control rate doubles.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING, Literal

import numba
import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from sim_core.controllers.base import Controller, clip_inputs
from sim_core.controllers.bryson import effective_input_limits
from sim_core.controllers.common import limit_tilt
from sim_core.vehicle import GRAVITY_M_S2, VehicleParameters

if TYPE_CHECKING:
    from sim_core.scenario import Scenario

KIND = 5

# The paper's vehicle and gains (Lee, Leok, McClamroch 2010, §V).
PAPER_MASS_KG = 4.34
PAPER_INERTIA_KGM2 = (0.0820, 0.0845, 0.1377)
PAPER_K_X_PER_MASS = 16.0      # k_x = 16 m
PAPER_K_V_PER_MASS = 5.6       # k_v = 5.6 m
PAPER_K_R = 8.81
PAPER_K_OMEGA = 2.54

# --- parameter layout -----------------------------------------------------------------------------
P_KX = 0            # N/m
P_KV = 1            # N·s/m
P_KR = 2            # N·m
P_KOMEGA = 3        # N·m·s
P_TILT_MAX = 4      # rad
P_RATE_MAX = 5      # rad/s, clip of Ω_d
P_ACC_MAX = 6       # 3: rad/s², clip of Ω̇_d per axis
P_FEEDFORWARD = 9   # 1.0: use Ω_d and Ω̇_d
P_LIMITS = 10       # 5: [U1min, U1max, U2max, U3max, U4max]
PARAMETER_SIZE = P_LIMITS + 5
# Memory: previous R_d (9, row-major), previous Ω_d (3), number of R_d seen (1, saturates at 2).
M_RD = 0
M_OMEGA_D = 9
M_COUNT = 12
MEMORY_SIZE = 13


class GeometricSettings(BaseModel):
    """Lee-Leok-McClamroch SE(3) tracking controller; gains per unit mass and per unit inertia."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    type: Literal["geometric"] = "geometric"
    position_gain_1_s2: float = Field(PAPER_K_X_PER_MASS, gt=0, le=1e4, description="k_x / m (1/s²); paper: 16.")
    velocity_gain_1_s: float = Field(PAPER_K_V_PER_MASS, gt=0, le=1e4, description="k_v / m (1/s); paper: 5.6.")
    attitude_gain_1_s2: float = Field(PAPER_K_R / PAPER_INERTIA_KGM2[0], gt=0, le=1e5,
                                      description="k_R / J_min (1/s²); paper: 8.81 / 0.0820 = 107.4.")
    rate_gain_1_s: float = Field(PAPER_K_OMEGA / PAPER_INERTIA_KGM2[0], gt=0, le=1e4,
                                 description="k_Ω / J_min (1/s); paper: 2.54 / 0.0820 = 31.0.")
    tilt_max_deg: float = Field(30.0, ge=0.1, lt=90, description="Tilt limit of the desired thrust direction (deg).")
    body_rate_max_rad_s: float = Field(math.pi, ge=1e-3, le=100, description="Clip of the feed-forward rate Ω_d (rad/s).")
    rate_feedforward: bool = Field(True, description="Use Ω_d and Ω̇_d of the desired attitude (finite differences).")

    def gains(self, nominal: VehicleParameters) -> dict[str, float]:
        """SI gains ``k_x, k_v, k_R, k_Ω`` for ``nominal``."""
        j_min = float(np.linalg.eigvalsh(nominal.inertia).min())
        return {"k_x_n_m": self.position_gain_1_s2 * nominal.mass_kg,
                "k_v_n_s_m": self.velocity_gain_1_s * nominal.mass_kg,
                "k_R_nm": self.attitude_gain_1_s2 * j_min,
                "k_omega_nm_s": self.rate_gain_1_s * j_min}

    def build(self, nominal: VehicleParameters, scenario: Scenario | None = None) -> Controller:
        g = self.gains(nominal)
        limits = effective_input_limits(nominal)
        inertia = np.diag(nominal.inertia)
        params = np.zeros(PARAMETER_SIZE)
        params[P_KX] = g["k_x_n_m"]
        params[P_KV] = g["k_v_n_s_m"]
        params[P_KR] = g["k_R_nm"]
        params[P_KOMEGA] = g["k_omega_nm_s"]
        params[P_TILT_MAX] = math.radians(self.tilt_max_deg)
        params[P_RATE_MAX] = self.body_rate_max_rad_s
        params[P_ACC_MAX:P_ACC_MAX + 3] = limits[2:5] / inertia
        params[P_FEEDFORWARD] = float(self.rate_feedforward)
        params[P_LIMITS:P_LIMITS + 5] = limits
        info = {
            "settings": self.model_dump(mode="json"),
            "gains": g,
            "translational_natural_frequency_rad_s": math.sqrt(self.position_gain_1_s2),
            "translational_damping_ratio": self.velocity_gain_1_s / (2.0 * math.sqrt(self.position_gain_1_s2)),
            "input_limits": {"U1_min": float(limits[0]), "U1_max": float(limits[1]), "U2_max": float(limits[2]),
                             "U3_max": float(limits[3]), "U4_max": float(limits[4])},
            "source": "T. Lee, M. Leok, N. H. McClamroch, Geometric tracking control of a quadrotor UAV on SE(3), "
                      "CDC 2010; gains k_x = 16 m, k_v = 5.6 m, k_R = 8.81, k_Omega = 2.54 for J_xx = 0.0820 kg m^2, "
                      "kept per unit mass and inertia",
            "memory": ["R_d_prev (9)", "Omega_d_prev (3)", "count"],
        }
        c = Controller(KIND, nominal, params, memory_size=MEMORY_SIZE, info=info)
        c.name = "geometric"
        return c


def circle_error_bound(settings: GeometricSettings, radius_m: float, period_s: float, control_rate_hz: float,
                       margin: float = 1.0) -> float:
    """Bound on the steady tracking error (m, per horizontal axis) of a circle flown at constant speed.

    The paper's Prop. 3 gives zero error in continuous time. Sampling with a zero-order hold delays
    the command by half a control period ``h`` on average; on a circle of radius ``r`` at
    ``w = 2π/T`` the desired acceleration ``r w²`` then lags by ``δa = r w³ h / 2``, which the
    translational error dynamics ``ë + (k_v/m) ė + (k_x/m) e = δa`` pass with gain
    ``1 / |k_x/m - w² + j w k_v/m|``. The feedback acts on the held state too, which is why the
    measured error stays below this first-order figure (0.2 to 0.4 of it on the OS4).

    Parameters
    ----------
    settings : GeometricSettings
    radius_m, period_s : float
        The circle.
    control_rate_hz : float
        Controller rate (``h = 1 / rate``).
    margin : float
        Factor on the first-order figure.

    Returns
    -------
    float
        The bound in metres.
    """
    w = 2.0 * math.pi / period_s
    h = 1.0 / control_rate_hz
    delta_a = radius_m * w**3 * h / 2.0
    gain = 1.0 / abs(complex(settings.position_gain_1_s2 - w * w, w * settings.velocity_gain_1_s))
    return margin * delta_a * gain


# --- compiled law ------------------------------------------------------------------------------------
@numba.njit(cache=True, error_model="numpy")
def _rotation(q, r):
    """R(q) row-major into r (9)."""
    q0, q1, q2, q3 = q[0], q[1], q[2], q[3]
    r[0] = 1.0 - 2.0 * (q2 * q2 + q3 * q3)
    r[1] = 2.0 * (q1 * q2 - q0 * q3)
    r[2] = 2.0 * (q1 * q3 + q0 * q2)
    r[3] = 2.0 * (q1 * q2 + q0 * q3)
    r[4] = 1.0 - 2.0 * (q1 * q1 + q3 * q3)
    r[5] = 2.0 * (q2 * q3 - q0 * q1)
    r[6] = 2.0 * (q1 * q3 - q0 * q2)
    r[7] = 2.0 * (q2 * q3 + q0 * q1)
    r[8] = 1.0 - 2.0 * (q1 * q1 + q2 * q2)


@numba.njit(cache=True, error_model="numpy")
def _transpose_times(a, b, out):
    """out = aᵀ b for row-major 3x3 a, b."""
    for i in range(3):
        for j in range(3):
            s = 0.0
            for k in range(3):
                s += a[3 * k + i] * b[3 * k + j]
            out[3 * i + j] = s


@numba.njit(cache=True, error_model="numpy")
def desired_attitude(f, yaw, rd):
    """``R_d = [b2d × b3d, b2d, b3d]`` row-major into ``rd`` (columns are the body axes)."""
    n = math.sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2])
    b3x = f[0] / n
    b3y = f[1] / n
    b3z = f[2] / n
    c = math.cos(yaw)
    s = math.sin(yaw)
    # b2 = b3 × b1c, b1c = (c, s, 0)
    b2x = -b3z * s
    b2y = b3z * c
    b2z = b3x * s - b3y * c
    m = math.sqrt(b2x * b2x + b2y * b2y + b2z * b2z)
    b2x /= m
    b2y /= m
    b2z /= m
    b1x = b2y * b3z - b2z * b3y
    b1y = b2z * b3x - b2x * b3z
    b1z = b2x * b3y - b2y * b3x
    rd[0] = b1x
    rd[1] = b2x
    rd[2] = b3x
    rd[3] = b1y
    rd[4] = b2y
    rd[5] = b3y
    rd[6] = b1z
    rd[7] = b2z
    rd[8] = b3z


@numba.njit(cache=True, error_model="numpy")
def law(t, x, ref, nominal, params, memory, dt, u):
    """SE(3) geometric tracking (module docstring); returns 1 if anything was clipped."""
    mass = nominal[0]
    f = np.empty(3)
    for i in range(3):
        f[i] = (-params[P_KX] * (x[i] - ref[i]) - params[P_KV] * (x[3 + i] - ref[3 + i])
                + mass * ref[6 + i])
    f[2] += mass * GRAVITY_M_S2
    tilt_limited = limit_tilt(f, params[P_TILT_MAX])
    r = np.empty(9)
    rd = np.empty(9)
    rtrd = np.empty(9)
    rdtr = np.empty(9)
    _rotation(x[6:10], r)
    desired_attitude(f, ref[9], rd)
    u[0] = f[0] * r[2] + f[1] * r[5] + f[2] * r[8]
    # e_R = ½ (R_dᵀ R - Rᵀ R_d)^∨
    _transpose_times(rd, r, rdtr)
    _transpose_times(r, rd, rtrd)
    er0 = 0.5 * (rdtr[7] - rtrd[7])
    er1 = 0.5 * (rdtr[2] - rtrd[2])
    er2 = 0.5 * (rdtr[3] - rtrd[3])
    # Ω_d, Ω̇_d by finite differences of R_d (body frame of R_d).
    wd0 = 0.0
    wd1 = 0.0
    wd2 = 0.0
    ad0 = 0.0
    ad1 = 0.0
    ad2 = 0.0
    count = memory[M_COUNT]
    if params[P_FEEDFORWARD] > 0.5 and count > 0.5 and dt > 0.0:
        # R_prevᵀ R_d ≈ I + Ω̂_d dt: Ω_d = (A - Aᵀ)^∨ / (2 dt)
        a = np.empty(9)
        _transpose_times(memory[M_RD:M_RD + 9], rd, a)
        wd0 = 0.5 * (a[7] - a[5]) / dt
        wd1 = 0.5 * (a[2] - a[6]) / dt
        wd2 = 0.5 * (a[3] - a[1]) / dt
        rate_max = params[P_RATE_MAX]
        wd0 = min(max(wd0, -rate_max), rate_max)
        wd1 = min(max(wd1, -rate_max), rate_max)
        wd2 = min(max(wd2, -rate_max), rate_max)
        if count > 1.5:
            ad0 = (wd0 - memory[M_OMEGA_D]) / dt
            ad1 = (wd1 - memory[M_OMEGA_D + 1]) / dt
            ad2 = (wd2 - memory[M_OMEGA_D + 2]) / dt
            ad0 = min(max(ad0, -params[P_ACC_MAX]), params[P_ACC_MAX])
            ad1 = min(max(ad1, -params[P_ACC_MAX + 1]), params[P_ACC_MAX + 1])
            ad2 = min(max(ad2, -params[P_ACC_MAX + 2]), params[P_ACC_MAX + 2])
    for i in range(9):
        memory[M_RD + i] = rd[i]
    memory[M_OMEGA_D] = wd0
    memory[M_OMEGA_D + 1] = wd1
    memory[M_OMEGA_D + 2] = wd2
    memory[M_COUNT] = min(count + 1.0, 2.0)
    # Rᵀ R_d Ω_d and Rᵀ R_d Ω̇_d
    c0 = rtrd[0] * wd0 + rtrd[1] * wd1 + rtrd[2] * wd2
    c1 = rtrd[3] * wd0 + rtrd[4] * wd1 + rtrd[5] * wd2
    c2 = rtrd[6] * wd0 + rtrd[7] * wd1 + rtrd[8] * wd2
    g0 = rtrd[0] * ad0 + rtrd[1] * ad1 + rtrd[2] * ad2
    g1 = rtrd[3] * ad0 + rtrd[4] * ad1 + rtrd[5] * ad2
    g2 = rtrd[6] * ad0 + rtrd[7] * ad1 + rtrd[8] * ad2
    w0 = x[10]
    w1 = x[11]
    w2 = x[12]
    ew0 = w0 - c0
    ew1 = w1 - c1
    ew2 = w2 - c2
    # h = Ω̂ (Rᵀ R_d Ω_d) - Rᵀ R_d Ω̇_d, then J h
    h0 = w1 * c2 - w2 * c1 - g0
    h1 = w2 * c0 - w0 * c2 - g1
    h2 = w0 * c1 - w1 * c0 - g2
    # Ω × J Ω
    j = nominal[1:10]
    jw0 = j[0] * w0 + j[1] * w1 + j[2] * w2
    jw1 = j[3] * w0 + j[4] * w1 + j[5] * w2
    jw2 = j[6] * w0 + j[7] * w1 + j[8] * w2
    gyro0 = w1 * jw2 - w2 * jw1
    gyro1 = w2 * jw0 - w0 * jw2
    gyro2 = w0 * jw1 - w1 * jw0
    jh0 = j[0] * h0 + j[1] * h1 + j[2] * h2
    jh1 = j[3] * h0 + j[4] * h1 + j[5] * h2
    jh2 = j[6] * h0 + j[7] * h1 + j[8] * h2
    kr = params[P_KR]
    kw = params[P_KOMEGA]
    u[1] = -kr * er0 - kw * ew0 + gyro0 - jh0
    u[2] = -kr * er1 - kw * ew1 + gyro1 - jh1
    u[3] = -kr * er2 - kw * ew2 + gyro2 - jh2
    clipped = clip_inputs(u, params[P_LIMITS:P_LIMITS + 5])
    if clipped or tilt_limited:
        return 1
    return 0
