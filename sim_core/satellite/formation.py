"""Formation emulation (docs/DESIGN.md §13.6): several satellites, one quadrotor each, one lab, one similarity map.

A formation is N ≥ 2 ordinary single-satellite emulations that share **one** similarity map (one
λ_L, one λ_T, one placement: the LVLH origin, the reference orbit's point, goes to one lab point)
and are flown as **one** batch. Each member is a plain single-satellite
:class:`~sim_core.satellite.request.MappingRequest` whose ``lab`` carries the shared map
(``length_scale``, ``time_scale``, ``anchor: "target"``, ``hover_centre_m`` = the lab point of the
LVLH origin, ``formation_size_m``), so the single-satellite machinery (mapping, emulation scenario,
in-the-loop law, twin, judge) runs unchanged per member; a single-satellite request never reaches
this module's placement (``member_requests`` answers ``[request]``).

The shared map
    λ_T is the flight-time budget over the (common) maneuver duration, or the lab's ``time_scale``.
    λ_L is ``fill_fraction`` × the largest scale that fits the box around every member's plan, every
    member's twin track (in the loop) and the origin into the volume, or the lab's ``length_scale``;
    the box's centre (anchor ``maneuver_centre``) or the origin (anchor ``target``) goes to the hover
    centre.

The formation's size
    The diagonal of the box around every member's plan and the origin (orbit m). A member's errors
    are quoted against it (a target that holds still has no size of its own), and so are the pairs'.

Separation
    Two quadrotors are apart when ``sqrt(dx² + dy² + (dz/r)²) ≥ lab.min_separation_m`` in the lab
    (``r = lab.downwash_ratio``: a quadrotor's downwash reaches farther below it than beside it, as
    Crazyswarm's collision ellipsoid). Lab separations scale with λ_L, so a formation whose planned
    flights (plans and twins) come too close is placed apart by raising λ_L up to
    :data:`PLACEMENT_FILL_LIMIT` of the largest scale that fits the volume; when that does not
    suffice (or λ_L is fixed by the lab) the mapping is refused with a ``min_separation`` reason that
    names the pair, the lab time and the distance.

Verdict
    ``formation_verdict`` is ``faithful`` when every member is faithful, every pair's range mapped
    back to orbit stays within ``lab.fidelity_tolerance_percent`` of its planned maximum range of the
    twins' range, and no flown separation breaks the limit; ``failed`` when a member's flight stopped
    or its satellite misses its maneuver (member verdict ``infeasible``); else ``degraded``.
"""
from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Sequence
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ValidationError

import sim_core.simulate as simulation
from sim_core.errors import ParameterError, field_path, validation_errors
from sim_core.satellite.emulation import emulation_scenario
from sim_core.satellite.judge import brief_mapping, fly_satellite_twin
from sim_core.satellite.mapping import OUTPUT_SAMPLES, MappingResult, Reason, map_emulation
from sim_core.satellite.request import MappingRequest
from sim_core.satellite.similarity import (TWIN_CONTROL_PERIOD_S, SimilarityMap, _geometry, planned_twin_track_m,
                                           satellite_samples, similarity_map)
from sim_core.satellite.specification import LabSpec, SatelliteSpec
from sim_core.satellite.vehicle_loop import VehicleResponse
from sim_core.scenario import Scenario
from sim_core.simulate import BatchResult, RunResult
from sim_core.vehicle import VehicleParameters

Array = NDArray[np.float64]
__all__ = ["PLACEMENT_FILL_LIMIT", "SEPARATION_PER_ARM_LENGTH", "default_min_separation_m", "separation_m",
           "FormationPlan", "plan_formation", "formation_map", "member_requests", "map_formation",
           "FormationMappingResult", "PlannedPair", "formation_scenarios", "member_seed", "fly_formation", "FormationRun", "formation_metrics", "formation_series",
           "pair_range_series", "formation_size_m"]
PLACEMENT_FILL_LIMIT = 0.99
"""Largest share of the volume-filling λ_L that placing a formation apart may raise λ_L to."""
SEPARATION_PER_ARM_LENGTH = 3.0
"""Default ``lab.min_separation_m`` per arm length of the largest quadrotor: two rotor-tip radii of
about 1.5 arm lengths each (arm plus a rotor of half an arm), so two such quadrotors' rotor discs
just do not touch (Crazyflie: 0.14 m, near Crazyswarm's 0.12 m; OS4: 0.69 m)."""
_REL = 1e-9


# --- geometry ---------------------------------------------------------------------------------

def default_min_separation_m(vehicles: Sequence[VehicleParameters]) -> float:
    """The default ``lab.min_separation_m``: :data:`SEPARATION_PER_ARM_LENGTH` × the largest arm length (lab m).

    Parameters
    ----------
    vehicles : sequence of VehicleParameters
        The members' quadrotors (their models).

    Returns
    -------
    float
    """
    return SEPARATION_PER_ARM_LENGTH * max(float(v.arm_length_m) for v in vehicles)


