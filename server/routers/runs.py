"""Single runs: ``POST /api/runs`` simulates a scenario and stores it; list, read, series, delete.

``POST /api/runs`` also flies a formation (a body ``{"formation": <mapping request with satellites>,
"controller", "name", "physics_rate_hz"}``, :class:`server.formations.FormationRunRequest`): every
member as one batch, each member stored as an ordinary run, and a formation row linking them
(:meth:`server.storage.Storage.add_formation`); the answer (:class:`server.formations.FormationRunOut`)
carries the formation metrics, each pair's range series and the member run ids, and
``GET /api/runs/{formation id}`` gives it again.
"""
from __future__ import annotations

import io
import json
import logging
import math
import threading
import time
import uuid
from collections.abc import Callable
from typing import Any, Literal

import numpy as np
from fastapi import APIRouter, BackgroundTasks, Body, Depends, Query, Request, Response
from pydantic import ValidationError
from starlette.concurrency import run_in_threadpool

from server.executor import ClientGone
from server.formations import (FormationMemberOut, FormationRunOut, FormationRunRequest, PAIR_SERIES_POINTS,
                               MEMBER_COLUMN, pair_series, vehicle_name)
from server.routers.deps import (ERRORS, NOT_FOUND, QUEUE_FULL, AppState, RequestError, check_memory, get_state,
                                 invalid, not_found, server_scenario)
from server.schemas import ErrorResponse, RunOut, RunPage, RunSummary, SeriesOut, json_safe
from server.storage import SeriesNotStored, Storage, StoredFormation, StoredRun
from server.validation import error_list
from sim_core.errors import ParameterError
from sim_core.scenario import Scenario
from sim_core.simulate import SERIES_COLUMNS, estimate_memory_bytes, simulate

router = APIRouter(prefix="/api/runs", tags=["runs"], responses={k: ERRORS[k] for k in (401, 413, 422)})
log = logging.getLogger("quadsat.api")


def _summary(run: StoredRun, owner: tuple[str, int] | None = None) -> RunSummary:
    """The run's list item; ``owner``: the formation it is a member of and its index (None: its own)."""
    formation_id, member = owner if owner is not None else (None, None)
    return RunSummary(id=run.id, name=run.name, status=run.status, created_at=run.created_at,
                      wall_time_s=run.wall_time_s, metrics=run.metrics, formation_id=formation_id, member=member)


def _out(run: StoredRun, owner: tuple[str, int] | None = None) -> RunOut:
    return RunOut(**_summary(run, owner).model_dump(), scenario=run.scenario, controller=run.controller,
                  record_every=run.record_every, series_rows=run.series_rows,
                  series_url=f"/api/runs/{run.id}/series", series_stored=run.series_stored)


STREAM_CHUNK_S = 1.0  # simulated seconds per chunk streamed to the live view while a run computes


def _streamer(state: AppState, run_id: str, scenario: Scenario):
    """``on_chunk`` callback feeding the live view while the run computes (None without a view).

    A failing live view stops streaming but never fails the request."""
    view = state.live_view
    if view is None:
        return None
    sent = {"rows": 0, "ok": True}

    def on_chunk(time_s: np.ndarray, records: np.ndarray) -> None:
        if not sent["ok"]:
            return
        skip = 1 if sent["rows"] else 0  # a chunk's first row repeats the previous chunk's last
        rows = records[0, skip:, :17]
        finite = np.isfinite(rows).all(axis=1)
        if not finite.any():
            return
        try:
            view.stream(run_id, time_s[skip:][finite], rows[finite], scenario=scenario)
            sent["rows"] += int(finite.sum())
        except Exception:
            sent["ok"] = False
            log.exception("live view: streaming run %s failed", run_id)

    return on_chunk


def _publish(state: AppState, run_id: str, result) -> None:
    view = state.live_view
    if view is None:
        return
    try:
        view.publish(run_id, result)
    except Exception:  # the live view is a convenience: it never fails a request
        log.exception("live view: publishing run %s failed", run_id)


def run_memory_bytes(scenario: Scenario, record_every: int) -> int:
    """Memory a single run needs: the simulation, its series table and that table's compression."""
    rows = scenario.steps // record_every + 1
    return estimate_memory_bytes(scenario, 1, record_every, 1) + 3 * rows * len(SERIES_COLUMNS) * 8


