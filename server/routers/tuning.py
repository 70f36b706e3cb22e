"""Tuning: ``POST /api/tuning`` queues a search over a controller's settings (a background job of the
batch machinery, :mod:`server.tuning_jobs`); progress, result, a point as a scenario, cancel."""
from __future__ import annotations

import uuid
from datetime import datetime
from typing import Any

from fastapi import APIRouter, Depends, Query, Response
from pydantic import BaseModel, Field

from server.executor import QueueFull
from server.routers.deps import (ERRORS, NOT_FOUND, QUEUE_FULL, AppState, check_memory, get_state, invalid,
                                 not_found, server_scenario)
from server.schemas import BatchStatus
from server.storage import ACTIVE_BATCH_STATES, StoredBatch
from server.tuning_jobs import KIND
from sim_core.simulate import estimate_memory_bytes
from sim_core.tuning.search import TuningSpec, pick, prepare, scenario_with

router = APIRouter(prefix="/api/tuning", tags=["tuning"], responses={k: ERRORS[k] for k in (401, 413, 422)})


class TuningOut(BaseModel):
    """A tuning job: status, progress and, once done, the result (as ``quadsat tune --out`` writes it)."""

    id: str
    status: BatchStatus
    done: int = Field(..., description="Trials flown and stored.")
    total: int = Field(..., description="Trials asked for.")
    progress: float = Field(..., ge=0, le=1)
    executor: str
    attempts: int
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    error: str | None = None
    result: dict[str, Any] | None = Field(None, description="pareto, default, trials, objectives, search_space, ... "
                                                            "(when done).")
    trials: list[dict[str, Any]] | None = Field(None, description="Trials finished so far (while running).")


def _job(state: AppState, job_id: str) -> StoredBatch:
    job = state.storage.get_batch(job_id)
    if job is None or job.kind != KIND:
        raise not_found("tuning job", job_id)
    return job


def tuning_out(state: AppState, job: StoredBatch, with_trials: bool = True) -> TuningOut:
    trials = state.storage.member_metrics(job.id) if with_trials else None
    result = None
    if job.status == "done" and job.summary is not None:
        result = {**job.summary, "trials": trials or []}
        trials = None
    return TuningOut(id=job.id, status=job.status, done=job.done, total=job.total,
                     progress=job.done / job.total if job.total else 1.0, executor=job.executor,
                     attempts=job.attempts, created_at=job.created_at, started_at=job.started_at,
                     finished_at=job.finished_at, error=job.error or None, result=result, trials=trials)


def validate_tuning(spec: TuningSpec, state: AppState) -> TuningSpec:
    """Refuse, before queueing, a search the server could not or would not run (422 naming the field).

    Returns
    -------
    TuningSpec
        ``spec`` as the server runs it (its scenario with the server's default duration, when it
        gives none).

    Raises
    ------
    RequestError or ParameterError
    """
    settings = state.settings
    scenario = server_scenario(spec.scenario, settings, "scenario.duration_s")
    if scenario is not spec.scenario:
        spec = spec.model_copy(update={"scenario": scenario})
    problem = prepare(spec)  # ParameterError -> 422 naming objectives[i], parameters.<name>, ...
    members = (spec.population_size + 1) * problem.monte_carlo.runs
    if members > settings.max_batch_size:
        raise invalid("population", f"{spec.population_size} candidates × {problem.monte_carlo.runs} plants = "
                                    f"{members} members in one generation exceed this server's limit of "
                                    f"{settings.max_batch_size} (QUADSAT_MAX_BATCH_SIZE)")
    check_memory(estimate_memory_bytes(spec.scenario, members, problem.record_every), settings,
                 "population", f"a generation of {members} members")
    return spec


@router.post("", status_code=202, response_model=TuningOut, responses=QUEUE_FULL,
             summary="Queue a tuning search (Pareto front of the objectives over a seeded Monte Carlo)")
def create_tuning(spec: TuningSpec, state: AppState = Depends(get_state)) -> TuningOut:
    """Check the search (objectives, search space, ranges, limits), queue it and answer at once with its
    id; poll ``GET /api/tuning/{id}`` for progress and the result."""
    spec = validate_tuning(spec, state)
    manager = state.batches
    active = state.storage.count_active_batches()
    if active >= state.settings.max_queued_jobs:
        raise QueueFull(f"{active} batches or tuning jobs are queued or running (limit {state.settings.max_queued_jobs})")
    job = state.storage.add_batch(uuid.uuid4().hex, kind=KIND, spec_json=spec.model_dump_json(), total=spec.trials,
                                  chunk_size=spec.population_size, executor=state.settings.executor)
    manager.enqueue(job.id)
    return tuning_out(state, job, with_trials=False)


@router.get("/{job_id}", response_model=TuningOut, responses=NOT_FOUND, summary="Status, progress and result")
def get_tuning(job_id: str, state: AppState = Depends(get_state)) -> TuningOut:
    return tuning_out(state, _job(state, job_id))


@router.get("/{job_id}/scenario", responses=NOT_FOUND,
            summary="The job's scenario with a point of the front as its controller (fly, compare or export it)")
def get_tuning_scenario(job_id: str, point: str = Query("knee", max_length=16,
                                                        description="Point number on the front, or 'knee'."),
                        state: AppState = Depends(get_state)) -> dict[str, Any]:
    job = _job(state, job_id)
    if job.status != "done" or job.summary is None:
        raise invalid("point", f"the tuning job is {job.status}; its front exists once it is done")
    result = job.summary
    chosen = pick(result, point if point == "knee" else _index(point))
    return {"point": result["pareto"].index(chosen), "trial": chosen["trial"], "objectives": chosen["objectives"],
            "scenario": scenario_with(result, chosen)}


def _index(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise invalid("point", f"a point number or 'knee', got {text!r}") from None


@router.delete("/{job_id}", response_model=TuningOut, responses={**NOT_FOUND, 204: {"description": "Deleted."}},
               summary="Cancel a queued or running tuning job; delete a finished one")
def delete_tuning(job_id: str, state: AppState = Depends(get_state)):
    """A queued or running job is cancelled (200; the trials flown so far are kept); a finished one is
    deleted with its trials (204)."""
    job = _job(state, job_id)
    if job.status in ACTIVE_BATCH_STATES and state.batches.cancel(job_id):
        return tuning_out(state, _job(state, job_id))
    state.storage.delete_batch(job_id)
    return Response(status_code=204)
