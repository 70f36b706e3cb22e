"""Batches: ``POST /api/batches`` queues a Monte Carlo or sweep batch; progress, members, cancel.

A body ``{"formation": <mapping request with satellites>, "controller", "monte_carlo"}``
(:class:`sim_core.satellite.formation_batch.FormationBatchSpec`) queues a formation Monte Carlo:
kind ``formation_monte_carlo``, one member per draw (each draw flies every member of the
formation, drawn independently), the same progress, members, cancel and resume routes; its
summary has the share of faithful draws (``faithful.fraction_true``), the verdict counts and the
closest approach's distribution.
"""
from __future__ import annotations

import asyncio
import contextlib
from typing import Any

from fastapi import APIRouter, Body, Depends, Query, Response
from fastapi.concurrency import run_in_threadpool
from pydantic import ValidationError

from server.batch_changes import MAX_WAIT_S
from server.executor import FORMATION_KIND, MemberChecks, default_chunk_size
from server.routers.deps import (ERRORS, NOT_FOUND, QUEUE_FULL, AppState, RequestError, check_memory, get_state,
                                 invalid, not_found, server_scenario)
from server.schemas import BatchMember, BatchMemberPage, BatchOut, ErrorResponse
from server.settings import Settings
from server.storage import ACTIVE_BATCH_STATES, StoredBatch
from server.validation import error_list, member_errors
from sim_core.errors import ParameterError
from sim_core.satellite.formation_batch import FormationBatchSpec, check_formation_draws
from sim_core.simulate import estimate_memory_bytes
from sim_core.uncertainty import BatchSpec, member_record_every

router = APIRouter(prefix="/api/batches", tags=["batches"], responses={k: ERRORS[k] for k in (401, 413, 422)})


def batch_out(batch: StoredBatch, in_progress: float = 0.0) -> BatchOut:
    in_progress = min(in_progress, max(0, batch.total - batch.done)) if batch.status == "running" else 0.0
    return BatchOut(id=batch.id, status=batch.status, kind=batch.kind, done=batch.done, total=batch.total,
                    progress=min(1.0, (batch.done + in_progress) / batch.total) if batch.total else 1.0,
                    members_in_progress=in_progress, executor=batch.executor,
                    chunk_size=batch.chunk_size, attempts=batch.attempts, created_at=batch.created_at,
                    started_at=batch.started_at, finished_at=batch.finished_at, summary=batch.summary,
                    error=batch.error, runs_url=f"/api/batches/{batch.id}/runs")


def batch_record_every(scenario) -> int:
    """Physics steps per recorded row of a batch member (as :func:`sim_core.uncertainty.run_chunk`)."""
    return member_record_every(scenario)


def validate_batch(spec: BatchSpec, settings: Settings, workers: int = 1, checks: MemberChecks | None = None
                   ) -> BatchSpec:
    """Refuse, before queueing, a batch the server could not or would not run.

    Checks the size, duration and memory limits, that the controller can be designed, and that
    every member is a valid scenario sharing the batch's time grid and divergence limits
    (:func:`server.validation.check_members`; through ``checks``, which checks a large batch in a
    worker process so that the event loop keeps its GIL, or in this thread without it). A sweep
    re-checks the plant only when it sweeps a vehicle or plant field, so 10,000 values validate
    in about a second.

    Returns
    -------
    BatchSpec
        ``spec`` as the server runs it (its scenario with the server's default duration, when it
        gives none: :func:`server.routers.deps.server_scenario`).

    Raises
    ------
    RequestError
        422 naming the field.
    """
    if spec.size > settings.max_batch_size:
        field = "monte_carlo.runs" if spec.monte_carlo is not None else "sweep.values"
        raise invalid(field, f"{spec.size} members exceed this server's limit of {settings.max_batch_size} "
                             "(QUADSAT_MAX_BATCH_SIZE)")
    scenario = server_scenario(spec.scenario, settings, "scenario.duration_s")
    if scenario is not spec.scenario:
        spec = spec.model_copy(update={"scenario": scenario})
    chunk = settings.batch_chunk_size or default_chunk_size(spec.size, workers)
    sweeps_reference = spec.sweep is not None and spec.sweep.parameter.split(".")[0] == "reference"
    members_at_once = min(chunk, spec.size)
    check_memory(estimate_memory_bytes(spec.scenario, members_at_once, batch_record_every(spec.scenario),
                                       members_at_once if sweeps_reference else 1),
                 settings, "scenario.duration_s", f"a chunk of {members_at_once} members")
    errors = checks.errors(spec) if checks is not None else member_errors(spec)
    if errors:
        raise RequestError(422, "invalid request", errors)
    return spec


