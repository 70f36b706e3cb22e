"""Batches over parametric uncertainty: Monte Carlo draws of the plant, and parameter sweeps.

One :class:`BatchSpec` (a base scenario plus a Monte Carlo or a sweep specification) serves the
CLI (``quadsat batch``), the REST API (``POST /api/batches``) and the browser's batch panel.
:func:`expand` turns it into the member scenarios — deterministically from the seed, and
independently of how the members are later split into chunks — and :func:`summarize` reduces the
members' metrics to statistics.
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Collection, Iterable, Mapping, Sequence
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from sim_core.errors import ParameterError, ParameterErrors, field_path, validation_errors
from sim_core.metrics import METRIC_ROWS, metric_record_every
from sim_core.scenario import Scenario
from sim_core.ranges import Integer
from sim_core.simulate import build_controller, simulate_batch

PLANT_FIELDS = ("mass_scale", "inertia_scale", "thrust_coefficient_scale", "drag_coefficient_scale")
SATELLITE_FIELDS = {"satellite_mass_scale": "mass_scale", "satellite_inertia_scale": "inertia_scale",
                    "satellite_thrust_scale": "thrust_scale"}
"""Monte Carlo fields drawn for the emulated satellite -> :class:`SatellitePerturbation` fields."""
PERCENTILES = (5, 25, 50, 75, 95)
BATCH_RECORDED_ROWS = METRIC_ROWS  # rows kept per member at most: those of the recorded-row metrics


class Distribution(BaseModel):
    """A distribution of a plant scale factor.

    ``normal`` uses ``mean`` and ``std`` (truncated to ``[low, high]`` by redrawing);
    ``uniform`` draws from ``[low, high]``.
    """

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    distribution: Literal["normal", "uniform"] = "normal"
    mean: float = Field(1.0, strict=True, gt=0, le=10)
    std: float = Field(0.1, strict=True, ge=0, le=5)
    low: float = Field(0.05, strict=True, gt=0, le=10)
    high: float = Field(3.0, strict=True, gt=0, le=10)

    @model_validator(mode="after")
    def _ordered(self) -> Distribution:
        if self.low >= self.high:
            raise ParameterError("low", "must be below high")
        if self.distribution == "normal" and not self.low <= self.mean <= self.high:
            raise ParameterError("mean", "must lie within [low, high]")
        return self

    def draw(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """``n`` samples of the scale factor.

        ``uniform`` draws from ``[low, high]``; ``normal`` draws ``N(mean, std²)`` and redraws the
        samples outside ``[low, high]`` (up to 100 rounds, then clips what is still outside).

        Parameters
        ----------
        rng : numpy.random.Generator
            The generator to draw from (its state advances).
        n : int
            Number of samples.

        Returns
        -------
        ndarray, shape (n,)
            Dimensionless factors within ``[low, high]``.
        """
        if self.distribution == "uniform":
            return rng.uniform(self.low, self.high, n)
        values = rng.normal(self.mean, self.std, n)
        for _ in range(100):
            bad = (values < self.low) | (values > self.high)
            if not bad.any():
                break
            values[bad] = rng.normal(self.mean, self.std, int(bad.sum()))
        return np.clip(values, self.low, self.high)


class MonteCarloSpec(BaseModel):
    """Draw ``runs`` plants; the controller stays designed for the nominal vehicle."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    runs: Integer = Field(100, ge=1, le=100_000, description="Number of members.")
    seed: Integer = Field(0, ge=0, lt=2**32, description="Seed of the draws (same seed, same plants).")
    mass_scale: Distribution | None = Field(default_factory=lambda: Distribution(std=0.1))
    inertia_scale: Distribution | None = None
    thrust_coefficient_scale: Distribution | None = None
    drag_coefficient_scale: Distribution | None = None
    satellite_mass_scale: Distribution | None = Field(None, description="Flown satellite mass / its GNC's design mass (satellite reference, in the loop).")
    satellite_inertia_scale: Distribution | None = Field(None, description="Flown satellite inertia / design inertia.")
    satellite_thrust_scale: Distribution | None = Field(None, description="Delivered / commanded satellite thrust.")
    satellite_thrust_misalignment_std_deg: float = Field(
        0.0, strict=True, ge=0, le=30, description="Std of each component of the satellite's thrust misalignment rotation (deg), normal, clipped to ±90.")


