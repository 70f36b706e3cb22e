"""Satellite-in-the-loop emulation checked against closed forms of the CW dynamics it emulates.

Each test flies the quadrotor with the satellite's GNC in the loop and compares the flown track,
mapped back to orbit, with what the satellite's own physics (the closed-form CW state-transition
matrix) says — never with the emulation's own numbers.
"""
from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pydantic import ValidationError

from sim_core import quaternion
from sim_core.satellite.emulation import emulation_scenario
from sim_core.satellite.design import heading_authority
from sim_core.satellite.mapping import map_satellite, similarity_map
from sim_core.satellite.relative_motion import cw_state_transition
from sim_core.satellite.request import MappingRequest
from sim_core.simulate import simulate
from sim_core.vehicle import IDEAL_OVERRIDES

ROOT = Path(__file__).resolve().parents[1]
V_BAR = json.loads((ROOT / "examples" / "satellite" / "v_bar_approach_6u.json").read_text())
CIRCUMNAVIGATION = json.loads((ROOT / "examples" / "satellite" / "circumnavigation_3u.json").read_text())
# The CW closed forms below hold for a lab vehicle that delivers what it is asked: the ideal OS4 (no
# aerodynamics, instant motors, issue 24); the preset's drag and motor lag add their own error.
IDEAL_OS4 = {"preset": "os4", **IDEAL_OVERRIDES}


def _request(base: dict, **changes) -> MappingRequest:
    data = json.loads(json.dumps(base))
    for path, value in changes.items():
        node = data
        keys = path.split("__")
        for key in keys[:-1]:
            node = node.setdefault(key, {})
        node[keys[-1]] = value
    return MappingRequest.model_validate(data)


def _fly(request: MappingRequest, controller: str = "integral_lqr", **overrides):
    scenario = emulation_scenario(request, controller=controller, **overrides)
    return scenario, simulate(scenario, record_every=scenario.substeps)


def _forced_cw(n: float, state0: np.ndarray, accelerations: np.ndarray, dt: float) -> np.ndarray:
    """Final CW state after piecewise-constant accelerations (K, 3), one per ``dt``, by the closed-form
    STM: ``s_{k+1} = Φ(dt) s_k + ∫₀^dt Φ(τ) B dτ a_k`` (the integral by Simpson's rule on Φ)."""
    phi = cw_state_transition(n, dt)
    tau = np.linspace(0.0, dt, 9)
    weights = np.array([1, 4, 2, 4, 2, 4, 2, 4, 1]) * (dt / 8) / 3
    gamma = np.einsum("k,kij->ij", weights, cw_state_transition(n, tau))[:, 3:6]
    s = np.asarray(state0, dtype=float)
    for a in accelerations:
        s = phi @ s + gamma @ a
    return s


def test_thrust_limited_satellite_saturates_and_drifts_as_cw_says():
    request = _request(V_BAR, satellite__thrust_max_n=0.001, vehicle=IDEAL_OS4)
    assert not map_satellite(request, samples=2).satellite_limits["satellite_thrust"].ok
    scenario, run = _fly(request)
    sm = similarity_map(request.satellite, request.lab)
    body_to_lvlh = request.satellite.rotation_body_to_lvlh()
    thrust = run.satellite_thrust
    body = thrust @ body_to_lvlh        # F_body = Rᵀ F_lvlh, row-wise
    assert np.abs(body).max() <= 0.001 * (1 + 1e-12)
    emulation = run.metrics["emulation"]
    assert emulation["thrust_saturation_fraction"] > 0.1
    assert emulation["verdict"] == "infeasible"
    # The satellite's own physics: CW propagation of the same saturated thrust history.
    n = request.satellite.mean_motion_rad_s
    dt_orbit = 1.0 / scenario.control_rate_hz / sm.time_scale
    states = run.states
    r0 = sm.position_to_orbit(states[0, 0:3])
    v0 = sm.velocity_to_orbit(states[0, 3:6])
    final = _forced_cw(n, np.concatenate([r0, v0]), thrust[:-1] / request.satellite.mass_kg, dt_orbit)
    planned, _, _ = request.satellite.maneuver.kinematics(np.array([request.satellite.maneuver_duration_s]), n,
                                                          request.satellite.maneuver_duration_s)
    cw_error = float(np.linalg.norm(final[0:3] - planned[0]))
    assert cw_error > 10.0  # the thrust-limited satellite really misses the target
    assert emulation["final_position_error_m"] == pytest.approx(cw_error, rel=0.05)


