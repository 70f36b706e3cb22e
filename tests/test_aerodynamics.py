"""Rotor aerodynamics, motor lag and shaft power of the plant against closed forms and RotorPy.

The closed forms always run; the comparison with RotorPy 3.0.0's ``Multirotor`` (its aerodynamics
on: rotor drag, induced inflow, parasitic drag, motor lag) runs where ``rotorpy`` is importable.
"""
import importlib.util
import math

import numpy as np
import pytest
from scipy.optimize import fsolve

from sim_core import quaternion as quat
from sim_core.linearize import hover_linearization, numerical_linearization
from sim_core.scenario import Scenario
from sim_core.simulate import simulate
from sim_core.vehicle import GRAVITY_M_S2, PRESETS, vehicle_from_preset

CRAZYFLIE = PRESETS["crazyflie"]


def test_presets_carry_the_published_aerodynamics_and_motor_lag():
    # RotorPy's crazyflie_params (Förster 2015 identification): k_d, k_z, τ_m.
    assert CRAZYFLIE.rotor_drag_coefficient_kg_rad == 1.025e-6
    assert CRAZYFLIE.inflow_coefficient_kg_rad == 7.553e-7
    assert CRAZYFLIE.motor_time_constant_s == 0.072
    for vehicle in PRESETS.values():
        assert vehicle.has_aerodynamics and vehicle.motor_time_constant_s > 0


def _drift_scenario(wind, duration=3.0):
    return Scenario(vehicle="crazyflie", controller={"type": "open_loop"}, duration_s=duration,
                    disturbances={"wind_m_s": wind}, initial_state={"position_m": (0, 0, 1.0)},
                    physics_rate_hz=1000, control_rate_hz=100)


def test_hovering_vehicle_drifts_with_the_wind_as_the_rotor_drag_predicts():
    # Level, rotors at hover speed: only the four H-forces act horizontally, m v̇ = 4 k_d Ω_h (w - v),
    # so v = w (1 - exp(-t/τ)) with τ = m / (4 k_d Ω_h) and the steady drift speed is the wind's.
    wind = 3.0
    run = simulate(_drift_scenario((wind, 0.0, 0.0)))
    tau = CRAZYFLIE.mass_kg / (4.0 * CRAZYFLIE.rotor_drag_coefficient_kg_rad * CRAZYFLIE.hover_rotor_speed_rad_s)
    t = run.time_s
    np.testing.assert_allclose(run.states[:, 3], wind * (1.0 - np.exp(-t / tau)), rtol=0, atol=1e-9)
    np.testing.assert_allclose(run.states[:, 0], wind * (t - tau * (1.0 - np.exp(-t / tau))), rtol=0, atol=1e-9)
    np.testing.assert_allclose(run.states[:, 1:3] - run.states[0, 1:3], 0.0, atol=1e-9)
    assert tau == pytest.approx(3.881, abs=1e-3)


def test_wind_moves_the_vehicle_and_calm_air_does_not():
    calm = simulate(_drift_scenario((0.0, 0.0, 0.0), 2.0))
    windy = simulate(Scenario(vehicle="crazyflie", controller={"type": "lqr"}, duration_s=4.0,
                              reference={"type": "hover", "position_m": (0, 0, 1.0)},
                              initial_state={"position_m": (0, 0, 1.0)},
                              disturbances={"wind_m_s": (5.0, 0, 0), "gust_std_m_s": 2.0}, seed=3))
    assert np.abs(calm.states[:, :3] - calm.states[0, :3]).max() < 1e-9
    assert windy.metrics["max_error_m"]["x"] > 1e-3
    assert "warnings" not in windy.metrics or not windy.metrics["warnings"]


def _equilibrium_tilt(vehicle, wind):
    """Pitch θ and rotor speed Ω that balance weight and rotor drag in a steady wind (no rates)."""
    m, b = vehicle.mass_kg, vehicle.thrust_coefficient
    k_d, k_z = vehicle.rotor_drag_coefficient_kg_rad, vehicle.inflow_coefficient_kg_rad
    c, p = vehicle.body_drag_n_s_m, vehicle.parasitic_drag_n_s2_m2

    def residual(z):
        theta, omega = z
        # body axes of R_y(θ): x = (cos, 0, -sin), z = (sin, 0, cos); air velocity -w e_x in body axes:
        ux, uz = -wind * math.cos(theta), -wind * math.sin(theta)
        speed = math.hypot(ux, uz)
        fx = -4.0 * omega * k_d * ux - speed * p[0] * ux - c[0] * ux
        fz = 4.0 * b * omega**2 - 4.0 * omega * k_z * uz - speed * p[2] * uz - c[2] * uz
        return [fx * math.cos(theta) + fz * math.sin(theta), -fx * math.sin(theta) + fz * math.cos(theta) - m * GRAVITY_M_S2]

    theta, omega = fsolve(residual, [0.0, vehicle.hover_rotor_speed_rad_s], xtol=1e-12)
    return theta, omega