def _store(state: AppState, run_id: str, result, record_every: int, answered: threading.Event,
           timings: dict[str, float]) -> StoredRun:
    """Commit the run's row now; the storage's writer thread builds and writes its series once the
    answer is sent (the table, 1 ms, and its compression, ~6 ms, for a 10 s run at 1 kHz)."""
    start = time.perf_counter()
    metrics = result.metrics  # computed on first use; the storage keeps its strict-JSON copy
    timings["metrics"] = time.perf_counter() - start
    return state.storage.add_run_deferred(
        run_id, name=result.scenario.name, status="diverged" if metrics.get("diverged") else "completed",
        scenario=result.scenario.model_dump(mode="json"), metrics=metrics,
        controller=result.controller.describe(), wall_time_s=result.batch.wall_time_s,
        record_every=record_every, series_rows=result.valid_rows, build_series=result.extended_series,
        not_before=answered, timings=timings)


def recover_pending_series(storage: Storage) -> int:
    """Recompute and store the series of runs whose rows were committed but whose series the
    process did not live to write (a run is deterministic: its stored scenario flies the same
    bits). Returns the number of series written; a run that cannot be recomputed is logged and
    keeps its mark, so its series endpoint says why.
    """
    written = 0
    for run in storage.pending_series_runs():
        try:
            result = simulate(Scenario.model_validate(run.scenario), record_every=run.record_every)
            metrics = json_safe(result.metrics)
            if metrics != run.metrics:
                log.warning("run %s: its recomputed metrics differ from the stored ones (the simulator changed since "
                            "it ran); its series is the recomputed one", run.id)
            columns, table = result.extended_series()
            written += storage.write_series(run.id, table, columns)
        except Exception:
            log.exception("run %s: its series could not be recomputed", run.id)
    if written:
        log.info("stored the series of %d runs that a stopped server had not written", written)
    return written


def _simulate_and_store(state: AppState, run_id: str, scenario: Scenario, record_every: int, on_chunk,
                        free_simulator: Callable[[], None], answered: threading.Event, timings: dict[str, float]):
    """One worker thread for the whole run: simulate, free the simulator for the next run, store."""
    start = time.perf_counter()
    try:
        result = simulate(scenario, record_every=record_every, chunk_s=STREAM_CHUNK_S if on_chunk else None,
                          on_chunk=on_chunk)
    finally:
        free_simulator()
    timings["simulate"] = time.perf_counter() - start
    return result, _store(state, run_id, result, record_every, answered, timings)


TIMED_PHASES = ("plan", "wait", "simulate", "metrics", "insert")  # plan: a formation's members (before its wait)


def server_timing(timings: dict[str, float], total_s: float) -> str:
    """``Server-Timing`` header value (durations in ms) of a run's phases and of the whole handler."""
    parts = [f"{name};dur={timings[name] * 1e3:.2f}" for name in TIMED_PHASES if name in timings]
    return ", ".join(parts + [f"total;dur={total_s * 1e3:.2f}"])


RUN_BODY_SCHEMA: dict[str, Any] = {
    "oneOf": [{"$ref": "#/components/schemas/Scenario"}, {"$ref": "#/components/schemas/FormationRunRequest"}]}
"""``POST /api/runs`` takes a scenario or a formation (:class:`~server.formations.FormationRunRequest`)."""


def openapi_components() -> dict[str, Any]:
    """The JSON schemas ``POST /api/runs`` documents beside the routes' own: the formation request's.

    Returns
    -------
    dict
        ``{name: schema}`` to add to the OpenAPI document's ``components.schemas`` (names FastAPI
        already publishes are kept as FastAPI wrote them).
    """
    from pydantic.json_schema import models_json_schema

    _, top = models_json_schema([(FormationRunRequest, "validation")], ref_template="#/components/schemas/{model}")
    return dict(top.get("$defs", {}))


def _validated(model: type, body: Any) -> Any:
    """``model`` validated from the request body, or a 422 naming each field (as FastAPI's own answer)."""
    try:
        return model.model_validate(body)
    except ValidationError as exc:
        raise RequestError(422, "invalid request", error_list(exc, body)) from None


