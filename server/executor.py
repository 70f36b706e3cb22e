"""Batch execution: chunks of a :class:`~sim_core.uncertainty.BatchSpec` on a local process pool or a
Dask cluster, with progress, cancellation and crash recovery.

The unit of work on both executors is :func:`sim_core.uncertainty.run_chunk` on a slice of the
members (a vectorised sub-batch). It is deterministic for a slice, so the same seed gives the same
members and the same results wherever a chunk runs, and a resumed batch equals an uninterrupted one.

One coordinator thread runs the queued batches in order: it submits every unfinished chunk, stores
each chunk's members as it finishes (so finished work is never lost), and updates ``done`` as it
goes. A worker that dies (killed, out of memory) breaks the local pool, and a lost Dask scheduler
cancels the client's futures: the coordinator keeps what had finished, starts a fresh pool (or waits
for the client to reconnect) and resubmits the unfinished chunks, and marks the batch failed after
:data:`MAX_WORKER_LOSSES` such losses, or when no chunk finishes for ``QUADSAT_BATCH_STALL_S``
(no Dask worker left, say). On start-up, batches left queued or running by a crash are resumed the
same way; a failed or cancelled batch resumes on request (``POST /api/batches/{id}/resume``), and
only its missing members are computed.

Cancelling a running batch raises a cancel signal (a flag file for the local pool, a Dask
``Event`` on a cluster) that each chunk checks about every :data:`CANCEL_CHECK_WALL_S` of computing
(:func:`cancel_check_s`), so the workers stop within about a second, not at the end of their chunk.

Pool workers watch their parent: when the server dies (even by ``kill -9``) they exit within
:data:`PARENT_WATCH_S`, and with them the pool's resource tracker.
"""
from __future__ import annotations

import asyncio
import concurrent.futures as cf
import contextlib
import dataclasses
import functools
import logging
import math
import multiprocessing
import os
import queue
import shutil
import tempfile
import threading
import time
import uuid
from collections.abc import AsyncIterator, Awaitable, Callable, Iterable
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from server.batch_changes import BatchChanges
from sim_core.errors import ParameterError
from sim_core.simulate import SimulationStopped, chunk_control_steps
from sim_core.uncertainty import BatchSpec, member_record_every

from server.settings import Settings
from server.storage import ACTIVE_BATCH_STATES, Storage, StoredBatch

log = logging.getLogger("quadsat.executor")

MAX_CHUNK_SIZE = 256
CHUNKS_PER_WORKER = 4
MAX_WORKER_LOSSES = 3
POLL_S = 0.2
CANCEL_CHECK_S = 1.0  # fewest simulated seconds between two looks at a chunk's cancel signal
CANCEL_CHECK_WALL_S = 0.5  # about how long a chunk computes between two looks (s)
SLOW_VEHICLE_STEPS_PER_S = 3e6  # one thread's speed, a third of PD's (9 M/s measured), so looks come sooner
PARENT_WATCH_S = 0.5  # how often a pool worker checks that the server that started it is alive (s)
RECONNECT_WAIT_S = 30.0  # longest wait for a Dask client to reconnect to its scheduler before resubmitting
SLOT_POLL_S = 0.005  # how often a waiting run looks whether the simulator is free (s)
SLOT_DISCONNECT_CHECK_S = 0.1  # and whether its client is still there (s)


class QueueFull(RuntimeError):
    """Too many batches queued or running."""


class WorkerLost(RuntimeError):
    """Worker processes kept dying while a batch ran."""


class BatchStalled(RuntimeError):
    """No chunk finished within ``QUADSAT_BATCH_STALL_S``."""


class CancelFlag:
    """A cancel signal a local pool worker can read: a file that exists once the batch is cancelled."""

    def __init__(self, path: str) -> None:
        self.path = path

    def is_set(self) -> bool:
        return os.path.exists(self.path)


class ChunkProgress:
    """How far a local pool worker's chunk has simulated: a small file beside its cancel flag.

    The worker writes the fraction of the scenario's duration it has simulated (every
    :data:`CANCEL_CHECK_S` of simulated time, when it looks at the cancel flag); the coordinator reads
    it while the chunk runs, so a batch's progress moves before its first chunk finishes.
    """

    def __init__(self, path: str) -> None:
        self.path = path

    def write(self, fraction: float) -> None:
        tmp = f"{self.path}.tmp"
        with open(tmp, "w") as f:
            f.write(f"{fraction:.6f}")
        os.replace(tmp, self.path)

    def read(self) -> float:
        try:
            with open(self.path) as f:
                return min(1.0, max(0.0, float(f.read() or 0.0)))
        except (OSError, ValueError):
            return 0.0


