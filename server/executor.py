"""Batch execution: chunks of a :class:`~sim_core.uncertainty.BatchSpec` on a local process pool or a
Dask cluster, with progress, cancellation and crash recovery.

The unit of work on both executors is :func:`sim_core.uncertainty.run_chunk` on a slice of the
members (a vectorised sub-batch). It is deterministic for a slice, so the same seed gives the same
members and the same results wherever a chunk runs, and a resumed batch equals an uninterrupted one.

One coordinator thread runs the queued batches in order: it submits every unfinished chunk, stores
each chunk's members as it finishes (so finished work is never lost), and updates ``done`` as it
goes. A worker that dies (killed, out of memory) breaks the local pool: the coordinator keeps what
had finished, starts a fresh pool and resubmits the unfinished chunks, and marks the batch failed
after :data:`MAX_WORKER_LOSSES` such losses. On start-up, batches left queued or running by a crash
are resumed the same way.
"""
from __future__ import annotations

import asyncio
import concurrent.futures as cf
import contextlib
import logging
import math
import multiprocessing
import os
import queue
import threading
import time
import uuid
from collections.abc import AsyncIterator, Awaitable, Callable, Iterable
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from sim_core.errors import ParameterError
from sim_core.uncertainty import BatchSpec

from server.settings import Settings
from server.storage import ACTIVE_BATCH_STATES, Storage, StoredBatch

log = logging.getLogger("quadsat.executor")

MAX_CHUNK_SIZE = 256
CHUNKS_PER_WORKER = 4
MAX_WORKER_LOSSES = 3
POLL_S = 0.2
SLOT_POLL_S = 0.005  # how often a waiting run looks whether the simulator is free (s)
SLOT_DISCONNECT_CHECK_S = 0.1  # and whether its client is still there (s)


class QueueFull(RuntimeError):
    """Too many batches queued or running."""


class WorkerLost(RuntimeError):
    """Worker processes kept dying while a batch ran."""


