"""Dynamic-similarity mapping of a satellite maneuver onto a quadrotor flight in the lab (docs/DESIGN.md §12).

A lab point is ``p = c + λ_L M (r − r_a)`` at lab time ``t_lab = λ_T t``: ``r`` is the LVLH relative
position (m), ``r_a`` the anchor (the centre of the box around the maneuver and the target, or the
target), ``c`` the hover centre, ``M`` the signed permutation from LVLH to lab axes (default lab x =
along-track, y = cross-track, z = radial), λ_L lab metres per orbit metre and λ_T lab seconds per
orbit second. Velocities scale by λ_L/λ_T, accelerations by λ_L/λ_T², angular accelerations by
1/λ_T²; the lab's "orbit rate" is ``n_lab = n/λ_T``.

- λ_L: the largest scale that keeps the maneuver and the target inside the flight volume, times
  ``fill_fraction`` (or the lab's fixed ``length_scale``).
- λ_T: the flight-time budget over the maneuver's duration (or the lab's fixed ``time_scale``).
  Smaller λ_T compresses time and raises every acceleration by 1/λ_T², so the quadrotor's
  capability bounds it below (``time_scale_range.minimum``) and the budget above. On a vehicle
  with aerodynamics the demands include the drag of the planned motion through still air: the
  rotors must give ``a + g e3 + D(v)/m`` (:func:`specific_thrust_with_drag`), and each check's
  ``drag`` says how much of it is drag.

The dimensionless groups (``duration × n``, ``peak acceleration × T²/L``, ``peak speed × T/L``,
``peak thrust acceleration × T²/L`` and ``attitude-hold angular acceleration × T²``, with
``T = 1/n`` and ``L`` the maneuver size) are computed on each side from that side's own
quantities and agree to rounding.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel

from sim_core import quaternion
from sim_core.errors import ParameterError
from sim_core.satellite.design import (LAG_MARGIN, VehicleResponse, closed_loop_bandwidth_rad_s, critical_lag_s,
                                       feedback_gain, heading_authority, minimum_stable_time_scale, thrust_authority_lvlh)
from sim_core.satellite.maneuvers import attitude_hold_torque, exceedance_intervals, required_thrust
from sim_core.satellite.relative_motion import cw_natural_acceleration
from sim_core.satellite.similarity import (FINE_SAMPLES, SimilarityMap, _geometry, _Geometry, maneuver_size_m,
                                           planned_twin_track_m, satellite_samples, similarity_map)
from sim_core.satellite.specification import LabSpec, SatelliteControllerSettings, SatelliteSpec
from sim_core.vehicle import GRAVITY_M_S2, VehicleParameters

if TYPE_CHECKING:
    from sim_core.satellite.request import MappingRequest

Array = NDArray[np.float64]
__all__ = ["SimilarityMap", "similarity_map", "satellite_samples", "maneuver_size_m", "map_satellite", "map_emulation",
           "quadrotor_capability", "quadrotor_parameters", "MappingResult", "drag_specific_force",
           "specific_thrust_with_drag"]
OUTPUT_SAMPLES = 201
"""Samples of the trajectories in a :class:`MappingResult`."""
BODY_AXES = ("x", "y", "z")
LAB_AXES = ("x", "y", "z")


# --- result model --------------------------------------------------------------------------------

class Check(BaseModel):
    """One limit: what the emulation needs against what is available.

    ``drag``: for the quadrotor's dynamic limits on a vehicle with aerodynamic coefficients, the
    part of ``required`` that the drag of the planned motion through still air adds (``required``
    less the same demand without drag; negative where the drag helps, e.g. braking); None where no
    aerodynamic term enters.
    """

    required: float
    available: float
    unit: str
    ok: bool
    description: str
    drag: float | None = None


class Reason(BaseModel):
    """A violated limit, by how much, in words."""

    limit: str
    required: float
    available: float
    unit: str
    message: str


class TimeScaleRange(BaseModel):
    """λ_T that the quadrotor's limits allow (``minimum``, None when nothing accelerates) and the budget allows (``maximum``)."""

    minimum: float | None
    maximum: float


class LabTrajectory(BaseModel):
    """The scaled trajectory the quadrotor flies (lab frame, z up)."""

    time_s: list[float]
    position_m: list[list[float]]
    velocity_m_s: list[list[float]]
    acceleration_m_s2: list[list[float]]
    yaw_rad: float


class ThrustExceedance(BaseModel):
    """An interval in which the satellite would need more thrust than it has on one body axis."""

    axis: str
    start_s: float
    end_s: float
    peak_n: float
    limit_n: float


class SatelliteProfile(BaseModel):
    """The satellite's own maneuver (orbit side, LVLH) and what it needs of its actuators."""

    time_s: list[float]
    position_m: list[list[float]]
    velocity_m_s: list[list[float]]
    acceleration_m_s2: list[list[float]]
    thrust_lvlh_n: list[list[float]]
    thrust_body_n: list[list[float]]
    peak_thrust_body_n: list[float]
    thrust_max_n: list[float]
    thrust_exceedances: list[ThrustExceedance]
    delta_v_m_s: float
    hold_torque_nm: list[float]
    torque_max_nm: list[float]


class QuadrotorParameter(BaseModel):
    """One satellite parameter as the quadrotor must emulate it: its orbit value, scaled to the lab, beside what the quadrotor can give.

    ``decides``: whether the row decides the mapping's feasibility (then a row that is not ``ok``
    is one of the mapping's ``reasons``, under the row's name); a row that does not decide says
    what it would matter for in ``description``.
    """

    name: str
    satellite_value: float
    lab_value: float
    available: float | None
    unit: str
    ok: bool
    decides: bool
    description: str


class LoopReport(BaseModel):
    """The satellite's GNC closed through the quadrotor (docs/DESIGN.md §13): bandwidths and the stability bound.

    ``gnc_bandwidth_*``: ``max |eig(A − B K)|`` of the GNC on the CW model, in orbit and in lab time
    (``/λ_T``). ``vehicle_lag_s``: the quadrotor's low-frequency acceleration lag (lab s) from its
    closed-loop model, when known. ``critical_lag_orbit_s``: the largest first-order lag the
    pass-mode loop stands (orbit s). ``minimum_time_scale``: ``LAG_MARGIN`` × the smallest λ_T at
    which the GNC closed through the vehicle's whole response (motor lag included) is stable; the
    loop is called stable when λ_T is at least that. It decides feasibility only with ``lab_forces: pass``: the
    model-following modes integrate the satellite in orbit and never close its GNC through the
    vehicle's lag.
    """

    lab_forces: str
    gnc_bandwidth_orbit_rad_s: float
    gnc_bandwidth_lab_rad_s: float
    vehicle_lag_s: float | None
    vehicle_bandwidth_rad_s: float | None
    critical_lag_orbit_s: float | None
    lag_margin: float
    minimum_time_scale: float | None
    stable: bool | None
    decides: bool


class MappingResult(BaseModel):
    """Everything the mapping found (JSON-ready through ``model_dump()``)."""

    feasible: bool
    length_scale: float
    time_scale: float
    time_scale_range: TimeScaleRange
    reasons: list[Reason]
    orbit: dict[str, float]
    maneuver: dict[str, Any]
    lab: dict[str, Any]
    attitude: dict[str, Any]
    quadrotor: dict[str, Check]
    quadrotor_parameters: list[QuadrotorParameter]
    loop: LoopReport
    satellite_limits: dict[str, Check]
    dimensionless_groups: dict[str, dict[str, float]]
    trajectory: LabTrajectory
    satellite: SatelliteProfile