class SweepSpec(BaseModel):
    """Vary one scenario field over a list of values, e.g. ``plant.mass_scale``."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    parameter: str = Field(..., min_length=1, max_length=200, description="Dotted path into the scenario; list items by index (`initial_state.position_m.2`).")
    values: list[Any] = Field(..., min_length=1, max_length=100_000)


class BatchSpec(BaseModel):
    """A base scenario and how its members vary."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    scenario: Scenario
    monte_carlo: MonteCarloSpec | None = None
    sweep: SweepSpec | None = None

    @model_validator(mode="after")
    def _one_kind(self) -> BatchSpec:
        if (self.monte_carlo is None) == (self.sweep is None):
            raise ValueError("give exactly one of monte_carlo or sweep")
        return self

    @property
    def size(self) -> int:
        """Number of members."""
        return self.monte_carlo.runs if self.monte_carlo else len(self.sweep.values)

    @property
    def shares_controller(self) -> bool:
        """Monte Carlo members share one controller design (only the plant varies)."""
        return self.monte_carlo is not None


def _draw_plants(spec: MonteCarloSpec) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Plant draws and satellite draws, in a fixed order (the same seed always gives the same members;
    satellite draws come after the plant's, so adding them leaves the plants of a seed unchanged)."""
    rng = np.random.default_rng(spec.seed)
    draws = {}
    for field in PLANT_FIELDS:
        dist = getattr(spec, field)
        if dist is not None:
            draws[field] = dist.draw(rng, spec.runs)
    satellite = {}
    for field, target in SATELLITE_FIELDS.items():
        dist = getattr(spec, field)
        if dist is not None:
            satellite[target] = dist.draw(rng, spec.runs)
    if spec.satellite_thrust_misalignment_std_deg > 0:
        satellite["thrust_misalignment_deg"] = np.clip(
            rng.normal(0.0, spec.satellite_thrust_misalignment_std_deg, (spec.runs, 3)), -90.0, 90.0)
    return draws, satellite


def _set_path(data: dict[str, Any], path: str, value: Any) -> None:
    keys = path.split(".")
    node: Any = data
    for depth, key in enumerate(keys):
        last = depth == len(keys) - 1
        if isinstance(node, list):
            try:
                index = int(key)
                node[index]
            except (ValueError, IndexError):
                raise ParameterError(("sweep", "parameter"), f"{path}: {key!r} is not an index of a list of {len(node)}") from None
            if last:
                node[index] = value
            else:
                node = node[index]
        elif isinstance(node, dict):
            if key not in node:
                raise ParameterError(("sweep", "parameter"), f"{path}: {key!r} is not a scenario field here; known: {sorted(node)}")
            if last:
                node[key] = value
            else:
                node[key] = list(node[key]) if isinstance(node[key], tuple) else node[key]
                node = node[key]
        else:
            raise ParameterError(("sweep", "parameter"), f"{path}: {key!r} goes below a plain value")


def _copy_along(data: dict[str, Any], path: str) -> dict[str, Any]:
    """A copy of ``data`` that shares everything but the containers on ``path`` (which a sweep value
    replaces): a 10,000-value sweep then copies a few small containers per member, not the scenario."""
    root = dict(data)
    node: Any = root
    for key in path.split(".")[:-1]:
        try:
            slot = int(key) if isinstance(node, list) else key
            child = node[slot]
        except (ValueError, IndexError, KeyError, TypeError):
            break  # _set_path reports the bad path
        if isinstance(child, (dict, list)):
            child = dict(child) if isinstance(child, dict) else list(child)
            node[slot] = child
            node = child
        else:
            break
    return root


def _monte_carlo_draws(spec: BatchSpec) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    base = spec.scenario
    base.nominal_vehicle  # noqa: B018 (derived once, shared by the members' copies)
    draws, satellite_draws = _draw_plants(spec.monte_carlo)
    if satellite_draws and getattr(base.reference, "type", None) != "satellite":
        raise ParameterError("monte_carlo", "satellite parameters can be drawn only for a satellite reference")
    return draws, satellite_draws


def _monte_carlo_member(base: Scenario, draws: dict[str, np.ndarray], satellite_draws: dict[str, np.ndarray],
                        i: int) -> Scenario:
    """Monte Carlo member ``i``: the ``i``-th draw of every distribution, seed ``base.seed + i``."""
    plant = base.plant.model_copy(update={k: float(v[i]) for k, v in draws.items()})
    update = {"plant": plant, "seed": (base.seed + i) % 2**63, "name": f"{base.name} #{i}"}
    if satellite_draws:
        perturbation = base.reference.perturbation.model_copy(
            update={k: (tuple(float(c) for c in v[i]) if v.ndim == 2 else float(v[i])) for k, v in satellite_draws.items()})
        update["reference"] = base.reference.model_copy(update={"perturbation": perturbation})
    return base.model_copy(update=update)


def first_impossible_plant(base: Scenario, draws: Mapping[str, np.ndarray], start: int, stop: int
                           ) -> tuple[int, ParameterError] | None:
    """The first member among ``start:stop`` whose drawn plant is impossible, found without
    building the members: the drawn factors scale the nominal vehicle at once
    (:meth:`~sim_core.vehicle.VehicleParameters.scaled_vectors`, bit for bit the checks of
    :attr:`Scenario.plant_vehicle`), and only the members it finds doubtful are built and
    checked one by one, in member order.

    Parameters
    ----------
    base : Scenario
        The scenario every member copies (its plant with the drawn fields replaced).
    draws : mapping of str to ndarray
        Plant field (:data:`PLANT_FIELDS`) -> one factor per member, indexed by member.
    start, stop : int
        Members.

    Returns
    -------
    (int, ParameterError) or None
        The member and the error its own ``plant_vehicle`` raises (located at ``plant.…``);
        None when every plant is possible.
    """
    if not draws:  # every member flies the base's plant
        try:
            base.plant_vehicle  # noqa: B018
        except ParameterError as exc:
            return (start, exc) if stop > start else None
        return None
    n = max(0, stop - start)
    plant = base.plant

    def factors(field: str) -> Any:
        if field in draws:
            return draws[field][start:stop]
        value = getattr(plant, field)
        return np.broadcast_to(np.asarray(value, dtype=float), (n, 3) if np.ndim(value) else (n,))

    _, doubtful = base.nominal_vehicle.scaled_vectors(
        factors("mass_scale"), factors("inertia_scale"), factors("thrust_coefficient_scale"),
        factors("drag_coefficient_scale"))
    for i in (start + np.flatnonzero(doubtful)).tolist():
        member = base.model_copy(update={"plant": plant.model_copy(update={k: float(v[i]) for k, v in draws.items()})})
        try:
            member.plant_vehicle  # noqa: B018
        except ParameterError as exc:
            return i, exc
    return None


def _check_drawn_plants(base: Scenario, draws: Mapping[str, np.ndarray], start: int, stop: int) -> None:
    found = first_impossible_plant(base, draws, start, stop)
    if found is not None:
        i, exc = found  # ("plant", "mass_scale") -> ("monte_carlo", "mass_scale"): the drawn field
        raise ParameterError(("monte_carlo", *exc.location[1:]), f"member {i}: {exc.message}") from None


def check_draws(spec: BatchSpec) -> None:
    """Check every member of a Monte Carlo batch as :func:`expand` does, without building them.

    1.2–1.5 µs a member, about a tenth of what :func:`expand` takes to build one.

    Parameters
    ----------
    spec : BatchSpec
        A Monte Carlo batch (a sweep is checked by :func:`expand`).

    Raises
    ------
    ParameterError
        As :func:`expand`: a drawn plant that is impossible (located under ``monte_carlo``,
        naming the member), or satellite draws without a satellite reference.
    """
    if spec.monte_carlo is None:
        raise ValueError("check_draws checks a Monte Carlo batch; expand() checks a sweep")
    draws, _ = _monte_carlo_draws(spec)
    _check_drawn_plants(spec.scenario, draws, 0, spec.size)


def expand(spec: BatchSpec, start: int = 0, stop: int | None = None) -> list[Scenario]:
    """Member scenarios ``start:stop`` of a batch.

    Members are the same whichever slice is asked for, so chunks can be built where they run:
    Monte Carlo member ``i`` gets the ``i``-th draw of every distribution (one generator seeded
    with ``monte_carlo.seed``), seed ``scenario.seed + i`` and name ``"<name> #i"``; sweep member
    ``i`` has ``sweep.parameter`` set to ``sweep.values[i]``.

    Parameters
    ----------
    spec : BatchSpec
        The batch.
    start : int
        First member index.
    stop : int, optional
        One past the last member index (default and upper bound: ``spec.size``).

    Returns
    -------
    list of Scenario
        The validated member scenarios, in member order.

    Raises
    ------
    ParameterError
        A drawn plant that is impossible (located under ``monte_carlo``, naming the member), or
        satellite draws without a satellite reference.
    ParameterErrors
        A sweep value that makes an invalid scenario, located at ``sweep.values[i]`` and naming
        the field.
    """
    stop = spec.size if stop is None else min(stop, spec.size)
    base = spec.scenario
    members: list[Scenario] = []
    if spec.monte_carlo is not None:
        draws, satellite_draws = _monte_carlo_draws(spec)
        _check_drawn_plants(base, draws, start, stop)  # impossible plants are reported, not flown
        return [_monte_carlo_member(base, draws, satellite_draws, i) for i in range(start, stop)]
    data = base.model_dump(mode="json")
    for i in range(start, stop):
        member_data = _copy_along(data, spec.sweep.parameter)
        _set_path(member_data, spec.sweep.parameter, spec.sweep.values[i])
        member_data["name"] = f"{base.name} [{spec.sweep.parameter}={spec.sweep.values[i]}]"
        try:
            members.append(Scenario.model_validate(member_data))
        except ValidationError as exc:
            raise ParameterErrors(ParameterError(("sweep", "values", i), f"{field_path(e['loc']) or 'scenario'}: {e['msg']}")
                                  for e in validation_errors(exc, member_data)) from None
    return members


def _flatten(metrics: dict[str, Any], prefix: str = "") -> Iterable[tuple[str, Any]]:
    for key, value in metrics.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            yield from _flatten(value, name + ".")
        else:
            yield name, value


COUNTED_LABELS = frozenset({"emulation.verdict", "emulation.fidelity", "emulation.maneuver"})
"""String metrics whose values :func:`summarize` counts."""


@dataclasses.dataclass
class SummaryParts:
    """What :func:`summarize` reduces, gathered from some members: each numeric metric's finite
    values, each boolean's values and each counted label's counts, in member order.

    A pool worker gathers its chunk's (:func:`summary_parts`) beside the chunk, so that the
    coordinator combines a few arrays (:func:`summarize_parts`) instead of walking every member's
    metrics once the last chunk is in. Parts of consecutive chunks, combined in member order, give
    :func:`summarize` of all their members bit for bit.

    Attributes
    ----------
    columns : dict of str to ndarray
        Dotted metric name -> its finite values (float64), in member order.
    flags : dict of str to ndarray
        Dotted metric name -> its boolean values, in member order.
    labels : dict of str to dict of str to int
        Counted string metric -> ``{label: members}``.
    """

    columns: dict[str, np.ndarray]
    flags: dict[str, np.ndarray]
    labels: dict[str, dict[str, int]]


def summary_parts(metrics: Sequence[dict[str, Any]], counted: Collection[str] = COUNTED_LABELS) -> SummaryParts:
    """The :class:`SummaryParts` of some members.

    Parameters
    ----------
    metrics : sequence of dict
        One metrics dictionary per member (:func:`sim_core.metrics.compute_metrics`).
    counted : collection of str, optional
        The (dotted) string metrics whose values are counted (default :data:`COUNTED_LABELS`).

    Returns
    -------
    SummaryParts
    """
    columns: dict[str, list[float]] = {}
    flags: dict[str, list[bool]] = {}
    labels: dict[str, dict[str, int]] = {}
    for m in metrics:
        for name, value in _flatten(m):
            if isinstance(value, str):
                if name in counted:
                    counts = labels.setdefault(name, {})
                    counts[value] = counts.get(value, 0) + 1
            elif isinstance(value, bool):
                flags.setdefault(name, []).append(value)
            elif isinstance(value, (int, float)) and value is not None and math.isfinite(value):
                columns.setdefault(name, []).append(float(value))
    return SummaryParts(columns={k: np.asarray(v, dtype=float) for k, v in columns.items()},
                        flags={k: np.asarray(v, dtype=bool) for k, v in flags.items()}, labels=labels)


def summarize_parts(parts: Sequence[SummaryParts]) -> dict[str, dict[str, float]]:
    """:func:`summarize` of the members whose :class:`SummaryParts` these are, given in member order.

    Parameters
    ----------
    parts : sequence of SummaryParts
        From consecutive groups of members (e.g. a batch's chunks), in member order.

    Returns
    -------
    dict
        As :func:`summarize`.
    """
    columns: dict[str, list[np.ndarray]] = {}
    flags: dict[str, list[np.ndarray]] = {}
    labels: dict[str, dict[str, int]] = {}
    for part in parts:
        for name, values in part.columns.items():
            columns.setdefault(name, []).append(values)
        for name, values in part.flags.items():
            flags.setdefault(name, []).append(values)
        for name, counts in part.labels.items():
            total = labels.setdefault(name, {})
            for label, n in counts.items():
                total[label] = total.get(label, 0) + n
    out: dict[str, dict[str, float]] = {}
    for name, pieces in sorted(columns.items()):
        a = pieces[0] if len(pieces) == 1 else np.concatenate(pieces)
        stats = {"mean": float(a.mean()), "std": float(a.std(ddof=1)) if a.size > 1 else 0.0,
                 "min": float(a.min()), "max": float(a.max()), "count": int(a.size)}
        for p, v in zip(PERCENTILES, np.percentile(a, PERCENTILES)):
            stats[f"p{p}"] = float(v)
        out[name] = stats
    for name, pieces in sorted(flags.items()):
        a = pieces[0] if len(pieces) == 1 else np.concatenate(pieces)
        out[name] = {"fraction_true": float(np.mean(a)), "count": int(a.size)}
    for name, counts in sorted(labels.items()):
        out[name] = {"counts": dict(sorted(counts.items())), "count": sum(counts.values())}
    return out


def summarize(metrics: Sequence[dict[str, Any]], counted: Collection[str] = COUNTED_LABELS) -> dict[str, dict[str, float]]:
    """Statistics of every numeric metric over the members.

    Nested metrics are flattened to dotted names (``rms_error_m.z``).

    Parameters
    ----------
    metrics : sequence of dict
        One metrics dictionary per member (:func:`sim_core.metrics.compute_metrics`).
    counted : collection of str, optional
        The (dotted) string metrics whose values are counted (default :data:`COUNTED_LABELS`).

    Returns
    -------
    dict
        ``{"rms_error_m.z": {"mean", "std", "min", "max", "p5", "p25", "p50", "p75", "p95", "count"}, …}``
        (``std`` with ``ddof=1``, 0 for one member); booleans give ``{"fraction_true", "count"}``;
        the emulation's verdicts (:data:`COUNTED_LABELS`) give ``{"counts": {label: members},
        "count"}`` (``counted``). Members where a metric is missing or not finite (e.g. ``diverged_at_s`` of a
        run that did not diverge) are left out of that metric.
    """
    return summarize_parts([summary_parts(metrics, counted)])


def member_record_every(scenario: Scenario) -> int:
    """Physics steps per recorded row of a batch member: exactly the rows the recorded-row metrics use
    (:func:`sim_core.metrics.metric_record_every`, evenly spaced, the final step among them), so a
    member's metrics are a single run's. Errors, energy and saturation accumulate over every
    physics step in the loop regardless.

    Parameters
    ----------
    scenario : Scenario
        Any member (they share the time grid).

    Returns
    -------
    int
    """
    return metric_record_every(scenario.steps)


def run_chunk(spec: BatchSpec, start: int, stop: int, record_every: int | None = None, chunk_s: float | None = None,
              should_stop: Callable[[], bool] | None = None) -> list[dict[str, Any]]:
    """Simulate members ``start:stop`` as one compiled batch and return their metrics.

    This is the unit of work the local pool and the Dask cluster both run. ``chunk_s`` and
    ``should_stop`` go to :func:`~sim_core.simulate.simulate_batch` (a cancelled batch stops between
    two chunks of simulated time; the results do not depend on ``chunk_s``). Monte Carlo members
    share one controller designed for the nominal vehicle.

    Parameters
    ----------
    spec : BatchSpec
        The batch.
    start, stop : int
        Member indices ``start:stop`` (``stop`` is capped at ``spec.size``).
    record_every : int, optional
        Physics steps per recorded row (default: :func:`member_record_every`).
    chunk_s : float, optional
        Simulated seconds per compiled call.
    should_stop : callable, optional
        Polled between chunks of simulated time; True cancels.

    Returns
    -------
    list of dict
        The metrics of each member (:func:`sim_core.metrics.compute_metrics`), in member order.

    Raises
    ------
    ParameterError
        As :func:`expand`.
    """
    members = expand(spec, start, stop)
    if record_every is None:
        record_every = member_record_every(members[0])
    controllers = None
    if spec.shares_controller:
        controllers = [build_controller(spec.scenario)] * len(members)
    return simulate_batch(members, record_every=record_every, controllers=controllers, chunk_s=chunk_s,
                          should_stop=should_stop).metrics


def run_batch_spec(spec: BatchSpec, chunk_size: int = 256,
                   progress: Callable[[int, int], None] | None = None) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Run a whole batch in this process, chunk by chunk (:func:`run_chunk`).

    Parameters
    ----------
    spec : BatchSpec
        The batch.
    chunk_size : int
        Members per compiled batch.
    progress : callable, optional
        Called as ``progress(done, total)`` (member counts) after each chunk.

    Returns
    -------
    metrics : list of dict
        Per member, in member order.
    summary : dict
        :func:`summarize` of ``metrics``.
    """
    metrics: list[dict[str, Any]] = []
    for start in range(0, spec.size, chunk_size):
        metrics.extend(run_chunk(spec, start, min(start + chunk_size, spec.size)))
        if progress is not None:
            progress(len(metrics), spec.size)
    return metrics, summarize(metrics)
