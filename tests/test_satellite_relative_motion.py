"""Clohessy–Wiltshire relative motion: closed form, numerical propagation, two-body check, maneuvers."""
import math

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_core.errors import ParameterError
from sim_core.satellite.maneuvers import MANEUVER_TYPES, septic_smoothstep
from sim_core.satellite.relative_motion import (cw_control_acceleration, cw_free_motion, cw_propagate,
                                                cw_state_transition, cw_system_matrix, inertial_to_lvlh,
                                                lvlh_to_inertial, circular_target_state, mean_motion_rad_s,
                                                orbit_radius_m, orbital_period_s, two_body_relative_motion)
from sim_core.satellite.specification import SatelliteSpec


def test_mean_motion_of_a_known_orbit():
    # ISS-like 400 km circular orbit: about 92.6 minutes.
    assert orbital_period_s(400.0) / 60.0 == pytest.approx(92.56, abs=0.01)
    assert mean_motion_rad_s(400.0) == pytest.approx(math.sqrt(3.986004418e14 / (6778.137e3) ** 3), rel=1e-12)


def test_mean_motion_refuses_sub_orbital_altitudes():
    with pytest.raises(ParameterError) as err:
        mean_motion_rad_s(99.0)
    assert err.value.field == "altitude_km"


def test_state_transition_is_the_matrix_exponential():
    n = mean_motion_rad_s(500.0)
    a = cw_system_matrix(n)
    for t in (1.0, 700.0, 3000.0, 5677.0):
        np.testing.assert_allclose(cw_state_transition(n, t), scipy.linalg.expm(a * t), rtol=1e-10, atol=1e-10)


@settings(max_examples=15, deadline=None)
@given(altitude=st.floats(200.0, 2000.0),
       position=st.lists(st.floats(-500.0, 500.0), min_size=3, max_size=3),
       velocity=st.lists(st.floats(-0.5, 0.5), min_size=3, max_size=3))
def test_closed_form_equals_numerical_integration_over_one_orbit(altitude, position, velocity):
    n = mean_motion_rad_s(altitude)
    state0 = np.array(position + velocity)
    if np.linalg.norm(state0[:3]) < 1e-3 and np.linalg.norm(state0[3:]) < 1e-6:
        state0[0] = 1.0
    t = np.linspace(0.0, 2 * math.pi / n, 97)
    closed = cw_free_motion(n, state0, t)
    numeric = cw_propagate(n, state0, t, rtol=1e-13, atol=1e-13)
    # Relative to the motion's size: metres for positions, the larger of the peak speed and n × size for velocities.
    size = np.abs(closed[:, :3]).max()
    speed = max(np.abs(closed[:, 3:]).max(), n * size)
    assert np.abs(closed[:, :3] - numeric[:, :3]).max() / size < 1e-9
    assert np.abs(closed[:, 3:] - numeric[:, 3:]).max() / speed < 1e-9


def test_natural_circumnavigation_closes_after_one_period_with_a_2_to_1_ellipse():
    spec = SatelliteSpec(altitude_km=500.0, maneuver={"type": "circumnavigation", "radial_amplitude_m": 30.0,
                                                      "phase_deg": 37.0})
    n = spec.mean_motion_rad_s
    period = spec.orbital_period_s
    r, v, _ = spec.maneuver.kinematics(np.zeros(1), n, period)
    state0 = np.concatenate([r[0], v[0]])
    t = np.linspace(0.0, period, 4001)
    track = cw_propagate(n, state0, t)  # the dynamics, not the maneuver's own formula
    np.testing.assert_allclose(track[-1], state0, atol=1e-6 * 30.0)
    radial = np.ptp(track[:, 0])
    along = np.ptp(track[:, 1])
    assert radial == pytest.approx(60.0, rel=1e-5)
    assert along / radial == pytest.approx(2.0, rel=1e-5)
    # It stays bounded: no secular along-track drift over three orbits.
    three = cw_free_motion(n, state0, np.linspace(0.0, 3 * period, 301))
    assert np.abs(three[:, 1]).max() <= 2 * 30.0 * (1 + 1e-9)


def test_lvlh_inertial_round_trip():
    target = circular_target_state(500.0)
    rel = np.array([12.0, -40.0, 7.0, 0.01, -0.02, 0.003])
    np.testing.assert_allclose(inertial_to_lvlh(target, lvlh_to_inertial(target, rel)), rel, atol=1e-9)


