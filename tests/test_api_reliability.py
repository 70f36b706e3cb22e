"""Reliability of the request path: a liveness probe free of the run queue, bounded waits for the
simulator, no work for clients that left, memory refused up front, and storage codecs."""
from __future__ import annotations

import asyncio
import socket
import threading
import time

import numpy as np
import pytest
import uvicorn
import zstandard
from fastapi.testclient import TestClient

from server.app import create_app
from server.executor import ClientGone, QueueFull, RunSlots
from server.settings import Settings
from server.storage import SHUFFLE_ZSTD_SERIES_CODEC, ZLIB_SERIES_CODEC, compress_series, decompress_series

RUN = {"controller": {"type": "pd"}, "duration_s": 0.2}


@pytest.fixture(scope="module")
def app(tmp_path_factory):
    return create_app(Settings(data_dir=tmp_path_factory.mktemp("reliability"), live_view=False, workers=1,
                               max_waiting_runs=30, run_wait_s=30))


@pytest.fixture(scope="module")
def client(app):
    with TestClient(app) as c:
        yield c


def hold(slots: RunSlots) -> tuple[threading.Event, threading.Thread]:
    """Occupy the simulator from another thread until the returned event is set."""
    held, release = threading.Event(), threading.Event()

    def occupy():
        with slots:
            held.set()
            release.wait(30)

    thread = threading.Thread(target=occupy)
    thread.start()
    assert held.wait(10)
    return release, thread


def anyio_workers() -> int:
    return sum(t.name.startswith("AnyIO worker thread") and t.is_alive() for t in threading.enumerate())


def test_waiting_runs_hold_no_worker_thread_and_health_still_answers(client, app):
    slots = app.state.quadsat.run_slots
    client.post("/api/runs", json=RUN)  # the worker threads a run uses exist from now on
    release, holder = hold(slots)
    before = client.get("/api/runs").json()["total"]
    threads_before = anyio_workers()
    answers: list[int] = []
    posts = [threading.Thread(target=lambda: answers.append(client.post("/api/runs", json=RUN).status_code))
             for _ in range(12)]
    try:
        for t in posts:
            t.start()
        deadline = time.monotonic() + 20
        while slots._waiting < 13 and time.monotonic() < deadline:  # the holder and 12 waiting runs
            time.sleep(0.01)
        assert slots._waiting == 13
        # A sync route would park each waiting run on a worker thread: 12 more threads.
        assert anyio_workers() - threads_before < 6
        for _ in range(5):
            health = client.get("/api/health")
            assert health.status_code == 200 and health.json()["status"] == "ok"
    finally:
        release.set()
        holder.join()
        for t in posts:
            t.join(60)
    assert answers == [201] * 12
    assert client.get("/api/runs").json()["total"] == before + 12


def test_a_wait_for_the_simulator_is_bounded():
    slots = RunSlots(max_waiting=4, wait_s=0.2)
    release, holder = hold(slots)
    try:
        with pytest.raises(QueueFull, match="QUADSAT_RUN_WAIT_S"):
            with slots:
                pass

        async def waiting():
            async with slots.slot():
                pass

        with pytest.raises(QueueFull, match="QUADSAT_RUN_WAIT_S"):
            run_coroutine(waiting())
        assert slots._waiting == 1  # only the holder: the timed-out waits left the queue
    finally:
        release.set()
        holder.join()


def test_run_wait_timeout_answers_429(tmp_path):
    with TestClient(create_app(Settings(data_dir=tmp_path, live_view=False, run_wait_s=0.3))) as c:
        release, holder = hold(c.app.state.quadsat.run_slots)
        try:
            response = c.post("/api/runs", json=RUN)
            assert response.status_code == 429 and "QUADSAT_RUN_WAIT_S" in response.json()["detail"]
        finally:
            release.set()
            holder.join()
        assert c.post("/api/runs", json=RUN).status_code == 201


def test_a_waiting_run_whose_client_left_is_not_computed():
    slots = RunSlots(max_waiting=4, wait_s=30)
    release, holder = hold(slots)
    ran = []

    async def waiting():
        gone = asyncio.Event()
        asyncio.get_running_loop().call_later(0.2, gone.set)

        async def disconnected() -> bool:
            return gone.is_set()

        async with slots.slot(disconnected):
            ran.append(True)

    try:
        with pytest.raises(ClientGone):
            run_coroutine(waiting())
    finally:
        release.set()
        holder.join()
    assert not ran and slots._waiting == 0


def test_a_run_that_did_not_wait_does_not_ask_whether_its_client_left():
    slots = RunSlots(max_waiting=4, wait_s=5)
    asked = []

    async def disconnected() -> bool:
        asked.append(True)
        return True  # would refuse the run if asked

    async def run():
        async with slots.slot(disconnected):
            asked.append("ran")

    run_coroutine(run())
    assert asked == ["ran"] and slots._waiting == 0


def test_a_run_frees_the_simulator_before_its_block_ends():
    """The run's worker frees the simulator (and its place in the queue) as soon as its simulation
    is done, so that the next run computes while this one is stored; freeing twice is harmless."""
    slots = RunSlots(max_waiting=4, wait_s=5)
    seen = {}

    async def run():
        async with slots.slot() as free_simulator:
            seen["held"] = slots._waiting, slots._lock.locked()
            free_simulator()
            free_simulator()
            seen["freed"] = slots._waiting, slots._lock.locked()
            with slots:  # another run gets the simulator while this block still runs
                seen["next"] = slots._waiting
        seen["after"] = slots._waiting, slots._lock.locked()

    run_coroutine(run())
    assert seen == {"held": (1, True), "freed": (0, False), "next": 1, "after": (0, False)}


