"""``GET /api/batches/{id}?wait_s=``: the answer is held until the batch's next change (a chunk
stored, its status changed, the batch deleted), so a client sees ``done`` at once without polling.

The chunks run in threads behind a gate the test opens, so the test decides when the batch changes.
"""
from __future__ import annotations

import asyncio
import threading

import pytest
from fastapi.testclient import TestClient

from polling import wait_for
from thread_backend import ThreadBackend
from server.app import create_app
from server.batch_changes import MAX_WAIT_S, BatchChanges
from server.executor import run_chunk_job
from server.settings import Settings

SCENARIO = {"controller": {"type": "pd"}, "reference": {"type": "hover", "position_m": [0, 0, 1]}, "duration_s": 1.0}
SPEC = {"scenario": SCENARIO, "monte_carlo": {"runs": 6, "seed": 4}}


class GatedBackend(ThreadBackend):
    """Runs chunks in threads, each only once the test lets one more through (``release``)."""

    name = "gated"

    def __init__(self) -> None:
        super().__init__()
        self.permits = threading.Semaphore(0)

    def release(self, chunks: int = 1) -> None:
        for _ in range(chunks):
            self.permits.release()

    def submit(self, spec_json, start, stop, signal=None, job=run_chunk_job):
        def gated():
            if not self.permits.acquire(timeout=60):
                raise RuntimeError("the test never let this chunk run")
            return job(spec_json, start, stop)
        return self.pool.submit(gated)

    def close(self):
        self.release(16)
        super().close()


@pytest.fixture
def gated(tmp_path):
    app = create_app(Settings(data_dir=tmp_path, live_view=False, batch_chunk_size=3))
    backend = GatedBackend()
    with TestClient(app) as client:
        app.state.quadsat.batches._backend = backend
        yield client, backend, app.state.quadsat.batches.changes


def _get_in_thread(client, path, params):
    answer: dict = {}
    thread = threading.Thread(target=lambda: answer.update(client.get(path, params=params).json()), daemon=True)
    thread.start()
    return thread, answer


def test_a_waiting_request_answers_at_the_batchs_next_change_not_at_its_timeout(gated):
    client, backend, changes = gated
    batch = client.post("/api/batches", json=SPEC).json()
    path = f"/api/batches/{batch['id']}"
    wait_for(lambda: client.get(path).json()["status"] == "running", timeout_s=30)

    held = client.get(path, params={"wait_s": 0.2}).json()  # nothing may change: answered after wait_s, as it was
    assert held["status"] == "running" and held["done"] == 0

    thread, answer = _get_in_thread(client, path, {"wait_s": MAX_WAIT_S})
    wait_for(lambda: changes.waiting() == 1, timeout_s=30)  # it waits, on the event loop
    backend.release()  # one chunk of three members may finish: the batch changes
    thread.join(MAX_WAIT_S - 2)
    assert not thread.is_alive(), "the waiting request was not answered at the change"
    assert answer["status"] == "running" and answer["done"] == 3  # the change it waited for, the other chunk held
    assert changes.waiting() == 0

    thread, answer = _get_in_thread(client, path, {"wait_s": MAX_WAIT_S})
    wait_for(lambda: changes.waiting() == 1, timeout_s=30)
    backend.release()
    thread.join(MAX_WAIT_S - 2)
    assert not thread.is_alive()
    assert answer["done"] == 6  # woken by the last chunk stored (its status may still be running: summarising)
    final = answer
    while final["status"] == "running":  # as a client waits: each answer comes at the next change
        final = client.get(path, params={"wait_s": MAX_WAIT_S}).json()
    assert final["status"] == "done" and final["done"] == 6 and final["summary"]["energy_j"]["count"] == 6

    again = client.get(path, params={"wait_s": MAX_WAIT_S}).json()  # a finished batch: answered at once
    assert again == final


def test_a_request_waiting_on_a_batch_that_is_deleted_gets_404(gated):
    client, backend, changes = gated
    batch = client.post("/api/batches", json=SPEC).json()
    path = f"/api/batches/{batch['id']}"
    wait_for(lambda: client.get(path).json()["status"] == "running", timeout_s=30)
    answer: dict = {}
    thread = threading.Thread(target=lambda: answer.update(
        status=client.get(path, params={"wait_s": MAX_WAIT_S}).status_code), daemon=True)
    thread.start()
    wait_for(lambda: changes.waiting() == 1, timeout_s=30)
    assert client.delete(path).json()["status"] == "cancelled"  # the change wakes it: cancelled
    thread.join(MAX_WAIT_S - 2)
    assert not thread.is_alive() and answer["status"] == 200
    backend.release(2)
    assert client.delete(path).status_code == 204
    assert client.get(path, params={"wait_s": MAX_WAIT_S}).status_code == 404


@pytest.mark.parametrize("value", [-0.1, MAX_WAIT_S + 0.5, "nan", "inf", "soon"])
def test_wait_s_out_of_its_range_is_refused_naming_it(gated, value):
    client, _, _ = gated
    batch = client.post("/api/batches", json=SPEC).json()
    response = client.get(f"/api/batches/{batch['id']}", params={"wait_s": value})
    assert response.status_code == 422
    assert [e["field"] for e in response.json()["errors"]] == ["wait_s"]  # as the other query parameters are named


def test_batch_changes_wake_a_watcher_from_another_thread_and_forget_it_after():
    changes = BatchChanges()

    async def scenario():
        with changes.watch("a") as a_changed, changes.watch("b") as b_changed:
            assert changes.waiting() == 2
            threading.Thread(target=changes.notify, args=("a",)).start()
            await asyncio.wait_for(a_changed, 30)
            assert not b_changed.done()  # only the batch that changed
        assert changes.waiting() == 0
        changes.notify("b")  # nobody waits: nothing happens

    # In a thread of its own: a test before this one in the same process (the browser's) may have
    # left an event loop running in this thread, where asyncio.run() refuses to start another.
    failure: list[BaseException] = []
    thread = threading.Thread(target=lambda: _run_catching(scenario, failure))
    thread.start()
    thread.join(60)
    assert not thread.is_alive() and not failure, failure


def _run_catching(scenario, failure: list) -> None:
    try:
        asyncio.run(scenario())
    except BaseException as exc:  # reported by the test's thread
        failure.append(exc)
