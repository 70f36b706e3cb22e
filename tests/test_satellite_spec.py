"""Satellite and lab specifications: presets, named errors, attitude conventions."""
import math

import numpy as np
import pytest
from pydantic import ValidationError

from server.validation import error_list
from sim_core import quaternion
from sim_core.satellite.presets import SATELLITE_PRESETS
from sim_core.satellite.specification import LabSpec, SatelliteSpec
from sim_core.satellite.request import MappingRequest
from sim_core.satellite.specification import LAB_MAX_DURATION_S
from sim_core.scenario import MAX_DURATION_S


def fields_of(exc: ValidationError) -> dict[str, str]:
    return {e["field"]: e["message"] for e in error_list(exc)}


@pytest.mark.parametrize("name", sorted(SATELLITE_PRESETS))
def test_every_preset_is_a_valid_rigid_body(name):
    spec = SatelliteSpec(preset=name)
    eig = np.sort(np.linalg.eigvalsh(spec.inertia))
    assert eig[0] > 0 and eig[0] + eig[1] >= eig[2]
    assert spec.mass_kg == SATELLITE_PRESETS[name]["mass_kg"]
    assert all(t > 0 for t in spec.thrust_max_n) and all(t > 0 for t in spec.torque_max_nm)


def test_presets_are_ordered_by_size():
    masses = [SatelliteSpec(preset=p).mass_kg for p in ("cubesat_1u", "cubesat_3u", "cubesat_6u", "smallsat_100kg")]
    assert masses == sorted(masses) and masses[-1] == 100.0


def test_given_fields_override_the_preset():
    spec = SatelliteSpec(preset="cubesat_1u", mass_kg=2.0, thrust_max_n=0.02)
    assert spec.mass_kg == 2.0
    assert spec.thrust_max_n == (0.02, 0.02, 0.02)
    assert spec.altitude_km == SATELLITE_PRESETS["cubesat_1u"]["altitude_km"]


def test_without_a_preset_every_physical_field_is_required():
    with pytest.raises(ValidationError) as err:
        SatelliteSpec(preset=None, mass_kg=5.0)
    assert {"inertia_kgm2", "thrust_max_n", "torque_max_nm", "altitude_km"} <= set(fields_of(err.value))


def test_unknown_preset_is_named():
    with pytest.raises(ValidationError) as err:
        SatelliteSpec(preset="cubesat_27u")
    assert "preset" in str(err.value) and "cubesat_3u" in str(err.value)


def test_altitude_below_100_km_is_refused_by_name():
    with pytest.raises(ValidationError) as err:
        SatelliteSpec(altitude_km=80.0)
    assert "altitude_km" in fields_of(err.value)
    assert "100 km" in fields_of(err.value)["altitude_km"]


@pytest.mark.parametrize("inertia, words", [
    ([1.0, 1.0, 3.0], "triangle inequality"),
    ([[1.0, 0.2, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], "symmetric"),
    ([1.0, -1.0, 1.0], "positive definite"),
    ([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, float("nan")]], "finite"),
])
def test_impossible_inertia_is_refused_by_name(inertia, words):
    with pytest.raises(ValidationError) as err:
        SatelliteSpec(inertia_kgm2=inertia)
    messages = [m for f, m in fields_of(err.value).items() if f.startswith("inertia_kgm2")]
    assert any(words in m for m in messages), messages


def test_negative_thrust_limit_is_refused():
    with pytest.raises(ValidationError) as err:
        SatelliteSpec(thrust_max_n=[0.01, -0.01, 0.01])
    assert "thrust_max_n[1]" in fields_of(err.value)  # the component out of its range


def test_maneuver_parameters_are_validated():
    # A single satellite may not hold the target's own position (a formation's target may: the
    # refusal lives in the request and the reference, tests/test_formation.py).
    with pytest.raises(ValidationError) as err:
        MappingRequest(satellite={"maneuver": {"type": "station_keeping", "offset_m": [0, 0, 0]}})
    assert "non-zero" in str(err.value)
    assert "satellite.maneuver.offset_m" in fields_of(err.value)
    with pytest.raises(ValidationError):
        SatelliteSpec(maneuver={"type": "v_bar_approach", "start_along_track_m": 5, "end_along_track_m": 5})
    with pytest.raises(ValidationError) as err:
        SatelliteSpec(maneuver={"type": "spiral"})
    assert "maneuver" in str(err.value)


