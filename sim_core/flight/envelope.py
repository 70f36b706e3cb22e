"""The safety envelope an exported flight must stay inside before it goes to a real vehicle.

Checked on the trajectory that is exported (the fitted polynomials, sampled densely), against the
lab (:class:`~sim_core.satellite.specification.LabSpec`: flight volume, highest speed, emulation
tilt limit, flight-time budget) and the vehicle's limits as the mapping sees them
(:func:`sim_core.satellite.mapping.quadrotor_capability`: horizontal, climb and descent
acceleration with the capability margin, thrust between U1min and U1max), on the thrust the rotors
must give, the vehicle's drag of the motion included.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
from numpy.typing import NDArray

from sim_core.satellite.mapping import quadrotor_capability, specific_thrust_with_drag
from sim_core.satellite.specification import LabSpec
from sim_core.vehicle import GRAVITY_M_S2, VehicleParameters

Array = NDArray[np.float64]
_SLACK = 1e-9  # relative slack on every limit: a reference built to touch a limit passes


@dataclasses.dataclass(frozen=True)
class EnvelopeCheck:
    """One limit: the trajectory's worst ``value`` against ``limit`` (same unit)."""

    name: str
    value: float
    limit: float
    unit: str
    ok: bool
    reason: str

    def to_dict(self) -> dict[str, object]:
        """The check as a plain dict (JSON-ready).

        Returns
        -------
        dict of str to object
            ``name``, ``value``, ``limit``, ``unit``, ``ok`` and ``reason``.
        """
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class EnvelopeReport:
    """Every check, and whether the flight passed them all."""

    checks: tuple[EnvelopeCheck, ...]

    @property
    def ok(self) -> bool:
        """True when every check passed (also for a report with no checks)."""
        return all(c.ok for c in self.checks)

    @property
    def violations(self) -> tuple[EnvelopeCheck, ...]:
        """The checks that failed, in the order of :attr:`checks` (empty when :attr:`ok`)."""
        return tuple(c for c in self.checks if not c.ok)

    def to_dict(self) -> dict[str, object]:
        """The report as a plain dict (JSON-ready; the ``envelope`` entry of an export's summary).

        Returns
        -------
        dict of str to object
            ``ok`` (bool) and ``checks``, a list of :meth:`EnvelopeCheck.to_dict`.
        """
        return {"ok": self.ok, "checks": [c.to_dict() for c in self.checks]}


class EnvelopeViolation(ValueError):
    """The flight leaves the safety envelope; ``report.violations`` says where."""

    def __init__(self, report: EnvelopeReport) -> None:
        self.report = report
        super().__init__("; ".join(c.reason for c in report.violations))


def _check(name: str, value: float, limit: float, unit: str, what: str, upper: bool = True) -> EnvelopeCheck:
    ok = value <= limit + _SLACK * max(1.0, abs(limit)) if upper else value >= limit - _SLACK * max(1.0, abs(limit))
    relation = ("at most" if upper else "at least")
    reason = f"{what} {value:.4g} {unit} must be {relation} {limit:.4g} {unit}"
    return EnvelopeCheck(name, float(value), float(limit), unit, bool(ok), reason)


