"""The tuning search: optuna's ask/tell over a controller's search space, one batch per generation.

:func:`prepare` checks a :class:`TuningSpec` and builds what every evaluation needs (the untuned
design, the search space, the Monte Carlo members); :func:`evaluate_designs` flies a list of designs
over the members as ONE call of :func:`sim_core.simulate.simulate_batch` (designs × members, one
controller per design); :func:`tune` runs the search: per generation it asks optuna for
``population`` candidates, flies them together, and tells optuna their objectives and constraint
violations. The first generation also flies the untuned design (``default`` of the result); its
parameters are the first trial whenever they lie in the ranges, and the rest of the first
generation are seeded perturbations of it (:func:`warm_start`), so the search starts from it.

Samplers (all seeded, so the same spec gives the same trials and front): ``nsga2`` (NSGA-II) and
``tpe`` (multi-objective TPE) minimise every objective with the constraints; ``cmaes`` minimises
one scalar, the weighted sum of the objectives each divided by the untuned design's value, with a
penalty for infeasible candidates; ``auto`` is ``cmaes`` for one objective, else ``nsga2``.
"""
from __future__ import annotations

import contextlib
import dataclasses
import functools
import math
import time
from collections.abc import Callable, Sequence
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from sim_core.controllers import registry
from sim_core.errors import ParameterError, ParameterErrors
from sim_core.metrics import accumulator_metrics
from sim_core.scenario import MAX_PLANT_SCALE, Scenario
from sim_core.simulate import build_controller, simulate_batch
from sim_core.tuning.objectives import (OBJECTIVES, REPORTED, CandidateEvaluation, Constraints, check_objectives,
                                        check_statistic, evaluate_members, failed, is_satellite, max_tilt_deg,
                                        pareto_indices)
from sim_core.tuning.space import ResolvedParameter, resolve_space, settings_data
from sim_core.uncertainty import BatchSpec, Distribution, MonteCarloSpec, expand, member_record_every

INFEASIBLE_VALUE = 1e12  # objective told to a multi-objective sampler for a design that could not fly
PENALTY = 1e6            # scalarised value added per unit of constraint violation (cmaes)
DEFAULT_RUNS = 8
DEFAULT_MASS_STD = 0.05


class ParameterRange(BaseModel):
    """A user's range for one parameter, or a fixed value."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    low: float | None = Field(None, description="Lower bound (the parameter's unit).")
    high: float | None = Field(None, description="Upper bound.")
    fixed: float | None = Field(None, description="Hold the parameter at this value (not searched).")


class TuningSpec(BaseModel):
    """What to tune, against what, and how hard to search."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    scenario: Scenario
    controller: str | None = Field(None, description="Controller type to tune; default: the scenario's.")
    objectives: list[str] = Field(["rms_error", "excess_energy"], max_length=len(OBJECTIVES),
                                  description=f"Minimised objectives: {list(OBJECTIVES)}.")
    statistic: str = Field("mean", description="Reduction over the Monte Carlo members: mean, max or pNN.")
    trials: int = Field(64, ge=1, le=20_000, description="Candidate designs to fly (the untuned one not counted).")
    population: int | None = Field(None, ge=2, le=1024, description="Candidates per generation (one batch); "
                                                                     "default min(trials, 16).")
    monte_carlo: MonteCarloSpec | None = Field(
        None, description=f"Plants every candidate flies; default {DEFAULT_RUNS} plants with the scenario's mass "
                          f"scale ± {100 * DEFAULT_MASS_STD:g} % (normal; a satellite reference also draws the "
                          f"satellite's mass and thrust scale), seeded by `seed`.")
    seed: int = Field(0, ge=0, lt=2**32, description="Seed of the sampler (and of the default Monte Carlo).")
    sampler: Literal["auto", "nsga2", "tpe", "cmaes"] = "auto"
    weights: list[float] | None = Field(None, description="cmaes: weight per objective of the scalarised sum.")
    search: list[str] | None = Field(None, description="Parameters to search (others fixed); default all.")
    parameters: dict[str, ParameterRange] = Field(default_factory=dict, description="Ranges or fixed values by name.")
    warm_start: float = Field(0.3, ge=0, le=3, description="First generation: the untuned design and perturbations "
                                                          "of it with this log-normal spread (0: the sampler's own).")
    max_tilt_deg: float | None = Field(None, gt=0, lt=180, description="Constraint on the flown tilt (deg); default "
                                                                         "the untuned design's tilt_max_deg + 10.")
    max_error: float | None = Field(None, gt=0, description="Constraint on the largest error (m, or % for a "
                                                               "satellite reference); default none.")

    @property
    def population_size(self) -> int:
        """Candidates per generation: ``population`` (default 16), at most ``trials``."""
        return min(self.trials, self.population or 16)


