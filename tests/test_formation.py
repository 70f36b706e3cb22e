"""Formation emulation (issue 29, docs/DESIGN.md §13.6): one shared map, members flown as one batch, pair metrics, separation.

Closed forms are the test's own: the chaser's natural-motion circumnavigation from the CW state
transition of its initial state, the V-bar approach from the septic smoothstep written here. The
compiled flights (both examples, and one single satellite against values computed before the
formation work existed) run once in a module-scoped fixture.
"""
from __future__ import annotations

import copy
import hashlib
import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

import sim_core.simulate as simulation
from sim_core.errors import ParameterError, field_path, validation_errors
from sim_core.satellite.emulation import emulation_scenario
from sim_core.satellite.formation import (PLACEMENT_FILL_LIMIT, default_min_separation_m, fly_formation,
                                          formation_map, formation_metrics, formation_scenarios, formation_series,
                                          map_formation, member_requests, member_seed, pair_range_series,
                                          separation_m)
from sim_core.satellite.judge import fly_satellite_twin
from sim_core.satellite.mapping import map_satellite
from sim_core.satellite.request import MappingRequest
from sim_core.satellite.similarity import similarity_map
from sim_core.satellite.specification import LabSpec
from sim_core.scenario import Scenario
from sim_core.vehicle import PRESETS

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples" / "satellite"
INSPECTION = json.loads((EXAMPLES / "formation_inspection.json").read_text())
DOCKING = json.loads((EXAMPLES / "formation_docking.json").read_text())
BASELINE = json.loads((ROOT / "tests" / "data" / "formation_single_baseline.json").read_text())
MU_M3_S2 = 3.986004418e14   # the test's own constants (WGS 84 GM and equatorial radius)
EARTH_RADIUS_M = 6378137.0


def _request(data: dict, **lab) -> MappingRequest:
    data = copy.deepcopy(data)
    data.setdefault("lab", {}).update(lab)
    return MappingRequest.model_validate(data)


def _mean_motion(altitude_km: float) -> float:
    return math.sqrt(MU_M3_S2 / (EARTH_RADIUS_M + 1e3 * altitude_km) ** 3)


def _cw_position(state0, n: float, t: np.ndarray) -> np.ndarray:
    """Clohessy–Wiltshire closed form (x radial, y along-track, z cross-track) from ``[r0, v0]``."""
    x0, y0, z0, vx0, vy0, vz0 = state0
    c, s, nt = np.cos(n * t), np.sin(n * t), n * t
    x = 4 * x0 - 3 * x0 * c + vx0 / n * s + 2 * vy0 / n * (1 - c)
    y = 6 * x0 * (s - nt) + y0 - 2 * vx0 / n * (1 - c) + vy0 / n * (4 * s - 3 * nt)
    z = z0 * c + vz0 / n * s
    return np.column_stack([x, y, z])


def _smoothstep(tau: np.ndarray) -> np.ndarray:
    tau = np.clip(tau, 0.0, 1.0)
    return 35 * tau**4 - 84 * tau**5 + 70 * tau**6 - 20 * tau**7


def _fields(exc: ValidationError, body: dict) -> dict[str, str]:
    return {field_path(e["loc"]): e["msg"] for e in validation_errors(exc, body)}


def _canonical_sha(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True).encode()).hexdigest()


# --- the request --------------------------------------------------------------------------------

def _two(**second) -> dict:
    return {"satellites": [{"preset": "cubesat_6u", "altitude_km": 500.0,
                            "maneuver": {"type": "station_keeping", "offset_m": [0, 0, 0]}},
                           {"preset": "cubesat_3u", "altitude_km": 500.0, **second}]}


