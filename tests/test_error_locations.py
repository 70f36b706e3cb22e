"""Every error names the field the user wrote, as data, and every error is reported, not the first.

The same inputs go through the CLI (exit 2, one ``field: message`` line per error) and through the
HTTP API (422, ``{"field", "message"}`` per error): both read their locations from
:mod:`sim_core.errors`.
"""
from __future__ import annotations

import json
import pickle

import pytest
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings as hyp_settings, strategies as st
from pydantic import ValidationError

from server.app import create_app
from server.cli import main
from server.settings import Settings
from server.validation import error_list
from sim_core.compare import resolve_controllers
from sim_core.errors import ParameterError, ParameterErrors, as_location, field_path
from sim_core.scenario import Scenario
from sim_core.simulate import build_controller
from sim_core.uncertainty import BatchSpec, expand

# (scenario body, the fields its errors name — all of them, nothing else)
CASES = [
    # the thrust-to-weight rule names the field that was changed, not a derived quantity
    ({"vehicle": {"rotor_speed_max_rad_s": 10}}, ["vehicle.rotor_speed_max_rad_s"]),
    ({"vehicle": {"mass_kg": 5.0}}, ["vehicle.mass_kg"]),
    # a plain union (3 values or a 3x3 matrix) is one error at the field, without pydantic's member types
    ({"vehicle": {"inertia_kgm2": [0.01, 0.01]}}, ["vehicle.inertia_kgm2"]),
    ({"plant": {"inertia_scale": "large"}}, ["plant.inertia_scale"]),
    # a discriminated union's tag is dropped even where a field has the tag's name
    ({"reference": {"type": "waypoints", "waypoints": [[0, 0, 1], [1, 0, 1]]}}, ["reference.waypoints"]),
    ({"controller": {"type": "pd", "tilt_max_deg": 95}}, ["controller.tilt_max_deg"]),
    # model-level checks put their field into the path
    ({"control_rate_hz": 300}, ["control_rate_hz"]),
    ({"reference": {"type": "satellite", "lab": {"volume_max_m": [-5, 2, 3]}}}, ["reference.lab.volume_max_m"]),
    # several errors at once: every one
    ({"vehicle": {"mass_kg": -1, "inertia_kgm2": [1, 2]}, "duration_s": 0, "seed": -1},
     ["duration_s", "seed", "vehicle.inertia_kgm2", "vehicle.mass_kg"]),
]


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    settings = Settings(data_dir=tmp_path_factory.mktemp("locations"), live_view=False, workers=1)
    with TestClient(create_app(settings), raise_server_exceptions=False) as c:
        yield c


def cli_fields(tmp_path, capsys, body) -> list[str]:
    path = tmp_path / "scenario.json"
    path.write_text(json.dumps(body))
    assert main(["simulate", str(path)]) == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert lines[0] == "invalid input:", err
    return sorted(line.split(": ", 1)[0] for line in lines[1:])


@pytest.mark.parametrize("body, fields", CASES, ids=[json.dumps(c[0])[:60] for c in CASES])
def test_cli_names_every_field(tmp_path, capsys, body, fields):
    assert cli_fields(tmp_path, capsys, body) == fields


@pytest.mark.parametrize("body, fields", CASES, ids=[json.dumps(c[0])[:60] for c in CASES])
def test_api_names_every_field(client, body, fields):
    response = client.post("/api/runs", json=body)
    assert response.status_code == 422, response.text
    errors = response.json()["errors"]
    assert sorted(e["field"] for e in errors) == fields
    assert all(e["message"] for e in errors)


def test_union_message_says_what_each_form_needed(client):
    (error,) = client.post("/api/runs", json={"vehicle": {"inertia_kgm2": [0.01, 0.01]}}).json()["errors"]
    assert error["field"] == "vehicle.inertia_kgm2"
    assert "[2] Field required" in error["message"] and "none of its accepted forms" in error["message"]


def test_controller_design_errors_keep_their_field(tmp_path, capsys):
    body = {"controller": {"type": "lqr", "zeta_max": {"bogus": 1.0}}, "duration_s": 0.1}
    assert cli_fields(tmp_path, capsys, body) == ["controller.zeta_max.bogus"]
    with pytest.raises(ParameterError) as info:
        build_controller(Scenario.model_validate({"controller": {"type": "pd", "position_kp_1_s2": [-1, 1, 1]}}))
    assert info.value.location == ("controller", "position_kp_1_s2")


def test_compare_reports_every_settings_error():
    with pytest.raises(ParameterErrors) as info:
        resolve_controllers(["pd", {"type": "lqr", "tilt_max_deg": 95, "bogus": 1}])
    assert sorted(e["loc"] for e in info.value.errors) == [("controllers", 1, "bogus"), ("controllers", 1, "tilt_max_deg")]


