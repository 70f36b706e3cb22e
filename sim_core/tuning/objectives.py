"""Objectives and constraints of a tuning run, from the run metrics (:mod:`sim_core.metrics`).

Every candidate design flies the same seeded Monte Carlo of the plant; each objective is first
computed per member from that member's metrics, then reduced over the members by the run's
statistic (the mean, the maximum or a percentile ``pNN``).

Objectives (all minimised):

- ``rms_error`` / ``max_error``: position tracking error, the RMS of ``|p - p_ref|`` over every
  physics step (``√Σ rms_error_m²``) or the largest per-axis error ``max_error_m`` (m); for a
  satellite reference the flown track mapped back to orbit against the satellite's own,
  ``metrics.emulation.rms_error_percent`` / ``max_error_percent`` (% of the maneuver size);
- ``excess_energy``: shaft energy above what hovering the flown plant for the same time costs,
  ``energy_j - 4 d Ω_h³ t`` with ``Ω_h = √(m g / 4 b)`` of the plant (J). Carrying the weight is
  most of the energy and no controller changes it; this is the part a controller can;
- ``energy``: the total shaft energy ``energy_j`` (J), reported beside the excess;
- ``peak_rotor_speed``: ``max_rotor_speed_rad_s`` (rad/s);
- ``saturation_time``: ``saturation_time_s``, time with a clipped command (s);
- ``rms_attitude_error``: ``rms_attitude_error_deg`` (deg).

Constraints (a candidate violating one is infeasible and never on the front): no member
diverged; the largest tilt from vertical over the recorded rows within ``max_tilt_deg``; the
largest error (as ``max_error``) within ``max_error``.
"""
from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Sequence
from typing import Any

import numpy as np

from sim_core.errors import ParameterError

SATELLITE = "satellite"


@dataclasses.dataclass(frozen=True)
class Objective:
    """One objective: name, unit (plain / satellite reference) and what it means."""

    name: str
    unit: str
    satellite_unit: str
    description: str


OBJECTIVES: dict[str, Objective] = {o.name: o for o in (
    Objective("rms_error", "m", "%", "RMS position error (satellite: mapped-back orbit error, % of the maneuver size)"),
    Objective("max_error", "m", "%", "largest position error (satellite: mapped-back orbit error, % of the maneuver size)"),
    Objective("excess_energy", "J", "J", "shaft energy above the plant's hover power × flight time"),
    Objective("energy", "J", "J", "total shaft energy"),
    Objective("peak_rotor_speed", "rad/s", "rad/s", "largest rotor speed"),
    Objective("saturation_time", "s", "s", "time with a clipped command"),
    Objective("rms_attitude_error", "deg", "deg", "RMS attitude error against the reference attitude"),
)}
REPORTED = ("rms_error", "max_error", "excess_energy", "energy", "peak_rotor_speed", "saturation_time",
            "rms_attitude_error")
"""Every objective is computed and reported for every candidate; the run minimises the chosen ones."""
_PERCENTILE = re.compile(r"^p(\d{1,2}(\.\d+)?|100)$")


def check_objectives(names: Sequence[str]) -> tuple[str, ...]:
    """The objective names, checked (surrounding white space stripped).

    Parameters
    ----------
    names : sequence of str
        Objective names, keys of :data:`OBJECTIVES`, in the order the run minimises them.

    Returns
    -------
    tuple of str
        The stripped names, in the given order.

    Raises
    ------
    ParameterError
        ``objectives[i]`` for an unknown or repeated name, ``objectives`` for none.
    """
    names = tuple(n.strip() for n in names)
    if not names:
        raise ParameterError("objectives", f"give at least one objective; known: {list(OBJECTIVES)}")
    for i, name in enumerate(names):
        if name not in OBJECTIVES:
            raise ParameterError(("objectives", i), f"unknown objective {name!r}; known: {list(OBJECTIVES)}")
        if name in names[:i]:
            raise ParameterError(("objectives", i), f"objective {name!r} is given twice")
    return names