# --- quadrotor capability and demands ------------------------------------------------------------

def quadrotor_capability(vehicle: VehicleParameters, lab: LabSpec) -> dict[str, float]:
    """What the quadrotor may use while emulating.

    Capabilities that feedback needs headroom on carry the capability margin ``k``:

    - horizontal acceleration ``k g tan(tilt limit)``;
    - climb ``k (U1max/m − g)``, descent ``k (g − U1min/m)``;
    - roll/pitch angular acceleration ``k · 2 l b min(Ω_max² − Ω_h², Ω_h² − Ω_min²) / max(Ixx, Iyy)``,
      the differential thrust available around hover with the total thrust unchanged.

    Hard limits the reference itself must stay within (the controller clips at them):

    - tilt: the emulation tilt limit;
    - thrust: ``U1max`` (all rotors at full speed);
    - speed: the lab's ``max_speed_m_s``.

    The drag does not lower these figures: it is on the demand side, ``a + D(v)/m`` at each sample of
    the planned motion (:func:`specific_thrust_with_drag`), which the mapping compares with them.

    Parameters
    ----------
    vehicle : VehicleParameters
        The lab quadrotor: mass, inertia, arm length, thrust coefficient, rotor-speed range.
    lab : LabSpec
        The lab: capability margin ``k``, emulation tilt limit and speed limit.

    Returns
    -------
    dict of str to float
        ``horizontal_acceleration``, ``climb_acceleration``, ``descent_acceleration`` (lab m/s²,
        magnitudes; climb and descent are positive only while ``U1min < m g < U1max``), ``thrust``
        (N), ``tilt`` (deg, not rad), ``speed`` (lab m/s) and ``angular_acceleration`` (rad/s²).
    """
    k = lab.capability_margin
    g = GRAVITY_M_S2
    m = vehicle.mass_kg
    tilt = math.radians(lab.emulation_tilt_limit_deg)
    hover_sq = vehicle.hover_rotor_speed_rad_s**2
    delta_sq = min(vehicle.rotor_speed_max_rad_s**2 - hover_sq, hover_sq - vehicle.rotor_speed_min_rad_s**2)
    inertia = vehicle.inertia
    alpha = 2.0 * vehicle.arm_length_m * vehicle.thrust_coefficient * delta_sq / max(inertia[0, 0], inertia[1, 1])
    return {
        "horizontal_acceleration": k * g * math.tan(tilt),
        "climb_acceleration": k * (vehicle.thrust_max_n / m - g),
        "descent_acceleration": k * (g - vehicle.thrust_min_n / m),
        "thrust": vehicle.thrust_max_n,
        "tilt": lab.emulation_tilt_limit_deg,
        "speed": lab.max_speed_m_s,
        "angular_acceleration": k * alpha,
    }


def _thrust_direction(a_lab: Array) -> tuple[Array, Array]:
    """Specific thrust ``a + g e3`` (K, 3) and its norm (K,)."""
    f = a_lab.copy()
    f[:, 2] += GRAVITY_M_S2
    return f, np.sqrt(np.einsum("ij,ij->i", f, f))


def _drag_components(vehicle: VehicleParameters, vx: Array, vy: Array, vz: Array, fx: Array, fy: Array, fz: Array,
                     yaw_rad: float | Array) -> tuple[Array, Array, Array]:
    """:func:`drag_specific_force` on components (each (K,)): returns the lab components of ``D/m``."""
    if np.ndim(yaw_rad) == 0:
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    else:  # a heading per sample
        c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    # In the heading's frame (lab rotated by −ψ about z) the attitude is the shortest tilt taking e3
    # to b = f/|f|: R_tilt = I + [e3 × b]× + [e3 × b]×² / (1 + b_z), whose columns are the body axes.
    px, py = c * fx + s * fy, -s * fx + c * fy
    norm = np.sqrt(fx * fx + fy * fy + fz * fz)
    safe = np.where(norm > 0.0, norm, 1.0)
    bx, by, bz = px / safe, py / safe, np.where(norm > 0.0, fz / safe, 1.0)
    # Within 1e-6 of upside down (a demand below free fall: thrust would point down) that tilt is
    # singular; there the body axes are those of the tilt to −b with body y reversed, [x'(−b), −y'(−b), b].
    flip = 1.0 + bz < 1e-6
    sign = np.where(flip, -1.0, 1.0)
    tx, ty, tz = sign * bx, sign * by, sign * bz
    h = 1.0 / (1.0 + tz)
    xx, xy, xz = 1.0 - tx * tx * h, -tx * ty * h, -tx                              # body x
    yx, yy, yz = sign * (-tx * ty * h), sign * (1.0 - ty * ty * h), sign * (-ty)   # body y
    wx, wy = c * vx + s * vy, -s * vx + c * vy
    ux, uy, uz = wx * xx + wy * xy + vz * xz, wx * yx + wy * yy + vz * yz, wx * bx + wy * by + vz * bz
    m = vehicle.mass_kg
    rotors = 4.0 * np.sqrt(m * norm / (4.0 * vehicle.thrust_coefficient))  # Σ Ω_i, the rotors sharing the thrust
    speed = np.sqrt(ux * ux + uy * uy + uz * uz)
    k_d, k_z = vehicle.rotor_drag_coefficient_kg_rad, vehicle.inflow_coefficient_kg_rad
    (c0, c1, c2), (p0, p1, p2) = vehicle.body_drag_n_s_m, vehicle.parasitic_drag_n_s2_m2
    # −F in body axes, per unit mass.
    dx = ((rotors * k_d + c0) + p0 * speed) * ux / m
    dy = ((rotors * k_d + c1) + p1 * speed) * uy / m
    dz = ((rotors * k_z + c2) + p2 * speed) * uz / m
    ex, ey = dx * xx + dy * yx + dz * bx, dx * xy + dy * yy + dz * by
    return c * ex - s * ey, s * ex + c * ey, dx * xz + dy * yz + dz * bz


def drag_specific_force(vehicle: VehicleParameters, velocity_m_s: Array, specific_thrust_m_s2: Array,
                        yaw_rad: float = 0.0) -> Array:
    """The drag ``D(v)/m`` (m/s², lab frame) the rotors must overcome at velocity ``v`` in still air.

    The plant's aerodynamics (:func:`sim_core.rigid_body.aerodynamic_wrench`, docs/DESIGN.md §7.1)
    for the attitude whose thrust axis is ``f / |f|`` at heading ``yaw_rad`` as the controllers
    build it (:func:`sim_core.controllers.common.attitude_from_force`: the heading, then the
    shortest tilt to the thrust axis), the four rotors at the speed ``Ω = sqrt(m |f| / (4 b))`` that
    gives the thrust ``m |f|`` (their small differences for the torques left out), and the body
    rates' share ``ω × r_i`` of the hub velocities left out (an emulation tilts slowly): with
    ``u = Rᵀ v`` the body-frame velocity, the aerodynamic force is
    ``F = R (−4 Ω (k_d u_x, k_d u_y, k_z u_z) − |u| diag(c_D) u − diag(c) u)`` (rotor drag in the
    rotor plane, induced inflow along the thrust axis: climbing lowers the thrust per Ω, parasitic
    and linear body drag), and ``D = −F``.

    Parameters
    ----------
    vehicle : VehicleParameters
        The quadrotor: mass, thrust coefficient ``b``, ``k_d``, ``k_z``, ``c_D``, linear body drag ``c``.
    velocity_m_s : ndarray, shape (K, 3)
        Lab velocity (m/s); the air is still.
    specific_thrust_m_s2 : ndarray, shape (K, 3)
        The thrust per unit mass ``f`` (m/s²) the rotors deliver: its direction is the thrust axis,
        its norm sets the rotor speed.
    yaw_rad : float
        Heading of the body x axis about lab z (rad).

    Returns
    -------
    ndarray, shape (K, 3)
        ``D(v)/m`` (m/s²), lab frame: along the motion, what the thrust must add to ``m a + m g e3``.
    """
    v = np.asarray(velocity_m_s, dtype=float)
    f = np.asarray(specific_thrust_m_s2, dtype=float)
    return np.stack(_drag_components(vehicle, v[:, 0], v[:, 1], v[:, 2], f[:, 0], f[:, 1], f[:, 2], yaw_rad), axis=1)