@pytest.mark.parametrize("preset", ["crazyflie", "os4"])
def test_hover_in_a_steady_wind_tilts_into_it_by_the_drag_models_angle(preset):
    vehicle = PRESETS[preset]
    wind = 5.0
    theta, omega = _equilibrium_tilt(vehicle, wind)
    assert theta < 0  # nose into the wind (+x): thrust leans to -x
    run = simulate(Scenario(vehicle=preset, controller={"type": "integral_lqr"}, duration_s=20.0,
                            reference={"type": "hover", "position_m": (0, 0, 1.0)},
                            initial_state={"position_m": (0, 0, 1.0)}, disturbances={"wind_m_s": (wind, 0, 0)}))
    q = run.states[-1, 6:10]
    body_z = quat.rotate(q[None], np.array([[0.0, 0.0, 1.0]]))[0]
    tilt = math.atan2(body_z[0], body_z[2])
    assert tilt == pytest.approx(theta, rel=2e-3)
    assert np.abs(run.states[-1, 3:6]).max() < 1e-3  # it holds still against the wind
    assert np.mean(run.states[-1, 13:17]) == pytest.approx(omega, rel=2e-3)


def test_rotor_drag_damps_the_body_rates_and_the_linearisation_has_it():
    vehicle = PRESETS["os4"]
    lin = hover_linearization(vehicle)
    a_num, _ = numerical_linearization(vehicle)
    np.testing.assert_allclose(lin.A, a_num, atol=1e-6 * np.abs(lin.A).max())
    hover = vehicle.hover_rotor_speed_rad_s
    expected_roll = -2.0 * hover * vehicle.arm_length_m**2 * vehicle.inflow_coefficient_kg_rad / vehicle.inertia[0, 0]
    assert lin.A[1, 1] == pytest.approx(expected_roll, rel=1e-12)
    assert lin.A[1, 1] < -0.1  # a real damping, not rounding


def test_climbing_costs_shaft_power_and_descending_returns_it():
    h = CRAZYFLIE.hover_rotor_speed_rad_s
    x = np.zeros((3, 17))
    x[:, 6] = 1.0
    x[:, 13:17] = h
    x[1, 5] = 1.0    # climbing at 1 m/s
    x[2, 5] = -1.0   # descending at 1 m/s
    from sim_core.rigid_body import shaft_power
    powers = [shaft_power(0.0, 0.0, 1.0, 0.0, 0.0, row[5], 0.0, 0.0, h, h, h, h, CRAZYFLIE.thrust_coefficient,
                          CRAZYFLIE.drag_coefficient, CRAZYFLIE.arm_length_m, CRAZYFLIE.inflow_coefficient_kg_rad)
              for row in x]
    hover_power = 4 * CRAZYFLIE.drag_coefficient * h**3
    thrust = CRAZYFLIE.thrust_coefficient * h**2
    assert powers[0] == pytest.approx(hover_power, rel=1e-14)
    assert powers[1] == pytest.approx(hover_power + 4 * (thrust - CRAZYFLIE.inflow_coefficient_kg_rad * h) * 1.0,
                                      rel=1e-14)
    assert powers[2] == pytest.approx(max(0.0, hover_power - 4 * (thrust + CRAZYFLIE.inflow_coefficient_kg_rad * h)),
                                      abs=1e-15)


def test_a_climb_costs_more_energy_than_the_same_descent():
    def energy(start, end):
        run = simulate(Scenario(vehicle="os4", controller={"type": "lqr"}, duration_s=8.0,
                                reference={"type": "step", "from_m": (0, 0, start), "to_m": (0, 0, end), "at_s": 0.5},
                                initial_state={"position_m": (0, 0, start)}))
        return run.metrics["energy_j"]
    climb, descent = energy(1.0, 3.0), energy(3.0, 1.0)
    work = PRESETS["os4"].mass_kg * GRAVITY_M_S2 * 2.0
    # The difference is about twice the work m g Δz (the climb pays it, the descent gets it back).
    assert climb - descent == pytest.approx(2 * work, rel=0.15)


def test_wind_without_aerodynamic_coefficients_warns():
    bare = {"preset": "os4", "rotor_drag_coefficient_kg_rad": 0.0, "inflow_coefficient_kg_rad": 0.0,
            "parasitic_drag_n_s2_m2": (0.0, 0.0, 0.0)}
    assert not vehicle_from_preset("os4", {k: v for k, v in bare.items() if k != "preset"}).has_aerodynamics
    run = simulate(Scenario(vehicle=bare, controller={"type": "lqr"}, duration_s=0.5,
                            disturbances={"wind_m_s": (5.0, 0, 0)}))
    assert any("wind" in w and "aerodynamic" in w for w in run.metrics["warnings"])
    calm = simulate(Scenario(vehicle=bare, controller={"type": "lqr"}, duration_s=0.5))
    assert calm.metrics["warnings"] == []


# --- RotorPy 3.0.0 -------------------------------------------------------------------------------