def test_sweep_reports_every_error_of_a_member():
    spec = BatchSpec.model_validate({"scenario": {"duration_s": 0.1},
                                     "sweep": {"parameter": "vehicle", "values": [{}, {"mass_kg": -1, "arm_length_m": -1}]}})
    with pytest.raises(ParameterErrors) as info:
        expand(spec)
    assert {e["loc"] for e in info.value.errors} == {("sweep", "values", 1)}
    assert sorted(e["msg"].split(":")[0] for e in info.value.errors) == ["vehicle.arm_length_m", "vehicle.mass_kg"]


def test_api_batch_reports_every_error_of_a_sweep_member(client):
    spec = {"scenario": {"duration_s": 0.1},
            "sweep": {"parameter": "vehicle", "values": [{}, {"mass_kg": -1, "arm_length_m": -1}]}}
    response = client.post("/api/batches", json=spec)
    assert response.status_code == 422, response.text
    errors = response.json()["errors"]
    assert [e["field"] for e in errors] == ["sweep.values[1]", "sweep.values[1]"]
    assert sorted(e["message"].split(":")[0] for e in errors) == ["vehicle.arm_length_m", "vehicle.mass_kg"]


def test_impossible_plant_names_the_scale_that_made_it():
    with pytest.raises(ParameterError) as info:
        Scenario(plant={"mass_scale": 2.0}).plant_vehicle
    assert info.value.location == ("plant", "mass_scale") and "thrust-to-weight" in info.value.message
    spec = BatchSpec.model_validate({"scenario": {"duration_s": 0.1},
                                     "monte_carlo": {"runs": 2, "mass_scale": {"distribution": "uniform", "low": 2.5, "high": 3.0}}})
    with pytest.raises(ParameterError) as info:
        expand(spec)
    assert info.value.location == ("monte_carlo", "mass_scale") and info.value.message.startswith("member 0:")


@pytest.mark.parametrize("location, path", [
    ("vehicle.mass_kg", ("vehicle", "mass_kg")),
    (("controllers", 0, "type"), ("controllers", 0, "type")),
    ("controllers[0].type", ("controllers", 0, "type")),
    ("disturbances.force_n[1]", ("disturbances", "force_n", 1)),
])
def test_parameter_error_location_forms(location, path):
    e = ParameterError(location, "is wrong")
    assert e.location == path
    assert e.field == field_path(path) and as_location(e.field) == path
    assert str(e) == f"{e.field}: is wrong" and e.reason == e.message == "is wrong"
    assert e.within("batch").location == ("batch", *path)


def test_parameter_errors_survive_pickling():
    one = pickle.loads(pickle.dumps(ParameterError(("vehicle", "mass_kg"), "must be positive", depends_on=("mass_kg",))))
    assert (one.location, one.message, one.depends_on) == (("vehicle", "mass_kg"), "must be positive", ("mass_kg",))
    many = pickle.loads(pickle.dumps(ParameterErrors([ParameterError("a", "x"), ParameterError(("b", 2), "y")])))
    assert many.errors == [{"loc": ("a",), "msg": "x"}, {"loc": ("b", 2), "msg": "y"}]
    assert many.field == "a" and str(many) == "a: x\nb[2]: y"


# --- any invalid document: every location is a path into it ---------------------------------------
def _defaults(types) -> list[dict]:
    out = []
    for cls in types:
        try:
            out.append(cls().model_dump(mode="json"))
        except Exception:  # a type without defaults for every field
            continue
    return out


def _leaf_paths(node, prefix=()):
    if isinstance(node, dict):
        for key, value in node.items():
            yield from _leaf_paths(value, prefix + (key,))
    elif isinstance(node, list):
        for i, value in enumerate(node):
            yield from _leaf_paths(value, prefix + (i,))
    yield prefix


def _replace(document, path, value):
    if not path:
        return value
    node = document
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return document


JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers(-10**6, 10**6) | st.floats(-1e6, 1e6, allow_nan=False) | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=3), max_leaves=6)


@st.composite
def invalid_documents(draw):
    from sim_core.controllers import CONTROLLER_TYPES
    from sim_core.trajectories import REFERENCE_TYPES

    document = Scenario().model_dump(mode="json")
    document["controller"] = draw(st.sampled_from(_defaults(CONTROLLER_TYPES)))
    document["reference"] = draw(st.sampled_from(_defaults(REFERENCE_TYPES)))
    for _ in range(draw(st.integers(1, 3))):
        paths = [p for p in _leaf_paths(document) if p]
        document = _replace(document, draw(st.sampled_from(paths)), draw(JSON_VALUES))
    return document


@hyp_settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(invalid_documents())
def test_every_location_is_a_path_into_the_submitted_document(document):
    try:
        Scenario.model_validate(document)
    except ValidationError as exc:
        errors = error_list(exc, document)
    except ParameterError as exc:  # an impossible vehicle found outside validation
        errors = error_list(exc, document)
    else:
        return
    assert errors
    for error in errors:
        location = as_location(error["field"]) if error["field"] != "(body)" else ()
        node = document
        for key in location[:-1]:  # every step but the last exists (the last may be a missing field)
            assert isinstance(node, (dict, list)), (error, document)
            node = node[key]
        assert "tuple[" not in error["field"] and "function-" not in error["field"], error
