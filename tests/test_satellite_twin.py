"""The trustworthy in-the-loop emulation (issue 25): the satellite's twin, lab-side compensation, the stability bound, the flight volume.

Every figure is checked against a closed form or an independent computation: the twin against
the CW state-transition matrix, the identified thrust scale against the plant's mass ratio, the
loop's critical lag against Routh's criterion, the vehicle's lag against the lags it is made of,
the thrust authority against the vertices of the per-axis thrust box.
"""
from __future__ import annotations

import itertools
import json
import math
import subprocess
import sys
from pathlib import Path

import control
import numpy as np
import pytest

from sim_core.satellite.design import (DEFAULT_POSITION_ERROR_FRACTION, IDENTIFY_TIME_S, critical_lag_s,
                                       feedback_gain, first_order_response, minimum_stable_time_scale,
                                       thrust_authority_lvlh)
from sim_core.satellite.emulation import emulation_scenario
from sim_core.satellite.judge import fly_satellite_twin
from sim_core.satellite.mapping import map_satellite
from sim_core.satellite.relative_motion import cw_free_motion, cw_state_transition
from sim_core.satellite.request import MappingRequest
from sim_core.satellite.similarity import maneuver_size_m
from sim_core.satellite.specification import SatelliteControllerSettings, SatelliteSpec
from sim_core.satellite.vehicle_loop import scenario_acceleration_response
from sim_core.simulate import simulate

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples" / "satellite"


def _example(name: str, **changes) -> MappingRequest:
    data = json.loads((EXAMPLES / f"{name}.json").read_text())
    for path, value in changes.items():
        node = data
        keys = path.split("__")
        for key in keys[:-1]:
            node = node.setdefault(key, {})
        node[keys[-1]] = value
    return MappingRequest.model_validate(data)


def _fly(request: MappingRequest, controller: str = "integral_lqr", **overrides):
    scenario = emulation_scenario(request, controller=controller, **overrides)
    run = simulate(scenario, record_every=scenario.substeps)
    return scenario, run, run.metrics["emulation"]


def _forced_cw(n: float, state0: np.ndarray, accelerations: np.ndarray, dt: float) -> np.ndarray:
    """CW states (K + 1, 6) under piecewise-constant accelerations (K, 3) by the closed-form STM (Simpson on Φ B)."""
    phi = cw_state_transition(n, dt)
    tau = np.linspace(0.0, dt, 9)
    weights = np.array([1, 4, 2, 4, 2, 4, 2, 4, 1]) * (dt / 8) / 3
    gamma = np.einsum("k,kij->ij", weights, cw_state_transition(n, tau))[:, 3:6]
    out = [np.asarray(state0, dtype=float)]
    for a in accelerations:
        out.append(phi @ out[-1] + gamma @ a)
    return np.array(out)


# --- the twin ------------------------------------------------------------------------------------

def test_twin_with_feedback_off_is_the_cw_closed_form_and_the_flight_follows_it():
    request = _example("circumnavigation_3u", satellite_controller={"feedback": False})
    scenario, run, emulation = _fly(request)
    twin = fly_satellite_twin(scenario.reference, run)
    n = request.satellite.mean_motion_rad_s
    exact = cw_free_motion(n, twin.state[0], twin.time_orbit_s)
    size = emulation["maneuver_size_m"]
    assert np.abs(twin.state[:, 0:3] - exact[:, 0:3]).max() < 1e-9 * size
    # Done when: feedback off, the flown track within 2 % of the maneuver size of the twin.
    assert emulation["twin_error_percent"] < 2.0
    assert emulation["fidelity"] == "faithful" and emulation["maneuver"] == "achieved"
    header = run.series_columns() if hasattr(run, "series_columns") else None
    del header


