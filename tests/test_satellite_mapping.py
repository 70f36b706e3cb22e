"""Dynamic-similarity mapping: scales, scaled trajectory, groups, inverse map, limits and reasons."""
import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_core.satellite.maneuvers import MANEUVER_TYPES
from sim_core.satellite.mapping import SimilarityMap, map_satellite, quadrotor_capability, similarity_map
from sim_core.satellite.presets import SATELLITE_PRESETS
from sim_core.satellite.relative_motion import mean_motion_rad_s
from sim_core.satellite.specification import LabSpec, SatelliteSpec
from sim_core.satellite.request import MappingRequest

N_500 = mean_motion_rad_s(500.0)
BIG_ROOM = {"volume_min_m": [-20, -20, 0.3], "volume_max_m": [20, 20, 40]}
MANEUVERS = [cls().model_dump() for cls in MANEUVER_TYPES]


def mapped(data: dict):
    return map_satellite(MappingRequest.model_validate(data))


def time_scale_for_lab_rate(omega_lab_rad_s: float) -> float:
    """λ_T that makes a 500 km orbit's rate n appear in the lab as ``omega_lab_rad_s``."""
    return N_500 / omega_lab_rad_s


# --- scales and trajectory -----------------------------------------------------------------------

@pytest.mark.parametrize("preset", sorted(SATELLITE_PRESETS))
@pytest.mark.parametrize("maneuver", MANEUVERS, ids=lambda m: m["type"])
def test_default_lab_emulates_every_preset_maneuver(preset, maneuver):
    result = mapped({"satellite": {"preset": preset, "maneuver": maneuver}})
    assert result.feasible, [r.message for r in result.reasons]
    assert result.reasons == []
    json.dumps(result.model_dump(), allow_nan=False)  # JSON-ready, no NaN or infinity


def test_length_scale_fills_the_volume_and_time_scale_the_budget():
    lab = LabSpec(flight_time_budget_s=45.0, fill_fraction=0.8)
    sat = SatelliteSpec(maneuver={"type": "v_bar_approach", "start_along_track_m": -120, "end_along_track_m": -20})
    result = map_satellite(MappingRequest(satellite=sat, lab=lab))
    assert result.time_scale == pytest.approx(45.0 / sat.orbital_period_s)
    assert result.lab["duration_s"] == pytest.approx(45.0)
    # Maneuver plus target span 120 m along-track (lab x), centred on the hover centre: 0.8 × 2 m / 60 m.
    assert result.length_scale == pytest.approx(0.8 * 2.0 / 60.0)
    p = np.array(result.trajectory.position_m)
    lo, hi = np.asarray(lab.volume_min_m), np.asarray(lab.volume_max_m)
    assert np.all(p >= lo) and np.all(p <= hi)
    np.testing.assert_allclose(result.lab["target_m"], [1.6, 0.0, 1.65])
    assert result.quadrotor["flight_volume"].required == pytest.approx(0.8 * 2.0)


def test_target_anchor_puts_the_target_on_the_hover_centre():
    result = mapped({"satellite": {"maneuver": {"type": "r_bar_approach", "start_radial_m": -90, "end_radial_m": -30}},
                     "lab": {"anchor": "target"}})
    np.testing.assert_allclose(result.lab["target_m"], [0.0, 0.0, 1.65])
    # Radial maps to lab z: 90 m below the target must fit in the 1.35 m to the floor margin.
    assert result.length_scale == pytest.approx(0.9 * 1.35 / 90.0)


def test_scaled_trajectory_is_the_similarity_transform_of_the_maneuver():
    sat = SatelliteSpec(altitude_km=500.0, attitude={"yaw_deg": 30.0},
                        maneuver={"type": "circumnavigation", "radial_amplitude_m": 40, "cross_track_amplitude_m": 15})
    lab = LabSpec(flight_time_budget_s=40.0)
    result = map_satellite(MappingRequest(satellite=sat, lab=lab), samples=2001)
    lam_l, lam_t = result.length_scale, result.time_scale
    t_lab = np.array(result.trajectory.time_s)
    p = np.array(result.trajectory.position_m)
    v = np.array(result.trajectory.velocity_m_s)
    a = np.array(result.trajectory.acceleration_m_s2)
    r_orbit = np.array(result.satellite.position_m)
    # lab x = along-track, y = cross-track, z = radial; the anchor (box centre) is the target here.
    np.testing.assert_allclose(p, [0.0, 0.0, 1.65] + lam_l * r_orbit[:, [1, 2, 0]], atol=1e-12)
    np.testing.assert_allclose(t_lab, lam_t * np.array(result.satellite.time_s))
    np.testing.assert_allclose(np.gradient(p, t_lab, axis=0, edge_order=2), v, atol=1e-4 * np.abs(v).max())
    np.testing.assert_allclose(np.gradient(v, t_lab, axis=0, edge_order=2), a, atol=1e-4 * np.abs(a).max())
    np.testing.assert_allclose(a, lam_l / lam_t**2 * np.array(result.satellite.acceleration_m_s2)[:, [1, 2, 0]], atol=1e-15)
    assert result.trajectory.yaw_rad == pytest.approx(math.radians(30.0))
    assert result.attitude["held_yaw_deg"] == pytest.approx(30.0)
    assert result.attitude["unemulated_tilt_deg"] == pytest.approx(0.0, abs=1e-6)