DRAG_ITERATIONS = 50
"""Most fixed-point steps of the specific thrust ``f = a + g e3 + D(v, f)/m`` (it converges in a few)."""


def specific_thrust_with_drag(vehicle: VehicleParameters, acceleration_m_s2: Array, velocity_m_s: Array,
                              yaw_rad: float | Array = 0.0, initial_drag_m_s2: Array | None = None) -> tuple[Array, Array]:
    """Thrust per unit mass ``f = a + g e3 + D(v)/m`` that flies acceleration ``a`` at velocity ``v`` in still air.

    ``D`` (:func:`drag_specific_force`) depends on ``f`` through the attitude (thrust axis ``f/|f|``)
    and the rotor speed (``|f|``), so ``f`` is the fixed point of ``f ← a + g e3 + D(v, f)/m`` from
    ``a + g e3`` (or ``a + g e3 + initial_drag_m_s2``), iterated until no component moves by more than 1e-13 of the largest ``|f|``
    component (at most :data:`DRAG_ITERATIONS` steps; the drag's sensitivity to ``f`` is a small
    fraction of one, so a few steps do).

    Parameters
    ----------
    vehicle : VehicleParameters
        The quadrotor.
    acceleration_m_s2, velocity_m_s : ndarray, shape (K, 3)
        The planned lab acceleration (m/s²) and velocity (m/s), lab frame, z up.
    yaw_rad : float or ndarray, shape (K,)
        The held heading (rad), or the heading at each sample.
    initial_drag_m_s2 : ndarray, shape (K, 3), optional
        A first guess of ``D/m`` (a nearby solution) to start from; zero when omitted.

    Returns
    -------
    f : ndarray, shape (K, 3)
        Specific thrust (m/s²).
    drag : ndarray, shape (K, 3)
        Its drag part ``D(v)/m`` (m/s²).
    """
    a = np.asarray(acceleration_m_s2, dtype=float)
    v = np.asarray(velocity_m_s, dtype=float)
    vx, vy, vz = v[:, 0], v[:, 1], v[:, 2]
    ax, ay, az = a[:, 0], a[:, 1], a[:, 2] + GRAVITY_M_S2
    scale = max(1.0, float(np.abs(a).max()) + GRAVITY_M_S2)
    if initial_drag_m_s2 is None:
        dx = dy = dz = np.zeros_like(ax)
    else:
        guess = np.asarray(initial_drag_m_s2, dtype=float)
        dx, dy, dz = guess[:, 0], guess[:, 1], guess[:, 2]
    for _ in range(DRAG_ITERATIONS):
        nx, ny, nz = _drag_components(vehicle, vx, vy, vz, ax + dx, ay + dy, az + dz, yaw_rad)
        step = max(float(np.abs(nx - dx).max()), float(np.abs(ny - dy).max()), float(np.abs(nz - dz).max()))
        dx, dy, dz = nx, ny, nz
        if step <= 1e-13 * scale:
            break
    drag = np.stack([dx, dy, dz], axis=1)
    return np.stack([ax + dx, ay + dy, az + dz], axis=1), drag


def _tilt_angular_acceleration(b: Array, dt: float) -> float:
    """Peak ``|b × b̈|`` (rad/s²) of the unit thrust direction ``b`` (K, 3) sampled every ``dt``.

    With the yaw held, the body's roll/pitch rate is ``ω⊥ = b × ḃ``, so its angular acceleration
    is ``d/dt (b × ḃ) = b × b̈``; ``b̈`` by second-order finite differences (one-sided at the ends).
    """
    dd = np.empty_like(b)
    dd[1:-1] = b[2:] - 2.0 * b[1:-1] + b[:-2]
    dd[0] = 2.0 * b[0] - 5.0 * b[1] + 4.0 * b[2] - b[3]
    dd[-1] = 2.0 * b[-1] - 5.0 * b[-2] + 4.0 * b[-3] - b[-4]
    cx = b[:, 1] * dd[:, 2] - b[:, 2] * dd[:, 1]
    cy = b[:, 2] * dd[:, 0] - b[:, 0] * dd[:, 2]
    cz = b[:, 0] * dd[:, 1] - b[:, 1] * dd[:, 0]
    return float(np.sqrt((cx * cx + cy * cy + cz * cz).max())) / (dt * dt)


_DRAG_LIMITS = ("horizontal_acceleration", "climb_acceleration", "descent_acceleration", "thrust", "tilt",
                "angular_acceleration")
"""The quadrotor limits whose demand includes the drag of the planned motion (all but the speed)."""