def check_statistic(statistic: str) -> str:
    """The statistic that reduces an objective over the Monte Carlo members, checked.

    Parameters
    ----------
    statistic : str
        ``"mean"``, ``"max"`` or ``"pNN"``, a percentile from ``p0`` to ``p100`` (decimals
        allowed, e.g. ``"p97.5"``).

    Returns
    -------
    str
        ``statistic`` unchanged.

    Raises
    ------
    ParameterError
        ``statistic`` otherwise.
    """
    if statistic in ("mean", "max") or (_PERCENTILE.match(statistic) and float(statistic[1:]) <= 100):
        return statistic
    raise ParameterError("statistic", f"must be 'mean', 'max' or a percentile 'p0'..'p100' (e.g. 'p90'), got {statistic!r}")


def reduce(values: np.ndarray, statistic: str) -> float:
    """Values over the members reduced to one number by ``statistic``.

    Parameters
    ----------
    values : ndarray, shape (N,)
        One objective's value per member (finite).
    statistic : str
        ``"mean"``, ``"max"`` or ``"pNN"`` as :func:`check_statistic` accepts (not checked here).

    Returns
    -------
    float
        The mean, the maximum or the NN-th percentile (numpy's linear interpolation).
    """
    if statistic == "mean":
        return float(np.mean(values))
    if statistic == "max":
        return float(np.max(values))
    return float(np.percentile(values, float(statistic[1:])))


def is_satellite(scenario: Any) -> bool:
    """Whether the scenario flies a satellite reference (errors are then mapped back to orbit).

    Parameters
    ----------
    scenario : Scenario
        A member scenario.

    Returns
    -------
    bool
        True when ``scenario.reference.type == "satellite"``.
    """
    return getattr(scenario.reference, "type", None) == SATELLITE


def hover_power_w(plant: Any) -> float:
    """Shaft power of hovering ``plant`` in still air, ``4 d Ω_h³`` with ``Ω_h = √(m g / 4 b)``.

    Parameters
    ----------
    plant : VehicleParameters
        The flown vehicle.

    Returns
    -------
    float
        Power in W (the baseline :data:`OBJECTIVES` ``excess_energy`` subtracts per second flown).
    """
    return 4.0 * plant.drag_coefficient * plant.hover_rotor_speed_rad_s ** 3


def member_values(metrics: dict[str, Any], scenario: Any) -> dict[str, float]:
    """Every objective of one flown member (:data:`REPORTED`), from its metrics.

    Parameters
    ----------
    metrics : dict
        The member's metrics (:func:`sim_core.metrics.compute_metrics`).
    scenario : Scenario
        The member's scenario (its plant gives the hover power; its reference decides whether the
        errors are the satellite's mapped-back ones).

    Returns
    -------
    dict of str to float
        ``rms_error`` (m, or % of the maneuver size for a satellite; NaN when the emulation
        metrics are missing), ``max_error`` (same units), ``excess_energy`` and ``energy`` (J),
        ``peak_rotor_speed`` (rad/s), ``saturation_time`` (s), ``rms_attitude_error`` (deg).
    """
    if is_satellite(scenario):
        emulation = metrics.get("emulation") or {}
        rms_error = float(emulation.get("rms_error_percent", math.nan))
        max_error = float(emulation.get("max_error_percent", math.nan))
    else:
        rms_error = math.sqrt(sum(v * v for v in metrics["rms_error_m"].values()))
        max_error = max(metrics["max_error_m"].values())
    energy = metrics["energy_j"]
    return {"rms_error": rms_error, "max_error": max_error,
            "excess_energy": energy - hover_power_w(scenario.plant_vehicle) * metrics["simulated_s"],
            "energy": energy, "peak_rotor_speed": metrics["max_rotor_speed_rad_s"],
            "saturation_time": metrics["saturation_time_s"], "rms_attitude_error": metrics["rms_attitude_error_deg"]}