def test_level_attitude_points_body_z_radially_and_body_x_along_track():
    r = SatelliteSpec().rotation_body_to_lvlh()
    np.testing.assert_allclose(r @ [1, 0, 0], [0, 1, 0], atol=1e-15)  # body x -> along-track
    np.testing.assert_allclose(r @ [0, 0, 1], [1, 0, 0], atol=1e-15)  # body z -> radial


def test_quaternion_and_angles_describe_the_same_attitude():
    by_angles = SatelliteSpec(attitude={"yaw_deg": 25.0, "pitch_deg": -10.0, "roll_deg": 5.0})
    q = quaternion.from_rotation_matrix(by_angles.rotation_body_to_lvlh())
    by_quaternion = SatelliteSpec(attitude={"quaternion": (-2 * q).tolist()})  # any scale and sign
    np.testing.assert_allclose(by_quaternion.rotation_body_to_lvlh(), by_angles.rotation_body_to_lvlh(), atol=1e-12)


def test_attitude_takes_one_form_only():
    with pytest.raises(ValidationError) as err:
        SatelliteSpec(attitude={"quaternion": [1, 0, 0, 0], "yaw_deg": 10})
    assert "not both" in str(err.value)


def test_duration_defaults_to_one_orbit():
    spec = SatelliteSpec(altitude_km=700.0)
    assert spec.maneuver_duration_s == pytest.approx(2 * math.pi / spec.mean_motion_rad_s)
    assert SatelliteSpec(duration_s=1234.0).maneuver_duration_s == 1234.0


def test_lab_spec_validation():
    assert LabSpec().centre.tolist() == [0.0, 0.0, 1.65]
    with pytest.raises(ValidationError) as err:
        LabSpec(hover_centre_m=(0.0, 0.0, 5.0))
    assert "inside the flight volume" in str(err.value)
    with pytest.raises(ValidationError):
        LabSpec(volume_min_m=(0, 0, 0), volume_max_m=(1, -1, 1))
    with pytest.raises(ValidationError) as err:
        LabSpec(lab_axes=("along_track", "radial", "cross_track"))  # left-handed
    assert "right-handed" in str(err.value)
    lab = LabSpec(lab_axes=("cross_track", "-along_track", "radial"))
    np.testing.assert_allclose(lab.lab_from_lvlh @ [0, 1, 0], [0, -1, 0])
    assert LAB_MAX_DURATION_S == MAX_DURATION_S
    with pytest.raises(ValidationError):
        LabSpec(flight_time_budget_s=MAX_DURATION_S + 1)


def test_mapping_request_takes_a_vehicle_preset_name():
    req = MappingRequest.model_validate({"vehicle": "crazyflie"})
    assert req.quadrotor().name == "crazyflie"
    with pytest.raises(ValidationError) as err:
        MappingRequest.model_validate({"vehicle": "jumbo"})
    assert any(f.startswith("vehicle") for f in fields_of(err.value))


def test_specs_round_trip_through_json():
    req = MappingRequest.model_validate({"satellite": {"preset": "cubesat_6u", "maneuver": {"type": "r_bar_approach"}},
                                         "lab": {"time_scale": 0.01}})
    again = MappingRequest.model_validate_json(req.model_dump_json())
    assert again == req


@pytest.mark.parametrize("data", [
    {"inertia_kgm2": [[0, 0, 0], [0, 0, 0], [0, 0, {}]]},
    {"preset": ["cubesat_3u"]},
    {"thrust_max_n": {"x": 1}},
])
def test_malformed_input_is_a_validation_error(data):
    # Found by fuzzing the API (schemathesis): these once escaped as TypeError, i.e. a 500.
    with pytest.raises(ValidationError):
        SatelliteSpec.model_validate(data)