BATCH_BODY_SCHEMA: dict[str, Any] = {
    "oneOf": [{"$ref": "#/components/schemas/BatchSpec"}, {"$ref": "#/components/schemas/FormationBatchSpec"}]}
"""``POST /api/batches`` takes a batch or a formation Monte Carlo."""


def openapi_components() -> dict[str, Any]:
    """The JSON schemas ``POST /api/batches`` documents beside the routes' own: the formation Monte Carlo's.

    Returns
    -------
    dict
        ``{name: schema}`` for the OpenAPI document's ``components.schemas``.
    """
    from pydantic.json_schema import models_json_schema

    _, top = models_json_schema([(FormationBatchSpec, "validation")], ref_template="#/components/schemas/{model}")
    return dict(top.get("$defs", {}))


def validate_formation_batch(spec: FormationBatchSpec, settings: Settings) -> None:
    """Refuse, before queueing, a formation Monte Carlo the server could not or would not run.

    Checks the number of draws × members, the lab flight's duration, the memory of one draw and
    that every draw's plants are possible.

    Raises
    ------
    RequestError
        422 naming the field.
    """
    flights = spec.size * spec.member_count
    if flights > settings.max_batch_size:
        raise invalid("monte_carlo.runs", f"{spec.size} draws of {spec.member_count} members are {flights} flights, "
                                          f"over this server's limit of {settings.max_batch_size} "
                                          "(QUADSAT_MAX_BATCH_SIZE)")
    try:
        from sim_core.satellite.formation_batch import nominal_scenarios

        nominal = nominal_scenarios(spec)
        duration = nominal[0].duration_s
        if duration > settings.max_duration_s:
            raise invalid("formation.lab.flight_time_budget_s",
                          f"the formation's lab flight lasts {duration:g} s, longer than this server flies "
                          f"({settings.max_duration_s:g} s, QUADSAT_MAX_DURATION_S)")
        check_memory(sum(estimate_memory_bytes(s, 1, batch_record_every(s)) for s in nominal), settings,
                     "formation.satellites", "one draw of this formation")
        check_formation_draws(spec, nominal=nominal)
    except (ValidationError, ParameterError) as exc:
        raise RequestError(422, "invalid request", error_list(exc)) from None


@router.post("", status_code=202, response_model=BatchOut, responses=QUEUE_FULL,
             summary="Queue a Monte Carlo or sweep batch (or a formation Monte Carlo)",
             openapi_extra={"requestBody": {"required": True,
                                            "content": {"application/json": {"schema": BATCH_BODY_SCHEMA}}}})
def create_batch(body: dict[str, Any] = Body(...), state: AppState = Depends(get_state)) -> BatchOut:
    """Validate every member, queue the batch and answer at once with its id (poll it for progress).

    A body with ``formation`` is a formation Monte Carlo (kind ``formation_monte_carlo``): its
    members are the draws, each flying every member of the formation as one batch."""
    if "formation" in body:
        try:
            formation = FormationBatchSpec.model_validate(body)
        except ValidationError as exc:
            raise RequestError(422, "invalid request", error_list(exc, body)) from None
        validate_formation_batch(formation, state.settings)
        return batch_out(state.batches.submit(formation))
    try:
        spec = BatchSpec.model_validate(body)
    except ValidationError as exc:
        raise RequestError(422, "invalid request", error_list(exc, body)) from None
    spec = validate_batch(spec, state.settings, state.batches.workers, state.batches.checks)
    return batch_out(state.batches.submit(spec))