# --- dimensionless groups and the inverse map ---------------------------------------------------

GROUP_CASES = {
    "default circumnavigation": {},
    "pitched 6U, asymmetric inertia (attitude-hold group non-zero)": {
        "satellite": {"preset": "cubesat_6u", "attitude": {"yaw_deg": 20, "pitch_deg": 8, "roll_deg": -5},
                      "maneuver": {"type": "circumnavigation", "radial_amplitude_m": 80, "cross_track_amplitude_m": 30}}},
    "V-bar with fixed scales": {"satellite": {"maneuver": {"type": "v_bar_approach"}}, "lab": {"length_scale": 0.01, "time_scale": 0.004}},
    "R-bar on rotated lab axes, target anchor": {
        "satellite": {"preset": "smallsat_100kg", "maneuver": {"type": "r_bar_approach"}, "duration_s": 3000},
        "lab": {"lab_axes": ["cross_track", "-along_track", "radial"], "anchor": "target"}},
    "station keeping, 1U": {"satellite": {"preset": "cubesat_1u", "maneuver": {"type": "station_keeping", "offset_m": [-20, 40, 10]}}},
    "cross-track at a V-bar station": {"satellite": {"maneuver": {"type": "cross_track_oscillation", "along_track_offset_m": -60}}},
}


@pytest.mark.parametrize("case", sorted(GROUP_CASES))
def test_dimensionless_groups_are_equal_on_both_sides(case):
    result = mapped(GROUP_CASES[case])
    orbit, lab = result.dimensionless_groups["satellite"], result.dimensionless_groups["lab"]
    assert set(orbit) == set(lab) and len(orbit) == 5
    for name in orbit:
        assert math.isclose(orbit[name], lab[name], rel_tol=1e-9, abs_tol=1e-12), (name, orbit[name], lab[name])
    assert orbit["duration_x_mean_motion"] > 0 and orbit["peak_thrust_acceleration"] >= 0
    if case.startswith("pitched"):
        assert orbit["attitude_hold_angular_acceleration"] > 1e-3


@settings(max_examples=40, deadline=None)
@given(lam_l=st.floats(1e-5, 10.0), lam_t=st.floats(1e-5, 10.0),
       anchor=st.lists(st.floats(-1e3, 1e3), min_size=3, max_size=3),
       axes=st.sampled_from([("along_track", "cross_track", "radial"), ("cross_track", "-along_track", "radial"),
                             ("radial", "along_track", "cross_track"), ("-radial", "-along_track", "cross_track")]),
       r=st.lists(st.floats(-1e4, 1e4), min_size=3, max_size=3))
def test_inverse_mapping_is_the_inverse(lam_l, lam_t, anchor, axes, r):
    lab = LabSpec(lab_axes=axes)
    sm = SimilarityMap(lam_l, lam_t, np.array(anchor), lab.centre, lab.lab_from_lvlh, np.eye(3))
    r = np.array(r)
    scale = 1.0 + np.abs(r).max() + np.abs(anchor).max()
    np.testing.assert_allclose(sm.position_to_orbit(sm.position_to_lab(r)), r, atol=1e-12 * scale / min(lam_l, 1.0))
    p = sm.position_to_lab(r)
    np.testing.assert_allclose(sm.position_to_lab(sm.position_to_orbit(p)), p, atol=1e-12 * (1 + np.abs(p).max()))
    np.testing.assert_allclose(sm.velocity_to_orbit(sm.velocity_to_lab(r)), r, rtol=1e-12, atol=1e-12 * scale)
    np.testing.assert_allclose(sm.acceleration_to_orbit(sm.acceleration_to_lab(r)), r, rtol=1e-12, atol=1e-12 * scale)
    assert sm.time_to_orbit(sm.time_to_lab(123.0)) == pytest.approx(123.0, rel=1e-14)
    # The lab image of the anchor is the hover centre.
    np.testing.assert_allclose(sm.position_to_lab(np.array(anchor)), lab.centre, atol=1e-12 * scale)