def separation_m(delta_lab_m: Array, downwash_ratio: float) -> Array:
    """Distance in the separation ellipsoid's metric, ``sqrt(dx² + dy² + (dz/r)²)``.

    Parameters
    ----------
    delta_lab_m : ndarray, shape (..., 3)
        Lab-frame (z up) differences of two positions (m).
    downwash_ratio : float
        ``r``: vertical over horizontal semi-axis of the ellipsoid.

    Returns
    -------
    ndarray, shape (...)
        The metric (m); equal to the plain distance for a horizontal offset, the vertical offset
        over ``r`` for a vertical one.
    """
    d = np.asarray(delta_lab_m, dtype=float)
    with np.errstate(over="ignore", invalid="ignore"):  # a diverged track is infinitely far (or NaN), quietly
        return np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2 + (d[..., 2] / downwash_ratio) ** 2)


def formation_size_m(satellites: Sequence[SatelliteSpec]) -> float:
    """Diagonal of the box around every member's maneuver and the LVLH origin (orbit m).

    Parameters
    ----------
    satellites : sequence of SatelliteSpec

    Returns
    -------
    float
    """
    points = np.vstack([satellite_samples(s)["position_m"] for s in satellites] + [np.zeros((1, 3))])
    return float(np.linalg.norm(points.max(axis=0) - points.min(axis=0)))


@dataclasses.dataclass(frozen=True)
class FormationPlan:
    """The shared map of a formation and what placing it found (:func:`plan_formation`).

    Building it flies every member's twin track (in the loop), so a caller that needs both the
    members' scenarios and the mapping builds it once and passes it to :func:`formation_scenarios`
    and :func:`map_formation` (``plan``). Read-only: one plan may serve several threads.
    """

    similarity: SimilarityMap
    size_m: float
    default_length_scale: float
    fit_length_scale: float
    required_length_scale: float
    placed: bool
    min_separation_m: float
    downwash_ratio: float
    time_orbit_s: Array                 # (F,) fine grid
    plans_m: Array                      # (N, F, 3) LVLH orbit m
    twins_m: Array | None               # (N, K + 1, 3) LVLH orbit m, twin grid
    twin_time_orbit_s: Array | None     # (K + 1,)
    member_labs: tuple[LabSpec, ...]
    reasons: tuple[Reason, ...]


def _pair_unit_separation(tracks_m: Array, lab_from_lvlh: Array, ratio: float, i: int, j: int) -> Array:
    """Ellipsoid metric of ``M (r_i − r_j)`` per sample at λ_L = 1 (lab m per orbit m)."""
    return separation_m((tracks_m[i] - tracks_m[j]) @ lab_from_lvlh.T, ratio)


def _fmt(x: float) -> str:
    return f"{x:.4g}"


