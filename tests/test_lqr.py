"""LQR and integral LQR: design facts, closed forms, the compiled cascade, and the physics they promise."""
import dataclasses
import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from sim_core.controllers.bryson import PAPER_INPUT_LIMITS, effective_input_limits
from sim_core.controllers.integral_lqr import IntegralLqrSettings
from sim_core.controllers.lqr import INTEGRAL_AXES, LqrSettings, cascade_gains, design_lqr, lqr_gain
from sim_core.errors import ParameterError
from sim_core.linearize import STATE_ORDER, Z_W, Z_Z, state_from_zeta
from sim_core.scenario import Scenario
from sim_core.simulate import build_controller, simulate, simulate_batch
from sim_core.vehicle import GRAVITY_M_S2, PRESETS
from sim_core.controllers.kernel import run_controller

OS4 = PRESETS["os4"]


@settings(max_examples=40, deadline=None)
@given(q1=st.floats(1e-3, 1e3), q2=st.floats(0.0, 1e3), r=st.floats(1e-3, 1e3))
def test_double_integrator_gain_equals_the_closed_form(q1, q2, r):
    # ẍ = u, J = ∫ q1 x² + q2 ẋ² + r u²: K = [sqrt(q1/r), sqrt(q2/r + 2 sqrt(q1/r))].
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    B = np.array([[0.0], [1.0]])
    K, eigenvalues, rank = lqr_gain(A, B, np.diag([q1, q2]), np.array([[r]]))
    k1 = math.sqrt(q1 / r)
    np.testing.assert_allclose(K[0], [k1, math.sqrt(q2 / r + 2 * k1)], rtol=1e-6)
    assert rank == 2 and np.all(eigenvalues.real < 0)


def test_height_gains_follow_brysons_rule_in_closed_form():
    # The z channel decouples at hover: m z̈ = δU1, so k_z = sqrt(Qzz/R11) = U1max/zmax and
    # k_W = sqrt(QWW/R11 + 2 m k_z).
    # (The closed form is the ideal rotor's: the preset's induced inflow would damp W, issue 24.)
    settings_ = LqrSettings(zeta_max={"z": 0.5, "W": 2.0})
    ideal = dataclasses.replace(OS4, rotor_drag_coefficient_kg_rad=0.0, inflow_coefficient_kg_rad=0.0)
    design = design_lqr(ideal, settings_)
    u1max = effective_input_limits(OS4)[1]
    k_z = u1max / 0.5
    assert design.K[0, Z_Z] == pytest.approx(k_z, rel=1e-9)
    assert design.K[0, Z_W] == pytest.approx(math.sqrt((u1max / 2.0) ** 2 + 2 * OS4.mass_kg * k_z), rel=1e-9)
    assert design.Q[Z_Z, Z_Z] == pytest.approx(4.0) and design.Q[Z_W, Z_W] == pytest.approx(0.25)


def test_bryson_defaults_come_from_the_paper_limits():
    design = design_lqr(OS4, LqrSettings())
    q = np.diag(design.Q)
    sin15 = math.sin(math.radians(15))
    for name in ("q1", "q2", "q3"):
        assert q[STATE_ORDER.index(name)] == pytest.approx(1 / sin15**2)
    for name in ("P", "Q", "R"):
        assert q[STATE_ORDER.index(name)] == pytest.approx(1 / math.pi**2)
    # U limits: the tighter of the paper's and the OS4's hover authority (U2, U3 = 2 l b δ = 0.379 < 0.57,
    # U4 = 4 d δ = 0.079 < 0.11, δ = Ω²max - Ω²hover).
    delta = 278**2 - 0.65 * 9.81 / (4 * 3.13e-5)
    np.testing.assert_allclose(np.diag(design.R), 1 / np.array([9.67, 2 * 0.23 * 3.13e-5 * delta,
                                                                2 * 0.23 * 3.13e-5 * delta, 4 * 7.5e-7 * delta]) ** 2)
    assert np.all(effective_input_limits(OS4)[1:] <= PAPER_INPUT_LIMITS[1:])
    # A tighter tilt limit tightens the attitude weight with it.
    tight = design_lqr(OS4, LqrSettings(tilt_max_deg=10))
    assert tight.Q[0, 0] == pytest.approx(1 / math.sin(math.radians(5)) ** 2)