@pytest.mark.parametrize("body, field, words", [
    (_two(altitude_km=400.0), "satellites[1].altitude_km", "one reference orbit"),
    (_two(duration_s=1000.0), "satellites[1].duration_s", "one time grid"),
    ({**_two(), "vehicles": ["os4"]}, "vehicles", "one entry per satellite"),
    ({**_two(), "plants": [{}, {}, {}]}, "plants", "one entry per satellite"),
    ({**_two(), "satellite": {"preset": "cubesat_1u"}}, "satellite", "not both"),
    ({"satellites": _two()["satellites"][:1]}, "satellites", "at least 2"),
    ({"satellites": _two()["satellites"] * 5}, "satellites", "at most 8"),
    ({"vehicles": ["os4", "os4"]}, "vehicles", "give satellites"),
    ({"satellite": {"maneuver": {"type": "station_keeping", "offset_m": [0, 0, 0]}}}, "satellite.maneuver.offset_m",
     "non-zero"),
    ({**_two(), "vehicles": ["os4", "no_such_quadrotor"]}, "vehicles[1]", "unknown"),
])
def test_validation_errors_name_the_field(body, field, words):
    with pytest.raises(ValidationError) as err:
        MappingRequest.model_validate(body)
    fields = _fields(err.value, body)
    assert any(f.startswith(field) for f in fields), fields
    assert any(words in m for f, m in fields.items() if f.startswith(field)), fields


def test_a_single_satellites_reference_may_not_hold_the_target():
    scenario = emulation_scenario(MappingRequest.model_validate_json((EXAMPLES / "station_keeping_1u.json").read_text()))
    body = scenario.model_dump(mode="json")
    body["reference"]["satellite"]["maneuver"]["offset_m"] = [0.0, 0.0, 0.0]
    with pytest.raises(ValidationError) as err:
        Scenario.model_validate(body)
    assert "reference.satellite.maneuver.offset_m" in _fields(err.value, body)


def test_formation_fields_stay_out_of_a_single_satellites_dump_and_a_formation_dump_validates_again():
    assert not {"min_separation_m", "downwash_ratio", "formation_size_m"} & set(LabSpec().model_dump())
    single = MappingRequest.model_validate_json((EXAMPLES / "circumnavigation_3u.json").read_text())
    assert not {"satellites", "vehicles", "plants"} & set(single.model_dump())
    formation = _request(INSPECTION, min_separation_m=0.5, downwash_ratio=3.0)
    dump = formation.model_dump(mode="json")
    assert dump["lab"]["min_separation_m"] == 0.5 and dump["lab"]["downwash_ratio"] == 3.0
    again = MappingRequest.model_validate(dump)
    assert again == formation and again.is_formation and not single.is_formation


def test_a_formation_request_is_refused_by_the_single_satellite_functions():
    request = _request(INSPECTION)
    for call in (lambda: map_satellite(request), lambda: emulation_scenario(request)):
        with pytest.raises(ParameterError) as err:
            call()
        assert err.value.field == "satellites"


# --- the shared map -----------------------------------------------------------------------------

@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(-300.0, 300.0), min_size=3, max_size=3), st.floats(0.0, 600.0))
def test_every_member_maps_lvlh_where_the_shared_map_does(point_m, t_orbit_s):
    request = _request(DOCKING)
    shared = formation_map(request)
    members = member_requests(request)
    assert len(members) == 2 and not any(m.is_formation for m in members)
    r = np.asarray(point_m)
    for member in members:
        own = similarity_map(member.satellite, member.lab, satellite_controller=member.satellite_controller)
        assert own.length_scale == shared.length_scale and own.time_scale == shared.time_scale
        np.testing.assert_allclose(own.position_to_lab(r), shared.position_to_lab(r), rtol=0, atol=1e-12)
        np.testing.assert_allclose(own.position_to_orbit(shared.position_to_lab(r)), r, rtol=0, atol=1e-9)
        assert own.time_to_lab(t_orbit_s) == shared.time_to_lab(t_orbit_s)