def test_mapping_back_the_scaled_trajectory_recovers_the_maneuver():
    sat = SatelliteSpec(maneuver={"type": "circumnavigation", "radial_amplitude_m": 25, "along_track_centre_m": -40})
    lab = LabSpec(lab_axes=("cross_track", "-along_track", "radial"))
    sm = similarity_map(sat, lab)
    t = np.linspace(0.0, sat.maneuver_duration_s, 50)
    r, v, _ = sat.maneuver.kinematics(t, sat.mean_motion_rad_s, sat.maneuver_duration_s)
    lab_ref = sm.lab_reference(sat, sm.time_to_lab(t))
    np.testing.assert_allclose(sm.position_to_orbit(lab_ref["position_m"]), r, atol=1e-9)
    np.testing.assert_allclose(sm.velocity_to_orbit(lab_ref["velocity_m_s"]), v, atol=1e-12)


# --- the time-scale range ------------------------------------------------------------------------

def test_time_scale_minimum_is_where_the_first_quadrotor_limit_binds():
    base = {"satellite": {"maneuver": {"type": "circumnavigation", "radial_amplitude_m": 50, "cross_track_amplitude_m": 40}}}
    lam_min = mapped(base).time_scale_range.minimum
    assert lam_min is not None and lam_min > 0
    just_above = mapped({**base, "lab": {"time_scale": lam_min * (1 + 1e-6)}})
    just_below = mapped({**base, "lab": {"time_scale": lam_min * 0.99}})
    dynamic = {"horizontal_acceleration", "climb_acceleration", "descent_acceleration", "thrust", "tilt", "speed",
               "angular_acceleration"}
    assert not dynamic & {r.limit for r in just_above.reasons}
    assert dynamic & {r.limit for r in just_below.reasons}


def test_nothing_bounds_the_time_scale_of_station_keeping():
    result = mapped({"satellite": {"maneuver": {"type": "station_keeping"}}})
    assert result.time_scale_range.minimum is None
    assert result.quadrotor["speed"].required == 0.0


# --- infeasibility reasons: each one triggered by a spec built for it ----------------------------

def _circumnavigation(radial_m, cross_m, **lab):
    return {"satellite": {"altitude_km": 500.0, "maneuver": {"type": "circumnavigation", "radial_amplitude_m": radial_m,
                                                             "cross_track_amplitude_m": cross_m, "cross_track_phase_deg": 180}},
            "lab": {**BIG_ROOM, "max_speed_m_s": 50, **lab}}


def _lab_rate_for_radial_acceleration(radial_accel, radial_m, lam_l):
    return time_scale_for_lab_rate(math.sqrt(radial_accel / (radial_m * lam_l)))