class DaskCancelEvent:
    """A cancel signal a Dask worker can read: a named :class:`distributed.Event` on the scheduler."""

    def __init__(self, name: str) -> None:
        self.name = name

    def is_set(self) -> bool:
        from distributed import Event

        try:
            return Event(self.name).is_set()
        except Exception:  # scheduler unreachable: keep computing; the coordinator decides
            return False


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


def cancel_check_s(physics_rate_hz: float, members: int, threads: int = 1) -> float:
    """Simulated seconds a chunk computes between two looks at its cancel signal.

    About :data:`CANCEL_CHECK_WALL_S` of computing at a pessimistic :data:`SLOW_VEHICLE_STEPS_PER_S`
    per thread, and at least :data:`CANCEL_CHECK_S`. Each look splits the compiled loop, and every
    split copies the chunk's records once more (a tenth of a PD chunk's time when it looked every
    simulated second); a chunk of a 10 s batch mostly runs in one go and a 600 s one still looks
    every few seconds.
    """
    vehicle_steps_per_simulated_s = max(1.0, physics_rate_hz * members)
    return max(CANCEL_CHECK_S, CANCEL_CHECK_WALL_S * SLOW_VEHICLE_STEPS_PER_S * max(1, threads)
               / vehicle_steps_per_simulated_s)


def run_chunk_job(spec_json: str, start: int, stop: int, cancel: CancelFlag | DaskCancelEvent | None = None
                  ) -> list[dict[str, Any]]:
    """Worker entry point: members ``start:stop`` of the batch given as JSON, their metrics.

    With ``cancel``, the chunk looks at the signal after every :func:`cancel_check_s` of simulated
    time and stops (raising :class:`~sim_core.simulate.SimulationStopped`) once it is set.
    """
    import numba

    from sim_core.uncertainty import run_chunk

    spec = BatchSpec.model_validate_json(spec_json)
    if cancel is None:
        return run_chunk(spec, start, stop)
    look_every_s = cancel_check_s(spec.scenario.physics_rate_hz, stop - start, numba.get_num_threads())
    if not isinstance(cancel, CancelFlag):  # a Dask event: progress comes from finished chunks only
        return run_chunk(spec, start, stop, chunk_s=look_every_s, should_stop=cancel.is_set)
    progress = ChunkProgress(f"{cancel.path}.{start}.progress")
    looks = [0]
    scenario = spec.scenario
    duration = scenario.duration_s
    # The loop looks after each of its chunks, which the reference's memory cap can make shorter
    # than look_every_s: progress counts the chunk it really computes, or it would reach its cap early.
    sweeps_reference = spec.sweep is not None and spec.sweep.parameter.split(".")[0] == "reference"
    done_per_look_s = chunk_control_steps(scenario, member_record_every(scenario),
                                          stop - start if sweeps_reference else 1,
                                          look_every_s) / scenario.control_rate_hz

    def look() -> bool:
        looks[0] += 1
        progress.write(min(0.99, looks[0] * done_per_look_s / duration))
        return cancel.is_set()

    return run_chunk(spec, start, stop, chunk_s=look_every_s, should_stop=look)


FORMATION_KIND = "formation_monte_carlo"
"""Kind of a stored formation Monte Carlo (:class:`sim_core.satellite.formation_batch.FormationBatchSpec`):
its members are the draws (each flies every member of the formation), its chunks run
:func:`run_formation_chunk_job`."""


