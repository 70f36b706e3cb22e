"""Fuzzy attitude controller: the compiled surface against scikit-fuzzy, its shape, and closed loops."""
from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from sim_core import quaternion
from sim_core.controllers import fuzzy_surface
from sim_core.controllers.bryson import effective_input_limits
from sim_core.controllers.fuzzy import (P_ERROR_GAIN, P_OUTPUT_GAIN, P_RATE_GAIN, FuzzySettings, linear_gain,
                                        surface_slopes_at_zero)
from sim_core.linearize import state_from_zeta
from sim_core.scenario import Scenario
from sim_core.simulate import simulate_batch
from sim_core.controllers.kernel import run_controller
from sim_core.vehicle import IDEAL_OVERRIDES, PRESETS, vehicle_from_preset

# Stated tolerance of the default 97 x 97 table against scikit-fuzzy's own compute(): the worst
# case over 20 000 random points is 9.4e-4 of full scale (module docstring of fuzzy_surface).
SURFACE_TOLERANCE = 1.5e-3

unit = st.floats(-1.0, 1.0, allow_nan=False)


@pytest.fixture(scope="module")
def table():
    return fuzzy_surface.fuzzy_surface()


def test_surface_matches_skfuzzy_compute_on_random_points(table):
    rng = np.random.default_rng(2024)
    error = rng.uniform(-1.0, 1.0, 200)
    rate = rng.uniform(-1.0, 1.0, 200)
    # The library's documented path: one scalar compute() per point.
    expected = fuzzy_surface.library_output(error, rate)
    got = fuzzy_surface.evaluate_surface(table, error, rate)
    assert np.max(np.abs(got - expected)) < SURFACE_TOLERANCE


def test_surface_breakpoints_are_the_library_values(table):
    g = fuzzy_surface.grid()
    rng = np.random.default_rng(7)
    i = rng.integers(0, len(g), 30)
    j = rng.integers(0, len(g), 30)
    expected = fuzzy_surface.library_output(g[i], g[j])
    assert np.allclose(table[i, j], expected, atol=1e-12)


def test_inputs_beyond_full_scale_saturate_like_the_extreme_sets(table):
    assert fuzzy_surface.evaluate_surface(table, 5.0, 0.3) == pytest.approx(
        fuzzy_surface.evaluate_surface(table, 1.0, 0.3), abs=1e-15)
    assert fuzzy_surface.evaluate_surface(table, 1.0, 1.0) == pytest.approx(1.0, abs=1e-12)
    assert fuzzy_surface.evaluate_surface(table, -1.0, -1.0) == pytest.approx(-1.0, abs=1e-12)


def test_zero_output_at_zero_inputs(table):
    assert fuzzy_surface.evaluate_surface(table, 0.0, 0.0) == 0.0
    # and the library agrees to rounding
    assert abs(float(fuzzy_surface.library_output(0.0, 0.0))) < 1e-12


@settings(max_examples=300, deadline=None)
@given(unit, unit)
def test_odd_symmetry(e, r):
    table = fuzzy_surface.fuzzy_surface()
    a = fuzzy_surface.evaluate_surface(table, e, r)
    b = fuzzy_surface.evaluate_surface(table, -e, -r)
    assert a == pytest.approx(-b, abs=1e-12)


@settings(max_examples=300, deadline=None)
@given(unit, unit, unit)
def test_monotone_in_the_error_input(e1, e2, r):
    table = fuzzy_surface.fuzzy_surface()
    lo, hi = sorted((e1, e2))
    assert fuzzy_surface.evaluate_surface(table, lo, r) <= fuzzy_surface.evaluate_surface(table, hi, r) + 1e-12


