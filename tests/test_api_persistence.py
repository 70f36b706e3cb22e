"""Persistence on a real SQLite file: restarts, killed workers, a crashed server."""
from __future__ import annotations

import contextlib
import json
import os
import signal
import sqlite3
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
from sim_core.scenario import Scenario
from sim_core.simulate import simulate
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
        series = c.get(run["series_url"])  # written before the kill, or recomputed on this start
        assert series.status_code == 200 and series.json()["rows"] == run["series_rows"]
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


def _stored_row(database: Path, run_id: str) -> tuple | None:
    """The run's row as another process would read it (plain sqlite3, its own connection)."""
    with contextlib.closing(sqlite3.connect(database)) as connection:
        return connection.execute("SELECT metrics_json, series_codec, length(series_blob) FROM runs WHERE id = ?",
                                  (run_id,)).fetchone()


def test_an_answered_run_is_committed_before_its_answer_and_its_series_follows(tmp_path):
    """The row (metrics) is in the database file when POST answers; the series, written by the
    storage's writer thread after the answer, reads back bit for bit as the simulation flew it."""
    scenario = {**SCENARIO, "duration_s": 2.0, "initial_state": {"position_m": [0.5, 0.0, -0.3]}}
    with TestClient(create_app(settings_for(tmp_path))) as c:
        run = c.post("/api/runs", json=scenario).json()
        row = _stored_row(tmp_path / "quadsat.db", run["id"])
        assert row is not None and json.loads(row[0]) == run["metrics"]
        assert row[1] in ("pending", "f8-columns-delta-shuffle-zstd1")
        series = c.get(run["series_url"]).json()  # waits for the writer thread
    _, codec, blob_bytes = _stored_row(tmp_path / "quadsat.db", run["id"])
    assert codec == "f8-columns-delta-shuffle-zstd1" and blob_bytes > 1000
    columns, table = simulate(Scenario.model_validate(scenario)).extended_series()
    assert series["columns"] == list(columns)
    for j, name in enumerate(columns):
        np.testing.assert_array_equal(series["series"][name], table[:, j])


def test_a_series_the_server_did_not_live_to_write_is_recomputed_on_the_next_start(tmp_path, monkeypatch):
    """A server that stops between committing a run's row and writing its series (here: the
    writer fails) answers 503 for that series, and the next start recomputes it from the stored
    scenario, bit for bit."""
    import server.storage as storage_module

    scenario = {**SCENARIO, "duration_s": 1.5, "initial_state": {"position_m": [0.0, 0.4, 0.2]}}

    def lost(self, *args, **kwargs):
        raise OSError("the process died here")

    with monkeypatch.context() as patch:
        patch.setattr(storage_module.Storage, "write_series", lost)
        with TestClient(create_app(settings_for(tmp_path))) as c:
            run = c.post("/api/runs", json=scenario).json()
            assert run["series_stored"] is False
            refused = c.get(run["series_url"])
            assert refused.status_code == 503 and "was not stored" in refused.json()["detail"]
            assert c.get(f"/api/runs/{run['id']}").json()["series_stored"] is False
    assert _stored_row(tmp_path / "quadsat.db", run["id"])[1] == "pending"

    with TestClient(create_app(settings_for(tmp_path))) as c:
        again = c.get(f"/api/runs/{run['id']}").json()
        assert again["series_stored"] is True and again["metrics"] == run["metrics"]
        series = c.get(run["series_url"]).json()
    columns, table = simulate(Scenario.model_validate(scenario)).extended_series()
    assert series["rows"] == run["series_rows"] == table.shape[0]
    for j, name in enumerate(columns):
        np.testing.assert_array_equal(series["series"][name], table[:, j])


def test_the_series_writer_waits_for_the_answer_and_closing_writes_what_is_queued(tmp_path):
    """The writer starts on a series once its ``not_before`` event is set (the answer sent); a
    run deleted before its series is written stays deleted; closing the storage writes every
    queued series first."""
    import threading

    database = tmp_path / "quadsat.db"
    storage = Storage(f"sqlite:///{database}")
    table = np.arange(12.0).reshape(4, 3)
    built = threading.Event()

    def build():
        built.set()
        return ("a", "b", "c"), table

    answered = threading.Event()
    fields = dict(name="n", status="completed", scenario={}, metrics={"energy_j": 1.0}, controller={},
                  wall_time_s=0.0, record_every=1, series_rows=4)
    run = storage.add_run_deferred("held", build_series=build, not_before=answered, **fields)
    assert run.series_stored is False and storage.get_run("held").series_stored is False
    assert not built.wait(0.2), "the writer must not start before the answer is sent"
    answered.set()
    assert np.array_equal(storage.run_series("held")[0], table)  # waits for the writer
    assert storage.get_run("held").series_stored is True

    gone = threading.Event()
    storage.add_run_deferred("deleted", build_series=build, not_before=gone, **fields)
    assert storage.delete_run("deleted")
    gone.set()
    storage.add_run_deferred("queued", build_series=build, **fields)
    storage.close()
    reopened = Storage(f"sqlite:///{database}")
    try:
        assert reopened.get_run("deleted") is None and reopened.run_series("deleted") is None
        assert np.array_equal(reopened.run_series("queued")[0], table) and reopened.pending_series_runs() == []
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
