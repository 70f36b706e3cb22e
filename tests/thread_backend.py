"""A batch backend that runs chunks in threads of the test's process (the coordinator's interface,
as :class:`server.executor.LocalBackend` offers it), for tests that decide how chunks end."""
from __future__ import annotations

import concurrent.futures as cf


class ThreadBackend:
    """Chunks in a pool of two threads; subclasses decide what :meth:`submit` runs."""

    name = "threads"
    workers = 2

    def __init__(self) -> None:
        self.pool = cf.ThreadPoolExecutor(2)
        self.resets = 0

    @staticmethod
    def is_worker_loss(exc: BaseException) -> bool:
        return False

    def wait(self, handles, timeout):
        done, pending = cf.wait(handles, timeout=timeout, return_when=cf.FIRST_COMPLETED)
        return set(done), set(pending)

    def result(self, handle):
        return handle.result()

    def cancel(self, handles):
        for h in handles:
            h.cancel()

    def reset(self):
        self.resets += 1

    def signal_cancel(self, signal):
        pass

    def live_workers(self):
        return 2

    def close(self):
        self.pool.shutdown()