def test_satellite_feedback_rejects_a_lab_push_that_reaches_it():
    push = {"force_n": [0.02, 0.0, 0.0]}
    _, run = _fly(_request(CIRCUMNAVIGATION, disturbances=push))  # lab_forces calibrate: the push reaches orbit
    emulation = run.metrics["emulation"]
    assert emulation["twin_error_percent"] < request_tolerance()
    assert emulation["satellite_delta_v_m_s"] > 0.1  # rejecting it costs the satellite Δv its twin does not spend
    assert emulation["fidelity"] == "degraded" and any("Δv" in r for r in emulation["reasons"])
    _, run = _fly(_request(CIRCUMNAVIGATION, disturbances=push, lab__lab_forces="reject"))
    emulation = run.metrics["emulation"]
    assert emulation["verdict"] == "faithful"
    assert emulation["satellite_delta_v_m_s"] == pytest.approx(emulation["twin_delta_v_m_s"], abs=1e-9)


def request_tolerance() -> float:
    return MappingRequest().lab.fidelity_tolerance_percent


def test_mass_matters_only_when_the_satellite_is_thrust_limited():
    def flight(mass, thrust):
        request = _request(V_BAR, satellite__mass_kg=mass, satellite__thrust_max_n=thrust)
        return _fly(request)[1].states[:, 0:3]

    light, heavy = flight(12.0, 0.05), flight(13.0, 0.05)  # both have ample thrust
    assert np.abs(light - heavy).max() < 2e-3
    light, heavy = flight(12.0, 0.0025), flight(24.0, 0.0025)  # the heavier one is thrust-limited
    assert np.abs(light - heavy).max() > 0.05


def test_yaw_reacquisition_takes_the_satellites_bang_bang_time():
    theta = math.radians(30.0)
    request = _request(V_BAR)
    sm = similarity_map(request.satellite, request.lab)
    slew_lab_s = 4.0
    # Torque authority about the emulated axis that makes the scaled bang-bang slew last 4 s.
    axis = heading_authority(request.satellite, sm)
    alpha = theta * (2.0 * sm.time_scale / slew_lab_s) ** 2
    torque = alpha * axis["axis_inertia_kgm2"]
    request = _request(V_BAR, satellite__torque_max_nm=torque)
    predicted = sm.time_scale * 2.0 * math.sqrt(theta * axis["axis_inertia_kgm2"] / torque)
    assert predicted == pytest.approx(slew_lab_s, rel=1e-6)
    scenario = emulation_scenario(request, controller="integral_lqr")
    start = scenario.initial_state
    q0 = quaternion.multiply(quaternion.from_yaw(sm.held_yaw_rad + theta), np.asarray(start.quaternion))
    scenario = scenario.model_copy(update={"initial_state": start.model_copy(update={"quaternion": tuple(q0)})})
    run = simulate(scenario, record_every=scenario.substeps)
    yaw, _, _ = quaternion.to_euler_zyx(run.states[:, 6:10])
    error = np.abs(np.angle(np.exp(1j * (yaw - sm.held_yaw_rad))))
    # A bang-bang slew covers its last 0.5 % in the last 5 % of its time: "re-acquired" is within 0.5 %.
    reached = run.time_s[np.flatnonzero(error <= 0.005 * theta)[0]]
    assert reached == pytest.approx(predicted, rel=0.10)
    # It is a slew at the satellite's authority, not the quadrotor's: half-way takes about half the time.
    halfway = run.time_s[np.flatnonzero(error <= 0.5 * theta)[0]]
    assert halfway == pytest.approx(predicted / 2, rel=0.15)