@router.get("/{batch_id}", response_model=BatchOut, responses=NOT_FOUND, summary="Status, progress and summary")
async def get_batch(batch_id: str, wait_s: float = Query(
        0.0, ge=0.0, le=MAX_WAIT_S, allow_inf_nan=False,
        description="Seconds to hold the answer of a queued or running batch until its next change (a chunk "
                    f"of members stored, its status changed; at most {MAX_WAIT_S:g} s): a client learns that "
                    "the batch is done as soon as it is, without polling. 0 (default): answer at once."),
        state: AppState = Depends(get_state)) -> BatchOut:
    """Answered on the event loop when the database is a local SQLite file
    (:attr:`~server.storage.Storage.reads_without_waiting`): a progress poll then costs the
    server half the CPU of one sent to a worker thread."""
    with state.batches.changes.watch(batch_id) as changed:  # before the read: a change after it wakes the wait
        batch = await _read_batch(state, batch_id)
        if wait_s > 0 and batch is not None and batch.status in ACTIVE_BATCH_STATES:
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(changed, wait_s)
            batch = await _read_batch(state, batch_id)
    if batch is None or batch.kind not in ("monte_carlo", "sweep", FORMATION_KIND):  # other job kinds have their own routes
        raise not_found("batch", batch_id)
    return batch_out(batch, state.batches.members_in_progress(batch_id))


async def _read_batch(state: AppState, batch_id: str) -> StoredBatch | None:
    if state.storage.reads_without_waiting:
        return state.storage.get_batch(batch_id)
    return await run_in_threadpool(state.storage.get_batch, batch_id)


@router.get("/{batch_id}/runs", response_model=BatchMemberPage, responses=NOT_FOUND,
            summary="Finished members' metrics, in member order")
def get_batch_runs(batch_id: str, offset: int = Query(0, ge=0, le=10**9), limit: int = Query(100, ge=1, le=1000),
                   state: AppState = Depends(get_state)) -> BatchMemberPage:
    if state.storage.get_batch(batch_id) is None:
        raise not_found("batch", batch_id)
    members, total = state.storage.list_members(batch_id, offset, limit)
    return BatchMemberPage(batch_id=batch_id, items=[BatchMember(index=i, metrics=m) for i, m in members],
                           total=total, offset=offset, limit=limit)


@router.post("/{batch_id}/resume", status_code=202, response_model=BatchOut,
             responses={**NOT_FOUND, **QUEUE_FULL, 409: {"model": ErrorResponse,
                                                         "description": "The batch is not failed or cancelled."}},
             summary="Resume a failed or cancelled batch: compute only its missing members")
def resume_batch(batch_id: str, state: AppState = Depends(get_state)) -> BatchOut:
    """Queue the batch again. Members already stored are kept as they are; the missing ones are
    computed from the same specification, so the finished batch equals one never interrupted."""
    batch = state.storage.get_batch(batch_id)
    if batch is None:
        raise not_found("batch", batch_id)
    if not state.batches.resume(batch_id):
        raise RequestError(409, f"batch {batch_id} is {batch.status}; only a failed or cancelled batch resumes",
                           [{"field": "batch_id", "message": f"status is {batch.status}"}])
    return batch_out(state.storage.get_batch(batch_id))


@router.delete("/{batch_id}", response_model=BatchOut, responses={**NOT_FOUND, 204: {"description": "Deleted."}},
               summary="Cancel a queued or running batch; delete a finished one")
def delete_batch(batch_id: str, state: AppState = Depends(get_state)):
    """A queued or running batch is cancelled (200, its members so far are kept); a finished one
    (done, failed, cancelled) is deleted with its members (204)."""
    batch = state.storage.get_batch(batch_id)
    if batch is None:
        raise not_found("batch", batch_id)
    if batch.status in ACTIVE_BATCH_STATES and state.batches.cancel(batch_id):
        return batch_out(state.storage.get_batch(batch_id))
    state.storage.delete_batch(batch_id)
    return Response(status_code=204)