def run_coroutine(coroutine):
    """``asyncio.run`` in a thread of its own: the browser tests' Playwright (sync API) leaves an event
    loop running in the main thread of a test process, where ``asyncio.run`` refuses to start."""
    outcome: dict = {}

    def target():
        try:
            outcome["value"] = asyncio.run(coroutine)
        except BaseException as exc:  # re-raised in the caller's thread
            outcome["error"] = exc

    thread = threading.Thread(target=target)
    thread.start()
    thread.join()
    if "error" in outcome:
        raise outcome["error"]
    return outcome.get("value")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_real_server_skips_the_run_of_a_client_that_hung_up(tmp_path):
    app = create_app(Settings(data_dir=tmp_path, live_view=False))
    port = _free_port()
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    try:
        while not server.started:
            time.sleep(0.02)
        storage = app.state.quadsat.storage
        release, holder = hold(app.state.quadsat.run_slots)
        try:
            body = b'{"controller": {"type": "pd"}, "duration_s": 0.2}'
            with socket.create_connection(("127.0.0.1", port)) as sock:
                sock.sendall(b"POST /api/runs HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
                             b"Content-Length: %d\r\n\r\n" % len(body) + body)
                deadline = time.monotonic() + 10
                while app.state.quadsat.run_slots._waiting < 2 and time.monotonic() < deadline:
                    time.sleep(0.01)
                assert app.state.quadsat.run_slots._waiting == 2  # it waits for the simulator
            time.sleep(0.5)  # the client is gone; the server notices within its disconnect check period
        finally:
            release.set()
            holder.join()
        deadline = time.monotonic() + 10
        while app.state.quadsat.run_slots._waiting and time.monotonic() < deadline:
            time.sleep(0.01)
        assert app.state.quadsat.run_slots._waiting == 0
        assert storage.list_runs()[1] == 0  # never computed, never stored
    finally:
        server.should_exit = True
        thread.join(30)


def test_memory_estimate_refuses_oversized_requests_naming_the_field(tmp_path):
    settings = Settings(data_dir=tmp_path, live_view=False, max_memory_mb=64, max_series_rows=2_000_001,
                        max_duration_s=3600)
    with TestClient(create_app(settings)) as c:
        long_run = {**RUN, "duration_s": 600.0, "physics_rate_hz": 2000, "control_rate_hz": 100}
        response = c.post("/api/runs", json=long_run)
        assert response.status_code == 422
        (error,) = response.json()["errors"]
        assert error["field"] == "duration_s" and "QUADSAT_MAX_MEMORY_MB" in error["message"]
        sweep = {"scenario": {**RUN, "duration_s": 1.0}, "sweep": {"parameter": "reference.position_m.2",
                                                                     "values": [1.0 + i / 1e3 for i in range(4000)]}}
        big_chunks = Settings(data_dir=tmp_path / "b", live_view=False, max_memory_mb=64, batch_chunk_size=4000)
        with TestClient(create_app(big_chunks)) as b:
            response = b.post("/api/batches", json=sweep)
            assert response.status_code == 422
            assert response.json()["errors"][0]["field"] == "scenario.duration_s"
        assert c.post("/api/runs", json=RUN).status_code == 201


def test_series_written_with_the_earlier_codecs_still_read():
    import zlib

    table = np.random.default_rng(3).normal(size=(50, 7))
    columns = np.ascontiguousarray(table.T)
    legacy = zlib.compress(np.ascontiguousarray(columns.view(np.uint8).reshape(-1, 8).T).tobytes(), 1)
    assert np.array_equal(decompress_series(legacy, 50, 7, ZLIB_SERIES_CODEC), table)
    assert np.array_equal(decompress_series(compress_series(table), 50, 7), table)
    shuffled_zstd = zstandard.ZstdCompressor(level=1).compress(  # the codec before the differences
        np.ascontiguousarray(columns.view(np.uint8).reshape(-1, 8).T).tobytes())
    assert np.array_equal(decompress_series(shuffled_zstd, 50, 7, SHUFFLE_ZSTD_SERIES_CODEC), table)
    with pytest.raises(ValueError, match="unknown series codec"):
        decompress_series(legacy, 50, 7, "f8-lz4")


def test_the_compiled_loops_release_the_gil():
    # A run computes in a worker thread; holding the GIL there would stall the event loop (and the
    # liveness probe, and the storage's series writer) for a whole chunk of simulation. Every
    # compiled entry point a run or batch enters from Python: the reference loop and both of the
    # vectorised kernel's (a single run goes through run_block).
    from sim_core.integrate import run_batch
    from sim_core.integrate_vectorised import run_block, run_blocks

    for entry in (run_batch, run_block, run_blocks):
        assert entry.targetoptions.get("nogil") is True, entry.__name__


def test_a_lifespan_run_twice_keeps_one_coordinator(tmp_path):
    # schemathesis and nested test clients run the app's lifespan again inside the first one.
    app = create_app(Settings(data_dir=tmp_path, live_view=False, workers=1))
    manager = app.state.quadsat.batches
    with TestClient(app) as outer:
        thread = manager._thread
        with TestClient(app):
            assert manager._thread is thread
        assert thread.is_alive()  # the inner exit did not stop the coordinator the outer one uses
        batch = outer.post("/api/batches", json={"scenario": RUN, "monte_carlo": {"runs": 2}}).json()
        deadline = time.monotonic() + 120
        while outer.get(f"/api/batches/{batch['id']}").json()["status"] != "done":
            assert time.monotonic() < deadline
            time.sleep(0.05)
    thread.join(5)
    assert not thread.is_alive()
