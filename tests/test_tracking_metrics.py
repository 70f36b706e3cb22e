"""Tracking metrics: known answers on constructed records, and the closed-loop lag the LQR gains predict."""
import math

import numpy as np
import pytest

from sim_core.controllers.base import Controller
from sim_core.integrate import ACCUMULATOR_SIZE
from sim_core.metrics import compute_metrics, metric_record_every
from sim_core.scenario import Scenario
from sim_core.simulate import BatchResult, build_controller, simulate, simulate_batch
from sim_core.vehicle import PRESETS

LEGACY_KEYS = {"rms_error_m", "max_error_m", "final_error_m", "max_rotor_speed_rad_s", "energy_j",
               "saturation_fraction", "rms_attitude_error_deg", "max_attitude_error_deg", "diverged",
               "diverged_at_s", "divergence_reason", "simulated_s"}
NEW_KEYS = {"steady_state_error_m", "steady_state_error_percent", "commanded_step_m", "overshoot_percent",
            "settling_time_s", "phase_lag_deg", "phase_lag_s", "amplitude_ratio", "saturation_time_s",
            "input_saturation_time_s", "lqr_cost"}


def constructed(scenario: Scenario, positions: np.ndarray, inputs: np.ndarray | None = None,
                controller: Controller | None = None) -> dict:
    """Metrics of a one-member batch whose recorded rows are ``positions`` (R, 3) on the scenario's grid."""
    t = scenario.time_grid()
    ref = scenario.reference.sample(t)
    records = np.zeros((1, len(t), 21))
    records[0, :, 0:3] = positions
    records[0, :, 3:6] = np.gradient(positions, t, axis=0)
    records[0, :, 6] = 1.0
    hover = scenario.nominal_vehicle.weight_n
    records[0, :, 17] = hover
    if inputs is not None:
        records[0, :, 17:21] = inputs
    batch = BatchResult(scenarios=[scenario], controllers=[controller or build_controller(scenario)], time_s=t,
                        records=records, reference=ref[None], accumulators=np.zeros((1, ACCUMULATOR_SIZE)),
                        status=np.array([[0.0, np.nan]]), record_every=1, wall_time_s=0.0)
    return compute_metrics(batch)[0]


def test_step_metrics_of_a_second_order_response():
    # z(t) after a unit step at 1 s: final value 0.9 (10 % short), damping 0.4, ω_n = 3.
    scenario = Scenario(controller={"type": "pd"}, physics_rate_hz=200, control_rate_hz=100, duration_s=20.0,
                        reference={"type": "step", "from_m": (0, 0, 0), "to_m": (0, 0, 1), "at_s": 1.0})
    t = scenario.time_grid()
    zeta, wn = 0.4, 3.0
    wd = wn * math.sqrt(1 - zeta**2)
    tau = np.clip(t - 1.0, 0.0, None)
    unit = 1 - np.exp(-zeta * wn * tau) * (np.cos(wd * tau) + zeta / math.sqrt(1 - zeta**2) * np.sin(wd * tau))
    p = np.zeros((len(t), 3))
    p[:, 2] = 0.9 * unit
    m = constructed(scenario, p)
    assert m["commanded_step_m"] == {"x": None, "y": None, "z": 1.0}
    assert m["steady_state_error_m"]["z"] == pytest.approx(-0.1, abs=1e-6)
    assert m["steady_state_error_percent"]["z"] == pytest.approx(10.0, abs=1e-4)
    # Overshoot beyond the final value, as % of the commanded step.
    expected_overshoot = 90.0 * math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2))
    assert m["overshoot_percent"]["z"] == pytest.approx(expected_overshoot, rel=1e-3)
    # Settling into ±2 % of the step around the final value, counted from the step, on the rows the
    # metrics use (every metric_record_every-th step: 2 here).
    k = metric_record_every(scenario.steps)
    outside = np.nonzero(np.abs(p[::k, 2] - 0.9) > 0.02)[0]
    assert m["settling_time_s"]["z"] == pytest.approx(t[::k][outside[-1] + 1] - 1.0, abs=1e-9)
    assert 2.0 < m["settling_time_s"]["z"] < 4.0 / (zeta * wn) + 0.5
    assert m["steady_state_error_percent"]["x"] is None and m["overshoot_percent"]["x"] is None
    assert LEGACY_KEYS | NEW_KEYS <= m.keys()
    assert m["lqr_cost"] is None and m["input_saturation_time_s"] is None  # PD has no Q, R or reported limits


def test_a_response_that_never_settles_has_no_settling_time():
    scenario = Scenario(controller={"type": "pd"}, physics_rate_hz=100, duration_s=10.0,
                        reference={"type": "step", "from_m": (0, 0, 0), "to_m": (1, 0, 0), "at_s": 0.0})
    t = scenario.time_grid()
    p = np.zeros((len(t), 3))
    p[:, 0] = 1.0 + 0.2 * np.sin(5 * t)
    assert constructed(scenario, p)["settling_time_s"]["x"] is None