def test_thrust_limited_twin_is_the_cw_propagation_of_its_saturated_thrust_and_misses():
    request = _example("v_bar_approach_6u", satellite__thrust_max_n=0.001)
    scenario, run, emulation = _fly(request)
    twin = fly_satellite_twin(scenario.reference, run)
    body = twin.thrust_n @ request.satellite.rotation_body_to_lvlh()
    assert np.abs(body).max() <= 0.001 * (1 + 1e-12)
    n = request.satellite.mean_motion_rad_s
    dt = twin.time_orbit_s[1] - twin.time_orbit_s[0]
    propagated = _forced_cw(n, twin.state[0], twin.thrust_n / request.satellite.mass_kg, dt)
    assert np.abs(propagated[:, 0:3] - twin.state[:, 0:3]).max() < 1e-6 * emulation["maneuver_size_m"]
    planned = request.satellite.maneuver.kinematics(twin.time_orbit_s[-1:], n, request.satellite.maneuver_duration_s)[0][0]
    miss = float(np.linalg.norm(twin.state[-1, 0:3] - planned))
    assert 100 * miss / emulation["maneuver_size_m"] == pytest.approx(emulation["twin_final_plan_error_percent"], rel=1e-3)
    assert emulation["maneuver"] == "missed" and emulation["verdict"] == "infeasible"
    assert any(r.startswith("the satellite alone") and "thrust" in r for r in emulation["reasons"])


def test_satellite_side_disturbance_acts_in_twin_and_loop_as_the_cw_forced_response():
    force = np.array([0.0, -2e-4, 0.0])  # differential drag along-track (N)
    request = _example("circumnavigation_3u", satellite_controller={"feedback": False},
                       satellite__disturbances={"force_lvlh_n": force.tolist()})
    scenario, run, emulation = _fly(request)
    twin = fly_satellite_twin(scenario.reference, run)
    n = request.satellite.mean_motion_rad_s
    dt = twin.time_orbit_s[1] - twin.time_orbit_s[0]
    k = len(twin.time_orbit_s) - 1
    expected = _forced_cw(n, twin.state[0], np.tile(force / request.satellite.mass_kg, (k, 1)), dt)
    free = cw_free_motion(n, twin.state[0], twin.time_orbit_s)
    drift = np.linalg.norm(expected[-1, 0:3] - free[-1, 0:3])
    assert drift > 0.05 * emulation["maneuver_size_m"]  # a real drift
    assert np.abs(expected[:, 0:3] - twin.state[:, 0:3]).max() < 1e-6 * drift
    assert emulation["twin_error_percent"] < 2.0  # the loop flies the same disturbed satellite


# --- lab-side compensation -------------------------------------------------------------------------

@pytest.mark.parametrize("mass_scale", [0.9, 1.05, 1.1, 1.2])
def test_quadrotor_mass_error_stays_out_of_the_satellite(mass_scale):
    _, nominal_run, nominal = _fly(_example("circumnavigation_3u"))
    _, run, emulation = _fly(_example("circumnavigation_3u", plant={"mass_scale": mass_scale}))
    assert emulation["complete"]
    assert emulation["fidelity"] == "faithful" and emulation["verdict"] == "faithful"
    # The identified thrust scale is the plant's: σ = m_model / m_plant (the preset's lagged rotors
    # are averaged exactly over a control period, its thrust axis as the mean of both ends: 1e-5).
    assert emulation["identified_thrust_scale"] == pytest.approx(1.0 / mass_scale, rel=1e-5)
    assert abs(emulation["satellite_delta_v_m_s"] - nominal["satellite_delta_v_m_s"]) <= \
        0.1 * nominal["satellite_delta_v_m_s"] + 0.01


@pytest.mark.parametrize("before, after, tau", [(220.0, 231.0, 0.05), (231.0, 180.0, 0.072), (400.0, 400.0, 0.05)])
def test_lagged_rotor_mean_square_is_the_integral_of_the_first_order_approach(before, after, tau):
    from sim_core.satellite.in_the_loop import lagged_mean_square

    h = 0.01
    e = math.exp(-h / tau)
    command = (after - before * e) / (1.0 - e)
    t = np.linspace(0.0, h, 20001)
    speed = command + (before - command) * np.exp(-t / tau)
    assert speed[-1] == pytest.approx(after, rel=1e-12)
    weights = np.full(t.size, 2.0)
    weights[0] = weights[-1] = 1.0  # trapezoid on a fine grid: an independent quadrature of Ω(t)²
    quadrature = float(np.sum(weights * speed**2) * (t[1] - t[0]) / 2.0) / h
    assert lagged_mean_square(before, after, tau, h) == pytest.approx(quadrature, rel=1e-9)