class _Demands:
    """Quadrotor-side demands as functions of λ_T, at a fixed λ_L.

    Lab accelerations scale exactly as 1/λ_T² and speeds as 1/λ_T. Without aerodynamics
    (``vehicle`` None or with no aerodynamic coefficient) the acceleration limits give λ_T in
    closed form; thrust, tilt and the tilt's angular acceleration depend on λ_T through
    ``a + g e3`` and are found by bisection (each grows monotonically as λ_T shrinks). With
    aerodynamics every demand but the speed is taken on the specific thrust
    ``f = a/λ_T² + g e3 + D(v/λ_T)/m`` (:func:`specific_thrust_with_drag`): rotor drag grows as
    1/λ_T, parasitic drag as 1/λ_T², so no single power of λ_T remains and λ_T is found
    numerically for all of them (secant steps, :func:`_smallest_time_scale`). Each λ_T's ``f`` is
    kept, and a new one starts its fixed point from the nearest kept one (converged to 1e-13
    either way).
    """

    def __init__(self, fine: dict[str, Array], length_scale: float, lab_from_lvlh: Array, duration_s: float,
                 mass_kg: float, vehicle: VehicleParameters | None = None, yaw_rad: float = 0.0) -> None:
        self.a = fine["acceleration_m_s2"] @ lab_from_lvlh.T * length_scale  # × 1/λ_T²
        self.v = fine["velocity_m_s"] @ lab_from_lvlh.T * length_scale       # × 1/λ_T
        self.dt = duration_s / (len(fine["time_s"]) - 1)
        self.mass = mass_kg
        self.vehicle = vehicle if vehicle is not None and vehicle.has_aerodynamics else None
        self.yaw = yaw_rad
        self._thrust: dict[float, tuple[Array, Array]] = {}
        self.scaling = {
            "horizontal_acceleration": (float(np.linalg.norm(self.a[:, :2], axis=1).max()), 2),
            "climb_acceleration": (float(max(self.a[:, 2].max(), 0.0)) + 0.0, 2),  # + 0.0 turns -0.0 into 0.0
            "descent_acceleration": (float(max(-self.a[:, 2].min(), 0.0)) + 0.0, 2),
            "speed": (float(np.linalg.norm(self.v, axis=1).max()), 1),
        }

    def specific_thrust(self, time_scale: float) -> tuple[Array, Array]:
        """``f`` (K, 3) and its drag part ``D/m`` (K, 3) at λ_T = ``time_scale`` (m/s²; the drag zero without aerodynamics)."""
        if time_scale not in self._thrust:
            a = self.a / time_scale**2
            if self.vehicle is None:
                f, _ = _thrust_direction(a)
                drag = np.zeros_like(f)
            else:
                # Start from the nearest λ_T solved so far, its drag scaled as the rotor drag's 1/λ_T.
                near = min((s for s in self._thrust if 0.0 < s / time_scale < math.inf),
                           key=lambda s: abs(math.log(s / time_scale)), default=None)
                guess = None if near is None else self._thrust[near][1] * (near / time_scale)
                f, drag = specific_thrust_with_drag(self.vehicle, a, self.v / time_scale, self.yaw, guess)
            if len(self._thrust) > 256:
                self._thrust.clear()
            self._thrust[time_scale] = (f, drag)
        return self._thrust[time_scale]

    def value(self, name: str, time_scale: float, drag: bool = True) -> float:
        """The demand ``name`` at λ_T = ``time_scale`` (units of :data:`_UNITS`); ``drag=False`` leaves the aerodynamics out."""
        if name in self.scaling and (self.vehicle is None or not drag or name == "speed"):
            base, power = self.scaling[name]
            return base / time_scale**power
        if self.vehicle is None or not drag:
            f, norm = _thrust_direction(self.a / time_scale**2)
        else:
            f = self.specific_thrust(time_scale)[0]
            norm = np.sqrt(np.einsum("ij,ij->i", f, f))
        if name == "horizontal_acceleration":
            return float(np.sqrt(f[:, 0] ** 2 + f[:, 1] ** 2).max())
        if name == "climb_acceleration":
            return float(max((f[:, 2] - GRAVITY_M_S2).max(), 0.0)) + 0.0
        if name == "descent_acceleration":
            return float(max((GRAVITY_M_S2 - f[:, 2]).max(), 0.0)) + 0.0
        if name == "thrust":
            return float(self.mass * norm.max())
        if name == "tilt":
            return float(np.degrees(np.arccos(np.clip((f[:, 2] / norm).min(), -1.0, 1.0))))
        return _tilt_angular_acceleration(f / norm[:, None], self.dt * time_scale)

    def drag_share(self, name: str, time_scale: float) -> float | None:
        """How much of demand ``name`` at λ_T the aerodynamics add: the demand less the same without drag.

        None where no aerodynamic term enters (no coefficients, or the speed); negative where the
        drag helps (it brakes a decelerating vehicle).
        """
        if self.vehicle is None or name not in _DRAG_LIMITS:
            return None
        return self.value(name, time_scale) - self.value(name, time_scale, drag=False)

    def moves(self) -> bool:
        return any(base > 0 for base, _ in self.scaling.values())

    def closed_form(self, name: str) -> bool:
        """Whether demand ``name`` is a single power of 1/λ_T (its smallest λ_T in closed form)."""
        return name in self.scaling and (self.vehicle is None or name == "speed")

    def smallest_time_scale(self, name: str, available: float, start: float) -> float:
        """Smallest λ_T at which demand ``name`` is within ``available`` (0 when none is needed)."""
        if self.closed_form(name):
            base, power = self.scaling[name]
            return (base / available) ** (1.0 / power) if base > 0 else 0.0
        # Probing small λ_T makes demands ∝ 1/λ_T² overflow to inf: that reads "does not fit", as it should,
        # and so must a NaN of inf - inf (NaN > 1 is False, which would read "fits").
        def ratio(s: float) -> float:
            r = self.value(name, s) / available
            return r if r == r else math.inf

        with np.errstate(over="ignore", invalid="ignore"):
            return _smallest_time_scale(ratio, start, secant=self.vehicle is not None)


def _smallest_time_scale(ratio: Callable[[float], float], start: float, rel_tol: float = 1e-7,
                         secant: bool = False) -> float:
    """Smallest λ_T with ``ratio(λ_T) <= 1`` for a ratio that decreases with λ_T, to ``rel_tol`` of λ_T.

    From ``start`` it halves or doubles λ_T until the answer is bracketed, then narrows the bracket
    by log bisection, or with ``secant`` by secant steps on ``log ratio`` against ``log λ_T`` (a
    demand that goes as a sum of powers of 1/λ_T is nearly a straight line there), each followed by
    a probe ``rel_tol``/2 past it so that a step that lands next to the answer closes the bracket
    (a bisection step where a secant step would not shrink it by half). The answer always meets the
    limit (``ratio <= 1`` there): the bracket keeps a fitting upper end.

    Parameters
    ----------
    ratio : callable
        Demand over capability at a λ_T.
    start : float
        λ_T to start from (> 0).
    rel_tol : float
        Relative width of the final bracket.
    secant : bool
        Secant steps instead of bisection.

    Returns
    -------
    float
        The upper end of the final bracket; 0 when even λ_T < 1e-12 fits, infinity when no
        λ_T < 1e12 does.
    """
    hi = start
    r_hi = ratio(hi)
    if r_hi <= 1.0:
        while True:
            lo = 0.5 * hi
            if lo < 1e-12:
                return 0.0
            r_lo = ratio(lo)
            if r_lo > 1.0:
                break
            hi, r_hi = lo, r_lo
    else:
        lo, r_lo = hi, r_hi
        while r_hi > 1.0:
            lo, r_lo = hi, r_hi
            hi *= 2.0
            if hi > 1e12:
                return math.inf
            r_hi = ratio(hi)
    if not secant:
        while hi / lo > 1.0 + rel_tol:
            mid = math.sqrt(lo * hi)
            if ratio(mid) > 1.0:
                lo = mid
            else:
                hi = mid
        return hi
    step = 0.5 * math.log1p(rel_tol)
    while hi / lo > 1.0 + rel_tol:
        x_lo, x_hi = math.log(lo), math.log(hi)
        width = x_hi - x_lo
        x = 0.5 * (x_lo + x_hi)
        if r_hi > 0.0:
            y_lo, y_hi = math.log(r_lo), math.log(r_hi)
            guess = x_hi - y_hi * width / (y_hi - y_lo) if y_lo > y_hi else math.nan
            if x_lo < guess < x_hi:
                x = guess
        for probe in (x, None):
            if probe is None:  # a probe just past the step, towards the answer
                probe = x + step if r_x > 1.0 else x - step
                if not x_lo < probe < x_hi:
                    break
            mid = math.exp(probe)
            r_x = ratio(mid)
            if r_x > 1.0:
                lo, r_lo = mid, r_x
            else:
                hi, r_hi = mid, r_x
        if math.log(hi) - math.log(lo) > 0.5 * width:  # the secant crept: halve the bracket
            mid = math.sqrt(lo * hi)
            r_mid = ratio(mid)
            if r_mid > 1.0:
                lo, r_lo = mid, r_mid
            else:
                hi, r_hi = mid, r_mid
    return hi