FAST_ROTORS = {"preset": "os4", "rotor_speed_max_rad_s": 400.0}  # thrust-to-weight 3.2: descent binds before climb
REASON_SPECS = {
    # λ_L fixed at 2.8× what fits.
    "flight_volume": {"lab": {"length_scale": 0.05}},
    # λ_T fixed so the flight lasts 114 s against a 60 s budget.
    "flight_time_budget": {"lab": {"time_scale": 0.02}},
    # V-bar compressed into 4.4 s: 1.40 m/s² along x, above 0.7 g tan 10° = 1.21 but under the tilt limit.
    "horizontal_acceleration": {"satellite": {"maneuver": {"type": "v_bar_approach", "start_along_track_m": -100, "end_along_track_m": 0}},
                                "lab": {"flight_time_budget_s": math.sqrt(7.51 * 3.6 / 1.4)}},
    # V-bar over 36 m of a long hall in 25 s: 3.2 m/s against 2 m/s, accelerations small.
    "speed": {"satellite": {"maneuver": {"type": "v_bar_approach", "start_along_track_m": -100, "end_along_track_m": 0}},
              "lab": {"flight_time_budget_s": 25, "volume_min_m": [-20, -2, 0.3], "volume_max_m": [20, 2, 3]}},
    # R-bar in 2.1 s: 4.3 m/s² up, above 0.7 (U1max/m − g) = 3.55 but within U1max.
    "climb_acceleration": {"satellite": {"maneuver": {"type": "r_bar_approach", "start_radial_m": -100, "end_radial_m": 0}},
                           "lab": {"flight_time_budget_s": math.sqrt(7.51 * 2.43 / 4.3), "max_speed_m_s": 10}},
    # R-bar in 1.4 s on a strong quadrotor: 9 m/s² down, above 0.7 g.
    "descent_acceleration": {"satellite": {"maneuver": {"type": "r_bar_approach", "start_radial_m": -100, "end_radial_m": 0}},
                             "lab": {"flight_time_budget_s": math.sqrt(7.51 * 2.43 / 9.0), "max_speed_m_s": 10},
                             "vehicle": FAST_ROTORS},
    # 3-D circumnavigation, full capability allowed: 4.57 m/s² up together with 5 m/s² sideways needs
    # more than U1max although climb, horizontal acceleration and tilt are each within their limits.
    "thrust": _circumnavigation(10.0, 10.0 * 5 / 4.57, length_scale=0.1, emulation_tilt_limit_deg=60, capability_margin=1.0,
                                time_scale=_lab_rate_for_radial_acceleration(4.57, 10.0, 0.1)),
    # 3-D circumnavigation: 7.9 m/s² sideways while descending at 3.4 m/s² tilts 51° (> 50°)
    # although the horizontal acceleration alone is within 0.7 g tan 50°.
    "tilt": {**_circumnavigation(10.0, 10.0 * 7.9 / 3.4, length_scale=0.1, emulation_tilt_limit_deg=50,
                                 time_scale=_lab_rate_for_radial_acceleration(3.4, 10.0, 0.1)), "vehicle": FAST_ROTORS},
    # Cross-track swing of 1.5 mm at 25 rad/s: small tilt, fast tilting.
    "angular_acceleration": {"satellite": {"maneuver": {"type": "cross_track_oscillation", "amplitude_m": 40}},
                             "lab": {"length_scale": 1.5e-3 / 40, "time_scale": time_scale_for_lab_rate(25.0)}},
    # Pitched 30°: the quadrotor can hold only the yaw.
    "held_attitude": {"satellite": {"attitude": {"pitch_deg": 30}}},
    # V-bar with a 10 µN along-track thruster (the maneuver needs 84 µN).
    "satellite_thrust": {"satellite": {"maneuver": {"type": "v_bar_approach"}, "thrust_max_n": [1e-5, 1e-2, 1e-2]}},
    # 6U yawed 45°: ω × Iω about body z ≈ 2e-8 N·m against 1 nN·m of wheels.
    "satellite_torque": {"satellite": {"preset": "cubesat_6u", "attitude": {"yaw_deg": 45}, "torque_max_nm": 1e-9}},
}


@pytest.mark.parametrize("limit", sorted(REASON_SPECS))
def test_each_infeasibility_reason_is_triggered_by_its_spec_and_names_its_limit(limit):
    result = mapped(REASON_SPECS[limit])
    assert not result.feasible
    assert [r.limit for r in result.reasons] == [limit]
    reason = result.reasons[0]
    assert reason.message.startswith(limit + ":")
    assert reason.required > reason.available
    assert "%" in reason.message or "°" in reason.message
    check = {**result.quadrotor, **result.satellite_limits}[limit]
    assert not check.ok and check.required == reason.required


def test_reasons_cover_every_check():
    result = mapped({})
    assert set(REASON_SPECS) == set(result.quadrotor) | set(result.satellite_limits)


def test_several_violations_are_all_listed():
    result = mapped({"satellite": {"attitude": {"pitch_deg": 30}}, "lab": {"length_scale": 0.05, "time_scale": 0.02}})
    assert {r.limit for r in result.reasons} == {"held_attitude", "flight_volume", "flight_time_budget"}


def test_acceleration_reason_says_which_time_scale_would_fit():
    result = mapped(REASON_SPECS["horizontal_acceleration"])
    message = result.reasons[0].message
    assert "λ_T ≥" in message and "budget" in message
    fitting = float(message.split("λ_T ≥ ")[1].split(" ")[0])
    assert fitting > result.time_scale
    assert mapped({**REASON_SPECS["horizontal_acceleration"],
                   "lab": {"time_scale": fitting * 1.001, "flight_time_budget_s": 600}}).feasible


# --- satellite side -------------------------------------------------------------------------------

