"""Tuning as a background job of the batch machinery (:mod:`server.executor`).

A tuning job is stored in the batches table (``kind = "tuning"``, ``total`` = trials, one stored
member per finished trial, so ``done / total`` is its progress), queued on the same coordinator and
cancelled, listed and pruned like a batch. :func:`run_tuning_job` (registered in
:data:`server.executor.JOB_RUNNERS`) runs the optuna search in the coordinator thread; each
generation's candidates are flown on the executor backend (the spawned process pool or Dask) by
:func:`evaluate_job`, split into one vectorised sub-batch per worker. Cancelling stops the search
between generations and drops the generation in flight; the trials finished so far are kept. A job
a crash interrupted is searched again from its seed on restart (the same trials: the search is
deterministic), keeping the trials already stored.
"""
from __future__ import annotations

import json
import logging
import math
from typing import Any

from server.executor import JOB_RUNNERS, MAX_WORKER_LOSSES, POLL_S, BatchManager, WorkerLost
from server.storage import StoredBatch
from sim_core.errors import ParameterError
from sim_core.tuning.objectives import CandidateEvaluation
from sim_core.tuning.search import GenerationTiming, TuningProblem, TuningSpec, TuningStopped, prepare_json, tune

log = logging.getLogger("quadsat.tuning")

KIND = "tuning"


def evaluate_job(payload_json: str, start: int, stop: int, cancel: Any = None) -> dict[str, Any]:
    """Worker entry point: fly designs ``start:stop`` of a generation over the job's Monte Carlo.

    ``payload_json``: ``{"spec": TuningSpec JSON, "designs": [settings or null, ...]}``. Returns
    ``{"evaluations": [...], "timing": {...}}``.
    """
    from sim_core.controllers.registry import resolve
    from sim_core.tuning.search import evaluate_designs

    payload = json.loads(payload_json)
    problem = prepare_json(payload["spec"])
    designs = [None if d is None else resolve(d) for d in payload["designs"][start:stop]]
    evaluations, timing = evaluate_designs(problem, designs)
    return {"evaluations": [_evaluation_data(e) for e in evaluations],
            "timing": {"design_s": timing.design_s, "simulator_s": timing.simulator_s, "metrics_s": timing.metrics_s}}


def _evaluation_data(e: CandidateEvaluation) -> dict[str, Any]:
    return {"objectives": e.objectives, "spread": e.spread, "max_tilt_deg": e.max_tilt_deg,
            "violations": e.violations, "error": e.error}


def _split(n: int, parts: int) -> list[tuple[int, int]]:
    size = max(1, math.ceil(n / max(1, parts)))
    return [(a, min(a + size, n)) for a in range(0, n, size)]


def backend_evaluator(manager: BatchManager, job_id: str, spec_json: str):
    """An evaluator for :func:`~sim_core.tuning.search.tune` that flies each generation on the
    manager's backend, one sub-batch per worker, and stops when the job is cancelled."""

    def evaluate(problem: TuningProblem, designs) -> tuple[list[CandidateEvaluation], GenerationTiming]:
        backend = manager.backend
        payload = json.dumps({"spec": spec_json,
                              "designs": [None if d is None else d.model_dump(mode="json") for d in designs]})
        parts = _split(len(designs), manager.workers)
        results: dict[int, dict[str, Any]] = {}
        losses = 0
        while len(results) < len(parts):
            handles = {backend.submit(payload, a, b, None, job=evaluate_job): k
                       for k, (a, b) in enumerate(parts) if k not in results}
            pending = set(handles)
            lost = False
            try:
                while pending:
                    if manager.should_stop(job_id):
                        raise TuningStopped("cancelled")
                    done, pending = backend.wait(pending, POLL_S)
                    for handle in done:
                        try:
                            results[handles[handle]] = backend.result(handle)
                        except BaseException as exc:
                            if backend.is_worker_loss(exc):
                                lost = True
                                continue
                            raise
            finally:
                backend.cancel(pending)
            if lost:
                losses += 1
                if losses > MAX_WORKER_LOSSES:
                    raise WorkerLost(f"worker processes died {losses} times while flying one generation")
                backend.reset()
        evaluations: list[CandidateEvaluation] = []
        timing = GenerationTiming()
        for k in range(len(parts)):
            part = results[k]
            evaluations.extend(CandidateEvaluation(**e) for e in part["evaluations"])
            timing.add(GenerationTiming(**part["timing"]))
        return evaluations, timing

    return evaluate


def run_tuning_job(manager: BatchManager, job: StoredBatch) -> None:
    """Run a stored tuning job to ``done`` (result in its summary, trials as its members), ``failed``
    (with the reason) or leave it ``cancelled``."""
    storage = manager.storage
    try:
        spec = TuningSpec.model_validate_json(job.spec_json)
    except Exception as exc:
        storage.set_batch_status(job.id, "failed", only_if=("queued", "running"),
                                 error=f"stored tuning specification no longer valid: {exc}")
        return
    if not storage.set_batch_status(job.id, "running", only_if=("queued", "running"),
                                    started=job.started_at is None, count_attempt=True):
        return

    def store(first: int, records: list[dict[str, Any]]) -> None:
        from sim_core.tuning.search import json_safe

        storage.add_members(job.id, first, json_safe(records))

    try:
        result = tune(spec, evaluate=backend_evaluator(manager, job.id, job.spec_json), on_generation=store,
                      should_stop=lambda: manager.should_stop(job.id))
    except TuningStopped:
        return  # cancelled (status already says so) or the server is stopping (resumes on restart)
    except ParameterError as exc:
        storage.set_batch_status(job.id, "failed", only_if=("running",), error=f"{exc.field}: {exc.message}")
        return
    except WorkerLost as exc:
        storage.set_batch_status(job.id, "failed", only_if=("running",), error=str(exc))
        return
    summary = {k: v for k, v in result.items() if k != "trials"}
    storage.set_batch_status(job.id, "done", only_if=("running",), summary=summary)


JOB_RUNNERS[KIND] = run_tuning_job