# --- groups --------------------------------------------------------------------------------------

def _box_size(points: Array, extra: Array) -> float:
    allpts = np.vstack([points, extra[None]])
    return float(np.linalg.norm(allpts.max(axis=0) - allpts.min(axis=0)))


def _groups(size_m: float, n: float, duration_s: float, r: Array, v: Array, a: Array, target: Array,
            lab_from_lvlh: Array, hold_alpha: float) -> dict[str, float]:
    """Dimensionless groups from one side's own quantities, in that side's axes and units.

    ``r, v, a`` are that side's positions, velocities and accelerations; ``target`` the target's
    position there; ``lab_from_lvlh`` the axes of that side relative to LVLH (identity on orbit).
    """
    period_unit = 1.0 / n
    u = a - cw_natural_acceleration(n, (r - target) @ lab_from_lvlh, v @ lab_from_lvlh) @ lab_from_lvlh.T
    return {
        "duration_x_mean_motion": duration_s * n,
        "peak_acceleration": float(np.linalg.norm(a, axis=1).max()) * period_unit**2 / size_m,
        "peak_speed": float(np.linalg.norm(v, axis=1).max()) * period_unit / size_m,
        "peak_thrust_acceleration": float(np.linalg.norm(u, axis=1).max()) * period_unit**2 / size_m,
        "attitude_hold_angular_acceleration": hold_alpha * period_unit**2,
    }


def _hold_angular_acceleration(satellite: SatelliteSpec, n: float) -> float:
    inertia = satellite.inertia
    torque = attitude_hold_torque(inertia, satellite.rotation_body_to_lvlh(), n)
    return float(np.linalg.norm(np.linalg.solve(inertia, torque)))


# --- the mapping ---------------------------------------------------------------------------------

_UNITS = {
    "horizontal_acceleration": "m/s²", "climb_acceleration": "m/s²", "descent_acceleration": "m/s²",
    "thrust": "N", "tilt": "deg", "speed": "m/s", "angular_acceleration": "rad/s²",
}
_DESCRIPTIONS = {
    "horizontal_acceleration": "peak horizontal acceleration (with the drag D(v)/m) vs capability_margin × g·tan(emulation tilt limit)",
    "climb_acceleration": "peak upward acceleration (with the drag D(v)/m) vs capability_margin × (U1max/m − g)",
    "descent_acceleration": "peak downward acceleration (with the drag D(v)/m) vs capability_margin × (g − U1min/m)",
    "thrust": "peak total thrust vs U1max",
    "tilt": "peak tilt needed vs the emulation tilt limit",
    "speed": "peak lab speed vs the lab's max_speed_m_s",
    "angular_acceleration": "peak roll/pitch angular acceleration of the tilt vs capability_margin × the differential-thrust authority around hover",
}


def _fmt(x: float) -> str:
    return f"{x:.4g}"


class _Checks:
    """Limits checked so far: one :class:`Check` each, and a :class:`Reason` for each that fails."""

    def __init__(self) -> None:
        self.checks: dict[str, Check] = {}
        self.reasons: list[Reason] = []

    def add(self, name: str, required: float, available: float, unit: str, description: str,
            message: Callable[[], str], ok: bool | None = None, drag: float | None = None) -> None:
        """Record limit ``name``; ``message()`` (built only when it fails) says by how much and what would help."""
        ok = required <= available * (1.0 + 1e-9) if ok is None else ok
        self.checks[name] = Check(required=required, available=available, unit=unit, ok=ok, description=description,
                                  drag=drag)
        if not ok:
            self.reasons.append(Reason(limit=name, required=required, available=available, unit=unit, message=message()))


def _percent_over(required: float, available: float) -> str:
    return _over(required, available)


def _check_quadrotor(checks: _Checks, demands: _Demands, capability: dict[str, float], lam_t: float,
                     duration: float, lab: LabSpec) -> float | None:
    """The quadrotor's dynamic limits at λ_T; returns the smallest λ_T they all allow (None if nothing moves).

    On a vehicle with aerodynamics each demand but the speed includes the drag of the planned motion
    through still air (:class:`_Demands`); the check's ``drag`` and description say how much of it
    that is.
    """
    lam_t_budget = lab.flight_time_budget_s / duration
    minima: dict[str, float] = {}
    if demands.moves():
        # Closed forms first; then a limit that fits at the largest minimum found so far (and at λ_T)
        # has its own minimum below it and cannot raise the range's minimum: it is not solved for.
        floor = 0.0
        for name in sorted(_UNITS, key=lambda n: not demands.closed_form(n)):
            available = capability[name]
            if (not demands.closed_form(name) and 0.0 < floor < math.inf and demands.value(name, floor) / available <= 1.0
                    and demands.value(name, lam_t) / available <= 1.0):
                continue
            minima[name] = demands.smallest_time_scale(name, available, lam_t)
            floor = max(floor, minima[name])
    for name in _UNITS:
        required, available, fit = demands.value(name, lam_t), capability[name], minima.get(name)
        drag = demands.drag_share(name, lam_t)
        description = _DESCRIPTIONS[name] if drag is None else (
            f"{_DESCRIPTIONS[name]}; the drag of the planned motion through still air (rotor drag, induced inflow, "
            f"parasitic and body drag) adds {_fmt(drag)} {_UNITS[name]} of the {_fmt(required)} {_UNITS[name]} required")

        def message(name=name, required=required, available=available, fit=fit) -> str:
            hint = "" if fit is None or not math.isfinite(fit) else (
                f"; a time scale λ_T ≥ {_fmt(fit)} (a {_fmt(fit * duration)} s flight) would meet it, "
                f"the flight-time budget allows λ_T ≤ {_fmt(lam_t_budget)} ({_fmt(lab.flight_time_budget_s)} s)")
            return (f"{name}: {_DESCRIPTIONS[name].split(' vs ')[0]} is {_fmt(required)} {_UNITS[name]}, available "
                    f"{_fmt(available)} {_UNITS[name]}: {_percent_over(required, available)}" + hint)

        checks.add(name, required, available, _UNITS[name], description, message, drag=drag)
    lam_t_min = max(minima.values()) if minima else None
    return lam_t_min if lam_t_min is not None and math.isfinite(lam_t_min) else None


def _check_lab(checks: _Checks, geo: _Geometry, sm: SimilarityMap, duration: float, lab: LabSpec) -> None:
    """Flight-time budget, flight volume and the held attitude's tilt."""
    lam_t, budget = sm.time_scale, lab.flight_time_budget_s
    lab_duration = lam_t * duration
    checks.add("flight_time_budget", lab_duration, budget, "s",
               "lab flight duration λ_T × maneuver duration vs the flight-time budget",
               lambda: (f"flight_time_budget: the lab flight lasts {_fmt(lab_duration)} s (λ_T = {_fmt(lam_t)}), the budget is "
                        f"{_fmt(budget)} s: {_percent_over(lab_duration, budget)}; use λ_T ≤ {_fmt(budget / duration)}"))
    # Excursion of maneuver and target from the hover centre per lab axis and side.
    excursions = [(sm.length_scale * geo.extent_pos[j], geo.room_pos[j], f"+{LAB_AXES[j]}") for j in range(3)]
    excursions += [(sm.length_scale * geo.extent_neg[j], geo.room_neg[j], f"-{LAB_AXES[j]}") for j in range(3)]
    reach, room, side = max(excursions, key=lambda e: e[0] / e[1])
    checks.add("flight_volume", reach, room, "m",
               "largest excursion of the scaled maneuver (and target) from the hover centre vs the room to that wall",
               lambda: (f"flight_volume: the scaled maneuver reaches {_fmt(reach)} m from the hover centre towards lab {side}, "
                        f"the wall is {_fmt(room)} m away: {_percent_over(reach, room)}; use λ_L ≤ {_fmt(geo.fit_length_scale)}"))
    tilt, limit = sm.unemulated_tilt_deg, lab.emulation_tilt_limit_deg
    checks.add("held_attitude", tilt, limit, "deg",
               "roll/pitch of the satellite's held attitude (which the quadrotor cannot hold) vs the emulation tilt limit",
               lambda: (f"held_attitude: the satellite holds its body z {_fmt(tilt)}° from the lab vertical; the quadrotor "
                        f"holds only the yaw and stays within {_fmt(limit)}° of level"), ok=tilt <= limit)