def test_infeasible_mapping_still_flies_and_says_so():
    request = _request(V_BAR, satellite__thrust_max_n=0.001, lab__flight_time_budget_s=5)
    assert not map_satellite(request, samples=2).feasible
    _, run = _fly(request)
    assert run.metrics["emulation"]["verdict"] == "infeasible"


def test_replay_mode_ignores_the_satellites_limits_but_the_verdict_does_not():
    request = _request(V_BAR, satellite__thrust_max_n=0.001, lab__emulation_mode="replay", vehicle=IDEAL_OS4)
    _, run = _fly(request)
    emulation = run.metrics["emulation"]
    assert emulation["mode"] == "replay"
    assert emulation["max_error_percent"] < 1.0      # the lab tracks the impossible plan …
    assert emulation["verdict"] == "infeasible"     # … and the verdict says the satellite cannot fly it


def test_quadrotor_parameters_table_scales_the_satellite():
    request = _request(V_BAR)
    mapping = map_satellite(request, samples=2)
    sm = similarity_map(request.satellite, request.lab)
    rows = {row.name: row for row in mapping.quadrotor_parameters}
    along = rows["along_track_acceleration_authority"]
    assert along.satellite_value == pytest.approx(min(request.satellite.thrust_max_n) / request.satellite.mass_kg)
    assert along.lab_value == pytest.approx(along.satellite_value * sm.length_scale / sm.time_scale**2)
    assert rows["cw_rate"].lab_value == pytest.approx(request.satellite.mean_motion_rad_s / sm.time_scale)
    heavy = map_satellite(_request(V_BAR, satellite__mass_kg=400.0), samples=2)
    heavy_rows = {row.name: row for row in heavy.quadrotor_parameters}
    assert heavy_rows["along_track_acceleration_authority"].lab_value < along.lab_value / 30


def test_monte_carlo_over_the_satellite_changes_the_flight():
    from sim_core.uncertainty import BatchSpec, expand

    scenario = emulation_scenario(_request(V_BAR, satellite__thrust_max_n=0.0025), controller="integral_lqr")
    spec = BatchSpec.model_validate({"scenario": scenario.model_dump(mode="json"), "monte_carlo": {
        "runs": 3, "seed": 1, "mass_scale": None, "satellite_mass_scale": {"mean": 1.0, "std": 0.4, "low": 0.5, "high": 2.0},
        "satellite_thrust_misalignment_std_deg": 5.0}})
    members = expand(spec)
    masses = {m.reference.perturbation.mass_scale for m in members}
    assert len(masses) == 3
    assert all(m.plant.mass_scale == 1.0 for m in members)
    finals = [simulate(m, record_every=100).states[-1, 0:3] for m in members]
    assert np.ptp(np.array(finals), axis=0).max() > 0.01


@pytest.mark.parametrize("change, field", [
    ({"satellite": {"isp_s": -3}}, "isp_s"),
    ({"satellite": {"isp_s": "nan"}}, "isp_s"),
    ({"lab": {"fidelity_tolerance_percent": 0}}, "fidelity_tolerance_percent"),
])
def test_impossible_values_are_refused_naming_the_field(change, field):
    data = json.loads(json.dumps(V_BAR))
    for key, value in change.items():
        data[key].update(value)
    with pytest.raises(ValidationError) as info:
        MappingRequest.model_validate(data)
    assert field in str(info.value)


def test_misalignment_beyond_90_degrees_is_refused():
    from sim_core.satellite.specification import SatellitePerturbation

    with pytest.raises(ValidationError, match="thrust_misalignment_deg"):
        SatellitePerturbation(thrust_misalignment_deg=(91.0, 0.0, 0.0))