TILT_MARGIN_DEG = 10.0  # default tilt constraint above the controller's own tilt limit (transients overshoot it)


@dataclasses.dataclass
class TuningProblem:
    """A checked spec and what evaluations share (built by :func:`prepare`)."""

    spec: TuningSpec
    controller: str
    default_settings: BaseModel
    space: list[ResolvedParameter]
    monte_carlo: MonteCarloSpec
    members: list[Scenario]
    record_every: int
    objectives: tuple[str, ...]
    constraints: Constraints

    @property
    def free(self) -> list[ResolvedParameter]:
        """The searched parameters: those of :attr:`space` not held at a fixed value."""
        return [r for r in self.space if r.fixed is None]

    def settings_for(self, values: dict[str, float]) -> BaseModel:
        """Complete settings of the design with the searched parameters at ``values``.

        Parameters
        ----------
        values : dict of str to float
            Searched parameter values by name, in each parameter's unit; the others keep the untuned
            design's (or their fixed) values.

        Returns
        -------
        pydantic.BaseModel
            The controller's validated settings (:func:`sim_core.controllers.registry.resolve`).

        Raises
        ------
        ParameterError
            If the settings refuse the combination (the search then flies no design for it).
        """
        data = settings_data(self.default_settings.model_dump(), self.space, values)
        return registry.resolve(data)

    def default_values(self) -> dict[str, float]:
        """The untuned design's value of every parameter of the space.

        Returns
        -------
        dict of str to float
            ``{name: default}``, in each parameter's unit.
        """
        return {r.name: r.default for r in self.space}

    def unit(self, objective: str) -> str:
        """Unit of an objective for this problem's reference.

        Parameters
        ----------
        objective : str
            A key of :data:`~sim_core.tuning.objectives.OBJECTIVES`.

        Returns
        -------
        str
            The satellite unit (``%`` for the errors) for a satellite reference, else the plain one.
        """
        o = OBJECTIVES[objective]
        return o.satellite_unit if is_satellite(self.spec.scenario) else o.unit


def default_monte_carlo(scenario: Scenario, seed: int) -> MonteCarloSpec:
    """The Monte Carlo every candidate flies when the spec gives none.

    :data:`DEFAULT_RUNS` plants around the scenario's own mass scale (± 5 %, normal, truncated
    to [0.5, 1.5] of it, the upper end at most the schema's largest plant scale
    :data:`~sim_core.scenario.MAX_PLANT_SCALE`, so every drawn plant is one a scenario accepts);
    for a satellite reference also the flown satellite's mass and thrust (± 5 %) around its
    design (docs/DESIGN.md §13).

    Parameters
    ----------
    scenario : Scenario
        The scenario being tuned.
    seed : int
        Seed of the draws.

    Returns
    -------
    MonteCarloSpec
        The default Monte Carlo.
    """
    mass = scenario.plant.mass_scale
    spread = Distribution(mean=1.0, std=DEFAULT_MASS_STD, low=0.5, high=1.5)
    satellite = {"satellite_mass_scale": spread, "satellite_thrust_scale": spread} if is_satellite(scenario) else {}
    # low <= mass <= high and low < high within (0, MAX_PLANT_SCALE] for every valid mass scale, even
    # a subnormal one (whose half rounds to 0 and whose 1.5 times may round onto it).
    low = max(0.5 * mass, math.ulp(0.0))
    high = min(max(1.5 * mass, math.nextafter(mass, math.inf)), MAX_PLANT_SCALE)
    return MonteCarloSpec(runs=DEFAULT_RUNS, seed=seed,
                          mass_scale=Distribution(mean=mass, std=DEFAULT_MASS_STD * mass, low=low, high=high),
                          **satellite)


