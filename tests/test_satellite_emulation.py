"""Emulation runs: the satellite reference, emulation_scenario, map-back, examples and ``quadsat map``."""
import json
import math
from pathlib import Path

import numpy as np
import pytest

from server.cli import main
from sim_core.errors import ParameterError
from sim_core.satellite.emulation import attitude_for_acceleration, emulation_scenario, map_back
from sim_core.satellite.mapping import map_satellite, similarity_map
from sim_core.satellite.request import MappingRequest
from sim_core.scenario import load_scenario
from sim_core.simulate import simulate
from sim_core.trajectories.satellite import SatelliteReference
from sim_core.vehicle import IDEAL_OVERRIDES

VERDICT_EXAMPLES = {"v_bar_approach_6u_weak_thrusters": "infeasible", "circumnavigation_3u_rushed": "degraded"}
"""Examples that show an emulation going wrong, with the verdict each must get (the others are faithful)."""
ALL_EXAMPLES = sorted(p for p in (Path(__file__).resolve().parents[1] / "examples" / "satellite").glob("*.json")
                      if "satellites" not in json.loads(p.read_text()))  # formations: tests/test_formation.py
EXAMPLES = [p for p in ALL_EXAMPLES if p.stem not in VERDICT_EXAMPLES]
MANEUVER_KINDS = {"circumnavigation", "v_bar_approach", "r_bar_approach", "station_keeping", "cross_track_oscillation"}


def load(path: Path) -> MappingRequest:
    return MappingRequest.model_validate(json.loads(path.read_text()))


def ideal(path: Path) -> dict:
    """The example with the ideal lab vehicle (no aerodynamics, instant motors; issue 24): the stated
    map-back bounds are for a vehicle that delivers what it is asked."""
    data = json.loads(path.read_text())
    preset = data.get("vehicle", "os4")
    data["vehicle"] = {"preset": preset if isinstance(preset, str) else preset["preset"], **IDEAL_OVERRIDES}
    return data


def test_examples_cover_every_maneuver_and_preset():
    requests = [load(p) for p in EXAMPLES]
    assert {r.satellite.maneuver.type for r in requests} == MANEUVER_KINDS
    assert {r.satellite.preset for r in requests} == {"cubesat_1u", "cubesat_3u", "cubesat_6u", "smallsat_100kg"}
    assert all(map_satellite(r).feasible for r in requests)
    assert {p.stem for p in ALL_EXAMPLES} >= set(VERDICT_EXAMPLES)


@pytest.mark.parametrize("stem", sorted(VERDICT_EXAMPLES))
def test_verdict_examples_get_their_verdict_in_the_loop(stem):
    path = next(p for p in ALL_EXAMPLES if p.stem == stem)
    request = load(path)
    assert not map_satellite(request, samples=2).feasible
    run = simulate(emulation_scenario(request, controller="integral_lqr"), record_every=10)
    assert run.metrics["emulation"]["verdict"] == VERDICT_EXAMPLES[stem]


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.stem)
def test_emulation_of_each_example_maps_back_within_the_stated_error(path):
    """PD with acceleration feed-forward, nominal plant, 1 kHz physics.

    Stated bound: max map-back error ≤ 0.1 % of the maneuver size (RMS ≤ 0.05 %), attitude within
    1° of the held attitude and the held yaw to 0.01°. Measured: circumnavigation 0.027 %,
    cross-track 0.026 %, V-bar 0.012 %, R-bar 0.0002 %, station keeping 0 (max); without the
    feed-forward the same flights are off by 0.19–0.87 %. On the ideal OS4; with the preset's rotor
    drag and motor lag (issue 24) the PD's feed-forward knows neither and the same flights are off by
    up to a few tenths of a percent.
    """
    request = MappingRequest.model_validate(ideal(path))
    run = simulate(emulation_scenario(request, controller="pd"))
    report = run.metrics["emulation"]
    assert report["complete"] and not run.metrics["diverged"]
    assert report["max_error_percent"] <= 0.1
    assert report["rms_error_percent"] <= 0.05
    assert report["max_error_m"] == pytest.approx(report["max_error_percent"] / 100 * report["maneuver_size_m"])
    att = report["attitude"]
    assert att["max_deviation_deg"] <= 1.0 <= request.lab.emulation_tilt_limit_deg
    assert att["max_yaw_error_deg"] <= 0.01
    assert att["held_yaw_deg"] == pytest.approx(request.satellite.attitude.yaw_deg)
    assert report["tilt_limit_applied"] and report["mapping_feasible"]
    assert report["orbit_time_s"] == pytest.approx(request.satellite.maneuver_duration_s, rel=1e-3)


