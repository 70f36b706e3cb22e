"""Thrust-priority control allocation: yaw given up first, thrust kept, hover authority as the design limit."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_core.controllers.bryson import effective_input_limits
from sim_core.mixer import hover_torque_authority, inputs_to_rotor_speeds, rotor_speeds_to_inputs
from sim_core.scenario import Scenario
from sim_core.simulate import DELIVERED_COLUMNS, simulate
from sim_core.vehicle import PRESETS

OS4 = PRESETS["os4"]


def delivered(u):
    omega, saturated = inputs_to_rotor_speeds(np.asarray(u, dtype=float), OS4)
    return rotor_speeds_to_inputs(omega, OS4), bool(saturated), omega


def test_hover_authority_closed_form():
    hover = OS4.weight_n / (4 * OS4.thrust_coefficient)
    delta = OS4.rotor_speed_max_rad_s**2 - hover          # nearer limit for the OS4
    roll, yaw = hover_torque_authority(OS4)
    assert roll == pytest.approx(2 * OS4.arm_length_m * OS4.thrust_coefficient * delta, rel=1e-12)
    assert yaw == pytest.approx(4 * OS4.drag_coefficient * delta, rel=1e-12)
    assert roll == pytest.approx(0.379, abs=5e-4) and yaw == pytest.approx(0.079, abs=5e-4)
    limits = effective_input_limits(OS4)
    assert limits[2] == limits[3] == pytest.approx(roll) and limits[4] == pytest.approx(yaw)
    # Exactly the authority at hover thrust is delivered without any limit binding; a little more is not.
    got, saturated, _ = delivered([OS4.weight_n, roll * (1 - 1e-9), 0, 0])
    assert not saturated and got == pytest.approx([OS4.weight_n, roll, 0, 0], abs=1e-6)
    assert delivered([OS4.weight_n, 0, 0, yaw * 1.01])[1]


@settings(max_examples=60, deadline=None)
@given(st.floats(0.5, 9.0), st.floats(-0.2, 0.2), st.floats(-0.2, 0.2), st.floats(-0.05, 0.05))
def test_inside_the_range_the_mixer_is_inverted_exactly(u1, u2, u3, u4):
    squares = np.linalg.solve(np.array([[1, 1, 1, 1], [0, 1, 0, -1], [-1, 0, 1, 0], [1, -1, 1, -1]], dtype=float)
                              * np.array([[OS4.thrust_coefficient], [OS4.arm_length_m * OS4.thrust_coefficient],
                                          [OS4.arm_length_m * OS4.thrust_coefficient], [OS4.drag_coefficient]]),
                              [u1, u2, u3, u4])
    got, saturated, _ = delivered([u1, u2, u3, u4])
    if np.all((squares >= 0) & (squares <= OS4.rotor_speed_max_rad_s**2)):
        assert not saturated
        np.testing.assert_allclose(got, [u1, u2, u3, u4], rtol=1e-9, atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(st.floats(3.0, 8.0), st.floats(-0.15, 0.15), st.floats(-0.15, 0.15), st.floats(-2.0, 2.0))
def test_a_yaw_demand_never_costs_thrust_or_roll_pitch(u1, u2, u3, u4):
    """Whenever thrust and roll/pitch alone fit, they are delivered exactly and yaw keeps its sign,
    shrunk only as far as the speed limits need (one rotor then sits at a limit)."""
    base, base_saturated, _ = delivered([u1, u2, u3, 0.0])
    if base_saturated:
        return
    got, saturated, omega = delivered([u1, u2, u3, u4])
    np.testing.assert_allclose(got[:3], [u1, u2, u3], rtol=1e-9, atol=1e-12)
    assert got[3] * np.sign(u4) >= -1e-12 and abs(got[3]) <= abs(u4) * (1 + 1e-9) + 1e-12
    if saturated:
        hi = OS4.rotor_speed_max_rad_s**2
        at_limit = np.isclose(omega**2, hi, rtol=1e-9) | np.isclose(omega**2, 0.0, atol=1e-9 * hi)
        assert at_limit.any()
    else:
        assert got[3] == pytest.approx(u4, rel=1e-9, abs=1e-15)


def test_roll_beyond_the_speed_range_moves_thrust_then_scales_roll():
    # Roll the rotors can make only at a higher collective: thrust rises, roll is kept.
    roll_max = OS4.arm_length_m * OS4.thrust_coefficient * OS4.rotor_speed_max_rad_s**2
    got, saturated, _ = delivered([0.5, 0.5 * roll_max, 0.0, 0.0])
    assert saturated and got[1] == pytest.approx(0.5 * roll_max, rel=1e-9) and got[0] > 0.5
    # More roll than the whole range: scaled down to the range, pitch alike.
    got, saturated, _ = delivered([OS4.weight_n, 2 * roll_max, 0.0, 0.0])
    assert saturated and got[1] == pytest.approx(roll_max, rel=1e-9)


def test_heading_step_at_hover_keeps_altitude_and_thrust():
    """90° heading step at hover: |z - z_ref| < 5 mm and the delivered U1 never below the weight
    (before thrust priority the per-rotor clipping let U1 fall to 5.73 N and the vehicle dipped 2.8 cm)."""
    q = (math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4))
    for controller in ("lqr", "integral_lqr", "fuzzy"):
        # Instant motors: the claim is the mixer's (its commands never give up thrust for yaw); with the
        # preset's 0.05 s lag the rotors pass through speeds that deliver up to 1.7 % less (issue 24).
        scenario = Scenario.model_validate({"controller": {"type": controller}, "duration_s": 5.0,
                                            "vehicle": {"preset": "os4", "motor_time_constant_s": 0.0},
                                            "reference": {"type": "attitude_step", "at_s": 1.0, "quaternion": q}})
        run = simulate(scenario)
        columns, table = run.extended_series()
        col = {name: table[:, j] for j, name in enumerate(columns)}
        assert np.max(np.abs(col["z"] - col["z_ref"])) < 5e-3
        assert col["u1_delivered"].min() >= scenario.plant_vehicle.weight_n * (1 - 1e-9)
        assert abs(col["u4"]).max() > 0.9 * hover_torque_authority(OS4)[1]   # the step does ask for full yaw


def test_delivered_columns_are_the_rotor_speeds_forces():
    run = simulate(Scenario.model_validate({"controller": {"type": "pd"}, "duration_s": 1.0,
                                            "initial_state": {"position_m": (0.5, 0.0, -0.2)}}))
    columns, table = run.extended_series()
    start = columns.index(DELIVERED_COLUMNS[0])
    assert columns[start:start + 4] == DELIVERED_COLUMNS
    np.testing.assert_allclose(table[:, start:start + 4],
                               rotor_speeds_to_inputs(run.states[:, 13:17], run.scenario.plant_vehicle), rtol=1e-12)