def check_envelope(time_s: Array, position_m: Array, velocity_m_s: Array, acceleration_m_s2: Array,
                   lab: LabSpec, vehicle: VehicleParameters, duration_s: float | None = None,
                   yaw_rad: float | Array = 0.0) -> EnvelopeReport:
    """Check a sampled flight against the lab and the vehicle.

    The thrust, tilt and acceleration checks are taken on the thrust per unit mass the rotors
    must give, ``f = a + g e3 + D(v)/m``, with ``D`` the vehicle's own aerodynamic force in still
    air at the attitude the controllers fly for ``f``
    (:func:`sim_core.satellite.mapping.specific_thrust_with_drag`, as the mapping's checks take
    it): the horizontal check is ``|f_xy|``, the climb and descent checks ``f_z − g`` and
    ``g − f_z``. A vehicle without aerodynamic coefficients gives ``f = a + g e3``.

    Parameters
    ----------
    time_s : ndarray (S,)
        Sample times (s).
    position_m, velocity_m_s, acceleration_m_s2 : ndarray (S, 3)
        Lab-frame (z up) position, velocity and acceleration of the flight.
    lab : LabSpec
        Flight volume, highest speed, tilt limit, flight-time budget, capability margin.
    vehicle : VehicleParameters
        The quadrotor (mass, thrust limits).
    duration_s : float, optional
        Flight time held against the budget (default: the samples' span).
    yaw_rad : float or ndarray (S,)
        Heading of the flight (rad), one or one per sample: it sets the body axes the drag acts along.

    Returns
    -------
    EnvelopeReport
        Checks ``volume.<axis>.min/max``, ``speed``, ``tilt``, ``thrust.max``, ``thrust.min``,
        ``horizontal_acceleration``, ``climb_acceleration``, ``descent_acceleration``, ``duration``.
    """
    p = np.asarray(position_m, dtype=float)
    v = np.asarray(velocity_m_s, dtype=float)
    a = np.asarray(acceleration_m_s2, dtype=float)
    t = np.asarray(time_s, dtype=float)
    lo, hi = np.asarray(lab.volume_min_m, dtype=float), np.asarray(lab.volume_max_m, dtype=float)
    checks: list[EnvelopeCheck] = []
    for j, axis in enumerate("xyz"):
        checks.append(_check(f"volume.{axis}.min", float(p[:, j].min()), float(lo[j]), "m",
                             f"lowest {axis}", upper=False))
        checks.append(_check(f"volume.{axis}.max", float(p[:, j].max()), float(hi[j]), "m", f"highest {axis}"))
    checks.append(_check("speed", float(np.linalg.norm(v, axis=1).max()), lab.max_speed_m_s, "m/s", "peak speed"))
    if vehicle.has_aerodynamics and len(a):
        with np.errstate(over="ignore", invalid="ignore"):  # non-finite samples are reported below
            specific, _ = specific_thrust_with_drag(vehicle, a, v, np.broadcast_to(yaw_rad, len(a))
                                                    if np.ndim(yaw_rad) else float(yaw_rad))
        drag = " (with the drag of the motion)"
    else:
        specific, drag = a + np.array([0.0, 0.0, GRAVITY_M_S2]), ""  # thrust per mass the flight needs
    tilt_deg = np.degrees(np.arctan2(np.linalg.norm(specific[:, :2], axis=1), specific[:, 2]))
    checks.append(_check("tilt", float(tilt_deg.max()), lab.emulation_tilt_limit_deg, "deg", "peak tilt" + drag))
    thrust = vehicle.mass_kg * np.linalg.norm(specific, axis=1)
    checks.append(_check("thrust.max", float(thrust.max()), vehicle.thrust_max_n, "N", "peak thrust" + drag))
    checks.append(_check("thrust.min", float(thrust.min()), vehicle.thrust_min_n, "N", "lowest thrust" + drag,
                         upper=False))
    capability = quadrotor_capability(vehicle, lab)
    checks.append(_check("horizontal_acceleration", float(np.linalg.norm(specific[:, :2], axis=1).max()),
                         capability["horizontal_acceleration"], "m/s²", "peak horizontal acceleration" + drag))
    checks.append(_check("climb_acceleration", float(max(0.0, (specific[:, 2] - GRAVITY_M_S2).max())) + 0.0,
                         capability["climb_acceleration"], "m/s²", "peak upward acceleration" + drag))
    checks.append(_check("descent_acceleration", float(max(0.0, (GRAVITY_M_S2 - specific[:, 2]).max())) + 0.0,
                         capability["descent_acceleration"], "m/s²", "peak downward acceleration" + drag))
    duration = duration_s if duration_s is not None else (float(t[-1] - t[0]) if t.size else 0.0)
    checks.append(_check("duration", duration, lab.flight_time_budget_s, "s", "flight time"))
    if not all(math.isfinite(c.value) for c in checks):
        checks = [dataclasses.replace(c, ok=False, reason=f"{c.name}: the flight has non-finite samples")
                  if not math.isfinite(c.value) else c for c in checks]
    return EnvelopeReport(tuple(checks))