@router.post("", status_code=201, response_model=RunOut | FormationRunOut, responses=QUEUE_FULL,
             summary="Simulate a scenario (or fly a formation) and store the run",
             openapi_extra={"requestBody": {"required": True,
                                            "content": {"application/json": {"schema": RUN_BODY_SCHEMA}}}})
async def create_run(request: Request, background: BackgroundTasks, body: dict[str, Any] = Body(...),
                     state: AppState = Depends(get_state)) -> Response:
    """Run the scenario now and answer with its id, status and metrics once the run is stored.

    A body ``{"formation": {...satellites...}, "controller", "name", "physics_rate_hz"}`` flies a
    formation instead: every member as one batch, each stored as an ordinary run; the answer is a
    :class:`~server.formations.FormationRunOut` (formation metrics, pair range series, member run
    ids), which ``GET /api/runs/{id}`` gives again.

    The series is stored at the physics rate, thinned to at most ``QUADSAT_MAX_SERIES_ROWS`` rows
    for long runs (``record_every`` says by how much); metrics always use every physics step.
    The run waits on the event loop for the simulator (at most ``QUADSAT_RUN_WAIT_S``, else 429)
    and is not computed if its client has gone; the live view gets it after the answer is sent.
    The run's row is committed before the answer; its series is written by the storage's writer
    thread just after (a read of the series waits for it). The ``Server-Timing`` header gives the
    handler's phases in ms (wait for the simulator, simulate, metrics, insert, total; a formation's
    also ``plan``, building its members' scenarios, and ``metrics`` holds its formation metrics,
    mapping summary and pair series).
    """
    start = time.perf_counter()
    if "formation" in body:
        return await create_formation_run(_validated(FormationRunRequest, body), request, background, state)
    scenario = _validated(Scenario, body)
    settings = state.settings
    scenario = server_scenario(scenario, settings, "duration_s")
    record_every = max(1, math.ceil(scenario.steps / (settings.max_series_rows - 1)))
    check_memory(run_memory_bytes(scenario, record_every), settings, "duration_s")
    run_id = uuid.uuid4().hex
    on_chunk = _streamer(state, run_id, scenario)
    timings: dict[str, float] = {}
    answered = threading.Event()  # the series writer starts once the answer is sent
    try:
        async with state.run_slots.slot(request.is_disconnected) as free_simulator:
            timings["wait"] = time.perf_counter() - start
            result, run = await run_in_threadpool(_simulate_and_store, state, run_id, scenario, record_every,
                                                  on_chunk, free_simulator, answered, timings)
    except ClientGone as exc:
        log.info("run %s not computed: %s", run_id, exc)
        raise RequestError(499, "client closed the request before its run started") from None
    background.add_task(answered.set)  # first: background tasks run in order, after the answer is sent
    if state.live_view is not None:
        background.add_task(_publish, state, run.id, result)
    if settings.max_stored_runs is not None or settings.max_stored_mb is not None:
        background.add_task(state.storage.prune, settings.max_stored_runs, settings.max_stored_mb)
    # Serialised here, once, rather than validated again against response_model by FastAPI.
    answer = Response(_out(run).model_dump_json(), status_code=201, media_type="application/json",
                      background=background)
    answer.headers["Server-Timing"] = server_timing(timings, time.perf_counter() - start)
    return answer


def _formation_out(formation: StoredFormation) -> FormationRunOut:
    members = [FormationMemberOut(**m, series_url=f"/api/runs/{m['run_id']}/series") for m in formation.members]
    return FormationRunOut(id=formation.id, name=formation.name, status=formation.status,
                           created_at=formation.created_at, wall_time_s=formation.wall_time_s,
                           controller=formation.controller, request=formation.request, mapping=formation.mapping,
                           formation=formation.metrics, pairs=formation.pairs, members=members,
                           member_run_ids=list(formation.member_run_ids),
                           series_url=f"/api/runs/{formation.id}/series")


def _located(exc: Exception, prefix: str) -> RequestError:
    """A 422 of an error raised while building a formation's members, its fields under ``prefix``."""
    errors = [{"field": f"{prefix}.{e['field']}" if e["field"] not in ("(body)", "(input)") else prefix,
               "message": e["message"]} for e in error_list(exc)]
    return RequestError(422, "invalid request", errors)