def plan_formation(request: MappingRequest) -> FormationPlan:
    """The shared map, the members' labs and the separation placement of a formation request.

    Parameters
    ----------
    request : MappingRequest
        A formation (``satellites`` given).

    Returns
    -------
    FormationPlan
        What :func:`member_requests`, :func:`formation_scenarios` and :func:`map_formation` build
        from (each builds it itself unless given one).

    Raises
    ------
    ParameterError
        Every member holds the LVLH origin, the shared map places the origin outside the flight
        volume, or it gives the members an invalid lab.
    """
    sats = request.member_satellites()
    lab = request.lab.model_copy(update={"formation_size_m": None})
    vehicles = [v.build() for v in request.member_vehicles()]
    duration = sats[0].maneuver_duration_s
    time_scale = float(lab.time_scale if lab.time_scale is not None else lab.flight_time_budget_s / duration)
    fine = [satellite_samples(s) for s in sats]
    plans = np.stack([f["position_m"] for f in fine])
    size = formation_size_m(sats)
    if not size > 0.0:
        raise ParameterError("satellites", "every member holds the LVLH origin: the formation has no extent to map")
    sized_lab = lab.model_copy(update={"formation_size_m": size})
    twins = twin_t = None
    if lab.emulation_mode == "in_the_loop":
        twins = np.stack([planned_twin_track_m(s, sized_lab, request.satellite_controller) for s in sats])
        twin_t = np.arange(twins.shape[1]) * (TWIN_CONTROL_PERIOD_S / time_scale)
    geo = _geometry(plans.reshape(-1, 3), lab, None if twins is None else twins.reshape(-1, 3))
    fit = geo.fit_length_scale
    default = float(lab.length_scale if lab.length_scale is not None else lab.fill_fraction * fit)
    limit = float(lab.min_separation_m if lab.min_separation_m is not None else default_min_separation_m(vehicles))
    ratio = float(lab.downwash_ratio)
    m = lab.lab_from_lvlh
    # Per pair, the smallest separation at λ_L = 1 on the plans and (in the loop) on the twins.
    worst: dict[tuple[int, int], tuple[float, str, float]] = {}
    for i, j in itertools.combinations(range(len(sats)), 2):
        unit = _pair_unit_separation(plans, m, ratio, i, j)
        k = int(np.argmin(unit))
        entry = (float(unit[k]), "planned flights", float(fine[0]["time_s"][k]))
        if twins is not None:
            unit_twin = _pair_unit_separation(twins, m, ratio, i, j)
            kt = int(np.argmin(unit_twin))
            if unit_twin[kt] < entry[0]:
                entry = (float(unit_twin[kt]), "satellites' twins", float(twin_t[kt]))
        worst[(i, j)] = entry
    required = max((limit / w[0] if w[0] > 0 else math.inf) for w in worst.values()) if worst else 0.0
    length_scale, placed = default, False
    largest = PLACEMENT_FILL_LIMIT * fit if lab.length_scale is None else default
    if required > default * (1.0 + _REL) and lab.length_scale is None and required <= largest:
        length_scale, placed = required, True
    reasons = []
    for (i, j), (unit_min, what, t_orbit) in worst.items():
        lab_sep = length_scale * unit_min
        if lab_sep >= limit * (1.0 - _REL):
            continue
        need = limit / unit_min if unit_min > 0 else math.inf
        if lab.length_scale is not None:
            hint = (f"λ_L is fixed at {_fmt(length_scale)} by lab.length_scale; placing them apart needs λ_L ≥ {_fmt(need)}"
                    if math.isfinite(need) else "they coincide: no scale places them apart")
        else:
            hint = (f"placing them apart needs λ_L ≥ {_fmt(need)}, the flight volume allows λ_L ≤ {_fmt(largest)}"
                    if math.isfinite(need) else "they coincide: no scale places them apart")
        track = plans if what == "planned flights" else twins
        times = fine[0]["time_s"] if what == "planned flights" else twin_t
        k = int(np.argmin(np.abs(times - t_orbit)))
        orbit_range = float(np.linalg.norm(track[i, k] - track[j, k]))
        reasons.append(Reason(
            limit="min_separation", required=limit, available=lab_sep, unit="m",
            message=(f"min_separation: satellites[{i}] and satellites[{j}] ({what}) come within {_fmt(lab_sep)} m of each "
                     f"other in the lab (separation ellipsoid, downwash ratio {_fmt(ratio)}) at lab t = "
                     f"{_fmt(t_orbit * time_scale)} s (orbit t = {_fmt(t_orbit)} s, {_fmt(orbit_range)} m apart in orbit); "
                     f"lab.min_separation_m is {_fmt(limit)} m: {_fmt(100.0 * (1.0 - lab_sep / limit))} % short; {hint}")))
    sm = SimilarityMap(length_scale=float(length_scale), time_scale=time_scale, anchor_lvlh_m=geo.anchor,
                       centre_lab_m=lab.centre, lab_from_lvlh=m,
                       held_attitude_lab=m @ sats[0].rotation_body_to_lvlh())
    origin_lab = sm.position_to_lab(np.zeros(3))
    lo, hi = np.asarray(lab.volume_min_m), np.asarray(lab.volume_max_m)
    if np.any(origin_lab <= lo) or np.any(origin_lab >= hi):
        raise ParameterError("lab.length_scale" if lab.length_scale is not None else "lab.fill_fraction",
                             f"places the LVLH origin (every member's anchor) at {np.round(origin_lab, 4).tolist()} m, "
                             "on or outside the flight volume")
    base = request.lab.model_dump()
    try:
        member_lab = LabSpec.model_validate({
            **base, "length_scale": float(length_scale), "time_scale": time_scale, "anchor": "target",
            "hover_centre_m": tuple(float(c) for c in origin_lab), "formation_size_m": size, "min_separation_m": limit})
    except ValidationError as exc:  # a shared scale outside what a lab may hold (e.g. λ_T under 1e-6)
        detail = "; ".join(f"{field_path(e['loc'])}: {e['msg']}" for e in validation_errors(exc))
        raise ParameterError("lab", f"the formation's shared map gives its members an invalid lab ({detail})") from None
    return FormationPlan(sm, size, default, fit, required, placed, limit, ratio, fine[0]["time_s"], plans, twins,
                         twin_t, tuple(member_lab for _ in sats), tuple(reasons))


def formation_map(request: MappingRequest) -> SimilarityMap:
    """The formation's shared similarity map (for a single satellite: its own map).

    Parameters
    ----------
    request : MappingRequest

    Returns
    -------
    SimilarityMap
        One λ_L and λ_T and one placement for every member (``held_attitude_lab`` is
        ``satellites[0]``'s; each member's scenario holds its own).
    """
    if not request.is_formation:
        return similarity_map(request.satellite, request.lab, satellite_controller=request.satellite_controller)
    return plan_formation(request).similarity


def member_requests(request: MappingRequest, plan: FormationPlan | None = None) -> list[MappingRequest]:
    """One single-satellite request per member, with the shared map written into its lab.

    Each member's lab is the request's with ``length_scale`` and ``time_scale`` of the shared map,
    ``anchor: "target"``, ``hover_centre_m`` the lab point of the LVLH origin, ``formation_size_m``
    and ``min_separation_m`` set, so its own :func:`~sim_core.satellite.similarity.similarity_map`
    maps every LVLH point where the shared map does. Its vehicle and plant are the member's.

    Parameters
    ----------
    request : MappingRequest
    plan : FormationPlan, optional
        :func:`plan_formation` of ``request``, when the caller built it already (else built here).

    Returns
    -------
    list of MappingRequest
        ``[request]`` for a single satellite.
    """
    if not request.is_formation:
        return [request]
    return _member_requests(request, plan if plan is not None else plan_formation(request))


