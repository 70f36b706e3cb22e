"""``kill -9`` of a real ``quadsat serve`` during a batch: its pool workers (and the pool's
resource tracker) exit by themselves within 10 s, and a restarted server resumes the batch,
keeping every member finished before the crash (issue 14, item 2)."""
from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
from fastapi.testclient import TestClient

from server.app import create_app
from server.settings import Settings
from server.storage import Storage

SCENARIO = {"controller": {"type": "pd"}, "reference": {"type": "hover", "position_m": [0, 0, 1]}, "duration_s": 20.0}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def session_processes(session_id: int) -> list[int]:
    """Live (not zombie) processes whose session is ``session_id``."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if fields[0] != "Z" and int(fields[3]) == session_id:  # state, ppid, pgrp, session
            found.append(int(entry.name))
    return found


def wait_until(predicate, timeout_s: float, period_s: float = 0.05):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(period_s)
    return predicate()


def test_kill_9_of_the_server_leaves_no_process_and_loses_no_member(tmp_path):
    port = _free_port()
    env = {**os.environ, "QUADSAT_DATA_DIR": str(tmp_path), "QUADSAT_WORKERS": "2", "QUADSAT_BATCH_CHUNK_SIZE": "2",
           "QUADSAT_LIVE_VIEW": "false"}
    server = subprocess.Popen([sys.executable, "-m", "server.cli", "serve", "--port", str(port), "--log-level",
                               "warning"], env=env, start_new_session=True, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
    base = f"http://127.0.0.1:{port}"

    def up() -> bool:
        try:
            return httpx.get(f"{base}/api/health", timeout=1).status_code == 200
        except httpx.TransportError:
            return False

    try:
        assert wait_until(up, 60, 0.2), "server did not start"
        spec = {"scenario": SCENARIO, "monte_carlo": {"runs": 24, "seed": 4}}
        batch_id = httpx.post(f"{base}/api/batches", json=spec, timeout=30).json()["id"]
        assert wait_until(lambda: httpx.get(f"{base}/api/batches/{batch_id}").json()["done"] >= 2, 120)
        workers = [pid for pid in session_processes(server.pid) if pid != server.pid]
        assert len(workers) >= 2, "the pool's workers run while the batch does"
    finally:
        os.kill(server.pid, signal.SIGKILL)  # only the server: its children must notice by themselves
        server.wait(10)
    left = wait_until(lambda: not session_processes(server.pid), 10)
    assert left, f"processes of the killed server still alive after 10 s: {session_processes(server.pid)}"

    storage = Storage(f"sqlite:///{tmp_path / 'quadsat.db'}")
    at_crash = storage.get_batch(batch_id)
    before = dict(storage.list_members(batch_id, 0, 1000)[0])
    storage.close()
    assert at_crash.status == "running" and 0 < len(before) == at_crash.done < 24
    print(f"members stored at the crash: {len(before)} of 24")

    with TestClient(create_app(Settings(data_dir=tmp_path, live_view=False, workers=2, batch_chunk_size=2))) as c:
        final = wait_until(lambda: (b := c.get(f"/api/batches/{batch_id}").json())["status"] not in
                           ("queued", "running") and b, 300, 0.1)
        assert final and final["status"] == "done" and final["done"] == 24, final
        after = {m["index"]: m["metrics"] for m in c.get(f"/api/batches/{batch_id}/runs",
                                                          params={"limit": 1000}).json()["items"]}
    print(f"members after the restart: {len(after)} of 24")
    assert sorted(after) == list(range(24)) and all(after[i] == before[i] for i in before)
