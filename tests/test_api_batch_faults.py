"""Batches under faults: cancel stops the workers, a stalled batch fails with a reason, chunks lost
with a Dask scheduler connection are resubmitted, failed or cancelled batches resume computing only
their missing members, and retention prunes oldest first (issue 14, items 5, 6, 9)."""
from __future__ import annotations

import concurrent.futures as cf
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import update

from server.app import create_app
from server.executor import BatchManager, DaskBackend, run_chunk_job
from server.settings import Settings
from server.storage import BatchMemberRow, Storage, dumps
from sim_core.uncertainty import BatchSpec, run_chunk, summarize
from polling import wait_for
from thread_backend import ThreadBackend


SCENARIO = {"controller": {"type": "pd"}, "reference": {"type": "hover", "position_m": [0, 0, 1]}, "duration_s": 1.0}
FINISHED = ("done", "failed", "cancelled")
CLOCK_TICKS = os.sysconf("SC_CLK_TCK")


def finished(client: TestClient, batch_id: str, timeout_s: float = 120.0) -> dict:
    return wait_for(lambda: (b := client.get(f"/api/batches/{batch_id}").json())["status"] in FINISHED and b,
                    timeout_s)


def cpu_seconds(pids: list[int]) -> float:
    total = 0
    for pid in pids:
        try:
            fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        total += int(fields[11]) + int(fields[12])  # utime, stime
    return total / CLOCK_TICKS


def members_of(client: TestClient, batch_id: str) -> dict[int, dict]:
    items = client.get(f"/api/batches/{batch_id}/runs", params={"limit": 1000}).json()["items"]
    return {m["index"]: m["metrics"] for m in items}


def test_cancel_stops_the_running_chunks(tmp_path):
    app = create_app(Settings(data_dir=tmp_path, live_view=False, workers=2, batch_chunk_size=1))
    with TestClient(app) as c:
        warm = c.post("/api/batches", json={"scenario": SCENARIO, "monte_carlo": {"runs": 2}}).json()["id"]
        assert finished(c, warm, 240)["status"] == "done"  # the pool is up and has loaded the compiled loop
        # Chunks of one 600 s flight at 8 kHz: seconds of work each, so the cancel lands inside chunks.
        spec = {"scenario": {**SCENARIO, "duration_s": 600.0, "physics_rate_hz": 8000}, "monte_carlo": {"runs": 8}}
        batch_id = c.post("/api/batches", json=spec).json()["id"]
        pids = app.state.quadsat.batches.backend.worker_pids()
        busy = cpu_seconds(pids)
        time.sleep(1.5)
        assert cpu_seconds(pids) - busy > 0.2, "the workers compute before the cancel"
        done_at_cancel = c.get(f"/api/batches/{batch_id}").json()["done"]
        assert c.delete(f"/api/batches/{batch_id}").json()["status"] == "cancelled"
        time.sleep(1.0)  # a chunk looks at its cancel signal every simulated second
        idle = cpu_seconds(pids)
        time.sleep(3.0)
        used = cpu_seconds(pids) - idle
        assert used < 0.5, f"workers used {used:.2f} CPU-s in the 3 s after the cancel"
        final = c.get(f"/api/batches/{batch_id}").json()
        assert final["status"] == "cancelled" and final["done"] == len(members_of(c, batch_id)) < 8
        assert final["done"] - done_at_cancel <= 2  # at most the chunks finishing as the cancel came
        wait_for(lambda: batch_id not in app.state.quadsat.batches._signals, 30)  # nothing kept per batch


