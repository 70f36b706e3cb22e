"""Security defaults: loopback bind, refusal to expose without a token, the token, CORS."""
from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from server.app import create_app
from server.cli import main
from server.settings import InsecureBindError, Settings, is_loopback

TOKEN = "s3cret-token"
RUN = {"controller": {"type": "pd"}, "duration_s": 0.5}


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    settings = Settings(data_dir=tmp_path_factory.mktemp("secure"), live_view=False, workers=1, api_token=TOKEN)
    with TestClient(create_app(settings)) as c:
        yield c


def auth(token: str = TOKEN) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


def test_defaults_are_closed(monkeypatch):
    for name in ("QUADSAT_HOST", "QUADSAT_API_TOKEN", "QUADSAT_CORS_ORIGINS", "QUADSAT_INSECURE"):
        monkeypatch.delenv(name, raising=False)
    settings = Settings()
    assert settings.host == "127.0.0.1" and settings.token is None and settings.cors_origins == []
    settings.check_exposure()  # loopback without a token is fine


def test_health_is_open_with_a_token(client):
    response = client.get("/api/health")
    assert response.status_code == 200 and response.json()["auth_required"] is True


@pytest.mark.parametrize("method, url, body", [
    ("get", "/api/presets", None), ("get", "/api/runs", None), ("post", "/api/runs", RUN),
    ("get", "/api/runs/x", None), ("get", "/api/runs/x/series", None), ("delete", "/api/runs/x", None),
    ("post", "/api/batches", {"scenario": RUN, "monte_carlo": {"runs": 2}}), ("get", "/api/batches/x", None),
    ("get", "/api/batches/x/runs", None), ("delete", "/api/batches/x", None), ("post", "/api/mapping", {}),
    ("post", "/api/controllers/design", RUN), ("post", "/api/compare", {}), ("get", "/api/live", None),
])
def test_every_api_route_needs_the_token(client, method, url, body):
    kwargs = {} if body is None else {"json": body}
    missing = client.request(method.upper(), url, **kwargs)
    assert missing.status_code == 401 and missing.headers["www-authenticate"] == "Bearer"
    assert "token" in missing.json()["detail"]
    wrong = client.request(method.upper(), url, headers=auth("not-it"), **kwargs)
    assert wrong.status_code == 401
    right = client.request(method.upper(), url, headers=auth(), **kwargs)
    assert right.status_code != 401


def test_token_lets_a_run_through(client):
    created = client.post("/api/runs", json=RUN, headers=auth())
    assert created.status_code == 201
    assert client.get(f"/api/runs/{created.json()['id']}", headers=auth()).status_code == 200


def test_docs_stay_readable(client):
    assert client.get("/docs").status_code == 200
    schemes = client.get("/openapi.json").json()["components"]["securitySchemes"]
    assert any(s.get("scheme") == "bearer" for s in schemes.values())


def test_cors_closed_by_default(tmp_path):
    with TestClient(create_app(Settings(data_dir=tmp_path, live_view=False))) as c:
        preflight = c.options("/api/runs", headers={"Origin": "http://evil.example",
                                                    "Access-Control-Request-Method": "POST"})
        assert "access-control-allow-origin" not in preflight.headers
        simple = c.get("/api/health", headers={"Origin": "http://evil.example"})
        assert "access-control-allow-origin" not in simple.headers


def test_cors_opens_only_for_configured_origins(tmp_path):
    settings = Settings(data_dir=tmp_path, live_view=False, cors_origins="http://lab.example, http://other.example")
    with TestClient(create_app(settings)) as c:
        ok = c.options("/api/runs", headers={"Origin": "http://lab.example", "Access-Control-Request-Method": "POST"})
        assert ok.headers["access-control-allow-origin"] == "http://lab.example"
        bad = c.get("/api/health", headers={"Origin": "http://evil.example"})
        assert "access-control-allow-origin" not in bad.headers


@pytest.mark.parametrize("host, loopback", [("127.0.0.1", True), ("127.0.0.2", True), ("localhost", True),
                                            ("::1", True), ("[::1]", True), ("0.0.0.0", False), ("::", False),
                                            ("192.168.1.5", False), ("lab.example.org", False)])
def test_is_loopback(host, loopback):
    assert is_loopback(host) is loopback


def test_non_loopback_without_token_is_refused():
    with pytest.raises(InsecureBindError, match="QUADSAT_API_TOKEN"):
        Settings(host="0.0.0.0", api_token=None).check_exposure()
    with pytest.raises(InsecureBindError):
        Settings(host="192.168.1.5", api_token="   ").check_exposure()  # a blank token is no token
    Settings(host="0.0.0.0", api_token=TOKEN).check_exposure()
    Settings(host="0.0.0.0", insecure=True).check_exposure()


@pytest.fixture
def no_uvicorn(monkeypatch):
    """Record uvicorn.run calls instead of serving."""
    import uvicorn

    calls = []
    monkeypatch.setattr(uvicorn, "run", lambda app, **kw: calls.append((app, kw)))
    for name in ("QUADSAT_HOST", "QUADSAT_API_TOKEN", "QUADSAT_INSECURE"):
        monkeypatch.delenv(name, raising=False)
    return calls


def test_serve_refuses_non_loopback_without_token(no_uvicorn, capsys, tmp_path):
    assert main(["serve", "--host", "0.0.0.0", "--no-live-view", "--data-dir", str(tmp_path)]) == 2
    assert "refusing to start" in capsys.readouterr().err
    assert no_uvicorn == []


def test_serve_refuses_non_loopback_host_from_environment(no_uvicorn, monkeypatch, capsys, tmp_path):
    monkeypatch.setenv("QUADSAT_HOST", "0.0.0.0")
    assert main(["serve", "--no-live-view", "--data-dir", str(tmp_path)]) == 2
    assert no_uvicorn == []


def test_serve_starts_with_a_token_or_insecure(no_uvicorn, monkeypatch, tmp_path):
    monkeypatch.setenv("QUADSAT_API_TOKEN", TOKEN)
    assert main(["serve", "--host", "0.0.0.0", "--port", "8765", "--no-live-view", "--data-dir", str(tmp_path)]) == 0
    app, kwargs = no_uvicorn[-1]
    assert kwargs["host"] == "0.0.0.0" and kwargs["port"] == 8765
    assert app.state.quadsat.settings.token == TOKEN and app.state.quadsat.settings.live_view is False
    monkeypatch.delenv("QUADSAT_API_TOKEN")
    assert main(["serve", "--host", "0.0.0.0", "--insecure", "--no-live-view", "--data-dir", str(tmp_path)]) == 0
    assert len(no_uvicorn) == 2


def test_serve_defaults_to_loopback(no_uvicorn, tmp_path):
    assert main(["serve", "--data-dir", str(tmp_path)]) == 0
    app, kwargs = no_uvicorn[-1]
    assert kwargs["host"] == "127.0.0.1" and kwargs["port"] == 8000
    assert app.state.quadsat.settings.live_view is True  # serve starts the live view unless told not to