def test_pass_keeps_todays_behaviour_and_charges_the_mass_error_to_the_satellite():
    request = _example("circumnavigation_3u", plant={"mass_scale": 1.05}, lab__lab_forces="pass")
    _, run, emulation = _fly(request)
    assert emulation["fidelity"] == "degraded"
    assert emulation["identified_thrust_scale"] is None
    # The bias g (1 − 1/s) λ_T²/λ_L the satellite never had shows in the Δv of the loop's satellite.
    assert emulation["satellite_delta_v_m_s"] > 10 * max(emulation["twin_delta_v_m_s"], 1e-3)


def test_reject_keeps_a_lab_push_out_of_the_satellite_and_calibrate_lets_it_drift_as_cw_says():
    force = np.array([4e-4, 0.0, 0.0])  # it drifts ~50 m along-track in one orbit: room is left for it
    base = dict(satellite_controller={"feedback": False}, disturbances={"force_n": force.tolist()}, lab__fill_fraction=0.6)
    _, _, rejected = _fly(_example("circumnavigation_3u", lab__lab_forces="reject", **base))
    assert rejected["twin_error_percent"] < 2.0 and rejected["fidelity"] == "faithful"
    request = _example("circumnavigation_3u", **base)
    scenario, run, passed = _fly(request)
    sm = scenario.reference.similarity()
    twin = fly_satellite_twin(scenario.reference, run)
    a_orbit = sm.acceleration_to_orbit(force / request.quadrotor().mass_kg)  # (F/m) λ_T²/λ_L in LVLH
    n = request.satellite.mean_motion_rad_s
    t_orbit = sm.time_to_orbit(run.time_s)
    dt = t_orbit[1] - t_orbit[0]
    # The force reaches the satellite once the thrust scale is identified (0.2 s of lab time).
    forcing = np.tile(a_orbit, (len(t_orbit) - 1, 1))
    forcing[run.time_s[:-1] < IDENTIFY_TIME_S] = 0.0
    expected = _forced_cw(n, np.zeros(6), forcing, dt)[:, 0:3]
    drift = sm.position_to_orbit(run.states[:, 0:3]) - twin.position_at(t_orbit)
    half = len(t_orbit) // 2
    scale = np.linalg.norm(expected[half:], axis=1)
    assert passed["left_flight_volume_at_s"] is None
    assert scale.min() > 0.02 * passed["maneuver_size_m"]
    assert (np.linalg.norm(drift[half:] - expected[half:], axis=1) <= 0.05 * scale).all()


