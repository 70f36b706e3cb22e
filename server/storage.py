"""Persistence of runs, batches and their members through SQLAlchemy 2 (SQLite by default).

A run's series is stored lossless: the little-endian float64 table (rows × columns), column by
column, each column as the differences of its samples' 64-bit patterns (integer subtraction that
wraps, so it is exact for every value, NaN and infinities included; neighbouring samples of a
smooth signal share sign, exponent and leading mantissa bits, so the differences are small
integers), byte-shuffled (all first bytes of the values, then all second bytes, …: the high bytes
of small differences are all 0x00 or 0xff, so the compressor finds runs) and Zstandard-compressed
(level 1), with its shape, column names and codec beside it. It reads back bit for bit. The
differences make a 10 s run at 1 kHz 28 % smaller than shuffling alone (572 instead of 800 kB)
for the same compression time; rows written with the earlier codecs (shuffle + Zstandard,
shuffle + zlib) still read. Batch members are
written one chunk per transaction as each chunk finishes: whatever finished is never lost, and a
batch interrupted by a crash can be resumed from the members already stored.

A SQLite file runs in WAL mode with ``synchronous=NORMAL``: a commit appends to the write-ahead
log without an fsync, so a transaction that returned survives the server process crashing (the
log is in the operating system's cache), while a power cut or kernel crash can lose the last
transactions before the log's next fsync (the database itself stays consistent). The log is
fsynced and copied into the database by checkpoints, which a thread of :class:`Storage` runs in
the background once about :data:`WAL_CHECKPOINT_BYTES` have been written (SQLite's default of
1000 pages would otherwise make every seventh stored run do it, 10 ms with its two fsyncs, on its
request path); the writers keep a larger automatic checkpoint (:data:`WAL_BACKSTOP_PAGES`)
should that thread fall behind. A checkpoint only copies committed pages: it cannot lose data.

A run the API answers is stored before the answer leaves: :meth:`Storage.add_run_deferred` commits
its row (scenario, controller, metrics) with the series marked :data:`PENDING_SERIES_CODEC`, and a
writer thread of :class:`Storage` builds, compresses and writes the series a few milliseconds
later (:class:`_SeriesWriter`), off the request's path. A reader of that series waits for the
writer. Should the process stop before the writer is done, the row keeps its mark and the next
start recomputes the series from the stored scenario (a run is deterministic: the same scenario
flies the same bits), see :func:`server.routers.runs.recover_pending_series`.

A formation (several satellites flown as one batch, one quadrotor each) is stored as its members'
ordinary runs plus one row of the ``formations`` table that links them: the request, the
formation metrics, the pairs' range series and the member run ids in member order
(:meth:`Storage.add_formation`). The ``runs`` table is unchanged, so a database written before
formations existed opens as it is (the new table is created beside it). Deleting a formation
deletes its member runs, and retention (:meth:`Storage.prune`) takes a formation with its member
runs as one item; a member run is not deleted on its own (``DELETE /api/runs/{member id}`` answers
409, :meth:`Storage.formation_of_run`), so a formation's ``members`` always name stored runs.
Which formation a listed run belongs to is read from the ``formations`` rows, one query for a page
of runs (:meth:`Storage.formations_of_runs`).
"""
from __future__ import annotations

import dataclasses
import json
import logging
import math
import queue
import threading
import time
import zlib
from collections.abc import Callable, Iterable, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import zstandard
from sqlalchemy import (DateTime, Float, ForeignKey, Integer, LargeBinary, String, Text, bindparam, create_engine, delete,
                        event, func, insert, or_, select, update)
from sqlalchemy.engine import Engine, make_url
from sqlalchemy.orm import DeclarativeBase, Mapped, Session, mapped_column, sessionmaker
from sqlalchemy.pool import StaticPool

from server.schemas import json_safe

log = logging.getLogger("quadsat.storage")

SERIES_DTYPE = "<f8"
SERIES_CODEC = "f8-columns-delta-shuffle-zstd1"
SHUFFLE_ZSTD_SERIES_CODEC = "f8-columns-shuffle-zstd1"  # written before the differences; still read
ZLIB_SERIES_CODEC = "f8-columns-shuffle-zlib1"  # written before the Zstandard codec; still read
SERIES_CODECS = (SERIES_CODEC, SHUFFLE_ZSTD_SERIES_CODEC, ZLIB_SERIES_CODEC)
PENDING_SERIES_CODEC = "pending"  # the run's row is stored; its series is being written (or must be recomputed)
SERIES_WRITER_QUEUE = 2  # runs whose series wait for the writer before a new run's request waits its turn
SERIES_WRITER_HOLD_S = 0.5  # longest the writer holds a series back for its ``not_before`` event
ACTIVE_BATCH_STATES = ("queued", "running")
FINISHED_BATCH_STATES = ("done", "failed", "cancelled")


def utcnow() -> datetime:
    return datetime.now(UTC)


def _aware(value: datetime | None) -> datetime | None:
    # SQLite keeps no time zone: everything written here is UTC.
    if value is not None and value.tzinfo is None:
        return value.replace(tzinfo=UTC)
    return value


def dumps(data: Any) -> str:
    """Strict JSON (non-finite numbers become null)."""
    return _encode(json_safe(data))


def dumps_safe(safe: Any) -> str:
    """:func:`dumps` of a value :func:`~server.schemas.json_safe` already made safe (``dumps(x) ==
    dumps_safe(json_safe(x))``), for a caller that keeps the safe value too."""
    return _encode(safe)


def _encode(safe: Any) -> str:
    # JSON of what json_safe returned
    return json.dumps(safe, allow_nan=False, separators=(",", ":"))


