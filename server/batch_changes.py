"""Waiting for a batch to change: ``GET /api/batches/{id}?wait_s=…`` answers at the batch's next
change instead of being polled.

The storage calls :meth:`BatchChanges.notify` after every committed change of a batch (a chunk's
members stored, its status changed, the batch deleted), from whichever thread wrote it; a
request waiting on the event loop for that batch wakes at once. A client that waits this way
learns that a batch is done as soon as it is, and the server spends nothing on it meanwhile (a
progress poll costs the API process about 0.7 ms of CPU, and one every 20 ms takes from the
pool's workers on a machine with few cores).
"""
from __future__ import annotations

import asyncio
import contextlib
import threading
from collections.abc import Iterator

MAX_WAIT_S = 10.0
"""Longest ``wait_s`` a request may ask for (s): a stopping server waits for the requests in progress."""


class BatchChanges:
    """Batches' next changes, awaited on event loops and announced from any thread."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._waiters: dict[str, list[tuple[asyncio.AbstractEventLoop, asyncio.Future[None]]]] = {}

    def notify(self, batch_id: str) -> None:
        """Wake every request waiting for a change of ``batch_id`` (callable from any thread).

        Parameters
        ----------
        batch_id : str
        """
        with self._lock:
            waiters = self._waiters.pop(batch_id, [])
        for loop, future in waiters:
            with contextlib.suppress(RuntimeError):  # its loop has closed: nobody waits there any more
                loop.call_soon_threadsafe(_wake, future)

    @contextlib.contextmanager
    def watch(self, batch_id: str) -> Iterator[asyncio.Future[None]]:
        """A future, done at the batch's next change after this call, on the running event loop.

        Enter it before reading the batch, so that no change between the read and the wait is missed.

        Parameters
        ----------
        batch_id : str

        Yields
        ------
        asyncio.Future
        """
        loop = asyncio.get_running_loop()
        future: asyncio.Future[None] = loop.create_future()
        entry = (loop, future)
        with self._lock:
            self._waiters.setdefault(batch_id, []).append(entry)
        try:
            yield future
        finally:
            with self._lock:
                waiting = self._waiters.get(batch_id)
                if waiting is not None and entry in waiting:
                    waiting.remove(entry)
                    if not waiting:
                        del self._waiters[batch_id]

    def waiting(self) -> int:
        """Requests waiting now (all batches).

        Returns
        -------
        int
        """
        with self._lock:
            return sum(len(w) for w in self._waiters.values())


def _wake(future: asyncio.Future[None]) -> None:
    if not future.done():
        future.set_result(None)
