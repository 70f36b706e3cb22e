"""Persistence on a real SQLite file: restarts, killed workers, a crashed server."""
from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
from pathlib import Path

import httpx
import numpy as np
import pytest
from fastapi.testclient import TestClient
from hypothesis import given, strategies as st

from server.app import create_app
from server.settings import Settings
from server.storage import Storage, compress_series, decompress_series
from sim_core.uncertainty import BatchSpec, run_chunk
from polling import wait_for


SCENARIO = {"controller": {"type": "pd"}, "reference": {"type": "hover", "position_m": [0, 0, 1]}, "duration_s": 1.0}
FINISHED = ("done", "failed", "cancelled")


def settings_for(data_dir: Path, **changes) -> Settings:
    return Settings(data_dir=data_dir, live_view=False, workers=2, **changes)


def finished_batch(client: TestClient, batch_id: str) -> dict:
    return wait_for(lambda: (b := client.get(f"/api/batches/{batch_id}").json())["status"] in FINISHED and b)


def test_runs_survive_a_restart(tmp_path):
    with TestClient(create_app(settings_for(tmp_path))) as c:
        created = [c.post("/api/runs", json={**SCENARIO, "name": f"kept {i}"}).json() for i in range(2)]
        series = c.get(created[0]["series_url"]).json()
    assert (tmp_path / "quadsat.db").is_file()
    with TestClient(create_app(settings_for(tmp_path))) as c:
        page = c.get("/api/runs").json()
        assert page["total"] == 2 and {r["id"] for r in page["items"]} == {r["id"] for r in created}
        again = c.get(f"/api/runs/{created[0]['id']}").json()
        assert again["metrics"] == created[0]["metrics"] and again["name"] == "kept 0"
        assert c.get(created[0]["series_url"]).json() == series


def test_killed_worker_keeps_finished_members_and_resumes(tmp_path):
    # 20 chunks of 3 two-minute flights: long enough to kill a worker in the middle.
    spec = {"scenario": {**SCENARIO, "duration_s": 120.0}, "monte_carlo": {"runs": 60, "seed": 11}}
    app = create_app(settings_for(tmp_path, batch_chunk_size=3, max_duration_s=600))
    with TestClient(app) as c:
        batch_id = c.post("/api/batches", json=spec).json()["id"]
        before = wait_for(lambda: (b := c.get(f"/api/batches/{batch_id}").json())["done"] > 0 and b, period_s=0.01)
        backend = app.state.quadsat.batches.backend
        pids = backend.worker_pids()
        assert pids, "the pool has workers while the batch runs"
        os.kill(pids[0], signal.SIGKILL)
        assert before["done"] < before["total"], "the kill must land mid-way"
        kept = {m["index"]: m["metrics"] for m in c.get(f"/api/batches/{batch_id}/runs", params={"limit": 1000})
                .json()["items"]}
        assert kept
        final = finished_batch(c, batch_id)
        assert final["status"] in ("done", "failed"), final  # never stuck running
        members = {m["index"]: m["metrics"] for m in c.get(f"/api/batches/{batch_id}/runs", params={"limit": 1000})
                   .json()["items"]}
        for index, metrics in kept.items():  # nothing finished was lost or rewritten
            assert members[index] == metrics
        if final["status"] == "done":
            assert final["attempts"] >= 2 and final["done"] == 60 and sorted(members) == list(range(60))
            assert final["summary"]["energy_j"]["count"] == 60
            check = run_chunk(BatchSpec.model_validate(spec), 57, 60)  # the resumed part equals a clean run
            assert [members[i]["energy_j"] for i in (57, 58, 59)] == [m["energy_j"] for m in check]
        else:
            assert "kept" in final["error"]