ROTORPY = importlib.util.find_spec("rotorpy") is not None
PARASITIC = (0.004, 0.005, 0.007)   # RotorPy's Crazyflie has none; set so that the term is compared too
COMMANDS = (1760.0, 1700.0, 1745.0, 1710.0)


def _rotorpy_params(vehicle):
    l = vehicle.arm_length_m
    inertia = vehicle.inertia
    return {
        "mass": vehicle.mass_kg, "Ixx": inertia[0, 0], "Iyy": inertia[1, 1], "Izz": inertia[2, 2],
        "Ixy": 0.0, "Iyz": 0.0, "Ixz": 0.0, "num_rotors": 4,
        # quadsat's plus layout: rotor 1 on +x, 2 on +y, 3 on -x, 4 on -y; 1 and 3 clockwise (yaw +d Ω²).
        "rotor_pos": {"r1": np.array([l, 0, 0]), "r2": np.array([0, l, 0]), "r3": np.array([-l, 0, 0]),
                      "r4": np.array([0, -l, 0])},
        "rotor_directions": np.array([1, -1, 1, -1]), "rI": np.zeros(3),
        "c_Dx": PARASITIC[0], "c_Dy": PARASITIC[1], "c_Dz": PARASITIC[2],
        "k_eta": vehicle.thrust_coefficient, "k_m": vehicle.drag_coefficient,
        "k_d": vehicle.rotor_drag_coefficient_kg_rad, "k_z": vehicle.inflow_coefficient_kg_rad,
        "k_h": 0.0, "k_flap": 0.0, "tau_m": vehicle.motor_time_constant_s,
        "rotor_speed_min": vehicle.rotor_speed_min_rad_s, "rotor_speed_max": vehicle.rotor_speed_max_rad_s,
        "motor_noise_std": 0.0,
    }


@pytest.mark.skipif(not ROTORPY, reason="rotorpy is not importable here")
def test_open_loop_in_wind_matches_rotorpy_with_its_aerodynamics_on():
    from rotorpy.vehicles.multirotor import Multirotor

    # RotorPy has no rotor gyroscopic term: J_r = 0 on both sides.
    spec = {"preset": "crazyflie", "rotor_inertia_kgm2": 0.0, "parasitic_drag_n_s2_m2": PARASITIC}
    vehicle = vehicle_from_preset("crazyflie", {k: v for k, v in spec.items() if k != "preset"})
    wind = np.array([3.0, 0.0, 0.0])
    q0 = quat.normalize(np.array([0.99, 0.05, -0.08, 0.1]))
    v0, w0 = np.array([0.4, -0.2, 0.3]), np.array([0.5, -0.3, 0.8])
    hover = vehicle.hover_rotor_speed_rad_s
    scenario = Scenario(vehicle=spec, controller={"type": "open_loop", "rotor_speeds_rad_s": COMMANDS},
                        initial_state={"position_m": (0, 0, 0), "velocity_m_s": tuple(v0), "quaternion": tuple(q0),
                                       "body_rates_rad_s": tuple(w0), "rotor_speeds_rad_s": (hover,) * 4},
                        disturbances={"wind_m_s": tuple(wind)}, duration_s=2.0, physics_rate_hz=4000,
                        control_rate_hz=100, divergence={"max_distance_m": 1e4, "max_body_rate_rad_s": 1e4})
    run = simulate(scenario)

    quad = Multirotor(_rotorpy_params(vehicle), control_abstraction="cmd_motor_speeds", aero=True,
                      integrator_kwargs={"method": "DOP853", "rtol": 1e-12, "atol": 1e-12})
    state = {"x": np.zeros(3), "v": v0.copy(), "q": np.array([q0[1], q0[2], q0[3], q0[0]]), "w": w0.copy(),
             "wind": wind.copy(), "rotor_speeds": np.full(4, hover)}
    dt = 0.01
    steps = round(scenario.duration_s / dt)
    every = round(dt * scenario.physics_rate_hz)
    worst_position = worst_angle = 0.0
    for k in range(1, steps + 1):
        state = quad.step(state, {"cmd_motor_speeds": np.array(COMMANDS)}, dt)
        ours = run.states[k * every]
        worst_position = max(worst_position, float(np.abs(ours[0:3] - state["x"]).max()))
        q_rotorpy = np.array([state["q"][3], state["q"][0], state["q"][1], state["q"][2]])
        worst_angle = max(worst_angle, float(quat.angle(quat.multiply(quat.conjugate(q_rotorpy), ours[6:10]))))
        np.testing.assert_allclose(ours[13:17], state["rotor_speeds"], rtol=1e-9)
    assert worst_position < 1e-6
    assert worst_angle < 1e-6
    # The run is not trivial: the wind and the unequal rotors moved and turned it.
    assert np.linalg.norm(run.states[-1, 0:3]) > 0.5
    assert quat.angle(quat.multiply(quat.conjugate(q0), run.states[-1, 6:10])) > 0.3