def _check_satellite(checks: _Checks, sat: SatelliteSpec, fine: dict[str, Array]) -> tuple[Array, Array, list[dict]]:
    """The satellite's own thrust and attitude-hold torque; returns peak body thrust, hold torque, exceedances."""
    peak_body = np.abs(fine["force_body_n"]).max(axis=0)
    thrust_max = np.asarray(sat.thrust_max_n, dtype=float)
    exceed = exceedance_intervals(fine["time_s"], fine["force_body_n"], thrust_max, BODY_AXES)
    worst = _worst_axis(peak_body, thrust_max)
    need, have = float(peak_body[worst]), float(thrust_max[worst])

    def thrust_message() -> str:
        first = exceed[0]
        return (f"satellite_thrust: the maneuver needs {_fmt(need)} N along body {BODY_AXES[worst]}, the satellite has "
                f"{_fmt(have)} N ({_over(need, have)}); over the limit in {len(exceed)} interval(s), "
                f"first {_fmt(first['start_s'])}–{_fmt(first['end_s'])} s on body {first['axis']}")

    checks.add("satellite_thrust", need, have, "N",
               f"peak thrust on the body axis nearest its limit ({BODY_AXES[worst]}) vs the satellite's thrust_max_n",
               thrust_message, ok=bool(np.all(peak_body <= thrust_max * (1.0 + 1e-9))))
    torque = attitude_hold_torque(sat.inertia, sat.rotation_body_to_lvlh(), sat.mean_motion_rad_s)
    torque_max = np.asarray(sat.torque_max_nm, dtype=float)
    hold = np.abs(torque)
    worst_t = _worst_axis(hold, torque_max)
    need_t, have_t = float(hold[worst_t]), float(torque_max[worst_t])
    checks.add("satellite_torque", need_t, have_t, "N·m",
               "torque to hold the attitude fixed in LVLH (gyroscopic + gravity gradient) vs torque_max_nm",
               lambda: (f"satellite_torque: holding the attitude needs {_fmt(need_t)} N·m about body {BODY_AXES[worst_t]} "
                        f"(gyroscopic and gravity-gradient torque), the satellite has {_fmt(have_t)} N·m "
                        f"({_over(need_t, have_t)})"),
               ok=bool(np.all(hold <= torque_max * (1.0 + 1e-9) + 1e-18)))
    return peak_body, torque, exceed


def _both_groups(sat: SatelliteSpec, sm: SimilarityMap, geo: _Geometry, fine: dict[str, Array],
                 lab_spec: LabSpec) -> dict[str, dict[str, float]]:
    """The dimensionless groups, each side from its own quantities."""
    sm_lab_size = None if lab_spec.formation_size_m is None else sm.length_scale * float(lab_spec.formation_size_m)
    n = sat.mean_motion_rad_s
    t_lab = sm.time_to_lab(fine["time_s"])
    lab_fine = sm.lab_reference(sat, t_lab)
    n_lab = n / sm.time_scale
    target_lab = sm.position_to_lab(np.zeros(3))
    satellite = _groups(geo.size_m, n, float(fine["time_s"][-1]), fine["position_m"], fine["velocity_m_s"],
                        fine["acceleration_m_s2"], np.zeros(3), np.eye(3), _hold_angular_acceleration(sat, n))
    # A formation's member quotes both sides against the formation's size (a still member has none of its own).
    lab_size = (_box_size(lab_fine["position_m"], target_lab) if sm_lab_size is None else sm_lab_size)
    lab = _groups(lab_size, n_lab, float(t_lab[-1]), lab_fine["position_m"],
                  lab_fine["velocity_m_s"], lab_fine["acceleration_m_s2"], target_lab, sm.lab_from_lvlh,
                  _hold_angular_acceleration(sat, n_lab))
    return {"satellite": satellite, "lab": lab}


def map_satellite(request: MappingRequest, samples: int = OUTPUT_SAMPLES, vehicle: VehicleResponse | None = None) -> MappingResult:
    """Map a satellite's fixed-attitude maneuver onto a quadrotor flight in the lab.

    Parameters
    ----------
    request : MappingRequest
        Satellite, lab and quadrotor.
    samples : int
        Number of samples of the output trajectories (limits are checked on a finer grid of
        :data:`FINE_SAMPLES`).
    vehicle : VehicleResponse, optional
        The quadrotor's acceleration response from its closed-loop model
        (:func:`sim_core.satellite.vehicle_loop.scenario_acceleration_response`), for the loop's stability bound.

    Returns
    -------
    MappingResult
        ``feasible`` is true when no reason is listed; each reason names its limit, what is
        required, what is available and by how much it is exceeded.
    """
    if request.is_formation:
        raise ParameterError("satellites", "a formation: map it with sim_core.satellite.formation.map_formation")
    return map_emulation(request.satellite, request.lab, request.quadrotor(), request.satellite_controller, samples,
                         vehicle)