def test_wind_in_the_lab_is_a_lab_force_each_mode_treats_as_it_says():
    # Issue 24's aerodynamics: a 2 m/s lab wind on the OS4 preset drags it by (4 k_d Ω + c_x) V + c_D V²;
    # the observer's model explains the drag of the vehicle's own motion in still air, not the wind.
    wind = {"wind_m_s": [2.0, 0.0, 0.0]}
    _, _, rejected = _fly(_example("circumnavigation_3u", disturbances=wind, lab__lab_forces="reject"))
    request = _example("circumnavigation_3u", disturbances=wind)
    scenario, run, calibrated = _fly(request)
    _, _, passed = _fly(_example("circumnavigation_3u", disturbances=wind, lab__lab_forces="pass"))
    vehicle = request.quadrotor()
    drag = vehicle.horizontal_drag_n(2.0) / vehicle.mass_kg  # lab m/s² along +x, the body taken level
    for emulation in (rejected, calibrated):
        estimate = np.asarray(emulation["lab_force_estimate_m_s2"])
        assert estimate[0] == pytest.approx(drag, rel=0.1)
        assert abs(estimate[1]) < 0.1 * drag
    # reject: the wind never reaches the satellite; the quadrotor cancels it and follows the twin.
    assert rejected["satellite_delta_v_m_s"] == pytest.approx(rejected["twin_delta_v_m_s"], abs=1e-9)
    assert rejected["fidelity"] == "faithful" and rejected["twin_error_percent"] < 5.0
    # calibrate: it reaches the satellite as the lab force (F/m) λ_T²/λ_L, which the GNC rejects at
    # its cost, Δv ≈ |a| × the orbit time after identification; the emulation says so.
    sm = scenario.reference.similarity()
    a_orbit = np.linalg.norm(sm.acceleration_to_orbit(np.array([drag, 0.0, 0.0])))
    duration = sm.time_to_orbit(np.array([run.time_s[-1] - IDENTIFY_TIME_S]))[0]
    assert calibrated["satellite_delta_v_m_s"] == pytest.approx(a_orbit * duration, rel=0.1)
    assert calibrated["fidelity"] == "degraded"
    assert any("lab_forces: calibrate" in r for r in calibrated["reasons"])
    # pass: the measured quadrotor is the satellite; the wind (and the rest of the lab) is charged to it.
    assert passed["lab_force_estimate_m_s2"] is None and passed["identified_thrust_scale"] is None
    assert passed["satellite_delta_v_m_s"] > 0.5 * calibrated["satellite_delta_v_m_s"]
    assert passed["fidelity"] == "degraded"


# --- stability by design ---------------------------------------------------------------------------

def test_critical_lag_of_a_double_integrator_is_routhss_kd_over_kp():
    kp, kd, mass = 2.0, 3.0, 5.0
    gain = np.zeros((3, 6))
    for j in range(3):
        gain[j, j], gain[j, 3 + j] = kp, kd
    # τ s³ + s² + (kd/M) s + kp/M is stable iff τ < kd / kp.
    assert critical_lag_s(1e-9, gain, mass) == pytest.approx(kd / kp, rel=1e-4)


def test_stability_bound_of_a_first_order_vehicle_is_the_critical_lag():
    kp, kd, mass, tau = 2.0, 3.0, 5.0, 0.3
    gain = np.zeros((3, 6))
    for j in range(3):
        gain[j, j], gain[j, 3 + j] = kp, kd
    # A lag τ (lab s) is τ/λ_T of orbit time: the loop is stable for λ_T > τ / τ* = τ k_p / k_d.
    assert minimum_stable_time_scale(1e-9, gain, mass, first_order_response(tau)) == pytest.approx(tau * kp / kd, rel=1e-5)


def test_motor_lag_raises_the_vehicle_lag_and_the_bound_and_the_presets_own_lag_is_in_it():
    def loop(**vehicle):
        request = _example("station_keeping_1u", vehicle={"preset": "os4", **vehicle}, lab__lab_forces="pass")
        response = scenario_acceleration_response(emulation_scenario(request, controller="integral_lqr"))
        return response, map_satellite(request, samples=2, vehicle=response).loop

    instant, fast = loop(motor_time_constant_s=0.0)
    lagged, slow = loop(motor_time_constant_s=0.072)
    preset, own = loop()  # the OS4 preset's own τ_m (0.05 s, issue 24)
    assert 0.03 < instant.lag_s < 0.3
    # With a motor lag the vehicle's LQR is made gentler until the lagged loop is damped (issue 24's
    # design), so the acceleration lag grows with τ_m, and so does the phase it costs near the GNC's
    # crossover: the smallest stable λ_T rises.
    assert instant.lag_s < preset.lag_s < lagged.lag_s
    assert fast.minimum_time_scale < own.minimum_time_scale < slow.minimum_time_scale
    assert slow.minimum_time_scale > 1.5 * fast.minimum_time_scale
    explicit, same = loop(motor_time_constant_s=0.05)
    assert same.minimum_time_scale == pytest.approx(own.minimum_time_scale, rel=1e-12)


