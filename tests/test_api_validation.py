"""Bad requests: each gets the right status and an error naming the field; nothing gets a 500."""
from __future__ import annotations

import json
import threading

import pytest
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings as hyp_settings, strategies as st

from server.app import create_app
from server.executor import QueueFull
from server.settings import Settings

OK = {"controller": {"type": "pd"}, "duration_s": 1.0}
BATCH = {"scenario": OK, "monte_carlo": {"runs": 4}}


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    settings = Settings(data_dir=tmp_path_factory.mktemp("validation"), live_view=False, workers=1,
                        max_duration_s=100, max_batch_size=50, max_request_bytes=200_000)
    with TestClient(create_app(settings), raise_server_exceptions=False) as c:
        yield c


def scenario(**changes):
    out = json.loads(json.dumps(OK))
    for path, value in changes.items():
        node = out
        keys = path.split("__")
        for key in keys[:-1]:
            node = node.setdefault(key, {})
        node[keys[-1]] = value
    return out


# (name, method, url, body (dict -> JSON, str -> raw text), status, the field path named — or, with spaces, words of
# the reason)
CASES = [
    ("negative mass", "post", "/api/runs", scenario(vehicle__mass_kg=-1.0), 422, "vehicle.mass_kg"),
    ("NaN mass", "post", "/api/runs", '{"vehicle": {"mass_kg": NaN}}', 422, "vehicle.mass_kg"),
    ("infinite arm", "post", "/api/runs", '{"vehicle": {"arm_length_m": Infinity}}', 422, "vehicle.arm_length_m"),
    ("overflowing number", "post", "/api/runs", '{"duration_s": 1e400}', 422, "duration_s"),
    ("NaN disturbance force", "post", "/api/runs", '{"disturbances": {"force_n": [NaN, 0, 0]}}', 422,
     "disturbances.force_n[0]"),
    ("huge duration", "post", "/api/runs", scenario(duration_s=1e6), 422, "duration_s"),
    ("duration over the server limit", "post", "/api/runs", scenario(duration_s=500.0), 422, "duration_s"),
    ("zero duration", "post", "/api/runs", scenario(duration_s=0), 422, "duration_s"),
    ("non-PD inertia", "post", "/api/runs",
     scenario(vehicle__inertia_kgm2=[[1e-2, 2e-2, 0], [2e-2, 1e-2, 0], [0, 0, 1e-2]]), 422, "inertia_kgm2"),
    ("negative principal inertia", "post", "/api/runs", scenario(vehicle__inertia_kgm2=[-7.5e-3, 7.5e-3, 1.3e-2]),
     422, "inertia_kgm2"),
    ("inertia against the triangle inequality", "post", "/api/runs",
     scenario(vehicle__inertia_kgm2=[1e-3, 1e-3, 5e-3]), 422, "inertia_kgm2"),
    ("asymmetric inertia", "post", "/api/runs",
     scenario(vehicle__inertia_kgm2=[[7.5e-3, 1e-3, 0], [0, 7.5e-3, 0], [0, 0, 1.3e-2]]), 422, "inertia_kgm2"),
    ("rotors cannot lift", "post", "/api/runs", scenario(vehicle__mass_kg=5.0), 422, "vehicle.mass_kg"),
    ("unknown vehicle preset", "post", "/api/runs", scenario(vehicle__preset="jumbo"), 422, "vehicle.preset"),
    ("unknown preset by name", "post", "/api/runs", {**OK, "vehicle": "jumbo"}, 422, "vehicle.preset"),
    ("unknown controller type", "post", "/api/runs", scenario(controller={"type": "magic"}), 422, "controller"),
    ("unknown trajectory type", "post", "/api/runs", scenario(reference={"type": "teleport"}), 422, "reference"),
    ("wrong type for duration", "post", "/api/runs", scenario(duration_s="long"), 422, "duration_s"),
    ("wrong type for mass", "post", "/api/runs", scenario(vehicle__mass_kg=[1]), 422, "vehicle.mass_kg"),
    ("position of two values", "post", "/api/runs", scenario(initial_state__position_m=[0, 0]), 422,
     "initial_state.position_m"),
    ("zero quaternion", "post", "/api/runs", scenario(initial_state__quaternion=[0, 0, 0, 0]), 422,
     "initial_state.quaternion"),
    ("control rate not dividing physics rate", "post", "/api/runs", scenario(control_rate_hz=300), 422,
     "control_rate_hz"),
    ("control rate above physics rate", "post", "/api/runs", scenario(control_rate_hz=5000), 422,
     "control_rate_hz"),
    ("unknown field", "post", "/api/runs", scenario(warp_drive=True), 422, "warp_drive"),
    ("negative plant mass scale", "post", "/api/runs", scenario(plant__mass_scale=-0.5), 422, "plant.mass_scale"),
    ("negative inertia scale", "post", "/api/runs", scenario(plant__inertia_scale=[1, -1, 1]), 422,
     "plant.inertia_scale"),
    ("tilt limit beyond 90 degrees", "post", "/api/runs", scenario(controller={"type": "pd", "tilt_max_deg": 95}), 422,
     "tilt_max_deg"),
    ("negative gust", "post", "/api/runs", scenario(disturbances__gust_std_m_s=-1), 422, "disturbances.gust_std_m_s"),
    ("negative seed", "post", "/api/runs", scenario(seed=-1), 422, "seed"),
    ("name too long", "post", "/api/runs", scenario(name="x" * 500), 422, "name"),
    ("motor lag over a second", "post", "/api/runs", scenario(vehicle__motor_time_constant_s=5), 422,
     "vehicle.motor_time_constant_s"),
    ("body not JSON", "post", "/api/runs", "{not json", 422, "(body)"),
    ("body a list", "post", "/api/runs", [1, 2, 3], 422, "(body)"),
    ("body too large", "post", "/api/runs", {"name": "x" * 300_000}, 413, "(body)"),
    ("design with impossible vehicle", "post", "/api/controllers/design", scenario(vehicle__mass_kg=0), 422,
     "vehicle.mass_kg"),
    ("oversized batch by schema", "post", "/api/batches", {**BATCH, "monte_carlo": {"runs": 10**6}}, 422,
     "monte_carlo.runs"),
    ("oversized batch by server limit", "post", "/api/batches", {**BATCH, "monte_carlo": {"runs": 51}}, 422,
     "monte_carlo.runs"),
    ("oversized sweep by server limit", "post", "/api/batches",
     {"scenario": OK, "sweep": {"parameter": "plant.mass_scale", "values": [1.0] * 51}}, 422, "sweep.values"),
    ("batch with both kinds", "post", "/api/batches",
     {**BATCH, "sweep": {"parameter": "plant.mass_scale", "values": [1.0]}}, 422, "monte_carlo or sweep"),
    ("batch with neither kind", "post", "/api/batches", {"scenario": OK}, 422, "monte_carlo or sweep"),
    ("batch with impossible scenario", "post", "/api/batches", {**BATCH, "scenario": scenario(vehicle__mass_kg=-2)},
     422, "scenario.vehicle.mass_kg"),
    ("batch over the duration limit", "post", "/api/batches", {**BATCH, "scenario": scenario(duration_s=500.0)}, 422,
     "scenario.duration_s"),
    ("Monte Carlo low above high", "post", "/api/batches",
     {**BATCH, "monte_carlo": {"runs": 4, "mass_scale": {"low": 2.0, "high": 1.0, "mean": 1.5}}}, 422,
     "monte_carlo.mass_scale"),
    ("sweep of an unknown field", "post", "/api/batches",
     {"scenario": OK, "sweep": {"parameter": "plant.warp", "values": [1.0]}}, 422, "sweep.parameter"),
    ("sweep to an impossible mass", "post", "/api/batches",
     {"scenario": OK, "sweep": {"parameter": "vehicle.mass_kg", "values": [0.6, -1.0]}}, 422, "sweep.values[1]"),
    ("sweep changing the time grid", "post", "/api/batches",
     {"scenario": OK, "sweep": {"parameter": "duration_s", "values": [1.0, 2.0]}}, 422, "sweep.parameter"),
    ("compare with an unknown controller", "post", "/api/compare", {"scenario": OK, "controllers": ["pd", "warp"]},
     422, "controllers[1]"),
    ("compare with bad controller settings", "post", "/api/compare",
     {"scenario": OK, "controllers": [{"type": "pd", "tilt_max_deg": 100}]}, 422, "controllers[0].tilt_max_deg"),
    ("mapping with a negative satellite mass", "post", "/api/mapping", {"satellite": {"mass_kg": -1}}, 422,
     "satellite.mass_kg"),
    ("page limit zero", "get", "/api/runs?limit=0", None, 422, "limit"),
    ("negative offset", "get", "/api/runs?offset=-1", None, 422, "offset"),
    ("page limit not a number", "get", "/api/runs?limit=many", None, 422, "limit"),
    ("unknown series format", "get", "/api/runs/{run_id}/series?format=xml", None, 422, "format"),
    ("unknown run", "get", "/api/runs/00000000000000000000000000000000", None, 404, "no run"),
    ("unknown run series", "get", "/api/runs/nope/series", None, 404, "no run"),
    ("delete unknown run", "delete", "/api/runs/nope", None, 404, "no run"),
    ("unknown batch", "get", "/api/batches/nope", None, 404, "no batch"),
    ("unknown batch members", "get", "/api/batches/nope/runs", None, 404, "no batch"),
    ("cancel unknown batch", "delete", "/api/batches/nope", None, 404, "no batch"),
    ("unknown route", "get", "/api/warp", None, 404, "Not Found"),
]