def test_the_shared_map_fits_every_member_and_the_origin_into_the_volume():
    request = _request(DOCKING)
    result = map_formation(request)
    assert result.feasible, [r.message for r in result.reasons]
    # V-bar from −100 m to −25 m, the target at 0: a 100 m box centred at −50 m; ±2 m along lab x.
    assert result.placement["fit_length_scale"] == pytest.approx(2.0 / 50.0, rel=1e-6)
    assert result.length_scale == pytest.approx(0.9 * 2.0 / 50.0, rel=1e-6)
    assert result.time_scale == pytest.approx(30.0 / 2840.0)
    np.testing.assert_allclose(result.placement["origin_lab_m"][:2], [result.length_scale * 50.0, 0.0], atol=1e-6)
    for member in result.members:
        assert member.length_scale == result.length_scale and member.time_scale == result.time_scale
        assert member.lab["target_m"] == pytest.approx(result.placement["origin_lab_m"])
        assert member.maneuver["size_m"] == pytest.approx(100.0)  # the formation's size, also the still target's


def test_a_single_satellite_is_its_own_formation_of_one():
    request = MappingRequest.model_validate_json((EXAMPLES / "circumnavigation_3u.json").read_text())
    assert member_requests(request) == [request]
    result = map_formation(request)
    assert result.pairs == [] and len(result.members) == 1
    assert result.members[0].model_dump() == map_satellite(request).model_dump()


def test_a_formation_of_members_at_the_origin_has_nothing_to_map():
    still = {"preset": "cubesat_6u", "altitude_km": 500.0, "maneuver": {"type": "station_keeping", "offset_m": [0, 0, 0]}}
    with pytest.raises(ParameterError) as err:
        map_formation(MappingRequest.model_validate({"satellites": [still, still]}))
    assert err.value.field == "satellites"


# --- planned relative motion against closed forms -------------------------------------------------

def test_the_inspection_pairs_planned_range_is_the_cw_closed_form():
    request = _request(INSPECTION)
    result = map_formation(request)
    assert result.feasible, [r.message for r in result.reasons]
    pair = result.pairs[0]
    assert pair.members == [0, 1]
    chaser = INSPECTION["satellites"][1]["maneuver"]
    a, c = chaser["radial_amplitude_m"], chaser["cross_track_amplitude_m"]
    n = _mean_motion(500.0)
    t = np.asarray(pair.time_s) / result.time_scale
    # The natural motion's start: x = A, z = C, ẏ = −2nA (no drift), the target still at the origin.
    closed = np.linalg.norm(_cw_position([a, 0.0, c, 0.0, -2 * n * a, 0.0], n, t), axis=1)
    tolerance_m = request.lab.fidelity_tolerance_percent / 100 * closed.max()
    assert np.max(np.abs(np.asarray(pair.range_m) - closed)) <= tolerance_m
    np.testing.assert_allclose(pair.range_m, closed, rtol=1e-9, atol=1e-9 * closed.max())
    assert pair.planned_closest_approach_m == pytest.approx(math.hypot(a, c), rel=1e-9)
    assert pair.planned_max_range_m == pytest.approx(2 * a, rel=1e-6)


def test_the_docking_pairs_planned_range_is_the_v_bar_closed_form():
    request = _request(DOCKING)
    result = map_formation(request)
    pair = result.pairs[0]
    approach = DOCKING["satellites"][1]["maneuver"]
    y0, y1 = approach["start_along_track_m"], approach["end_along_track_m"]
    t = np.asarray(pair.time_s) / result.time_scale
    closed = np.abs(y0 + (y1 - y0) * _smoothstep(t / 2840.0))
    np.testing.assert_allclose(pair.range_m, closed, rtol=1e-12, atol=1e-9)
    # Along lab x only (no downwash term): the lab separation is λ_L × the range.
    np.testing.assert_allclose(pair.lab_separation_m, result.length_scale * closed, rtol=1e-9)
    assert pair.min_lab_separation_m == pytest.approx(result.length_scale * abs(y1), rel=1e-9)
    assert pair.min_lab_separation_at_s == pytest.approx(30.0)