def test_resume_computes_only_the_missing_members_and_equals_an_uninterrupted_run(tmp_path):
    # 60 s members: the batch is still running when the test has seen two members done and cancels
    # (with 5 s ones, 24 members could all finish in that time and the DELETE deleted a done batch).
    spec = {"scenario": {**SCENARIO, "duration_s": 60.0, "disturbances": {"position_noise_m": 0.01}},
            "monte_carlo": {"runs": 24, "seed": 8, "inertia_scale": {"mean": 1.0, "std": 0.2}}}
    app = create_app(Settings(data_dir=tmp_path, live_view=False, workers=2, batch_chunk_size=2))
    with TestClient(app) as c:
        batch_id = c.post("/api/batches", json=spec).json()["id"]
        wait_for(lambda: c.get(f"/api/batches/{batch_id}").json()["done"] >= 2, 240, 0.005)
        assert c.delete(f"/api/batches/{batch_id}").json()["status"] == "cancelled"
        before = members_of(c, batch_id)
        assert 0 < len(before) < 24
        marker = min(before)  # marked in the database: a resume that recomputed it would overwrite the mark
        storage = app.state.quadsat.storage
        with storage._session() as session, session.begin():
            session.execute(update(BatchMemberRow).where(BatchMemberRow.batch_id == batch_id,
                                                         BatchMemberRow.index == marker)
                            .values(metrics_json=json.dumps({**before[marker], "energy_j": -1.0})))
        before[marker] = {**before[marker], "energy_j": -1.0}
        resumed = c.post(f"/api/batches/{batch_id}/resume")
        assert resumed.status_code == 202 and resumed.json()["status"] in ("queued", "running")
        assert resumed.json()["error"] is None
        final = finished(c, batch_id)
        assert final["status"] == "done" and final["done"] == 24 and final["attempts"] >= 2
        after = members_of(c, batch_id)
        assert all(after[i] == before[i] for i in before)
        assert after[marker]["energy_j"] == -1.0  # kept, not recomputed
        clean = run_chunk(BatchSpec.model_validate(spec), 0, 24)
        assert [after[i]["energy_j"] for i in range(24) if i != marker] == [
            m["energy_j"] for i, m in enumerate(clean) if i != marker]
        assert final["summary"]["energy_j"]["count"] == 24
        again = c.post(f"/api/batches/{batch_id}/resume")
        assert again.status_code == 409 and again.json()["errors"][0]["field"] == "batch_id"
        assert c.post("/api/batches/nope/resume").status_code == 404


class FlakyBackend(ThreadBackend):
    """Runs chunks in threads; the first ``losses`` chunks end as a lost Dask scheduler connection
    ends a client's futures (cancelled), and are classified by the Dask backend's own rule."""

    name = "flaky"
    is_worker_loss = staticmethod(DaskBackend.is_worker_loss)

    def __init__(self, losses: int) -> None:
        super().__init__()
        self.losses = losses
        self.lock = threading.Lock()

    def submit(self, spec_json, start, stop, signal=None, job=run_chunk_job):
        with self.lock:
            lose, self.losses = self.losses > 0, self.losses - 1
        if lose:
            future = cf.Future()
            future.cancel()
            future.set_running_or_notify_cancel()
            return future
        return self.pool.submit(job, spec_json, start, stop)


def test_chunks_lost_with_the_scheduler_connection_are_resubmitted(tmp_path):
    settings = Settings(data_dir=tmp_path, live_view=False, batch_chunk_size=3)
    storage = Storage(settings.resolved_database_url)
    backend = FlakyBackend(losses=2)
    manager = BatchManager(storage, settings, backend=backend)
    manager.start()
    try:
        spec = BatchSpec.model_validate({"scenario": SCENARIO, "monte_carlo": {"runs": 9, "seed": 2}})
        batch = manager.submit(spec)
        final = wait_for(lambda: (b := storage.get_batch(batch.id)).status in FINISHED and b)
        assert final.status == "done" and final.done == 9 and final.attempts == 2 and backend.resets == 1
        metrics = storage.member_metrics(batch.id)
        assert [m["energy_j"] for m in metrics] == [m["energy_j"] for m in run_chunk(spec, 0, 9)]
    finally:
        manager.stop()
        storage.close()