@pytest.mark.parametrize("lag_deg, ratio", [(0.0, 1.0), (30.0, 0.8), (75.0, 0.5)])
def test_phase_lag_and_amplitude_on_a_circle(lag_deg, ratio):
    scenario = Scenario(controller={"type": "pd"}, physics_rate_hz=200, control_rate_hz=100, duration_s=25.0,
                        reference={"type": "circle", "center_m": (0, 0, 1), "radius_m": 2.0, "period_s": 8.0})
    t = scenario.time_grid()
    w = 2 * math.pi / 8.0
    lag = math.radians(lag_deg)
    p = np.column_stack([2 * ratio * np.cos(w * t - lag), 2 * ratio * np.sin(w * t - lag), np.full_like(t, 1.0)])
    m = constructed(scenario, p)
    for axis in ("x", "y"):
        assert m["phase_lag_deg"][axis] == pytest.approx(lag_deg, abs=1e-6)
        assert m["phase_lag_s"][axis] == pytest.approx(lag / w, abs=1e-6)
        assert m["amplitude_ratio"][axis] == pytest.approx(ratio, rel=1e-6)
    assert m["phase_lag_deg"]["z"] is None
    assert m["steady_state_error_m"]["z"] == pytest.approx(0.0, abs=1e-12)
    # The error turns with the reference: no steady-state error on x and y, but its size and the radius.
    assert m["steady_state_error_m"]["x"] is None and m["steady_state_error_m"]["y"] is None
    assert m["mean_radial_error_m"] == pytest.approx(2.0 * (ratio - 1.0), abs=1e-9)
    assert m["mean_error_m"] == pytest.approx(2.0 * abs(ratio * complex(math.cos(lag), -math.sin(lag)) - 1.0), rel=1e-9)


def test_phase_lag_at_the_second_harmonic_of_a_figure_eight():
    scenario = Scenario(controller={"type": "pd"}, physics_rate_hz=200, control_rate_hz=100, duration_s=30.0,
                        reference={"type": "figure_eight", "center_m": (0, 0, 1), "size_m": 2.0, "period_s": 10.0})
    t = scenario.time_grid()
    w = 2 * math.pi / 10.0
    p = np.column_stack([np.sin(w * t - 0.2), 0.5 * np.sin(2 * w * t - 0.5), np.ones_like(t)])
    m = constructed(scenario, p)
    assert m["phase_lag_deg"]["x"] == pytest.approx(math.degrees(0.2), abs=1e-6)
    assert m["phase_lag_deg"]["y"] == pytest.approx(math.degrees(0.5), abs=1e-6)
    assert m["phase_lag_s"]["y"] == pytest.approx(0.5 / (2 * w), abs=1e-6)


def test_lqr_cost_and_input_saturation_of_constructed_records():
    scenario = Scenario(controller={"type": "lqr"}, physics_rate_hz=100, duration_s=4.0,
                        reference={"type": "hover", "position_m": (0, 0, 1)})
    controller = build_controller(scenario)
    t = scenario.time_grid()
    p = np.tile([0.0, 0.0, 0.8], (len(t), 1))   # 0.2 m low throughout, at rest, level
    u = np.tile([controller.info["input_limits"]["U1_max"], 0.0, 0.0, 0.0], (len(t), 1))
    u[t >= 1.0, 0] = scenario.nominal_vehicle.weight_n     # U1 at its limit for the first second only
    m = constructed(scenario, p, u, controller)
    q_z = controller.info["Q_diag"][10]
    r_1 = controller.info["R_diag"][0]
    du = controller.info["input_limits"]["U1_max"] - scenario.nominal_vehicle.weight_n
    expected = q_z * 0.2**2 * 4.0 + r_1 * du**2 * 1.0
    assert m["lqr_cost"] == pytest.approx(expected, rel=1e-2)   # trapezoid across the switch
    assert m["input_saturation_time_s"] == {"U1": pytest.approx(1.0), "U2": 0.0, "U3": 0.0, "U4": 0.0}


def test_lqr_lag_on_a_small_circle_is_what_its_linear_closed_loop_predicts():
    # Without feed-forward ζ_ref holds only the reference position: x(s)/x_ref(s) = e_xᵀ (sI - A + BK)⁻¹ B K e_x.
    scenario = Scenario(controller={"type": "lqr"}, reference={"type": "circle", "radius_m": 0.2, "period_s": 8.0},
                        initial_state={"position_m": (0.2, 0.0, 1.0)}, duration_s=24.0)
    run = simulate(scenario, record_every=10)
    info = run.controller.info
    A, B, K = (np.array(info[k]) for k in ("A", "B", "gains"))
    w = 2 * math.pi / 8.0
    x = info["state_order"].index("x")
    h = np.linalg.solve(1j * w * np.eye(12) - (A - B @ K), B @ K[:, x])[x]
    m = run.metrics
    # The 100 Hz zero-order hold could add up to ω T / 2 = 0.2°; the tolerance is half of that.
    assert m["phase_lag_deg"]["x"] == pytest.approx(-math.degrees(np.angle(h)), abs=0.1)
    assert m["amplitude_ratio"]["x"] == pytest.approx(abs(h), rel=0.01)
    assert m["phase_lag_deg"]["x"] > 10.0  # the paper's "phase error" is real here
    assert m["lqr_cost"] > 0


def test_steady_state_error_percent_of_the_lqr_under_a_heavy_plant():
    base = dict(reference={"type": "step", "from_m": (0, 0, 0), "to_m": (0, 0, 0.5), "at_s": 0.5}, duration_s=15.0)
    batch = simulate_batch([Scenario(controller={"type": "lqr"}, plant={"mass_scale": s}, **base) for s in (1.0, 1.2)],
                           record_every=10)
    nominal, heavy = (r.metrics for r in batch)
    assert nominal["steady_state_error_percent"]["z"] < 0.1
    k_z = np.array(batch[1].controller.info["gains"])[0, 10]
    expected = 100 * 0.2 * PRESETS["os4"].weight_n / k_z / 0.5
    assert heavy["steady_state_error_percent"]["z"] == pytest.approx(expected, rel=0.02)
    assert heavy["saturation_time_s"] == pytest.approx(heavy["saturation_fraction"] * heavy["simulated_s"])
