"""POST /api/tuning through HTTP: a background job with progress, stored result equal to the library's,
a point as a scenario, cancel, and 422s naming the field."""
from __future__ import annotations

import json
import time
from pathlib import Path

from fastapi.testclient import TestClient

from server.app import create_app
from server.settings import Settings
from sim_core.tuning.search import TuningSpec, tune

ROOT = Path(__file__).resolve().parents[1]


def _spec(trials: int = 8) -> dict:
    scenario = json.loads((ROOT / "examples" / "lqr_step_heavy.json").read_text())
    scenario["duration_s"] = 3.0
    return {"scenario": scenario, "trials": trials, "population": 4, "seed": 4,
            "search": ["zeta_max.position_z", "u_max.U1"], "monte_carlo": {"runs": 2, "seed": 5}}


def _wait(client: TestClient, job_id: str, until, timeout_s: float = 240.0) -> dict:
    deadline = time.monotonic() + timeout_s
    while True:
        job = client.get(f"/api/tuning/{job_id}").json()
        if until(job) or time.monotonic() > deadline:
            return job
        time.sleep(0.2)


def _front(result: dict) -> list:
    return [(p["trial"], p["parameters"], p["objectives"]) for p in result["pareto"]]


def test_tuning_job_runs_in_the_background_stores_the_result_and_cancels(tmp_path):
    app = create_app(Settings(data_dir=tmp_path, live_view=False, workers=1))
    with TestClient(app) as c:
        r = c.post("/api/tuning", json=_spec())
        assert r.status_code == 202, r.text
        job = r.json()
        assert job["status"] == "queued" and job["total"] == 8 and job["done"] == 0
        job = _wait(c, job["id"], lambda j: j["status"] not in ("queued", "running"))
        assert job["status"] == "done", job["error"]
        assert job["done"] == 8 and job["progress"] == 1.0
        result = job["result"]
        assert len(result["trials"]) == 8 and result["pareto"] and result["default"]["feasible"]
        # the same search in this process gives the same front: the job is the library's search
        local = tune(TuningSpec.model_validate(_spec()))
        assert _front(result) == _front(local)
        assert result["default"]["objectives"] == local["default"]["objectives"]
        # a point as the scenario's controller, ready for POST /api/runs, compare or firmware export
        chosen = c.get(f"/api/tuning/{job['id']}/scenario", params={"point": 0}).json()
        assert chosen["scenario"]["controller"] == result["pareto"][0]["settings"]
        run = c.post("/api/runs", json=chosen["scenario"])
        assert run.status_code == 201, run.text
        assert c.get(f"/api/tuning/{job['id']}/scenario", params={"point": 99}).status_code == 422
        assert c.get(f"/api/batches/{job['id']}").status_code == 404  # not a batch

        # cancel a long search while it runs: it stops with the trials flown so far kept
        long = c.post("/api/tuning", json=_spec(trials=400)).json()
        running = _wait(c, long["id"], lambda j: j["done"] >= 4)
        assert running["status"] == "running" and running["trials"]
        cancelled = c.delete(f"/api/tuning/{long['id']}").json()
        assert cancelled["status"] == "cancelled"
        time.sleep(1.0)
        after = c.get(f"/api/tuning/{long['id']}").json()
        assert after["status"] == "cancelled" and 4 <= after["done"] < 400
        assert c.delete(f"/api/tuning/{long['id']}").status_code == 204
        assert c.get(f"/api/tuning/{long['id']}").status_code == 404


def test_bad_tuning_requests_are_422_naming_the_field(tmp_path):
    app = create_app(Settings(data_dir=tmp_path, live_view=False, workers=1))
    cases = [
        ({"objectives": ["rms_error", "speed"]}, "objectives[1]"),
        ({"search": []}, "parameters"),
        ({"parameters": {"zeta_max.tilt": {"low": 2.0, "high": 1.0}}}, "parameters.zeta_max.tilt.low"),
        ({"parameters": {"error_gain.yaw": {"fixed": 2.0}}}, "parameters.error_gain.yaw"),
        ({"controller": "open_loop"}, "controller"),
        ({"statistic": "median"}, "statistic"),
    ]
    with TestClient(app) as c:
        for change, field in cases:
            r = c.post("/api/tuning", json={**_spec(), **change})
            assert r.status_code == 422, (change, r.text)
            assert field in [e["field"] for e in r.json()["errors"]], (change, r.json())
