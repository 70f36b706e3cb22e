"""The export's safety envelope takes the thrust the rotors must give with the vehicle's drag of the
motion, as the mapping's checks do (issue 24 left it out of the envelope): ``f = a + g e3 + D(v)/m``.

The reference is the plant's own aerodynamic force (``aerodynamic_wrench``) on the controllers'
attitude, iterated to its fixed point sample by sample in the test (tests/test_satellite_mapping_drag.py).
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_core.flight.envelope import check_envelope
from sim_core.satellite.mapping import quadrotor_capability
from sim_core.satellite.specification import LabSpec
from sim_core.vehicle import GRAVITY_M_S2, IDEAL_OVERRIDES, vehicle_from_preset
from test_satellite_mapping_drag import ANISOTROPIC, _plant_specific_thrust

G = GRAVITY_M_S2
LAB = LabSpec()


def _values(report):
    return {c.name: c.value for c in report.checks}


def _flight(data, samples):
    a = np.array(data.draw(st.lists(st.lists(st.floats(-2.0, 2.0), min_size=3, max_size=3), min_size=samples,
                                    max_size=samples)))
    v = np.array(data.draw(st.lists(st.lists(st.floats(-2.5, 2.5), min_size=3, max_size=3), min_size=samples,
                                    max_size=samples)))
    yaw = np.array(data.draw(st.lists(st.floats(-math.pi, math.pi), min_size=samples, max_size=samples)))
    return a, v, yaw


@settings(max_examples=40, deadline=None)
@given(data=st.data(), samples=st.integers(1, 6))
def test_the_envelopes_thrust_tilt_and_accelerations_include_the_plants_drag(data, samples):
    a, v, yaw = _flight(data, samples)
    t = np.linspace(0.0, 1.0, samples)
    p = np.zeros((samples, 3)) + [0.0, 0.0, 1.0]
    report = check_envelope(t, p, v, a, LAB, ANISOTROPIC, yaw_rad=yaw)
    f = np.array([_plant_specific_thrust(ANISOTROPIC, a[k:k + 1], v[k:k + 1], float(yaw[k]))[0]
                  for k in range(samples)])
    got = _values(report)
    expected = {"tilt": float(np.degrees(np.arctan2(np.linalg.norm(f[:, :2], axis=1), f[:, 2])).max()),
                "thrust.max": float(ANISOTROPIC.mass_kg * np.linalg.norm(f, axis=1).max()),
                "thrust.min": float(ANISOTROPIC.mass_kg * np.linalg.norm(f, axis=1).min()),
                "horizontal_acceleration": float(np.linalg.norm(f[:, :2], axis=1).max()),
                "climb_acceleration": max(0.0, float((f[:, 2] - G).max())),
                "descent_acceleration": max(0.0, float((G - f[:, 2]).max()))}
    for name, value in expected.items():
        assert got[name] == pytest.approx(value, rel=1e-9, abs=1e-9), name


def test_a_vehicle_without_aerodynamics_is_checked_on_a_plus_g_as_before():
    ideal = vehicle_from_preset("os4", IDEAL_OVERRIDES)
    assert not ideal.has_aerodynamics
    rng = np.random.default_rng(3)
    a, v = rng.uniform(-2, 2, (20, 3)), rng.uniform(-2, 2, (20, 3))
    t, p = np.linspace(0, 1, 20), np.zeros((20, 3)) + [0, 0, 1]
    f = a + [0.0, 0.0, G]
    got = _values(check_envelope(t, p, v, a, LAB, ideal, yaw_rad=rng.uniform(-3, 3, 20)))
    assert got["horizontal_acceleration"] == float(np.linalg.norm(a[:, :2], axis=1).max())
    assert got["tilt"] == float(np.degrees(np.arctan2(np.linalg.norm(f[:, :2], axis=1), f[:, 2])).max())
    assert got["thrust.max"] == float(ideal.mass_kg * np.linalg.norm(f, axis=1).max())


def test_a_steady_cruise_needs_thrust_against_its_drag_and_says_so():
    """2 m/s at constant velocity: no acceleration, but the rotors must tilt into the drag. With a
    horizontal capability below that drag the envelope refuses the flight, naming the drag."""
    t = np.linspace(0.0, 2.0, 201)
    v = np.tile([2.0, 0.0, 0.0], (201, 1))
    p = np.column_stack([2.0 * t - 2.0, np.zeros(201), np.ones(201)])
    a = np.zeros((201, 3))
    report = check_envelope(t, p, v, a, LAB, ANISOTROPIC)
    checks = {c.name: c for c in report.checks}
    drag = _plant_specific_thrust(ANISOTROPIC, a[:1], v[:1], 0.0)[0]
    assert checks["horizontal_acceleration"].value == pytest.approx(math.hypot(drag[0], drag[1]), rel=1e-9)
    assert checks["horizontal_acceleration"].value > 0.05  # the drag of 2 m/s, where a + g e3 saw none
    assert checks["tilt"].value > 0.3
    assert "with the drag of the motion" in checks["horizontal_acceleration"].reason
    capability = quadrotor_capability(ANISOTROPIC, LAB)["horizontal_acceleration"]
    tight = LAB.model_copy(update={"capability_margin": LAB.capability_margin
                                   * 0.5 * checks["horizontal_acceleration"].value / capability})
    refused = {c.name: c for c in check_envelope(t, p, v, a, tight, ANISOTROPIC).violations}
    assert "horizontal_acceleration" in refused and "drag" in refused["horizontal_acceleration"].reason