def untuned_settings(scenario: Scenario, controller: str) -> BaseModel:
    """The design the search starts from.

    The scenario's controller when it is of that type, else the registry's defaults (for a
    satellite reference with the emulation's tilt limit and feed-forward).

    Parameters
    ----------
    scenario : Scenario
        The scenario being tuned.
    controller : str
        Controller type to tune (a registry name).

    Returns
    -------
    pydantic.BaseModel
        The controller's settings.
    """
    if scenario.controller.type == controller:
        return scenario.controller
    settings = registry.resolve(controller)
    if is_satellite(scenario):
        settings = registry.emulation_settings(settings, scenario.reference.lab.emulation_tilt_limit_deg)
    return settings


def prepare(spec: TuningSpec) -> TuningProblem:
    """Check a spec and build its problem.

    Parameters
    ----------
    spec : TuningSpec
        What to tune.

    Returns
    -------
    TuningProblem
        The controller, untuned design, resolved search space, Monte Carlo and its member
        scenarios, recording interval, objectives and constraints (the tilt constraint defaults to
        the untuned design's ``tilt_max_deg`` + :data:`TILT_MARGIN_DEG`).

    Raises
    ------
    ParameterError or ParameterErrors
        Naming the field: ``controller`` (unknown or not tunable), ``objectives[i]``, ``statistic``,
        ``weights``, ``search[i]``, ``parameters.<name>[.low|.high|.fixed]`` (a parameter the
        controller does not have, low > high, a value the settings refuse, nothing left to
        search), ``monte_carlo`` (an impossible drawn plant), or the scenario's own fields.
    """
    errors: list[ParameterError] = []
    name = spec.controller or spec.scenario.controller.type
    objectives: tuple[str, ...] = ()
    try:
        objectives = check_objectives(spec.objectives)
    except ParameterError as exc:
        errors.append(exc)
    try:
        check_statistic(spec.statistic)
    except ParameterError as exc:
        errors.append(exc)
    if spec.weights is not None and (len(spec.weights) != len(spec.objectives) or any(w < 0 for w in spec.weights)):
        errors.append(ParameterError("weights", f"give one non-negative weight per objective ({len(spec.objectives)})"))
    if name not in registry.REGISTRY:
        raise ParameterErrors(errors + [ParameterError("controller", f"unknown controller type {name!r}; known: "
                                                                     f"{list(registry.KNOWN_TYPES)}")])
    declared = registry.search_space(name)
    if not declared:
        tunable = [t for t in registry.KNOWN_TYPES if registry.search_space(t)]
        raise ParameterErrors(errors + [ParameterError("controller", f"{name!r} cannot be tuned; tunable: {tunable}")])
    scenario = spec.scenario
    default = untuned_settings(scenario, name)
    nominal = scenario.nominal_vehicle
    space: list[ResolvedParameter] = []
    try:
        space = resolve_space(declared, default, nominal, spec.parameters, spec.search, name)
    except ParameterErrors as exc:
        errors.extend(exc.items)
    except ParameterError as exc:
        errors.append(exc)
    if errors:
        raise errors[0] if len(errors) == 1 else ParameterErrors(errors)
    monte_carlo = spec.monte_carlo or default_monte_carlo(scenario, spec.seed)
    members = expand(BatchSpec(scenario=scenario, monte_carlo=monte_carlo))
    record_every = member_record_every(scenario)
    tilt = spec.max_tilt_deg
    if tilt is None and hasattr(default, "tilt_max_deg"):
        tilt = default.tilt_max_deg + TILT_MARGIN_DEG
    return TuningProblem(spec, name, default, space, monte_carlo, members, record_every, objectives,
                         Constraints(tilt, spec.max_error))


@functools.lru_cache(maxsize=4)
def prepare_json(spec_json: str) -> TuningProblem:
    """:func:`prepare` of a spec given as JSON, cached (a worker evaluates many generations of one spec)."""
    return prepare(TuningSpec.model_validate_json(spec_json))