def max_tilt_deg(records: np.ndarray) -> np.ndarray:
    """Largest tilt of body z from vertical per member over the recorded rows, NaN rows skipped.

    The tilt of a row is ``acos(1 - 2 (q1² + q2²))``, the angle between body z and inertial z.

    Parameters
    ----------
    records : ndarray, shape (N, R, 21)
        Recorded rows ``[p, v, q, ω, Ω, U]`` (:attr:`sim_core.simulate.BatchResult.records`).

    Returns
    -------
    ndarray, shape (N,)
        Degrees, in [0, 180]; NaN for a member with no finite row (missing data, as the other
        per-member values: the tilt constraint then counts as broken, see
        :meth:`Constraints.violations`).
    """
    q = records[..., 6:10]
    cos_tilt = np.clip(1.0 - 2.0 * (q[..., 1] ** 2 + q[..., 2] ** 2), -1.0, 1.0)
    tilt = np.degrees(np.arccos(cos_tilt))
    finite = np.isfinite(tilt)
    if tilt.shape[1] == 0:  # no recorded row at all
        return np.full(tilt.shape[0], np.nan)
    largest = np.where(finite, tilt, -np.inf).max(axis=1)
    return np.where(finite.any(axis=1), largest, np.nan)


@dataclasses.dataclass(frozen=True)
class Constraints:
    """Limits a feasible candidate keeps (None: not checked)."""

    max_tilt_deg: float | None
    max_error: float | None

    def violations(self, diverged_fraction: float, tilt_deg: float, worst_error: float) -> dict[str, float]:
        """``{name: amount}`` by which each constraint is broken (<= 0: kept).

        Parameters
        ----------
        diverged_fraction : float
            Share of the members that diverged, in [0, 1] (any above 0 breaks ``divergence``).
        tilt_deg : float
            Largest tilt of any member, deg.
        worst_error : float
            Largest ``max_error`` of any member, in the objective's unit (m, or % for a satellite).

        Returns
        -------
        dict of str to float
            ``divergence`` always; ``tilt_deg`` (deg over the limit) and ``max_error`` (over the limit)
            only for the limits that are set. NaN inputs give NaN, which counts as broken.
        """
        out = {"divergence": float(diverged_fraction)}
        if self.max_tilt_deg is not None:
            out["tilt_deg"] = float(tilt_deg - self.max_tilt_deg)
        if self.max_error is not None:
            out["max_error"] = float(worst_error - self.max_error)
        return out


@dataclasses.dataclass
class CandidateEvaluation:
    """A design flown over the Monte Carlo: objectives reduced over members and per-member spread.

    Attributes
    ----------
    objectives : dict
        Every objective of :data:`REPORTED`, reduced by the run's statistic.
    spread : dict
        Per objective ``{"std", "min", "max"}`` over the members (robustness); ``std`` with
        ``ddof=1`` (0 for a single member), as the batch summary's.
    max_tilt_deg : float
        Largest tilt of any member (deg).
    violations : dict
        Constraint violations (see :meth:`Constraints.violations`).
    error : str or None
        Why the design could not be built or flown (then infeasible).
    """

    objectives: dict[str, float]
    spread: dict[str, dict[str, float]]
    max_tilt_deg: float
    violations: dict[str, float]
    error: str | None = None

    @property
    def feasible(self) -> bool:
        """Whether the design was flown, kept every constraint and has finite objectives."""
        return self.error is None and all(v <= 0.0 for v in self.violations.values()) and all(
            math.isfinite(v) for v in self.objectives.values())

    def to_dict(self) -> dict[str, Any]:
        """The evaluation as a JSON-ready dictionary.

        Returns
        -------
        dict
            ``objectives``, ``spread``, ``max_tilt_deg``, ``violations``, ``feasible`` and ``error``.
        """
        return {"objectives": self.objectives, "spread": self.spread, "max_tilt_deg": self.max_tilt_deg,
                "violations": self.violations, "feasible": self.feasible, "error": self.error}


