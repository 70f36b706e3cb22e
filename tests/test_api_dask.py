"""The Dask executor runs the same chunks as the local pool: same seed, identical results."""
from __future__ import annotations

import time

import pytest
from fastapi.testclient import TestClient

from server.app import create_app
from server.settings import Settings

distributed = pytest.importorskip("distributed")

SPEC = {"scenario": {"controller": {"type": "pd"}, "reference": {"type": "hover", "position_m": [0, 0, 1]},
                     "duration_s": 2.0, "disturbances": {"position_noise_m": 0.01}, "seed": 9},
        "monte_carlo": {"runs": 30, "seed": 21, "inertia_scale": {"mean": 1.0, "std": 0.2}}}


def run_batch(settings: Settings) -> tuple[dict, list[dict]]:
    with TestClient(create_app(settings)) as c:
        created = c.post("/api/batches", json=SPEC)
        assert created.status_code == 202
        batch_id = created.json()["id"]
        deadline = time.monotonic() + 120
        while (batch := c.get(f"/api/batches/{batch_id}").json())["status"] in ("queued", "running"):
            assert time.monotonic() < deadline
            time.sleep(0.05)
        members = c.get(f"/api/batches/{batch_id}/runs", params={"limit": 1000}).json()["items"]
    return batch, members


@pytest.fixture(scope="module")
def cluster():
    # Light: one in-process worker thread (this machine has 2 cores).
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None) as c:
        yield c


def test_dask_batch_equals_local_pool_batch(tmp_path, cluster):
    common = {"live_view": False, "batch_chunk_size": 7}
    local, local_members = run_batch(Settings(data_dir=tmp_path / "local", workers=2, **common))
    dask, dask_members = run_batch(Settings(data_dir=tmp_path / "dask", executor="dask",
                                            dask_scheduler_address=cluster.scheduler_address, **common))
    assert local["status"] == dask["status"] == "done"
    assert local["executor"] == "local" and dask["executor"] == "dask"
    assert local["done"] == dask["done"] == 30
    assert dask_members == local_members  # every metric of every member, exactly
    assert dask["summary"] == local["summary"]
    # The seed matters: the members really differ from one another.
    assert len({m["metrics"]["energy_j"] for m in local_members}) == 30


def test_dask_batch_can_be_cancelled(tmp_path, cluster):
    settings = Settings(data_dir=tmp_path, live_view=False, executor="dask", batch_chunk_size=2,
                        dask_scheduler_address=cluster.scheduler_address)
    with TestClient(create_app(settings)) as c:
        spec = {**SPEC, "scenario": {**SPEC["scenario"], "duration_s": 30.0}, "monte_carlo": {"runs": 40}}
        batch_id = c.post("/api/batches", json=spec).json()["id"]
        assert c.delete(f"/api/batches/{batch_id}").json()["status"] == "cancelled"
        time.sleep(0.3)
        batch = c.get(f"/api/batches/{batch_id}").json()
        assert batch["status"] == "cancelled" and batch["done"] < 40
