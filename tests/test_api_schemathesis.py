"""The published OpenAPI document is a true contract (schemathesis, its v4 Python API).

Every operation of the document the server publishes (``/openapi.json``, with this server's limits)
is called with generated data, with a token configured, and each answer must pass schemathesis's
checks: no server error, answers that conform to the schema, **positive-data acceptance** (a
request the schema allows is accepted), **negative-data rejection** (a request the schema forbids
is refused with 4xx), **ignored auth** (without the token: 401) and missing required headers.

A JSON schema cannot state a rule over several fields (``control_rate_hz`` at most
``physics_rate_hz``, a symmetric inertia tensor, a thrust-to-weight ratio above 1). Positive data
that breaks only such a rule gets a 422 naming it; :func:`refused_only_by_cross_field_rules`
accepts that 422 and no other: a positive request refused for a reason the schema could have
stated (a type, a range, a missing or extra field, a server limit, an unknown name) fails.

It drives schemathesis's hypothesis strategies directly (pytest runs with ``-p no:schemathesis``),
derandomised, with a bounded number of examples per operation so that it takes a few minutes on
two cores.
"""
from __future__ import annotations

import pytest
import schemathesis
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings
from hypothesis.errors import Unsatisfiable
from schemathesis import GenerationMode
from schemathesis.specs.openapi import checks as openapi_checks

from server.app import create_app
from server.settings import Settings

TOKEN = "schemathesis-token"
EXAMPLES = 20  # per operation and generation mode

# Refusals a JSON schema can state: positive data must never get them.
SCHEMA_STATABLE = ("Input should", "Field required", "Extra inputs are not permitted", "String should",
                   "List should", "Tuple should", "Value should", "Unable to extract tag", "Input tag",
                   "exceeds this server's limit", "unknown vehicle preset", "unknown satellite preset",
                   "not valid JSON", "must be a finite number", "must be an integer number", "unknown query parameter")


def refused_only_by_cross_field_rules(ctx, response, case) -> None:
    """A positive request refused with 422 must be refused only by rules over several fields."""
    meta = case.meta
    if meta is None or not meta.generation.mode.is_positive or response.status_code != 422:
        return
    errors = response.json().get("errors", [])
    statable = [e for e in errors if any(phrase in e["message"] for phrase in SCHEMA_STATABLE)]
    assert errors and not statable, (f"{case.operation.label}: schema-valid data refused for a reason the schema "
                                     f"could state: {statable or response.text[:300]}")


CHECKS = [openapi_checks.response_schema_conformance, openapi_checks.positive_data_acceptance,
          openapi_checks.negative_data_rejection, openapi_checks.ignored_auth,
          openapi_checks.missing_required_header, refused_only_by_cross_field_rules]
from schemathesis.checks import not_a_server_error  # noqa: E402

CHECKS.insert(0, not_a_server_error)
CONFIG = schemathesis.Config.from_dict({"checks": {
    # 422 only as refused_only_by_cross_field_rules allows; 429 and 503 are load answers the schema documents.
    "positive_data_acceptance": {"expected-statuses": ["2xx", "401", "404", "409", "422", "429", "503"]}}})


def _describe(exc: BaseException, depth: int = 0) -> str:
    """The failure and, for a group (hypothesis's flaky report, schemathesis's failure group), each member."""
    text = f"{type(exc).__name__}: {str(exc)[:1500]}"
    for inner in getattr(exc, "exceptions", ())[:3] if depth < 3 else ():
        text += "\n  " + _describe(inner, depth + 1).replace("\n", "\n  ")
    return text


@pytest.fixture(scope="module")
def api_schema(tmp_path_factory):
    app = create_app(Settings(data_dir=tmp_path_factory.mktemp("schemathesis"), live_view=False, api_token=TOKEN,
                              max_duration_s=2.0, max_batch_size=200, max_queued_jobs=2, workers=1))
    with TestClient(app):  # runs the lifespan: storage and executor are up
        yield schemathesis.openapi.from_asgi("/openapi.json", app, config=CONFIG,
                                             headers={"Authorization": f"Bearer {TOKEN}"})


def test_the_published_schema_is_a_true_contract(api_schema):
    failures: list[str] = []
    operations = [result.ok() for result in api_schema.get_all_operations()]
    assert len(operations) >= 10
    for operation in operations:
        for mode in (GenerationMode.POSITIVE, GenerationMode.NEGATIVE):
            @given(case=operation.as_strategy(mode))
            @settings(max_examples=EXAMPLES, deadline=None, derandomize=True, database=None,
                      suppress_health_check=list(HealthCheck))
            def check(case):
                case.call_and_validate(headers={"Authorization": f"Bearer {TOKEN}"}, checks=CHECKS)

            try:
                check()
            except Unsatisfiable:  # no data of this mode exists (GET /api/health takes no input)
                continue
            except (KeyboardInterrupt, SystemExit):
                raise
            except BaseException as exc:  # noqa: BLE001 (schemathesis's FailureGroup is a BaseExceptionGroup)
                failures.append(f"{operation.label} ({mode.name}): {_describe(exc)}")
    assert not failures, "\n\n".join(failures)