@pytest.fixture(scope="module")
def run_id(client):
    return client.post("/api/runs", json=OK).json()["id"]


def send(client, method, url, body):
    if body is None:
        return getattr(client, method)(url)
    content = body if isinstance(body, str) else json.dumps(body)
    return client.request(method.upper(), url, content=content, headers={"Content-Type": "application/json"})


def test_table_is_large():
    assert len(CASES) >= 20


@pytest.mark.parametrize("name, method, url, body, status, names", CASES, ids=[c[0] for c in CASES])
def test_bad_input(client, run_id, name, method, url, body, status, names):
    response = send(client, method, url.format(run_id=run_id), body)
    assert response.status_code == status, response.text
    payload = response.json()
    assert set(payload) == {"detail", "errors"}
    assert "Traceback" not in response.text and 'File "' not in response.text
    if " " in names:  # words of the reason
        said = payload["detail"] + " " + " ".join(e["message"] for e in payload["errors"])
        assert names in said, payload
    else:  # a field path
        assert any(names in e["field"] for e in payload["errors"]), payload
    if status == 422:
        assert payload["errors"] and all(e["field"] and e["message"] for e in payload["errors"])


def test_good_request_still_passes(client):
    assert client.post("/api/runs", json=OK).status_code == 201


def test_chunked_body_over_the_limit_is_refused(client):
    def chunks():
        for _ in range(30):
            yield b" " * 10_000
        yield b"{}"

    response = client.post("/api/runs", content=chunks(), headers={"Content-Type": "application/json"})
    assert response.status_code == 413