def formation_plan(run: FormationRunRequest, settings: Any) -> tuple[list[Scenario], int, dict[str, Any], Any]:
    """The members' scenarios of a formation run, checked against this server's limits before flying.

    Parameters
    ----------
    run : FormationRunRequest
        The validated body.
    settings : Settings
        This server's limits (duration, memory, series rows).

    Returns
    -------
    scenarios : list of Scenario
        One per member (:func:`sim_core.satellite.formation.formation_scenarios`).
    record_every : int
        Physics steps per stored series row (as a single run's).
    overrides : dict
        The scenario fields the body sets for every member (``physics_rate_hz``).
    plan : FormationPlan
        The formation's plan the scenarios were built from
        (:func:`sim_core.satellite.formation.plan_formation`): the mapping summary stored with the
        formation is built from it, so the route plans once.

    Raises
    ------
    RequestError
        422 naming the field: a single satellite, a member that cannot be flown, a lab flight longer
        than ``QUADSAT_MAX_DURATION_S`` or more memory than ``QUADSAT_MAX_MEMORY_MB`` for all
        members together.
    """
    from sim_core.satellite.formation import formation_scenarios, plan_formation

    request = run.formation
    if not request.is_formation:
        raise invalid("formation.satellites", "a formation flies two or more satellites; fly a single satellite "
                                              "as a scenario (its emulation scenario) instead")
    overrides = {} if run.physics_rate_hz is None else {"physics_rate_hz": run.physics_rate_hz}
    try:
        plan = plan_formation(request)
        scenarios = formation_scenarios(request, controller=run.controller, plan=plan, **overrides)
    except (ValidationError, ParameterError) as exc:
        raise _located(exc, "formation") from None
    duration = scenarios[0].duration_s
    if not math.isfinite(duration) or duration > settings.max_duration_s:
        raise invalid("formation.lab.flight_time_budget_s",
                      f"the formation's lab flight lasts {duration:g} s (the time scale times the maneuvers' "
                      f"duration), longer than this server flies ({settings.max_duration_s:g} s, "
                      "QUADSAT_MAX_DURATION_S); lower the flight-time budget or shorten the maneuvers")
    record_every = max(1, math.ceil(scenarios[0].steps / (settings.max_series_rows - 1)))
    check_memory(sum(run_memory_bytes(s, record_every) for s in scenarios), settings, "formation.satellites",
                 f"this formation of {len(scenarios)} members",
                 "fly fewer members, shorter maneuvers or a lower physics_rate_hz")
    return scenarios, record_every, overrides, plan


def _fly_and_store_formation(state: AppState, formation_id: str, run: FormationRunRequest, scenarios: list[Scenario],
                             plan: Any, record_every: int, free_simulator: Callable[[], None],
                             timings: dict[str, float]):
    """One worker thread: fly every member as one batch (as ``fly_formation`` does, on the scenarios
    :func:`formation_plan` checked), free the simulator, store the members and the formation (its
    mapping summary from ``plan``, the plan those scenarios were built from)."""
    from sim_core.satellite.formation import FormationRun, formation_metrics, map_formation
    from sim_core.simulate import simulate_batch

    request = run.formation
    start = time.perf_counter()
    try:
        try:
            batch = simulate_batch(scenarios, record_every=record_every)
        except (ValidationError, ParameterError) as exc:
            raise _located(exc, "formation") from None
    finally:
        free_simulator()
    timings["simulate"] = time.perf_counter() - start
    start = time.perf_counter()
    runs = list(batch)
    flown = FormationRun(scenarios, runs, batch, formation_metrics(request, scenarios, runs))
    mapped = map_formation(request, samples=2, plan=plan)
    mapping = {"feasible": mapped.feasible, "length_scale": mapped.length_scale, "time_scale": mapped.time_scale,
               "min_separation_m": mapped.min_separation_m, "downwash_ratio": mapped.downwash_ratio,
               "placement": mapped.placement, "reasons": [r.model_dump(mode="json") for r in mapped.reasons]}
    metrics = flown.metrics
    pairs = pair_series(request, flown.runs, PAIR_SERIES_POINTS)
    timings["metrics"] = time.perf_counter() - start
    start = time.perf_counter()
    members = []
    for index, (vehicle, result) in enumerate(zip(request.member_vehicles(), flown.runs)):
        run_id = uuid.uuid4().hex
        status = "diverged" if result.metrics.get("diverged") else "completed"
        state.storage.add_run_deferred(
            run_id, name=result.scenario.name, status=status, scenario=result.scenario.model_dump(mode="json"),
            metrics=result.metrics, controller=result.controller.describe(), wall_time_s=result.batch.wall_time_s,
            record_every=record_every, series_rows=result.valid_rows, build_series=result.extended_series)
        members.append({"index": index, "run_id": run_id, "name": result.scenario.name,
                        "vehicle": vehicle_name(vehicle), "status": status})
    name = run.name or ("formation: " + " + ".join(s.name for s in request.satellites))[:200]
    controller = run.controller if isinstance(run.controller, str) else run.controller.model_dump(mode="json")
    stored = state.storage.add_formation(
        formation_id, name=name, status="diverged" if any(m["status"] == "diverged" for m in members) else "completed",
        request=request.model_dump(mode="json"), controller=controller, mapping=mapping, metrics=metrics, pairs=pairs,
        members=members, wall_time_s=flown.runs[0].batch.wall_time_s)
    timings["insert"] = time.perf_counter() - start
    return flown, stored


