"""Geometric SE(3) controller (Lee, Leok, McClamroch 2010): gains, attitude error, closed loops."""
from __future__ import annotations

import math

import numpy as np
import pytest

from sim_core import quaternion
from sim_core.controllers.geometric import GeometricSettings, circle_error_bound, desired_attitude
from sim_core.scenario import Scenario
from sim_core.simulate import simulate_batch
from sim_core.controllers.kernel import run_controller
from sim_core.vehicle import IDEAL_OVERRIDES


def test_paper_gains_kept_per_unit_mass_and_inertia(os4):
    g = GeometricSettings().gains(os4)
    assert g["k_x_n_m"] == pytest.approx(16.0 * 0.65)
    assert g["k_v_n_s_m"] == pytest.approx(5.6 * 0.65)
    assert g["k_R_nm"] == pytest.approx(8.81 * 7.5e-3 / 0.0820)
    assert g["k_omega_nm_s"] == pytest.approx(2.54 * 7.5e-3 / 0.0820)


@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.5])
def test_desired_attitude_points_thrust_along_the_force_with_the_heading(yaw):
    f = np.array([1.0, -2.0, 9.0])
    rd = np.empty(9)
    desired_attitude(f, yaw, rd)
    r = rd.reshape(3, 3)
    assert np.allclose(r.T @ r, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)
    assert np.allclose(r[:, 2], f / np.linalg.norm(f))
    # b1d lies in the vertical plane of the heading (b2d is perpendicular to it).
    assert r[:, 1] @ np.array([math.cos(yaw), math.sin(yaw), 0.0]) == pytest.approx(0.0, abs=1e-12)
    assert r[:, 0] @ np.array([math.cos(yaw), math.sin(yaw), 0.0]) > 0


def test_hover_command_is_the_weight_and_no_torque(os4):
    c = GeometricSettings().build(os4)
    x = np.zeros(13)
    x[2] = 1.0
    x[6] = 1.0
    ref = Scenario.model_validate({"reference": {"type": "hover", "position_m": (0, 0, 1)}}).reference.sample(np.zeros(1))[0]
    u = run_controller(c, 0.0, x[None], ref)
    assert u[0, 0] == pytest.approx(os4.weight_n)
    assert np.allclose(u[0, 1:], 0.0, atol=1e-15)


def test_roll_error_gives_restoring_torque(os4):
    c = GeometricSettings().build(os4)
    ref = Scenario().reference.sample(np.zeros(1))[0]
    x = np.zeros(13)
    x[6:10] = quaternion.from_euler_zyx(0.0, 0.0, math.radians(10))
    u = run_controller(c, 0.0, x[None], ref, memory=np.zeros((1, c.memory_size)))
    # e_R = sin(10°) about x, torque -k_R e_R
    assert u[0, 1] == pytest.approx(-c.info["gains"]["k_R_nm"] * math.sin(math.radians(10)), rel=1e-9)


def _scenario(**overrides) -> Scenario:
    # The ideal OS4 (no aerodynamics, instant motors): the stated bounds are derived for that model.
    data = dict(vehicle={"preset": "os4", **IDEAL_OVERRIDES}, controller={"type": "geometric"},
                reference={"type": "hover", "position_m": (0, 0, 1)},
                initial_state={"position_m": (0, 0, 1)}, duration_s=6.0, physics_rate_hz=500, control_rate_hz=100)
    data.update(overrides)
    return Scenario.model_validate(data)


def test_geometric_stabilises_an_attitude_step():
    step = {"type": "attitude_step", "position_m": (0, 0, 1), "at_s": 0.5,
            "quaternion": (math.cos(math.radians(15)), 0, 0, math.sin(math.radians(15)))}
    tilted = quaternion.from_euler_zyx(0.3, math.radians(-20), math.radians(25)).tolist()
    batch = simulate_batch([_scenario(reference=step),
                            _scenario(initial_state={"position_m": (0, 0, 1), "quaternion": tilted})])
    for run in batch:
        assert not run.metrics["diverged"]
        error = quaternion.angle(quaternion.error(run.states[-1, 6:10], run.reference[-1, 11:15]))
        assert math.degrees(error) < 0.1
        assert np.abs(run.states[-1, :3] - run.reference[-1, :3]).max() < 2e-3
        assert np.abs(run.states[-1, 10:13]).max() < 1e-2
    yaw, _, _ = quaternion.to_euler_zyx(batch[0].states[:, 6:10])
    assert np.abs(np.degrees(yaw[batch[0].time_s >= 3.0]) - 30.0).max() < 0.5


@pytest.mark.parametrize("mass_scale", [0.8, 1.2])
def test_geometric_holds_hover_under_mass_mismatch(mass_scale, os4):
    run = simulate_batch([_scenario(plant={"mass_scale": mass_scale}, duration_s=8.0)])[0]
    assert not run.metrics["diverged"]
    # No integral term: k_x e_z carries the missing weight, e_z = -(s - 1) m g / k_x.
    k_x = GeometricSettings().gains(os4)["k_x_n_m"]
    expected = -(mass_scale - 1.0) * os4.weight_n / k_x
    assert run.states[-1, 2] - 1.0 == pytest.approx(expected, rel=0.03)
    assert np.abs(run.states[-1, 3:6]).max() < 1e-3


@pytest.mark.parametrize(("radius_m", "period_s", "rate_hz"), [(1.0, 10.0, 100.0), (0.5, 4.0, 100.0), (1.0, 5.0, 200.0)])
def test_geometric_tracks_a_circle_within_its_stated_bound(radius_m, period_s, rate_hz):
    """Stated bound (``circle_error_bound``): after the start transient has decayed, each horizontal
    error stays below ``r w³ (h/2) / |k_x/m - w² + j w k_v/m|``; e.g. 78 µm for r = 1 m, T = 10 s at
    100 Hz. The run starts 0.2 m off the circle and must close the gap exponentially (paper Prop. 3)."""
    scenario = _scenario(reference={"type": "circle", "center_m": (0, 0, 1), "radius_m": radius_m, "period_s": period_s},
                         initial_state={"position_m": (radius_m + 0.2, 0, 1)}, duration_s=12.0,
                         physics_rate_hz=1000, control_rate_hz=rate_hz)
    run = simulate_batch([scenario])[0]
    assert not run.metrics["diverged"]
    t = run.time_s
    error = run.states[:, :3] - run.reference[:, :3]
    bound = circle_error_bound(GeometricSettings(), radius_m, period_s, rate_hz)
    steady = t >= 6.0
    assert np.abs(error[steady, :2]).max() <= bound
    assert np.abs(error[steady, 2]).max() <= bound
    # Exponential approach once the start (tilt-limited: the reference starts at full speed) is
    # over: the translational loop's decay rate is ζ ω_n = 2.8 1/s; require 2 1/s, second by second.
    norm = np.linalg.norm(error, axis=1)
    for ts in (1.5, 2.5, 3.5):
        now, later = norm[np.searchsorted(t, ts)], norm[np.searchsorted(t, ts + 1.0)]
        assert later <= math.exp(-2.0) * now + bound


def test_without_feedforward_tracking_is_worse():
    base = dict(reference={"type": "circle", "center_m": (0, 0, 1), "radius_m": 1.0, "period_s": 10.0},
                initial_state={"position_m": (1.0, 0, 1)}, duration_s=10.0)
    with_ff, without_ff = simulate_batch([_scenario(**base),
                                          _scenario(**base, controller={"type": "geometric", "rate_feedforward": False})])
    assert with_ff.metrics["rms_error_m"]["x"] < 0.5 * without_ff.metrics["rms_error_m"]["x"]