def test_pass_mode_oscillation_is_predicted_by_the_bound_and_compensation_removes_it():
    push = {"force_n": [1e-4, 0.0, 0.0]}
    request = _example("station_keeping_1u", disturbances=push, lab__lab_forces="pass")
    scenario = emulation_scenario(request, controller="integral_lqr")
    response = scenario_acceleration_response(scenario)
    mapping = map_satellite(request, samples=2, vehicle=response)
    assert mapping.loop.decides and mapping.loop.stable is False
    assert "gnc_loop_stability" in [r.limit for r in mapping.reasons]
    run = simulate(scenario, record_every=scenario.substeps)
    passed = run.metrics["emulation"]
    assert passed["attitude"]["max_tilt_deg"] > 3.0 and passed["fidelity"] == "degraded"
    # A flight-time budget that puts λ_T above the bound flies the same pass-mode loop calmly.
    budget = 1.2 * mapping.loop.minimum_time_scale * request.satellite.maneuver_duration_s
    slow = _example("station_keeping_1u", disturbances=push, lab__lab_forces="pass", lab__flight_time_budget_s=budget)
    assert map_satellite(slow, samples=2, vehicle=response).loop.stable is True
    _, _, calm = _fly(slow)
    assert calm["attitude"]["max_tilt_deg"] < 1.0
    assert calm["satellite_delta_v_m_s"] <= 1.3 * calm["twin_delta_v_m_s"]
    # Done when: with the default compensation, 0.1 mN push and 1 mm noise fly within 3° and 1.3× Δv.
    for disturbances in (push, {"position_noise_m": 1e-3}):
        calibrated = _example("station_keeping_1u", disturbances=disturbances)
        assert map_satellite(calibrated, samples=2, vehicle=response).loop.decides is False
        _, _, emulation = _fly(calibrated)
        assert emulation["attitude"]["max_tilt_deg"] <= 3.0
        assert emulation["satellite_delta_v_m_s"] <= 1.3 * emulation["twin_delta_v_m_s"]
        assert emulation["verdict"] == "faithful"


def test_changing_only_the_fidelity_tolerance_leaves_the_flight_identical():
    _, strict, a = _fly(_example("cross_track_oscillation_3u", lab__fidelity_tolerance_percent=0.1))
    _, loose, b = _fly(_example("cross_track_oscillation_3u", lab__fidelity_tolerance_percent=5.0))
    assert np.array_equal(strict.states, loose.states) and np.array_equal(strict.inputs, loose.inputs)
    assert a["twin_error_percent"] == b["twin_error_percent"]


def test_bryson_weights_give_the_double_integrator_gains_in_closed_form():
    # Far from Earth n² is negligible beside the GNC's bandwidth: each axis is M ẍ = u with
    # Q = diag(1/x², 1/v²), R = 1/F², whose LQR gains are k_p = F/x, k_d = √(F²/v² + 2 M F/x).
    sat = SatelliteSpec(preset="cubesat_3u", altitude_km=100000.0, thrust_max_n=(0.01, 0.02, 0.04))
    settings = SatelliteControllerSettings(position_error_max_m=10.0, velocity_error_max_m_s=0.05)
    gain = feedback_gain(sat, settings, maneuver_size_m(sat))
    authority = thrust_authority_lvlh(sat.rotation_body_to_lvlh(), sat.thrust_max_n)
    m = sat.mass_kg
    z = 2  # cross-track: decoupled from the in-plane Coriolis terms
    f = authority[z]
    assert gain[z, z] == pytest.approx(f / 10.0, rel=1e-3)
    assert gain[z, 3 + z] == pytest.approx(math.sqrt(f**2 / 0.05**2 + 2 * m * f / 10.0), rel=1e-3)
    default = feedback_gain(sat, SatelliteControllerSettings(), maneuver_size_m(sat))
    x_max = DEFAULT_POSITION_ERROR_FRACTION * maneuver_size_m(sat)
    assert default[z, z] == pytest.approx(f / x_max, rel=1e-3)