@functools.lru_cache(maxsize=1)
def _blas_controller():
    """threadpoolctl's view of the loaded BLAS libraries, found once: finding them walks every loaded
    library (0.15 s a generation, 2 % of a search, when it was done per generation)."""
    try:
        from threadpoolctl import ThreadpoolController
    except ImportError:  # optional speed-up only
        return None
    import scipy.linalg  # noqa: F401 (loads the BLAS the Riccati solves use, so that the controller sees it)

    return ThreadpoolController()


def _single_threaded_blas():
    """BLAS on one thread while designs are solved: the Riccati solves are 24 × 24, and several BLAS
    threads on a busy machine make them ten times slower."""
    controller = _blas_controller()
    if controller is None:
        return contextlib.nullcontext()
    return controller.limit(limits=1, user_api="blas")


@dataclasses.dataclass
class GenerationTiming:
    """Where one evaluation spent its time (s)."""

    design_s: float = 0.0
    simulator_s: float = 0.0
    metrics_s: float = 0.0

    def add(self, other: GenerationTiming) -> None:
        """Add another evaluation's times to these, in place.

        Parameters
        ----------
        other : GenerationTiming
            The times to add.
        """
        self.design_s += other.design_s
        self.simulator_s += other.simulator_s
        self.metrics_s += other.metrics_s


def evaluate_designs(problem: TuningProblem, designs: Sequence[BaseModel | None]) -> tuple[list[CandidateEvaluation], GenerationTiming]:
    """Fly every design over the Monte Carlo members in one :func:`simulate_batch` call.

    Parameters
    ----------
    problem : TuningProblem
        The prepared problem (its Monte Carlo members, statistic and constraints).
    designs : sequence of pydantic.BaseModel or None
        Controller settings per design; None for a design whose settings were refused.

    Returns
    -------
    evaluations : list of CandidateEvaluation
        One per design, in order; a design that cannot be built is infeasible with its reason.
    timing : GenerationTiming
        Time spent designing, simulating and computing metrics, s.
    """
    timing = GenerationTiming()
    t0 = time.perf_counter()
    evaluations: list[CandidateEvaluation | None] = [None] * len(designs)
    flown: list[int] = []
    scenarios: list[Scenario] = []
    controllers = []
    base = problem.spec.scenario
    with _single_threaded_blas():
        for i, settings in enumerate(designs):
            if settings is None:
                evaluations[i] = failed("settings refused", problem.constraints)
                continue
            try:
                controller = build_controller(base.model_copy(update={"controller": settings}))
            except ParameterError as exc:
                evaluations[i] = failed(f"design refused: {exc.field}: {exc.message}", problem.constraints)
                continue
            flown.append(i)
            scenarios.extend(problem.members)
            controllers.extend([controller] * len(problem.members))
    timing.design_s = time.perf_counter() - t0
    if flown:
        batch = simulate_batch(scenarios, record_every=problem.record_every, controllers=controllers)
        timing.simulator_s = batch.wall_time_s
        t1 = time.perf_counter()
        # The objectives read only the accumulator metrics, except a satellite reference's map-back.
        metrics = batch.metrics if is_satellite(base) else accumulator_metrics(batch)
        tilt = max_tilt_deg(batch.records)
        m = len(problem.members)
        for k, i in enumerate(flown):
            part = slice(k * m, (k + 1) * m)
            evaluations[i] = evaluate_members(metrics[part], scenarios[part], tilt[part], problem.spec.statistic,
                                              problem.constraints)
        timing.metrics_s = time.perf_counter() - t1
    return [e for e in evaluations if e is not None], timing


Evaluator = Callable[[TuningProblem, Sequence[BaseModel | None]], tuple[list[CandidateEvaluation], GenerationTiming]]


def _sampler(problem: TuningProblem):
    import optuna

    spec = problem.spec
    kind = spec.sampler
    if kind == "auto":
        kind = "cmaes" if len(problem.objectives) == 1 else "nsga2"

    if kind == "nsga2":
        return kind, optuna.samplers.NSGAIISampler(population_size=spec.population_size, seed=spec.seed)
    if kind == "tpe":
        return kind, optuna.samplers.TPESampler(seed=spec.seed, multivariate=True,
                                                n_startup_trials=min(spec.population_size, 10))
    return kind, optuna.samplers.CmaEsSampler(seed=spec.seed, popsize=spec.population_size,
                                              n_startup_trials=0, warn_independent_sampling=False)