def compress_series(table: np.ndarray) -> bytes:
    """Codec :data:`SERIES_CODEC`: float64 columns as differences of their bit patterns, byte-shuffled,
    Zstandard level 1."""
    values = np.ascontiguousarray(table, dtype=SERIES_DTYPE)
    if values.ndim != 2:
        raise ValueError(f"a series table has two dimensions, got shape {values.shape}")
    rows, columns = values.shape
    bits = values.view(np.int64).T  # (columns, rows), a view
    deltas = np.empty((columns, rows), np.int64)
    deltas[:, :1] = bits[:, :1]
    np.subtract(bits[:, 1:], bits[:, :-1], out=deltas[:, 1:])  # wraps around: exact for any bits
    shuffled = np.ascontiguousarray(deltas.view(np.uint8).reshape(-1, 8).T)
    return zstandard.ZstdCompressor(level=1).compress(shuffled.data)


def decompress_series(blob: bytes, rows: int, columns: int, codec: str = SERIES_CODEC) -> np.ndarray:
    """Inverse of :func:`compress_series` (or of the older codecs): the (rows, columns) float64 table."""
    if codec in (SERIES_CODEC, SHUFFLE_ZSTD_SERIES_CODEC):
        raw = zstandard.ZstdDecompressor().decompress(blob, max_output_size=rows * columns * 8)
    elif codec == ZLIB_SERIES_CODEC:
        raw = zlib.decompress(blob)
    else:
        raise ValueError(f"unknown series codec {codec!r}")
    if len(raw) != rows * columns * 8:
        raise ValueError(f"series blob holds {len(raw)} bytes, not {rows} x {columns} float64 values")
    shuffled = np.frombuffer(raw, dtype=np.uint8).reshape(8, rows * columns)
    values = np.array(shuffled.T, order="C").view(np.int64).reshape(columns, rows)  # a writable copy
    if codec == SERIES_CODEC:
        np.cumsum(values, axis=1, out=values)  # wraps around like the differences did
    return np.ascontiguousarray(values.view(SERIES_DTYPE).T)


class Base(DeclarativeBase):
    pass


class RunRow(Base):
    __tablename__ = "runs"

    id: Mapped[str] = mapped_column(String(32), primary_key=True)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), index=True)
    name: Mapped[str] = mapped_column(String(200))
    status: Mapped[str] = mapped_column(String(16))
    scenario_json: Mapped[str] = mapped_column(Text)
    metrics_json: Mapped[str] = mapped_column(Text)
    controller_json: Mapped[str] = mapped_column(Text)
    wall_time_s: Mapped[float] = mapped_column(Float)
    record_every: Mapped[int] = mapped_column(Integer)
    series_rows: Mapped[int] = mapped_column(Integer)
    series_columns: Mapped[str] = mapped_column(Text)
    series_codec: Mapped[str] = mapped_column(String(32), default=SERIES_CODEC)
    series_blob: Mapped[bytes] = mapped_column(LargeBinary, deferred=True)


class BatchRow(Base):
    __tablename__ = "batches"

    id: Mapped[str] = mapped_column(String(32), primary_key=True)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), index=True)
    started_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    finished_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    status: Mapped[str] = mapped_column(String(16), index=True)
    kind: Mapped[str] = mapped_column(String(16))
    spec_json: Mapped[str] = mapped_column(Text)
    total: Mapped[int] = mapped_column(Integer)
    done: Mapped[int] = mapped_column(Integer, default=0)
    chunk_size: Mapped[int] = mapped_column(Integer)
    executor: Mapped[str] = mapped_column(String(16))
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    summary_json: Mapped[str | None] = mapped_column(Text, nullable=True)
    error: Mapped[str | None] = mapped_column(Text, nullable=True)


class BatchMemberRow(Base):
    __tablename__ = "batch_members"

    batch_id: Mapped[str] = mapped_column(String(32), ForeignKey("batches.id", ondelete="CASCADE"), primary_key=True)
    index: Mapped[int] = mapped_column(Integer, primary_key=True)
    metrics_json: Mapped[str] = mapped_column(Text)


_SELECT_BATCH = select(BatchRow.__table__).where(BatchRow.__table__.c.id == bindparam("batch_id"))
"""One batch's row by ``batch_id``, built once: every progress poll runs it."""


class FormationRow(Base):
    __tablename__ = "formations"

    id: Mapped[str] = mapped_column(String(32), primary_key=True)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), index=True)
    name: Mapped[str] = mapped_column(String(200))
    status: Mapped[str] = mapped_column(String(16))
    request_json: Mapped[str] = mapped_column(Text)
    controller_json: Mapped[str] = mapped_column(Text)
    mapping_json: Mapped[str] = mapped_column(Text)
    metrics_json: Mapped[str] = mapped_column(Text)
    pairs_json: Mapped[str] = mapped_column(Text)
    members_json: Mapped[str] = mapped_column(Text)
    wall_time_s: Mapped[float] = mapped_column(Float)


@dataclasses.dataclass(frozen=True)
class StoredFormation:
    """A formation as read back: what links its member runs (each an ordinary :class:`StoredRun`)."""

    id: str
    created_at: datetime
    name: str
    status: str
    request: dict[str, Any]
    controller: Any
    mapping: dict[str, Any]
    metrics: dict[str, Any]
    pairs: list[dict[str, Any]]
    members: list[dict[str, Any]]
    """One ``{"index", "run_id", "name", "vehicle", "status"}`` per member, in member order."""
    wall_time_s: float

    @property
    def member_run_ids(self) -> tuple[str, ...]:
        """The member runs' ids, in member order."""
        return tuple(m["run_id"] for m in self.members)


