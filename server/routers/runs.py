"""Single runs: ``POST /api/runs`` simulates a scenario and stores it; list, read, series, delete."""
from __future__ import annotations

import io
import json
import logging
import math
import threading
import time
import uuid
from collections.abc import Callable
from typing import Literal

import numpy as np
from fastapi import APIRouter, BackgroundTasks, Depends, Query, Request, Response
from starlette.concurrency import run_in_threadpool

from server.executor import ClientGone
from server.routers.deps import (ERRORS, NOT_FOUND, QUEUE_FULL, AppState, RequestError, check_memory, get_state,
                                 not_found, server_scenario)
from server.schemas import ErrorResponse, RunOut, RunPage, RunSummary, SeriesOut, json_safe
from server.storage import SeriesNotStored, Storage, StoredRun
from sim_core.scenario import Scenario
from sim_core.simulate import SERIES_COLUMNS, estimate_memory_bytes, simulate

router = APIRouter(prefix="/api/runs", tags=["runs"], responses={k: ERRORS[k] for k in (401, 413, 422)})
log = logging.getLogger("quadsat.api")


def _summary(run: StoredRun) -> RunSummary:
    return RunSummary(id=run.id, name=run.name, status=run.status, created_at=run.created_at,
                      wall_time_s=run.wall_time_s, metrics=run.metrics)


def _out(run: StoredRun) -> RunOut:
    return RunOut(**_summary(run).model_dump(), scenario=run.scenario, controller=run.controller,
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


TIMED_PHASES = ("wait", "simulate", "metrics", "insert")


def server_timing(timings: dict[str, float], total_s: float) -> str:
    """``Server-Timing`` header value (durations in ms) of a run's phases and of the whole handler."""
    parts = [f"{name};dur={timings[name] * 1e3:.2f}" for name in TIMED_PHASES if name in timings]
    return ", ".join(parts + [f"total;dur={total_s * 1e3:.2f}"])


@router.post("", status_code=201, response_model=RunOut, responses=QUEUE_FULL,
             summary="Simulate a scenario and store the run")
async def create_run(scenario: Scenario, request: Request, background: BackgroundTasks,
                     state: AppState = Depends(get_state)) -> Response:
    """Run the scenario now and answer with its id, status and metrics once the run is stored.

    The series is stored at the physics rate, thinned to at most ``QUADSAT_MAX_SERIES_ROWS`` rows
    for long runs (``record_every`` says by how much); metrics always use every physics step.
    The run waits on the event loop for the simulator (at most ``QUADSAT_RUN_WAIT_S``, else 429)
    and is not computed if its client has gone; the live view gets it after the answer is sent.
    The run's row is committed before the answer; its series is written by the storage's writer
    thread just after (a read of the series waits for it). The ``Server-Timing`` header gives the
    handler's phases in ms (wait for the simulator, simulate, metrics, insert, total).
    """
    start = time.perf_counter()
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


@router.get("", response_model=RunPage, summary="Stored runs, newest first")
def list_runs(offset: int = Query(0, ge=0, le=10**9), limit: int = Query(50, ge=1, le=500),
              state: AppState = Depends(get_state)) -> RunPage:
    runs, total = state.storage.list_runs(offset, limit)
    return RunPage(items=[_summary(r) for r in runs], total=total, offset=offset, limit=limit)


@router.get("/{run_id}", response_model=RunOut, responses=NOT_FOUND, summary="One stored run")
def get_run(run_id: str, state: AppState = Depends(get_state)) -> RunOut:
    run = state.storage.get_run(run_id)
    if run is None:
        raise not_found("run", run_id)
    return _out(run)


@router.get("/{run_id}/series", response_model=SeriesOut, summary="The run's time series (JSON or CSV)",
            responses={**NOT_FOUND, 503: {"model": ErrorResponse, "description": "The series is not stored yet."},
                       200: {"content": {"text/csv": {}, "application/json": {}},
                                          "description": "One row per stored step."}})
def get_series(run_id: str, format: Literal["json", "csv"] = Query("json", description="json or csv"),
               state: AppState = Depends(get_state)) -> Response:
    try:
        found = state.storage.run_series(run_id)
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


@router.delete("/{run_id}", status_code=204, responses=NOT_FOUND, summary="Delete a stored run")
def delete_run(run_id: str, state: AppState = Depends(get_state)) -> Response:
    if not state.storage.delete_run(run_id):
        raise not_found("run", run_id)
    return Response(status_code=204)