LAB_AXES = [("along_track", "cross_track", "radial"), ("radial", "along_track", "cross_track"),
            ("cross_track", "radial", "along_track"), ("-along_track", "-cross_track", "radial")]


@settings(max_examples=12, deadline=None)
@given(offset=st.lists(st.floats(-40.0, 40.0), min_size=3, max_size=3),
       radial=st.floats(5.0, 80.0), cross=st.floats(0.0, 80.0), phase=st.floats(-180.0, 180.0),
       cross_phase=st.floats(-180.0, 180.0), centre=st.floats(-60.0, 60.0), lab_axes=st.sampled_from(LAB_AXES))
def test_planned_minimum_separation_is_the_brute_force_minimum_over_the_samples(offset, radial, cross, phase, cross_phase,
                                                                              centre, lab_axes):
    body = {"satellites": [
        {"preset": "cubesat_6u", "altitude_km": 500.0, "maneuver": {"type": "station_keeping", "offset_m": offset}},
        {"preset": "cubesat_3u", "altitude_km": 500.0,
         "maneuver": {"type": "circumnavigation", "radial_amplitude_m": radial, "cross_track_amplitude_m": cross,
                      "phase_deg": phase, "cross_track_phase_deg": cross_phase, "along_track_centre_m": centre}}],
        "lab": {"emulation_mode": "replay", "min_separation_m": 1e-3, "lab_axes": list(lab_axes)}}
    request = MappingRequest.model_validate(body)
    result = map_formation(request, samples=11)
    n = _mean_motion(500.0)
    t = np.linspace(0.0, 2 * math.pi / n, 2001)
    th = n * t + math.radians(phase)
    chaser = np.column_stack([radial * np.cos(th), centre - 2 * radial * np.sin(th),
                              cross * np.cos(th + math.radians(cross_phase))])
    delta = chaser - np.asarray(offset)
    axis = {"radial": 0, "along_track": 1, "cross_track": 2}
    lab_delta = result.length_scale * np.column_stack(  # the test's own axis permutation; lab z is vertical
        [(-1.0 if name.startswith("-") else 1.0) * delta[:, axis[name.lstrip("-")]] for name in lab_axes])
    brute = np.sqrt(lab_delta[:, 0] ** 2 + lab_delta[:, 1] ** 2 + (lab_delta[:, 2] / 2.5) ** 2)
    pair = result.pairs[0]
    assert pair.min_lab_separation_m == pytest.approx(brute.min(), rel=1e-7, abs=1e-12)
    assert pair.planned_closest_approach_m == pytest.approx(np.linalg.norm(delta, axis=1).min(), rel=1e-7, abs=1e-9)
    assert separation_m(np.array([0.3, 0.4, 1.0]), 2.5) == pytest.approx(math.sqrt(0.25 + 0.16))


def test_three_members_give_three_pairs_each_against_its_own_brute_force_range():
    body = copy.deepcopy(INSPECTION)
    body["satellites"].append({"preset": "cubesat_1u", "altitude_km": 500,
                               "maneuver": {"type": "cross_track_oscillation", "amplitude_m": 30, "along_track_offset_m": 60}})
    body["vehicles"].append("os4")
    result = map_formation(MappingRequest.model_validate(body), samples=51)
    assert [p.members for p in result.pairs] == [[0, 1], [0, 2], [1, 2]]
    n = _mean_motion(500.0)
    t = np.asarray(result.pairs[0].time_s) / result.time_scale
    chaser = _cw_position([50.0, 0.0, 50.0, 0.0, -2 * n * 50.0, 0.0], n, t)
    oscillator = np.column_stack([np.zeros_like(t), np.full_like(t, 60.0), 30.0 * np.cos(n * t)])
    tracks = [np.zeros_like(chaser), chaser, oscillator]
    for pair in result.pairs:
        i, j = pair.members
        np.testing.assert_allclose(pair.range_m, np.linalg.norm(tracks[i] - tracks[j], axis=1), rtol=1e-9, atol=1e-7)
    assert len(result.members) == 3 and len({m.length_scale for m in result.members}) == 1


