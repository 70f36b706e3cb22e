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
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from sim_core.compiled import allocation_free
from sim_core.controllers.base import (DEFAULT_CONTEXT, INPUT_LIMITS_SIZE, L_TORQUE_MAX, Controller, DesignContext,
                                       clip_inputs, input_limits_info)
from sim_core.controllers.bryson import effective_input_limits
from sim_core.controllers.common import (OUTER_LOOP_SIZE, SCRATCH_YAW_TRIG, YAW_TRIG_SIZE, attitude_only, law_scratch,
                                         outer_loop_block, position_force, yaw_trig)
from sim_core.layout import R_YAW, X_BODY_RATE, X_QUATERNION, Layout, is_set
from sim_core.rigid_body import rate_cross_momentum, rotation_matrix
from sim_core.tuning.space import gain
from sim_core.vehicle import V_INERTIA, V_MASS, VehicleParameters

KIND = 5
SEARCH_SPACE = (
    gain("position_gain", "position_gain_1_s2", (), "1/s²", "k_x / m", limits=(1e-6, 1e4)),
    gain("velocity_gain", "velocity_gain_1_s", (), "1/s", "k_v / m", limits=(1e-6, 1e4)),
    gain("attitude_gain", "attitude_gain_1_s2", (), "1/s²", "k_R / J_min", limits=(1e-6, 1e5)),
    gain("rate_gain", "rate_gain_1_s", (), "1/s", "k_Ω / J_min", limits=(1e-6, 1e4)),
)
"""What ``quadsat tune`` may vary: the four gains."""

# The paper's vehicle and gains (Lee, Leok, McClamroch 2010, §V).
PAPER_MASS_KG = 4.34
PAPER_INERTIA_KGM2 = (0.0820, 0.0845, 0.1377)
PAPER_K_X_PER_MASS = 16.0      # k_x = 16 m
PAPER_K_V_PER_MASS = 5.6       # k_v = 5.6 m
PAPER_K_R = 8.81
PAPER_K_OMEGA = 2.54

# --- parameter layout -----------------------------------------------------------------------------
# The force F is the shared position loop's (common.position_force) with k_x/m, k_v/m as diagonal
# gains, the reference velocity and acceleration fed forward and no reference-tilt term.
PARAMETERS = Layout(("outer", OUTER_LOOP_SIZE),
                    ("k_r", 1),               # N·m
                    ("k_omega", 1),           # N·m·s
                    ("rate_max", 1),          # rad/s, clip of Ω_d
                    ("acceleration_max", 3),  # rad/s², clip of Ω̇_d per axis
                    ("rate_ff", 1),           # 1.0: use Ω_d and Ω̇_d
                    ("limits", INPUT_LIMITS_SIZE))
P_OUTER = PARAMETERS.offset("outer")
P_KR = PARAMETERS.offset("k_r")
P_KOMEGA = PARAMETERS.offset("k_omega")
P_RATE_MAX = PARAMETERS.offset("rate_max")
P_ACC_MAX = PARAMETERS.offset("acceleration_max")
P_FEEDFORWARD = PARAMETERS.offset("rate_ff")
P_LIMITS = PARAMETERS.offset("limits")
PARAMETER_SIZE = PARAMETERS.size
# Memory: previous R_d (9, row-major), previous Ω_d (3), number of R_d seen (1, saturates at 2).
MEMORY = Layout(("rd_prev", 9), ("omega_d_prev", 3), ("count", 1))
M_RD = MEMORY.offset("rd_prev")
M_OMEGA_D = MEMORY.offset("omega_d_prev")
M_COUNT = MEMORY.offset("count")
MEMORY_SIZE = MEMORY.size
# Working space of attitude_torque: Rᵀ R_d, R_dᵀ R, and R_prevᵀ R_d of desired_rates (row-major 3x3 each).
TORQUE_SCRATCH = Layout(("rt_rd", 9), ("rdt_r", 9), ("rates", 9))
TS_RT_RD = TORQUE_SCRATCH.offset("rt_rd")
TS_RDT_R = TORQUE_SCRATCH.offset("rdt_r")
TS_RATES = TORQUE_SCRATCH.offset("rates")
TORQUE_SCRATCH_SIZE = TORQUE_SCRATCH.size
# Working space of the law: the force, R, R_d (row-major), then attitude_torque's own.
SCRATCH = law_scratch("geometric", ("force", 3), ("rotation", 9), ("rotation_desired", 9),
                      ("torque", TORQUE_SCRATCH_SIZE))