@pytest.mark.parametrize("kind", ["lqr", "integral_lqr"])
@pytest.mark.parametrize("yaw", [0.0, 1.3, -2.9])
def test_design_is_controllable_and_closed_loop_hurwitz(kind, yaw):
    settings_ = LqrSettings() if kind == "lqr" else IntegralLqrSettings()
    design = design_lqr(OS4, settings_, yaw)
    n = design.A.shape[0]
    assert n == 12 + len(getattr(settings_, "integral_axes", ()))
    assert design.controllability_rank == n
    eig = np.linalg.eigvals(design.A - design.B @ design.K)
    assert np.max(eig.real) < 0
    np.testing.assert_allclose(np.sort_complex(eig), np.sort_complex(design.closed_loop_eigenvalues), rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("controller", [{"type": "lqr"}, {"type": "integral_lqr", "integral_axes": ["z", "yaw"]}])
def test_describe_reports_json_ready_design_facts(controller):
    c = build_controller(Scenario(controller=controller, reference={"type": "hover", "yaw_rad": 0.4}))
    d = c.describe()
    json.dumps(d, allow_nan=False)
    n = 12 + len(controller.get("integral_axes", []))
    assert d["type"] == controller["type"]
    assert np.array(d["gains"]).shape == (4, n)
    assert len(d["closed_loop_eigenvalues"]) == n and all(len(p) == 2 and p[0] < 0 for p in d["closed_loop_eigenvalues"])
    assert d["controllability_rank"] == n
    assert d["state_order"][:12] == list(STATE_ORDER)
    assert len(d["Q_diag"]) == n and len(d["R_diag"]) == 4
    assert d["linearized_yaw_rad"] == pytest.approx(0.4)
    if n > 12:
        assert d["state_order"][12:] == ["integral_z", "integral_yaw"]


def test_bad_bryson_overrides_name_the_field():
    with pytest.raises(ParameterError, match=r"controller\.zeta_max\.zz"):
        build_controller(Scenario(controller={"type": "lqr", "zeta_max": {"zz": 1.0}}))
    with pytest.raises(ParameterError, match=r"controller\.u_max\.U1"):
        build_controller(Scenario(controller={"type": "lqr", "u_max": {"U1": -1.0}}))
    with pytest.raises(ValidationError, match="integral_axes"):
        Scenario(controller={"type": "integral_lqr", "integral_axes": ["z", "z"]})


@pytest.mark.parametrize("controller", [{"type": "lqr"}, {"type": "integral_lqr"},
                                        {"type": "integral_lqr", "integral_axes": ["x", "y", "z", "yaw"]}])
@pytest.mark.parametrize("yaw", [0.0, 1.0, -2.8])
def test_compiled_cascade_is_the_papers_law_near_hover(controller, yaw):
    # U = (m g, 0, 0, 0) - K ζ̃ to first order: the error shrinks tenfold per tenfold smaller ζ̃.
    scenario = Scenario(controller=controller, reference={"type": "hover", "yaw_rad": yaw, "position_m": (0.3, -0.2, 1.0)})
    c = build_controller(scenario)
    K = np.array(c.info["gains"])
    ref = scenario.reference.sample(np.zeros(1))[0]
    direction = np.random.default_rng(1).normal(size=K.shape[1])
    errors = []
    for eps in (1e-3, 1e-4):
        dz = direction * eps
        zeta = dz[:12].copy()
        zeta[[6, 8, 10]] += ref[:3]
        memory = np.zeros((1, c.memory_size))
        for j, axis in enumerate(c.info["integral_axes"] if "integral_axes" in c.info else ()):
            memory[0, INTEGRAL_AXES.index(axis)] = dz[12 + j]   # memory slots: x, y, z, yaw
        u = run_controller(c, 0.0, state_from_zeta(zeta, yaw), ref, memory=memory)[0]
        linear = -K @ dz
        errors.append(np.max(np.abs(u - np.array([OS4.weight_n, 0, 0, 0]) - linear)) / np.max(np.abs(linear)))
    assert errors[1] < 2e-3
    assert errors[1] < 0.2 * errors[0]
    assert c.info["cascade"]["mismatch"] < 1e-9


def test_position_loop_gains_do_not_depend_on_the_heading():
    a = cascade_gains(design_lqr(OS4, LqrSettings(), 0.0))
    b = cascade_gains(design_lqr(OS4, LqrSettings(), 2.2))
    np.testing.assert_allclose(a.position_gain_1_s2, b.position_gain_1_s2, atol=1e-9)
    np.testing.assert_allclose(a.velocity_gain_1_s, b.velocity_gain_1_s, atol=1e-9)


def _hover_heavy(controller, duration_s=25.0):
    return Scenario(controller=controller, plant={"mass_scale": 1.2}, reference={"type": "hover", "position_m": (0, 0, 1)},
                    initial_state={"position_m": (0, 0, 1)}, duration_s=duration_s)


def test_mass_mismatch_offset_is_the_one_the_gain_predicts_and_integral_action_removes_it():
    batch = simulate_batch([_hover_heavy({"type": "lqr"}), _hover_heavy({"type": "integral_lqr"})], record_every=10)
    lqr, integral = batch[0], batch[1]
    k_z = np.array(lqr.controller.info["gains"])[0, Z_Z]
    predicted = -(0.2 * OS4.mass_kg) * GRAVITY_M_S2 / k_z
    dz_lqr = lqr.metrics["steady_state_error_m"]["z"]
    assert dz_lqr == pytest.approx(predicted, rel=0.02)
    assert abs(predicted) > 0.05  # an error worth removing
    assert abs(integral.metrics["steady_state_error_m"]["z"]) < 1e-3
    assert abs(integral.states[-1, 2] - 1.0) < 1e-3


def test_steps_within_limits_settle_and_commands_stay_within_limits():
    small = {"type": "step", "from_m": (0, 0, 0), "to_m": (0.3, -0.2, 0.3), "at_s": 0.5}
    large = {"type": "step", "from_m": (0, 0, 0), "to_m": (4.0, 0, 3.0), "at_s": 0.5}
    scenarios = [Scenario(controller={"type": c}, reference=ref, duration_s=15.0)
                 for ref in (small, large) for c in ("lqr", "integral_lqr")]
    batch = simulate_batch(scenarios, record_every=5)
    for run in batch:
        m = run.metrics
        assert not m["diverged"]
        limits = effective_input_limits(OS4)
        u = run.inputs
        assert np.all(u[:, 0] >= limits[0]) and np.all(u[:, 0] <= limits[1] + 1e-12)
        assert np.all(np.abs(u[:, 1:]) <= limits[2:] + 1e-12)
    for run in batch[0], batch[1]:  # the small step
        for axis in ("x", "y", "z"):
            assert run.metrics["settling_time_s"][axis] is not None
            assert run.metrics["steady_state_error_percent"][axis] < 0.5
    # The large step does saturate: the limits were reached, not merely respected.
    assert batch[2].metrics["input_saturation_time_s"]["U1"] > 0


def test_tilt_and_rate_limits_clip_the_references():
    # An instant motor, so that the rates follow their clipped reference closely (with the preset's
    # 0.05 s lag the rate loop overshoots the clipped 1 rad/s by about a quarter, issue 24).
    scenario = Scenario(controller={"type": "lqr", "tilt_max_deg": 10, "body_rate_max_rad_s": 1.0},
                        vehicle={"preset": "os4", "motor_time_constant_s": 0.0},
                        reference={"type": "step", "from_m": (0, 0, 0), "to_m": (5, 0, 0), "at_s": 0.2}, duration_s=6.0)
    run = simulate(scenario, record_every=5)
    q = run.states[:, 6:10]
    tilt_deg = np.degrees(np.arccos(np.clip(1 - 2 * (q[:, 1] ** 2 + q[:, 2] ** 2), -1, 1)))
    assert 9.0 < tilt_deg.max() < 10.5
    assert np.abs(run.states[:, 10:13]).max() < 1.15


def test_anti_windup_limits_overshoot_after_saturation():
    climb = {"type": "step", "from_m": (0, 0, 0), "to_m": (0, 0, 3), "at_s": 0.5}
    batch = simulate_batch([Scenario(controller={"type": "integral_lqr", "anti_windup": aw}, plant={"mass_scale": 1.2},
                                     reference=climb, duration_s=12.0) for aw in (True, False)], record_every=10)
    with_aw, without = (r.metrics["overshoot_percent"]["z"] for r in batch)
    assert batch[0].metrics["input_saturation_time_s"]["U1"] > 0.5
    assert with_aw < 0.5 * without


def test_integral_memory_holds_the_integrals():
    scenario = Scenario(controller={"type": "integral_lqr", "integral_axes": ["x", "y", "z", "yaw"]},
                        reference={"type": "hover", "position_m": (0, 0, 1), "yaw_rad": 0.2})
    c = build_controller(scenario)
    ref = scenario.reference.sample(np.zeros(1))[0]
    x = np.zeros(13)
    x[:3] = (0.01, -0.02, 0.97)
    x[6] = 1.0
    memory = np.zeros((1, 4))
    run_controller(c, 0.0, x, ref, dt=0.01, memory=memory)
    np.testing.assert_allclose(memory[0, :3], np.array([0.01, -0.02, -0.03]) * 0.01, atol=1e-15)
    assert memory[0, 3] == pytest.approx(2 * math.sin(-0.1) * 0.01, rel=1e-9)  # 2 q3 of the heading error


def test_yaw_reference_is_reached_at_any_heading():
    batch = simulate_batch([Scenario(controller={"type": c, "velocity_feedforward": True},
                                     reference={"type": "hover", "position_m": (0, 0, 1), "yaw_rad": 2.5},
                                     initial_state={"position_m": (0, 0, 1)}, duration_s=8.0)
                            for c in ("lqr", "integral_lqr")], record_every=20)
    for run in batch:
        q = run.states[-1, 6:10]
        assert 2 * math.atan2(q[3], q[0]) == pytest.approx(2.5, abs=1e-3)


@pytest.mark.parametrize("controller, field", [
    ({"type": "lqr", "zeta_max": {"z": 1e-300}}, "zeta_max.z"),
    ({"type": "lqr", "u_max": {"U1": 1e-7}}, "u_max.U1"),
    ({"type": "integral_lqr", "body_rate_max_rad_s": 5e-324}, "body_rate_max_rad_s"),
])
def test_limits_that_would_overflow_bryson_weights_are_refused(controller, field):
    # Found by fuzzing the API: 1/x² overflowed into a server error.
    from pydantic import ValidationError

    from sim_core.errors import ParameterError
    from sim_core.scenario import Scenario
    from sim_core.simulate import build_controller

    with pytest.raises((ValidationError, ParameterError)) as info:
        build_controller(Scenario(controller=controller))
    assert field.split(".")[-1] in str(info.value)


# --- the design for the motor lag (issue 24) ----------------------------------------------------------
def _lagged_least_damping(A, B, K, tau):
    # u = -K x through u̇_a = (u - u_a)/τ, written out here (not sim_core's motor_lag_damping).
    n, m = B.shape
    closed = np.zeros((n + m, n + m))
    closed[:n, :n] = A
    closed[:n, n:] = B
    closed[n:, :n] = -K / tau
    closed[n:, n:] = -np.eye(m) / tau
    eigenvalues = np.linalg.eigvals(closed)
    eigenvalues = eigenvalues[np.abs(eigenvalues) > 1e-9]
    return float(np.min(-eigenvalues.real / np.abs(eigenvalues)))


_LAG_SETTINGS = [LqrSettings(), IntegralLqrSettings(), IntegralLqrSettings(integral_axes=("x", "y", "z", "yaw"))]


@pytest.mark.parametrize("preset", ["crazyflie", "os4"])
@pytest.mark.parametrize("settings_", _LAG_SETTINGS, ids=["lqr", "integral_lqr", "integral_lqr_xyz_yaw"])
def test_motor_lag_design_damps_the_lagged_loop_and_slows_only_the_loop_that_needs_it(preset, settings_):
    vehicle = PRESETS[preset]
    tau = vehicle.motor_time_constant_s
    design = design_lqr(vehicle, settings_)
    bryson_r = 1.0 / np.array(list(settings_.resolved_u_max(vehicle).values())) ** 2
    thrust_raises, torque_raises = design.motor_lag_raises
    # R flown = Bryson's with the thrust's and the torques' entries times 4^raises.
    np.testing.assert_allclose(np.diag(design.R), bryson_r * 4.0 ** np.array([thrust_raises] + [torque_raises] * 3),
                               rtol=1e-12)
    # The loop closed through the lag is damped by at least 0.2 ...
    damping = _lagged_least_damping(design.A, design.B, design.K, tau)
    assert damping >= 0.2
    assert design.motor_lag_damping_ratio == pytest.approx(damping, abs=1e-9)
    # ... and not by one raise fewer of a raised group: the design slows no loop more than it must.
    for group, raises in enumerate(design.motor_lag_raises):
        if raises:
            fewer = np.diag(design.R).copy()
            fewer[[0] if group == 0 else [1, 2, 3]] /= 4.0
            K, _, _ = lqr_gain(design.A, design.B, design.Q, np.diag(fewer))
            assert _lagged_least_damping(design.A, design.B, K, tau) < 0.2
    # Neither preset's height loop needs slowing, so the thrust keeps Bryson's R and the height row of
    # K is the ideal vehicle's: the z integral keeps its balance against z (a 1 m step overshoots as on
    # the ideal vehicle, not twice as much as with the thrust's R raised with the torques').
    assert thrust_raises == 0
    ideal = design_lqr(dataclasses.replace(vehicle, motor_time_constant_s=0.0), settings_)
    height = [Z_Z, Z_W] + [12 + j for j, a in enumerate(design.integral_axes) if a == "z"]
    np.testing.assert_allclose(design.K[0, height], ideal.K[0, height], rtol=1e-9)
    # The Crazyflie's 72 ms against its small inertia needs a far gentler attitude loop (Bryson's
    # gains are not damped through the lag); the OS4 keeps Bryson's.
    bryson_damping = _lagged_least_damping(ideal.A, ideal.B, ideal.K, tau)
    if preset == "crazyflie":
        assert torque_raises == 4 and bryson_damping < 0.2
    else:
        assert torque_raises == 0 and bryson_damping >= 0.2
        np.testing.assert_allclose(design.K, ideal.K, rtol=1e-12)


def test_motor_lag_design_is_reported_and_off_for_instant_motors():
    c = build_controller(Scenario(vehicle="crazyflie", controller={"type": "integral_lqr"}))
    lag = c.info["motor_lag_design"]
    assert lag["groups"] == [["U1"], ["U2", "U3", "U4"]]
    assert lag["R_raises"] == [0, 4] and lag["R_scale"] == [1.0, 256.0]
    assert lag["damping_ratio"] >= lag["min_damping_ratio"] == 0.2
    instant = build_controller(Scenario(vehicle={"preset": "crazyflie", "motor_time_constant_s": 0.0},
                                        controller={"type": "integral_lqr"}))
    assert instant.info["motor_lag_design"]["R_raises"] == [0, 0]
    assert instant.info["motor_lag_design"]["damping_ratio"] is None
    json.dumps(c.describe(), allow_nan=False)


def test_crazyflie_integral_lqr_height_step_with_its_motor_lag_overshoots_as_the_ideal_vehicle_and_removes_a_mass_error():
    # The integral LQR's own overshoot on a step (the integral winds up during the rise) is 15.9 % on
    # the ideal Crazyflie. With its 72 ms motor lag the design slows the attitude loop only, so the
    # height step stays within 20 % (and within 2 points of the ideal's); raising the thrust's R with
    # the torques' (the design before) gave 32 %. A 5 % heavier plant leaves no steady error, where
    # plain LQR (same lag) leaves the -Δm g / k_z its height gain predicts.
    step = {"type": "step", "from_m": (0, 0, 1), "to_m": (0, 0, 2), "at_s": 1.0}
    hover = {"type": "hover", "position_m": (0, 0, 1)}
    ideal = {"preset": "crazyflie", "motor_time_constant_s": 0.0}
    common = dict(initial_state={"position_m": (0, 0, 1)}, duration_s=20.0)
    batch = simulate_batch([
        Scenario(vehicle="crazyflie", controller={"type": "integral_lqr"}, reference=step, **common),
        Scenario(vehicle=ideal, controller={"type": "integral_lqr"}, reference=step, **common),
        Scenario(vehicle="crazyflie", controller={"type": "integral_lqr"}, reference=step, plant={"mass_scale": 1.05},
                 **common),
        Scenario(vehicle="crazyflie", controller={"type": "lqr"}, reference=hover, plant={"mass_scale": 1.05}, **common),
    ], record_every=10)
    lagged, instant, heavy, lqr = batch[0], batch[1], batch[2], batch[3]
    for run in batch:
        assert not run.metrics["diverged"]
    assert lagged.controller.info["motor_lag_design"]["R_raises"] == [0, 4]
    assert 5.0 < instant.metrics["overshoot_percent"]["z"] < 20.0
    for run in (lagged, heavy):
        assert run.metrics["overshoot_percent"]["z"] <= 20.0
        assert abs(run.metrics["overshoot_percent"]["z"] - instant.metrics["overshoot_percent"]["z"]) < 2.0
        assert run.metrics["settling_time_s"]["z"] is not None
        assert abs(run.metrics["steady_state_error_m"]["z"]) < 1e-3
        assert abs(run.states[-1, 2] - 2.0) < 1e-3
    k_z = np.array(lqr.controller.info["gains"])[0, Z_Z]
    predicted = -(0.05 * PRESETS["crazyflie"].mass_kg) * GRAVITY_M_S2 / k_z
    assert lqr.metrics["steady_state_error_m"]["z"] == pytest.approx(predicted, rel=0.02)
    assert abs(predicted) > 0.01  # an error worth removing


def test_a_motor_lag_design_asked_for_again_is_kept_not_solved_again(monkeypatch):
    """The Crazyflie's lag design takes 16 Riccati solves; the same inputs again take none and give
    the same gains, bit for bit, as a design solved afresh; other inputs are solved; the kept gains
    cannot be written (a caller changing them would change every later design)."""
    import sim_core.controllers.lqr as lqr

    solves = []
    riccati = lqr._riccati_gain
    monkeypatch.setattr(lqr, "_riccati_gain", lambda *a: solves.append(1) or riccati(*a))
    vehicle = PRESETS["crazyflie"]
    lqr._motor_lag_raises_kept.cache_clear()
    first = design_lqr(vehicle, IntegralLqrSettings())
    fresh_solves = len(solves)
    assert fresh_solves > 1 and first.motor_lag_raises != (0, 0)
    again = design_lqr(vehicle, IntegralLqrSettings())
    assert len(solves) == fresh_solves  # kept
    np.testing.assert_array_equal(again.K, first.K)
    assert again.motor_lag_raises == first.motor_lag_raises
    lqr._motor_lag_raises_kept.cache_clear()
    solved_again = design_lqr(vehicle, IntegralLqrSettings())
    assert len(solves) == 2 * fresh_solves
    np.testing.assert_array_equal(solved_again.K, first.K)
    np.testing.assert_array_equal(solved_again.R, first.R)
    heavier = design_lqr(dataclasses.replace(vehicle, mass_kg=vehicle.mass_kg * 1.05), IntegralLqrSettings())
    assert len(solves) > 2 * fresh_solves and not np.array_equal(heavier.K, first.K)
    with pytest.raises(ValueError):
        again.K[0, 0] = 0.0