def _scalar(problem: TuningProblem, evaluation: CandidateEvaluation, default: CandidateEvaluation) -> float:
    weights = problem.spec.weights or [1.0] * len(problem.objectives)
    if evaluation.error is not None or not all(math.isfinite(evaluation.objectives[o]) for o in problem.objectives):
        return PENALTY * 10.0
    total = 0.0
    for w, name in zip(weights, problem.objectives):
        scale = abs(default.objectives[name]) if math.isfinite(default.objectives[name]) else 1.0
        total += w * evaluation.objectives[name] / max(scale, 1e-12)
    return total + PENALTY * sum(max(0.0, v) for v in evaluation.violations.values())


def _values(problem: TuningProblem, evaluation: CandidateEvaluation) -> list[float]:
    out = []
    for name in problem.objectives:
        v = evaluation.objectives[name]
        out.append(v if math.isfinite(v) else INFEASIBLE_VALUE)
    return out


def _point(problem: TuningProblem, number: int, values: dict[str, float], settings: BaseModel | None,
           evaluation: CandidateEvaluation, generation: int) -> dict[str, Any]:
    return {"trial": number, "generation": generation, "parameters": values,
            "settings": settings.model_dump(mode="json") if settings is not None else None, **evaluation.to_dict()}


def _dominates(a: dict[str, float], b: dict[str, float], names: Sequence[str]) -> bool:
    return all(a[n] < b[n] for n in names)


def tune(spec: TuningSpec, evaluate: Evaluator = evaluate_designs,
         on_generation: Callable[[int, list[dict[str, Any]]], None] | None = None,
         should_stop: Callable[[], bool] | None = None) -> dict[str, Any]:
    """Run the search.

    Parameters
    ----------
    spec : TuningSpec
        What to tune (checked by :func:`prepare`).
    evaluate : callable, optional
        ``evaluate(problem, designs) -> (evaluations, timing)``; by default in this process
        (:func:`evaluate_designs`); the server passes one that runs on its executor.
    on_generation : callable, optional
        ``on_generation(first_trial_number, trial_records)`` after each generation.
    should_stop : callable, optional
        Asked between generations; True stops the search with :class:`TuningStopped`.

    Returns
    -------
    dict
        JSON-ready result: ``pareto`` (points with ``settings``, ``parameters``, ``objectives``,
        ``spread``, ``dominates_default``, ``improvement_percent``), ``default`` (the untuned
        design on the same Monte Carlo), ``trials``, and the run's ``objectives``,
        ``search_space``, ``monte_carlo``, ``sampler``, ``timing``.

    Raises
    ------
    ParameterError
        See :func:`prepare`.
    TuningStopped
        ``should_stop`` said stop.
    """
    import optuna

    started = time.perf_counter()
    problem = prepare(spec)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    sampler_name, sampler = _sampler(problem)
    scalar = sampler_name == "cmaes"
    study = optuna.create_study(directions=["minimize"] * (1 if scalar else len(problem.objectives)), sampler=sampler)
    free = problem.free
    for params in warm_start(problem):
        study.enqueue_trial(params)
    timing = GenerationTiming()
    records: list[dict[str, Any]] = []
    default_eval: CandidateEvaluation | None = None
    generation = 0
    population = spec.population_size
    while len(records) < spec.trials:
        if should_stop is not None and should_stop():
            raise TuningStopped(f"stopped after {len(records)} of {spec.trials} trials")
        n = min(population, spec.trials - len(records))
        trials = [study.ask() for _ in range(n)]
        values_list: list[dict[str, float]] = []
        designs: list[BaseModel | None] = []
        for trial in trials:
            values = {r.name: trial.suggest_float(r.name, r.low, r.high, log=r.parameter.log) for r in free}
            values_list.append({**{r.name: r.fixed for r in problem.space if r.fixed is not None}, **values})
            try:
                designs.append(problem.settings_for(values))
            except ParameterError:
                designs.append(None)
        if default_eval is None:
            designs.append(problem.default_settings)
        evaluations, part = evaluate(problem, designs)
        timing.add(part)
        if default_eval is None:
            default_eval = evaluations.pop()
        new: list[dict[str, Any]] = []
        for trial, values, settings, evaluation in zip(trials, values_list, designs, evaluations):
            if scalar:
                study.tell(trial, _scalar(problem, evaluation, default_eval))
            else:
                trial.set_constraint("design", 1.0 if evaluation.error else 0.0)
                for key, v in evaluation.violations.items():
                    trial.set_constraint(key, v if math.isfinite(v) else 1.0)
                study.tell(trial, _values(problem, evaluation))
            new.append(_point(problem, trial.number, values, settings, evaluation, generation))
        records.extend(new)
        if on_generation is not None:
            on_generation(new[0]["trial"], new)
        generation += 1
    return assemble_result(problem, records, default_eval, sampler_name, timing, time.perf_counter() - started)


