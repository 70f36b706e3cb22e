"""Property-based fuzzing of the whole REST API from its own OpenAPI schema (schemathesis):
no request, valid or deliberately malformed (negative mode), may produce a server error.
Derandomised, so a failure reproduces. A longer run of the schemathesis CLI found inputs that once
escaped validation as TypeError and OverflowError; those are pinned as unit tests in
test_satellite_spec.py and test_vehicle.py, this test keeps a broad net over every route.

It drives schemathesis's hypothesis strategies directly rather than through its pytest plugin,
which does not follow every pytest release.
"""
import pytest
import schemathesis
from schemathesis import GenerationMode
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings

from server.app import create_app
from server.settings import Settings


@pytest.fixture(scope="module")
def api_schema(tmp_path_factory):
    app = create_app(Settings(data_dir=tmp_path_factory.mktemp("fuzz"), live_view=False, max_duration_s=2.0,
                              max_batch_size=20))
    with TestClient(app):  # runs the lifespan: storage and executor are up
        yield schemathesis.openapi.from_asgi("/openapi.json", app)


def test_no_request_gives_a_server_error(api_schema):
    failures = []
    operations = [result.ok() for result in api_schema.get_all_operations()]
    assert len(operations) >= 10
    for operation in operations:
        strategy = (operation.as_strategy(GenerationMode.POSITIVE) | operation.as_strategy(GenerationMode.NEGATIVE))

        @given(case=strategy)
        @settings(max_examples=25, deadline=None, derandomize=True, database=None,
                  suppress_health_check=list(HealthCheck))
        def check(case):
            response = case.call()
            assert response.status_code < 500, f"{operation.label}: {response.status_code} {response.text[:300]}"

        try:
            check()
        except AssertionError as exc:
            failures.append(str(exc))
    assert not failures, "\n".join(failures)