def test_emulation_scenario_passes_the_tilt_limit_and_feed_forward_to_the_controller():
    request = load(EXAMPLES[0]).model_copy(deep=True)
    request.lab.emulation_tilt_limit_deg = 7.5
    scenario = emulation_scenario(request, controller={"type": "pd", "acceleration_feedforward": False, "tilt_max_deg": 30})
    assert scenario.controller.tilt_max_deg == 7.5
    assert scenario.controller.acceleration_feedforward is True
    assert scenario.reference.type == "satellite"
    assert scenario.duration_s == pytest.approx(request.lab.flight_time_budget_s)
    ref0 = scenario.reference.sample(np.zeros(1))[0]
    np.testing.assert_allclose(scenario.initial_state.position_m, ref0[0:3])
    np.testing.assert_allclose(scenario.initial_state.velocity_m_s, ref0[3:6])
    overridden = emulation_scenario(request, physics_rate_hz=500.0, name="mine")
    assert overridden.physics_rate_hz == 500.0 and overridden.name == "mine"


def test_emulation_scenario_reaches_the_other_position_controllers():
    from sim_core.controllers import CONTROLLER_TYPES

    kinds = {cls.model_fields["type"].default: cls for cls in CONTROLLER_TYPES}
    request = load(EXAMPLES[0])
    for kind in ("lqr", "integral_lqr"):
        if kind not in kinds:
            continue
        scenario = emulation_scenario(request, controller=kind)
        assert scenario.controller.tilt_max_deg == request.lab.emulation_tilt_limit_deg
        for name, info in kinds[kind].model_fields.items():
            if "feedforward" in name and info.annotation is bool:
                assert getattr(scenario.controller, name) is True


def test_emulation_scenario_refuses_controllers_without_a_tilt_limit():
    with pytest.raises(ParameterError) as err:
        emulation_scenario(MappingRequest(), controller="open_loop")
    assert err.value.field == "controller" and "tilt_max_deg" in err.value.reason
    with pytest.raises(ParameterError):
        emulation_scenario(MappingRequest(), controller="warp_drive")


def test_initial_attitude_produces_the_initial_acceleration():
    from sim_core import quaternion

    a = np.array([0.4, -0.3, 0.2])
    q = attitude_for_acceleration(a, math.radians(40.0))
    thrust_dir = quaternion.rotate(q, [0.0, 0.0, 1.0])
    f = a + [0.0, 0.0, 9.81]
    np.testing.assert_allclose(thrust_dir, f / np.linalg.norm(f), atol=1e-12)
    yaw, _, _ = quaternion.to_euler_zyx(q)
    assert float(yaw) == pytest.approx(math.radians(40.0), abs=0.05)