S_FORCE = SCRATCH.offset("force")
S_ROTATION = SCRATCH.offset("rotation")
S_ROTATION_DESIRED = SCRATCH.offset("rotation_desired")
S_TORQUE = SCRATCH.offset("torque")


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
    attitude_mode: Literal["auto", "position", "attitude"] = Field(
        "auto", description="attitude: track the reference quaternion and hold only the height (the paper's "
                            "attitude step); position: the position loop sets the attitude; auto: attitude on "
                            "attitude_step references.")

    def gains(self, nominal: VehicleParameters) -> dict[str, float]:
        """SI gains ``k_x, k_v, k_R, k_Ω`` for ``nominal``.

        Parameters
        ----------
        nominal : VehicleParameters

        Returns
        -------
        dict of str to float
            ``k_x_n_m``, ``k_v_n_s_m``, ``k_R_nm``, ``k_omega_nm_s``.
        """
        j_min = float(np.linalg.eigvalsh(nominal.inertia).min())
        return {"k_x_n_m": self.position_gain_1_s2 * nominal.mass_kg,
                "k_v_n_s_m": self.velocity_gain_1_s * nominal.mass_kg,
                "k_R_nm": self.attitude_gain_1_s2 * j_min,
                "k_omega_nm_s": self.rate_gain_1_s * j_min}

    def build(self, nominal: VehicleParameters, context: DesignContext = DEFAULT_CONTEXT) -> Controller:
        """The controller for ``nominal``: gains scaled by its mass and smallest inertia.

        Parameters
        ----------
        nominal : VehicleParameters
            The vehicle the design assumes.
        context : DesignContext
            The reference's type (``attitude_mode="auto"``).

        Returns
        -------
        Controller
        """
        g = self.gains(nominal)
        limits = effective_input_limits(nominal)
        inertia = np.diag(nominal.inertia)
        outer = outer_loop_block((self.position_gain_1_s2,) * 3, (self.velocity_gain_1_s,) * 3,
                                 math.radians(self.tilt_max_deg), velocity_feedforward=True,
                                 acceleration_feedforward=True, reference_tilt_feedforward=False,
                                 attitude_only=attitude_only(self.attitude_mode, context.reference_type))
        params = PARAMETERS.pack(outer=outer, k_r=g["k_R_nm"], k_omega=g["k_omega_nm_s"],
                                 rate_max=self.body_rate_max_rad_s,
                                 acceleration_max=limits[L_TORQUE_MAX:L_TORQUE_MAX + 3] / inertia,
                                 rate_ff=self.rate_feedforward, limits=limits)
        info = {
            "settings": self.model_dump(mode="json"),
            "gains": g,
            "translational_natural_frequency_rad_s": math.sqrt(self.position_gain_1_s2),
            "translational_damping_ratio": self.velocity_gain_1_s / (2.0 * math.sqrt(self.position_gain_1_s2)),
            "input_limits": input_limits_info(limits),
            "source": "T. Lee, M. Leok, N. H. McClamroch, Geometric tracking control of a quadrotor UAV on SE(3), "
                      "CDC 2010; gains k_x = 16 m, k_v = 5.6 m, k_R = 8.81, k_Omega = 2.54 for J_xx = 0.0820 kg m^2, "
                      "kept per unit mass and inertia",
            "memory": ["R_d_prev (9)", "Omega_d_prev (3)", "count"],
        }
        return Controller(KIND, nominal, params, memory_size=MEMORY_SIZE, info=info, name="geometric")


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
@allocation_free
def _transpose_times(a, b, out):
    """out = aᵀ b for row-major 3x3 a, b."""
    for i in range(3):
        for j in range(3):
            s = 0.0
            for k in range(3):
                s += a[3 * k + i] * b[3 * k + j]
            out[3 * i + j] = s