_MANEUVERS = st.one_of(
    st.builds(lambda o: {"type": "station_keeping", "offset_m": o},
              st.lists(st.sampled_from([0.0, -30.0, 25.0, 1e-300, 500.0]), min_size=3, max_size=3)),
    st.builds(lambda a, c: {"type": "circumnavigation", "radial_amplitude_m": a, "cross_track_amplitude_m": c},
              st.floats(1e-3, 2e3), st.floats(0.0, 2e3)),
    st.builds(lambda y0, y1: {"type": "v_bar_approach", "start_along_track_m": y0, "end_along_track_m": y1},
              st.floats(-1e3, -1.0), st.floats(-0.5, 1e3)))


@settings(max_examples=15, deadline=None)
@given(maneuvers=st.lists(_MANEUVERS, min_size=2, max_size=4), budget=st.floats(0.5, 600.0),
       duration=st.one_of(st.none(), st.floats(10.0, 8.6e5)), mode=st.sampled_from(["in_the_loop", "replay"]),
       limit=st.one_of(st.none(), st.floats(1e-3, 5.0)), ratio=st.floats(1.0, 10.0))
def test_any_formation_is_mapped_or_refused_naming_a_field(maneuvers, budget, duration, mode, limit, ratio):
    body = {"satellites": [{"preset": "cubesat_3u", "altitude_km": 500.0, "maneuver": m, "duration_s": duration}
                           for m in maneuvers],
            "lab": {"flight_time_budget_s": budget, "emulation_mode": mode, "min_separation_m": limit, "downwash_ratio": ratio}}
    try:
        request = MappingRequest.model_validate(body)
        result = map_formation(request, samples=5)
    except (ValidationError, ParameterError) as exc:
        errors = validation_errors(exc) if isinstance(exc, ValidationError) else exc.errors
        assert errors and all(e["loc"] for e in errors)
        return
    assert result.feasible == (not result.reasons)
    assert len(result.pairs) == len(maneuvers) * (len(maneuvers) - 1) // 2
    json.dumps(result.model_dump(mode="json"))


# --- separation: placed apart or refused ----------------------------------------------------------

def _inspection_unit_minimum() -> float:
    """Smallest planned ellipsoid separation per unit λ_L: at θ = 0, sqrt(C² + (A/2.5)²)."""
    chaser = INSPECTION["satellites"][1]["maneuver"]
    return math.hypot(chaser["cross_track_amplitude_m"], chaser["radial_amplitude_m"] / 2.5)


def test_default_min_separation_is_two_rotor_tip_radii_of_the_largest_quadrotor():
    assert default_min_separation_m([PRESETS["crazyflie"], PRESETS["os4"]]) == pytest.approx(3 * 0.23)
    assert map_formation(_request(INSPECTION)).min_separation_m == pytest.approx(0.69)


def test_a_formation_too_close_at_the_default_scale_is_placed_apart_by_raising_the_length_scale():
    unit = _inspection_unit_minimum()
    default = map_formation(_request(INSPECTION, emulation_mode="replay"))
    limit = 1.03 * default.pairs[0].min_lab_separation_m  # not met at λ_L = 0.9 × fit, met below 0.99 × fit
    result = map_formation(_request(INSPECTION, emulation_mode="replay", min_separation_m=limit))
    assert result.feasible, [r.message for r in result.reasons]
    assert result.placement["placed"] and result.length_scale > default.length_scale
    assert result.length_scale == pytest.approx(limit / unit, rel=1e-9)
    assert result.length_scale <= PLACEMENT_FILL_LIMIT * result.placement["fit_length_scale"]
    assert result.pairs[0].min_lab_separation_m >= limit * (1 - 1e-9)
    assert all(m.quadrotor["flight_volume"].ok for m in result.members)