def _member_requests(request: MappingRequest, plan: FormationPlan) -> list[MappingRequest]:
    common = {"satellite_controller": request.satellite_controller, "disturbances": request.disturbances}
    return [MappingRequest(satellite=sat, lab=lab, vehicle=vehicle, plant=plant, **common)
            for sat, lab, vehicle, plant in zip(request.member_satellites(), plan.member_labs, request.member_vehicles(),
                                                request.member_plants())]


# --- the mapping result -----------------------------------------------------------------------

class PlannedPair(BaseModel):
    """Two members' planned relative motion: range in orbit, separation in the lab.

    ``time_s`` lab times of the output samples; ``range_m`` the planned range (orbit m) and
    ``lab_separation_m`` the planned lab separation (ellipsoid metric, m) there;
    ``min_lab_separation_m`` / ``min_lab_separation_at_s`` the smallest planned lab separation and
    its lab time on the fine grid; ``planned_closest_approach_m`` / ``planned_max_range_m`` the
    smallest and largest planned range (orbit m).
    """

    members: list[int]
    time_s: list[float]
    range_m: list[float]
    lab_separation_m: list[float]
    min_lab_separation_m: float
    min_lab_separation_at_s: float
    planned_closest_approach_m: float
    planned_max_range_m: float


class FormationMappingResult(BaseModel):
    """The mapping of a formation (JSON-ready through ``model_dump()``).

    ``reasons``: every member's reasons, their messages prefixed ``satellites[i]: ``, and the
    separation reasons (``limit: "min_separation"``). ``placement``: ``default_length_scale``
    (fill_fraction × the volume-filling scale, or the lab's), ``fit_length_scale`` (the largest
    scale that fits), ``required_length_scale`` (the smallest that keeps every pair apart),
    ``placed`` (λ_L was raised to it), ``origin_lab_m`` (the lab point of the LVLH origin) and
    ``size_m`` (the formation's size, orbit m).
    """

    feasible: bool
    length_scale: float
    time_scale: float
    reasons: list[Reason]
    members: list[MappingResult]
    pairs: list[PlannedPair]
    min_separation_m: float | None
    downwash_ratio: float
    placement: dict[str, Any]
    is_formation: Literal[True] = True


def _member_mapping(member: MappingRequest, samples: int, response: VehicleResponse | None) -> MappingResult:
    """One member's mapping; at 2 samples without a response the judge's (cached: after a flight its
    metrics computed the same mapping of every member)."""
    if samples == 2 and response is None:
        return brief_mapping(member.satellite, member.lab, member.vehicle, member.satellite_controller)
    return map_emulation(member.satellite, member.lab, member.quadrotor(), member.satellite_controller, samples, response)


def map_formation(request: MappingRequest, samples: int = OUTPUT_SAMPLES,
                  responses: Sequence[VehicleResponse | None] | None = None,
                  plan: FormationPlan | None = None) -> FormationMappingResult:
    """Map a formation: the shared map, every member's mapping, the planned pairs and the separation.

    Parameters
    ----------
    request : MappingRequest
        A formation (a single satellite gives one member and no pairs).
    samples : int
        Output samples of each member's trajectories and of each pair.
    responses : sequence of VehicleResponse or None, optional
        Each member's quadrotor acceleration response (see
        :func:`~sim_core.satellite.mapping.map_satellite`'s ``vehicle``).
    plan : FormationPlan, optional
        :func:`plan_formation` of ``request``, when the caller built it already (e.g. for
        :func:`formation_scenarios`); else built here. Ignored for a single satellite.

    Returns
    -------
    FormationMappingResult
    """
    if not request.is_formation:
        plan = None
    elif plan is None:
        plan = plan_formation(request)
    members = [request] if plan is None else _member_requests(request, plan)
    responses = list(responses) if responses is not None else [None] * len(members)
    if len(responses) != len(members):
        raise ParameterError("responses", f"needs one entry per member: {len(members)} members, {len(responses)} responses")
    results = [_member_mapping(m, samples, r) for m, r in zip(members, responses)]
    reasons = [Reason(limit=r.limit, required=r.required, available=r.available, unit=r.unit,
                      message=f"satellites[{i}]: {r.message}") for i, res in enumerate(results) for r in res.reasons]
    pairs: list[PlannedPair] = []
    if plan is None:
        return FormationMappingResult(feasible=not reasons, length_scale=results[0].length_scale,
                                      time_scale=results[0].time_scale, reasons=reasons, members=results, pairs=[],
                                      min_separation_m=None, downwash_ratio=request.lab.downwash_ratio,
                                      placement={"placed": False}, is_formation=True)
    reasons.extend(plan.reasons)
    sm = plan.similarity
    sats = request.member_satellites()
    duration = sats[0].maneuver_duration_s
    t_out = np.linspace(0.0, duration, samples)
    out = [s.maneuver.kinematics(t_out, s.mean_motion_rad_s, duration)[0] for s in sats]
    for i, j in itertools.combinations(range(len(sats)), 2):
        rng = np.linalg.norm(out[i] - out[j], axis=1)
        sep = sm.length_scale * _pair_unit_separation(np.stack(out), sm.lab_from_lvlh, plan.downwash_ratio, i, j)
        fine_sep = sm.length_scale * _pair_unit_separation(plan.plans_m, sm.lab_from_lvlh, plan.downwash_ratio, i, j)
        fine_rng = np.linalg.norm(plan.plans_m[i] - plan.plans_m[j], axis=1)
        k = int(np.argmin(fine_sep))
        pairs.append(PlannedPair(
            members=[i, j], time_s=sm.time_to_lab(t_out).tolist(), range_m=rng.tolist(), lab_separation_m=sep.tolist(),
            min_lab_separation_m=float(fine_sep[k]), min_lab_separation_at_s=float(sm.time_to_lab(plan.time_orbit_s[k])),
            planned_closest_approach_m=float(fine_rng.min()), planned_max_range_m=float(fine_rng.max())))
    return FormationMappingResult(
        feasible=not reasons, length_scale=sm.length_scale, time_scale=sm.time_scale, reasons=reasons, members=results,
        pairs=pairs, min_separation_m=plan.min_separation_m, downwash_ratio=plan.downwash_ratio,
        placement={"default_length_scale": plan.default_length_scale, "fit_length_scale": plan.fit_length_scale,
                   "required_length_scale": plan.required_length_scale if math.isfinite(plan.required_length_scale) else None,
                   "placed": plan.placed, "origin_lab_m": sm.position_to_lab(np.zeros(3)).tolist(), "size_m": plan.size_m})