def cpu_count() -> int:
    """CPUs this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def chunk_ranges(total: int, chunk_size: int) -> list[tuple[int, int]]:
    """``[(start, stop), …]`` covering ``range(total)`` in chunks of ``chunk_size``."""
    return [(start, min(start + chunk_size, total)) for start in range(0, total, chunk_size)]


def default_chunk_size(total: int, workers: int) -> int:
    """A few chunks per worker (for progress and balance), each still a vectorised batch."""
    return max(1, min(MAX_CHUNK_SIZE, math.ceil(total / (max(1, workers) * CHUNKS_PER_WORKER))))


def run_chunk_job(spec_json: str, start: int, stop: int) -> list[dict[str, Any]]:
    """Worker entry point: members ``start:stop`` of the batch given as JSON, their metrics."""
    from sim_core.uncertainty import run_chunk

    return run_chunk(BatchSpec.model_validate_json(spec_json), start, stop)


def _init_local_worker(threads: int) -> None:
    # Each pool process gets its share of the cores for numba's parallel loop.
    import numba

    numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))


class LocalBackend:
    """Chunks on a :class:`concurrent.futures.ProcessPoolExecutor` (spawned processes)."""

    name = "local"

    def __init__(self, workers: int | None = None) -> None:
        self.workers = workers or cpu_count()
        self._threads = max(1, cpu_count() // self.workers)
        self._pool: cf.ProcessPoolExecutor | None = None
        self._lock = threading.Lock()

    def _ensure(self) -> cf.ProcessPoolExecutor:
        with self._lock:
            if self._pool is None:
                # spawn: forking a process that runs OpenMP/numba threads, uvicorn and viser is unsafe.
                self._pool = cf.ProcessPoolExecutor(self.workers, mp_context=multiprocessing.get_context("spawn"),
                                                    initializer=_init_local_worker, initargs=(self._threads,))
            return self._pool

    def submit(self, spec_json: str, start: int, stop: int) -> cf.Future:
        return self._ensure().submit(run_chunk_job, spec_json, start, stop)

    def wait(self, handles: set, timeout: float) -> tuple[set, set]:
        done, pending = cf.wait(handles, timeout=timeout, return_when=cf.FIRST_COMPLETED)
        return set(done), set(pending)

    def result(self, handle: cf.Future) -> list[dict[str, Any]]:
        return handle.result()

    def cancel(self, handles: Iterable[cf.Future]) -> None:
        for h in handles:
            h.cancel()

    @staticmethod
    def is_worker_loss(exc: BaseException) -> bool:
        return isinstance(exc, BrokenProcessPool)

    def worker_pids(self) -> list[int]:
        """Process ids of the pool's workers (empty before the first chunk)."""
        with self._lock:
            processes = getattr(self._pool, "_processes", None) or {}
            return [p.pid for p in list(processes.values()) if p.pid is not None]

    def reset(self) -> None:
        """Drop a broken pool; the next chunk starts a fresh one."""
        self._shutdown()

    def _shutdown(self) -> None:
        with self._lock:
            pool, self._pool = self._pool, None
        if pool is None:
            return
        processes = list((getattr(pool, "_processes", None) or {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        # A chunk can run for minutes; what it had not stored is redone on resume, so stop it now.
        for process in processes:
            if process.is_alive():
                process.terminate()
        for process in processes:
            process.join(timeout=5)

    def close(self) -> None:
        self._shutdown()


class DaskBackend:
    """Chunks on a Dask distributed cluster through ``Client.submit``.

    Parameters
    ----------
    address : str, optional
        Scheduler address (``tcp://host:8786``); without one, a :class:`distributed.LocalCluster` of
        ``workers`` single-threaded processes is started for this server.
    """

    name = "dask"

    def __init__(self, address: str | None = None, workers: int | None = None) -> None:
        from distributed import Client, LocalCluster

        self._cluster = None
        if address:
            self.client = Client(address, timeout="20s")
        else:
            self._cluster = LocalCluster(n_workers=workers or cpu_count(), threads_per_worker=1, processes=True,
                                         dashboard_address=None)
            self.client = Client(self._cluster)
        self.workers = max(1, len(self.client.scheduler_info().get("workers", {})) or (workers or 1))

    def submit(self, spec_json: str, start: int, stop: int):
        return self.client.submit(run_chunk_job, spec_json, start, stop, pure=False,
                                  key=f"quadsat-chunk-{start}-{stop}-{uuid.uuid4().hex[:12]}")

    def wait(self, handles: set, timeout: float) -> tuple[set, set]:
        deadline = time.monotonic() + timeout
        while True:
            done = {h for h in handles if h.done()}
            if done or time.monotonic() >= deadline:
                return done, handles - done
            time.sleep(0.02)

    def result(self, handle) -> list[dict[str, Any]]:
        return handle.result()

    def cancel(self, handles: Iterable) -> None:
        handles = list(handles)
        if handles:
            self.client.cancel(handles)

    @staticmethod
    def is_worker_loss(exc: BaseException) -> bool:
        from distributed import KilledWorker

        return isinstance(exc, KilledWorker)

    def reset(self) -> None:
        """The scheduler reschedules work of lost workers itself."""

    def close(self) -> None:
        self.client.close()
        if self._cluster is not None:
            self._cluster.close()


def make_backend(settings: Settings):
    """The backend ``settings.executor`` names."""
    if settings.executor == "dask":
        return DaskBackend(settings.dask_scheduler_address, settings.workers)
    return LocalBackend(settings.workers)


class BatchManager:
    """Queue, run, cancel and recover batches (see the module docstring).

    Parameters
    ----------
    storage : Storage
    settings : Settings
    backend : optional
        A ready backend (tests); by default one is made from ``settings`` on the first batch.
    """

    def __init__(self, storage: Storage, settings: Settings, backend=None) -> None:
        self.storage = storage
        self.settings = settings
        self._backend = backend
        self._backend_lock = threading.Lock()
        self._queue: queue.Queue[str | None] = queue.Queue()
        self._cancelled: set[str] = set()
        self._submit_lock = threading.Lock()
        self._stopping = threading.Event()
        self._thread: threading.Thread | None = None

    # --- life cycle ---------------------------------------------------------------------------
    def start(self) -> list[str]:
        """Start the coordinator and requeue batches a crash left queued or running; their ids."""
        recovered = [b.id for b in self.storage.list_batches(ACTIVE_BATCH_STATES)]
        for batch_id in recovered:
            log.info("resuming batch %s left unfinished by the previous server", batch_id)
            self._queue.put(batch_id)
        self._thread = threading.Thread(target=self._loop, name="quadsat-batches", daemon=True)
        self._thread.start()
        return recovered

    def stop(self, timeout: float = 30.0) -> None:
        """Stop after the current poll; unfinished batches stay queued/running and resume on restart."""
        self._stopping.set()
        self._queue.put(None)
        if self._thread is not None:
            self._thread.join(timeout)
        with self._backend_lock:
            backend, self._backend = self._backend, None
        if backend is not None:
            backend.close()

    @property
    def backend(self):
        """The executor backend (created on first use)."""
        with self._backend_lock:
            if self._backend is None:
                self._backend = make_backend(self.settings)
            return self._backend

    @property
    def workers(self) -> int:
        if self._backend is not None:
            return self._backend.workers
        return self.settings.workers or cpu_count()

    # --- requests -----------------------------------------------------------------------------
    def submit(self, spec: BatchSpec) -> StoredBatch:
        """Queue a validated batch.

        Raises
        ------
        QueueFull
            When ``max_queued_jobs`` batches are already queued or running.
        """
        chunk = self.settings.batch_chunk_size or default_chunk_size(spec.size, self.workers)
        with self._submit_lock:
            active = self.storage.count_active_batches()
            if active >= self.settings.max_queued_jobs:
                raise QueueFull(f"{active} batches are queued or running (limit {self.settings.max_queued_jobs})")
            batch = self.storage.add_batch(uuid.uuid4().hex, kind="monte_carlo" if spec.monte_carlo else "sweep",
                                           spec_json=spec.model_dump_json(), total=spec.size, chunk_size=chunk,
                                           executor=self.settings.executor)
        self._queue.put(batch.id)
        return batch

    def cancel(self, batch_id: str) -> bool:
        """Cancel a queued or running batch (finished members are kept); False if it was not active."""
        changed = self.storage.set_batch_status(batch_id, "cancelled", only_if=ACTIVE_BATCH_STATES,
                                                error="cancelled by request")
        if changed:
            self._cancelled.add(batch_id)
        return changed

    # --- coordinator --------------------------------------------------------------------------
    def _loop(self) -> None:
        while not self._stopping.is_set():
            batch_id = self._queue.get()
            if batch_id is None or self._stopping.is_set():
                return
            try:
                self._run(batch_id)
            except Exception:  # the coordinator must outlive any one batch
                log.exception("batch %s: coordinator error", batch_id)
                self.storage.set_batch_status(batch_id, "failed", only_if=ACTIVE_BATCH_STATES,
                                              error="internal error while running the batch (see the server log)")

    def _run(self, batch_id: str) -> None:
        batch = self.storage.get_batch(batch_id)
        if batch is None or batch.status not in ACTIVE_BATCH_STATES:
            return
        try:
            BatchSpec.model_validate_json(batch.spec_json)
        except Exception as exc:
            self.storage.set_batch_status(batch_id, "failed", only_if=ACTIVE_BATCH_STATES,
                                          error=f"stored batch specification no longer valid: {exc}")
            return
        if not self.storage.set_batch_status(batch_id, "running", only_if=ACTIVE_BATCH_STATES,
                                             started=batch.started_at is None, count_attempt=True):
            return
        try:
            finished = self._execute(batch)
        except WorkerLost as exc:
            self.storage.set_batch_status(batch_id, "failed", only_if=("running",), error=str(exc))
            return
        except ParameterError as exc:
            self.storage.set_batch_status(batch_id, "failed", only_if=("running",), error=f"{exc.field}: {exc.reason}")
            return
        except Exception as exc:
            log.exception("batch %s failed", batch_id)
            self.storage.set_batch_status(batch_id, "failed", only_if=("running",),
                                          error=f"{type(exc).__name__}: {exc}")
            return
        if not finished:
            return  # cancelled, or the server is stopping (then it resumes on restart)
        from sim_core.uncertainty import summarize

        summary = summarize(self.storage.member_metrics(batch_id))
        self.storage.set_batch_status(batch_id, "done", only_if=("running",), summary=summary)

    def _execute(self, batch: StoredBatch) -> bool:
        """Run every unfinished chunk; True when all members are stored."""
        chunks = chunk_ranges(batch.total, batch.chunk_size)
        losses = 0
        backend = self.backend
        while True:
            stored = self.storage.finished_members(batch.id)
            todo = [(a, b) for a, b in chunks if any(i not in stored for i in range(a, b))]
            if not todo:
                return True
            handles = {backend.submit(batch.spec_json, a, b): (a, b) for a, b in todo}
            pending = set(handles)
            lost = False
            try:
                while pending:
                    if self._stopping.is_set() or batch.id in self._cancelled:
                        return False
                    done, pending = backend.wait(pending, POLL_S)
                    for handle in done:
                        try:
                            metrics = backend.result(handle)
                        except BaseException as exc:
                            if backend.is_worker_loss(exc):
                                lost = True
                                continue
                            raise
                        start, _ = handles[handle]
                        self.storage.add_members(batch.id, start, metrics)
            finally:
                backend.cancel(pending)
            if lost:
                losses += 1
                kept = len(self.storage.finished_members(batch.id))
                if losses > MAX_WORKER_LOSSES:
                    raise WorkerLost(f"worker processes died {losses} times; {kept} of {batch.total} members "
                                     "finished and were kept")
                log.warning("batch %s: a worker process died; %d members kept, resubmitting the rest", batch.id, kept)
                backend.reset()
                self.storage.set_batch_status(batch.id, "running", only_if=("running",), count_attempt=True)


class ClientGone(RuntimeError):
    """The client of a waiting run disconnected before the simulator was free."""


class RunSlots:
    """Serialises single runs in the API process and bounds how many may wait, and for how long.

    One simulation at a time already uses every core (numba's parallel loop); more waiting than
    ``max_waiting`` is refused (HTTP 429) instead of queueing without bound, and so is a wait
    longer than ``wait_s``. Use it as ``with slots:`` from a worker thread, or as ``async with
    slots.slot(disconnected):`` from the event loop, which holds no thread while it waits and
    gives up (:class:`ClientGone`) when ``await disconnected()`` says the client left.

    Parameters
    ----------
    max_waiting : int
        Requests that may wait while one runs.
    wait_s : float
        Longest wait for the simulator (s).
    """

    def __init__(self, max_waiting: int, wait_s: float = 60.0) -> None:
        self.max_waiting = max_waiting
        self.wait_s = wait_s
        self._lock = threading.Lock()
        self._count_lock = threading.Lock()
        self._waiting = 0

    def _enter_queue(self) -> None:
        with self._count_lock:
            if self._waiting >= self.max_waiting + 1:
                raise QueueFull(f"{self._waiting} runs are in progress or waiting (limit {self.max_waiting})")
            self._waiting += 1

    def _leave_queue(self) -> None:
        with self._count_lock:
            self._waiting -= 1

    def _timed_out(self) -> QueueFull:
        return QueueFull(f"the simulator stayed busy for {self.wait_s:g} s (QUADSAT_RUN_WAIT_S)")

    def __enter__(self) -> RunSlots:
        self._enter_queue()
        if not self._lock.acquire(timeout=self.wait_s):
            self._leave_queue()
            raise self._timed_out()
        return self

    def __exit__(self, *exc) -> None:
        self._lock.release()
        self._leave_queue()

    @contextlib.asynccontextmanager
    async def slot(self, disconnected: Callable[[], Awaitable[bool]] | None = None) -> AsyncIterator[None]:
        """Wait on the event loop for the simulator; see the class docstring."""
        self._enter_queue()
        try:
            deadline = time.monotonic() + self.wait_s
            next_check = 0.0
            while not self._lock.acquire(blocking=False):
                now = time.monotonic()
                if now >= deadline:
                    raise self._timed_out()
                if disconnected is not None and now >= next_check:
                    if await disconnected():
                        raise ClientGone("the client disconnected while its run waited")
                    next_check = now + SLOT_DISCONNECT_CHECK_S
                await asyncio.sleep(SLOT_POLL_S)
            try:
                if disconnected is not None and await disconnected():
                    raise ClientGone("the client disconnected before its run started")
                yield
            finally:
                self._lock.release()
        finally:
            self._leave_queue()