def test_whole_table_monotone_in_both_inputs(table):
    assert np.diff(table, axis=0).min() >= -1e-12
    assert np.diff(table, axis=1).min() >= -1e-12
    # strictly increasing along the error axis at zero rate (no dead band)
    assert np.all(np.diff(table[:, table.shape[1] // 2]) > 0)


@settings(max_examples=300, deadline=None)
@given(st.floats(-10, 10, allow_nan=False), st.floats(-10, 10, allow_nan=False))
def test_bounded_by_full_scale(e, r):
    table = fuzzy_surface.fuzzy_surface()
    assert abs(fuzzy_surface.evaluate_surface(table, e, r)) <= 1.0


def test_rule_base_has_49_rules_on_7_triangular_sets():
    system = fuzzy_surface.build_rule_base()
    rules = list(system.rules)
    assert len(rules) == 49
    for variable in list(system.antecedents) + list(system.consequents):
        assert list(variable.terms) == list(fuzzy_surface.SET_NAMES)


def _built_rules(system) -> dict[tuple[str, str], str]:
    """``{(error set, rate set): torque set}`` read back from the rules scikit-fuzzy holds."""
    out = {}
    for rule in system.rules:
        terms = {t.parent.label: t.label for t in rule.antecedent_terms}
        assert set(terms) == {"error", "rate"}, "a rule reads something else than error AND rate"
        assert rule.and_func is np.multiply, "product AND"
        (consequent,) = rule.consequent
        assert consequent.term.parent.label == "torque"
        key = (terms["error"], terms["rate"])
        assert key not in out, f"two rules for {key}"
        out[key] = consequent.term.label
    return out


def test_built_rules_are_the_pd_like_diagonal_rule_base():
    """The rules the controller's surface is computed from (read back from scikit-fuzzy, not the table
    constant): one per pair of sets, output set ``clip(i + j - 3)`` (error and rate add up, saturating
    at NB/PB), hence odd (NB, NB -> NB mirrors PB, PB -> PB) and monotone in both inputs."""
    names = ["NB", "NM", "NS", "ZE", "PS", "PM", "PB"]
    system = fuzzy_surface.build_rule_base(31)
    built = _built_rules(system)
    assert set(built) == {(a, b) for a in names for b in names}
    for i, a in enumerate(names):
        for j, b in enumerate(names):
            assert built[(a, b)] == names[min(max(i + j - 3, 0), 6)], (a, b)
            assert names.index(built[(names[6 - i], names[6 - j])]) == 6 - names.index(built[(a, b)])  # odd
    (torque,) = system.consequents
    assert torque.accumulation_method is fuzzy_surface.bounded_sum and torque.defuzzify_method == "centroid"


def test_surface_key_follows_the_code_that_computes_the_surface(tmp_path):
    """The disk cache of the surface is keyed on the source of the code computing it: an edit to the
    inference code of a copy of the package selects a new table; an edit elsewhere keeps it."""
    import shutil
    from pathlib import Path

    import sim_core

    package = tmp_path / "sim_core"
    shutil.copytree(Path(sim_core.__file__).parent, package, ignore=shutil.ignore_patterns("__pycache__"))
    before = fuzzy_surface.surface_key(13, package=package)
    assert before == fuzzy_surface.surface_key(13)
    lqr = package / "controllers" / "lqr.py"
    lqr.write_text(lqr.read_text() + "\n# edited\n")
    assert fuzzy_surface.surface_key(13, package=package) == before
    source = package / "controllers" / "fuzzy_surface.py"
    text = source.read_text()
    assert "np.minimum(total, 1.0)" in text or "bounded_sum" in text
    source.write_text(text.replace("def bounded_sum(*memberships):", "def bounded_sum(*memberships):  # edited", 1))
    assert fuzzy_surface.surface_key(13, package=package) != before


def test_skfuzzy_deprecation_warning_is_filtered_only_inside():
    before = list(warnings.filters)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fuzzy_surface.library_output(np.array([0.2]), np.array([-0.4]))
        fuzzy_surface.library_output(np.array([0.2]), np.array([-0.4]), vectorised=True)
    # The filter does not leak out of the calls.
    assert warnings.filters == before


def test_compile_is_cached_in_process_and_on_disk(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    fuzzy_surface.clear_memory_cache()
    size = 13
    first = fuzzy_surface.fuzzy_surface(size)
    files = list((tmp_path / "quadsat" / "fuzzy").glob("surface-*.npy"))
    assert len(files) == 1
    assert fuzzy_surface.fuzzy_surface(size) is first            # in-process

    def no_compile(*args):
        raise AssertionError("compiled again although cached on disk")

    monkeypatch.setattr(fuzzy_surface, "_compile", no_compile)
    fuzzy_surface.clear_memory_cache()
    again = fuzzy_surface.fuzzy_surface(size)                     # from disk
    assert np.array_equal(again, first)
    assert fuzzy_surface.surface_key(13) != fuzzy_surface.surface_key(19)
    fuzzy_surface.clear_memory_cache()


# --- the controller ------------------------------------------------------------------------------
def _roll_torque(controller, angle_rad: float, rate_rad_s: float = 0.0) -> float:
    """U2 at a roll of ``angle_rad`` about x, level hover reference at the vehicle's position."""
    x = np.zeros(13)
    x[6:10] = quaternion.from_euler_zyx(0.0, 0.0, angle_rad)
    x[10] = rate_rad_s
    ref = Scenario().reference.sample(np.zeros(1))[0]
    u = run_controller(controller, 0.0, x[None], ref, memory=np.tile(controller.initial_memory(), (1, 1)))
    return float(u[0, 1])


def test_controller_torque_is_restoring_odd_monotone_and_bounded(os4):
    c = FuzzySettings().build(os4)
    limit = effective_input_limits(os4)[2]
    angles = np.radians(np.linspace(-60, 60, 61))
    torques = np.array([_roll_torque(c, a) for a in angles])
    assert _roll_torque(c, 0.0) == 0.0
    assert np.allclose(torques, -torques[::-1], atol=1e-12)
    assert np.all(np.diff(torques) <= 1e-12)              # more roll, more restoring torque
    assert np.all(np.abs(torques) <= limit * (1 + 1e-12))
    # saturates at the flown fraction of the axis limit (the OS4's motor lag slows its loop: 0.9)
    assert torques[0] == pytest.approx(c.parameters[P_OUTPUT_GAIN] * limit)
    assert c.parameters[P_OUTPUT_GAIN] == pytest.approx(0.9)
    # rate damping has the right sign
    assert _roll_torque(c, 0.0, 1.0) < 0.0 < _roll_torque(c, 0.0, -1.0)


def test_settings_reject_bad_gains():
    with pytest.raises(ValidationError, match="output_gain"):
        FuzzySettings(output_gain=(1.5, 1.0, 1.0))
    with pytest.raises(ValidationError, match="error_gain_1_rad"):
        FuzzySettings(error_gain_1_rad=(-1.0, 1.0, 1.0))


def test_outer_loops_are_selectable(os4):
    lqr_outer = FuzzySettings(outer_loop="lqr").build(os4)
    pd_outer = FuzzySettings(outer_loop="pd").build(os4)
    kp_lqr = np.array(lqr_outer.info["outer_loop"]["position_gain_1_s2"])
    kp_pd = np.array(pd_outer.info["outer_loop"]["position_gain_1_s2"])
    assert np.allclose(np.diag(kp_pd), FuzzySettings().position_kp_1_s2)
    assert not np.allclose(kp_lqr, kp_pd)


# --- closed loop ---------------------------------------------------------------------------------
def _scenario(controller: dict, **overrides) -> Scenario:
    data = dict(vehicle="os4", controller=controller, reference={"type": "hover", "position_m": (0, 0, 1)},
                initial_state={"position_m": (0, 0, 1)}, duration_s=6.0, physics_rate_hz=500, control_rate_hz=100)
    data.update(overrides)
    return Scenario.model_validate(data)


@pytest.mark.parametrize("outer_loop", ["lqr", "pd"])
def test_fuzzy_stabilises_an_attitude_step(outer_loop):
    step = {"type": "attitude_step", "position_m": (0, 0, 1), "at_s": 0.5,
            "quaternion": (math.cos(math.radians(15)), 0, 0, math.sin(math.radians(15)))}
    tilted = quaternion.from_euler_zyx(0.0, math.radians(-10), math.radians(20)).tolist()
    batch = simulate_batch([
        _scenario({"type": "fuzzy", "outer_loop": outer_loop}, reference=step),
        _scenario({"type": "fuzzy", "outer_loop": outer_loop},
                  initial_state={"position_m": (0, 0, 1), "quaternion": tilted}),
    ])
    for run in batch:
        assert not run.metrics["diverged"]
        final_attitude_error = quaternion.angle(quaternion.error(run.states[-1, 6:10], run.reference[-1, 11:15]))
        assert math.degrees(final_attitude_error) < 0.2
        assert np.abs(run.states[-1, :3] - run.reference[-1, :3]).max() < 5e-3
        assert np.abs(run.states[-1, 10:13]).max() < 1e-2
    # The heading step is reached within 2 s without more than 2° overshoot.
    run = batch[0]
    yaw, _, _ = quaternion.to_euler_zyx(run.states[:, 6:10])
    after = run.time_s >= 2.5
    assert np.abs(np.degrees(yaw[after]) - 30.0).max() < 1.0
    assert np.degrees(yaw).max() < 32.0


@pytest.mark.parametrize("mass_scale", [0.8, 1.2])
def test_fuzzy_holds_hover_under_mass_mismatch(mass_scale):
    scenario = _scenario({"type": "fuzzy"}, plant={"mass_scale": mass_scale}, duration_s=8.0)
    run = simulate_batch([scenario])[0]
    assert not run.metrics["diverged"]
    # No integral action: the position loop settles where its z stiffness carries the missing weight,
    # Kp_z e_z = (mass_scale - 1) g.
    kp_z = run.controller.info["outer_loop"]["position_gain_1_s2"][2][2]
    expected = -(mass_scale - 1.0) * 9.81 / kp_z
    assert run.states[-1, 2] - 1.0 == pytest.approx(expected, rel=0.05)
    assert np.abs(run.states[-1, 3:6]).max() < 1e-3
    assert np.abs(run.states[-1, :2]).max() < 1e-4


# --- the design for the motor lag ----------------------------------------------------------------
def _lagged_loop(A, B, K, tau):
    """The linear loop ``δU = -K x`` closed through a first-order lag on U (the test's own construction)."""
    n, m = B.shape
    top = np.hstack([A, B])
    bottom = np.hstack([-K / tau, -np.eye(m) / tau])
    return np.vstack([top, bottom])


def _least_damping(matrix):
    eigenvalues = np.linalg.eigvals(matrix)
    eigenvalues = eigenvalues[np.abs(eigenvalues) > 1e-9]
    return float(np.min(-eigenvalues.real / np.abs(eigenvalues)))


@pytest.mark.parametrize("preset", ["crazyflie", "os4"])
@pytest.mark.parametrize("outer_loop", ["lqr", "pd"])
def test_motor_lag_design_damps_the_loop_closed_through_the_lag(preset, outer_loop):
    vehicle = PRESETS[preset]
    settings = FuzzySettings(outer_loop=outer_loop)
    c = settings.build(vehicle)
    lag = c.info["motor_lag_design"]
    s = np.array(lag["time_scale"])
    _, _, model = settings.outer_loop_design(vehicle)
    limits = effective_input_limits(vehicle)
    tau = vehicle.motor_time_constant_s
    slopes = (1.0, *surface_slopes_at_zero(fuzzy_surface.fuzzy_surface()))

    def least(scale):
        torque = np.asarray(settings.output_gain) * scale * limits[2:5]
        worst = math.inf
        for slope in slopes:
            K = linear_gain(model, vehicle.mass_kg, slope * torque * np.asarray(settings.error_gain_1_rad) * scale,
                            slope * torque * np.asarray(settings.rate_gain_s_rad), True)
            worst = min(worst, _least_damping(_lagged_loop(model.A, model.B, K, tau)))
        return worst

    # The flown gains are the settings' slowed by s per axis (output and error gains x s; roll and
    # pitch alike), and the loop they close through the lag is damped by at least 0.2; the settings'
    # own gains are not, nor is the loop with either axis group one step less slowed (s / 0.9): the
    # design slows the loop no more than it must.
    np.testing.assert_allclose(c.parameters[P_OUTPUT_GAIN:P_OUTPUT_GAIN + 3], np.asarray(settings.output_gain) * s)
    np.testing.assert_allclose(c.parameters[P_ERROR_GAIN:P_ERROR_GAIN + 3], np.asarray(settings.error_gain_1_rad) * s)
    np.testing.assert_allclose(c.parameters[P_RATE_GAIN:P_RATE_GAIN + 3], settings.rate_gain_s_rad)
    assert s[0] == s[1]
    assert least(s) >= 0.2
    assert least(np.ones(3)) < 0.2
    for group in ([0, 1], [2]):
        if s[group[0]] < 1.0:
            faster = s.copy()
            faster[group] /= 0.9
            assert least(faster) < 0.2
    assert lag["damping_ratio"] == pytest.approx(least(s), abs=1e-9)
    # The Crazyflie (72 ms lag against a small inertia) needs a far slower roll and pitch loop than
    # the OS4; neither's yaw loop (a smaller authority for its inertia) needs slowing.
    assert s[2] == 1.0
    if preset == "crazyflie":
        assert s[0] < 0.3
    else:
        assert 0.8 < s[0] < 1.0


def test_motor_lag_design_leaves_an_ideal_motor_and_a_switched_off_design_alone():
    ideal = vehicle_from_preset("crazyflie", IDEAL_OVERRIDES)
    settings = FuzzySettings()
    for c in (settings.build(ideal), FuzzySettings(motor_lag_design=False).build(PRESETS["crazyflie"])):
        assert c.info["motor_lag_design"]["time_scale"] == [1.0, 1.0, 1.0]
        np.testing.assert_array_equal(c.parameters[P_OUTPUT_GAIN:P_OUTPUT_GAIN + 3], settings.output_gain)
        np.testing.assert_array_equal(c.parameters[P_ERROR_GAIN:P_ERROR_GAIN + 3], settings.error_gain_1_rad)


@pytest.mark.parametrize("outer_loop", ["lqr", "pd"])
@pytest.mark.parametrize("rate_feedforward", [True, False])
@pytest.mark.parametrize("yaw", [0.0, 1.0])
def test_design_model_is_the_compiled_law_near_hover(outer_loop, rate_feedforward, yaw):
    # U = (m g, 0, 0, 0) - K x to first order, K the design's linear model (fuzzy.linear_gain) at
    # the surface's slope at the origin, the rate feed-forward's finite difference included: the
    # previous attitude reference is the law's own at the state one control period earlier on the
    # linear flow.
    vehicle = PRESETS["crazyflie"]
    settings = FuzzySettings(outer_loop=outer_loop, rate_feedforward=rate_feedforward)
    scenario = Scenario(vehicle="crazyflie", controller=settings.model_dump(),
                        reference={"type": "hover", "yaw_rad": yaw, "position_m": (0.3, -0.2, 1.0)})
    c = settings.build(vehicle, scenario.design_context)
    _, _, model = settings.outer_loop_design(vehicle, scenario.design_context)
    slope_error, slope_rate = surface_slopes_at_zero(fuzzy_surface.fuzzy_surface())
    torque = c.parameters[P_OUTPUT_GAIN:P_OUTPUT_GAIN + 3] * effective_input_limits(vehicle)[2:5]
    K = linear_gain(model, vehicle.mass_kg, slope_error * torque * c.parameters[P_ERROR_GAIN:P_ERROR_GAIN + 3],
                    slope_rate * torque * c.parameters[P_RATE_GAIN:P_RATE_GAIN + 3], rate_feedforward)
    ref = scenario.reference.sample(np.zeros(1))[0]
    direction = np.random.default_rng(3).normal(size=12)
    dt = 1e-3
    errors = []
    for eps in (1e-4, 1e-5):   # the thrust's tilt term is quadratic and large against its linear part
        dz = direction * eps
        memory = np.tile(c.initial_memory(), (1, 1))
        previous = dz - dt * (model.A @ dz)
        for zeta in (previous, dz):
            state = state_from_zeta(_at_reference(zeta, ref), yaw)
            u = run_controller(c, 0.0, state, ref, dt=dt, memory=memory)[0]
        linear = -K @ dz
        errors.append(np.max(np.abs(u - np.array([vehicle.weight_n, 0, 0, 0]) - linear)) / np.max(np.abs(linear)))
    assert errors[1] < 2e-3
    assert errors[1] < 0.2 * errors[0]


def _at_reference(zeta, ref):
    shifted = np.array(zeta, dtype=float)
    shifted[[6, 8, 10]] += ref[:3]
    return shifted


def test_fuzzy_defaults_fly_the_crazyflie_with_its_motor_lag():
    # The Crazyflie preset's 72 ms motor lag: the default gains, designed for it, hold a hover from an
    # offset and fly a 1 m step to rest; the same gains flown as set (no design for the lag) diverge.
    hover = {"type": "hover", "position_m": (0, 0, 1)}
    step = {"type": "step", "from_m": (0, 0, 1), "to_m": (1, 0, 1), "at_s": 1.0}
    common = dict(vehicle="crazyflie", duration_s=10.0)
    batch = simulate_batch([
        _scenario({"type": "fuzzy"}, reference=hover, initial_state={"position_m": (0.1, -0.1, 0.9)}, **common),
        _scenario({"type": "fuzzy"}, reference=step, **common),
        _scenario({"type": "fuzzy", "motor_lag_design": False}, reference=step, **common),
    ])
    for run in (batch[0], batch[1]):
        assert not run.metrics["diverged"]
        assert max(abs(v) for v in run.metrics["final_error_m"].values()) < 2e-3
        assert np.abs(run.states[-1, 3:6]).max() < 2e-3
        assert np.abs(run.states[-1, 10:13]).max() < 1e-2
    assert batch[1].metrics["overshoot_percent"]["x"] < 1.0
    assert batch[2].metrics["diverged"]


def test_fuzzy_defaults_track_the_paper_circle_on_both_presets_with_motor_lag():
    # Both presets as they are (motor lag and rotor drag on), the defaults' feed-forward on: the
    # circle is flown a few degrees behind and a few per cent inside (the rotor drag is not fed
    # forward; docs/DESIGN.md §9.5), never diverging or drifting off.
    circle = {"type": "circle", "center_m": (0, 0, 1), "radius_m": 1.0, "period_s": 10.0}
    batch = simulate_batch([_scenario({"type": "fuzzy"}, vehicle=vehicle, reference=circle,
                                      initial_state={"position_m": (1, 0, 1)}, duration_s=20.0)
                            for vehicle in ("crazyflie", "os4")])
    for run in (batch[0], batch[1]):
        m = run.metrics
        assert not m["diverged"]
        for axis in ("x", "y"):
            assert 0.0 < m["phase_lag_deg"][axis] < 5.0
            assert 0.93 < m["amplitude_ratio"][axis] < 1.0
        assert -0.07 < m["mean_radial_error_m"] < 0.0
        assert np.abs(run.states[-1, 10:13]).max() < 0.1