def run_formation_chunk_job(spec_json: str, start: int, stop: int,
                            cancel: CancelFlag | DaskCancelEvent | None = None) -> list[dict[str, Any]]:
    """Worker entry point of a formation Monte Carlo: draws ``start:stop`` (every member of each
    flown as one batch), each draw's record.

    With ``cancel``, the chunk looks at the signal every :func:`cancel_check_s` of simulated time
    and stops (raising :class:`~sim_core.simulate.SimulationStopped`) once it is set.

    Parameters
    ----------
    spec_json : str
        The :class:`~sim_core.satellite.formation_batch.FormationBatchSpec` as JSON.
    start, stop : int
        Draws.
    cancel : CancelFlag or DaskCancelEvent, optional

    Returns
    -------
    list of dict
        :func:`sim_core.satellite.formation_batch.draw_metrics` per draw.
    """
    import numba

    from sim_core.satellite.formation_batch import FormationBatchSpec, run_formation_chunk

    spec = FormationBatchSpec.model_validate_json(spec_json)
    if cancel is None:
        return run_formation_chunk(spec, start, stop)
    rate = spec.physics_rate_hz or 1000.0
    look_every_s = cancel_check_s(rate, (stop - start) * spec.member_count, numba.get_num_threads())
    return run_formation_chunk(spec, start, stop, chunk_s=look_every_s, should_stop=cancel.is_set)


@dataclasses.dataclass(frozen=True)
class BatchKind:
    """How the coordinator runs a kind of batch in chunks of members.

    Attributes
    ----------
    validate : callable
        The stored specification's JSON -> the specification (raises when it is no longer valid).
    job : callable
        The chunk job (:func:`run_chunk_job` or another kind's entry point, same arguments).
    chunk_part : callable or None
        Runs in the worker beside the chunk: its members' metrics (as stored) -> the chunk's
        part of the summary (picklable; a module-level function); None: the members themselves.
    combine : callable
        Every chunk's part, in member order -> the batch's summary.
    summarize : callable
        Every member's metrics read back from storage, in member order -> the batch's summary
        (a resumed execution, which computed only some of the chunks).
    """

    validate: Callable[[str], Any]
    job: Callable[..., Any]
    chunk_part: Callable[[list[dict[str, Any]]], Any] | None
    combine: Callable[[list[Any]], dict]
    summarize: Callable[[list[dict[str, Any]]], dict]


def _combine_formation_draws(parts: list[list[dict[str, Any]]]) -> dict:
    """A formation Monte Carlo's summary from its chunks' draws (the summary counts labels found in all draws)."""
    from sim_core.satellite.formation_batch import summarize_formation_draws

    return summarize_formation_draws([record for part in parts for record in part])


def _batch_kind(kind: str) -> BatchKind:
    """The :class:`BatchKind` of a batch kind run in chunks of members."""
    if kind == FORMATION_KIND:
        from sim_core.satellite.formation_batch import FormationBatchSpec, summarize_formation_draws

        return BatchKind(FormationBatchSpec.model_validate_json, run_formation_chunk_job, None,
                         _combine_formation_draws, summarize_formation_draws)
    from sim_core.uncertainty import summarize, summarize_parts, summary_parts

    return BatchKind(BatchSpec.model_validate_json, run_chunk_job, summary_parts, summarize_parts, summarize)


def stored_chunk_job(spec_json: str, start: int, stop: int, cancel: CancelFlag | DaskCancelEvent | None = None,
                     job: Callable[..., list[dict[str, Any]]] = run_chunk_job,
                     part: Callable[[list[dict[str, Any]]], Any] | None = None) -> tuple[list[str], Any]:
    """A chunk job's members (``job``: :func:`run_chunk_job` or another kind's entry point, same
    arguments) as the coordinator stores and summarises them: each member's metrics encoded as the
    storage stores them (:func:`server.storage.dumps`), and the chunk's part of the summary
    (``part`` of the members as that JSON decodes, :func:`server.schemas.json_safe`; the decoded
    members themselves without ``part``). The coordinator submits
    ``functools.partial(stored_chunk_job, job=kind.job, part=kind.chunk_part)`` (:class:`BatchKind`).

    The workers do in parallel what the coordinator would otherwise do on the API process's GIL:
    encode each chunk as it arrives, and gather every member's values for the summary once the
    last chunk is in (serial time at the batch's end, while the workers wait).

    Returns
    -------
    encoded : list of str
    part : Any
        ``part(decoded)``, or ``decoded`` (``[json.loads(e) for e in encoded]``, without decoding).
    """
    from server.schemas import json_safe
    from server.storage import dumps_safe

    decoded = [json_safe(m) for m in job(spec_json, start, stop, cancel)]
    return [dumps_safe(m) for m in decoded], decoded if part is None else part(decoded)