# --- flying -----------------------------------------------------------------------------------

def formation_scenarios(request: MappingRequest, controller: Any = "integral_lqr", *, plan: FormationPlan | None = None,
                        **overrides: Any) -> list[Scenario]:
    """One emulation scenario per member (named ``"member i: ..."``), all on one time grid.

    Parameters
    ----------
    request : MappingRequest
    controller : str, dict or controller settings
        The quadrotors' controller (as :func:`~sim_core.satellite.emulation.emulation_scenario`).
    plan : FormationPlan, optional
        :func:`plan_formation` of ``request``, when the caller built it already; else built here.
    **overrides
        Top-level scenario fields for every member (``physics_rate_hz`` …; a ``name`` is prefixed
        ``"member i: "``; a ``seed`` is the formation's, member i flies :func:`member_seed`).

    Returns
    -------
    list of Scenario

    Raises
    ------
    ParameterError
        At ``plants[i]…`` for a member whose plant cannot fly (e.g. a mass its rotors cannot lift).
    """
    scenarios = []
    seed = int(overrides.get("seed", 0))
    for i, member in enumerate(member_requests(request, plan)):
        data = dict(overrides)
        base = data.pop("name", None) or f"emulation of {member.satellite.name}: {member.satellite.maneuver.type}"
        data["seed"] = member_seed(seed, i)
        scenario = emulation_scenario(member, controller, name=f"member {i}: {base}", **data)
        if request.is_formation and request.plants is not None:
            try:  # an impossible plant is found here, named at its member, not later by simulate_batch as "plant"
                scenario.plant_vehicle  # noqa: B018 (cached: the batch packs this one)
            except ParameterError as exc:
                if exc.location[:1] != ("plant",):
                    raise
                raise ParameterError(("plants", i, *exc.location[1:]), f"satellites[{i}]'s quadrotor: {exc.message}") from None
        scenarios.append(scenario)
    return scenarios


def member_seed(seed: int, member: int) -> int:
    """Random seed of member ``member`` of a formation flown with ``seed``: its own stream of gusts and sensor noise.

    Member 0 keeps ``seed``; member i > 0 gets ``SeedSequence([seed, i])``'s first 63-bit word, so no
    two quadrotors share a noise sequence (identical noise would cancel in the pairs' relative
    errors) and the seeds of one formation do not collide with those of a formation flown with
    ``seed + 1``.

    Parameters
    ----------
    seed : int
        The formation's seed (the scenario field, default 0).
    member : int
        The member's index.

    Returns
    -------
    int
    """
    if member == 0:
        return int(seed)
    return int(np.random.SeedSequence([int(seed), int(member)]).generate_state(1, np.uint64)[0] >> np.uint64(1))


@dataclasses.dataclass
class FormationRun:
    """A formation flown as one batch.

    Attributes
    ----------
    scenarios : list of Scenario
        One per member.
    runs : list of RunResult
        One per member, views into ``batch``.
    batch : BatchResult
        The one batch every member flew in.
    metrics : dict
        :func:`formation_metrics`.
    """

    scenarios: list[Scenario]
    runs: list[RunResult]
    batch: BatchResult
    metrics: dict[str, Any]


