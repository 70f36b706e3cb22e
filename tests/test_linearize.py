"""Hover linearisation: analytic A, B against finite differences of the compiled nonlinear dynamics."""
import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_core.controllers.lqr import controllability_rank, lqr_gain
from sim_core.errors import ParameterError
from sim_core.linearize import (STATE_ORDER, Z_P, Z_Q, Z_Q1, Z_Q2, Z_Q3, Z_R, Z_U, Z_V, Z_W, Z_X, Z_Y, Z_Z,
                                hover_linearization, numerical_linearization, state_from_zeta, zeta_from_state)
from sim_core.vehicle import GRAVITY_M_S2, PRESETS

OS4 = PRESETS["os4"]
# Off-diagonal inertia and body drag exercise the general terms of A and B.
SKEWED = dataclasses.replace(OS4, name="skewed", body_drag_n_s_m=(0.1, 0.2, 0.3),
                             inertia_kgm2=((7.5e-3, 1e-4, -2e-4), (1e-4, 8e-3, 3e-4), (-2e-4, 3e-4, 1.3e-2)))


@settings(max_examples=25, deadline=None)
@given(yaw=st.floats(-3.0, 3.0), attitude=st.sampled_from(["relative", "inertial"]),
       vehicle=st.sampled_from([OS4, SKEWED]))
def test_analytic_jacobians_match_finite_differences(yaw, attitude, vehicle):
    lin = hover_linearization(vehicle, yaw, attitude)
    a_num, b_num = numerical_linearization(vehicle, yaw, attitude)
    assert np.max(np.abs(lin.A - a_num)) < 1e-6
    assert np.max(np.abs(lin.B - b_num)) < 1e-6


@pytest.mark.parametrize("yaw", [0.0, 2.0])
def test_small_vehicle_jacobians_match_relative_to_their_size(yaw):
    cf = PRESETS["crazyflie"]
    lin = hover_linearization(cf, yaw)
    a_num, b_num = numerical_linearization(cf, yaw)
    assert np.max(np.abs(lin.A - a_num)) < 1e-6
    assert np.max(np.abs(lin.B - b_num)) < 1e-9 * np.max(np.abs(lin.B))


def test_hover_at_heading_zero_is_the_papers_model():
    # The paper's model has no aerodynamics: the preset's rotor drag and inflow are taken off
    # (tests/test_aerodynamics.py checks the terms they add).
    ideal = dataclasses.replace(OS4, rotor_drag_coefficient_kg_rad=0.0, inflow_coefficient_kg_rad=0.0)
    lin = hover_linearization(ideal, 0.0)
    g = GRAVITY_M_S2
    expected = np.zeros((12, 12))
    expected[Z_Q1, Z_P] = expected[Z_Q2, Z_Q] = expected[Z_Q3, Z_R] = 0.5
    expected[Z_X, Z_U] = expected[Z_Y, Z_V] = expected[Z_Z, Z_W] = 1.0
    expected[Z_U, Z_Q2] = 2 * g     # pitch forward (q2 > 0) accelerates along +x
    expected[Z_V, Z_Q1] = -2 * g    # roll right (q1 > 0) accelerates along -y
    np.testing.assert_allclose(lin.A, expected, atol=1e-15)
    assert lin.B[Z_W, 0] == pytest.approx(1 / OS4.mass_kg)
    assert lin.B[Z_P, 1] == pytest.approx(1 / 7.5e-3)
    assert lin.B[Z_R, 3] == pytest.approx(1 / 1.3e-2)
    assert lin.state_order == STATE_ORDER
    # The two readings coincide at heading 0.
    np.testing.assert_array_equal(lin.A, hover_linearization(ideal, 0.0, "inertial").A)


def test_heading_rotates_the_horizontal_coupling():
    psi = 0.8
    lin = hover_linearization(OS4, psi)
    g = GRAVITY_M_S2
    tilt_block = lin.A[np.ix_([Z_U, Z_V], [Z_Q1, Z_Q2])]
    np.testing.assert_allclose(tilt_block, 2 * g * np.array([[math.sin(psi), math.cos(psi)],
                                                             [-math.cos(psi), math.sin(psi)]]), atol=1e-14)


@settings(max_examples=30, deadline=None)
@given(yaw=st.floats(-3.0, 3.0), seed=st.integers(0, 10_000), attitude=st.sampled_from(["relative", "inertial"]))
def test_zeta_state_maps_are_inverse(yaw, seed, attitude):
    rng = np.random.default_rng(seed)
    zeta = rng.normal(scale=0.1, size=(5, 12))
    if attitude == "inertial":
        # Near hover at this heading, where q0 = cos(yaw/2) stays the positive root.
        zeta[:, list((Z_Q1, Z_Q2, Z_Q3))] *= 0.01 * math.cos(yaw / 2)
        zeta[:, Z_Q3] += math.sin(yaw / 2)
    x = state_from_zeta(zeta, yaw, attitude)
    np.testing.assert_allclose(np.linalg.norm(x[:, 6:10], axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(zeta_from_state(x, yaw, attitude), zeta, atol=1e-12)


@pytest.mark.parametrize("yaw", [0.0, 1.0, -2.5, math.pi])
def test_relative_reading_is_controllable_at_every_heading(yaw):
    lin = hover_linearization(OS4, yaw)
    assert controllability_rank(lin.A, lin.B) == 12


def test_inertial_reading_loses_yaw_at_heading_pi_and_the_design_is_refused():
    lin = hover_linearization(OS4, math.pi, "inertial")
    assert controllability_rank(lin.A, lin.B) == 11
    with pytest.raises(ParameterError, match="not controllable.*rank 11 of 12.*q3"):
        lqr_gain(lin.A, lin.B, np.eye(12), np.eye(4), STATE_ORDER)


def test_bad_arguments_name_the_field():
    with pytest.raises(ParameterError, match="attitude"):
        hover_linearization(OS4, 0.0, "euler")
    with pytest.raises(ParameterError, match="yaw_rad"):
        hover_linearization(OS4, float("nan"))
    with pytest.raises(ParameterError, match="yaw_rad"):
        state_from_zeta(np.zeros(12), 4.0, "inertial")
