"""``POST /api/scenarios/validate`` through HTTP: the same 422 error list as ``POST /api/runs`` for
an invalid scenario, the completed scenario for a valid one (a satellite emulation completed from
its mapping exactly as :func:`sim_core.satellite.emulation.emulation_scenario` builds it), and
nothing simulated or stored."""
from __future__ import annotations

import copy
import re

import pytest
from fastapi.testclient import TestClient

from server.app import create_app
from server.settings import Settings
from sim_core.satellite.emulation import emulation_scenario
from sim_core.satellite.mapping import map_satellite
from sim_core.satellite.request import MappingRequest
from sim_core.scenario import Scenario
from sim_core.uncertainty import BatchSpec, expand

ROUTE = "/api/scenarios/validate"
SATELLITE = {"preset": "cubesat_3u", "name": "3U", "mass_kg": 4.0,
             "inertia_kgm2": [[0.0333, 0, 0], [0, 0.0333, 0], [0, 0, 0.0067]],
             "thrust_max_n": [0.02, 0.02, 0.02], "torque_max_nm": [0.001, 0.001, 0.001], "altitude_km": 500,
             "maneuver": {"type": "circumnavigation", "radial_amplitude_m": 50}}
LAB = {"flight_time_budget_s": 30, "emulation_tilt_limit_deg": 10}
EMULATION = {"vehicle": {"preset": "os4"}, "controller": {"type": "lqr"},
             "reference": {"type": "satellite", "satellite": SATELLITE, "lab": LAB}}
HOVER = {"controller": {"type": "pd"}, "reference": {"type": "hover", "position_m": [0, 0, 1]}, "duration_s": 2.0}


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    data = tmp_path_factory.mktemp("validate")
    settings = Settings(data_dir=data, live_view=False, workers=1, web_dir=data, max_duration_s=120)
    with TestClient(create_app(settings)) as c:
        yield c


def errors_of(response) -> dict[str, str]:
    assert response.status_code == 422, response.text
    body = response.json()
    assert body["detail"] == "invalid request"
    return {e["field"]: e["message"] for e in body["errors"]}


def plain(field: str) -> str:
    """The path without the satellite reference's union tag (``reference.satellite.lab.x``:
    the tag equals a key next to it, so the error list may keep it; the page reads both)."""
    return re.sub(r"^reference\.satellite\.(?=(satellite|lab)\b)", "reference.", field)


def test_route_is_in_the_openapi_document(client):
    post = client.get("/openapi.json").json()["paths"][ROUTE]["post"]
    assert post["requestBody"]["content"]["application/json"]["schema"]["$ref"].endswith("/Scenario")
    assert "422" in post["responses"] and "200" in post["responses"]


@pytest.mark.parametrize("change, field", [
    (lambda d: d["reference"]["satellite"].update(mass_kg=-5), "reference.satellite.mass_kg"),
    (lambda d: d["reference"]["satellite"]["inertia_kgm2"][2].__setitem__(2, 0.5), "reference.satellite.inertia_kgm2"),
    (lambda d: d["reference"]["lab"].update(volume_min_m=[3, 0, 0], volume_max_m=[1, 1, 1]), "reference.lab.volume_max_m"),
    (lambda d: d.update(control_rate_hz=300), "control_rate_hz"),
    (lambda d: d["controller"].update(tilt_max_deg="steep"), "controller.tilt_max_deg"),
    (lambda d: d["reference"]["satellite"].update(altitude_km=50), "reference.satellite.altitude_km"),
])
def test_invalid_scenarios_get_the_same_errors_as_a_run(client, change, field):
    body = copy.deepcopy(EMULATION)
    change(body)
    validated = errors_of(client.post(ROUTE, json=body))
    assert any(plain(f) == field or plain(f).startswith(field + "[") for f in validated), validated
    # The very same list the run route answers (nothing the page shows can differ from a run's).
    ran = client.post("/api/runs", json=body)
    assert errors_of(ran) == validated


def test_every_error_is_reported_not_only_the_first(client):
    body = copy.deepcopy(EMULATION)
    body["reference"]["satellite"]["mass_kg"] = 0
    body["reference"]["lab"]["flight_time_budget_s"] = -1
    body["seed"] = -3
    fields = {plain(f) for f in errors_of(client.post(ROUTE, json=body))}
    assert {"reference.satellite.mass_kg", "reference.lab.flight_time_budget_s", "seed"} <= fields


def test_server_duration_limit_applies(client):
    body = copy.deepcopy(EMULATION)
    body["reference"]["lab"]["flight_time_budget_s"] = 600  # the lab flight exceeds max_duration_s = 120
    errors = errors_of(client.post(ROUTE, json=body))
    assert "120" in errors["duration_s"]