def test_a_batch_summarises_its_chunks_as_stored_without_reading_them_back(tmp_path, monkeypatch):
    """The coordinator summarises a batch from the chunks' own decoded metrics: the summary is that
    of the members as stored, which are the in-process members' JSON, bit for bit."""
    settings = Settings(data_dir=tmp_path, live_view=False, batch_chunk_size=4)
    storage = Storage(settings.resolved_database_url)
    manager = BatchManager(storage, settings, backend=FlakyBackend(losses=0))
    spec = BatchSpec.model_validate({"scenario": SCENARIO, "monte_carlo": {"runs": 10, "seed": 3}})
    reads = []
    monkeypatch.setattr(storage, "member_metrics", lambda batch_id: reads.append(batch_id) or [])
    manager.start()
    try:
        batch = manager.submit(spec)
        final = wait_for(lambda: (b := storage.get_batch(batch.id)).status in FINISHED and b)
        assert final.status == "done" and reads == []  # summarised without reading the members back
        monkeypatch.undo()
        stored = storage.member_metrics(batch.id)
        assert final.summary == summarize(stored)
        expected = run_chunk(spec, 0, 10)
        assert [dumps(m) for m in expected] == [dumps(m) for m in stored]
        assert all(m["settling_time_s"]["x"] is None for m in stored)  # a null metric (not flown) too
        assert len({m["energy_j"] for m in stored}) == 10  # the members differ
    finally:
        manager.stop()
        storage.close()


class SilentBackend(FlakyBackend):
    """A cluster with no worker left: chunks are accepted and never run."""

    def submit(self, spec_json, start, stop, signal=None, job=None):
        return cf.Future()

    def live_workers(self):
        return 0


def test_a_stalled_batch_fails_with_a_reason_and_resumes(tmp_path):
    settings = Settings(data_dir=tmp_path, live_view=False, batch_chunk_size=3, batch_stall_s=1.0)
    storage = Storage(settings.resolved_database_url)
    manager = BatchManager(storage, settings, backend=SilentBackend(0))
    manager.start()
    try:
        spec = BatchSpec.model_validate({"scenario": SCENARIO, "monte_carlo": {"runs": 6, "seed": 2}})
        batch = manager.submit(spec)
        final = wait_for(lambda: (b := storage.get_batch(batch.id)).status in FINISHED and b, 30)
        assert final.status == "failed" and "QUADSAT_BATCH_STALL_S" in final.error and "0 live workers" in final.error
        assert f"/api/batches/{batch.id}/resume" in final.error
        manager._backend = FlakyBackend(0)  # workers are back
        assert manager.resume(batch.id)
        final = wait_for(lambda: (b := storage.get_batch(batch.id)).status in FINISHED and b)
        assert final.status == "done" and final.done == 6 and final.error is None
    finally:
        manager.stop()
        storage.close()


def test_a_real_dask_cluster_without_workers_stalls_to_failed(tmp_path):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        settings = Settings(data_dir=tmp_path, live_view=False, executor="dask", batch_chunk_size=2,
                            dask_scheduler_address=cluster.scheduler_address, batch_stall_s=3.0)
        with TestClient(create_app(settings)) as c:
            cluster.scale(0)
            wait_for(lambda: not cluster.scheduler.workers, 30)
            batch_id = c.post("/api/batches", json={"scenario": SCENARIO, "monte_carlo": {"runs": 4}}).json()["id"]
            final = finished(c, batch_id, 60)
            assert final["status"] == "failed" and "0 live workers" in final["error"], final


def test_retention_prunes_oldest_first_and_never_a_running_batch(tmp_path):
    settings = Settings(data_dir=tmp_path, live_view=False, workers=1, max_stored_runs=3)
    with TestClient(create_app(settings)) as c:
        done = c.post("/api/batches", json={"scenario": SCENARIO, "monte_carlo": {"runs": 2}}).json()["id"]
        assert finished(c, done)["status"] == "done"
        long = {"scenario": {**SCENARIO, "duration_s": 120.0}, "monte_carlo": {"runs": 30}}
        running = c.post("/api/batches", json=long).json()["id"]
        ids = [c.post("/api/runs", json={**SCENARIO, "name": f"run {i}"}).json()["id"] for i in range(5)]
        wait_for(lambda: c.get("/api/runs").json()["total"] == 3)
        assert [r["id"] for r in c.get("/api/runs").json()["items"]] == ids[:1:-1]  # the three newest
        assert c.get(f"/api/batches/{running}").status_code == 200  # active: never pruned
        assert c.get(f"/api/batches/{done}").status_code == 404  # finished and among the oldest: pruned
        c.delete(f"/api/batches/{running}")
    storage = Storage(settings.resolved_database_url)
    try:
        before = storage.stored_bytes()
        deleted = storage.prune(max_mb=before / 2**20 / 2)
        assert deleted and deleted[0][0] in ("run", "batch") and storage.stored_bytes() <= before / 2
        assert storage.list_runs()[1] >= 1  # the newest item is always kept
    finally:
        storage.close()