@allocation_free
def desired_attitude(f, yaw, rd, trig=None):
    """``R_d = [b2d × b3d, b2d, b3d]`` row-major into ``rd`` (columns are the body axes).

    ``trig``: optional :func:`~sim_core.controllers.common.yaw_trig` cache (the heading's cosine and
    sine are kept there and reused while the heading stays; the same values).

    Parameters
    ----------
    f : ndarray, shape (3,)
        Force (N, inertial).
    yaw : float
        Heading (rad).
    rd : ndarray, shape (9,)
        Output ``R_d``.
    trig : ndarray, optional
        :func:`~sim_core.controllers.common.yaw_trig` cache.
    """
    n = math.sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2])
    b3x = f[0] / n
    b3y = f[1] / n
    b3z = f[2] / n
    if trig is None:
        c = math.cos(yaw)
        s = math.sin(yaw)
    else:
        c, s, _, _ = yaw_trig(yaw, trig)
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


@allocation_free
def _clip(value, bound):
    return min(max(value, -bound), bound)


@allocation_free
def desired_rates(rd, memory, dt, params, a):
    """``Ω_d`` and ``Ω̇_d`` of ``R_d`` by finite differences over the control period (body frame of ``R_d``).

    Clipped to the rate limit and to the angular acceleration the torque limits allow; zero until
    enough ``R_d`` have been seen (or without ``rate_ff``). Stores ``R_d`` and ``Ω_d`` in ``memory``.
    ``a`` (9,): scratch for ``R_prevᵀ R_d``.
    Returns ``(wd0, wd1, wd2, ad0, ad1, ad2)``.

    Parameters
    ----------
    rd : ndarray, shape (9,)
        ``R_d``.
    memory : ndarray
        :data:`MEMORY`, updated.
    dt : float
        Control period (s).
    params : ndarray
        :data:`PARAMETERS`.
    a : ndarray, shape (9,)
        Scratch.
    """
    wd0 = 0.0
    wd1 = 0.0
    wd2 = 0.0
    ad0 = 0.0
    ad1 = 0.0
    ad2 = 0.0
    count = memory[M_COUNT]
    if is_set(params[P_FEEDFORWARD]) and count > 0.5 and dt > 0.0:
        # R_prevᵀ R_d ≈ I + Ω̂_d dt: Ω_d = (A - Aᵀ)^∨ / (2 dt)
        _transpose_times(memory[M_RD:M_RD + 9], rd, a)
        rate_max = params[P_RATE_MAX]
        wd0 = _clip(0.5 * (a[7] - a[5]) / dt, rate_max)
        wd1 = _clip(0.5 * (a[2] - a[6]) / dt, rate_max)
        wd2 = _clip(0.5 * (a[3] - a[1]) / dt, rate_max)
        if count > 1.5:
            ad0 = _clip((wd0 - memory[M_OMEGA_D]) / dt, params[P_ACC_MAX])
            ad1 = _clip((wd1 - memory[M_OMEGA_D + 1]) / dt, params[P_ACC_MAX + 1])
            ad2 = _clip((wd2 - memory[M_OMEGA_D + 2]) / dt, params[P_ACC_MAX + 2])
    for i in range(9):
        memory[M_RD + i] = rd[i]
    memory[M_OMEGA_D] = wd0
    memory[M_OMEGA_D + 1] = wd1
    memory[M_OMEGA_D + 2] = wd2
    memory[M_COUNT] = min(count + 1.0, 2.0)
    return wd0, wd1, wd2, ad0, ad1, ad2


@allocation_free
def _times(m, v0, v1, v2):
    """``m v`` for row-major 3x3 ``m``, as 3 scalars."""
    return (m[0] * v0 + m[1] * v1 + m[2] * v2, m[3] * v0 + m[4] * v1 + m[5] * v2,
            m[6] * v0 + m[7] * v1 + m[8] * v2)