def test_a_formation_that_cannot_be_placed_apart_is_refused_with_the_pair_the_time_and_the_distance():
    request = _request(INSPECTION, emulation_mode="replay", min_separation_m=1.5)
    result = map_formation(request)
    assert not result.feasible
    reasons = [r for r in result.reasons if r.limit == "min_separation"]
    assert len(reasons) == 1
    reason = reasons[0]
    distance = result.length_scale * _inspection_unit_minimum()  # at θ = 0: t = 0
    assert reason.available == pytest.approx(distance, rel=1e-9) and reason.required == 1.5
    assert "satellites[0] and satellites[1]" in reason.message
    assert f"within {distance:.4g} m" in reason.message and "lab t = 0 s" in reason.message
    assert not result.placement["placed"] and result.length_scale == result.placement["default_length_scale"]


def test_a_fixed_length_scale_is_not_moved_but_refused_in_the_loop_too():
    approach = copy.deepcopy(DOCKING)
    approach["satellites"][1]["maneuver"]["end_along_track_m"] = -10.0  # 0.36 m at λ_L = 0.036: under 0.69 m
    result = map_formation(_request(approach, length_scale=0.036))
    assert result.length_scale == 0.036 and not result.feasible
    reason = next(r for r in result.reasons if r.limit == "min_separation")
    assert "satellites[0] and satellites[1]" in reason.message and "lab t = 30 s" in reason.message
    assert reason.available == pytest.approx(0.36, rel=1e-3) and "lab.length_scale" in reason.message
    coincide = copy.deepcopy(DOCKING)
    coincide["satellites"][0] = {**coincide["satellites"][1], "preset": "smallsat_100kg"}
    refused = map_formation(_request(coincide))
    assert any("coincide" in r.message for r in refused.reasons if r.limit == "min_separation")


# --- flown as one batch --------------------------------------------------------------------------

@pytest.fixture(scope="module")
def flown():
    """Both examples flown (integral LQR, the default), counting simulate_batch calls, and one single satellite."""
    calls: list[int] = []
    real = simulation.simulate_batch

    def counting(scenarios, *args, **kwargs):
        calls.append(len(scenarios))
        return real(scenarios, *args, **kwargs)

    too_close = copy.deepcopy(DOCKING)  # ends 10 m behind at the docking example's λ_L: 0.36 m in the lab
    too_close["satellites"][1]["maneuver"]["end_along_track_m"] = -10.0
    weak = copy.deepcopy(DOCKING)       # 0.1 mN: the chaser's satellite cannot fly its approach
    weak["satellites"][1]["thrust_max_n"] = 1e-4
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(simulation, "simulate_batch", counting)
        runs = {name: fly_formation(request) for name, request in (
            ("inspection", _request(INSPECTION)), ("docking", _request(DOCKING)),
            ("too_close", _request(too_close, length_scale=0.036)), ("weak", _request(weak)))}
    single = MappingRequest.model_validate_json((EXAMPLES / "circumnavigation_3u.json").read_text())
    single_run = simulation.simulate(emulation_scenario(single, controller="integral_lqr"))
    return {"runs": runs, "calls": calls, "single": single_run}


@pytest.mark.parametrize("name", ["inspection", "docking"])
def test_the_examples_fly_faithful(flown, name):
    metrics = flown["runs"][name].metrics
    assert metrics["formation_verdict"] == "faithful", metrics["reasons"]
    assert [m["verdict"] for m in metrics["members"]] == ["faithful", "faithful"]
    assert all(p["verdict"] == "faithful" for p in metrics["pairs"])


def test_the_members_fly_as_one_batch(flown):
    assert flown["calls"] == [2, 2, 2, 2]  # one simulate_batch call per formation, with every member
    for formation in flown["runs"].values():
        assert all(run.batch is formation.batch for run in formation.runs)
        assert [run.index for run in formation.runs] == [0, 1]
        assert [s.name.split(":")[0] for s in formation.scenarios] == ["member 0", "member 1"]


