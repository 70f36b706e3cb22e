"""Quadrotor vehicle parameters: validated, immutable, with derived limits.

The rotor layout is the plus configuration of docs/DESIGN.md §6.2: rotor 1 on +x, 2 on +y, 3 on -x,
4 on -y; rotors 1 and 3 turn clockwise seen from above, 2 and 4 counter-clockwise.
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from sim_core.errors import ParameterError, relocate
from sim_core.layout import Layout
from sim_core.ranges import components, plausible, range_text

GRAVITY_M_S2 = 9.81
Vector3 = tuple[float, float, float]
DragCoefficient = components(0.0, 1e3)  # a strict number in [0, 1000] (sim_core.ranges)

# Layout of the flat float64 vector the compiled (numba) kernels read (one row per batch member);
# the V_* offsets are folded into the kernels as constants.
VEHICLE = Layout(("mass", 1), ("inertia", 9), ("inertia_inverse", 9), ("rotor_inertia", 1),
                 ("thrust_coefficient", 1), ("drag_coefficient", 1), ("arm_length", 1),
                 ("rotor_speed_min", 1), ("rotor_speed_max", 1), ("motor_time_constant", 1),
                 ("body_drag", 3), ("rotor_drag", 1), ("inflow", 1), ("parasitic_drag", 3))
V_MASS = VEHICLE.offset("mass")
V_INERTIA = VEHICLE.offset("inertia")                # 9, row-major 3x3
V_INERTIA_INV = VEHICLE.offset("inertia_inverse")    # 9, row-major 3x3
V_ROTOR_INERTIA = VEHICLE.offset("rotor_inertia")
V_THRUST_COEFF = VEHICLE.offset("thrust_coefficient")
V_DRAG_COEFF = VEHICLE.offset("drag_coefficient")
V_ARM = VEHICLE.offset("arm_length")
V_SPEED_MIN = VEHICLE.offset("rotor_speed_min")
V_SPEED_MAX = VEHICLE.offset("rotor_speed_max")
V_MOTOR_TAU = VEHICLE.offset("motor_time_constant")
V_BODY_DRAG = VEHICLE.offset("body_drag")            # 3
V_ROTOR_DRAG = VEHICLE.offset("rotor_drag")          # k_d (kg/rad)
V_INFLOW = VEHICLE.offset("inflow")                  # k_z (kg/rad)
V_PARASITIC_DRAG = VEHICLE.offset("parasitic_drag")  # 3, c_D per body axis (N·s²/m²)
VEHICLE_VECTOR_SIZE = VEHICLE.size


@dataclasses.dataclass(frozen=True)
class VehicleParameters:
    """Physical parameters of one quadrotor (SI units).

    Parameters
    ----------
    name : str
        Preset or user label.
    mass_kg : float
        Total mass.
    inertia_kgm2 : tuple of 3 tuples of 3 floats
        Body inertia tensor about the centre of mass, symmetric positive definite.
    arm_length_m : float
        Centre of mass to rotor axis.
    thrust_coefficient : float
        ``b`` in ``T_i = b Ω_i²`` (N·s²).
    drag_coefficient : float
        ``d`` in ``Q_i = d Ω_i²`` (N·m·s²).
    rotor_inertia_kgm2 : float
        ``J_r`` of one rotor (motor bell plus propeller) about its spin axis.
    rotor_speed_max_rad_s, rotor_speed_min_rad_s : float
        Rotor speed range.
    motor_time_constant_s : float
        First-order motor lag; 0 means rotor speeds follow their commands instantly.
    body_drag_n_s_m : tuple of 3 floats
        Linear body-frame drag coefficients, ``F_drag = R diag(c) Rᵀ (v - v_wind)``.
    rotor_drag_coefficient_kg_rad : float
        ``k_d`` of the rotor drag (H-force) ``H_i = -k_d Ω_i v_∥,i``, with ``v_∥,i`` the in-plane
        part of rotor i's air-relative velocity in the body frame (docs/DESIGN.md §7.1).
    inflow_coefficient_kg_rad : float
        ``k_z`` of the induced inflow: rotor i's thrust changes by ``-k_z Ω_i v_z,i`` with its axial
        air-relative velocity ``v_z,i`` (climbing through the air lowers the thrust).
    parasitic_drag_n_s2_m2 : tuple of 3 floats
        ``c_D`` per body axis of the frame's quadratic drag ``D = -|v_a| diag(c_D) v_a`` (body frame,
        ``v_a`` the air-relative velocity of the centre of mass), as RotorPy's ``c_Dx, c_Dy, c_Dz``.

    Raises
    ------
    ParameterError
        On any physically impossible value, naming the field.
    """

    name: str
    mass_kg: float
    inertia_kgm2: tuple[tuple[float, float, float], ...]
    arm_length_m: float
    thrust_coefficient: float
    drag_coefficient: float
    rotor_inertia_kgm2: float
    rotor_speed_max_rad_s: float
    rotor_speed_min_rad_s: float = 0.0
    motor_time_constant_s: float = 0.0
    body_drag_n_s_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rotor_drag_coefficient_kg_rad: float = 0.0
    inflow_coefficient_kg_rad: float = 0.0
    parasitic_drag_n_s2_m2: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        inertia = np.asarray(self.inertia_kgm2, dtype=float)
        if inertia.shape == (3,):
            inertia = np.diag(inertia)
        if inertia.shape != (3, 3):
            raise ParameterError("inertia_kgm2", f"must be 3 principal values or a 3x3 matrix, got shape {inertia.shape}")
        object.__setattr__(self, "inertia_kgm2", tuple(tuple(float(v) for v in row) for row in inertia))
        for field in ("body_drag_n_s_m", "parasitic_drag_n_s2_m2"):
            values = tuple(getattr(self, field))
            if len(values) != 3:
                raise ParameterError(field, f"must have 3 values (body x, y, z), got {len(values)}")
            object.__setattr__(self, field, tuple(float(v) for v in values))
        try:
            with np.errstate(over="ignore", invalid="ignore"):  # absurd magnitudes fail the checks, quietly
                self._validate(inertia)
        except OverflowError:
            raise ParameterError("vehicle", "values so large that the derived limits overflow: not a physical vehicle") from None

    def _validate(self, inertia: np.ndarray) -> None:
        scalars = {
            "mass_kg": self.mass_kg,
            "arm_length_m": self.arm_length_m,
            "thrust_coefficient": self.thrust_coefficient,
            "drag_coefficient": self.drag_coefficient,
            "rotor_inertia_kgm2": self.rotor_inertia_kgm2,
            "rotor_speed_max_rad_s": self.rotor_speed_max_rad_s,
            "rotor_speed_min_rad_s": self.rotor_speed_min_rad_s,
            "motor_time_constant_s": self.motor_time_constant_s,
            "rotor_drag_coefficient_kg_rad": self.rotor_drag_coefficient_kg_rad,
            "inflow_coefficient_kg_rad": self.inflow_coefficient_kg_rad,
        }
        for field, value in scalars.items():
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ParameterError(field, f"must be a finite number, got {value!r}")
        if not np.all(np.isfinite(inertia)):
            raise ParameterError("inertia_kgm2", "must be finite")
        for field in ("body_drag_n_s_m", "parasitic_drag_n_s2_m2"):
            if not all(math.isfinite(c) and c >= 0 for c in getattr(self, field)):
                raise ParameterError(field, "must be finite and non-negative")
        for field in ("mass_kg", "arm_length_m", "thrust_coefficient", "drag_coefficient", "rotor_speed_max_rad_s"):
            if scalars[field] <= 0:
                raise ParameterError(field, f"must be positive, got {scalars[field]}")
        for field in ("rotor_inertia_kgm2", "rotor_speed_min_rad_s", "motor_time_constant_s",
                      "rotor_drag_coefficient_kg_rad", "inflow_coefficient_kg_rad"):
            if scalars[field] < 0:
                raise ParameterError(field, f"must be non-negative, got {scalars[field]}")
        # np.allclose(inertia, inertia.T, rtol=1e-9, atol=1e-15) on finite values, without its overhead
        # (a Monte Carlo batch validates one scaled plant per member).
        if not np.all(np.abs(inertia - inertia.T) <= 1e-15 + 1e-9 * np.abs(inertia.T)):
            raise ParameterError("inertia_kgm2", "must be symmetric")
        eigenvalues = np.linalg.eigvalsh(inertia)
        if eigenvalues.min() <= 0:
            raise ParameterError("inertia_kgm2", f"must be positive definite (eigenvalues {eigenvalues.tolist()})")
        # A rigid body's principal moments obey the triangle inequality I1 + I2 >= I3.
        e = np.sort(eigenvalues)
        if e[0] + e[1] < e[2] * (1 - 1e-9):
            raise ParameterError("inertia_kgm2", f"principal moments {e.tolist()} violate the triangle inequality I1 + I2 >= I3")
        if self.rotor_speed_max_rad_s <= self.rotor_speed_min_rad_s:
            raise ParameterError("rotor_speed_max_rad_s",
                                 f"rotor_speed_max_rad_s ({self.rotor_speed_max_rad_s:g}) must exceed "
                                 f"rotor_speed_min_rad_s ({self.rotor_speed_min_rad_s:g})",
                                 depends_on=("rotor_speed_max_rad_s", "rotor_speed_min_rad_s"))
        if self.thrust_to_weight <= 1.0:
            raise ParameterError(
                "rotor_speed_max_rad_s",
                f"with mass_kg, thrust_coefficient and rotor_speed_max_rad_s the thrust-to-weight ratio is "
                f"{self.thrust_to_weight:.3f} <= 1: the rotors cannot lift the vehicle "
                f"(max thrust {self.thrust_max_n:.4g} N, weight {self.weight_n:.4g} N)",
                depends_on=("rotor_speed_max_rad_s", "thrust_coefficient", "mass_kg"),
            )
        if self.hover_rotor_speed_rad_s < self.rotor_speed_min_rad_s:
            raise ParameterError("rotor_speed_min_rad_s", "minimum rotor speed gives more thrust than the weight: it cannot hover",
                                 depends_on=("rotor_speed_min_rad_s", "thrust_coefficient", "mass_kg"))

    # --- derived quantities -------------------------------------------------------------------
    @property
    def inertia(self) -> np.ndarray:
        """Inertia tensor as a (3, 3) array (kg·m²)."""
        return np.array(self.inertia_kgm2)

    @property
    def weight_n(self) -> float:
        """Weight ``m g`` (N)."""
        return self.mass_kg * GRAVITY_M_S2

    @property
    def hover_rotor_speed_rad_s(self) -> float:
        """Rotor speed at which the four rotors carry the weight."""
        return math.sqrt(self.weight_n / (4.0 * self.thrust_coefficient))

    @property
    def thrust_max_n(self) -> float:
        """U1max = 4 b Ω_max² (N)."""
        return 4.0 * self.thrust_coefficient * self.rotor_speed_max_rad_s**2

    @property
    def thrust_min_n(self) -> float:
        """U1min = 4 b Ω_min² (N)."""
        return 4.0 * self.thrust_coefficient * self.rotor_speed_min_rad_s**2

    @property
    def roll_torque_max_nm(self) -> float:
        """U2max = U3max = l b (Ω_max² - Ω_min²) (N·m): one rotor full, its opposite at minimum."""
        return self.arm_length_m * self.thrust_coefficient * (self.rotor_speed_max_rad_s**2 - self.rotor_speed_min_rad_s**2)

    @property
    def yaw_torque_max_nm(self) -> float:
        """U4max = 2 d (Ω_max² - Ω_min²) (N·m): one spin direction full, the other at minimum."""
        return 2.0 * self.drag_coefficient * (self.rotor_speed_max_rad_s**2 - self.rotor_speed_min_rad_s**2)

    @property
    def input_limits(self) -> np.ndarray:
        """Magnitude limits ``(U1max, U2max, U3max, U4max)``."""
        return np.array([self.thrust_max_n, self.roll_torque_max_nm, self.roll_torque_max_nm, self.yaw_torque_max_nm])

    @property
    def thrust_to_weight(self) -> float:
        """U1max / (m g)."""
        return self.thrust_max_n / self.weight_n

    @property
    def has_aerodynamics(self) -> bool:
        """Whether any aerodynamic coefficient is set (rotor drag, inflow, body or parasitic drag):
        without one, wind and gusts have nothing to act through."""
        return (self.rotor_drag_coefficient_kg_rad > 0 or self.inflow_coefficient_kg_rad > 0
                or any(c > 0 for c in self.body_drag_n_s_m) or any(c > 0 for c in self.parasitic_drag_n_s2_m2))

    def horizontal_drag_n(self, airspeed_m_s: float, thrust_n: float | None = None) -> float:
        """Drag (N) against a horizontal air-relative speed, with the rotors sharing ``thrust_n``.

        ``(4 k_d Ω + c_x) V + c_D,x V²`` with ``Ω = sqrt(T / (4 b))`` (``T`` = the weight by default):
        the rotor drag of four rotors at that speed, the linear body drag and the parasitic drag
        along body x, the body taken level (at a tilt θ the in-plane share of the air speed is
        ``V cos θ``, so this bounds the drag of a tilted vehicle from above to within ``cos² θ``).

        Parameters
        ----------
        airspeed_m_s : float
            Horizontal speed relative to the air (m/s), non-negative.
        thrust_n : float, optional
            Total thrust the rotors deliver (N); the weight when omitted.

        Returns
        -------
        float
            The drag force magnitude (N).
        """
        thrust = self.weight_n if thrust_n is None else float(thrust_n)
        omega = math.sqrt(max(thrust, 0.0) / (4.0 * self.thrust_coefficient))
        v = abs(float(airspeed_m_s))
        return (4.0 * self.rotor_drag_coefficient_kg_rad * omega + self.body_drag_n_s_m[0]) * v \
            + self.parasitic_drag_n_s2_m2[0] * v * v

    def horizontal_acceleration_capability_m_s2(self, tilt_rad: float, airspeed_m_s: float = 0.0) -> float:
        """Horizontal acceleration (m/s²) the vehicle can still make at tilt ``tilt_rad`` while moving at
        ``airspeed_m_s`` through the air, holding its altitude: ``g tan θ - D(V) / m``, with ``D`` of
        :meth:`horizontal_drag_n` at the thrust ``m g / cos θ``.

        Parameters
        ----------
        tilt_rad : float
            Tilt of the thrust from vertical (rad), in [0, π/2).
        airspeed_m_s : float
            Air-relative horizontal speed (m/s).

        Returns
        -------
        float
            May be negative: at that speed the drag exceeds what the tilt can balance.
        """
        thrust = self.weight_n / math.cos(tilt_rad)
        return GRAVITY_M_S2 * math.tan(tilt_rad) - self.horizontal_drag_n(airspeed_m_s, thrust) / self.mass_kg

    # --- conversions --------------------------------------------------------------------------
    def scaled(self, mass_scale: float = 1.0, inertia_scale: float | tuple[float, float, float] = 1.0,
               thrust_coefficient_scale: float = 1.0, drag_coefficient_scale: float = 1.0) -> VehicleParameters:
        """A perturbed copy (the *plant* of a parametric-uncertainty study).

        ``inertia_scale`` is a scalar or three per-axis factors applied as ``S I S`` with
        ``S = diag(sqrt(s))``, which keeps the tensor symmetric positive definite. Every other field
        (arm, rotor limits, drag, motor lag) is kept.

        Parameters
        ----------
        mass_scale : float
            Factor on ``mass_kg``.
        inertia_scale : float or tuple of 3 float
            Factor on the inertia tensor, or per body axis (x, y, z).
        thrust_coefficient_scale : float
            Factor on the thrust coefficient ``b`` (N·s²/rad²).
        drag_coefficient_scale : float
            Factor on the rotor drag-torque coefficient ``d`` (N·m·s²/rad²).

        Returns
        -------
        VehicleParameters
            The scaled, re-validated vehicle (same ``name``).

        Raises
        ------
        ParameterError
            If the scaled vehicle is impossible (e.g. it can no longer lift its weight, or hovers
            below the minimum rotor speed); the error names the field.
        """
        s = np.sqrt(np.broadcast_to(np.asarray(inertia_scale, dtype=float), (3,)))
        inertia = self.inertia * np.outer(s, s)
        return dataclasses.replace(
            self,
            mass_kg=self.mass_kg * mass_scale,
            inertia_kgm2=tuple(map(tuple, inertia)),
            thrust_coefficient=self.thrust_coefficient * thrust_coefficient_scale,
            drag_coefficient=self.drag_coefficient * drag_coefficient_scale,
        )

    def scaled_vectors(self, mass_scale: ArrayLike, inertia_scale: ArrayLike, thrust_coefficient_scale: ArrayLike,
                       drag_coefficient_scale: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`to_vectors` of N :meth:`scaled` copies at once, and which of them may be impossible.

        A Monte Carlo batch perturbs one nominal vehicle per member; building and validating a
        :class:`VehicleParameters` per member costs tens of µs, this a fraction of one.

        Parameters
        ----------
        mass_scale, thrust_coefficient_scale, drag_coefficient_scale : array_like, shape (N,)
            Positive factors, as in :meth:`scaled`.
        inertia_scale : array_like, shape (N,) or (N, 3)
            A factor per member or three per-axis factors per member.

        Returns
        -------
        vectors : ndarray, shape (N, V)
            The values ``to_vectors([self.scaled(...) for each member])`` gives, bit for bit.
        doubtful : ndarray of bool, shape (N,)
            Members that fail, or come within rounding of failing, a check of the scalar
            validation (thrust-to-weight, hover above the minimum rotor speed, the inertia's
            symmetry, definiteness and triangle inequality, finite positive values). Build those
            with :meth:`scaled`: it raises the error naming the field, or accepts the member.
        """
        mass_scale, thrust_scale, drag_scale = (np.asarray(a, dtype=float).reshape(-1) for a in
                                                (mass_scale, thrust_coefficient_scale, drag_coefficient_scale))
        n = mass_scale.size
        root = np.sqrt(np.broadcast_to(np.asarray(inertia_scale, dtype=float).reshape(n, -1), (n, 3)))
        inertia = self.inertia[None] * (root[:, :, None] * root[:, None, :])  # S I S, as np.outer in scaled()
        mass = self.mass_kg * mass_scale
        thrust_coefficient = self.thrust_coefficient * thrust_scale
        drag_coefficient = self.drag_coefficient * drag_scale
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            finite = (np.isfinite(inertia).all(axis=(1, 2)) & np.isfinite(mass) & np.isfinite(thrust_coefficient)
                      & np.isfinite(drag_coefficient))
            doubtful = ~finite | (mass <= 0) | (thrust_coefficient <= 0) | (drag_coefficient <= 0)
            transpose = inertia.transpose(0, 2, 1)
            doubtful |= ~(np.abs(inertia - transpose) <= 1e-15 + 1e-9 * np.abs(transpose)).all(axis=(1, 2))
            safe = np.where(finite[:, None, None], inertia, np.eye(3))
            moments = np.sort(np.linalg.eigvalsh(safe), axis=1)
            margin = 1e-9  # far wider than rounding: a member this near a limit goes through scaled()
            doubtful |= moments[:, 0] <= margin * np.abs(moments[:, 2])
            doubtful |= moments[:, 0] + moments[:, 1] < moments[:, 2] * (1 - 1e-9) * (1 + margin)
            weight = mass * GRAVITY_M_S2
            doubtful |= 4.0 * thrust_coefficient * self.rotor_speed_max_rad_s ** 2 <= weight * (1 + margin)
            hover = np.sqrt(weight / (4.0 * thrust_coefficient))
            doubtful |= hover <= self.rotor_speed_min_rad_s * (1 + margin)
        same = np.ones(n)
        vectors = VEHICLE.pack_rows(n, dict(
            mass=mass, inertia=inertia, inertia_inverse=np.linalg.inv(np.where(finite[:, None, None], inertia, np.eye(3))),
            rotor_inertia=self.rotor_inertia_kgm2 * same, thrust_coefficient=thrust_coefficient,
            drag_coefficient=drag_coefficient, arm_length=self.arm_length_m * same,
            rotor_speed_min=self.rotor_speed_min_rad_s * same, rotor_speed_max=self.rotor_speed_max_rad_s * same,
            motor_time_constant=self.motor_time_constant_s * same,
            body_drag=np.broadcast_to(np.asarray(self.body_drag_n_s_m, dtype=float), (n, 3)),
            rotor_drag=self.rotor_drag_coefficient_kg_rad * same, inflow=self.inflow_coefficient_kg_rad * same,
            parasitic_drag=np.broadcast_to(np.asarray(self.parasitic_drag_n_s2_m2, dtype=float), (n, 3))))
        return vectors, doubtful

    def to_vector(self) -> np.ndarray:
        """Flat float64 vector in the ``V_*`` layout read by the compiled kernels."""
        return VEHICLE.pack(
            mass=self.mass_kg, inertia=self.inertia, inertia_inverse=np.linalg.inv(self.inertia),
            rotor_inertia=self.rotor_inertia_kgm2, thrust_coefficient=self.thrust_coefficient,
            drag_coefficient=self.drag_coefficient, arm_length=self.arm_length_m,
            rotor_speed_min=self.rotor_speed_min_rad_s, rotor_speed_max=self.rotor_speed_max_rad_s,
            motor_time_constant=self.motor_time_constant_s, body_drag=self.body_drag_n_s_m,
            rotor_drag=self.rotor_drag_coefficient_kg_rad, inflow=self.inflow_coefficient_kg_rad,
            parasitic_drag=self.parasitic_drag_n_s2_m2)

    @staticmethod
    def to_vectors(vehicles: Sequence[VehicleParameters]) -> np.ndarray:
        """:meth:`to_vector` of each vehicle, as rows of one array.

        The values are the same as the single call's; the inverses are one batched
        ``numpy.linalg.inv``, which inverts each matrix as the single call does.

        Parameters
        ----------
        vehicles : sequence of VehicleParameters
            One per batch member.

        Returns
        -------
        ndarray, shape (N, VEHICLE.size)
            Row ``i`` is ``vehicles[i].to_vector()`` in the ``V_*`` layout.
        """
        inertia = np.array([v.inertia_kgm2 for v in vehicles], dtype=float).reshape(len(vehicles), 3, 3)
        return VEHICLE.pack_rows(len(vehicles), dict(
            mass=[v.mass_kg for v in vehicles], inertia=inertia, inertia_inverse=np.linalg.inv(inertia),
            rotor_inertia=[v.rotor_inertia_kgm2 for v in vehicles],
            thrust_coefficient=[v.thrust_coefficient for v in vehicles],
            drag_coefficient=[v.drag_coefficient for v in vehicles], arm_length=[v.arm_length_m for v in vehicles],
            rotor_speed_min=[v.rotor_speed_min_rad_s for v in vehicles],
            rotor_speed_max=[v.rotor_speed_max_rad_s for v in vehicles],
            motor_time_constant=[v.motor_time_constant_s for v in vehicles],
            body_drag=[v.body_drag_n_s_m for v in vehicles],
            rotor_drag=[v.rotor_drag_coefficient_kg_rad for v in vehicles],
            inflow=[v.inflow_coefficient_kg_rad for v in vehicles],
            parasitic_drag=[v.parasitic_drag_n_s2_m2 for v in vehicles]))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary including the derived quantities."""
        d = dataclasses.asdict(self)
        d["inertia_kgm2"] = [list(r) for r in self.inertia_kgm2]
        d["body_drag_n_s_m"] = list(self.body_drag_n_s_m)
        d["parasitic_drag_n_s2_m2"] = list(self.parasitic_drag_n_s2_m2)
        d["derived"] = {
            "hover_rotor_speed_rad_s": self.hover_rotor_speed_rad_s,
            "thrust_max_n": self.thrust_max_n,
            "roll_torque_max_nm": self.roll_torque_max_nm,
            "yaw_torque_max_nm": self.yaw_torque_max_nm,
            "thrust_to_weight": self.thrust_to_weight,
        }
        return d


PRESETS: dict[str, VehicleParameters] = {
    # OS4 (Bouabdallah, "Design and control of quadrotors with application to autonomous flying",
    # EPFL thesis 3727, 2007): the vehicle whose limits the paper uses. Values per docs/DESIGN.md §6.1.
    "os4": VehicleParameters(
        name="os4",
        mass_kg=0.65,
        inertia_kgm2=((7.5e-3, 0, 0), (0, 7.5e-3, 0), (0, 0, 1.3e-2)),
        arm_length_m=0.23,
        thrust_coefficient=3.13e-5,
        drag_coefficient=7.5e-7,
        rotor_inertia_kgm2=6e-5,
        rotor_speed_max_rad_s=278.0,
        # Estimates (docs/DESIGN.md §6.1: not published for OS4): rotor drag k_d = C k_eta / R with
        # the Crazyflie's identified C = k_d R / k_eta ≈ 1.0 and R ≈ 0.15 m; inflow k_z at the
        # Crazyflie's ratio k_z / k_d = 0.737; frame drag ½ ρ C_D A; motor lag 0.05 s.
        motor_time_constant_s=0.05,
        rotor_drag_coefficient_kg_rad=2.09e-4,
        inflow_coefficient_kg_rad=1.54e-4,
        parasitic_drag_n_s2_m2=(0.01, 0.01, 0.02),
    ),
    # Bitcraze Crazyflie 2.x, as in the UPenn MEAM 620 / RotorPy `crazyflie_params`:
    # m and I from Förster, "System identification of the Crazyflie 2.0 nano quadrocopter" (ETH
    # Zurich, 2015) (RotorPy's rounded 1.43e-5/2.89e-5 violate I1 + I2 >= I3, so we keep Förster's);
    # b from Bitcraze's thrust measurements (14.5 g per rotor at 2500 rad/s); d and Ω_max as RotorPy.
    # J_r is our estimate (0.3 g rotor, 45 mm span: m L² / 12 ≈ 5e-8 kg·m²).
    "crazyflie": VehicleParameters(
        name="crazyflie",
        mass_kg=0.027,
        inertia_kgm2=((1.6571710e-5, 0, 0), (0, 1.6655602e-5, 0), (0, 0, 2.9261652e-5)),
        arm_length_m=0.046,
        thrust_coefficient=2.3e-8,
        drag_coefficient=7.8e-11,
        rotor_inertia_kgm2=5e-8,
        rotor_speed_max_rad_s=2500.0,
        # RotorPy's crazyflie_params: k_d and k_z from Förster (2015), τ_m = 0.072 s, no parasitic drag.
        motor_time_constant_s=0.072,
        rotor_drag_coefficient_kg_rad=1.025e-6,
        inflow_coefficient_kg_rad=7.553e-7,
    ),
}

# Overrides that make a preset the ideal vehicle of the paper's model: no aerodynamics, instant motors
# (``vehicle_from_preset("os4", IDEAL_OVERRIDES)``, or ``{"preset": "os4", **IDEAL_OVERRIDES}`` in a
# scenario). Closed forms and bounds derived for that model are checked on it.
IDEAL_OVERRIDES: dict[str, Any] = {"motor_time_constant_s": 0.0, "rotor_drag_coefficient_kg_rad": 0.0,
                                   "inflow_coefficient_kg_rad": 0.0, "parasitic_drag_n_s2_m2": (0.0, 0.0, 0.0)}

# Fields a preset's value can be overridden for: every parameter but the name (the scenario's
# VehicleSpec uses the same names).
OVERRIDE_FIELDS = tuple(f.name for f in dataclasses.fields(VehicleParameters) if f.name != "name")


def vehicle_from_preset(preset: str, overrides: Mapping[str, Any] | None = None) -> VehicleParameters:
    """Build a vehicle from a preset name plus field overrides.

    Parameters
    ----------
    preset : str
        A key of :data:`PRESETS` (e.g. ``"os4"``).
    overrides : mapping of str to Any, optional
        ``{field: value}`` for fields of :class:`VehicleParameters` (SI units, as the field names
        say; see :data:`OVERRIDE_FIELDS`); ``None`` values are skipped.

    Returns
    -------
    VehicleParameters
        The preset itself when nothing is overridden, else a validated copy named ``"<preset>*"``.

    Raises
    ------
    ParameterError
        Unknown preset or field, or an impossible resulting vehicle (a rule over several fields
        names the overridden field).
    """
    if preset not in PRESETS:
        raise ParameterError("preset", f"unknown vehicle preset {preset!r}; known: {sorted(PRESETS)}")
    changes = {}
    for key, value in (overrides or {}).items():
        if value is None:
            continue
        if key not in OVERRIDE_FIELDS:
            raise ParameterError(key, "not a vehicle field")
        changes[key] = value
    if not changes:
        return PRESETS[preset]
    try:
        return dataclasses.replace(PRESETS[preset], name=f"{preset}*", **changes)
    except ParameterError as exc:  # a rule over several fields names the one that was changed
        raise relocate(exc, changes) from None


# Plausible ranges of a quadrotor's parameters (sim_core.ranges): from insect-scale robots
# (RoboBee, 0.1 g) to the heaviest multirotors (a few tonnes), with margin.
MASS_RANGE_KG = (1e-4, 1e4)
INERTIA_RANGE_KGM2 = (1e-10, 1e4)   # principal moments: m L² / 12 of a 0.1 g, 1 cm robot .. a 10 t, 3 m one
ARM_RANGE_M = (1e-3, 100.0)
THRUST_COEFFICIENT_RANGE = (1e-12, 1e3)
DRAG_COEFFICIENT_RANGE = (1e-15, 1e3)
ROTOR_SPEED_MAX_RAD_S = 1e5
BODY_DRAG_MAX_N_S_M = 1e4
_Moment = components(*INERTIA_RANGE_KGM2)
_InertiaEntry = components(-INERTIA_RANGE_KGM2[1], INERTIA_RANGE_KGM2[1])
_BodyDrag = components(0.0, BODY_DRAG_MAX_N_S_M)
_SCALE_WHY = "insect-scale robots to the heaviest multirotors; smaller or larger values are no physical quadrotor"


class VehicleSpec(BaseModel):
    """A vehicle preset with optional overrides (SI units)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    preset: str = Field("os4", description=f"Vehicle preset: one of {sorted(PRESETS)}.",
                        json_schema_extra={"enum": sorted(PRESETS)})
    mass_kg: float | None = plausible(None, *MASS_RANGE_KG, description="Mass (kg).", why=_SCALE_WHY)
    inertia_kgm2: tuple[_Moment, _Moment, _Moment] | tuple[tuple[_InertiaEntry, _InertiaEntry, _InertiaEntry],
                                                          tuple[_InertiaEntry, _InertiaEntry, _InertiaEntry],
                                                          tuple[_InertiaEntry, _InertiaEntry, _InertiaEntry]] | None = Field(
        None, description="Principal moments (3 values) or the full 3x3 tensor (kg·m²). Plausible range of each principal "
                          f"moment {range_text(*INERTIA_RANGE_KGM2)}: {_SCALE_WHY}.")
    arm_length_m: float | None = plausible(None, *ARM_RANGE_M, description="Centre to rotor axis (m).", why=_SCALE_WHY)
    thrust_coefficient: float | None = plausible(None, *THRUST_COEFFICIENT_RANGE, description="b in T = b Ω² (N·s²).",
                                                 why="below it no rotor lifts a 0.1 g robot at 1e5 rad/s")
    drag_coefficient: float | None = plausible(None, *DRAG_COEFFICIENT_RANGE, description="d in Q = d Ω² (N·m·s²).",
                                               why="a few thousandths of b times the arm of the smallest rotors, and less")
    rotor_inertia_kgm2: float | None = plausible(None, 0.0, 1e3, description="Rotor inertia J_r (kg·m²).",
                                                 why="0 neglects it; a rotor heavier than any vehicle is no rotor")
    rotor_speed_max_rad_s: float | None = plausible(None, 0.0, ROTOR_SPEED_MAX_RAD_S, low_open=True,
                                                    description="Maximum rotor speed (rad/s).",
                                                    why="about 1e6 rpm, beyond any electric motor")
    rotor_speed_min_rad_s: float | None = plausible(None, 0.0, ROTOR_SPEED_MAX_RAD_S,
                                                    description="Minimum rotor speed (rad/s); below the maximum.",
                                                    why="about 1e6 rpm, beyond any electric motor")
    motor_time_constant_s: float | None = plausible(None, 0.0, 1.0, description="First-order motor lag (s); 0 = none.",
                                                    why="electric motors settle in milliseconds to a tenth of a second")
    body_drag_n_s_m: tuple[_BodyDrag, _BodyDrag, _BodyDrag] | None = Field(
        None, description="Linear body drag coefficients (N·s/m). Plausible range of each "
                          f"{range_text(0.0, BODY_DRAG_MAX_N_S_M)}: non-negative (drag takes energy out), and "
                          "more than a 10 t vehicle's is no body.")
    rotor_drag_coefficient_kg_rad: float | None = plausible(
        None, 0.0, 1e3, description="Rotor drag (H-force) k_d: H = -k_d Ω v_in-plane (kg/rad).",
        why="0 neglects it; published small-rotor values are about 1e-6")
    inflow_coefficient_kg_rad: float | None = plausible(
        None, 0.0, 1e3, description="Induced inflow k_z: thrust change -k_z Ω v_axial (kg/rad).",
        why="0 neglects it; published small-rotor values are about 1e-6")
    parasitic_drag_n_s2_m2: tuple[DragCoefficient, DragCoefficient, DragCoefficient] | None = Field(
        None, description="Quadratic frame drag c_D per body axis: D = -|v| c_D v (N·s²/m²). Plausible range of "
                          "each [0, 1000]: non-negative (drag takes energy out).")

    @field_validator("inertia_kgm2")
    @classmethod
    def _plausible_moments(cls, v):
        if v is None or not isinstance(v[0], tuple):
            return v
        with np.errstate(over="ignore", invalid="ignore"):
            matrix = np.asarray(v, dtype=float)
            if not np.all(np.abs(matrix - matrix.T) <= 1e-15 + 1e-9 * np.abs(matrix.T)):
                return v  # the vehicle's own check names the asymmetry
            moments = np.linalg.eigvalsh(matrix)
        low, high = INERTIA_RANGE_KGM2
        if moments.min() > 0 and (moments.min() < low or moments.max() > high):
            raise ValueError(f"principal moments {moments.tolist()} are outside the plausible range "
                             f"{range_text(low, high)} kg·m²")
        return v

    @field_validator("preset")
    @classmethod
    def _known_preset(cls, v: str) -> str:
        if v not in PRESETS:
            raise ValueError(f"unknown vehicle preset {v!r}; known: {sorted(PRESETS)}")
        return v

    @model_validator(mode="after")
    def _physically_possible(self) -> VehicleSpec:
        self.build()  # a ParameterError names its field; sim_core.errors puts it under this model's path
        return self

    def build(self) -> VehicleParameters:
        """The validated :class:`VehicleParameters` (raises :class:`ParameterError`)."""
        overrides = self.model_dump(exclude={"preset"}, exclude_none=True)
        return vehicle_from_preset(self.preset, overrides)