def warm_start(problem: TuningProblem) -> list[dict[str, float]]:
    """The first generation's candidates, seeded from the untuned design.

    The untuned design (when inside the ranges) and, unless ``warm_start`` is 0, perturbations
    of it: each searched parameter times ``exp(N(0, warm_start²))`` on log scales, plus
    ``N(0, (warm_start × range)²)`` on linear ones, clipped to its range (the centre is the
    untuned value clipped to the range). The designs worth having are usually near the untuned
    one: the samplers' own first generation is uniform over the whole space, where most
    candidates are much worse than the default.

    Parameters
    ----------
    problem : TuningProblem
        The prepared problem (its spec's ``seed``, ``warm_start``, population and trials).

    Returns
    -------
    list of dict of str to float
        Up to ``min(population, trials)`` parameter points, searched parameters only, to enqueue
        as the first trials.
    """
    free = problem.free
    spec = problem.spec
    out: list[dict[str, float]] = []
    if all(r.low <= r.default <= r.high for r in free):
        out.append({r.name: r.default for r in free})
    if spec.warm_start <= 0:
        return out
    rng = np.random.default_rng([spec.seed, 15])
    centre = {r.name: min(max(r.default, r.low), r.high) for r in free}
    while len(out) < min(spec.population_size, spec.trials):
        point = {}
        for r in free:
            step = rng.normal(0.0, spec.warm_start)
            if r.parameter.log:
                value = centre[r.name] * math.exp(step)
            else:
                value = centre[r.name] + step * (r.high - r.low)
            point[r.name] = float(min(max(value, r.low), r.high))
        out.append(point)
    return out


class TuningStopped(RuntimeError):
    """``tune(..., should_stop=)`` said stop between two generations."""