@dataclasses.dataclass(frozen=True)
class StoredRun:
    """A run as read back (without its series)."""

    id: str
    created_at: datetime
    name: str
    status: str
    scenario: dict[str, Any]
    metrics: dict[str, Any]
    controller: dict[str, Any]
    wall_time_s: float
    record_every: int
    series_rows: int
    series_columns: tuple[str, ...]
    series_stored: bool = True  # False while the writer thread has yet to write it (or after a crash, until recomputed)


@dataclasses.dataclass(frozen=True)
class StoredBatch:
    """A batch as read back (members are read separately)."""

    id: str
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    status: str
    kind: str
    spec_json: str
    total: int
    done: int
    chunk_size: int
    executor: str
    attempts: int
    summary: dict[str, Any] | None
    error: str | None


def _series_table(series: np.ndarray, columns: Sequence[str]) -> np.ndarray:
    series = np.asarray(series, dtype=float)
    if series.ndim != 2 or series.shape[1] != len(columns):
        raise ValueError(f"series of shape {series.shape} does not match {len(columns)} columns")
    return series


def _run(row: RunRow) -> StoredRun:
    return StoredRun(id=row.id, created_at=_aware(row.created_at), name=row.name, status=row.status,
                     scenario=json.loads(row.scenario_json), metrics=json.loads(row.metrics_json),
                     controller=json.loads(row.controller_json), wall_time_s=row.wall_time_s,
                     record_every=row.record_every, series_rows=row.series_rows,
                     series_columns=tuple(row.series_columns.split(",")) if row.series_columns else (),
                     series_stored=row.series_codec != PENDING_SERIES_CODEC)


def _formation(row: FormationRow) -> StoredFormation:
    return StoredFormation(id=row.id, created_at=_aware(row.created_at), name=row.name, status=row.status,
                           request=json.loads(row.request_json), controller=json.loads(row.controller_json),
                           mapping=json.loads(row.mapping_json), metrics=json.loads(row.metrics_json),
                           pairs=json.loads(row.pairs_json), members=json.loads(row.members_json),
                           wall_time_s=row.wall_time_s)


def _batch(row: BatchRow) -> StoredBatch:
    return StoredBatch(id=row.id, created_at=_aware(row.created_at), started_at=_aware(row.started_at),
                       finished_at=_aware(row.finished_at), status=row.status, kind=row.kind, spec_json=row.spec_json,
                       total=row.total, done=row.done, chunk_size=row.chunk_size, executor=row.executor,
                       attempts=row.attempts, summary=json.loads(row.summary_json) if row.summary_json else None,
                       error=row.error)


WAL_CHECKPOINT_BYTES = 4 * 2**20  # written bytes after which the background thread checkpoints (SQLite: 1000 pages)
WAL_BACKSTOP_PAGES = 16384  # the writers' own automatic checkpoint (64 MiB of 4 KiB pages), a backstop


def _is_sqlite_file(url: str) -> bool:
    parsed = make_url(url)
    database = parsed.database or ""
    return (parsed.get_backend_name() == "sqlite"
            and not (database in ("", ":memory:") or database.startswith("file::memory:")))


def make_engine(url: str) -> Engine:
    """An engine for ``url``; SQLite gets WAL, foreign keys and a busy timeout, and its folder is created."""
    parsed = make_url(url)
    if parsed.get_backend_name() != "sqlite":
        return create_engine(url, pool_pre_ping=True)
    database = parsed.database or ""
    in_memory = database in ("", ":memory:") or database.startswith("file::memory:")
    kwargs: dict[str, Any] = {"connect_args": {"check_same_thread": False, "timeout": 30}}
    if in_memory:
        kwargs["poolclass"] = StaticPool
    else:
        Path(database).expanduser().resolve().parent.mkdir(parents=True, exist_ok=True)
    engine = create_engine(url, **kwargs)

    @event.listens_for(engine, "connect")
    def _pragmas(dbapi_connection, _record):
        cursor = dbapi_connection.cursor()
        if not in_memory:
            cursor.execute("PRAGMA journal_mode=WAL")
            cursor.execute("PRAGMA synchronous=NORMAL")
            cursor.execute(f"PRAGMA wal_autocheckpoint={WAL_BACKSTOP_PAGES}")  # Storage checkpoints in the background
            cursor.execute(f"PRAGMA journal_size_limit={WAL_CHECKPOINT_BYTES * 2}")  # the log file shrinks back to this
        cursor.execute("PRAGMA foreign_keys=ON")
        cursor.execute("PRAGMA busy_timeout=30000")
        cursor.close()

    return engine


class _WalCheckpointer:
    """Checkpoints a WAL-mode SQLite database from a thread of its own (started on first use) once
    writers have reported :data:`WAL_CHECKPOINT_BYTES`, so that no request waits for the fsyncs.

    ``PRAGMA wal_checkpoint(PASSIVE)`` waits for no reader or writer; pages a reader still needs
    are left for the next checkpoint."""

    def __init__(self, engine: Engine) -> None:
        self.engine = engine
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._written = 0
        self._stopping = False
        self._thread: threading.Thread | None = None

    def wrote(self, nbytes: int) -> None:
        with self._lock:
            self._written += nbytes
            if self._written < WAL_CHECKPOINT_BYTES or self._stopping:
                return
            self._written = 0
            if self._thread is None:
                self._thread = threading.Thread(target=self._loop, name="quadsat-wal-checkpoint", daemon=True)
                self._thread.start()
        self._wake.set()

    def _loop(self) -> None:
        while True:
            self._wake.wait()
            self._wake.clear()
            if self._stopping:
                return
            try:
                with self.engine.connect() as connection:
                    connection.exec_driver_sql("PRAGMA wal_checkpoint(PASSIVE)")
            except Exception:  # the writers' backstop checkpoint still bounds the log
                log.exception("background WAL checkpoint failed")

    def stop(self) -> None:
        with self._lock:
            self._stopping = True
            thread = self._thread
        self._wake.set()
        if thread is not None:
            thread.join(30)


