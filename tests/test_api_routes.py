"""Every REST route through HTTP (FastAPI's TestClient on a real SQLite file)."""
from __future__ import annotations

import io
import time

import numpy as np
import pytest
from fastapi.testclient import TestClient

from server.app import create_app
from server.settings import Settings
from sim_core.scenario import Scenario
from sim_core.simulate import DELIVERED_COLUMNS, SERIES_COLUMNS, build_controller, simulate
from sim_core.uncertainty import BatchSpec, run_batch_spec

SCENARIO = {"controller": {"type": "pd"}, "reference": {"type": "hover", "position_m": [0, 0, 1]}, "duration_s": 2.0}


def wait_for(client: TestClient, batch_id: str, states=("done", "failed", "cancelled"), timeout_s: float = 60.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        body = client.get(f"/api/batches/{batch_id}").json()
        if body["status"] in states:
            return body
        time.sleep(0.05)
    raise AssertionError(f"batch {batch_id} still {body['status']} after {timeout_s} s")


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    data = tmp_path_factory.mktemp("api")
    web = data / "web"
    web.mkdir()
    (web / "index.html").write_text("<!doctype html><title>quadsat form</title>")
    settings = Settings(data_dir=data, live_view=False, workers=2, web_dir=web, max_duration_s=120)
    with TestClient(create_app(settings)) as c:
        yield c


def test_health(client):
    body = client.get("/api/health").json()
    assert body["status"] == "ok" and body["database"] == "sqlite" and body["executor"] == "local"
    assert body["auth_required"] is False and body["live_view"] is False


def test_openapi_docs_and_typed_responses(client):
    assert client.get("/docs").status_code == 200
    spec = client.get("/openapi.json").json()
    paths = spec["paths"]
    for path in ("/api/health", "/api/presets", "/api/runs", "/api/runs/{run_id}", "/api/runs/{run_id}/series",
                 "/api/batches", "/api/batches/{batch_id}", "/api/batches/{batch_id}/runs", "/api/mapping",
                 "/api/controllers/design", "/api/compare", "/api/live"):
        assert path in paths, path
    created = paths["/api/runs"]["post"]["responses"]["201"]["content"]["application/json"]["schema"]
    # a scenario's run, or a formation's (server/formations.py)
    assert {ref["$ref"].rsplit("/", 1)[1] for ref in created["anyOf"]} == {"RunOut", "FormationRunOut"}
    body = paths["/api/runs"]["post"]["requestBody"]["content"]["application/json"]["schema"]
    assert {ref["$ref"].rsplit("/", 1)[1] for ref in body["oneOf"]} == {"Scenario", "FormationRunRequest"}
    assert "422" in paths["/api/runs"]["post"]["responses"]


def test_web_page_served_at_root_and_api_wins(client):
    page = client.get("/")
    assert page.status_code == 200 and "quadsat form" in page.text
    assert client.get("/api/health").headers["content-type"].startswith("application/json")


def test_presets(client):
    body = client.get("/api/presets").json()
    assert {"os4", "crazyflie"} <= set(body["vehicles"])
    assert body["vehicles"]["os4"]["mass_kg"] == pytest.approx(0.65)
    types = {c["type"] for c in body["controllers"]}
    assert {"open_loop", "pd"} <= types
    assert "hover" in {t["type"] for t in body["trajectories"]}
    pd = next(c for c in body["controllers"] if c["type"] == "pd")
    assert pd["defaults"]["tilt_max_deg"] == 30.0 and "properties" in pd["json_schema"]
    assert isinstance(body["satellites"], dict) and isinstance(body["maneuvers"], dict)


def test_run_create_read_series_delete(client):
    created = client.post("/api/runs", json=SCENARIO)
    assert created.status_code == 201
    run = created.json()
    assert run["status"] == "completed" and run["record_every"] == 1
    expected = simulate(Scenario.model_validate(SCENARIO))
    assert run["metrics"]["rms_error_m"]["z"] == pytest.approx(expected.metrics["rms_error_m"]["z"], rel=1e-12)
    assert run["controller"]["type"] == "pd"

    assert run["series_stored"] is False  # the answer leaves before the writer thread writes the series
    got = client.get(f"/api/runs/{run['id']}").json()
    # the answer is the stored run (its series written since, or about to be)
    assert {**got, "series_stored": False} == run and got["scenario"]["duration_s"] == 2.0
    timing = dict(part.split(";dur=") for part in created.headers["server-timing"].split(", "))
    assert set(timing) == {"wait", "simulate", "metrics", "insert", "total"}  # the series is written after the answer
    assert all(float(ms) >= 0 for ms in timing.values())

    series = client.get(run["series_url"]).json()  # waits for the writer thread
    assert client.get(f"/api/runs/{run['id']}").json()["series_stored"] is True
    assert series["columns"] == list(SERIES_COLUMNS + DELIVERED_COLUMNS) and series["rows"] == run["series_rows"] == 2001
    columns, table = expected.extended_series()
    for j, name in enumerate(columns):
        np.testing.assert_array_equal(series["series"][name], table[:, j])  # stored bit for bit

    csv = client.get(run["series_url"], params={"format": "csv"})
    assert csv.status_code == 200 and csv.headers["content-type"].startswith("text/csv")
    assert csv.text.splitlines()[0] == ",".join(columns)
    parsed = np.loadtxt(io.StringIO(csv.text), delimiter=",", skiprows=1)
    np.testing.assert_allclose(parsed, table, rtol=1e-9, atol=1e-12)

    page = client.get("/api/runs", params={"limit": 1}).json()
    assert page["total"] >= 1 and len(page["items"]) == 1 and page["limit"] == 1

    assert client.delete(f"/api/runs/{run['id']}").status_code == 204
    assert client.get(f"/api/runs/{run['id']}").status_code == 404
    assert client.get(run["series_url"]).status_code == 404
    assert client.delete(f"/api/runs/{run['id']}").status_code == 404


def test_runs_are_paginated_newest_first(client):
    ids = [client.post("/api/runs", json={**SCENARIO, "name": f"page {i}", "duration_s": 0.5}).json()["id"]
           for i in range(3)]
    first = client.get("/api/runs", params={"limit": 2, "offset": 0}).json()
    second = client.get("/api/runs", params={"limit": 2, "offset": 2}).json()
    listed = [r["id"] for r in first["items"] + second["items"]]
    assert listed[:3] == ids[::-1]
    assert first["total"] == second["total"] >= 3


def test_long_run_series_is_thinned_not_its_metrics(client):
    body = client.post("/api/runs", json={**SCENARIO, "duration_s": 60.0}).json()
    assert body["record_every"] == 3 and body["series_rows"] == 20001
    assert body["metrics"]["simulated_s"] == pytest.approx(60.0)


def test_diverged_run_is_stored_with_its_status(client):
    body = client.post("/api/runs", json={"controller": {"type": "open_loop"}, "duration_s": 5.0,
                                          "initial_state": {"body_rates_rad_s": [40, 0, 0]},
                                          "divergence": {"max_body_rate_rad_s": 10}}).json()
    assert body["status"] == "diverged" and body["metrics"]["diverged"] is True


def test_controller_design(client):
    body = client.post("/api/controllers/design", json=SCENARIO).json()
    expected = build_controller(Scenario.model_validate(SCENARIO)).describe()
    assert body["type"] == "pd"
    assert body["position_kp_1_s2"] == list(expected["position_kp_1_s2"])


def test_lqr_design_reports_gains_eigenvalues_and_rank(client):
    scenario = {**SCENARIO, "controller": {"type": "lqr"}}
    response = client.post("/api/controllers/design", json=scenario)
    assert response.status_code == 200, response.text
    body = response.json()
    assert body["type"] == "lqr" and body["controllability_rank"] == 12
    gains = np.asarray(body["gains"], dtype=float)
    assert gains.shape == (4, 12)
    # The route answers the design the simulator flies, not a default or a placeholder.
    expected = build_controller(Scenario.model_validate(scenario)).describe()
    np.testing.assert_allclose(gains, np.asarray(expected["gains"], dtype=float), rtol=1e-12, atol=0)
    assert np.count_nonzero(gains) >= 12
    eigenvalues = np.asarray(body["closed_loop_eigenvalues"], dtype=float)
    real = eigenvalues[..., 0] if eigenvalues.ndim == 2 else eigenvalues.real
    assert eigenvalues.shape[0] == 12 and np.all(real < 0)  # the closed loop is stable


def test_batch_monte_carlo_progress_members_summary(client):
    spec = {"scenario": SCENARIO, "monte_carlo": {"runs": 24, "seed": 7}}
    created = client.post("/api/batches", json=spec)
    assert created.status_code == 202
    batch = created.json()
    assert batch["status"] in ("queued", "running") and batch["total"] == 24
    seen = set()
    while True:
        now = client.get(f"/api/batches/{batch['id']}").json()
        seen.add(now["done"])
        assert 0 <= now["progress"] <= 1 and now["done"] <= 24
        if now["status"] in ("done", "failed", "cancelled"):
            break
        time.sleep(0.02)
    assert now["status"] == "done" and now["done"] == 24 and now["progress"] == 1.0
    assert now["attempts"] == 1 and now["finished_at"] is not None
    expected_metrics, expected_summary = run_batch_spec(BatchSpec.model_validate(spec))
    assert now["summary"]["energy_j"]["mean"] == pytest.approx(expected_summary["energy_j"]["mean"], rel=1e-12)

    members = client.get(now["runs_url"], params={"limit": 10, "offset": 20}).json()
    assert members["total"] == 24 and [m["index"] for m in members["items"]] == [20, 21, 22, 23]
    assert members["items"][0]["metrics"]["energy_j"] == pytest.approx(expected_metrics[20]["energy_j"], rel=1e-12)

    assert client.delete(f"/api/batches/{batch['id']}").status_code == 204  # finished: deleted
    assert client.get(f"/api/batches/{batch['id']}").status_code == 404


def test_batch_sweep(client):
    spec = {"scenario": SCENARIO, "sweep": {"parameter": "plant.mass_scale", "values": [0.8, 1.0, 1.2]}}
    batch = wait_for(client, client.post("/api/batches", json=spec).json()["id"])
    assert batch["status"] == "done" and batch["kind"] == "sweep"
    members = client.get(batch["runs_url"]).json()["items"]
    errors = [m["metrics"]["final_error_m"]["z"] for m in members]
    assert errors[0] > errors[1] > errors[2]  # a heavier plant sags more under the nominal PD design


def test_batch_cancel_keeps_finished_members(client):
    spec = {"scenario": {**SCENARIO, "duration_s": 60.0}, "monte_carlo": {"runs": 400, "seed": 1}}
    batch = client.post("/api/batches", json=spec).json()
    cancelled = client.delete(f"/api/batches/{batch['id']}")
    assert cancelled.status_code == 200 and cancelled.json()["status"] == "cancelled"
    time.sleep(0.5)
    after = client.get(f"/api/batches/{batch['id']}").json()
    assert after["status"] == "cancelled" and after["done"] < 400
    assert client.get(after["runs_url"]).json()["total"] == after["done"]


def test_live_view_info_when_disabled(client):
    assert client.get("/api/live").json() == {"enabled": False, "url": None}


def test_mapping_route(client):
    from sim_core.satellite.mapping import map_satellite
    from sim_core.satellite.request import MappingRequest

    response = client.post("/api/mapping", json={})
    assert response.status_code == 200
    body = response.json()
    expected = map_satellite(MappingRequest())
    assert body["feasible"] is expected.feasible
    assert body["length_scale"] == pytest.approx(expected.length_scale) and body["time_scale"] == pytest.approx(expected.time_scale)
    bad = client.post("/api/mapping", json={"satellite": {"mass_kg": -1}})
    assert bad.status_code == 422 and bad.json()["errors"][0]["field"] == "satellite.mass_kg"


def test_compare_route(client):
    from sim_core.compare import compare_controllers

    body = {"scenario": SCENARIO, "controllers": ["pd", {"type": "pd", "label": "soft", "position_kp_1_s2": [1, 1, 1]}]}
    response = client.post("/api/compare", json=body)
    assert response.status_code == 200
    result = response.json()
    expected = compare_controllers(Scenario.model_validate(SCENARIO), body["controllers"])
    assert result["controllers"] == ["pd", "soft"] == expected.controllers
    for got, want in zip(result["rows"], expected.rows):
        assert got["rms_error_m"]["z"] == pytest.approx(want.rms_error_m.z, rel=1e-12)
    assert result["rows"][1]["rms_error_m"]["z"] > result["rows"][0]["rms_error_m"]["z"]  # softer gains lag more
    assert len(result["runs"][0]["series"]["t"]) <= 1000
    bad = client.post("/api/compare", json={**body, "controllers": []})
    assert bad.status_code == 422 and bad.json()["errors"][0]["field"] == "controllers"


class FakeLiveView:
    """Stands in for server.live_view.LiveView: records what the app asks of it."""

    instances: list[FakeLiveView] = []

    def __init__(self, host: str, port: int) -> None:
        self.host, self.requested_port, self.port = host, port, port + 1  # as if viser moved to the next port
        self.published: list[tuple[str, object]] = []
        self.streamed: list[tuple[str, object, object]] = []
        self.started = self.stopped = False
        self.fail = False
        FakeLiveView.instances.append(self)

    def start(self) -> None:
        self.started = True

    def stop(self) -> None:
        self.stopped = True

    def publish(self, run_id, result) -> None:
        if self.fail:
            raise RuntimeError("viser went away")
        self.published.append((run_id, result))

    def stream(self, run_id, times, states, scenario=None) -> None:
        if self.fail:
            raise RuntimeError("viser went away")
        self.streamed.append((run_id, np.array(times), np.array(states)))


def test_live_view_lifecycle_publish_and_failure(tmp_path, monkeypatch):
    import server.live_view

    monkeypatch.setattr(server.live_view, "LiveView", FakeLiveView)
    FakeLiveView.instances.clear()
    app = create_app(Settings(data_dir=tmp_path, live_view=True, viser_port=8123))
    with TestClient(app) as c:
        view = FakeLiveView.instances[-1]
        assert view.started and app.state.live_view is view and view.host == "127.0.0.1"
        assert c.get("/api/live").json() == {"enabled": True, "url": "http://127.0.0.1:8124"}
        run = c.post("/api/runs", json={**SCENARIO, "duration_s": 2.5}).json()
        assert view.published[-1][0] == run["id"] and view.published[-1][1].scenario.duration_s == 2.5
        # While it computed, the run streamed in chunks that together are exactly the finished run.
        chunks = [chunk for chunk in view.streamed if chunk[0] == run["id"]]
        assert len(chunks) >= 3
        times = np.concatenate([t for _, t, _ in chunks])
        states = np.concatenate([x for _, _, x in chunks])
        result = view.published[-1][1]
        np.testing.assert_array_equal(times, result.time_s)
        np.testing.assert_array_equal(states, result.states)
        view.fail = True
        assert c.post("/api/runs", json={**SCENARIO, "duration_s": 0.5}).status_code == 201
    assert view.stopped


def test_satellite_monte_carlo_summary_counts_the_verdicts_over_http(client):
    """A satellite emulation's batch answers with the verdict counts of its members (GET once refused them)."""
    from sim_core.satellite.emulation import emulation_scenario
    from sim_core.satellite.request import MappingRequest

    scenario = emulation_scenario(MappingRequest.model_validate({"lab": {"flight_time_budget_s": 5}}),
                                  controller="integral_lqr")
    spec = {"scenario": scenario.model_dump(mode="json"), "monte_carlo": {"runs": 3, "seed": 2}}
    created = client.post("/api/batches", json=spec)
    assert created.status_code == 202, created.text
    batch = wait_for(client, created.json()["id"], timeout_s=300)
    assert batch["status"] == "done", batch
    members = client.get(batch["runs_url"]).json()["items"]
    verdicts = [m["metrics"]["emulation"]["verdict"] for m in members]
    counts = batch["summary"]["emulation.verdict"]["counts"]
    assert counts == {v: verdicts.count(v) for v in set(verdicts)} and sum(counts.values()) == 3