def test_full_batch_queue_answers_429(tmp_path):
    settings = Settings(data_dir=tmp_path, live_view=False, workers=1, max_queued_jobs=2)
    app = create_app(settings)
    with TestClient(app) as c:
        app.state.quadsat.batches.stop()  # keep what is queued queued
        long = {"scenario": {**OK, "duration_s": 50.0}, "monte_carlo": {"runs": 50}}
        assert c.post("/api/batches", json=long).status_code == 202
        assert c.post("/api/batches", json=long).status_code == 202
        full = c.post("/api/batches", json=long)
        assert full.status_code == 429 and full.headers["retry-after"]
        assert "queue full" in full.json()["detail"]
        queued = app.state.quadsat.storage.list_batches(("queued",))
        assert c.delete(f"/api/batches/{queued[0].id}").json()["status"] == "cancelled"
        assert c.post("/api/batches", json=long).status_code == 202  # a slot came free


def test_too_many_waiting_runs_answer_429(client):
    slots = client.app.state.quadsat.run_slots
    hold = threading.Event()
    release = threading.Event()

    def occupy():
        with slots:
            hold.set()
            release.wait(10)

    holders = [threading.Thread(target=occupy)]
    holders[0].start()
    hold.wait(5)
    try:
        slots._waiting = slots.max_waiting + 1  # as if that many requests were waiting for the simulator
        with pytest.raises(QueueFull):
            slots.__enter__()
        response = client.post("/api/runs", json=OK)
        assert response.status_code == 429 and "retry later" in response.json()["detail"]
    finally:
        slots._waiting = 1
        release.set()
        holders[0].join()
    assert client.post("/api/runs", json=OK).status_code == 201


finite = st.floats(allow_nan=True, allow_infinity=True, width=64)
anything = st.one_of(finite, st.integers(-10**6, 10**6), st.text(max_size=5), st.none(), st.booleans(),
                     st.lists(finite, max_size=4))


@hyp_settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(mass=anything, arm=anything, position=anything, rates=anything, mass_scale=anything)
def test_random_parameters_never_give_500(client, mass, arm, position, rates, mass_scale):
    body = {"controller": {"type": "pd"}, "duration_s": 0.2,
            "vehicle": {"mass_kg": mass, "arm_length_m": arm},
            "initial_state": {"position_m": position, "body_rates_rad_s": rates},
            "plant": {"mass_scale": mass_scale}}
    response = client.post("/api/runs", content=json.dumps(body), headers={"Content-Type": "application/json"})
    assert response.status_code in (201, 422), response.text
    if response.status_code == 422:
        assert response.json()["errors"]


def test_internal_error_gives_no_traceback(client, monkeypatch):
    storage = client.app.state.quadsat.storage

    def broken(*args, **kwargs):
        raise RuntimeError("disk on fire at /secret/path")

    monkeypatch.setattr(storage, "list_runs", broken)
    response = client.get("/api/runs")
    assert response.status_code == 500
    assert response.json() == {"detail": "internal server error (logged on the server)", "errors": []}
    assert "secret" not in response.text and "Traceback" not in response.text