def _spawn(*args: str) -> subprocess.Popen:
    return subprocess.Popen([os.path.join(os.path.dirname(sys.executable), "dask"), *args], start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def _stop(*processes: subprocess.Popen) -> None:
    for process in processes:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
        process.wait(10)


def test_a_batch_survives_a_dask_scheduler_restart(tmp_path):
    distributed = pytest.importorskip("distributed")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    address = f"tcp://127.0.0.1:{port}"

    def cluster() -> tuple[subprocess.Popen, subprocess.Popen]:
        scheduler = _spawn("scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard")
        worker = _spawn("worker", address, "--nthreads", "1", "--nworkers", "1", "--no-nanny", "--no-dashboard")
        with distributed.Client(address, timeout="60s") as probe:
            probe.wait_for_workers(1, timeout=120)
        return scheduler, worker

    first = cluster()
    second: tuple[subprocess.Popen, ...] = ()
    spec = {"scenario": {**SCENARIO, "duration_s": 60.0, "physics_rate_hz": 2000}, "monte_carlo": {"runs": 8, "seed": 6}}
    settings = Settings(data_dir=tmp_path, live_view=False, executor="dask", dask_scheduler_address=address,
                        batch_chunk_size=1, batch_stall_s=180)
    try:
        with TestClient(create_app(settings)) as c:
            batch_id = c.post("/api/batches", json=spec).json()["id"]
            wait_for(lambda: c.get(f"/api/batches/{batch_id}").json()["done"] >= 2, 180)
            _stop(*first)  # the scheduler and its worker are gone mid-batch...
            before = members_of(c, batch_id)
            second = cluster()  # ...and a new scheduler comes up at the same address within the client's timeout
            final = finished(c, batch_id, 240)
            assert final["status"] == "done" and final["done"] == 8 and final["attempts"] >= 2, final
            after = members_of(c, batch_id)
        assert 2 <= len(before) < 8 and all(after[i] == before[i] for i in before)
        clean = run_chunk(BatchSpec.model_validate(spec), 0, 8)
        assert [after[i]["energy_j"] for i in range(8)] == [m["energy_j"] for m in clean]
    finally:
        _stop(*first, *second)


def test_progress_moves_while_the_first_chunk_runs(tmp_path):
    """A chunk reports the simulated time it has done, so progress moves before any member is stored."""
    app = create_app(Settings(data_dir=tmp_path, live_view=False, workers=1))
    with TestClient(app) as c:
        warm = c.post("/api/batches", json={"scenario": SCENARIO, "monte_carlo": {"runs": 1}}).json()["id"]
        assert finished(c, warm, 240)["status"] == "done"
        # One chunk of 4 members, 600 s at 8 kHz each: many seconds of work before anything is stored.
        spec = {"scenario": {**SCENARIO, "duration_s": 600.0, "physics_rate_hz": 8000}, "monte_carlo": {"runs": 4}}
        batch_id = c.post("/api/batches", json=spec).json()["id"]
        seen = wait_for(lambda: (b := c.get(f"/api/batches/{batch_id}").json())["members_in_progress"] > 0 and b, 120)
        assert seen["status"] == "running" and seen["done"] == 0
        assert 0 < seen["progress"] < 1
        assert seen["progress"] == pytest.approx(seen["members_in_progress"] / 4)
        later = wait_for(lambda: (b := c.get(f"/api/batches/{batch_id}").json())["members_in_progress"]
                         > seen["members_in_progress"] and b, 120)
        assert later["progress"] > seen["progress"] and later["done"] == 0
        assert c.delete(f"/api/batches/{batch_id}").json()["status"] == "cancelled"
        stopped = c.get(f"/api/batches/{batch_id}").json()
        assert stopped["members_in_progress"] == 0.0
