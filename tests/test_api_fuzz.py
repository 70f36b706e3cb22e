"""Property-based fuzzing of the whole REST API from its own OpenAPI schema (schemathesis):
no request, however malformed or extreme, may produce a server error. Derandomised, so a failure
reproduces; it found inputs that once escaped validation as TypeError and OverflowError."""
import pytest
import schemathesis
from hypothesis import HealthCheck, settings
from fastapi.testclient import TestClient

from server.app import create_app
from server.settings import Settings


@pytest.fixture(scope="module")
def api_schema(tmp_path_factory):
    app = create_app(Settings(data_dir=tmp_path_factory.mktemp("fuzz"), live_view=False, max_duration_s=2.0, max_batch_size=20))
    with TestClient(app):  # runs the lifespan: storage and executor are up
        yield schemathesis.openapi.from_asgi("/openapi.json", app)


schema = schemathesis.pytest.from_fixture("api_schema")


@schema.parametrize()
@settings(max_examples=6, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
def test_no_request_gives_a_server_error(case):
    response = case.call()
    assert response.status_code < 500, response.text