@allocation_free
def attitude_torque(x, r, rd, nominal, params, memory, dt, u, scratch):
    """``M = -k_R e_R - k_Ω e_Ω + Ω × J Ω - J (Ω̂ Rᵀ R_d Ω_d - Rᵀ R_d Ω̇_d)`` into ``u[1:4]``

    Parameters
    ----------
    x : ndarray, shape (17,)
        State.
    r, rd : ndarray, shape (9,)
        ``R`` and ``R_d``, row-major.
    nominal : ndarray
        Nominal vehicle vector.
    params : ndarray
        :data:`PARAMETERS`.
    memory : ndarray
        :data:`MEMORY`, updated.
    dt : float
        Control period (s).
    u : ndarray, shape (4,)
        Output: ``u[1:4]``.
    scratch : ndarray
        :data:`TORQUE_SCRATCH`.
    """
    rtrd = scratch[TS_RT_RD:TS_RT_RD + 9]
    rdtr = scratch[TS_RDT_R:TS_RDT_R + 9]
    # e_R = ½ (R_dᵀ R - Rᵀ R_d)^∨
    _transpose_times(rd, r, rdtr)
    _transpose_times(r, rd, rtrd)
    er0 = 0.5 * (rdtr[7] - rtrd[7])
    er1 = 0.5 * (rdtr[2] - rtrd[2])
    er2 = 0.5 * (rdtr[3] - rtrd[3])
    wd0, wd1, wd2, ad0, ad1, ad2 = desired_rates(rd, memory, dt, params, scratch[TS_RATES:TS_RATES + 9])
    # Rᵀ R_d Ω_d and Rᵀ R_d Ω̇_d
    c0, c1, c2 = _times(rtrd, wd0, wd1, wd2)
    g0, g1, g2 = _times(rtrd, ad0, ad1, ad2)
    w = X_BODY_RATE
    w0 = x[w]
    w1 = x[w + 1]
    w2 = x[w + 2]
    # h = Ω̂ (Rᵀ R_d Ω_d) - Rᵀ R_d Ω̇_d, then J h
    jh0, jh1, jh2 = _times(nominal[V_INERTIA:V_INERTIA + 9], w1 * c2 - w2 * c1 - g0, w2 * c0 - w0 * c2 - g1,
                           w0 * c1 - w1 * c0 - g2)
    gyro0, gyro1, gyro2 = rate_cross_momentum(w0, w1, w2, nominal)
    kr = params[P_KR]
    kw = params[P_KOMEGA]
    u[1] = -kr * er0 - kw * (w0 - c0) + gyro0 - jh0
    u[2] = -kr * er1 - kw * (w1 - c1) + gyro1 - jh1
    u[3] = -kr * er2 - kw * (w2 - c2) + gyro2 - jh2


@allocation_free
def law(t, x, ref, nominal, params, memory, dt, u, scratch):
    """SE(3) geometric tracking (module docstring); returns 1 if anything was clipped.

    ``scratch``: :data:`sim_core.controllers.common.SCRATCH` (this law's :data:`SCRATCH`, then the
    heading's sines and cosines kept at ``SCRATCH_YAW_TRIG``).

    Parameters
    ----------
    t, x, ref, nominal, params, memory, dt, u, scratch
        The law signature (:func:`sim_core.controllers.kernel.control_law_into`): time (s), state
        (17,), reference sample (15,), nominal vehicle vector, this controller's parameter vector
        (:data:`PARAMETERS`), its memory (:data:`MEMORY`, updated), control period (s), output ``U`` (4,), and the scratch
        (:data:`sim_core.controllers.common.SCRATCH`, this law's :data:`SCRATCH` first).

    Returns
    -------
    int
        1 if the command was clipped (or the tilt limited), else 0.
    """
    f = scratch[S_FORCE:S_FORCE + 3]
    tilt_limited = position_force(x, ref, nominal[V_MASS], params[P_OUTER:P_OUTER + OUTER_LOOP_SIZE],
                                  0.0, 0.0, 0.0, f)
    r = scratch[S_ROTATION:S_ROTATION + 9]
    rd = scratch[S_ROTATION_DESIRED:S_ROTATION_DESIRED + 9]
    q = X_QUATERNION
    r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7], r[8] = rotation_matrix(x[q], x[q + 1], x[q + 2], x[q + 3])
    desired_attitude(f, ref[R_YAW], rd, scratch[SCRATCH_YAW_TRIG:SCRATCH_YAW_TRIG + YAW_TRIG_SIZE])
    u[0] = f[0] * r[2] + f[1] * r[5] + f[2] * r[8]
    attitude_torque(x, r, rd, nominal, params, memory, dt, u, scratch[S_TORQUE:S_TORQUE + TORQUE_SCRATCH_SIZE])
    clipped = clip_inputs(u, params[P_LIMITS:P_LIMITS + INPUT_LIMITS_SIZE])
    if clipped or tilt_limited:
        return 1
    return 0