@pytest.mark.parametrize("name, state", [
    ("circumnavigation, 100 m along-track", lambda n: [50.0, 0.0, 0.0, 0.0, -2 * n * 50.0, 0.0]),
    ("V-bar station 100 m ahead", lambda n: [0.0, 100.0, 0.0, 0.0, 0.0, 0.0]),
    ("cross-track 100 m", lambda n: [0.0, 0.0, 100.0, 0.0, 0.0, 0.0]),
])
def test_cw_matches_two_body_propagation_for_100_m_in_leo(name, state):
    """CW against target and chaser each propagated by two-body motion, one orbit at 500 km.

    CW drops terms of second order in ρ/a. The largest effect: a rectilinear offset ρ lies
    δ = ρ²/(2a) above the target's orbit, and CW turns a radial offset δ into an along-track drift
    of 12π δ per orbit (y = 6(sin nt − nt) x0), so the expected bound is 6π ρ²/a (2.74 cm for
    ρ = 100 m at a = 6878 km). Measured: circumnavigation 3.4 mm, V-bar station 2.74 cm (the
    bound itself), cross-track 1.37 cm.
    """
    altitude = 500.0
    n = mean_motion_rad_s(altitude)
    s0 = np.array(state(n))
    t = np.linspace(0.0, 2 * math.pi / n, 200)
    exact = two_body_relative_motion(altitude, s0, t)
    linear = cw_free_motion(n, s0, t)
    rho = np.linalg.norm(linear[:, :3], axis=1).max()
    bound = 6 * math.pi * rho**2 / orbit_radius_m(altitude)
    diff = np.linalg.norm(exact[:, :3] - linear[:, :3], axis=1).max()
    assert rho == pytest.approx(100.0, rel=1e-3)
    assert diff <= 1.05 * bound
    assert diff > 1e-4  # the comparison is real: the two models do differ at second order


def test_septic_smoothstep_is_rest_to_rest():
    s, ds, dds = septic_smoothstep(np.array([0.0, 0.5, 1.0]))
    np.testing.assert_allclose(s, [0.0, 0.5, 1.0])
    np.testing.assert_allclose(ds[[0, 2]], 0.0)
    np.testing.assert_allclose(dds, 0.0, atol=1e-12)
    # s' and s'' are the derivatives of s.
    tau = np.linspace(0.0, 1.0, 20001)
    s, ds, dds = septic_smoothstep(tau)
    np.testing.assert_allclose(np.gradient(s, tau)[1:-1], ds[1:-1], atol=1e-6)
    np.testing.assert_allclose(np.gradient(ds, tau)[1:-1], dds[1:-1], atol=1e-5)


@pytest.mark.parametrize("maneuver", [cls().model_dump() for cls in MANEUVER_TYPES], ids=lambda m: m["type"])
def test_each_maneuver_is_reproduced_by_cw_with_its_required_thrust(maneuver):
    """Propagating CW numerically with the maneuver's reported thrust flies the maneuver's kinematics."""
    spec = SatelliteSpec(altitude_km=450.0, maneuver=maneuver, duration_s=4000.0)
    n = spec.mean_motion_rad_s
    t = np.linspace(0.0, 4000.0, 81)
    r, v, a = spec.maneuver.kinematics(t, n, 4000.0)

    def thrust(time):
        rr, vv, aa = spec.maneuver.kinematics(np.array([time]), n, 4000.0)
        return cw_control_acceleration(n, rr, vv, aa)[0]

    flown = cw_propagate(n, np.concatenate([r[0], v[0]]), t, control_acceleration=thrust, rtol=1e-11, atol=1e-10)
    scale = np.abs(r).max()
    assert np.abs(flown[:, :3] - r).max() < 1e-7 * scale
    # The kinematics are consistent: v = dr/dt and a = dv/dt.
    fine = np.linspace(0.0, 4000.0, 8001)
    rf, vf, af = spec.maneuver.kinematics(fine, n, 4000.0)
    for x, dx in ((rf, vf), (vf, af)):
        np.testing.assert_allclose(np.gradient(x, fine, axis=0, edge_order=2), dx, atol=1e-5 * np.abs(dx).max() + 1e-15)
    if maneuver["type"] in ("circumnavigation", "cross_track_oscillation"):
        u = cw_control_acceleration(n, r, v, a)
        assert np.abs(u).max() < 1e-12 * n * n * scale * 10
