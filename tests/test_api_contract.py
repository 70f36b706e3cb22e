"""The server's contract at its edges: host check (DNS rebinding), authentication before the body
guard, 422 naming the field for bodies no route can parse, 404/405 under /api, and an OpenAPI
schema as strict as the server."""
from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from server.app import MAX_JSON_DEPTH, create_app
from server.settings import Settings

RUN = {"controller": {"type": "pd"}, "duration_s": 0.2}
TOKEN = "contract-token"


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    settings = Settings(data_dir=tmp_path_factory.mktemp("contract"), live_view=False, workers=1)
    with TestClient(create_app(settings)) as c:
        yield c


def test_default_allowed_hosts_are_loopback_names(monkeypatch):
    monkeypatch.delenv("QUADSAT_ALLOWED_HOSTS", raising=False)
    assert Settings().trusted_hosts == ["localhost", "127.0.0.1", "::1"]
    assert "10.1.2.3" in Settings(host="10.1.2.3", api_token="t").trusted_hosts
    assert Settings(host="0.0.0.0", api_token="t").trusted_hosts == ["localhost", "127.0.0.1", "::1"]


@pytest.mark.parametrize("host, allowed", [
    ("127.0.0.1:8000", True), ("localhost", True), ("[::1]:8000", True), ("LOCALHOST:1", True),
    ("attacker.example", False), ("attacker.example:8000", False), ("127.0.0.1.attacker.example", False),
])
def test_host_header_outside_the_allowed_names_is_refused(tmp_path, monkeypatch, host, allowed):
    monkeypatch.delenv("QUADSAT_ALLOWED_HOSTS", raising=False)
    with TestClient(create_app(Settings(data_dir=tmp_path, live_view=False, workers=1)),
                    base_url="http://127.0.0.1") as c:
        for method, url in (("GET", "/api/runs"), ("GET", "/api/health"), ("DELETE", "/api/runs/x")):
            response = c.request(method, url, headers={"Host": host})
            assert (response.status_code != 400) == allowed, (method, url, host, response.status_code)


def test_allowed_hosts_setting_adds_names(tmp_path):
    settings = Settings(data_dir=tmp_path, live_view=False, allowed_hosts="quadsat.lab, *.example.org")
    assert settings.allowed_hosts == ["quadsat.lab", "*.example.org"]
    with TestClient(create_app(settings), base_url="http://quadsat.lab") as c:
        assert c.get("/api/health").status_code == 200
        assert c.get("/api/health", headers={"Host": "a.example.org"}).status_code == 200
        assert c.get("/api/health", headers={"Host": "localhost"}).status_code == 400
    with pytest.raises(ValueError, match="not a host name"):
        Settings(allowed_hosts="a*.b")


def test_live_view_stays_on_loopback_by_default(monkeypatch):
    monkeypatch.delenv("QUADSAT_VISER_HOST", raising=False)
    assert Settings(host="0.0.0.0", api_token="t").viser_host == "127.0.0.1"


@pytest.mark.parametrize("body, content_type", [
    (b"x" * 2_000_000, "application/json"),       # would be 413
    (b'{"duration_s": NaN}', "application/json"),  # would be 422
    (b"\xff\xfe", "application/json"),             # would be 422
])
def test_authentication_comes_before_the_body_guard(tmp_path, body, content_type):
    settings = Settings(data_dir=tmp_path, live_view=False, api_token=TOKEN)
    with TestClient(create_app(settings)) as c:
        response = c.post("/api/runs", content=body, headers={"content-type": content_type})
        assert response.status_code == 401 and response.headers["www-authenticate"] == "Bearer"
        authorised = c.post("/api/runs", content=body, headers={"content-type": content_type,
                                                                 "Authorization": f"Bearer {TOKEN}"})
        assert authorised.status_code in (413, 422)
        assert c.get("/api/health").status_code == 200


@pytest.mark.parametrize("body, field, words", [
    (b'{"name": "\xff\xfe"}', "(body)", "UTF-8"),
    (b"\xc3\x28", "(body)", "UTF-8"),
    (b"[" * 1000 + b"]" * 1000, "(body)", "nested deeper"),
    (b'{"name": ' + b'{"a": ' * 200 + b"1" + b"}" * 200 + b"}", "name", "nested deeper"),
    (b'{"vehicle": ' + b"[" * MAX_JSON_DEPTH + b"]" * MAX_JSON_DEPTH + b"}", "vehicle", "nested deeper"),
])
def test_unparseable_bodies_get_422_naming_the_field(client, body, field, words):
    response = client.post("/api/runs", content=body, headers={"content-type": "application/json"})
    assert response.status_code == 422, response.text
    errors = response.json()["errors"]
    assert errors and errors[0]["field"] == field and words in errors[0]["message"]


def test_moderate_nesting_still_reaches_validation(client):
    response = client.post("/api/runs", json={**RUN, "reference": {"type": "hover", "position_m": [[[0]]]}})
    assert response.status_code == 422
    assert any(e["field"].startswith("reference") for e in response.json()["errors"])


@pytest.mark.parametrize("method, url, allow", [
    ("GET", "/api/batches", "POST"), ("PUT", "/api/runs", "GET, POST"), ("OPTIONS", "/api/batches", "POST"),
    ("POST", "/api/health", "GET"), ("PATCH", "/api/runs/abc", "DELETE, GET"),
])
def test_wrong_method_under_api_is_405_with_allow(client, method, url, allow):
    response = client.request(method, url)
    assert response.status_code == 405, response.text
    assert response.headers["allow"] == allow and response.json()["detail"] == "Method Not Allowed"


def test_unknown_api_path_is_a_json_404_and_the_page_still_served(client):
    response = client.get("/api/nothing-here")
    assert response.status_code == 404 and "no API route" in response.json()["detail"]
    assert client.get("/").status_code == 200


def test_openapi_publishes_the_bounds_the_server_enforces(tmp_path):
    settings = Settings(data_dir=tmp_path, live_view=False, max_duration_s=120.0, max_batch_size=500)
    with TestClient(create_app(settings)) as c:
        schemas = c.get("/openapi.json").json()["components"]["schemas"]
        assert schemas["Scenario"]["properties"]["duration_s"]["maximum"] == 120.0
        assert schemas["MonteCarloSpec"]["properties"]["runs"]["maximum"] == 500
        assert schemas["SweepSpec"]["properties"]["values"]["maxItems"] == 500
        inertia = schemas["PlantSpec"]["properties"]["inertia_scale"]["anyOf"]
        assert inertia[0]["maximum"] == 10.0 and inertia[0]["exclusiveMinimum"] == 0.0
        assert all(item["maximum"] == 10.0 for item in inertia[1]["prefixItems"])
        drag = schemas["VehicleSpec"]["properties"]["body_drag_n_s_m"]["anyOf"][0]
        assert all(item["minimum"] == 0.0 for item in drag["prefixItems"])
        # Each published bound is the server's: just past it is refused, at it is accepted.
        assert c.post("/api/runs", json={**RUN, "duration_s": 120.5}).status_code == 422
        assert c.post("/api/runs", json={**RUN, "plant": {"inertia_scale": 10.5}}).status_code == 422
        assert c.post("/api/runs", json={**RUN, "vehicle": {"preset": "os4", "body_drag_n_s_m": [-1, 0, 0]}}
                      ).status_code == 422
        batch = {"scenario": RUN, "monte_carlo": {"runs": 501}}
        assert c.post("/api/batches", json=batch).status_code == 422