def test_thrust_profile_and_exceedance_intervals_of_a_v_bar_approach():
    spec = {"satellite": {"preset": "cubesat_3u", "maneuver": {"type": "v_bar_approach", "start_along_track_m": -100,
                                                               "end_along_track_m": 0}, "thrust_max_n": [5e-5, 1.0, 1.0]}}
    result = mapped(spec)
    sat = SatelliteSpec.model_validate(spec["satellite"])
    duration, n, mass = sat.maneuver_duration_s, sat.mean_motion_rad_s, sat.mass_kg
    # Along-track (body x in the level attitude): M ÿ, peak 7.513 M Δ / T² at τ = 0.211 and 0.789.
    peak_along = mass * 100.0 * 7.5132 / duration**2
    assert result.satellite.peak_thrust_body_n[0] == pytest.approx(peak_along, rel=1e-3)
    # Radial (body z): the Coriolis balance 2nM ẏ, peak at mid-course where ẏ = 2.1875 Δ / T.
    assert result.satellite.peak_thrust_body_n[2] == pytest.approx(2 * n * mass * 2.1875 * 100.0 / duration, rel=1e-4)
    intervals = [e for e in result.satellite.thrust_exceedances if e.axis == "x"]
    assert len(intervals) == 2
    first, second = intervals
    assert first.start_s < 0.211 * duration < first.end_s < 0.5 * duration < second.start_s < 0.789 * duration < second.end_s
    assert first.start_s + second.end_s == pytest.approx(duration, rel=2e-3)  # symmetric accelerate / brake
    assert result.reasons[0].limit == "satellite_thrust"


def test_station_keeping_needs_the_tidal_thrust():
    spec = SatelliteSpec(preset="cubesat_1u", altitude_km=400.0,
                         maneuver={"type": "station_keeping", "offset_m": [-30.0, -60.0, 10.0]})
    result = map_satellite(MappingRequest(satellite=spec))
    n, mass = spec.mean_motion_rad_s, spec.mass_kg
    force = np.array(result.satellite.thrust_lvlh_n)
    np.testing.assert_allclose(force, np.broadcast_to([3 * n * n * 30.0 * mass, 0.0, n * n * 10.0 * mass], force.shape),
                               rtol=1e-9, atol=1e-15)
    assert result.satellite.delta_v_m_s == pytest.approx(np.hypot(3 * n * n * 30.0, n * n * 10.0) * spec.maneuver_duration_s)


def test_natural_motions_need_no_thrust():
    for kind in ("circumnavigation", "cross_track_oscillation"):
        result = mapped({"satellite": {"maneuver": {"type": kind}, "thrust_max_n": 0.0}})
        assert result.satellite.delta_v_m_s == 0.0
        assert result.feasible


def test_attitude_hold_torque_of_a_pitched_satellite_is_the_gravity_gradient():
    pitch = math.radians(8.0)
    spec = SatelliteSpec(preset="cubesat_3u", attitude={"pitch_deg": 8.0}, torque_max_nm=1.0)
    result = map_satellite(MappingRequest(satellite=spec, lab=LabSpec(emulation_tilt_limit_deg=10)))
    inertia = np.diag(spec.inertia)
    n = spec.mean_motion_rad_s
    expected = 3 * n * n * abs(inertia[2] - inertia[0]) * abs(math.sin(pitch) * math.cos(pitch))
    assert np.abs(result.satellite.hold_torque_nm).max() == pytest.approx(expected, rel=1e-9)
    assert abs(result.satellite.hold_torque_nm[1]) == pytest.approx(expected, rel=1e-9)  # about the pitch axis
    assert result.attitude["unemulated_tilt_deg"] == pytest.approx(8.0)


def test_quadrotor_capability_of_os4():
    from sim_core.vehicle import PRESETS

    cap = quadrotor_capability(PRESETS["os4"], LabSpec(emulation_tilt_limit_deg=10.0, capability_margin=0.7))
    assert cap["horizontal_acceleration"] == pytest.approx(0.7 * 9.81 * math.tan(math.radians(10.0)))
    assert cap["climb_acceleration"] == pytest.approx(0.7 * (4 * 3.13e-5 * 278.0**2 / 0.65 - 9.81))
    assert cap["descent_acceleration"] == pytest.approx(0.7 * 9.81)
    assert cap["tilt"] == 10.0 and cap["thrust"] == pytest.approx(4 * 3.13e-5 * 278.0**2)
    hover_sq = 0.65 * 9.81 / (4 * 3.13e-5)
    assert cap["angular_acceleration"] == pytest.approx(0.7 * 2 * 0.23 * 3.13e-5 * (278.0**2 - hover_sq) / 7.5e-3)