def test_reference_sample_layout():
    request = load(EXAMPLES[0])
    ref = SatelliteReference(satellite=request.satellite, lab=request.lab)
    t = np.linspace(0.0, 30.0, 7)
    samples = ref.sample(t)
    assert samples.shape == (7, 15)
    sm = similarity_map(request.satellite, request.lab)
    lab = sm.lab_reference(request.satellite, t)
    np.testing.assert_allclose(samples[:, 0:3], lab["position_m"])
    np.testing.assert_allclose(samples[:, 3:6], lab["velocity_m_s"])
    np.testing.assert_allclose(samples[:, 6:9], lab["acceleration_m_s2"])
    np.testing.assert_allclose(samples[:, 9], sm.held_yaw_rad)
    np.testing.assert_allclose(samples[:, 10], 0.0)
    # The design is derived once; a copy with other specs derives its own (a Monte Carlo member over
    # the satellite, which changes only the perturbation, shares it).
    assert ref.design is ref.design
    faster = ref.model_copy(update={"lab": ref.lab.model_copy(update={"time_scale": 0.001})})
    assert not np.allclose(faster.sample(t)[:, 0:3], samples[:, 0:3])
    perturbed = ref.model_copy(update={"perturbation": ref.perturbation.model_copy(update={"mass_scale": 2.0})})
    assert perturbed.design is ref.design


def test_reference_round_trips_through_a_scenario_file():
    scenario = emulation_scenario(load(EXAMPLES[1]))
    again = load_scenario(scenario.model_dump_json())
    assert isinstance(again.reference, SatelliteReference)
    np.testing.assert_allclose(again.reference.sample(np.array([3.0])), scenario.reference.sample(np.array([3.0])))


def test_map_back_measures_a_known_offset():
    request = load(EXAMPLES[2])
    sat, lab = request.satellite, request.lab
    sm = similarity_map(sat, lab)
    t = np.linspace(0.0, sm.time_scale * sat.maneuver_duration_s, 301)
    track = sm.lab_reference(sat, t)
    exact = map_back(sat, lab, t, track["position_m"], track["velocity_m_s"])
    assert exact["max_error_m"] < 1e-9 and exact["max_velocity_error_m_s"] < 1e-12
    shifted = map_back(sat, lab, t, track["position_m"] + [0.0, 0.0, 0.01])
    assert shifted["max_error_m"] == pytest.approx(0.01 / sm.length_scale)
    # Lab z is radial by default, so a lab z offset is a radial error in orbit.
    assert shifted["max_error_axes_m"]["radial"] == pytest.approx(0.01 / sm.length_scale)
    assert shifted["max_error_axes_m"]["along_track"] < 1e-9
    assert shifted["max_error_percent"] == pytest.approx(100 * 0.01 / sm.length_scale / shifted["maneuver_size_m"])


# --- CLI ------------------------------------------------------------------------------------------

def test_cli_map_prints_the_mapping(capsys):
    assert main(["map", str(EXAMPLES[0])]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("feasible", "length_scale", "time_scale", "reasons", "trajectory", "dimensionless_groups", "quadrotor"):
        assert key in out
    assert out["feasible"] is True and out["reasons"] == []


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.stem)
def test_cli_emulates_each_example_end_to_end(path, capsys, tmp_path):
    series = tmp_path / "flight.csv"
    spec = tmp_path / path.name
    spec.write_text(json.dumps(ideal(path)))
    assert main(["map", str(spec), "--brief", "--emulate", "--series", str(series)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert "trajectory" not in out
    assert out["emulation"]["complete"] and out["emulation"]["max_error_percent"] <= 0.1
    assert out["run"]["metrics"]["diverged"] is False
    assert series.read_text().startswith("t,x,y,z")


def test_cli_map_reports_infeasible_specs(tmp_path, capsys):
    spec = tmp_path / "fast.json"
    spec.write_text(json.dumps({"satellite": {"maneuver": {"type": "v_bar_approach"}}, "lab": {"flight_time_budget_s": 2}}))
    assert main(["map", str(spec), "--brief"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["feasible"] is False and "horizontal_acceleration" in {r["limit"] for r in out["reasons"]}
    assert main(["map", str(spec), "--brief", "--strict"]) == 1


def test_cli_map_bad_input_names_the_field(tmp_path, capsys):
    spec = tmp_path / "low.json"
    spec.write_text(json.dumps({"satellite": {"altitude_km": 50}}))
    assert main(["map", str(spec)]) == 2
    err = capsys.readouterr().err
    assert "satellite.altitude_km" in err and "100 km" in err
    spec.write_text("{not json")
    assert main(["map", str(spec)]) == 2
