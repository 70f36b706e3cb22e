"""Hardening found by an outside re-test (issue 27): bounds, protocol and command-line refusals.

Every physically impossible value gets a 422 naming its field (a documented plausible range in the
schema, so the OpenAPI shows it); booleans and numeric strings are no numbers; /api/compare has a
memory check and names the controller at fault; OPTIONS needs the token; two Host headers get
400; the OpenAPI document says what the server enforces.
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from server.app import create_app
from server.settings import Settings
from sim_core.scenario import Scenario

ROOT = Path(__file__).resolve().parents[1]
TOKEN = "hardening-token"
FAST = settings(max_examples=25, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture])


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    app = create_app(Settings(data_dir=tmp_path_factory.mktemp("hardening"), live_view=False, max_duration_s=5.0))
    with TestClient(app) as c:
        yield c


@pytest.fixture(scope="module")
def token_client(tmp_path_factory):
    app = create_app(Settings(data_dir=tmp_path_factory.mktemp("hardening-token"), live_view=False, api_token=TOKEN))
    with TestClient(app) as c:
        yield c


def _fields(response) -> dict[str, str]:
    assert response.status_code == 422, response.text
    return {e["field"]: e["message"] for e in response.json()["errors"]}


def _nested(path: str, value) -> dict:
    body: dict = {}
    node = body
    parts = path.split(".")
    for part in parts[:-1]:
        node = node.setdefault(part, {})
    node[parts[-1]] = value
    return body


# --- physically impossible values: 422 naming the field -----------------------------------------------
IMPOSSIBLE_SCENARIOS = [
    ("vehicle.mass_kg", 1e-300),
    ("vehicle.inertia_kgm2", [1e-300, 1e-300, 1e-300]),
    ("vehicle.inertia_kgm2", [1e308, 1e308, 1e308]),
    ("vehicle.inertia_kgm2", [[1e-300, 0, 0], [0, 1e-300, 0], [0, 0, 1e-300]]),
    ("disturbances.force_n", [1e308, 0, 0]),
    ("disturbances.torque_nm", [0, 1e308, 0]),
    ("disturbances.wind_m_s", [0, 0, 1e308]),
    ("initial_state.position_m", [1e308, 0, 0]),
    ("initial_state.velocity_m_s", [0, 1e308, 0]),
    ("initial_state.body_rates_rad_s", [0, 0, 1e308]),
    ("initial_state.rotor_speeds_rad_s", [1e308, 1e308, 1e308, 1e308]),
    ("reference.position_m", [1e308, 0, 0]),
    ("divergence.max_distance_m", 1e308),
    ("duration_s", True),
    ("physics_rate_hz", "1000"),
    ("seed", True),
    ("disturbances.gust_std_m_s", False),
    ("vehicle.arm_length_m", 1e-300),
    ("plant.mass_scale", True),
]


@pytest.mark.parametrize(("path", "value"), IMPOSSIBLE_SCENARIOS, ids=[f"{p}={v!r}"[:60] for p, v in IMPOSSIBLE_SCENARIOS])
def test_a_physically_impossible_scenario_value_is_refused_naming_its_field(client, path, value):
    body = _nested(path, value)
    if path.startswith("reference."):
        body["reference"]["type"] = "hover"
    for route in ("/api/scenarios/validate", "/api/runs"):
        fields = _fields(client.post(route, json=body))
        assert any(f == path or f.startswith(path + "[") for f in fields), (route, fields)


def test_duration_true_does_not_fly_one_second(client):
    response = client.post("/api/runs", json={"duration_s": True})
    assert _fields(response) == {"duration_s": "Input should be a valid number"}


@pytest.mark.parametrize(("path", "value"), [
    ("satellite.mass_kg", 1e-300),
    ("satellite.inertia_kgm2", [1e308, 1e308, 1e308]),
    ("satellite.inertia_kgm2", [1e-300, 1e-300, 1e-300]),
    ("satellite.thrust_max_n", 1e308),
    ("satellite.thrust_max_n", True),
    ("lab.volume_max_m", [1e308, 1e308, 1e308]),
])
def test_an_impossible_satellite_is_refused_by_the_mapping(client, path, value):
    fields = _fields(client.post("/api/mapping", json=_nested(path, value)))
    assert any(f == path or f.startswith(path + "[") for f in fields), fields


def test_a_satellite_without_thrust_is_infeasible_for_a_maneuver_that_needs_thrust(client):
    # Zero thrust is possible (a natural motion needs none: tests/test_satellite_mapping.py); a forced
    # maneuver then fails on the satellite's thrust, with the reason.
    answer = client.post("/api/mapping", json={"satellite": {"maneuver": {"type": "v_bar_approach"}, "thrust_max_n": 0}})
    assert answer.status_code == 200, answer.text
    assert answer.json()["feasible"] is False
    assert "satellite_thrust" in [reason["limit"] for reason in answer.json()["reasons"]]


@FAST
@given(component=st.integers(0, 2), magnitude=st.floats(1.0001e5, 1e308), sign=st.sampled_from([-1, 1]))
def test_forces_beyond_the_plausible_range_are_refused_and_within_it_accepted(client, component, magnitude, sign):
    force = [0.0, 0.0, 0.0]
    force[component] = sign * magnitude
    fields = _fields(client.post("/api/scenarios/validate", json={"disturbances": {"force_n": force}}))
    assert f"disturbances.force_n[{component}]" in fields
    force[component] = sign * 1e5 * (1e5 / magnitude)  # inside the range, as far in as the first was out
    accepted = client.post("/api/scenarios/validate", json={"disturbances": {"force_n": force}})
    assert accepted.status_code == 200, accepted.text
    assert accepted.json()["scenario"]["disturbances"]["force_n"] == force


@FAST
@given(mass=st.one_of(st.floats(min_value=1e-320, max_value=0.99e-4), st.floats(min_value=1.0001e4, max_value=1e308)))
def test_vehicle_masses_outside_the_plausible_range_are_refused(client, mass):
    fields = _fields(client.post("/api/scenarios/validate", json={"vehicle": {"mass_kg": mass}}))
    assert "vehicle.mass_kg" in fields


@FAST
@given(moment=st.one_of(st.floats(min_value=1e-320, max_value=0.99e-10), st.floats(min_value=1.0001e4, max_value=1e308)))
def test_inertias_outside_the_plausible_range_are_refused_in_either_form(client, moment):
    for inertia in ([moment] * 3, [[moment, 0, 0], [0, moment, 0], [0, 0, moment]]):
        fields = _fields(client.post("/api/scenarios/validate", json={"vehicle": {"inertia_kgm2": inertia}}))
        assert any(f.startswith("vehicle.inertia_kgm2") for f in fields), (inertia, fields)


def test_the_ranges_and_their_reasons_are_in_the_openapi_document(client):
    schemas = client.get("/openapi.json").json()["components"]["schemas"]
    mass = next(m for m in schemas["VehicleSpec"]["properties"]["mass_kg"]["anyOf"] if m.get("type") == "number")
    assert mass["minimum"] == 1e-4 and mass["maximum"] == 1e4
    assert "Plausible range" in schemas["VehicleSpec"]["properties"]["mass_kg"]["description"]
    force = schemas["DisturbanceSettings"]["properties"]["force_n"]
    assert all(item["minimum"] == -1e5 and item["maximum"] == 1e5 for item in force["prefixItems"])
    assert "Plausible range" in force["description"]
    assert schemas["SatelliteSpec"]["properties"]["mass_kg"]["minimum"] == 1e-3


def test_rotor_speed_min_above_the_maximum_says_which_is_which(client):
    fields = _fields(client.post("/api/scenarios/validate", json={"vehicle": {"rotor_speed_min_rad_s": 300}}))
    message = fields["vehicle.rotor_speed_min_rad_s"]
    assert "rotor_speed_max_rad_s (278) must exceed rotor_speed_min_rad_s (300)" in message


# --- /api/compare ---------------------------------------------------------------------------------------
def test_compare_refuses_what_would_not_fit_in_memory(tmp_path):
    app = create_app(Settings(data_dir=tmp_path, live_view=False, max_memory_mb=256))
    body = {"scenario": {"duration_s": 200, "physics_rate_hz": 8000}, "controllers": ["pd"] * 16, "max_points": 100_000}
    with TestClient(app) as c:
        fields = _fields(c.post("/api/compare", json=body))
    assert "QUADSAT_MAX_MEMORY_MB" in fields["scenario.duration_s"]
    # The estimate counts the answer's series: more points, more controllers, more memory.
    from server.routers.compare import compare_memory_bytes

    scenario = Scenario(duration_s=10)
    assert compare_memory_bytes(scenario, 2, 10_000) > compare_memory_bytes(scenario, 2, 100)
    assert compare_memory_bytes(scenario, 4, 1000) > compare_memory_bytes(scenario, 2, 1000)


def test_compare_names_the_controller_at_fault(client):
    body = {"scenario": {"duration_s": 0.1}, "controllers": ["lqr", {"type": "fuzzy", "zeta_max": {"P": 1e9}}]}
    fields = _fields(client.post("/api/compare", json=body))
    assert list(fields) == ["controllers[1].zeta_max.P"], fields


# --- protocol -------------------------------------------------------------------------------------------
def test_options_without_the_token_is_refused_before_its_body_is_read(token_client):
    for content in (b"x" * 5_000_000, b'{"a": NaN}'):
        response = token_client.request("OPTIONS", "/api/runs", content=content,
                                        headers={"Content-Type": "application/json"})
        assert response.status_code == 401, response.text
    authorised = token_client.request("OPTIONS", "/api/runs", headers={"Authorization": f"Bearer {TOKEN}"})
    assert authorised.status_code == 405  # no OPTIONS route; with the token the API answers as for any method


def test_integers_take_json_integers_only(client):
    assert client.post("/api/scenarios/validate", json={"seed": 6380.0}).json()["scenario"]["seed"] == 6380
    for value in (True, "5", 1.5):
        assert "seed" in _fields(client.post("/api/scenarios/validate", json={"seed": value}))


def test_an_unknown_query_parameter_is_refused_naming_it(client):
    fields = _fields(client.get("/api/runs?limt=5"))
    assert list(fields) == ["query.limt"] and "limit" in fields["query.limt"]
    assert client.get("/api/runs?limit=5").status_code == 200


def test_two_host_headers_get_400(client):
    for hosts in (("localhost", "evil.example"), ("localhost", "localhost")):
        response = client.get("/api/health", headers=[("host", hosts[0]), ("host", hosts[1])])
        assert response.status_code == 400, response.text
    assert client.get("/api/health", headers={"host": "localhost"}).status_code == 200


def test_openapi_declares_bearer_security_only_with_a_token(client, token_client):
    plain = client.get("/openapi.json").json()
    assert "securitySchemes" not in plain.get("components", {})
    assert not [op for path in plain["paths"].values() for op in path.values() if "security" in op]
    secured = token_client.get("/openapi.json", headers={"Authorization": f"Bearer {TOKEN}"}).json()
    assert secured["paths"]["/api/runs"]["post"]["security"]
    assert "/api/health" not in [p for p, item in secured["paths"].items() if any("security" in op for op in item.values())]


def test_openapi_says_what_the_server_enforces(client):
    schemas = client.get("/openapi.json").json()["components"]["schemas"]
    duration = schemas["Scenario"]["properties"]["duration_s"]
    assert duration["default"] <= duration["maximum"] == 5.0
    one_of = schemas["BatchSpec"]["oneOf"]
    assert sorted(tuple(branch["required"]) for branch in one_of) == [("monte_carlo",), ("sweep",)]
    for name in ("LqrSettings", "CascadedPDSettings", "HoverReference", "CircleReference"):
        assert "type" in schemas[name]["required"] and "default" not in schemas[name]["properties"]["type"], name


def test_a_scenario_without_duration_flies_the_published_default(client):
    published = client.get("/openapi.json").json()["components"]["schemas"]["Scenario"]["properties"]["duration_s"]
    answer = client.post("/api/scenarios/validate", json={})
    assert answer.status_code == 200, answer.text
    assert answer.json()["scenario"]["duration_s"] == published["default"] == 5.0


def test_mapping_previews_do_not_wait_behind_single_runs(client):
    state = client.app.state.quadsat
    with state.run_slots:  # a single run holds the simulator
        state.run_slots.wait_s, wait = 0.01, state.run_slots.wait_s
        try:
            response = client.post("/api/mapping", json={})
        finally:
            state.run_slots.wait_s = wait
    assert response.status_code == 200, response.text


# --- command line ---------------------------------------------------------------------------------------
def quadsat(*args):
    return subprocess.run([sys.executable, "-m", "server.cli", *args], capture_output=True, text=True, cwd=ROOT,
                          timeout=300)


def test_a_scenario_file_that_is_not_utf8_exits_2_with_a_message(tmp_path):
    path = tmp_path / "latin1.json"
    path.write_bytes('{"name": "caf\u00e9"}'.encode("latin-1"))
    for command in ("simulate", "batch"):
        proc = quadsat(command, str(path))
        assert proc.returncode == 2, proc.stderr
        assert "not UTF-8" in proc.stderr and "Traceback" not in proc.stderr


def test_quadsat_batch_refuses_an_impossible_draw_before_flying_any_member(tmp_path):
    spec = {"scenario": {"duration_s": 0.5, "controller": {"type": "pd"}},
            "monte_carlo": {"runs": 40, "seed": 3,
                            "mass_scale": {"distribution": "uniform", "low": 1.0, "high": 2.0}}}
    path = tmp_path / "spec.json"
    path.write_text(json.dumps(spec))
    proc = quadsat("batch", str(path))
    assert proc.returncode == 2, proc.stderr
    assert "monte_carlo.mass_scale" in proc.stderr and "member" in proc.stderr
    assert "members," not in proc.stderr  # no progress line: nothing was flown
    assert proc.stdout == ""


# --- the batch path ------------------------------------------------------------------------------------
def test_chunks_look_at_their_cancel_signal_by_work_not_by_simulated_second():
    from server.executor import CANCEL_CHECK_S, CANCEL_CHECK_WALL_S, SLOW_VEHICLE_STEPS_PER_S, cancel_check_s

    # A pool chunk of a 10 s Monte Carlo at 1 kHz (125 members) runs in one go: no split, no record copies.
    assert cancel_check_s(1000.0, 125) > 10.0
    # Four members at 8 kHz for 600 s (tests/test_api_batch_faults.py's progress test) still look often.
    assert 600.0 / cancel_check_s(8000.0, 4) > 10
    # Never more often than every simulated second; the work between two looks is the same at any size.
    assert cancel_check_s(20_000.0, 10_000) == CANCEL_CHECK_S
    for members in (1, 7, 125):
        look = cancel_check_s(1000.0, members)
        assert look == max(CANCEL_CHECK_S, CANCEL_CHECK_WALL_S * SLOW_VEHICLE_STEPS_PER_S / (1000.0 * members))