def _flown_orbit_tracks(formation):
    t_lab = formation.runs[0].time_s
    flown, twins = [], []
    for run in formation.runs:
        sm = run.scenario.reference.similarity()
        t_orbit = sm.time_to_orbit(t_lab)
        flown.append(sm.position_to_orbit(run.states[:, 0:3]))
        twins.append(fly_satellite_twin(run.scenario.reference, run).position_at(t_orbit))
    return flown, twins


@pytest.mark.parametrize("name", ["inspection", "docking"])
def test_the_pairs_range_mapped_back_is_the_twins_range_within_the_fidelity_tolerance(flown, name):
    formation = flown["runs"][name]
    request = _request(INSPECTION if name == "inspection" else DOCKING)
    flown_r, twin_r = _flown_orbit_tracks(formation)
    flown_range = np.linalg.norm(flown_r[1] - flown_r[0], axis=1)
    twin_range = np.linalg.norm(twin_r[1] - twin_r[0], axis=1)
    series = pair_range_series(request, formation.runs, 0, 1)
    planned_max = max(series["planned_range_m"])
    error_percent = 100 * np.max(np.abs(flown_range - twin_range)) / planned_max
    assert error_percent <= request.lab.fidelity_tolerance_percent
    pair = formation.metrics["pairs"][0]
    assert pair["max_range_error_percent"] == pytest.approx(error_percent, rel=1e-9)
    np.testing.assert_allclose(series["flown_range_m"], flown_range, rtol=1e-12)
    np.testing.assert_allclose(series["twin_range_m"], twin_range, rtol=1e-12)
    assert pair["closest_approach_m"] == pytest.approx(flown_range.min(), rel=1e-12)
    assert len(series["time_lab_s"]) == len(formation.runs[0].time_s)


@pytest.mark.parametrize("name", ["inspection", "docking"])
def test_no_flight_of_a_faithful_formation_comes_closer_than_the_limit(flown, name):
    formation = flown["runs"][name]
    limit = formation.scenarios[0].reference.lab.min_separation_m
    assert limit == pytest.approx(0.69)
    delta = formation.runs[0].states[:, 0:3] - formation.runs[1].states[:, 0:3]
    flown_separation = np.sqrt(delta[:, 0] ** 2 + delta[:, 1] ** 2 + (delta[:, 2] / 2.5) ** 2)
    assert flown_separation.min() >= limit
    assert formation.metrics["min_lab_separation_m"] == pytest.approx(flown_separation.min(), rel=1e-12)
    assert formation.metrics["pairs"][0]["min_lab_distance_m"] == pytest.approx(np.linalg.norm(delta, axis=1).min())


def test_a_flight_that_comes_closer_than_the_limit_is_not_faithful(flown):
    formation = flown["runs"]["too_close"]
    metrics = formation.metrics
    assert [m["verdict"] for m in metrics["members"]] == ["faithful", "faithful"]  # each alone is fine
    pair = metrics["pairs"][0]
    delta = formation.runs[0].states[:, 0:3] - formation.runs[1].states[:, 0:3]
    flown_separation = np.sqrt(delta[:, 0] ** 2 + delta[:, 1] ** 2 + (delta[:, 2] / 2.5) ** 2)
    assert pair["min_lab_separation_m"] == pytest.approx(flown_separation.min(), rel=1e-12)
    assert pair["min_lab_separation_m"] == pytest.approx(0.36, rel=1e-2)
    assert pair["verdict"] == "degraded" and metrics["formation_verdict"] == "degraded"
    assert any("came within" in r and "satellites[0] and satellites[1]" in r for r in metrics["reasons"])


def test_a_member_whose_satellite_misses_its_maneuver_fails_the_formation(flown):
    metrics = flown["runs"]["weak"].metrics
    assert metrics["members"][1]["verdict"] == "infeasible"
    assert metrics["formation_verdict"] == "failed"
    assert any(r.startswith("satellites[1]: ") for r in metrics["reasons"])