def _watch_parent(parent_pid: int) -> None:
    while True:
        time.sleep(PARENT_WATCH_S)
        if os.getppid() != parent_pid:  # re-parented: the server is gone
            os._exit(70)


def _init_local_worker(threads: int, parent_pid: int) -> None:
    # A watchdog thread rather than prctl(PR_SET_PDEATHSIG): that signal fires when the *thread* that
    # started the process exits, and the pool starts processes from whichever thread submits.
    if os.getppid() != parent_pid:
        os._exit(70)
    threading.Thread(target=_watch_parent, args=(parent_pid,), name="quadsat-parent-watch", daemon=True).start()
    # Each pool process gets its share of the cores for numba's parallel loop.
    import numba

    numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))
    _limit_blas_threads(threads)


def _limit_blas_threads(threads: int) -> None:
    """BLAS (numpy's and scipy's OpenBLAS) on this worker's share of the cores.

    Each OpenBLAS copy starts a thread per core and, after every call (the metrics' and the
    designs' small matrix work), its threads spin for a while waiting for more: with a worker per
    core, every worker's spinning threads take the cores the other workers compute on.
    """
    try:
        import scipy.linalg  # noqa: F401 (loads scipy's own OpenBLAS, so that the limit reaches it)
        from threadpoolctl import threadpool_limits
    except ImportError:  # optional
        return
    threadpool_limits(limits=max(1, threads), user_api="blas")  # kept for the process's life