def map_emulation(sat: SatelliteSpec, lab: LabSpec, vehicle: VehicleParameters, satellite_controller: SatelliteControllerSettings,
                  samples: int = OUTPUT_SAMPLES, response: VehicleResponse | None = None) -> MappingResult:
    """:func:`map_satellite` from its parts (the satellite, the lab, the quadrotor's model, the satellite's GNC).

    Parameters
    ----------
    sat, lab, vehicle, satellite_controller
        As in a :class:`~sim_core.satellite.request.MappingRequest` (the vehicle built).
    samples, response
        As ``samples`` and ``vehicle`` of :func:`map_satellite`.

    Returns
    -------
    MappingResult
    """
    if samples < 2:
        raise ParameterError("samples", "must be at least 2")
    duration = sat.maneuver_duration_s
    fine = satellite_samples(sat)
    twin = planned_twin_track_m(sat, lab, satellite_controller) if lab.emulation_mode == "in_the_loop" else None
    geo = _geometry(fine["position_m"], lab, twin)
    sm = similarity_map(sat, lab, fine, satellite_controller)
    quad, sat_limits = _Checks(), _Checks()
    demands = _Demands(fine, sm.length_scale, sm.lab_from_lvlh, duration, vehicle.mass_kg, vehicle, sm.held_yaw_rad)
    lam_t_min = _check_quadrotor(quad, demands, quadrotor_capability(vehicle, lab), sm.time_scale, duration, lab)
    _check_lab(quad, geo, sm, duration, lab)
    peak_body, torque, exceed = _check_satellite(sat_limits, sat, fine)
    parameters = quadrotor_parameters(sat, lab, vehicle, sm)
    for row in parameters:
        if row.decides and not row.ok:
            quad.reasons.append(Reason(limit=row.name, required=row.lab_value, available=float(row.available or 0.0),
                                       unit=row.unit, message=f"{row.name}: {row.description}: {_fmt(row.lab_value)} {row.unit} "
                                                             f"needed, {_fmt(row.available or 0.0)} {row.unit} available: "
                                                             f"{_percent_over(row.lab_value, row.available or 0.0)}"))
    loop = loop_report(sat, lab, satellite_controller, sm, geo.size_m, response)
    if loop.decides and loop.stable is False:
        minimum = float(loop.minimum_time_scale or 0.0)
        quad.reasons.append(Reason(
            limit="gnc_loop_stability", required=minimum, available=sm.time_scale, unit="",
            message=(
                f"gnc_loop_stability: the satellite's GNC closed through the quadrotor (lab_forces: pass) reaches "
                f"{_fmt(loop.gnc_bandwidth_lab_rad_s)} rad/s in lab time; with the quadrotor's response (acceleration lag "
                f"{_fmt(float(loop.vehicle_lag_s or 0.0) * 1e3)} ms) the loop is stable with a margin of {_fmt(loop.lag_margin)} only "
                f"for λ_T ≥ {_fmt(minimum)} (a {_fmt(minimum * duration)} s flight; now λ_T = {_fmt(sm.time_scale)}): raise the "
                f"flight-time budget, or use lab_forces calibrate or reject")))
    reasons = quad.reasons + sat_limits.reasons

    t_out = np.linspace(0.0, duration, samples)
    out = required_thrust(sat.maneuver, sat.mean_motion_rad_s, duration, sat.mass_kg, sat.rotation_body_to_lvlh(), t_out)
    t_lab_out = sm.time_to_lab(t_out)
    lab_out = sm.lab_reference(sat, t_lab_out)
    u_norm = np.linalg.norm(fine["control_acceleration_m_s2"], axis=1)
    target_lab = sm.position_to_lab(np.zeros(3))
    return MappingResult(
        feasible=not reasons,
        length_scale=sm.length_scale,
        time_scale=sm.time_scale,
        time_scale_range=TimeScaleRange(minimum=None if lam_t_min is None else float(lam_t_min),
                                        maximum=lab.flight_time_budget_s / duration),
        reasons=reasons,
        orbit={"altitude_km": sat.altitude_km, "radius_m": sat.orbit_radius_m, "mean_motion_rad_s": sat.mean_motion_rad_s,
               "period_s": sat.orbital_period_s},
        maneuver={
            "type": sat.maneuver.type,
            "duration_s": duration,
            "size_m": geo.size_m,
            "anchor_lvlh_m": geo.anchor.tolist(),
            "peak_speed_m_s": float(np.linalg.norm(fine["velocity_m_s"], axis=1).max()),
            "peak_acceleration_m_s2": float(np.linalg.norm(fine["acceleration_m_s2"], axis=1).max()),
            "peak_thrust_acceleration_m_s2": float(u_norm.max()),
        },
        lab={
            "duration_s": sm.time_scale * duration,
            "flight_time_budget_s": lab.flight_time_budget_s,
            "hover_centre_m": sm.centre_lab_m.tolist(),
            "target_m": target_lab.tolist(),
            "lab_axes": list(lab.lab_axes),
            "mean_motion_rad_s": sat.mean_motion_rad_s / sm.time_scale,
            "size_m": sm.length_scale * geo.size_m,
            "vehicle": vehicle.name,
        },
        attitude={
            "held_yaw_deg": math.degrees(sm.held_yaw_rad),
            "unemulated_tilt_deg": sm.unemulated_tilt_deg,
            "held_quaternion_lab": quaternion.canonical(quaternion.from_rotation_matrix(sm.held_attitude_lab)).tolist(),
            "emulation_tilt_limit_deg": lab.emulation_tilt_limit_deg,
        },
        quadrotor=quad.checks,
        quadrotor_parameters=parameters,
        loop=loop,
        satellite_limits=sat_limits.checks,
        dimensionless_groups=_both_groups(sat, sm, geo, fine, lab),
        trajectory=LabTrajectory(time_s=t_lab_out.tolist(), position_m=lab_out["position_m"].tolist(),
                                 velocity_m_s=lab_out["velocity_m_s"].tolist(),
                                 acceleration_m_s2=lab_out["acceleration_m_s2"].tolist(), yaw_rad=sm.held_yaw_rad),
        satellite=SatelliteProfile(
            time_s=t_out.tolist(), position_m=out["position_m"].tolist(), velocity_m_s=out["velocity_m_s"].tolist(),
            acceleration_m_s2=out["acceleration_m_s2"].tolist(), thrust_lvlh_n=out["force_lvlh_n"].tolist(),
            thrust_body_n=out["force_body_n"].tolist(), peak_thrust_body_n=peak_body.tolist(),
            thrust_max_n=list(sat.thrust_max_n),
            thrust_exceedances=[ThrustExceedance(axis=e["axis"], start_s=e["start_s"], end_s=e["end_s"], peak_n=e["peak"],
                                                 limit_n=e["limit"]) for e in exceed],
            delta_v_m_s=float(np.sum(0.5 * (u_norm[1:] + u_norm[:-1]) * np.diff(fine["time_s"]))),
            hold_torque_nm=torque.tolist(), torque_max_nm=list(sat.torque_max_nm),
        ),
    )


def slew_angle_rad(lab: LabSpec, similarity: SimilarityMap) -> float:
    """Heading the satellite must re-acquire at the start: ``lab.initial_heading_deg`` against the held heading (rad, 0 when none is set).

    Parameters
    ----------
    lab : LabSpec
    similarity : SimilarityMap

    Returns
    -------
    float
    """
    if lab.initial_heading_deg is None:
        return 0.0
    e = math.radians(lab.initial_heading_deg) - similarity.held_yaw_rad
    return abs(math.atan2(math.sin(e), math.cos(e)))


def quadrotor_yaw_authority(vehicle: VehicleParameters, lab: LabSpec) -> float:
    """The quadrotor's yaw angular acceleration around hover, ``k · 4 d min(Ω_max² − Ω_h², Ω_h² − Ω_min²) / I_zz`` (rad/s²).

    Parameters
    ----------
    vehicle : VehicleParameters
    lab : LabSpec

    Returns
    -------
    float
    """
    hover_sq = vehicle.hover_rotor_speed_rad_s**2
    delta_sq = min(vehicle.rotor_speed_max_rad_s**2 - hover_sq, hover_sq - vehicle.rotor_speed_min_rad_s**2)
    return lab.capability_margin * 4.0 * vehicle.drag_coefficient * delta_sq / vehicle.inertia[2, 2]