def test_thrust_authority_is_the_largest_force_of_the_thrust_box_along_each_axis():
    sat = SatelliteSpec(preset="cubesat_3u", attitude={"yaw_deg": 30.0, "pitch_deg": 20.0, "roll_deg": -40.0},
                        thrust_max_n=(0.02, 0.001, 0.004))
    rotation = sat.rotation_body_to_lvlh()
    limits = np.asarray(sat.thrust_max_n)
    vertices = np.array([np.asarray(signs) * limits for signs in itertools.product((-1.0, 1.0), repeat=3)])
    brute = (vertices @ rotation.T).max(axis=0)
    assert np.allclose(thrust_authority_lvlh(rotation, limits), brute, rtol=1e-12)
    assert np.all(brute > np.abs(rotation @ limits) - 1e-15)


# --- the flight volume -----------------------------------------------------------------------------

def test_weak_thrusters_stay_inside_the_volume_missed_but_faithfully_emulated():
    request = _example("v_bar_approach_6u_weak_thrusters")
    scenario, run, emulation = _fly(request)
    lo, hi = np.asarray(request.lab.volume_min_m), np.asarray(request.lab.volume_max_m)
    p = run.states[:, 0:3]
    assert np.all(p >= lo - 1e-9) and np.all(p <= hi + 1e-9)
    assert emulation["left_flight_volume_at_s"] is None
    assert emulation["maneuver"] == "missed" and emulation["fidelity"] == "faithful"
    assert emulation["verdict"] == "infeasible"


def test_leaving_the_volume_holds_at_the_wall_and_says_when():
    # Feedback off in pass mode the quadrotor's lag makes the circumnavigation drift out (§13).
    request = _example("circumnavigation_3u", satellite_controller={"feedback": False}, lab__lab_forces="pass",
                       lab__fill_fraction=0.99)
    _, run, emulation = _fly(request)
    left = emulation["left_flight_volume_at_s"]
    assert left is not None and emulation["fidelity"] == "degraded"
    lo, hi = np.asarray(request.lab.volume_min_m), np.asarray(request.lab.volume_max_m)
    p = run.states[:, 0:3]
    outside = np.flatnonzero(np.any((p < lo) | (p > hi), axis=1))
    assert run.time_s[outside[0]] == pytest.approx(left, abs=0.02)
    overshoot = np.maximum(p - hi, lo - p).max()
    assert overshoot < 0.1  # it stops at the wall
    after = run.time_s > left + 3.0
    assert np.linalg.norm(run.states[after, 3:6], axis=1).max() < 0.05  # and holds
    assert any("left the flight volume" in r for r in emulation["reasons"])


# --- heading ---------------------------------------------------------------------------------------

def test_yaw_limited_reacquisition_is_a_reason_and_lowers_the_fidelity():
    held = _example("v_bar_approach_6u")
    request = _example("v_bar_approach_6u", lab__initial_heading_deg=60.0)
    mapping = map_satellite(request, samples=2)
    rows = {row.name: row for row in mapping.quadrotor_parameters}
    assert rows["heading_angular_acceleration_authority"].decides
    assert not map_satellite(held, samples=2).quadrotor_parameters[4].decides
    _, run, emulation = _fly(request)
    heading = emulation["heading"]
    assert heading["slew_deg"] == pytest.approx(60.0, abs=0.5)
    # A 6U's heading authority is 878 rad/s² in the lab, the quadrotor's yaw 4.26: the quadrotor limits the slew.
    assert not rows["heading_angular_acceleration_authority"].ok
    assert "heading_angular_acceleration_authority" in [r.limit for r in mapping.reasons]
    assert emulation["fidelity"] == "degraded"
    assert any(r.startswith("yaw-limited slew") for r in emulation["reasons"])
    assert heading["quadrotor_slew_s"] > heading["satellite_slew_s"]
    # The satellite's own slew is the bang-bang time λ_T 2√(θ/α) (settled to 2 %, sampled every 10 ms of a 70 ms slew).
    alpha = rows["heading_angular_acceleration_authority"].satellite_value
    sm = emulation_scenario(request).reference.similarity()
    assert heading["satellite_slew_s"] == pytest.approx(sm.time_scale * 2 * math.sqrt(math.radians(60.0) / alpha), rel=0.3)