def _publish_formation(state: AppState, formation: StoredFormation, flown: Any) -> None:
    """Every member to the live view: together when the view groups formations, else one label each."""
    view = state.live_view
    if view is None:
        return
    members = list(zip(formation.member_run_ids, flown.runs))
    try:
        publish_formation = getattr(view, "publish_formation", None)
        if publish_formation is not None:
            publish_formation(formation.id, members, formation.name)
            return
        for index, (run_id, result) in enumerate(members):
            view.publish(run_id, result, label=f"{formation.name}/member {index}")
    except Exception:  # the live view is a convenience: it never fails a request
        log.exception("live view: publishing formation %s failed", formation.id)


async def create_formation_run(run: FormationRunRequest, request: Request, background: BackgroundTasks,
                               state: AppState) -> Response:
    """``POST /api/runs`` of a formation (see :func:`create_run`): 201 with a :class:`FormationRunOut`.

    Parameters
    ----------
    run : FormationRunRequest
        The validated body.
    request : Request
        The HTTP request (its client's disconnect is watched while the run waits).
    background : BackgroundTasks
        Where the live view's publish goes (after the answer).
    state : AppState

    Returns
    -------
    Response
        201, the formation as stored.
    """
    start = time.perf_counter()
    settings = state.settings
    # building the members' scenarios plans the formation (a few hundred ms): off the event loop
    scenarios, record_every, _, plan = await run_in_threadpool(formation_plan, run, settings)
    formation_id = uuid.uuid4().hex
    timings: dict[str, float] = {"plan": time.perf_counter() - start}
    waiting = time.perf_counter()
    try:
        async with state.run_slots.slot(request.is_disconnected) as free_simulator:
            timings["wait"] = time.perf_counter() - waiting
            flown, stored = await run_in_threadpool(_fly_and_store_formation, state, formation_id, run, scenarios,
                                                    plan, record_every, free_simulator, timings)
    except ClientGone as exc:
        log.info("formation %s not flown: %s", formation_id, exc)
        raise RequestError(499, "client closed the request before its formation started") from None
    if state.live_view is not None:
        background.add_task(_publish_formation, state, stored, flown)
    if settings.max_stored_runs is not None or settings.max_stored_mb is not None:
        background.add_task(state.storage.prune, settings.max_stored_runs, settings.max_stored_mb)
    answer = Response(_formation_out(stored).model_dump_json(), status_code=201, media_type="application/json",
                      background=background)
    answer.headers["Server-Timing"] = server_timing(timings, time.perf_counter() - start)
    return answer


@router.get("", response_model=RunPage, summary="Stored runs, newest first")
def list_runs(offset: int = Query(0, ge=0, le=10**9), limit: int = Query(50, ge=1, le=500),
              state: AppState = Depends(get_state)) -> RunPage:
    """Each item names the formation it is a member of (``formation_id``, ``member``), null for a run of its own."""
    runs, total = state.storage.list_runs(offset, limit)
    owners = state.storage.formations_of_runs(r.id for r in runs)  # one query for the page
    return RunPage(items=[_summary(r, owners.get(r.id)) for r in runs], total=total, offset=offset, limit=limit)