def quadrotor_parameters(satellite: SatelliteSpec, lab: LabSpec, vehicle: VehicleParameters,
                         similarity: SimilarityMap) -> list[QuadrotorParameter]:
    """The satellite's own parameters as quadrotor parameters: what the in-the-loop emulation asks of the vehicle.

    Rows (orbit value, lab value, what the quadrotor can give, in the lab's units), and whether each
    decides the mapping's feasibility:

    - per LVLH axis, the satellite's acceleration authority ``F_max/M`` (``F_max`` the thrust the
      body-axis limits give along that axis), scaled by ``λ_L/λ_T²``, against the quadrotor's
      horizontal or vertical acceleration capability (:func:`quadrotor_capability`). It does not
      decide: the plan's own peak accelerations do (``quadrotor`` checks); the full authority is
      flown only while the GNC saturates, which the twin shows;
    - the CW rate ``n``, in the lab ``n/λ_T`` (informational: the quadrotor has no limit on it);
    - the angular-acceleration authority about the emulated (lab-vertical) axis
      ``min_i τ_max,i / |(I e)_i|``, scaled by ``1/λ_T²``, against the quadrotor's yaw authority
      (:func:`quadrotor_yaw_authority`), and the peak heading rate of the slew the emulation flies
      (``√(α θ)`` for a re-acquisition of θ = :func:`slew_angle_rad`): they decide only when the
      request asks for a re-acquisition (``lab.initial_heading_deg``), when the quadrotor's yaw
      authority, not the satellite's torque, would limit the slew;
    - the gravity-gradient angular acceleration about that axis, which the satellite must reject
      within its torque authority (decides: it acts all along).

    Parameters
    ----------
    satellite : SatelliteSpec
    lab : LabSpec
    vehicle : VehicleParameters
    similarity : SimilarityMap

    Returns
    -------
    list of QuadrotorParameter
    """
    lam_l, lam_t = similarity.length_scale, similarity.time_scale
    capability = quadrotor_capability(vehicle, lab)
    authority = thrust_authority_lvlh(satellite.rotation_body_to_lvlh(), satellite.thrust_max_n) / satellite.mass_kg
    rows = []
    for j, axis in enumerate(("radial", "along_track", "cross_track")):
        lab_axis = int(np.flatnonzero(similarity.lab_from_lvlh[:, j])[0])
        if lab_axis < 2:
            available, what = capability["horizontal_acceleration"], "horizontal"
        else:
            available, what = min(capability["climb_acceleration"], capability["descent_acceleration"]), "vertical"
        lab_value = float(authority[j] * lam_l / lam_t**2)
        rows.append(QuadrotorParameter(
            name=f"{axis}_acceleration_authority", satellite_value=float(authority[j]), lab_value=lab_value,
            available=available, unit="m/s²", ok=lab_value <= available * (1.0 + 1e-9), decides=False,
            description=f"F_max/M along {axis} × λ_L/λ_T² vs the quadrotor's {what} acceleration capability (lab "
                        f"{LAB_AXES[lab_axis]}); does not decide: the plan's peaks do, the full authority is flown only "
                        f"while the GNC saturates"))
    n = satellite.mean_motion_rad_s
    rows.append(QuadrotorParameter(name="cw_rate", satellite_value=n, lab_value=n / lam_t, available=None, unit="rad/s",
                                   ok=True, decides=False,
                                   description="mean motion n; in the lab n/λ_T (the CW accelerations the quadrotor realises)"))
    heading = heading_authority(satellite, similarity)
    yaw_alpha = quadrotor_yaw_authority(vehicle, lab)
    slew = slew_angle_rad(lab, similarity)
    alpha_lab = heading["alpha_max_rad_s2"] / lam_t**2
    rows.append(QuadrotorParameter(
        name="heading_angular_acceleration_authority", satellite_value=heading["alpha_max_rad_s2"], lab_value=alpha_lab,
        available=yaw_alpha, unit="rad/s²", ok=alpha_lab <= yaw_alpha * (1.0 + 1e-9), decides=slew > 0.0,
        description="τ_max/I about the emulated (lab-vertical) axis × 1/λ_T² vs capability_margin × the quadrotor's yaw "
                    "authority around hover / Izz; decides only for a re-acquisition (lab.initial_heading_deg)"))
    angle = slew if slew > 0.0 else math.pi
    rate_sat = math.sqrt(angle * heading["alpha_max_rad_s2"])
    rate_quad = math.sqrt(angle * yaw_alpha)
    rows.append(QuadrotorParameter(
        name="heading_rate_limit", satellite_value=rate_sat, lab_value=rate_sat / lam_t,
        available=rate_quad, unit="rad/s", ok=rate_sat / lam_t <= rate_quad * (1.0 + 1e-9), decides=slew > 0.0,
        description=f"peak heading rate √(α θ) of the bang-bang slew of θ = {_fmt(math.degrees(angle))}° × 1/λ_T vs the same "
                    f"for the quadrotor; decides only for a re-acquisition (lab.initial_heading_deg)"))
    gg = abs(heading["gravity_gradient_alpha_rad_s2"])
    rows.append(QuadrotorParameter(
        name="gravity_gradient_angular_acceleration", satellite_value=gg, lab_value=gg / lam_t**2,
        available=yaw_alpha, unit="rad/s²", ok=gg <= heading["alpha_max_rad_s2"] * (1.0 + 1e-9) and gg / lam_t**2 <= yaw_alpha,
        decides=True,
        description="gravity-gradient torque about the emulated axis / I × 1/λ_T² (the satellite must reject it within its torque authority)"))
    return rows


def loop_report(satellite: SatelliteSpec, lab: LabSpec, settings: SatelliteControllerSettings, similarity: SimilarityMap,
                size_m: float, response: VehicleResponse | None) -> LoopReport:
    """The GNC's bandwidth in lab time and the pass-mode stability bound (see :class:`LoopReport`).

    Parameters
    ----------
    satellite, lab, settings, similarity
    size_m : float
        The maneuver size (orbit m), for the GNC's Bryson scales.
    response : VehicleResponse or None
        The quadrotor's acceleration response.

    Returns
    -------
    LoopReport
    """
    gain = feedback_gain(satellite, settings, size_m) if settings.feedback else np.zeros((3, 6))
    n = satellite.mean_motion_rad_s
    bandwidth = closed_loop_bandwidth_rad_s(n, gain, satellite.mass_kg)
    lam_t = similarity.time_scale
    critical = critical_lag_s(n, gain, satellite.mass_kg) if settings.feedback else math.inf
    minimum = stable = None
    vehicle_lag_s = None if response is None else response.lag_s
    if response is not None:
        minimum = LAG_MARGIN * minimum_stable_time_scale(n, gain, satellite.mass_kg, response)
        stable = lam_t >= minimum * (1.0 - 1e-9)
    return LoopReport(
        lab_forces=lab.lab_forces, gnc_bandwidth_orbit_rad_s=bandwidth, gnc_bandwidth_lab_rad_s=bandwidth / lam_t,
        vehicle_lag_s=vehicle_lag_s, vehicle_bandwidth_rad_s=(1.0 / vehicle_lag_s if vehicle_lag_s else None),
        critical_lag_orbit_s=None if not math.isfinite(critical) else critical, lag_margin=LAG_MARGIN,
        minimum_time_scale=minimum, stable=stable,
        decides=lab.emulation_mode == "in_the_loop" and lab.lab_forces == "pass")


def _worst_axis(required: Array, available: Array) -> int:
    """Axis whose requirement is largest relative to its limit (a zero limit with any need is worst)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(available > 0, required / np.where(available > 0, available, 1.0),
                         np.where(required > 0, np.inf, 0.0))
    return int(np.argmax(ratio))


def _over(required: float, available: float) -> str:
    if available <= 0:
        return "none available"
    # Python floats: a ratio past the float range is inf (numpy scalars warn, which the API must not).
    return f"{_fmt(100 * (float(required) / float(available) - 1))} % over"