def test_batch_left_running_by_a_crash_is_resumed_on_startup(tmp_path):
    spec = BatchSpec.model_validate({"scenario": SCENARIO, "monte_carlo": {"runs": 10, "seed": 5}})
    storage = Storage(settings_for(tmp_path).resolved_database_url)
    storage.add_batch("crashed", kind="monte_carlo", spec_json=spec.model_dump_json(), total=10, chunk_size=4,
                      executor="local")
    storage.set_batch_status("crashed", "running", started=True, count_attempt=True)
    first = run_chunk(spec, 0, 4)
    first[0] = {**first[0], "energy_j": -1.0}  # a marker: a resumed batch must keep, not recompute, this member
    storage.add_members("crashed", 0, first)
    storage.add_batch("unreadable", kind="sweep", spec_json='{"scenario": {"duration_s": -1}}', total=3, chunk_size=3,
                      executor="local")
    storage.set_batch_status("unreadable", "running", started=True, count_attempt=True)
    storage.close()

    with TestClient(create_app(settings_for(tmp_path))) as c:
        resumed = finished_batch(c, "crashed")
        assert resumed["status"] == "done" and resumed["done"] == 10 and resumed["attempts"] == 2
        members = c.get("/api/batches/crashed/runs").json()["items"]
        assert [m["index"] for m in members] == list(range(10))
        assert members[0]["metrics"]["energy_j"] == -1.0
        clean = run_chunk(spec, 0, 10)
        assert [m["metrics"]["energy_j"] for m in members[1:]] == [m["energy_j"] for m in clean[1:]]
        broken = finished_batch(c, "unreadable")
        assert broken["status"] == "failed" and "no longer valid" in broken["error"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_crashed_server_loses_nothing_finished(tmp_path):
    """A real ``quadsat serve`` (uvicorn, token) is killed with its workers mid-batch; a new server resumes."""
    port = _free_port()
    env = {**os.environ, "QUADSAT_API_TOKEN": "tok", "QUADSAT_DATA_DIR": str(tmp_path), "QUADSAT_WORKERS": "2",
           "QUADSAT_BATCH_CHUNK_SIZE": "3", "QUADSAT_LIVE_VIEW": "false"}
    server = subprocess.Popen([sys.executable, "-m", "server.cli", "serve", "--port", str(port), "--log-level",
                               "warning"], env=env, start_new_session=True, stdout=subprocess.DEVNULL,
                              stderr=subprocess.PIPE)
    base = f"http://127.0.0.1:{port}"
    headers = {"Authorization": "Bearer tok"}
    try:
        def up():
            try:
                return httpx.get(f"{base}/api/health", timeout=1).status_code == 200
            except httpx.TransportError:
                assert server.poll() is None, server.stderr.read().decode()
                return False

        wait_for(up, timeout_s=60, period_s=0.2)
        assert httpx.get(f"{base}/api/runs", timeout=5).status_code == 401
        run = httpx.post(f"{base}/api/runs", json=SCENARIO, headers=headers, timeout=30).json()
        spec = {"scenario": {**SCENARIO, "duration_s": 120.0}, "monte_carlo": {"runs": 60, "seed": 3}}
        batch_id = httpx.post(f"{base}/api/batches", json=spec, headers=headers, timeout=30).json()["id"]
        wait_for(lambda: httpx.get(f"{base}/api/batches/{batch_id}", headers=headers).json()["done"] > 0,
                   period_s=0.01)
    finally:
        os.killpg(server.pid, signal.SIGKILL)  # the server and its pool, like a power cut
        server.wait(10)
    storage = Storage(f"sqlite:///{tmp_path / 'quadsat.db'}")
    at_crash = storage.get_batch(batch_id)
    kept = dict(storage.list_members(batch_id, 0, 1000)[0])
    storage.close()
    assert at_crash.status == "running" and 0 < at_crash.done < 60 and len(kept) == at_crash.done

    with TestClient(create_app(settings_for(tmp_path, batch_chunk_size=3))) as c:
        assert c.get(f"/api/runs/{run['id']}").json()["metrics"] == run["metrics"]
        final = finished_batch(c, batch_id)
        assert final["status"] == "done" and final["done"] == 60 and final["attempts"] == 2
        members = {m["index"]: m["metrics"] for m in c.get(f"/api/batches/{batch_id}/runs",
                                                             params={"limit": 1000}).json()["items"]}
        assert all(members[i] == kept[i] for i in kept)
        energies = np.array([members[i]["energy_j"] for i in range(60)])
        assert np.all(np.isfinite(energies)) and final["summary"]["energy_j"]["mean"] == pytest.approx(energies.mean())


def test_the_write_ahead_log_is_checkpointed_in_the_background(tmp_path, monkeypatch):
    """Stored runs reach the database file through the storage's own checkpoint thread, not
    through a writer's automatic checkpoint (its fsyncs would be on a request's path); closing
    the storage stops the thread, and every run reads back."""
    import threading

    import server.storage as storage_module

    monkeypatch.setattr(storage_module, "WAL_CHECKPOINT_BYTES", 256 * 1024)
    database = tmp_path / "quadsat.db"
    storage = Storage(f"sqlite:///{database}")
    with storage.engine.connect() as connection:
        backstop = connection.exec_driver_sql("PRAGMA wal_autocheckpoint").scalar()
    assert backstop == storage_module.WAL_BACKSTOP_PAGES  # far more pages than the runs below write
    empty = database.stat().st_size
    table = np.random.default_rng(5).normal(size=(2000, 8))  # noise: ~128 kB a run after compression
    ids = [f"run{i}" for i in range(6)]
    for run_id in ids:
        storage.add_run(run_id, name="n", status="completed", scenario={}, metrics={}, controller={},
                        wall_time_s=0.0, record_every=1, series=table, columns=[f"c{j}" for j in range(8)])
    wait_for(lambda: database.stat().st_size > empty + 256 * 1024, timeout_s=30)
    thread = next(t for t in threading.enumerate() if t is storage._checkpointer._thread)
    assert thread.name == "quadsat-wal-checkpoint" and thread.is_alive()
    storage.close()
    assert not thread.is_alive()
    reopened = Storage(f"sqlite:///{database}")
    try:
        for run_id in ids:
            back, _ = reopened.run_series(run_id)
            assert np.array_equal(back, table)
    finally:
        reopened.close()


@given(rows=st.integers(1, 300), columns=st.integers(1, 30), seed=st.integers(0, 2**32 - 1))
def test_series_codec_is_lossless(rows, columns, seed):
    rng = np.random.default_rng(seed)
    table = rng.normal(size=(rows, columns)) * 10.0 ** rng.integers(-300, 300, size=(rows, columns))
    table[rng.random((rows, columns)) < 0.05] = np.nan
    back = decompress_series(compress_series(table), rows, columns)
    assert back.dtype == np.float64 and back.shape == (rows, columns)
    assert np.array_equal(back, table, equal_nan=True)