@router.get("/{run_id}", response_model=RunOut | FormationRunOut, responses=NOT_FOUND,
            summary="One stored run (or formation)")
def get_run(run_id: str, state: AppState = Depends(get_state)) -> RunOut | FormationRunOut:
    """The stored run; for a formation's id, the formation as ``POST /api/runs`` answered it."""
    run = state.storage.get_run(run_id)
    if run is not None:
        return _out(run, state.storage.formation_of_run(run_id))
    formation = state.storage.get_formation(run_id)
    if formation is None:
        raise not_found("run", run_id)
    return _formation_out(formation)


@router.get("/{run_id}/series", response_model=SeriesOut, summary="The run's time series (JSON or CSV)",
            responses={**NOT_FOUND, 503: {"model": ErrorResponse, "description": "The series is not stored yet."},
                       200: {"content": {"text/csv": {}, "application/json": {}},
                                          "description": "One row per stored step."}})
def get_series(run_id: str, format: Literal["json", "csv"] = Query("json", description="json or csv"),
               state: AppState = Depends(get_state)) -> Response:
    """The run's stored series; for a formation's id, every member's series in one table with a
    leading ``member`` column (the member's index), member after member."""
    try:
        found = state.storage.run_series(run_id)
        if found is None:
            found = _formation_series(state.storage, run_id)
    except SeriesNotStored as exc:
        raise RequestError(503, str(exc), headers={"Retry-After": "1"}) from None
    if found is None:
        raise not_found("run", run_id)
    table, columns = found
    if format == "csv":
        buffer = io.StringIO()
        np.savetxt(buffer, table, delimiter=",", header=",".join(columns), comments="", fmt="%.10g")
        return Response(buffer.getvalue(), media_type="text/csv",
                        headers={"Content-Disposition": f'attachment; filename="run-{run_id}.csv"'})
    data = table.T.tolist() if np.isfinite(table).all() else json_safe(table.T)
    body = {"run_id": run_id, "columns": list(columns), "rows": int(table.shape[0]),
            "series": dict(zip(columns, data))}
    return Response(json.dumps(body, allow_nan=False, separators=(",", ":")), media_type="application/json")


@router.delete("/{run_id}", status_code=204, summary="Delete a stored run",
               responses={**NOT_FOUND, 409: {"model": ErrorResponse, "description": "A formation's member run: delete the formation."}})
def delete_run(run_id: str, state: AppState = Depends(get_state)) -> Response:
    """Delete a run; a formation's id deletes the formation and its member runs. A member run of a
    formation is not deleted on its own (409): the formation's pairs are judged on it."""
    owner = state.storage.formation_of_run(run_id)
    if owner is not None:
        message = (f"run {run_id} is member {owner[1]} of formation {owner[0]}: delete the formation "
                   f"(DELETE /api/runs/{owner[0]}), which deletes its member runs")
        raise RequestError(409, message, [{"field": "run_id", "message": message}])
    if not state.storage.delete_run(run_id) and not state.storage.delete_formation(run_id):
        raise not_found("run", run_id)
    return Response(status_code=204)


def _formation_series(storage: Storage, formation_id: str) -> tuple[np.ndarray, tuple[str, ...]] | None:
    """Every member's stored series of a formation, with a leading ``member`` column (None: no such formation).

    Raises
    ------
    SeriesNotStored
        A member's series is not stored (yet), or a member run was deleted.
    """
    formation = storage.get_formation(formation_id)
    if formation is None:
        return None
    tables, columns = [], None
    for index, run_id in enumerate(formation.member_run_ids):
        found = storage.run_series(run_id)
        if found is None:
            raise SeriesNotStored(f"member {index}'s run {run_id} of formation {formation_id} was deleted")
        table, names = found
        columns = columns or names
        tables.append(np.column_stack([np.full(table.shape[0], float(index)), table]))
    return np.concatenate(tables, axis=0), (MEMBER_COLUMN, *columns)
