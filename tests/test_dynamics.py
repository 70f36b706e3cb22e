"""Physics of the plant against invariants and closed forms."""
import numpy as np
import pytest

from sim_core import quaternion as quat
from sim_core.dynamics import state_derivative
from sim_core.mixer import rotor_speeds_to_inputs
from sim_core.scenario import Scenario
from sim_core.simulate import simulate
from sim_core.vehicle import GRAVITY_M_S2


def hover_state():
    x = np.zeros((1, 13))
    x[0, 6] = 1.0
    return x


def test_open_loop_at_hover_speed_stays_put():
    run = simulate(Scenario(controller={"type": "open_loop"}, initial_state={"position_m": (0.3, -0.2, 1.0)}))
    drift = np.abs(run.states[:, :3] - run.states[0, :3]).max()
    assert drift < 1e-6
    assert run.metrics["diverged"] is False


def test_free_fall_follows_closed_form():
    # In vacuum: the preset's parasitic drag would slow the fall (tests/test_aerodynamics.py).
    scenario = Scenario(controller={"type": "open_loop", "rotor_speeds_rad_s": (0, 0, 0, 0)},
                        vehicle={"preset": "os4", "parasitic_drag_n_s2_m2": (0.0, 0.0, 0.0)},
                        initial_state={"position_m": (0, 0, 100.0), "rotor_speeds_rad_s": (0, 0, 0, 0)},
                        duration_s=4.0, divergence={"max_distance_m": 1e4})
    run = simulate(scenario)
    t = run.time_s
    np.testing.assert_allclose(run.states[:, 2], 100.0 - 0.5 * GRAVITY_M_S2 * t**2, atol=1e-9)
    np.testing.assert_allclose(run.states[:, 5], -GRAVITY_M_S2 * t, atol=1e-9)


def test_torque_free_tumbling_conserves_energy_and_momentum(os4):
    inertia = np.diag([7.5e-3, 9.0e-3, 1.3e-2])  # asymmetric so the motion is not trivial
    scenario = Scenario(
        vehicle={"preset": "os4", "inertia_kgm2": (7.5e-3, 9.0e-3, 1.3e-2)},
        controller={"type": "open_loop", "rotor_speeds_rad_s": (0, 0, 0, 0)},
        initial_state={"body_rates_rad_s": (0.3, 2.0, 0.4), "rotor_speeds_rad_s": (0, 0, 0, 0),
                       "position_m": (0, 0, 1000.0)},
        duration_s=10.0, physics_rate_hz=1000, control_rate_hz=100,
        divergence={"max_distance_m": 1e4},
    )
    run = simulate(scenario)
    w = run.states[:, 10:13]
    q = run.states[:, 6:10]
    energy = 0.5 * np.einsum("ni,ij,nj->n", w, inertia, w)
    # Angular momentum in the inertial frame is conserved as a vector, so also in magnitude.
    h_inertial = quat.rotate(q, w @ inertia.T)
    assert np.abs(energy / energy[0] - 1).max() < 1e-6
    assert np.abs(np.linalg.norm(h_inertial, axis=1) / np.linalg.norm(h_inertial[0]) - 1).max() < 1e-6
    assert np.abs(h_inertial - h_inertial[0]).max() / np.linalg.norm(h_inertial[0]) < 1e-6
    assert np.abs(np.linalg.norm(q, axis=1) - 1).max() < 1e-9
    assert np.ptp(w[:, 1]) > 0.1  # it really tumbles


def test_pure_yaw_torque(os4):
    h = os4.hover_rotor_speed_rad_s
    omega = np.array([[h + 5, h - 5, h + 5, h - 5]])
    u = rotor_speeds_to_inputs(omega, os4)[0]
    assert abs(u[1]) < 1e-12 and abs(u[2]) < 1e-12
    dx = state_derivative(hover_state(), omega, os4)[0]
    assert dx[12] == pytest.approx(u[3] / os4.inertia[2, 2], rel=1e-12)
    assert dx[10] == pytest.approx(0.0, abs=1e-12) and dx[11] == pytest.approx(0.0, abs=1e-12)


def test_gyroscopic_torque_sign(os4):
    # Rotors 2, 4 (counter-clockwise, spin +z) faster: Ω_r > 0; rolling at ωx gives
    # τ_gyro = -J_r Ω_r (ω × e3) = -J_r Ω_r (0, -ωx, 0) = (0, +J_r Ω_r ωx, 0).
    a, c = 200.0, 240.0
    omega = np.array([[a, c, a, c]])
    x = hover_state()
    x[0, 10] = 0.5
    dx = state_derivative(x, omega, os4)[0]
    omega_r = 2 * c - 2 * a
    expected = os4.rotor_inertia_kgm2 * omega_r * 0.5 / os4.inertia[1, 1]
    assert dx[11] == pytest.approx(expected, rel=1e-12)
    assert expected > 0


def test_thrust_acts_along_body_z(os4):
    x = hover_state()
    x[0, 6:10] = quat.from_euler_zyx(0.0, 0.0, 0.3)  # rolled +0.3 rad about x: body z tilts to -y
    h = os4.hover_rotor_speed_rad_s
    dx = state_derivative(x, np.full((1, 4), h), os4)[0]
    g = GRAVITY_M_S2
    np.testing.assert_allclose(dx[3:6], [0.0, -g * np.sin(0.3), g * np.cos(0.3) - g], atol=1e-12)


def test_linear_drag_against_wind(os4):
    from sim_core.vehicle import vehicle_from_preset

    # The linear body drag alone (the preset's rotor drag, inflow and parasitic drag off).
    v = vehicle_from_preset("os4", {"body_drag_n_s_m": (0.2, 0.2, 0.4), "rotor_drag_coefficient_kg_rad": 0.0,
                                    "inflow_coefficient_kg_rad": 0.0, "parasitic_drag_n_s2_m2": (0.0, 0.0, 0.0)})
    h = v.hover_rotor_speed_rad_s
    dx = state_derivative(hover_state(), np.full((1, 4), h), v, wind_m_s=[[2.0, 0.0, -1.0]])[0]
    np.testing.assert_allclose(dx[3:6], [0.2 * 2.0 / v.mass_kg, 0.0, 0.4 * -1.0 / v.mass_kg], atol=1e-12)


def test_external_force_and_torque(os4):
    h = os4.hover_rotor_speed_rad_s
    dx = state_derivative(hover_state(), np.full((1, 4), h), os4, force_n=[[0.65, 0, 0]], torque_nm=[[0, 0, 0.013]])[0]
    assert dx[3] == pytest.approx(1.0)
    assert dx[12] == pytest.approx(1.0)


def test_motor_lag_is_first_order():
    tau = 0.05
    h = 225.6778925418009
    scenario = Scenario(
        vehicle={"preset": "os4", "motor_time_constant_s": tau},
        controller={"type": "open_loop", "rotor_speeds_rad_s": (h * 1.05,) * 4},
        initial_state={"rotor_speeds_rad_s": (h,) * 4}, duration_s=0.5,
    )
    run = simulate(scenario)
    t = run.time_s
    expected = h * 1.05 - 0.05 * h * np.exp(-t / tau)
    np.testing.assert_allclose(run.states[:, 13], expected, rtol=1e-7)