def test_a_tighter_tolerance_degrades_the_formation_on_its_pair(flown):
    formation = flown["runs"]["docking"]
    strict = _request(DOCKING, fidelity_tolerance_percent=1e-4)
    metrics = formation_metrics(strict, formation.scenarios, formation.runs)
    assert metrics["pairs"][0]["verdict"] == "degraded" and metrics["formation_verdict"] == "degraded"
    assert any("satellites[0] and satellites[1]" in r and "twins'" in r for r in metrics["reasons"])


def test_one_csv_table_holds_every_member_with_a_member_column(flown):
    formation = flown["runs"]["inspection"]
    columns, table = formation_series(_request(INSPECTION), formation.runs)
    single_columns, single_table = formation.runs[1].extended_series()
    assert columns == ("member",) + single_columns
    rows = len(single_table)
    assert table.shape == (2 * rows, len(columns))
    np.testing.assert_array_equal(table[:rows, 0], 0.0)
    np.testing.assert_array_equal(table[rows:, 0], 1.0)
    np.testing.assert_array_equal(table[rows:, 1:], single_table)


def test_each_member_flies_its_own_vehicle_plant_and_noise_stream():
    body = copy.deepcopy(DOCKING)
    body["vehicles"] = ["os4", {"preset": "os4", "mass_kg": 0.7}]
    body["plants"] = [{"mass_scale": 1.02}, {"mass_scale": 0.97}]
    scenarios = formation_scenarios(MappingRequest.model_validate(body), seed=7)
    assert [s.vehicle.mass_kg for s in scenarios] == [None, 0.7]
    assert [s.plant.mass_scale for s in scenarios] == [1.02, 0.97]
    assert scenarios[0].seed == 7 and scenarios[1].seed == member_seed(7, 1) != 7
    assert len({member_seed(seed, i) for seed in range(20) for i in range(8)}) == 160


def test_formation_scenarios_share_one_time_grid():
    scenarios = formation_scenarios(_request(DOCKING), physics_rate_hz=500.0)
    assert len({(s.duration_s, s.physics_rate_hz, s.control_rate_hz) for s in scenarios}) == 1
    assert scenarios[0].physics_rate_hz == 500.0
    assert [s.reference.satellite.preset for s in scenarios] == ["smallsat_100kg", "cubesat_6u"]


# --- a single satellite, bit for bit --------------------------------------------------------------

@pytest.mark.parametrize("name", sorted(BASELINE["mapping_sha256"]))
def test_a_single_satellites_mapping_and_dumps_are_those_computed_before_formations(name):
    """Against SHA-256 of canonical JSON computed on the code before issue 29 (tests/data/formation_single_baseline.json,
    regenerated only for an intended change by scripts/pin_single_satellite_baseline.py)."""
    request = MappingRequest.model_validate_json((EXAMPLES / name).read_text())
    assert _canonical_sha(request.model_dump(mode="json")) == BASELINE["request_dump_sha256"][name]
    assert _canonical_sha(map_satellite(request).model_dump(mode="json")) == BASELINE["mapping_sha256"][name]


def test_a_single_satellites_emulation_is_the_one_flown_before_formations(flown):
    request = MappingRequest.model_validate_json((EXAMPLES / "circumnavigation_3u.json").read_text())
    scenario = emulation_scenario(request, controller="integral_lqr")
    assert _canonical_sha(scenario.model_dump(mode="json")) == BASELINE["scenario_dump_sha256"]
    run = flown["single"]
    emulation = json.loads(json.dumps(run.metrics["emulation"], default=float))
    assert json.dumps(emulation, sort_keys=True) == json.dumps(BASELINE["emulation"], sort_keys=True)
    columns, table = run.extended_series()
    assert list(columns) == BASELINE["series_columns"]
    np.testing.assert_array_equal(table[BASELINE["series_rows"]], np.asarray(BASELINE["series"]))