class LocalBackend:
    """Chunks on a :class:`concurrent.futures.ProcessPoolExecutor` (spawned processes)."""

    name = "local"

    def __init__(self, workers: int | None = None) -> None:
        self.workers = workers or cpu_count()
        self._threads = max(1, cpu_count() // self.workers)
        self._pool: cf.ProcessPoolExecutor | None = None
        self._lock = threading.Lock()
        self._flags = tempfile.mkdtemp(prefix="quadsat-cancel-")

    def _ensure(self) -> cf.ProcessPoolExecutor:
        with self._lock:
            if self._pool is None:
                # spawn: forking a process that runs OpenMP/numba threads, uvicorn and viser is unsafe.
                self._pool = cf.ProcessPoolExecutor(self.workers, mp_context=multiprocessing.get_context("spawn"),
                                                    initializer=_init_local_worker,
                                                    initargs=(self._threads, os.getpid()))
            return self._pool

    def _flag(self, signal: str) -> str:
        return os.path.join(self._flags, signal)

    def submit(self, spec_json: str, start: int, stop: int, signal: str | None = None,
               job: Callable[..., Any] = run_chunk_job) -> cf.Future:
        """Run a chunk (``job``: another kind's entry point, same arguments); with ``signal``, it stops
        once :meth:`signal_cancel` raises that signal."""
        cancel = CancelFlag(self._flag(signal)) if signal else None
        return self._ensure().submit(job, spec_json, start, stop, cancel)

    def signal_cancel(self, signal: str) -> None:
        """Tell the chunks submitted with ``signal`` to stop."""
        with open(self._flag(signal), "w"):
            pass

    def progress(self, signal: str, start: int) -> float:
        """Share (0–1) of the simulated time the running chunk starting at member ``start`` has done."""
        return ChunkProgress(f"{self._flag(signal)}.{start}.progress").read()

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

    def live_workers(self) -> int | None:
        """Workers able to take chunks (None: the pool starts them on demand)."""
        return None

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
        shutil.rmtree(self._flags, ignore_errors=True)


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

    def submit(self, spec_json: str, start: int, stop: int, signal: str | None = None,
               job: Callable[..., Any] = run_chunk_job):
        """Run a chunk (``job``: another kind's entry point, same arguments); with ``signal``, it stops
        once :meth:`signal_cancel` raises that signal."""
        cancel = DaskCancelEvent(self._event_name(signal)) if signal else None
        return self.client.submit(job, spec_json, start, stop, cancel, pure=False,
                                  key=f"quadsat-chunk-{start}-{stop}-{uuid.uuid4().hex[:12]}")

    @staticmethod
    def _event_name(signal: str) -> str:
        return f"quadsat-cancel-{signal}"

    def signal_cancel(self, signal: str) -> None:
        """Tell the chunks submitted with ``signal`` to stop."""
        from distributed import Event

        with contextlib.suppress(Exception):  # an unreachable scheduler has no chunk running anyway
            Event(self._event_name(signal), client=self.client).set()

    def live_workers(self) -> int | None:
        """Workers the scheduler knows now (0 when the scheduler is unreachable)."""
        try:
            return len(self.client.scheduler_info().get("workers", {})) if self.client.status == "running" else 0
        except Exception:
            return 0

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
        """A killed worker, or futures cancelled or cut off because the scheduler connection was lost."""
        from distributed import KilledWorker
        from distributed.comm.core import CommClosedError

        return isinstance(exc, (KilledWorker, CommClosedError, cf.CancelledError, asyncio.CancelledError,
                                ConnectionError, TimeoutError))

    def reset(self) -> None:
        """Wait (at most :data:`RECONNECT_WAIT_S`) for the client to be connected to its scheduler;
        the scheduler reschedules the work of lost workers itself."""
        deadline = time.monotonic() + RECONNECT_WAIT_S
        while self.client.status != "running" and time.monotonic() < deadline:
            time.sleep(0.2)

    def close(self) -> None:
        self.client.close()
        if self._cluster is not None:
            self._cluster.close()


MEMBER_CHECK_S = {"monte_carlo": 2e-6, "sweep": 150e-6}
"""About how long checking one member takes (s, measured on this project's machine, idle: 1.2–1.5 µs
a Monte Carlo member): a Monte Carlo's draws scale the nominal vehicle at once without building
the members (:func:`sim_core.uncertainty.check_draws`), each sweep value is a scenario validated
on its own."""
CHECK_APART_MIN_S = 0.05
"""Batches whose check would take longer (:func:`check_time_s`) are checked in a worker process
(:class:`MemberChecks`): 25,000 Monte Carlo members (past the default ``max_batch_size``), 334
sweep values."""


def check_time_s(spec: BatchSpec) -> float:
    """About how long :func:`server.validation.check_members` takes for ``spec`` (s), from
    :data:`MEMBER_CHECK_S`.

    Parameters
    ----------
    spec : BatchSpec

    Returns
    -------
    float
    """
    return spec.size * MEMBER_CHECK_S["monte_carlo" if spec.monte_carlo is not None else "sweep"]


def member_errors_job(spec_json: str, start: int = 0, stop: int = 0, cancel: Any = None
                      ) -> list[dict[str, str]] | None:
    """Worker entry point of :class:`MemberChecks`: :func:`server.validation.member_errors` of the
    batch given as JSON (``start``, ``stop`` and ``cancel`` are the pool's usual arguments, unused)."""
    from server.validation import member_errors

    return member_errors(BatchSpec.model_validate_json(spec_json))


class MemberChecks:
    """Check a batch's members (:func:`server.validation.check_members`) before it is queued, a large
    batch in a worker process of its own.

    Checking 10,000 members is seconds of pure Python. In a thread of the API process it holds the
    GIL that the event loop needs for every step of every other request: ``GET /api/health``
    answered in up to 1.4–1.7 s while one validated. A batch whose check would take longer than
    :data:`CHECK_APART_MIN_S` (:func:`check_time_s`) is therefore checked in a single spawned
    process (a :class:`LocalBackend` of one worker, started on the first such batch and kept:
    starting one imports the simulator, seconds of CPU), and the request's thread only waits for
    the answer. Smaller batches are checked in the calling thread (sending one to the worker and
    back costs tens of milliseconds). Should the worker die,
    the batch is checked in the calling thread and the next large one starts a fresh worker.
    """

    job: Callable[..., list[dict[str, str]] | None] = staticmethod(member_errors_job)

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._pool: LocalBackend | None = None

    def _backend(self) -> LocalBackend:
        with self._lock:
            if self._pool is None:
                self._pool = LocalBackend(workers=1)
            return self._pool

    def errors(self, spec: BatchSpec) -> list[dict[str, str]] | None:
        """``{"field", "message"}`` of every error of ``spec``'s members; None when all are valid.

        Parameters
        ----------
        spec : BatchSpec

        Returns
        -------
        list of dict or None
        """
        from server.validation import member_errors

        if check_time_s(spec) <= CHECK_APART_MIN_S:
            return member_errors(spec)
        pool = self._backend()
        try:
            return pool.submit(spec.model_dump_json(), 0, spec.size, job=self.job).result()
        except BrokenProcessPool:
            log.warning("the batch-checking worker died; checking this batch in the API process")
            pool.reset()
            return member_errors(spec)

    def worker_pids(self) -> list[int]:
        """Process ids of the checking worker (empty before the first large batch)."""
        with self._lock:
            return self._pool.worker_pids() if self._pool is not None else []

    def close(self) -> None:
        """Stop the checking worker (a later large batch starts a new one)."""
        with self._lock:
            pool, self._pool = self._pool, None
        if pool is not None:
            pool.close()


def make_backend(settings: Settings):
    """The backend ``settings.executor`` names."""
    if settings.executor == "dask":
        return DaskBackend(settings.dask_scheduler_address, settings.workers)
    return LocalBackend(settings.workers)


JOB_RUNNERS: dict[str, Callable[[BatchManager, StoredBatch], None]] = {}
"""Other kinds of job stored, queued, cancelled and resumed like batches (kind -> runner); the runner
sets the job's status itself. ``server/tuning_jobs.py`` registers ``"tuning"``."""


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
        # batch id -> cancel signal name of its execution now in progress (one per execution, so a
        # resumed batch never shares a signal with the chunks of its cancelled run still winding down)
        self._signals: dict[str, str] = {}
        # batch id -> members' worth of simulated time done by its running chunks (local pool only)
        self._in_flight: dict[str, float] = {}
        self._submit_lock = threading.Lock()
        self._stopping = threading.Event()
        self._thread: threading.Thread | None = None
        self._starts = 0
        self.checks = MemberChecks()
        """Where ``POST /api/batches`` checks a batch's members before :meth:`submit`."""
        self.changes = BatchChanges()
        """Where ``GET /api/batches/{id}?wait_s=`` waits for the batch's next change (told by the storage)."""
        storage.on_batch_change(self.changes.notify)

    # --- life cycle ---------------------------------------------------------------------------
    def start(self) -> list[str]:
        """Start the coordinator and requeue batches a crash left queued or running; their ids.

        Starts nest (an app whose lifespan runs twice, as under a second test client, keeps one
        coordinator); the coordinator stops at the matching last :meth:`stop`.
        """
        self._starts += 1
        if self._starts > 1:
            return []
        recovered = [b.id for b in self.storage.list_batches(ACTIVE_BATCH_STATES)]
        for batch_id in recovered:
            log.info("resuming batch %s left unfinished by the previous server", batch_id)
            self._queue.put(batch_id)
        self._thread = threading.Thread(target=self._loop, name="quadsat-batches", daemon=True)
        self._thread.start()
        return recovered

    def stop(self, timeout: float = 30.0) -> None:
        """Stop after the current poll; unfinished batches stay queued/running and resume on restart."""
        self._starts = max(0, self._starts - 1)
        if self._starts:
            return
        self._stopping.set()
        self._queue.put(None)
        if self._thread is not None:
            self._thread.join(timeout)
        with self._backend_lock:
            backend, self._backend = self._backend, None
        if backend is not None:
            backend.close()
        self.checks.close()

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
    def submit(self, spec: Any) -> StoredBatch:
        """Queue a validated batch (a :class:`~sim_core.uncertainty.BatchSpec`, or a formation Monte
        Carlo's :class:`~sim_core.satellite.formation_batch.FormationBatchSpec`: its members are the draws).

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
            kind = (FORMATION_KIND if hasattr(spec, "formation") else
                    "monte_carlo" if spec.monte_carlo else "sweep")
            batch = self.storage.add_batch(uuid.uuid4().hex, kind=kind,
                                           spec_json=spec.model_dump_json(), total=spec.size, chunk_size=chunk,
                                           executor=self.settings.executor)
        self._queue.put(batch.id)
        return batch

    def cancel(self, batch_id: str) -> bool:
        """Cancel a queued or running batch (finished members are kept); False if it was not active.

        Its running chunks are told to stop (they look about every :data:`CANCEL_CHECK_WALL_S` of computing).
        """
        changed = self.storage.set_batch_status(batch_id, "cancelled", only_if=ACTIVE_BATCH_STATES,
                                                error="cancelled by request")
        signal = self._signals.get(batch_id)
        if changed and signal is not None and self._backend is not None:
            try:
                self._backend.signal_cancel(signal)
            except Exception:
                log.exception("batch %s: could not signal the cancel to its chunks", batch_id)
        return changed

    def resume(self, batch_id: str) -> bool:
        """Queue a failed or cancelled batch again; only its missing members are computed.

        Returns False when the batch is not failed or cancelled.

        Raises
        ------
        QueueFull
            When ``max_queued_jobs`` batches are already queued or running.
        """
        with self._submit_lock:
            active = self.storage.count_active_batches()
            if active >= self.settings.max_queued_jobs:
                raise QueueFull(f"{active} batches are queued or running (limit {self.settings.max_queued_jobs})")
            if not self.storage.set_batch_status(batch_id, "queued", only_if=("failed", "cancelled"),
                                                 error="", reopen=True):
                return False
        self._queue.put(batch_id)
        return True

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
            finally:
                self._signals.pop(batch_id, None)
            self._prune()

    def _prune(self) -> None:
        settings = self.settings
        if settings.max_stored_runs is None and settings.max_stored_mb is None:
            return
        try:
            self.storage.prune(settings.max_stored_runs, settings.max_stored_mb)
        except Exception:
            log.exception("pruning stored runs and batches failed")

    def enqueue(self, batch_id: str) -> None:
        """Queue a job already stored (a kind of :data:`JOB_RUNNERS`)."""
        self._queue.put(batch_id)

    def members_in_progress(self, batch_id: str) -> float:
        """Members' worth of simulated time the batch's running chunks have done (0 when none is known)."""
        return self._in_flight.get(batch_id, 0.0)

    def should_stop(self, batch_id: str) -> bool:
        """Whether a running job must stop: the server is stopping, or it was cancelled."""
        return self._stopping.is_set() or not self._still_running(batch_id)

    def _run(self, batch_id: str) -> None:
        batch = self.storage.get_batch(batch_id)
        if batch is None or batch.status not in ACTIVE_BATCH_STATES:
            return
        if batch.kind in JOB_RUNNERS:
            JOB_RUNNERS[batch.kind](self, batch)
            return
        kind = _batch_kind(batch.kind)
        try:
            kind.validate(batch.spec_json)
        except Exception as exc:
            self.storage.set_batch_status(batch_id, "failed", only_if=ACTIVE_BATCH_STATES,
                                          error=f"stored batch specification no longer valid: {exc}")
            return
        if not self.storage.set_batch_status(batch_id, "running", only_if=ACTIVE_BATCH_STATES,
                                             started=batch.started_at is None, count_attempt=True):
            return
        try:
            summary = self._execute(batch, kind)
        except (WorkerLost, BatchStalled) as exc:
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
        if summary is None:
            return  # cancelled, or the server is stopping (then it resumes on restart)
        self.storage.set_batch_status(batch_id, "done", only_if=("running",), summary=summary)

    def _still_running(self, batch_id: str) -> bool:
        """False once the batch was cancelled (or deleted, or requeued by a resume)."""
        found = self.storage.get_batch(batch_id)
        return found is not None and found.status == "running"

    def _stalled(self, batch: StoredBatch, since: float) -> BatchStalled:
        kept = len(self.storage.finished_members(batch.id))
        return BatchStalled(f"no chunk finished for {time.monotonic() - since:.0f} s (QUADSAT_BATCH_STALL_S = "
                            f"{self.settings.batch_stall_s:g} s; executor {self.settings.executor} has "
                            f"{_workers_text(self.backend.live_workers())}); {kept} of {batch.total} members "
                            f"finished and were kept: POST /api/batches/{batch.id}/resume computes the rest")

    def _execute(self, batch: StoredBatch, kind: BatchKind) -> dict[str, Any] | None:
        """Run every unfinished chunk (each by ``kind.job``, through :func:`stored_chunk_job`); once
        all members are stored, the batch's summary (``kind.combine`` of the chunks' parts when this
        execution computed every member, else ``kind.summarize`` of the members as
        :meth:`Storage.member_metrics` reads them back), else None (cancelled, or the server is
        stopping)."""
        chunks = chunk_ranges(batch.total, batch.chunk_size)
        losses = 0
        backend = self.backend
        signal = f"{batch.id}-{uuid.uuid4().hex[:8]}"
        self._signals[batch.id] = signal
        last_progress = time.monotonic()
        computed: dict[int, tuple[int, Any]] = {}  # chunk start -> (its members, its part of the summary)
        stored: set[int] | None = self.storage.finished_members(batch.id)
        fresh = not stored  # no member stored before this execution
        while True:
            if fresh and sum(n for n, _ in computed.values()) == batch.total:  # every member computed here
                return kind.combine([computed[start][1] for start in sorted(computed)])
            if stored is None:
                stored = self.storage.finished_members(batch.id)
            todo = [(a, b) for a, b in chunks if any(i not in stored for i in range(a, b))]
            if not todo:
                return kind.summarize(self.storage.member_metrics(batch.id))
            stored_job = functools.partial(stored_chunk_job, job=kind.job, part=kind.chunk_part)
            handles = {backend.submit(batch.spec_json, a, b, signal, job=stored_job): (a, b) for a, b in todo}
            pending = set(handles)
            lost = False
            try:
                while pending:
                    if self._stopping.is_set() or not self._still_running(batch.id):
                        return None
                    if time.monotonic() - last_progress > self.settings.batch_stall_s:
                        raise self._stalled(batch, last_progress)
                    done, pending = backend.wait(pending, POLL_S)
                    if hasattr(backend, "progress"):
                        self._in_flight[batch.id] = sum(
                            backend.progress(signal, handles[h][0]) * (handles[h][1] - handles[h][0]) for h in pending)
                    for handle in done:
                        try:
                            metrics = backend.result(handle)
                        except SimulationStopped:  # its cancel signal: cancelled since the last look
                            if not self._still_running(batch.id):
                                return None
                            lost = True
                            continue
                        except BaseException as exc:
                            if backend.is_worker_loss(exc):
                                lost = True
                                continue
                            raise
                        start, _ = handles[handle]
                        encoded, part = metrics
                        computed[start] = (len(encoded), part)
                        self.storage.add_encoded_members(batch.id, start, encoded)
                        last_progress = time.monotonic()
            finally:
                backend.cancel(pending)
                self._in_flight.pop(batch.id, None)
            if lost:
                losses += 1
                kept = len(self.storage.finished_members(batch.id))
                if losses > MAX_WORKER_LOSSES:
                    raise WorkerLost(f"worker processes died {losses} times; {kept} of {batch.total} members "
                                     "finished and were kept")
                log.warning("batch %s: a worker process died; %d members kept, resubmitting the rest", batch.id, kept)
                backend.reset()
                self.storage.set_batch_status(batch.id, "running", only_if=("running",), count_attempt=True)
            stored = None  # read again on the next round


def _workers_text(count: int | None) -> str:
    return "workers on demand" if count is None else f"{count} live worker{'s' if count != 1 else ''}"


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
    async def slot(self, disconnected: Callable[[], Awaitable[bool]] | None = None
                   ) -> AsyncIterator[Callable[[], None]]:
        """Wait on the event loop for the simulator; see the class docstring.

        Yields a function that frees the simulator (and the run's place in the queue) before the
        block ends, from any thread; later calls do nothing. A run's worker thread calls it as
        soon as its simulation is done and stores the run while the next one computes."""
        guard = threading.Lock()
        taken = {"queue": False, "simulator": False}

        def release() -> None:
            with guard:
                if taken["simulator"]:
                    taken["simulator"] = False
                    self._lock.release()
                if taken["queue"]:
                    taken["queue"] = False
                    self._leave_queue()

        self._enter_queue()
        taken["queue"] = True
        try:
            deadline = time.monotonic() + self.wait_s
            next_check = 0.0
            waited = False
            while not self._lock.acquire(blocking=False):
                waited = True
                now = time.monotonic()
                if now >= deadline:
                    raise self._timed_out()
                if disconnected is not None and now >= next_check:
                    if await disconnected():
                        raise ClientGone("the client disconnected while its run waited")
                    next_check = now + SLOT_DISCONNECT_CHECK_S
                await asyncio.sleep(SLOT_POLL_S)
            taken["simulator"] = True
            # Only a run that waited asks again: the client of one that did not has just sent its
            # request, and asking (Starlette cancels a receive) costs ~0.2 ms of the event loop.
            if waited and disconnected is not None and await disconnected():
                raise ClientGone("the client disconnected before its run started")
            yield release
        finally:
            release()
