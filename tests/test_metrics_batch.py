"""``compute_metrics`` across the members of a batch equals the per-member computation it replaced.

The oracle below is ``sim_core/metrics.py`` as it was before the metrics were computed across members
(revision 21a79be), member by member on the run views; it lives only here. Batches mix controllers,
references (shared and per member, periodic or not), plants, sampling and diverging members, and
every member's dictionary must equal the oracle's: same keys in the same order, same None / bool /
str entries, floats to 1e-12 relative (1e-15 absolute near zero).
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from sim_core import quaternion
from sim_core.integrate import (ACCUMULATOR_SIZE, A_ENERGY, A_MAX_ATTITUDE_ERROR, A_MAX_ERROR, A_MAX_ROTOR_SPEED,
                                A_SATURATED_STEPS, A_SSE, A_SSE_ATTITUDE, A_STEPS, DIVERGED_NOT_FINITE,
                                DIVERGENCE_REASONS)
from sim_core.metrics import (_periodic_window, accumulator_metrics, compute_metrics,  # the window is not batched
                              metric_rows, run_warnings)
from sim_core.scenario import Scenario
from sim_core.simulate import BatchResult, build_controller, simulate, simulate_batch

# --- oracle: sim_core/metrics.py at 21a79be, per member --------------------------------------------------
AXES = ("x", "y", "z")
FINAL_WINDOW_FRACTION = 0.1
SETTLING_BAND = 0.02
MIN_STEP_M = 1e-6


def _axes(values):
    return {axis: float(v) for axis, v in zip(AXES, values)}


def _none_axes():
    return {axis: None for axis in AXES}


def oracle_accumulator_metrics(batch):
    acc = batch.accumulators
    steps = np.maximum(acc[:, A_STEPS], 1.0)
    rms = np.sqrt(acc[:, A_SSE:A_SSE + 3] / steps[:, None])
    out = []
    for i, scenario in enumerate(batch.scenarios):
        code = int(batch.status[i, 0])
        out.append({
            "rms_error_m": _axes(rms[i]),
            "max_error_m": _axes(acc[i, A_MAX_ERROR:A_MAX_ERROR + 3]),
            "max_rotor_speed_rad_s": float(acc[i, A_MAX_ROTOR_SPEED]),
            "energy_j": float(acc[i, A_ENERGY]),
            "saturation_fraction": float(acc[i, A_SATURATED_STEPS] / steps[i]),
            "rms_attitude_error_deg": math.degrees(math.sqrt(acc[i, A_SSE_ATTITUDE] / steps[i])),
            "max_attitude_error_deg": math.degrees(acc[i, A_MAX_ATTITUDE_ERROR]),
            "diverged": code != 0,
            "diverged_at_s": None if code == 0 else float(batch.status[i, 1]),
            "divergence_reason": DIVERGENCE_REASONS.get(code),
            "simulated_s": float(acc[i, A_STEPS] * scenario.physics_dt_s),
            "saturation_time_s": float(acc[i, A_SATURATED_STEPS] * scenario.physics_dt_s),
        })
    return out


def oracle_compute_metrics(batch):
    batch = metric_rows(batch)   # issue 24: the rows of the metric grid (a view)
    out = []
    for run, base in zip(batch, oracle_accumulator_metrics(batch)):
        states = run.states
        ref = run.reference
        final_error = states[-1, :3] - ref[-1, :3] if len(states) else np.full(3, np.nan)
        m = {"rms_error_m": base.pop("rms_error_m"), "max_error_m": base.pop("max_error_m"),
             "final_error_m": _axes(final_error), **base}
        m.update(oracle_tracking_metrics(run))
        m["warnings"] = run_warnings(run.scenario)
        extra = getattr(run.scenario.reference, "extra_metrics", None)
        if extra is not None:
            m.update(extra(run))
        out.append(m)
    return out


def _step_metrics(t, p, p_ref, diverged, period_s):
    n = len(t)
    window = max(1, int(math.ceil(FINAL_WINDOW_FRACTION * n)))
    periodic = _periodic_window(t, period_s)
    final = periodic or window
    steady = (p[-final:] - p_ref[-final:]).mean(axis=0) if n else np.full(3, np.nan)
    out = {
        "steady_state_error_m": _axes(steady) if n and not diverged else _none_axes(),
        "commanded_step_m": _none_axes(),
        "steady_state_error_percent": _none_axes(),
        "overshoot_percent": _none_axes(),
        "settling_time_s": _none_axes(),
    }
    if periodic and not diverged:
        # Issue 24: on a periodic reference, none on the axes where the reference moves over the window
        # (an error turning with it would average away).
        for j, axis in enumerate(AXES):
            if np.ptp(p_ref[-final:, j]) > 1e-12:
                out["steady_state_error_m"][axis] = None
    if n < 2 or diverged:
        return out
    p_axes, p_ref_axes = [p[:, j].copy() for j in range(3)], [p_ref[:, j].copy() for j in range(3)]
    still = [np.ptp(column[-window:]) <= 1e-12 for column in p_ref_axes]
    final_ref = p_ref[-1]
    step = final_ref - p[0]
    final_value = p[-window:].mean(axis=0)
    for j, axis in enumerate(AXES):
        if not still[j] or abs(step[j]) < MIN_STEP_M:
            continue
        size = abs(step[j])
        out["commanded_step_m"][axis] = float(step[j])
        out["steady_state_error_percent"][axis] = float(100.0 * abs(steady[j]) / size)
        beyond = (p_axes[j] - final_value[j]) * np.sign(step[j])
        out["overshoot_percent"][axis] = float(100.0 * max(0.0, beyond.max()) / size)
        changed = np.nonzero(np.abs(p_ref_axes[j] - final_ref[j]) > 1e-12)[0]
        t0 = t[changed[-1] + 1] if len(changed) else t[0]
        outside = np.nonzero(np.abs(p_axes[j] - final_value[j]) > SETTLING_BAND * size)[0]
        if len(outside) == 0:
            out["settling_time_s"][axis] = 0.0
        elif outside[-1] < n - window:
            out["settling_time_s"][axis] = float(max(0.0, t[outside[-1] + 1] - t0))
    return out


def _phase_metrics(t, p, p_ref, period_s):
    out = {"phase_lag_deg": _none_axes(), "phase_lag_s": _none_axes(), "amplitude_ratio": _none_axes(),
           "mean_error_m": None, "mean_radial_error_m": None}
    samples = _periodic_window(t, period_s)
    if samples is None:
        return out
    start = len(t) - samples
    # Issue 24: the error magnitude and the radial error about the reference's centre over the window.
    centre = p_ref[start:].mean(axis=0)
    out["mean_error_m"] = float(np.linalg.norm(p[start:] - p_ref[start:], axis=1).mean())
    out["mean_radial_error_m"] = float((np.linalg.norm(p[start:] - centre, axis=1)
                                        - np.linalg.norm(p_ref[start:] - centre, axis=1)).mean())
    tw = t[start:] - t[start]
    w = 2.0 * math.pi / period_s
    basis = np.column_stack([np.ones_like(tw), tw, np.cos(w * tw), np.sin(w * tw), np.cos(2 * w * tw),
                             np.sin(2 * w * tw)])
    coeffs_ref = np.linalg.lstsq(basis, p_ref[start:], rcond=None)[0]
    coeffs_resp = np.linalg.lstsq(basis, p[start:], rcond=None)[0]
    for j, axis in enumerate(AXES):
        harmonics_ref = [complex(coeffs_ref[2 + 2 * h, j], -coeffs_ref[3 + 2 * h, j]) for h in range(2)]
        harmonics_resp = [complex(coeffs_resp[2 + 2 * h, j], -coeffs_resp[3 + 2 * h, j]) for h in range(2)]
        h = int(np.argmax(np.abs(harmonics_ref)))
        c_ref, c_resp = harmonics_ref[h], harmonics_resp[h]
        if abs(c_ref) < 1e-6:
            continue
        out["amplitude_ratio"][axis] = float(abs(c_resp) / abs(c_ref))
        if abs(c_resp) > 0:
            lag = float(np.angle(c_ref / c_resp))
            out["phase_lag_deg"][axis] = math.degrees(lag)
            out["phase_lag_s"][axis] = lag / ((h + 1) * w)
    return out


def _input_saturation(t, u, info):
    limits = info.get("input_limits")
    if not limits or len(t) < 2:
        return None
    dt = np.diff(t)
    tol = 1e-9
    at_limit = {
        "U1": (u[:-1, 0] >= limits["U1_max"] * (1 - tol)) | (u[:-1, 0] <= limits["U1_min"] + tol * limits["U1_max"]),
        "U2": np.abs(u[:-1, 1]) >= limits["U2_max"] * (1 - tol),
        "U3": np.abs(u[:-1, 2]) >= limits["U3_max"] * (1 - tol),
        "U4": np.abs(u[:-1, 3]) >= limits["U4_max"] * (1 - tol),
    }
    return {name: float(np.sum(dt[flag])) for name, flag in at_limit.items()}


def oracle_lqr_cost(run):
    info = run.controller.info
    if "Q_diag" not in info or "R_diag" not in info:
        return None
    t = run.time_s
    if len(t) < 2:
        return 0.0
    q_diag = np.asarray(info["Q_diag"], dtype=float)[:12]
    r_diag = np.asarray(info["R_diag"], dtype=float)
    s = run.states
    ref = run.reference
    e = quaternion.error(s[:, 6:10], ref[:, 11:15])[:, 1:4]
    zeta = np.column_stack([e[:, 0], s[:, 10], e[:, 1], s[:, 11], e[:, 2], s[:, 12],
                            s[:, 0] - ref[:, 0], s[:, 3] - ref[:, 3], s[:, 1] - ref[:, 1], s[:, 4] - ref[:, 4],
                            s[:, 2] - ref[:, 2], s[:, 5] - ref[:, 5]])
    du = run.inputs - np.array([run.controller.nominal.weight_n, 0.0, 0.0, 0.0])
    integrand = zeta**2 @ q_diag + du**2 @ r_diag
    return float(np.trapezoid(integrand, t))


def oracle_tracking_metrics(run):
    diverged = bool(np.isfinite(run.batch.status[run.index, 1]))
    t = run.time_s
    states = run.states
    ref = run.reference
    p = states[:, :3]
    p_ref = ref[:, :3]
    period_s = None if diverged else getattr(run.scenario.reference, "period_s", None)
    out = _step_metrics(t, p, p_ref, diverged, period_s)
    out.update(_phase_metrics(t, p, p_ref, period_s))
    out["input_saturation_time_s"] = _input_saturation(t, run.inputs, run.controller.info)
    out["lqr_cost"] = None if diverged else oracle_lqr_cost(run)
    return out


# --- comparison ----------------------------------------------------------------------------------
REL, ABS = 1e-12, 1e-15


def assert_same(got: Any, expected: Any, where: str = "") -> None:
    """``got`` equals ``expected``: dicts key for key in order, floats to REL (ABS near zero)."""
    if isinstance(expected, dict):
        assert isinstance(got, dict), where
        assert list(got) == list(expected), f"{where}: keys {list(got)} != {list(expected)}"
        for key in expected:
            assert_same(got[key], expected[key], f"{where}.{key}")
    elif isinstance(expected, float):
        assert type(got) is float, f"{where}: {got!r} is not a float (expected {expected!r})"
        if math.isnan(expected):
            assert math.isnan(got), f"{where}: {got!r} != nan"
        else:
            assert abs(got - expected) <= max(REL * abs(expected), ABS), f"{where}: {got!r} != {expected!r}"
    else:
        assert type(got) is type(expected) and got == expected, f"{where}: {got!r} != {expected!r}"


def assert_batch_matches(batch: BatchResult) -> None:
    got, expected = compute_metrics(batch), oracle_compute_metrics(batch)
    assert len(got) == len(expected) == len(batch)
    for i, (g, e) in enumerate(zip(got, expected)):
        assert_same(g, e, f"member {i} ({batch.scenarios[i].controller.type}, "
                          f"{batch.scenarios[i].reference.type})")
    for i, (g, e) in enumerate(zip(accumulator_metrics(batch), oracle_accumulator_metrics(batch))):
        assert_same(g, e, f"accumulators of member {i}")


# --- batches -------------------------------------------------------------------------------------
CONTROLLERS = ("pd", "lqr", "integral_lqr", "fuzzy", "geometric", "open_loop")
REFERENCES = {
    "hover": {"type": "hover", "position_m": (0.0, 0.0, 1.0)},
    "hover_yaw": {"type": "hover", "position_m": (0.3, -0.2, 0.5), "yaw_rad": 0.4},
    "step": {"type": "step", "from_m": (0.0, 0.0, 0.0), "to_m": (0.5, 0.0, 1.0), "at_s": 0.5},
    "step_late": {"type": "step", "from_m": (0.0, 0.0, 0.0), "to_m": (0.0, -0.4, 0.0), "at_s": 2.5},
    "circle": {"type": "circle", "center_m": (0.0, 0.0, 1.0), "radius_m": 0.5, "period_s": 1.0},
    "circle_slow": {"type": "circle", "center_m": (0.0, 0.0, 1.0), "radius_m": 0.3, "period_s": 1.3},
    "figure_eight": {"type": "figure_eight", "center_m": (0.0, 0.0, 1.0), "size_m": 0.8, "period_s": 1.5},
    "helix": {"type": "helix", "center_m": (0.0, 0.0, 0.5), "radius_m": 0.4, "period_s": 1.0,
              "climb_rate_m_s": 0.1},
    "waypoints": {"type": "waypoints", "points_m": [(0.0, 0.0, 0.0), (0.5, 0.0, 0.5), (0.5, 0.5, 0.5)],
                  "speed_m_s": 1.0},
    "attitude_step": {"type": "attitude_step", "position_m": (0.0, 0.0, 0.0), "at_s": 0.5,
                      "quaternion": (0.9950041652780258, 0.09983341664682815, 0.0, 0.0)},
}
# Initial states: at rest at the origin, off the reference, or spinning fast enough to over-spin.
STARTS = {
    "rest": {},
    "offset": {"position_m": (0.2, -0.1, 0.3)},
    "spin": {"body_rates_rad_s": (0.0, 0.0, 60.0)},
    "tumble": {"body_rates_rad_s": (30.0, -20.0, 0.0)},
}


def member(controller: str, reference: str, start: str, mass_scale: float, duration_s: float,
           limits: dict | None) -> Scenario:
    return Scenario(controller={"type": controller}, reference=REFERENCES[reference], initial_state=STARTS[start],
                    plant={"mass_scale": mass_scale}, duration_s=duration_s, physics_rate_hz=200,
                    control_rate_hz=100, divergence=limits or {})


members_strategy = st.lists(
    st.tuples(st.sampled_from(CONTROLLERS), st.sampled_from(sorted(REFERENCES)), st.sampled_from(sorted(STARTS)),
              st.sampled_from((1.0, 0.8, 1.3)), st.booleans()),
    min_size=1, max_size=7)


@settings(deadline=None, max_examples=12, suppress_health_check=[HealthCheck.too_slow])
@given(specs=members_strategy, duration_s=st.sampled_from((0.02, 1.0, 3.0, 4.2)),
       record_every=st.sampled_from((1, 2, 3, 7, 25)),
       limits=st.sampled_from((None, {"max_distance_m": 0.25}, {"max_body_rate_rad_s": 20.0})),
       shared_reference=st.booleans())
def test_mixed_batches_equal_the_per_member_metrics(specs, duration_s, record_every, limits, shared_reference):
    scenarios, controllers = [], []
    shared: dict[tuple, Any] = {}
    for controller, reference, start, scale, share in specs:
        if shared_reference:
            reference = specs[0][1]
        scenario = member(controller, reference, start, scale, duration_s, limits)
        scenarios.append(scenario)
        # Members that share a design share one controller object (a Monte Carlo batch).
        key = (controller, reference)
        if share:
            if key not in shared:
                shared[key] = build_controller(scenario)
            controllers.append(shared[key])
        else:
            controllers.append(build_controller(scenario))
    batch = simulate_batch(scenarios, record_every=record_every, controllers=controllers)
    event(f"{int(np.count_nonzero(batch.status[:, 0]))} of {len(batch)} diverged")
    assert_batch_matches(batch)


def test_a_monte_carlo_batch_with_every_controller_and_diverging_members():
    # Deterministic: each controller on a shared circle (periodic), some members spinning out.
    scenarios, controllers = [], []
    for controller in CONTROLLERS:
        design = build_controller(member(controller, "circle", "rest", 1.0, 3.0, None))
        for k, (start, scale) in enumerate((("rest", 1.0), ("offset", 1.3), ("spin", 0.8), ("rest", 0.8))):
            scenarios.append(member(controller, "circle", start, scale, 3.0, None))
            controllers.append(design)
    batch = simulate_batch(scenarios, record_every=2, controllers=controllers)
    assert batch.reference.shape[0] == 1
    assert batch.status[:, 0].any() and not batch.status[:, 0].all()
    assert_batch_matches(batch)


def test_steps_per_member_references_and_plants():
    scenarios = [member(c, r, s, m, 4.2, None)
                 for c in ("pd", "lqr", "integral_lqr") for r in ("step", "step_late", "hover", "waypoints")
                 for s, m in (("rest", 1.0), ("offset", 1.3))]
    batch = simulate_batch(scenarios, record_every=3)
    assert batch.reference.shape[0] == len(scenarios)
    assert_batch_matches(batch)


@pytest.mark.parametrize("reference", sorted(REFERENCES))
def test_a_single_run_is_a_batch_of_one(reference):
    run = simulate(member("lqr", reference, "offset", 1.0, 3.0, None), record_every=4)
    assert_batch_matches(run.batch)


def test_constructed_rows_with_saturated_inputs_and_a_nan_member():
    # Rows written by hand (not by the loop): inputs on and off their limits, a member that is
    # non-finite from its second row on and reported diverged there, and a member with no step.
    scenario = member("lqr", "step", "rest", 1.0, 2.0, None)
    controller = build_controller(scenario)
    limits = controller.info["input_limits"]
    t = scenario.time_grid()
    rng = np.random.default_rng(7)
    n, rows = 4, len(t)
    records = np.zeros((n, rows, 21))
    records[:, :, 0:3] = rng.normal(0.0, 0.1, (n, rows, 3)) + np.array([0.5, 0.0, 1.0])
    records[:, :, 6] = 1.0
    records[:, :, 17] = np.where(rng.random((n, rows)) < 0.3, limits["U1_max"], scenario.nominal_vehicle.weight_n)
    records[:, :, 18] = np.where(rng.random((n, rows)) < 0.5, -limits["U2_max"], 0.0)
    records[3, :, 0:3] = 0.0
    records[2, 1:] = np.nan
    status = np.array([[0.0, np.nan]] * n)
    status[2] = (DIVERGED_NOT_FINITE, t[1])
    ref = scenario.reference.sample(t)[None]
    batch = BatchResult(scenarios=[scenario] * n, controllers=[controller] * n, time_s=t, records=records,
                        reference=ref, accumulators=np.zeros((n, ACCUMULATOR_SIZE)), status=status, record_every=1,
                        wall_time_s=0.0)
    assert_batch_matches(batch)