# --- one table, one meaning --------------------------------------------------------------------------

@pytest.mark.parametrize("name", sorted(p.stem for p in EXAMPLES.glob("*.json")
                                         if "satellites" not in json.loads(p.read_text())))  # formations: test_formation.py
def test_table_rows_that_decide_are_reasons(name):
    mapping = map_satellite(_example(name), samples=2)
    limits = {r.limit for r in mapping.reasons}
    for row in mapping.quadrotor_parameters:
        if row.decides and not row.ok:
            assert row.name in limits
        if not row.decides:
            assert row.name not in limits
    checks_ok = all(c.ok for c in mapping.quadrotor.values()) and all(c.ok for c in mapping.satellite_limits.values())
    deciding_ok = all(row.ok for row in mapping.quadrotor_parameters if row.decides)
    assert mapping.feasible == (checks_ok and deciding_ok and mapping.loop.stable is not False)


# --- plant in the request, Monte Carlo -------------------------------------------------------------

def test_cli_map_emulate_flies_the_requests_plant(tmp_path):
    spec = tmp_path / "spec.json"
    data = json.loads((EXAMPLES / "circumnavigation_3u.json").read_text())
    spec.write_text(json.dumps({**data, "plant": {"mass_scale": 1.05}}))
    out, series = tmp_path / "out.json", tmp_path / "series.csv"
    subprocess.run([sys.executable, "-m", "server.cli", "map", str(spec), "--emulate", "--brief", "--out", str(out),
                    "--series", str(series)], check=True, cwd=ROOT, capture_output=True)
    result = json.loads(out.read_text())
    emulation = result["emulation"]
    assert emulation["identified_thrust_scale"] == pytest.approx(1 / 1.05, rel=1e-5)
    assert emulation["verdict"] == "faithful" and emulation["fidelity"] == "faithful"
    assert result["loop"]["vehicle_lag_s"] > 0
    header = series.read_text().splitlines()[0].split(",")
    assert header[-3:] == ["twin_lvlh_x_m", "twin_lvlh_y_m", "twin_lvlh_z_m"]


def test_monte_carlo_over_the_quadrotors_mass_has_no_fly_away_and_counts_verdicts():
    from sim_core.uncertainty import BatchSpec, run_batch_spec

    scenario = emulation_scenario(MappingRequest(), controller="integral_lqr")
    spec = BatchSpec.model_validate({"scenario": scenario.model_dump(mode="json"), "monte_carlo": {
        "runs": 200, "seed": 7, "mass_scale": {"distribution": "normal", "mean": 1.0, "std": 0.1, "low": 0.5, "high": 1.5}}})
    metrics, summary = run_batch_spec(spec, chunk_size=200)
    assert all(m["emulation"]["complete"] for m in metrics)
    assert summary["emulation.verdict"]["count"] == 200
    assert summary["emulation.verdict"]["counts"] == {"faithful": 200}
    assert summary["emulation.twin_error_percent"]["max"] < 5.0
    masses = [m for m in metrics]
    del masses


def test_api_mapping_accepts_the_plant_and_reports_the_loop(tmp_path):
    from fastapi.testclient import TestClient

    from server.app import create_app
    from server.settings import Settings

    data = json.loads((EXAMPLES / "station_keeping_1u.json").read_text())
    with TestClient(create_app(Settings(data_dir=tmp_path, live_view=False, workers=1)),
                    base_url="http://127.0.0.1") as client:
        answer = client.post("/api/mapping", json={**data, "plant": {"mass_scale": 1.05},
                                                   "lab": {**data["lab"], "lab_forces": "pass"}})
        assert answer.status_code == 200, answer.text
        result = answer.json()
        assert result["loop"]["decides"] and result["loop"]["stable"] is False
        assert "gnc_loop_stability" in [r["limit"] for r in result["reasons"]]
        bad = client.post("/api/mapping", json={**data, "plant": {"mass_scale": -1}})
        assert bad.status_code == 422 and "mass_scale" in bad.text