class SeriesNotStored(RuntimeError):
    """A stored run whose series is not in the database (yet)."""


SeriesBuilder = Callable[[], tuple[Sequence[str], np.ndarray]]


class _SeriesWriter:
    """Writes the series of runs whose rows :meth:`Storage.add_run_deferred` committed, from a
    thread of its own (started on first use), in the order they came.

    The queue holds at most :data:`SERIES_WRITER_QUEUE` runs: when the writer falls behind, the
    next request waits for room instead of piling up results in memory."""

    def __init__(self, storage: Storage) -> None:
        self.storage = storage
        self._jobs: queue.Queue = queue.Queue(maxsize=SERIES_WRITER_QUEUE)
        self._pending: dict[str, threading.Event] = {}
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._stopped = False

    def reserve(self, run_id: str) -> None:
        """Announce a series before its row is committed, so that no reader takes it for lost."""
        with self._lock:
            if self._stopped:
                raise RuntimeError("the storage is closed")
            self._pending[run_id] = threading.Event()
            if self._thread is None:
                self._thread = threading.Thread(target=self._loop, name="quadsat-series-writer", daemon=True)
                self._thread.start()

    def release(self, run_id: str) -> None:
        """Withdraw a reservation whose row was not committed."""
        event = self._pending.pop(run_id, None)
        if event is not None:
            event.set()

    def submit(self, run_id: str, build: SeriesBuilder, not_before: threading.Event | None = None) -> None:
        """Queue ``build`` (columns and table of the reserved run's series) for writing, once
        ``not_before`` is set (at most :data:`SERIES_WRITER_HOLD_S` later)."""
        self._jobs.put((run_id, build, not_before))

    def wait(self, run_id: str, timeout_s: float) -> bool:
        """Wait until the series of ``run_id`` is written (True at once when none is queued)."""
        event = self._pending.get(run_id)
        return True if event is None else event.wait(timeout_s)

    def writing(self, run_id: str) -> bool:
        return run_id in self._pending

    def _loop(self) -> None:
        while (job := self._jobs.get()) is not None:
            run_id, build, not_before = job
            if not_before is not None:
                not_before.wait(SERIES_WRITER_HOLD_S)
            try:
                columns, table = build()
                self.storage.write_series(run_id, table, columns)
            except Exception:  # the row keeps its mark: the next start recomputes the series
                log.exception("writing the series of run %s failed", run_id)
            finally:
                self.release(run_id)
                del job, build  # the run's result is freed now, not when the next job comes

    def stop(self) -> None:
        """Write what is queued, then stop the thread."""
        with self._lock:
            self._stopped = True
            thread = self._thread
        if thread is not None:
            self._jobs.put(None)
            thread.join()