def test_cli_map_emulate_writes_the_satellite_side(tmp_path):
    spec = tmp_path / "spec.json"
    spec.write_text(json.dumps({**V_BAR, "satellite": {**V_BAR["satellite"], "thrust_max_n": 0.001}}))
    out, series = tmp_path / "result.json", tmp_path / "series.csv"
    subprocess.run([sys.executable, "-m", "server.cli", "map", str(spec), "--emulate", "--brief", "--out", str(out),
                    "--series", str(series)], check=True, cwd=ROOT, capture_output=True)
    result = json.loads(out.read_text())
    emulation = result["emulation"]
    assert emulation["mode"] == "in_the_loop" and emulation["verdict"] == "infeasible"
    for key in ("final_position_error_m", "final_position_error_percent", "satellite_delta_v_m_s",
                "thrust_saturation_fraction"):
        assert isinstance(emulation[key], float)
    assert {"name", "satellite_value", "lab_value", "available", "unit", "ok", "decides"} <= set(result["quadrotor_parameters"][0])
    header = series.read_text().splitlines()[0].split(",")
    assert header[-10:] == ["t_orbit_s", "lvlh_x_m", "lvlh_y_m", "lvlh_z_m", "sat_thrust_x_n", "sat_thrust_y_n", "sat_thrust_z_n",
                            "twin_lvlh_x_m", "twin_lvlh_y_m", "twin_lvlh_z_m"]
    table = np.loadtxt(series, delimiter=",", skiprows=1)
    assert np.abs(table[:, -6:-3]).max() == pytest.approx(0.001, rel=1e-9)  # saturated at F_max (body = LVLH here)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({**V_BAR, "satellite": {**V_BAR["satellite"], "isp_s": -1}}))
    failed = subprocess.run([sys.executable, "-m", "server.cli", "map", str(bad), "--emulate"], cwd=ROOT,
                            capture_output=True, text=True)
    assert failed.returncode == 2 and "isp_s" in failed.stderr


@pytest.mark.parametrize("field", ["time_scale", "length_scale"])
def test_absurdly_small_scales_are_a_422_naming_the_field(field, tmp_path):
    from fastapi.testclient import TestClient

    from server.app import create_app
    from server.settings import Settings

    with TestClient(create_app(Settings(data_dir=tmp_path, live_view=False, workers=1)),
                    base_url="http://127.0.0.1") as client:
        answer = client.post("/api/mapping", json={"lab": {field: 1e-300}})
        assert answer.status_code == 422
        assert field in json.dumps(answer.json())
        again = client.post("/api/mapping", json={"lab": {field: 1e-3}, "satellite_controller": {"feedback": False},
                                                  "disturbances": {"force_n": [0.01, 0, 0]}})
        assert again.status_code == 200
        assert {row["name"] for row in again.json()["quadrotor_parameters"]} >= {"cw_rate", "heading_rate_limit"}


def test_a_lab_that_cannot_keep_up_is_degraded_not_infeasible():
    # The natural circumnavigation needs no thrust; squeezed into 5 s the quadrotor's tilt and
    # speed limits are the bottleneck, so the satellite is not to blame.
    request = _request(CIRCUMNAVIGATION, lab__flight_time_budget_s=5)
    mapping = map_satellite(request, samples=2)
    assert not mapping.feasible and mapping.satellite_limits["satellite_thrust"].ok
    _, run = _fly(request)
    emulation = run.metrics["emulation"]
    assert emulation["max_error_percent"] > request.lab.fidelity_tolerance_percent
    assert emulation["verdict"] == "degraded"
    assert any("tilt" in reason for reason in emulation["reasons"])


def test_api_run_with_a_satellite_reference_stores_the_satellite_side(tmp_path):
    from fastapi.testclient import TestClient

    from server.app import create_app
    from server.settings import Settings

    scenario = emulation_scenario(_request(V_BAR, satellite__thrust_max_n=0.001), controller="lqr")
    with TestClient(create_app(Settings(data_dir=tmp_path, live_view=False, workers=1)),
                    base_url="http://127.0.0.1") as client:
        created = client.post("/api/runs", json=scenario.model_dump(mode="json"))
        assert created.status_code == 201, created.text
        run_id = created.json()["id"]
        stored = client.get(f"/api/runs/{run_id}").json()
        assert stored["scenario"]["reference"]["lab"]["emulation_mode"] == "in_the_loop"
        assert stored["metrics"]["emulation"]["verdict"] == "infeasible"
        series = client.get(f"/api/runs/{run_id}/series").json()
        thrust = np.array(series["series"]["sat_thrust_y_n"])
        assert np.abs(thrust).max() == pytest.approx(0.001, rel=1e-9)