def fly_formation(request: MappingRequest, controller: Any = "integral_lqr", *, record_every: int = 1,
                  plan: FormationPlan | None = None, **overrides: Any) -> FormationRun:
    """Fly every member as ONE :func:`~sim_core.simulate.simulate_batch` call and judge the formation.

    Parameters
    ----------
    request : MappingRequest
    controller : str, dict or controller settings
        As :func:`formation_scenarios`.
    record_every : int
        As :func:`~sim_core.simulate.simulate_batch`.
    plan : FormationPlan, optional
        :func:`plan_formation` of ``request``, when the caller built it already; else built here.
    **overrides
        As :func:`formation_scenarios`.

    Returns
    -------
    FormationRun
    """
    scenarios = formation_scenarios(request, controller, plan=plan, **overrides)
    batch = simulation.simulate_batch(scenarios, record_every=record_every)
    runs = list(batch)
    return FormationRun(scenarios, runs, batch, formation_metrics(request, scenarios, runs))


# --- judging ----------------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class _Tracks:
    """Every member's flown, twin and planned track on the run's rows (orbit units) and its lab track."""

    time_lab_s: Array
    time_orbit_s: Array
    flown_r: Array   # (N, R, 3)
    flown_v: Array
    twin_r: Array
    twin_v: Array
    plan_r: Array
    plan_v: Array
    lab_p: Array     # (N, R, 3)
    complete: list[bool]


def _tracks(runs: Sequence[RunResult]) -> _Tracks:
    # Every row of the batch: a member whose flight stopped has fewer valid rows (``RunResult.time_s``
    # and ``states`` end at its stop); its later rows stay NaN here, so the pairs see only the rows
    # both members flew and a stopped member 0 does not cut the others' flights short.
    t_lab = np.asarray(runs[0].batch.time_s, dtype=float)
    n = len(runs)
    rows = t_lab.size
    out = {name: np.full((n, rows, 3), np.nan) for name in ("flown_r", "flown_v", "twin_r", "twin_v", "plan_r", "plan_v", "lab_p")}
    t_orbit = None
    complete = []
    for i, run in enumerate(runs):
        reference = run.scenario.reference
        sm = reference.similarity()
        sat = reference.satellite
        if run.batch.time_s.shape != t_lab.shape or not np.array_equal(run.batch.time_s, t_lab):
            raise ParameterError("runs", "the members must be flown on one time grid (one batch)")
        states = run.states
        flown_rows = states.shape[0]
        t_orbit_i = sm.time_to_orbit(t_lab)
        t_orbit = t_orbit_i if t_orbit is None else t_orbit
        with np.errstate(over="ignore", invalid="ignore"):  # a diverged last row may be huge
            out["lab_p"][i, :flown_rows] = states[:, 0:3]
            out["flown_r"][i, :flown_rows] = sm.position_to_orbit(states[:, 0:3])
            out["flown_v"][i, :flown_rows] = sm.velocity_to_orbit(states[:, 3:6])
        r, v, _ = sat.maneuver.kinematics(t_orbit_i, sat.mean_motion_rad_s, sat.maneuver_duration_s)
        out["plan_r"][i], out["plan_v"][i] = r, v
        twin = fly_satellite_twin(reference, run)
        if twin is None:
            out["twin_r"][i], out["twin_v"][i] = r, v
        else:
            out["twin_r"][i] = twin.position_at(t_orbit_i)
            out["twin_v"][i] = np.column_stack([np.interp(t_orbit_i, twin.time_orbit_s, twin.state[:, j]) for j in range(3, 6)])
        complete.append(bool(np.isnan(run.batch.status[run.index, 1])))
    return _Tracks(t_lab, t_orbit, complete=complete, **out)