class Storage:
    """Runs and batches in one database (thread-safe; writes are serialised within the process).

    Parameters
    ----------
    url : str
        SQLAlchemy database URL, e.g. ``sqlite:////var/lib/quadsat/quadsat.db``.
    """

    def __init__(self, url: str) -> None:
        self.url = url
        self.engine = make_engine(url)
        Base.metadata.create_all(self.engine)
        self._sessions = sessionmaker(self.engine, expire_on_commit=False)
        self._write = threading.Lock()
        self._checkpointer = _WalCheckpointer(self.engine) if _is_sqlite_file(url) else None
        self._series_writer = _SeriesWriter(self)
        self._batch_listeners: list[Callable[[str], None]] = []

    def on_batch_change(self, listener: Callable[[str], None]) -> None:
        """Call ``listener(batch_id)`` after every committed change of a batch (its members stored, its
        status changed, the batch deleted), from the thread that wrote it.

        Parameters
        ----------
        listener : callable
            Must not block (e.g. :meth:`server.batch_changes.BatchChanges.notify`).
        """
        self._batch_listeners.append(listener)

    def _batch_changed(self, batch_id: str) -> None:
        for listener in self._batch_listeners:
            try:
                listener(batch_id)
            except Exception:
                log.exception("a listener of batch %s's changes failed", batch_id)

    @property
    def backend(self) -> str:
        """Database kind (``sqlite``, ``postgresql``, …)."""
        return self.engine.url.get_backend_name()

    @property
    def reads_without_waiting(self) -> bool:
        """Whether a short read may run on the event loop: a SQLite file in WAL mode, whose readers
        wait for no writer (a batch's row in 0.1 ms), rather than a database over the network or
        an in-memory SQLite (one connection, shared with the writers)."""
        return self._checkpointer is not None

    def close(self) -> None:
        """Write the queued series, stop the background checkpoints and release the connections
        (the last one to close checkpoints what is left)."""
        self._series_writer.stop()
        if self._checkpointer is not None:
            self._checkpointer.stop()
        self.engine.dispose()

    def _wrote(self, nbytes: int) -> None:
        """Count ``nbytes`` toward the next background checkpoint."""
        if self._checkpointer is not None:
            self._checkpointer.wrote(nbytes)

    def _session(self) -> Session:
        return self._sessions()

    # --- runs ---------------------------------------------------------------------------------
    def add_run(self, run_id: str, *, name: str, status: str, scenario: dict[str, Any], metrics: dict[str, Any],
                controller: dict[str, Any], wall_time_s: float, record_every: int, series: np.ndarray,
                columns: Sequence[str], timings: dict[str, float] | None = None) -> StoredRun:
        """Store a finished run with its series (rows × len(columns)) in one INSERT; committed when
        this returns.

        ``timings``, when given, receives the seconds spent compressing the series (``compress``)
        and writing the row (``insert``)."""
        series = _series_table(series, columns)
        start = time.perf_counter()
        blob = compress_series(series)
        compressed = time.perf_counter()
        run, values = self._run_row(run_id, name, status, scenario, metrics, controller, wall_time_s, record_every,
                                    series.shape[0], columns, SERIES_CODEC, blob)
        self._insert_run(values)
        if timings is not None:
            timings["compress"] = compressed - start
            timings["insert"] = time.perf_counter() - compressed
        return run

    def add_run_deferred(self, run_id: str, *, name: str, status: str, scenario: dict[str, Any],
                         metrics: dict[str, Any], controller: dict[str, Any], wall_time_s: float, record_every: int,
                         series_rows: int, build_series: SeriesBuilder, not_before: threading.Event | None = None,
                         timings: dict[str, float] | None = None) -> StoredRun:
        """Store a finished run's row now (committed when this returns) and its series soon after.

        ``build_series()`` returns the series' column names and (rows × columns) table; the
        storage's writer thread calls it, compresses the table and writes it into the row. Until
        then :meth:`run_series` waits for it, and a restart before it is written finds the run in
        :meth:`pending_series_runs`. ``timings``, when given, receives the seconds spent writing
        the row (``insert``).

        Parameters
        ----------
        series_rows : int
            Rows the series will have (what the answer reports before the table exists).
        not_before : threading.Event, optional
            The writer starts on this series once it is set (at most :data:`SERIES_WRITER_HOLD_S`
            later), e.g. when the answer has been sent: the writer's work then does not compete
            with the request's own (its Python parts hold the GIL).
        """
        start = time.perf_counter()
        run, values = self._run_row(run_id, name, status, scenario, metrics, controller, wall_time_s, record_every,
                                    series_rows, (), PENDING_SERIES_CODEC, b"")
        self._series_writer.reserve(run_id)
        try:
            self._insert_run(values)
        except BaseException:
            self._series_writer.release(run_id)
            raise
        self._series_writer.submit(run_id, build_series, not_before)
        if timings is not None:
            timings["insert"] = time.perf_counter() - start
        return run

    def write_series(self, run_id: str, series: np.ndarray, columns: Sequence[str]) -> bool:
        """Write the series of a run stored by :meth:`add_run_deferred` (True if the run is still there).

        A series already written is kept: a run's series is written once."""
        series = _series_table(series, columns)
        blob = compress_series(series)
        with self._write, self.engine.begin() as connection:
            written = connection.execute(
                update(RunRow).where(RunRow.id == run_id, RunRow.series_codec == PENDING_SERIES_CODEC)
                .values(series_blob=blob, series_codec=SERIES_CODEC, series_rows=int(series.shape[0]),
                        series_columns=",".join(columns))).rowcount > 0
        self._wrote(len(blob))
        return written

    def pending_series_runs(self) -> list[StoredRun]:
        """Stored runs whose series no writer is writing and the database does not hold (the
        process stopped before writing them), oldest first."""
        with self._session() as session:
            rows = session.scalars(select(RunRow).where(RunRow.series_codec == PENDING_SERIES_CODEC)
                                   .order_by(RunRow.created_at, RunRow.id)).all()
            return [_run(r) for r in rows if not self._series_writer.writing(r.id)]

    def _run_row(self, run_id: str, name: str, status: str, scenario: dict[str, Any], metrics: dict[str, Any],
                 controller: dict[str, Any], wall_time_s: float, record_every: int, series_rows: int,
                 columns: Sequence[str], codec: str, blob: bytes) -> tuple[StoredRun, dict[str, Any]]:
        # What is stored is what a later read returns: strict-JSON copies (json_safe is what dumps encodes).
        scenario, metrics, controller = json_safe(scenario), json_safe(metrics), json_safe(controller)
        run = StoredRun(id=run_id, created_at=utcnow(), name=name, status=status, scenario=scenario, metrics=metrics,
                        controller=controller, wall_time_s=float(wall_time_s), record_every=int(record_every),
                        series_rows=int(series_rows), series_columns=tuple(columns),
                        series_stored=codec != PENDING_SERIES_CODEC)
        values = dict(id=run.id, created_at=run.created_at, name=name, status=status, scenario_json=_encode(scenario),
                      metrics_json=_encode(metrics), controller_json=_encode(controller), wall_time_s=run.wall_time_s,
                      record_every=run.record_every, series_rows=run.series_rows, series_columns=",".join(columns),
                      series_codec=codec, series_blob=blob)
        return run, values

    def _insert_run(self, values: dict[str, Any]) -> None:
        with self._write, self.engine.begin() as connection:  # one INSERT, no unit of work to flush
            connection.execute(insert(RunRow), values)
        self._wrote(len(values["series_blob"]) + sum(len(values[k]) for k in
                                                     ("scenario_json", "metrics_json", "controller_json")))

    def get_run(self, run_id: str) -> StoredRun | None:
        with self._session() as session:
            row = session.get(RunRow, run_id)
            return _run(row) if row is not None else None

    def run_series(self, run_id: str, wait_s: float = 30.0) -> tuple[np.ndarray, tuple[str, ...]] | None:
        """The stored series and its column names, or None for an unknown id.

        A series the writer thread has yet to write is waited for (at most ``wait_s``).

        Raises
        ------
        SeriesNotStored
            The run is stored but its series is not: still being written after ``wait_s``, or
            lost with a process that stopped before writing it and not recomputed since.
        """
        if not self._series_writer.wait(run_id, wait_s):
            raise SeriesNotStored(f"the series of run {run_id} is still being written; retry shortly")
        with self._session() as session:
            found = session.execute(select(RunRow.series_blob, RunRow.series_rows, RunRow.series_columns,
                                           RunRow.series_codec).where(RunRow.id == run_id)).first()
        if found is None:
            return None
        if found.series_codec == PENDING_SERIES_CODEC:
            raise SeriesNotStored(f"the series of run {run_id} was not stored: the server stopped before writing it "
                                  "and could not recompute it from the run's scenario (see the server log)")
        if found.series_codec not in SERIES_CODECS:
            raise ValueError(f"run {run_id}: unknown series codec {found.series_codec!r}")
        columns = tuple(found.series_columns.split(","))
        return decompress_series(found.series_blob, found.series_rows, len(columns), found.series_codec), columns

    def list_runs(self, offset: int = 0, limit: int = 50) -> tuple[list[StoredRun], int]:
        """Newest first, and the total count."""
        with self._session() as session:
            total = session.scalar(select(func.count()).select_from(RunRow)) or 0
            rows = session.scalars(select(RunRow).order_by(RunRow.created_at.desc(), RunRow.id)
                                   .offset(offset).limit(limit)).all()
            return [_run(r) for r in rows], int(total)

    def delete_run(self, run_id: str) -> bool:
        with self._write, self._session() as session, session.begin():
            return session.execute(delete(RunRow).where(RunRow.id == run_id)).rowcount > 0

    # --- formations ---------------------------------------------------------------------------
    def add_formation(self, formation_id: str, *, name: str, status: str, request: dict[str, Any], controller: Any,
                      mapping: dict[str, Any], metrics: dict[str, Any], pairs: list[dict[str, Any]],
                      members: Sequence[dict[str, Any]], wall_time_s: float) -> StoredFormation:
        """Store the row linking a formation's member runs (stored before, e.g. by :meth:`add_run_deferred`).

        Parameters
        ----------
        formation_id : str
            Its id (the same namespace as runs': ``GET /api/runs/{id}`` reads either).
        name, status : str
            The formation's name; ``completed``, or ``diverged`` when a member diverged.
        request : dict
            The formation's mapping request as flown.
        controller : str or dict
            The controller that flew every member (as the request named it).
        mapping : dict
            The shared map's summary (feasible, scales, separation).
        metrics : dict
            :func:`sim_core.satellite.formation.formation_metrics`.
        pairs : list of dict
            Each pair's range series (:func:`server.formations.pair_series`).
        members : sequence of dict
            One ``{"index", "run_id", "name", "vehicle", "status"}`` per member run, in member order.
        wall_time_s : float
            Time the one batch of all members took (s).

        Returns
        -------
        StoredFormation
            What a later :meth:`get_formation` returns (strict-JSON copies).
        """
        request, mapping, metrics, pairs = json_safe(request), json_safe(mapping), json_safe(metrics), json_safe(pairs)
        controller, members = json_safe(controller), json_safe(list(members))
        formation = StoredFormation(id=formation_id, created_at=utcnow(), name=name, status=status, request=request,
                                    controller=controller, mapping=mapping, metrics=metrics, pairs=pairs,
                                    members=members, wall_time_s=float(wall_time_s))
        values = dict(id=formation.id, created_at=formation.created_at, name=name, status=status,
                      request_json=_encode(request), controller_json=_encode(controller), mapping_json=_encode(mapping),
                      metrics_json=_encode(metrics), pairs_json=_encode(pairs),
                      members_json=_encode(members), wall_time_s=formation.wall_time_s)
        with self._write, self.engine.begin() as connection:
            connection.execute(insert(FormationRow), values)
        self._wrote(len(values["pairs_json"]) + len(values["metrics_json"]) + len(values["request_json"]))
        return formation

    def get_formation(self, formation_id: str) -> StoredFormation | None:
        """The stored formation, or None for an unknown id.

        Parameters
        ----------
        formation_id : str

        Returns
        -------
        StoredFormation or None
        """
        with self._session() as session:
            row = session.get(FormationRow, formation_id)
            return _formation(row) if row is not None else None

    def formation_of_run(self, run_id: str) -> tuple[str, int] | None:
        """The formation a run is a member of, and its member index (None: a run of its own).

        Parameters
        ----------
        run_id : str

        Returns
        -------
        tuple of (str, int) or None
            The formation's id and the run's member index.
        """
        return self.formations_of_runs([run_id]).get(run_id)

    FORMATION_LOOKUP_CHUNK = 400
    """Run ids looked up per query by :meth:`formations_of_runs` (one ``LIKE`` each, OR-ed: SQLite
    parses at most 1000 nested terms)."""

    def formations_of_runs(self, run_ids: Iterable[str]) -> dict[str, tuple[str, int]]:
        """Which of ``run_ids`` are members of a stored formation, each with its member index.

        One query for a page of runs (up to :attr:`FORMATION_LOOKUP_CHUNK` ids; more ids, one query
        per that many): the formations whose ``members_json`` names any of the ids, their members
        matched in Python. The ``runs`` table holds no link, so databases written before
        formations existed read as they are.

        Parameters
        ----------
        run_ids : iterable of str

        Returns
        -------
        dict
            ``{run_id: (formation_id, member_index)}`` for the member runs only; a run of its own
            (or an unknown id) is absent.
        """
        wanted = list(dict.fromkeys(run_ids))
        found: dict[str, tuple[str, int]] = {}
        for start in range(0, len(wanted), self.FORMATION_LOOKUP_CHUNK):
            chunk = wanted[start:start + self.FORMATION_LOOKUP_CHUNK]
            names = or_(*[FormationRow.members_json.contains(run_id, autoescape=True) for run_id in chunk])
            with self._session() as session:
                rows = session.execute(select(FormationRow.id, FormationRow.members_json).where(names)).all()
            looked_up = set(chunk)
            for formation_id, members in rows:
                for index, member in enumerate(json.loads(members)):
                    run_id = member.get("run_id")
                    if run_id in looked_up:
                        found[run_id] = (formation_id, int(member.get("index", index)))
        return found

    def delete_formation(self, formation_id: str) -> bool:
        """Delete a formation and its member runs; True if it was there.

        Parameters
        ----------
        formation_id : str

        Returns
        -------
        bool
        """
        with self._write, self._session() as session, session.begin():
            members = session.scalar(select(FormationRow.members_json).where(FormationRow.id == formation_id))
            if members is None:
                return False
            session.execute(delete(RunRow).where(RunRow.id.in_([m["run_id"] for m in json.loads(members)])))
            session.execute(delete(FormationRow).where(FormationRow.id == formation_id))
            return True

    # --- batches ------------------------------------------------------------------------------
    def add_batch(self, batch_id: str, *, kind: str, spec_json: str, total: int, chunk_size: int,
                  executor: str) -> StoredBatch:
        row = BatchRow(id=batch_id, created_at=utcnow(), status="queued", kind=kind, spec_json=spec_json,
                       total=int(total), done=0, chunk_size=int(chunk_size), executor=executor, attempts=0)
        with self._write, self._session() as session, session.begin():
            session.add(row)
        return _batch(row)

    def get_batch(self, batch_id: str) -> StoredBatch | None:
        """The batch (None when there is none). Every progress poll and each look of the coordinator
        reads it, so it is one Core ``SELECT`` built once (:data:`_SELECT_BATCH`; 0.1 ms), not an ORM
        session's ``get`` (0.5 ms) nor a statement built again on every call (twice the time)."""
        with self.engine.connect() as connection:
            row = connection.execute(_SELECT_BATCH, {"batch_id": batch_id}).one_or_none()
        return _batch(row) if row is not None else None

    def list_batches(self, statuses: Iterable[str] | None = None) -> list[StoredBatch]:
        """Oldest first, optionally only those in ``statuses``."""
        query = select(BatchRow).order_by(BatchRow.created_at, BatchRow.id)
        if statuses is not None:
            query = query.where(BatchRow.status.in_(tuple(statuses)))
        with self._session() as session:
            return [_batch(r) for r in session.scalars(query).all()]

    def count_active_batches(self) -> int:
        with self._session() as session:
            return int(session.scalar(select(func.count()).select_from(BatchRow)
                                      .where(BatchRow.status.in_(ACTIVE_BATCH_STATES))) or 0)

    def set_batch_status(self, batch_id: str, status: str, *, only_if: Iterable[str] | None = None,
                         error: str | None = None, summary: dict[str, Any] | None = None,
                         started: bool = False, count_attempt: bool = False, reopen: bool = False) -> bool:
        """Change a batch's status (only from one of ``only_if`` when given); True if it changed.

        ``reopen`` clears the error, summary and finish time (a resumed batch)."""
        values: dict[str, Any] = {"status": status}
        if reopen:
            values.update(error=None, summary_json=None, finished_at=None)
        if error is not None and not reopen:
            values["error"] = error
        if summary is not None:
            values["summary_json"] = dumps(summary)
        if started:
            values["started_at"] = utcnow()
        if count_attempt:
            values["attempts"] = BatchRow.attempts + 1
        if status in FINISHED_BATCH_STATES:
            values["finished_at"] = utcnow()
        query = update(BatchRow).where(BatchRow.id == batch_id)
        if only_if is not None:
            query = query.where(BatchRow.status.in_(tuple(only_if)))
        with self._write, self._session() as session, session.begin():
            changed = session.execute(query.values(**values)).rowcount > 0
        if changed:
            self._batch_changed(batch_id)
        return changed

    def add_members(self, batch_id: str, start: int, metrics: Sequence[dict[str, Any]]) -> int:
        """Store members ``start, start+1, …`` (already stored ones are kept) in one transaction.

        Returns
        -------
        int
            Members of the batch now stored.
        """
        return self.add_encoded_members(batch_id, start, [dumps(m) for m in metrics])

    def add_encoded_members(self, batch_id: str, start: int, metrics_json: Sequence[str]) -> int:
        """:meth:`add_members` of metrics already encoded by :func:`dumps` (a pool worker encodes its
        chunk's, so that the API process does not).

        Returns
        -------
        int
            Members of the batch now stored.
        """
        members = BatchMemberRow.__table__
        with self._write, self.engine.begin() as connection:
            existing = set(connection.execute(select(members.c.index).where(
                members.c.batch_id == batch_id, members.c.index >= start,
                members.c.index < start + len(metrics_json))).scalars())
            rows = [dict(batch_id=batch_id, index=start + k, metrics_json=m)
                    for k, m in enumerate(metrics_json) if start + k not in existing]
            if rows:  # one Core executemany INSERT: the ORM's bulk insert cost 3x as much, its unit of work 0.2 ms a member
                connection.execute(insert(members), rows)
            done = int(connection.execute(select(func.count()).select_from(members)
                                          .where(members.c.batch_id == batch_id)).scalar() or 0)
            connection.execute(update(BatchRow.__table__).where(BatchRow.__table__.c.id == batch_id).values(done=done))
        self._wrote(sum(len(r["metrics_json"]) + 16 for r in rows))
        self._batch_changed(batch_id)
        return done

    def finished_members(self, batch_id: str) -> set[int]:
        with self._session() as session:
            return set(session.scalars(select(BatchMemberRow.index)
                                       .where(BatchMemberRow.batch_id == batch_id)).all())

    def member_metrics(self, batch_id: str) -> list[dict[str, Any]]:
        """Every stored member's metrics, in member order."""
        with self._session() as session:
            rows = session.scalars(select(BatchMemberRow.metrics_json).where(BatchMemberRow.batch_id == batch_id)
                                   .order_by(BatchMemberRow.index)).all()
        return [json.loads(r) for r in rows]

    def list_members(self, batch_id: str, offset: int = 0, limit: int = 100) -> tuple[list[tuple[int, dict]], int]:
        """``[(index, metrics)]`` in member order and the number stored."""
        with self._session() as session:
            total = session.scalar(select(func.count()).select_from(BatchMemberRow)
                                   .where(BatchMemberRow.batch_id == batch_id)) or 0
            rows = session.execute(select(BatchMemberRow.index, BatchMemberRow.metrics_json)
                                   .where(BatchMemberRow.batch_id == batch_id)
                                   .order_by(BatchMemberRow.index).offset(offset).limit(limit)).all()
        return [(r.index, json.loads(r.metrics_json)) for r in rows], int(total)

    # --- retention ----------------------------------------------------------------------------
    def stored_bytes(self) -> int:
        """Bytes of the stored series and batch members (what grows; rows' fixed fields not counted)."""
        with self._session() as session:
            series = session.scalar(select(func.coalesce(func.sum(func.length(RunRow.series_blob)), 0)))
            members = session.scalar(select(func.coalesce(func.sum(func.length(BatchMemberRow.metrics_json)), 0)))
        return int(series or 0) + int(members or 0)

    def prune(self, max_items: int | None = None, max_mb: float | None = None) -> list[tuple[str, str]]:
        """Delete the oldest runs and finished batches until at most ``max_items`` of them are stored
        and they take at most ``max_mb`` MiB; queued and running batches are never touched, nor is
        the newest item (so the run a client was just answered about is there to read).

        A formation goes as one item with its member runs (it counts as its members' runs and their
        bytes plus its pair series): a pruned formation leaves no member behind, nor a member its
        formation.

        Parameters
        ----------
        max_items : int, optional
            Most runs and finished batches kept.
        max_mb : float, optional
            Most MiB of series and batch members kept.

        Returns
        -------
        list of (kind, id)
            What was deleted, oldest first (kind ``"run"``, ``"formation"`` or ``"batch"``).
        """
        if max_items is None and max_mb is None:
            return []
        with self._session() as session:
            runs = session.execute(select(RunRow.created_at, RunRow.id, func.length(RunRow.series_blob))).all()
            member_bytes = dict(session.execute(
                select(BatchMemberRow.batch_id, func.sum(func.length(BatchMemberRow.metrics_json)))
                .group_by(BatchMemberRow.batch_id)).all())
            batches = session.execute(select(BatchRow.created_at, BatchRow.id)
                                      .where(BatchRow.status.in_(FINISHED_BATCH_STATES))).all()
            running_bytes = sum(int(member_bytes.get(b, 0) or 0) for b in session.scalars(
                select(BatchRow.id).where(BatchRow.status.in_(ACTIVE_BATCH_STATES))).all())
            formations = session.execute(select(FormationRow.created_at, FormationRow.id, FormationRow.members_json,
                                                func.length(FormationRow.pairs_json))).all()
        run_bytes = {i: int(n or 0) for _, i, n in runs}
        grouped: list[tuple[datetime, str, str, int, int]] = []  # (time, kind, id, bytes, runs it holds)
        in_formation: set[str] = set()
        for t, formation_id, members_json, pairs_bytes in formations:
            members = [m["run_id"] for m in json.loads(members_json) if m["run_id"] in run_bytes]
            in_formation.update(members)
            grouped.append((_aware(t), "formation", formation_id,
                            sum(run_bytes[m] for m in members) + int(pairs_bytes or 0), len(members)))
        items = sorted([(_aware(t), "run", i, int(n or 0), 1) for t, i, n in runs if i not in in_formation]
                       + [(_aware(t), "batch", i, int(member_bytes.get(i, 0) or 0), 1) for t, i in batches]
                       + grouped)
        count = sum(item[4] for item in items)
        size = sum(item[3] for item in items) + running_bytes
        limit_bytes = math.inf if max_mb is None else max_mb * 2**20
        limit_items = math.inf if max_items is None else max_items
        deleted: list[tuple[str, str]] = []
        delete_item = {"run": self.delete_run, "formation": self.delete_formation,
                       "batch": lambda item_id: self.delete_batch(item_id, only_finished=True)}
        for _, kind, item_id, nbytes, held in items[:-1]:  # the newest item (the run just answered) always stays
            if count <= limit_items and size <= limit_bytes:
                break
            if delete_item[kind](item_id):
                deleted.append((kind, item_id))
            count -= held
            size -= nbytes
        return deleted

    def delete_batch(self, batch_id: str, only_finished: bool = False) -> bool:
        """Delete a batch and its members (with ``only_finished``, only if it is done, failed or cancelled)."""
        with self._write, self._session() as session, session.begin():
            if only_finished:
                status = session.scalar(select(BatchRow.status).where(BatchRow.id == batch_id))
                if status not in FINISHED_BATCH_STATES:
                    return False
            session.execute(delete(BatchMemberRow).where(BatchMemberRow.batch_id == batch_id))
            deleted = session.execute(delete(BatchRow).where(BatchRow.id == batch_id)).rowcount > 0
        if deleted:
            self._batch_changed(batch_id)
        return deleted
