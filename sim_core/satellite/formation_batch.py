"""Monte Carlo over a formation: every member's quadrotor and satellite drawn, every draw flown together.

A formation Monte Carlo (:class:`FormationBatchSpec`) is a formation request
(:class:`~sim_core.satellite.request.MappingRequest` with ``satellites``) and a
:class:`~sim_core.uncertainty.MonteCarloSpec` whose distributions are drawn independently for
every member of every draw: ``runs`` draws × M members, member ``m`` of draw ``d`` taking the
``d·M + m``-th sample of each distribution (one generator seeded with ``monte_carlo.seed``, the
order of :func:`sim_core.uncertainty.expand`), so draw ``d`` is the same whichever chunk computes it.
The quadrotor's plant (mass, inertia, thrust and drag coefficients) and the satellite's
perturbation (mass, inertia, thrust scale, misalignment) vary; each member's controller and its
satellite's GNC stay designed for the nominal member, as in a single satellite's Monte Carlo.

:func:`run_formation_chunk` flies draws ``start:stop`` — every member of every draw — as ONE
:func:`~sim_core.simulate.simulate_batch` call and reduces each draw to its formation metrics
(:func:`sim_core.satellite.formation.formation_metrics`): the verdict, the closest approach in orbit
and the smallest lab separation, each pair's range error and each member's emulation verdict.
:func:`summarize_formation_draws` gives their statistics: the share of faithful draws
(``faithful.fraction_true``), the counts of each verdict and the distribution of the closest
approach (mean, std, min, max, percentiles).
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Annotated, Any

import numpy as np
from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, model_validator

from sim_core.controllers import ControllerSettings
from sim_core.controllers.registry import with_capability
from sim_core.errors import ParameterError
from sim_core.satellite.formation import formation_metrics, formation_scenarios, member_seed
from sim_core.satellite.request import MappingRequest
from sim_core.scenario import MAX_PHYSICS_RATE_HZ, Scenario
from sim_core.simulate import build_controller, simulate_batch
from sim_core.uncertainty import MonteCarloSpec, _draw_plants, first_impossible_plant, member_record_every, summarize


def _settings_of_name(value: Any) -> Any:
    """A controller given by its type name as the settings of that type (its defaults).

    Parameters
    ----------
    value : any
        A controller type name, or controller settings.

    Returns
    -------
    any
        ``{"type": value}`` for a name; anything else as it came.
    """
    return {"type": value} if isinstance(value, str) else value


def name_or_settings_schema(schema: dict[str, Any]) -> None:
    """Publish a controller field as either a satellite-emulation controller's type name or its settings.

    Parameters
    ----------
    schema : dict
        The field's JSON schema (the settings' tagged union), changed in place into
        ``anyOf: [{enum of the names}, <the settings>]`` (default and description kept outside).
    """
    inner = {k: v for k, v in schema.items() if k not in ("default", "description", "title")}
    for key in list(inner):
        schema.pop(key)
    schema["anyOf"] = [{"type": "string", "enum": list(with_capability("satellite_emulation")),
                        "description": "A controller type: its default settings."}, inner]


EmulationController = Annotated[ControllerSettings, BeforeValidator(_settings_of_name)]
"""A satellite emulation's controller: its type name (``"integral_lqr"``) or its settings. A name
becomes that type's settings before the tagged union validates it, so an error names the field once
(a plain union of a name and the settings would list both forms' complaints)."""

FORMATION_LABELS = ("formation_verdict",)
"""String metrics of a draw counted by :func:`summarize_formation_draws` (besides each member's and pair's verdict)."""


class FormationBatchSpec(BaseModel):
    """A formation and the Monte Carlo over its members' quadrotors and satellites."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    formation: MappingRequest = Field(..., description="A mapping request with `satellites` (two or more).")
    controller: EmulationController = Field("integral_lqr", description="Every member's controller: a type name "
                                            "or its settings (designed for the nominal member).",
                                            json_schema_extra=name_or_settings_schema, validate_default=True)
    physics_rate_hz: float | None = Field(None, gt=0, le=MAX_PHYSICS_RATE_HZ, description="RK4 rate of every member (Hz).")
    monte_carlo: MonteCarloSpec = Field(..., description="`runs` draws of the formation; every distribution is drawn "
                                        "for every member of every draw.")

    @model_validator(mode="after")
    def _a_formation(self) -> FormationBatchSpec:
        if not self.formation.is_formation:
            raise ParameterError(("formation", "satellites"), "a formation Monte Carlo needs two or more satellites; "
                                 "a single satellite's Monte Carlo is a batch of its emulation scenario")
        return self

    @property
    def size(self) -> int:
        """Number of draws (each flies every member)."""
        return self.monte_carlo.runs

    @property
    def member_count(self) -> int:
        """Members of the formation."""
        return len(self.formation.satellites)

    def overrides(self) -> dict[str, Any]:
        """Scenario fields every member's scenario takes from the spec (``physics_rate_hz``).

        Returns
        -------
        dict
        """
        return {} if self.physics_rate_hz is None else {"physics_rate_hz": self.physics_rate_hz}


def nominal_scenarios(spec: FormationBatchSpec) -> list[Scenario]:
    """The formation's member scenarios as planned (no draw).

    Parameters
    ----------
    spec : FormationBatchSpec

    Returns
    -------
    list of Scenario
        :func:`sim_core.satellite.formation.formation_scenarios` of the spec's request and controller.
    """
    return formation_scenarios(spec.formation, controller=spec.controller, **spec.overrides())


def check_formation_draws(spec: FormationBatchSpec, nominal: Sequence[Scenario] | None = None) -> None:
    """Check every draw's plants as :func:`expand_formation` does, without building the draws.

    Each member's draws scale its nominal vehicle at once
    (:func:`sim_core.uncertainty.first_impossible_plant`), so 5,000 draws of two members are
    checked in milliseconds rather than the second it takes to build them.

    Parameters
    ----------
    spec : FormationBatchSpec
        The Monte Carlo.
    nominal : sequence of Scenario, optional
        :func:`nominal_scenarios` of the spec, when already built.

    Raises
    ------
    ParameterError
        As :func:`expand_formation`: the first impossible plant in draw order, then member order.
    """
    nominal = list(nominal_scenarios(spec) if nominal is None else nominal)
    plants, _ = _draw_plants(spec.monte_carlo.model_copy(update={"runs": spec.size * len(nominal)}))
    _check_formation_plants(nominal, plants, 0, spec.size)


def _check_formation_plants(nominal: Sequence[Scenario], plants: dict[str, np.ndarray], start: int, stop: int) -> None:
    """Raise for the first impossible plant of draws ``start:stop`` (draw order, then member order);
    ``plants`` holds the ``d·M + m``-th sample for member ``m`` of draw ``d``."""
    count = len(nominal)
    first: tuple[int, int, ParameterError] | None = None
    for m, base in enumerate(nominal):
        found = first_impossible_plant(base, {f: v[m::count] for f, v in plants.items()}, start, stop)
        if found is not None and (first is None or found[0] < first[0]):
            first = (found[0], m, found[1])
    if first is not None:
        draw, m, exc = first
        raise ParameterError(("monte_carlo", *exc.location[1:]), f"draw {draw}, member {m}: {exc.message}") from None


def expand_formation(spec: FormationBatchSpec, start: int = 0, stop: int | None = None,
                     nominal: Sequence[Scenario] | None = None) -> list[list[Scenario]]:
    """The member scenarios of draws ``start:stop``.

    Parameters
    ----------
    spec : FormationBatchSpec
        The Monte Carlo.
    start : int
        First draw.
    stop : int, optional
        One past the last draw (default and upper bound: ``spec.size``).
    nominal : sequence of Scenario, optional
        :func:`nominal_scenarios` of the spec, when already built.

    Returns
    -------
    list of list of Scenario
        Per draw, its M member scenarios in member order: member ``m`` of draw ``d`` has the
        ``d·M + m``-th sample of every distribution in its ``plant`` (and its satellite reference's
        ``perturbation``), the name ``"<member's name> #d"`` and the seed member ``m`` of a formation
        flown with seed ``seed + d`` flies (:func:`sim_core.satellite.formation.member_seed`: every
        quadrotor of every draw its own noise stream).

    Raises
    ------
    ParameterError
        A drawn plant that is impossible, located under ``monte_carlo`` and naming the draw and member.
    """
    stop = spec.size if stop is None else min(stop, spec.size)
    nominal = list(nominal_scenarios(spec) if nominal is None else nominal)
    formation_seed = nominal[0].seed  # member 0 flies the formation's seed
    count = len(nominal)
    plants, satellites = _draw_plants(spec.monte_carlo.model_copy(update={"runs": spec.size * count}))
    _check_formation_plants(nominal, plants, start, stop)  # an impossible plant is reported, not flown
    draws: list[list[Scenario]] = []
    for draw in range(start, stop):
        members = []
        for m, base in enumerate(nominal):
            k = draw * count + m
            update: dict[str, Any] = {
                "plant": base.plant.model_copy(update={f: float(v[k]) for f, v in plants.items()}),
                "seed": member_seed((formation_seed + draw) % 2**63, m), "name": f"{base.name} #{draw}"}
            if satellites:
                perturbation = base.reference.perturbation.model_copy(update={
                    f: (tuple(float(c) for c in v[k]) if v.ndim == 2 else float(v[k])) for f, v in satellites.items()})
                update["reference"] = base.reference.model_copy(update={"perturbation": perturbation})
            members.append(base.model_copy(update=update))
        draws.append(members)
    return draws


def draw_metrics(draw: int, metrics: dict[str, Any], members: Sequence[Scenario], runs: Sequence[Any]) -> dict[str, Any]:
    """One draw's record: its formation metrics, flattened for :func:`summarize_formation_draws`.

    Parameters
    ----------
    draw : int
        The draw's index.
    metrics : dict
        :func:`sim_core.satellite.formation.formation_metrics` of the draw.
    members : sequence of Scenario
        The draw's member scenarios (their drawn plants and satellite perturbations are recorded).
    runs : sequence of RunResult
        The draw's member runs.

    Returns
    -------
    dict
        ``draw``, ``formation_verdict``, ``faithful`` (bool), ``closest_approach_m`` (orbit),
        ``min_lab_separation_m``, ``max_range_error_percent`` (worst pair), ``diverged`` (any
        member), ``pairs`` ``{"i-j": {max_range_error_percent, closest_approach_m,
        min_lab_separation_m, verdict}}``, ``members`` ``{"m": {verdict, diverged, plant, satellite}}``
        and ``reasons``.
    """
    pairs = {}
    for pair in metrics.get("pairs") or []:
        i, j = pair["members"]
        pairs[f"{i}-{j}"] = {k: pair.get(k) for k in ("max_range_error_percent", "closest_approach_m",
                                                       "min_lab_separation_m", "verdict")}
    errors = [p["max_range_error_percent"] for p in pairs.values() if isinstance(p.get("max_range_error_percent"), (int, float))]
    blocks = metrics.get("members") or []
    out_members = {}
    for m, (scenario, run) in enumerate(zip(members, runs)):
        block = blocks[m] if m < len(blocks) and isinstance(blocks[m], dict) else {}
        perturbation = getattr(scenario.reference, "perturbation", None)
        out_members[str(m)] = {
            "verdict": block.get("verdict"), "diverged": bool(run.metrics.get("diverged")),
            "plant": scenario.plant.model_dump(mode="json"),
            "satellite": perturbation.model_dump(mode="json") if perturbation is not None else {}}
    verdict = metrics.get("formation_verdict")
    return {"draw": draw, "formation_verdict": verdict, "faithful": verdict == "faithful",
            "closest_approach_m": metrics.get("closest_approach_m"),
            "min_lab_separation_m": metrics.get("min_lab_separation_m"),
            "max_range_error_percent": max(errors) if errors else None,
            "diverged": any(m["diverged"] for m in out_members.values()),
            "pairs": pairs, "members": out_members, "reasons": list(metrics.get("reasons") or [])}


def run_formation_chunk(spec: FormationBatchSpec, start: int, stop: int, chunk_s: float | None = None,
                        should_stop: Callable[[], bool] | None = None) -> list[dict[str, Any]]:
    """Fly draws ``start:stop`` — every member of every draw — as one compiled batch; each draw's record.

    The unit of work of a formation Monte Carlo on the local pool or Dask, as
    :func:`sim_core.uncertainty.run_chunk` is a batch's. Each member's controller is designed once,
    for the nominal member, and shared by its draws.

    Parameters
    ----------
    spec : FormationBatchSpec
        The Monte Carlo.
    start, stop : int
        Draws ``start:stop`` (``stop`` capped at ``spec.size``).
    chunk_s : float, optional
        Simulated seconds per compiled call (results do not depend on it).
    should_stop : callable, optional
        Polled between chunks of simulated time; True cancels
        (:class:`~sim_core.simulate.SimulationStopped`).

    Returns
    -------
    list of dict
        :func:`draw_metrics` of each draw, in draw order.

    Raises
    ------
    ParameterError
        As :func:`expand_formation`.
    """
    nominal = nominal_scenarios(spec)
    draws = expand_formation(spec, start, stop, nominal)
    if not draws:
        return []
    designs = [build_controller(s) for s in nominal]
    flat = [member for members in draws for member in members]
    batch = simulate_batch(flat, record_every=member_record_every(nominal[0]), controllers=designs * len(draws),
                           chunk_s=chunk_s, should_stop=should_stop)
    count = len(nominal)
    out = []
    for k, members in enumerate(draws):
        runs = [batch[k * count + m] for m in range(count)]
        metrics = formation_metrics(spec.formation, members, runs)
        out.append(draw_metrics(start + k, metrics, members, runs))
    return out


def summarize_formation_draws(records: Sequence[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Statistics over the draws of a formation Monte Carlo.

    Parameters
    ----------
    records : sequence of dict
        :func:`draw_metrics` of every draw.

    Returns
    -------
    dict
        :func:`sim_core.uncertainty.summarize` of the records with the verdicts counted:
        ``faithful`` ``{"fraction_true", "count"}`` (the share of faithful draws),
        ``formation_verdict``, ``members.<m>.verdict`` and ``pairs.<i-j>.verdict``
        ``{"counts": {label: draws}, "count"}``, and the distribution of every number
        (``closest_approach_m``, ``min_lab_separation_m``, ``max_range_error_percent``, each
        pair's and each drawn factor: mean, std, min, max, p5 … p95, count).
    """
    labels = set(FORMATION_LABELS)
    for record in records:
        labels.update(f"members.{m}.verdict" for m in record.get("members", {}))
        labels.update(f"pairs.{p}.verdict" for p in record.get("pairs", {}))
    body = [{k: v for k, v in r.items() if k not in ("draw", "reasons")} for r in records]
    return summarize(body, counted=frozenset(labels))


def run_formation_batch(spec: FormationBatchSpec, chunk_size: int = 16,
                        progress: Callable[[int, int], None] | None = None) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Run a whole formation Monte Carlo in this process, chunk by chunk (:func:`run_formation_chunk`).

    Parameters
    ----------
    spec : FormationBatchSpec
        The Monte Carlo.
    chunk_size : int
        Draws per compiled batch (each draw flies every member).
    progress : callable, optional
        Called as ``progress(done, total)`` (draws) after each chunk.

    Returns
    -------
    records : list of dict
        :func:`draw_metrics` per draw, in draw order.
    summary : dict
        :func:`summarize_formation_draws` of ``records``.
    """
    records: list[dict[str, Any]] = []
    for start in range(0, spec.size, chunk_size):
        records.extend(run_formation_chunk(spec, start, min(start + chunk_size, spec.size)))
        if progress is not None:
            progress(len(records), spec.size)
    return records, summarize_formation_draws(records)