def evaluate_members(member_metrics: Sequence[dict[str, Any]], scenarios: Sequence[Any], tilt_deg: np.ndarray,
                     statistic: str, constraints: Constraints) -> CandidateEvaluation:
    """Reduce one candidate's members (their metrics, scenarios and largest tilts) to its evaluation.

    Parameters
    ----------
    member_metrics : sequence of dict
        Metrics of each member (:func:`sim_core.metrics.compute_metrics`).
    scenarios : sequence of Scenario
        The members' scenarios, in the same order.
    tilt_deg : ndarray, shape (N,)
        Largest tilt of each member, deg (:func:`max_tilt_deg`).
    statistic : str
        How objectives are reduced over the members (:func:`reduce`).
    constraints : Constraints
        The limits to check.

    Returns
    -------
    CandidateEvaluation
        Objectives reduced by ``statistic`` (NaN for an objective with a non-finite member value),
        their spread over the members (``std`` the sample standard deviation, ``ddof=1``, and 0
        for a single member, as :func:`sim_core.uncertainty.summarize`; ``min``, ``max``), the
        largest tilt (NaN when a member has none), and the violations, whose ``max_error`` uses
        the worst member whatever the statistic.
    """
    rows = [member_values(m, s) for m, s in zip(member_metrics, scenarios)]
    diverged = float(np.mean([bool(m["diverged"]) for m in member_metrics]))
    objectives: dict[str, float] = {}
    spread: dict[str, dict[str, float]] = {}
    for name in REPORTED:
        values = np.array([r[name] for r in rows], dtype=float)
        finite = bool(np.all(np.isfinite(values)))
        objectives[name] = reduce(values, statistic) if finite else math.nan
        std = float(values.std(ddof=1)) if values.size > 1 else 0.0
        spread[name] = ({"std": std, "min": float(values.min()), "max": float(values.max())}
                        if finite else {"std": math.nan, "min": math.nan, "max": math.nan})
    tilt = float(np.max(tilt_deg)) if len(tilt_deg) else math.nan
    worst_error = spread["max_error"]["max"]
    return CandidateEvaluation(objectives, spread, tilt, constraints.violations(diverged, tilt, worst_error))


def failed(reason: str, constraints: Constraints) -> CandidateEvaluation:
    """The evaluation of a design that could not be built or flown (infeasible, objectives NaN).

    Parameters
    ----------
    reason : str
        Why, as the user should read it (kept as ``error``).
    constraints : Constraints
        The run's limits (every violation is then 1 or NaN).

    Returns
    -------
    CandidateEvaluation
        With NaN objectives, spread and tilt, ``divergence = 1`` and ``error = reason``.
    """
    nan = {name: math.nan for name in REPORTED}
    return CandidateEvaluation(dict(nan), {n: {"std": math.nan, "min": math.nan, "max": math.nan} for n in REPORTED},
                               math.nan, constraints.violations(1.0, math.nan, math.nan), error=reason)


def pareto_indices(points: np.ndarray) -> list[int]:
    """Indices of the non-dominated rows of ``points``, all columns minimised; duplicates keep the first.

    A row is dominated when another is no worse in every column and better in one. O(n²).

    Parameters
    ----------
    points : ndarray, shape (n, k)
        Objective values of ``n`` candidates (finite).

    Returns
    -------
    list of int
        Row indices of the Pareto front, in increasing order.
    """
    keep: list[int] = []
    for i in range(len(points)):
        p = points[i]
        dominated = np.any(np.all(points <= p, axis=1) & np.any(points < p, axis=1))
        duplicate = any(np.array_equal(points[j], p) for j in keep)
        if not dominated and not duplicate:
            keep.append(i)
    return keep