def _range_and_rate(r: Array, v: Array, i: int, j: int) -> tuple[Array, Array]:
    dr, dv = r[i] - r[j], v[i] - v[j]
    rng = np.linalg.norm(dr, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        rate = np.where(rng > 0, np.einsum("ij,ij->i", dr, dv) / np.where(rng > 0, rng, 1.0), 0.0)
    return rng, rate


def _pair_metrics(tracks: _Tracks, i: int, j: int, limit: float, ratio: float, tolerance: float) -> dict[str, Any]:
    valid = np.all(np.isfinite(tracks.lab_p[i]), axis=1) & np.all(np.isfinite(tracks.lab_p[j]), axis=1)
    flown, flown_rate = _range_and_rate(tracks.flown_r, tracks.flown_v, i, j)
    twin, twin_rate = _range_and_rate(tracks.twin_r, tracks.twin_v, i, j)
    plan, _ = _range_and_rate(tracks.plan_r, tracks.plan_v, i, j)
    lab_delta = tracks.lab_p[i] - tracks.lab_p[j]
    lab_sep = separation_m(lab_delta, ratio)
    lab_dist = np.linalg.norm(lab_delta, axis=1)
    scale = float(plan.max())
    out: dict[str, Any] = {"members": [i, j], "planned_max_range_m": scale,
                           "planned_closest_approach_m": float(plan.min())}
    if not valid.any():
        out.update({"max_range_error_percent": None, "range_error_m": None, "closest_approach_m": None,
                    "min_lab_separation_m": None, "min_lab_separation_at_s": None, "verdict": "failed",
                    "reasons": [f"satellites[{i}] and satellites[{j}]: no row was flown by both"]})
        return out
    err = np.abs(flown - twin)[valid]
    k = int(np.argmin(np.where(valid, lab_sep, np.inf)))
    out.update({
        "max_range_error_percent": 100.0 * float(err.max()) / scale if scale > 0 else None,
        "range_error_m": float(err.max()),
        "max_range_rate_error_m_s": float(np.abs(flown_rate - twin_rate)[valid].max()),
        "twin_plan_range_error_percent": 100.0 * float(np.abs(twin - plan)[valid].max()) / scale if scale > 0 else None,
        "plan_range_error_percent": 100.0 * float(np.abs(flown - plan)[valid].max()) / scale if scale > 0 else None,
        "closest_approach_m": float(flown[valid].min()),
        "twin_closest_approach_m": float(twin[valid].min()),
        "min_lab_separation_m": float(lab_sep[k]),
        "min_lab_separation_at_s": float(tracks.time_lab_s[k]),
        "min_lab_distance_m": float(lab_dist[valid].min()),
        "min_separation_m": limit,
    })
    reasons = []
    if not valid.all():
        stopped = [m for m in (i, j) if not np.all(np.isfinite(tracks.lab_p[m]))]
        who = " and ".join(f"satellites[{m}]" for m in stopped)
        reasons.append(f"satellites[{i}] and satellites[{j}]: the flight of {who} stopped; the pair is judged on the rows "
                       f"both flew, up to lab t = {_fmt(float(tracks.time_lab_s[valid][-1]))} s")
    if out["max_range_error_percent"] is None or out["max_range_error_percent"] > tolerance:
        reasons.append(f"satellites[{i}] and satellites[{j}]: their range mapped back to orbit deviates up to "
                       f"{_fmt(out['range_error_m'])} m from their twins' ({_fmt(out['max_range_error_percent'] or math.inf)} % "
                       f"of the planned maximum range {_fmt(scale)} m; tolerance {tolerance:g} %)")
    if out["min_lab_separation_m"] < limit * (1.0 - _REL):
        reasons.append(f"satellites[{i}] and satellites[{j}]: the quadrotors came within {_fmt(out['min_lab_separation_m'])} m "
                       f"(separation ellipsoid, downwash ratio {_fmt(ratio)}; plain distance {_fmt(float(lab_dist[k]))} m) "
                       f"at lab t = {_fmt(out['min_lab_separation_at_s'])} s; lab.min_separation_m is {_fmt(limit)} m")
    out["verdict"] = "faithful" if not reasons else "degraded"
    out["reasons"] = reasons
    return out


def formation_metrics(request: MappingRequest, scenarios: Sequence[Scenario], runs: Sequence[RunResult]) -> dict[str, Any]:
    """Judge a flown formation: every member's emulation block, every pair's relative motion, the verdict.

    Parameters
    ----------
    request : MappingRequest
        The formation request (its lab's fidelity tolerance judges the pairs).
    scenarios : sequence of Scenario
        The members' scenarios (:func:`formation_scenarios`).
    runs : sequence of RunResult
        The members' runs, on one time grid (one batch).

    Returns
    -------
    dict
        ``members`` (each run's ``metrics["emulation"]``); ``pairs``, each with ``members [i, j]``,
        ``max_range_error_percent`` (the flown range mapped back to orbit against the twins' range,
        % of the pair's planned maximum range), ``range_error_m``, ``max_range_rate_error_m_s``,
        ``twin_plan_range_error_percent`` (the twins' range against the plan's), ``plan_range_error_percent``
        (the flown range against the plan's), ``closest_approach_m``
        (flown, orbit m), ``twin_closest_approach_m``, ``planned_closest_approach_m``,
        ``planned_max_range_m``, ``min_lab_separation_m`` (flown, lab m, separation ellipsoid) at
        ``min_lab_separation_at_s`` (lab s), ``min_lab_distance_m`` (plain), ``min_separation_m``,
        ``verdict`` and ``reasons``; the formation's ``closest_approach_m``, ``min_lab_separation_m``,
        ``min_separation_m``, ``downwash_ratio``, ``formation_verdict`` (module docstring) and
        ``reasons`` (members' prefixed ``satellites[i]: ``, then the pairs').
    """
    runs = list(runs)
    if len(scenarios) != len(runs):
        raise ParameterError("runs", f"needs one run per scenario: {len(scenarios)} scenarios, {len(runs)} runs")
    members = [run.metrics["emulation"] for run in runs]
    tracks = _tracks(runs)
    lab = runs[0].scenario.reference.lab
    limit = lab.min_separation_m
    if limit is None:  # a single satellite (or hand-made members): the default from the vehicles
        limit = default_min_separation_m([run.scenario.nominal_vehicle for run in runs])
    ratio = lab.downwash_ratio
    tolerance = request.lab.fidelity_tolerance_percent
    pairs = [_pair_metrics(tracks, i, j, float(limit), ratio, tolerance)
             for i, j in itertools.combinations(range(len(runs)), 2)]
    reasons = [f"satellites[{i}]: {r}" for i, m in enumerate(members) for r in m.get("reasons", [])]
    reasons += [r for p in pairs for r in p["reasons"]]
    failed = any((not m.get("complete", False)) or m.get("verdict") == "infeasible" for m in members)
    faithful = all(m.get("verdict") == "faithful" for m in members) and all(p["verdict"] == "faithful" for p in pairs)
    verdict = "failed" if failed else ("faithful" if faithful else "degraded")
    closest = [p["closest_approach_m"] for p in pairs if p["closest_approach_m"] is not None]
    separations = [p["min_lab_separation_m"] for p in pairs if p["min_lab_separation_m"] is not None]
    return {"members": members, "pairs": pairs, "closest_approach_m": min(closest) if closest else None,
            "min_lab_separation_m": min(separations) if separations else None, "min_separation_m": float(limit),
            "downwash_ratio": ratio, "formation_verdict": verdict, "reasons": reasons}


# --- series -----------------------------------------------------------------------------------

def formation_series(request: MappingRequest, runs: Sequence[RunResult]) -> tuple[tuple[str, ...], Array]:
    """Every member's series in one table with a leading ``member`` column (one CSV for a formation).

    Parameters
    ----------
    request : MappingRequest
        The formation (checked to have as many members as ``runs``).
    runs : sequence of RunResult
        The members' runs.

    Returns
    -------
    (tuple of str, ndarray)
        ``("member",) +`` the columns of :meth:`~sim_core.simulate.RunResult.extended_series`, and the
        table: member 0's rows, then member 1's, … each row led by its member index (as a float).
    """
    runs = list(runs)
    if len(runs) != len(request.member_satellites()):
        raise ParameterError("runs", f"needs one run per member: {len(request.member_satellites())} members, {len(runs)} runs")
    columns: tuple[str, ...] | None = None
    parts = []
    for i, run in enumerate(runs):
        names, table = run.extended_series()
        if columns is None:
            columns = names
        elif names != columns:
            raise ParameterError(("runs", i), "its series has other columns than member 0's")
        parts.append(np.column_stack([np.full(len(table), float(i)), table]))
    return ("member",) + tuple(columns or ()), np.vstack(parts)


def pair_range_series(request: MappingRequest, runs: Sequence[RunResult], i: int, j: int) -> dict[str, Any]:
    """The range between members ``i`` and ``j`` over the flight, for plots (JSON-ready lists).

    Parameters
    ----------
    request : MappingRequest
        The formation (checked to have as many members as ``runs``).
    runs : sequence of RunResult
        The members' runs (one batch).
    i, j : int
        The pair's members.

    Returns
    -------
    dict
        ``members`` ``[i, j]``; per row both members flew (finite), lists of: ``time_lab_s``,
        ``time_orbit_s``; ``flown_range_m`` (the flown tracks mapped back to orbit), ``twin_range_m``
        (the satellites' twins), ``planned_range_m`` (the plans), all orbit m; ``flown_range_rate_m_s``,
        ``twin_range_rate_m_s``, ``planned_range_rate_m_s`` (orbit m/s); ``lab_separation_m`` (flown,
        separation ellipsoid) and ``lab_distance_m`` (flown, plain), lab m.
    """
    runs = list(runs)
    count = len(request.member_satellites())
    if len(runs) != count:
        raise ParameterError("runs", f"needs one run per member: {count} members, {len(runs)} runs")
    for name, k in (("i", i), ("j", j)):
        if not 0 <= k < count:
            raise ParameterError(name, f"must be a member index 0..{count - 1}, got {k}")
    if i == j:
        raise ParameterError("j", "must differ from i")
    tracks = _tracks(runs)
    lab = runs[0].scenario.reference.lab
    valid = np.all(np.isfinite(tracks.lab_p[i]), axis=1) & np.all(np.isfinite(tracks.lab_p[j]), axis=1)
    flown, flown_rate = _range_and_rate(tracks.flown_r, tracks.flown_v, i, j)
    twin, twin_rate = _range_and_rate(tracks.twin_r, tracks.twin_v, i, j)
    plan, plan_rate = _range_and_rate(tracks.plan_r, tracks.plan_v, i, j)
    delta = tracks.lab_p[i] - tracks.lab_p[j]
    columns = {"time_lab_s": tracks.time_lab_s, "time_orbit_s": tracks.time_orbit_s, "flown_range_m": flown,
               "twin_range_m": twin, "planned_range_m": plan, "flown_range_rate_m_s": flown_rate,
               "twin_range_rate_m_s": twin_rate, "planned_range_rate_m_s": plan_rate,
               "lab_separation_m": separation_m(delta, lab.downwash_ratio), "lab_distance_m": np.linalg.norm(delta, axis=1)}
    out: dict[str, Any] = {"members": [i, j]}
    out.update({name: np.asarray(values)[valid].tolist() for name, values in columns.items()})
    return out