def assemble_result(problem: TuningProblem, records: list[dict[str, Any]], default_eval: CandidateEvaluation,
                    sampler_name: str, timing: GenerationTiming, wall_s: float) -> dict[str, Any]:
    """The JSON-ready result of a finished search (see :func:`tune`).

    The front is the Pareto set of the feasible trials on the chosen objectives, sorted by them;
    each point gets ``improvement_percent`` per reported objective against the untuned design
    (None where that is not finite or zero) and ``dominates_default`` (the default is feasible
    and the point is strictly better in *every* chosen objective).

    Parameters
    ----------
    problem : TuningProblem
        The prepared problem.
    records : list of dict
        Every trial's record (parameters, settings, evaluation), in trial order.
    default_eval : CandidateEvaluation
        The untuned design on the same Monte Carlo.
    sampler_name : str
        The sampler used (``auto`` resolved).
    timing : GenerationTiming
        Summed evaluation times, s.
    wall_s : float
        Wall time of the whole search, s.

    Returns
    -------
    dict
        ``controller``, ``scenario``, ``objectives``, ``reported``, ``statistic``, ``constraints``,
        ``search_space``, ``monte_carlo``, ``sampler``, ``seed``, ``population``, ``default``,
        ``pareto``, ``trials`` and ``timing``, with non-finite floats as None (:func:`json_safe`).
    """
    names = problem.objectives
    feasible = [r for r in records if r["feasible"]]
    front = [feasible[i] for i in pareto_indices(np.array([[r["objectives"][n] for n in names] for r in feasible]))] \
        if feasible else []
    front.sort(key=lambda r: tuple(r["objectives"][n] for n in names))
    default = {"settings": problem.default_settings.model_dump(mode="json"), "parameters": problem.default_values(),
               **default_eval.to_dict()}
    pareto = []
    for r in front:
        improvement = {}
        for n in REPORTED:
            d = default_eval.objectives[n]
            improvement[n] = (100.0 * (d - r["objectives"][n]) / abs(d)) if math.isfinite(d) and d != 0 else None
        pareto.append({**r, "dominates_default": default_eval.feasible and _dominates(r["objectives"],
                                                                                      default_eval.objectives, names),
                       "improvement_percent": improvement})
    simulated = timing.simulator_s
    return json_safe({
        "controller": problem.controller,
        "scenario": problem.spec.scenario.model_dump(mode="json", exclude_none=True),
        "objectives": [{"name": n, "unit": problem.unit(n), "description": OBJECTIVES[n].description} for n in names],
        "reported": [{"name": n, "unit": problem.unit(n)} for n in REPORTED],
        "statistic": problem.spec.statistic,
        "constraints": dataclasses.asdict(problem.constraints),
        "search_space": [r.describe() for r in problem.space],
        "monte_carlo": problem.monte_carlo.model_dump(mode="json"),
        "sampler": sampler_name,
        "seed": problem.spec.seed,
        "population": problem.spec.population_size,
        "default": default,
        "pareto": pareto,
        "trials": records,
        "timing": {"wall_s": wall_s, "simulator_s": simulated, "design_s": timing.design_s,
                   "metrics_s": timing.metrics_s, "simulator_share": simulated / wall_s if wall_s > 0 else None,
                   "trials_per_s": len(records) / wall_s if wall_s > 0 else None},
    })


def json_safe(obj: Any) -> Any:
    """``obj`` with every non-finite float replaced by None (JSON has no NaN), tuples as lists.

    Parameters
    ----------
    obj : Any
        Nested dicts, lists, tuples, floats, numpy scalars and other values.

    Returns
    -------
    Any
        The same structure, rebuilt (dicts and lists are new; numpy scalars become Python ones).
    """
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.generic):
        return json_safe(obj.item())
    return obj


def pick(result: dict[str, Any], index: int | str) -> dict[str, Any]:
    """A point of a result's front: by position (``0``, ``-1``), or ``"knee"``.

    The knee is the point closest to the ideal after scaling each chosen objective to [0, 1]
    over the front.

    Parameters
    ----------
    result : dict
        A result of :func:`tune`.
    index : int or str
        Position in the front (negative counts from the end; a numeric string works too), or
        ``"knee"``.

    Returns
    -------
    dict
        The front point (``settings``, ``parameters``, ``objectives``, …).

    Raises
    ------
    ParameterError
        ``pick`` out of range, or an empty front.
    """
    front = result["pareto"]
    if not front:
        raise ParameterError("pick", "the front is empty: no feasible design was found")
    if index == "knee":
        names = [o["name"] for o in result["objectives"]]
        points = np.array([[p["objectives"][n] for n in names] for p in front])
        span = np.ptp(points, axis=0)
        scaled = (points - points.min(axis=0)) / np.where(span > 0, span, 1.0)
        return front[int(np.argmin(np.linalg.norm(scaled, axis=1)))]
    try:
        return front[int(index)]
    except (ValueError, IndexError):
        raise ParameterError("pick", f"the front has {len(front)} points (0..{len(front) - 1}, or 'knee'); "
                                     f"got {index!r}") from None


def scenario_with(result: dict[str, Any], point: dict[str, Any]) -> dict[str, Any]:
    """The result's scenario (JSON) with ``point``'s settings as its controller.

    Parameters
    ----------
    result : dict
        A result of :func:`tune`.
    point : dict
        A point of it (e.g. from :func:`pick`).

    Returns
    -------
    dict
        Scenario JSON ready for :class:`~sim_core.scenario.Scenario` validation.
    """
    return {**result["scenario"], "controller": point["settings"]}
