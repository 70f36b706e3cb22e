"""Checking a batch's members before it is queued: a large batch in a worker process, so that the
API's event loop keeps its GIL (``GET /api/health`` answers while one is checked); a sweep's plants
checked in groups, the first impossible member still named."""
from __future__ import annotations

import os
import threading
import time
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from hypothesis import given, settings as hyp_settings, strategies as st

import server.validation
from server.app import create_app
from server.executor import CHECK_APART_MIN_S, MEMBER_CHECK_S, check_time_s, member_errors_job
from server.settings import Settings
from server.validation import PLANTS_AT_ONCE, member_errors
from sim_core.errors import ParameterError
from sim_core.uncertainty import BatchSpec, expand

SCENARIO = {"controller": {"type": "pd"}, "duration_s": 1.0}
TOO_HEAVY = 5.0  # plant.mass_scale within the schema's range whose rotors cannot lift it
GATE = "QUADSAT_TEST_CHECK_GATE"


def sweep(values: list[float]) -> dict:
    return {"scenario": SCENARIO, "sweep": {"parameter": "plant.mass_scale", "values": values}}


@hyp_settings(max_examples=12, deadline=None)
@given(size=st.integers(1, 2 * PLANTS_AT_ONCE + 40), data=st.data())
def test_a_sweeps_first_impossible_plant_is_named_whichever_group_it_is_in(size, data):
    bad = data.draw(st.sets(st.integers(0, size - 1), max_size=3))
    values = [TOO_HEAVY if i in bad else 0.8 + 0.4 * i / size for i in range(size)]
    spec = BatchSpec.model_validate(sweep(values))
    # the reference: each member's own plant, one by one
    first_bad = None
    for i, member in enumerate(expand(spec)):
        try:
            member.plant_vehicle  # noqa: B018
        except ParameterError:
            first_bad = i
            break
    assert first_bad == (min(bad) if bad else None)
    errors = member_errors(spec)
    if first_bad is None:
        assert errors is None
    else:
        assert [e["field"] for e in errors] == [f"sweep.values[{first_bad}]"]
        assert "cannot lift" in errors[0]["message"]


def gated_member_errors(spec_json: str, start: int = 0, stop: int = 0, cancel=None):
    """:func:`member_errors_job` that first says where it runs and waits until the test lets it go."""
    gate = Path(os.environ[GATE])
    (gate / "started").write_text(str(os.getpid()))
    deadline = time.monotonic() + 120
    while not (gate / "release").exists() and time.monotonic() < deadline:
        time.sleep(0.01)
    return member_errors_job(spec_json, start, stop, cancel)


def test_a_large_batch_is_checked_in_a_worker_process_while_health_answers(tmp_path, monkeypatch):
    gate = tmp_path / "gate"
    gate.mkdir()
    monkeypatch.setenv(GATE, str(gate))  # before the worker is spawned: it inherits the environment

    def not_here(spec):
        raise AssertionError("a large batch was checked in the API process")

    size = int(CHECK_APART_MIN_S / MEMBER_CHECK_S["sweep"]) + 1
    assert check_time_s(BatchSpec.model_validate(sweep([1.0] * size))) > CHECK_APART_MIN_S
    body = sweep([0.8 + 0.4 * i / size for i in range(size - 1)] + [TOO_HEAVY])
    with TestClient(create_app(Settings(data_dir=tmp_path / "data", live_view=False, workers=1))) as client:
        checks = client.app.state.quadsat.batches.checks
        checks.job = gated_member_errors
        monkeypatch.setattr(server.validation, "check_members", not_here)
        answer = {}
        post = threading.Thread(target=lambda: answer.update(response=client.post("/api/batches", json=body)))
        post.start()
        try:
            deadline = time.monotonic() + 180  # spawning the worker imports the simulator
            while not (gate / "started").exists() and time.monotonic() < deadline:
                time.sleep(0.02)
            checker = int((gate / "started").read_text())
            assert checker != os.getpid() and checks.worker_pids() == [checker]
            for _ in range(3):  # the check is held: the POST waits, and health still answers
                health = client.get("/api/health")
                assert health.status_code == 200 and health.json()["status"] == "ok"
            assert post.is_alive() and "response" not in answer
        finally:
            (gate / "release").touch()
            post.join(120)
        response = answer["response"]
        assert response.status_code == 422
        assert [e["field"] for e in response.json()["errors"]] == [f"sweep.values[{size - 1}]"]
        assert client.get("/api/batches/nope").status_code == 404
    assert checks.worker_pids() == []  # the server's stop stopped the worker


def test_a_small_batch_is_checked_in_the_calling_thread(tmp_path, monkeypatch):
    calls = []
    real = server.validation.check_members
    monkeypatch.setattr(server.validation, "check_members", lambda spec: calls.append(spec.size) or real(spec))
    with TestClient(create_app(Settings(data_dir=tmp_path, live_view=False, workers=1))) as client:
        spec = sweep([1.0, TOO_HEAVY])
        assert check_time_s(BatchSpec.model_validate(spec)) <= CHECK_APART_MIN_S
        response = client.post("/api/batches", json=spec)
        assert response.status_code == 422 and response.json()["errors"][0]["field"] == "sweep.values[1]"
        assert client.app.state.quadsat.batches.checks.worker_pids() == []
    assert calls == [2]