def test_emulation_is_completed_from_its_mapping(client):
    response = client.post(ROUTE, json=EMULATION)
    assert response.status_code == 200, response.text
    completed = response.json()["scenario"]
    expected = emulation_scenario(MappingRequest(satellite=SATELLITE, lab=LAB, vehicle="os4"),
                                  controller={"type": "lqr"}).model_dump(mode="json")
    assert completed == expected
    mapping = map_satellite(MappingRequest(satellite=SATELLITE, lab=LAB, vehicle="os4")).model_dump()
    assert completed["duration_s"] == pytest.approx(mapping["lab"]["duration_s"])
    assert completed["initial_state"]["position_m"] == pytest.approx(mapping["trajectory"]["position_m"][0])
    assert completed["controller"]["tilt_max_deg"] == LAB["emulation_tilt_limit_deg"]
    # What the page gets back is what a run flies: POST it and the stored scenario is the same.
    run = client.post("/api/runs", json=completed)
    assert run.status_code == 201, run.text
    assert client.get(f"/api/runs/{run.json()['id']}").json()["scenario"] == completed


def test_given_fields_are_kept(client):
    body = copy.deepcopy(EMULATION)
    body.update(duration_s=7.5, name="mine", seed=9, plant={"mass_scale": 1.2},
                initial_state={"position_m": [0.1, 0.2, 1.0]})
    completed = client.post(ROUTE, json=body).json()["scenario"]
    assert completed["duration_s"] == 7.5 and completed["name"] == "mine" and completed["seed"] == 9
    assert completed["plant"]["mass_scale"] == 1.2
    assert completed["initial_state"]["position_m"] == [0.1, 0.2, 1.0]
    assert completed["initial_state"]["rotor_speeds_rad_s"] is None


def test_other_scenarios_come_back_with_their_defaults(client):
    before = client.get("/api/runs").json()["total"]
    completed = client.post(ROUTE, json=HOVER).json()["scenario"]
    assert completed == Scenario.model_validate(HOVER).model_dump(mode="json")
    assert completed["physics_rate_hz"] == 1000.0 and completed["controller"]["tilt_max_deg"] == 30.0
    assert client.get("/api/runs").json()["total"] == before  # nothing stored



def test_expand_answers_the_plants_each_member_flies(client):
    spec = {"scenario": HOVER, "monte_carlo": {"runs": 30, "seed": 4,
                                               "mass_scale": {"mean": 1, "std": 0.2, "low": 0.7, "high": 1.3},
                                               "drag_coefficient_scale": {"distribution": "uniform", "low": 0.9, "high": 1.1}}}
    page = client.post("/api/scenarios/expand?offset=10&limit=15", json=spec)
    assert page.status_code == 200, page.text
    body = page.json()
    assert body["total"] == 30 and body["offset"] == 10
    expected = expand(BatchSpec.model_validate(spec), 10, 25)
    assert [m["index"] for m in body["members"]] == list(range(10, 25))
    assert [m["plant"] for m in body["members"]] == [e.plant.model_dump(mode="json") for e in expected]
    masses = [m["plant"]["mass_scale"] for m in body["members"]]
    assert len(set(masses)) == 15 and all(0.7 <= v <= 1.3 for v in masses)
    assert all(m["scenario"] is None for m in body["members"])
    # With ?scenarios=true each member comes whole: what that member flew, ready to fly again.
    full = client.post("/api/scenarios/expand?offset=3&limit=2&scenarios=true", json=spec).json()["members"]
    assert [m["scenario"] for m in full] == [e.model_dump(mode="json") for e in expand(BatchSpec.model_validate(spec), 3, 5)]
    # Past the end: an empty page, not an error; a bad spec: the usual 422.
    assert client.post("/api/scenarios/expand?offset=30", json=spec).json()["members"] == []
    bad = copy.deepcopy(spec)
    bad["monte_carlo"]["runs"] = 0
    assert "monte_carlo.runs" in errors_of(client.post("/api/scenarios/expand", json=bad))


def test_satellite_gnc_and_perturbation_survive_completion(client):
    body = copy.deepcopy(EMULATION)
    body["reference"]["satellite_controller"] = {"feedback": False, "attitude_control": False}
    body["reference"]["perturbation"] = {"mass_scale": 1.3, "thrust_misalignment_deg": [2.0, 0.0, 0.0]}
    body["reference"]["lab"] = {**LAB, "emulation_mode": "replay"}
    answer = client.post(ROUTE, json=body)
    assert answer.status_code == 200, answer.text
    reference = answer.json()["scenario"]["reference"]
    assert reference["satellite_controller"]["feedback"] is False
    assert reference["satellite_controller"]["attitude_control"] is False
    assert reference["perturbation"]["mass_scale"] == 1.3
    assert reference["perturbation"]["thrust_misalignment_deg"] == [2.0, 0.0, 0.0]
    assert reference["lab"]["emulation_mode"] == "replay"
