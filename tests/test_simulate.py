"""Scenario -> result: batches equal single runs, divergence is reported, validation names fields."""
import numpy as np
import pytest
from pydantic import ValidationError

from sim_core.errors import ParameterError
from sim_core.scenario import InitialState, Scenario
from sim_core.simulate import SERIES_COLUMNS, build_controller, simulate, simulate_batch


def varied_scenarios():
    return [
        Scenario(controller={"type": "pd"}, initial_state={"position_m": (1.0, 0.0, 0.0)}, duration_s=3.0),
        Scenario(controller={"type": "pd"}, plant={"mass_scale": 1.2, "inertia_scale": 0.9},
                 reference={"type": "hover", "position_m": (0.0, 1.0, 2.0), "yaw_rad": 0.5}, duration_s=3.0),
        Scenario(controller={"type": "open_loop"}, vehicle={"preset": "os4", "motor_time_constant_s": 0.02},
                 duration_s=3.0),
        Scenario(controller={"type": "pd", "tilt_max_deg": 10}, disturbances={"gust_std_m_s": 0.5, "position_noise_m": 0.01},
                 vehicle={"preset": "os4", "body_drag_n_s_m": (0.1, 0.1, 0.1)}, seed=7, duration_s=3.0),
        Scenario(vehicle="crazyflie", controller={"type": "pd"}, initial_state={"position_m": (0.2, 0.2, 0.0)}, duration_s=3.0),
    ]


def test_batch_equals_single_runs_member_by_member():
    scenarios = varied_scenarios()
    batch = simulate_batch(scenarios)
    for i, s in enumerate(scenarios):
        single = simulate(s)
        np.testing.assert_array_equal(batch.records[i], single.batch.records[0])
        np.testing.assert_array_equal(batch.accumulators[i], single.batch.accumulators[0])
        assert batch.metrics[i] == single.metrics


def test_pd_controller_reaches_the_reference():
    run = simulate(Scenario(controller={"type": "pd"}, reference={"type": "hover", "position_m": (1.0, -1.0, 2.0)}))
    np.testing.assert_allclose(run.states[-1, :3], [1.0, -1.0, 2.0], atol=1e-3)


def test_noise_is_seeded():
    base = dict(controller={"type": "pd"}, disturbances={"gust_std_m_s": 1.0, "velocity_noise_m_s": 0.05}, duration_s=2.0)
    a = simulate(Scenario(seed=1, **base)).states
    b = simulate(Scenario(seed=1, **base)).states
    c = simulate(Scenario(seed=2, **base)).states
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 1e-4


def test_divergence_stops_only_that_member():
    h = 225.6778925418009
    spinning = Scenario(controller={"type": "open_loop", "rotor_speeds_rad_s": (h, 278.0, h, 100.0)}, duration_s=5.0)
    # In vacuum (the preset's parasitic drag would hold the fall to about 18 m/s).
    falling = Scenario(controller={"type": "open_loop", "rotor_speeds_rad_s": (0, 0, 0, 0)}, duration_s=5.0,
                       vehicle={"preset": "os4", "parasitic_drag_n_s2_m2": (0.0, 0.0, 0.0)},
                       initial_state={"rotor_speeds_rad_s": (0, 0, 0, 0)})
    calm = Scenario(controller={"type": "open_loop"}, duration_s=5.0)
    batch = simulate_batch([spinning, calm])
    m_spin, m_calm = batch.metrics
    assert m_spin["diverged"] and m_spin["divergence_reason"].startswith("over-spin")
    assert 0 < m_spin["diverged_at_s"] < 5.0
    assert not m_calm["diverged"] and m_calm["simulated_s"] == pytest.approx(5.0)
    run = batch[0]
    assert run.time_s[-1] <= m_spin["diverged_at_s"] + 1e-12
    assert np.all(np.isfinite(run.series()))
    assert np.isnan(batch.records[0, -1]).all()
    fall = simulate(falling)
    assert fall.metrics["divergence_reason"].startswith("fly-away")
    # 100 m fall: t = sqrt(2 · 100 / g) ≈ 4.515 s.
    assert fall.metrics["diverged_at_s"] == pytest.approx(np.sqrt(200 / 9.81), abs=2e-3)


def test_series_has_one_row_per_physics_step():
    s = Scenario(controller={"type": "pd"}, duration_s=0.5, physics_rate_hz=400, control_rate_hz=100)
    run = simulate(s)
    table = run.series()
    assert table.shape == (s.steps + 1, len(SERIES_COLUMNS))
    assert SERIES_COLUMNS[:4] == ("t", "x", "y", "z") and SERIES_COLUMNS[-1] == "yaw_ref"
    np.testing.assert_allclose(np.diff(table[:, 0]), 1 / 400)


def test_zero_order_hold_of_the_command():
    s = Scenario(controller={"type": "pd"}, initial_state={"position_m": (1, 0, 0)}, duration_s=0.2,
                 physics_rate_hz=1000, control_rate_hz=50)
    u = simulate(s).inputs
    blocks = u[:-1].reshape(-1, 20, 4)
    assert np.all(blocks == blocks[:, :1])  # constant within each control period
    assert np.any(blocks[1:, 0] != blocks[:-1, 0])


def test_energy_is_shaft_power_integral():
    s = Scenario(controller={"type": "open_loop"}, duration_s=2.0)
    run = simulate(s)
    v = s.plant_vehicle
    expected = 4 * v.drag_coefficient * v.hover_rotor_speed_rad_s**3 * 2.0
    assert run.metrics["energy_j"] == pytest.approx(expected, rel=1e-12)


def test_record_every_decimates_but_keeps_accumulated_metrics():
    s = Scenario(controller={"type": "pd"}, initial_state={"position_m": (1, 0, 0)}, duration_s=2.0)
    full = simulate_batch([s])
    sparse = simulate_batch([s], record_every=100)
    assert sparse.records.shape[1] == s.steps // 100 + 1
    np.testing.assert_array_equal(sparse.records[0], full.records[0, ::100])
    assert sparse.metrics[0]["rms_error_m"] == full.metrics[0]["rms_error_m"]


@pytest.mark.parametrize(
    "data, field",
    [
        ({"duration_s": -1}, "duration_s"),
        ({"duration_s": float("nan")}, "duration_s"),
        ({"vehicle": "unknown"}, "vehicle.preset"),
        ({"vehicle": {"preset": "os4", "mass_kg": -1}}, "vehicle.mass_kg"),
        ({"controller": {"type": "warp_drive"}}, "controller"),
        ({"plant": {"mass_scale": 0}}, "plant.mass_scale"),
        ({"initial_state": {"quaternion": [0, 0, 0, 0]}}, "initial_state.quaternion"),
        ({"initial_state": {"position_m": [0, float("inf"), 0]}}, "initial_state.position_m"),
        ({"control_rate_hz": 300, "physics_rate_hz": 1000}, "control_rate_hz"),
        ({"duration_s": 3600, "physics_rate_hz": 20000}, "duration_s"),
        ({"surprise": 1}, "surprise"),
    ],
)
def test_invalid_scenarios_name_the_field(data, field):
    with pytest.raises(ValidationError) as info:
        Scenario.model_validate(data)
    text = str(info.value)
    assert field.split(".")[0] in text and field.split(".")[-1] in text


def test_mixed_time_grids_are_refused():
    with pytest.raises(ParameterError, match="one time grid"):
        simulate_batch([Scenario(duration_s=1.0), Scenario(duration_s=2.0)])


def test_plant_that_cannot_lift_is_refused():
    s = Scenario(plant={"mass_scale": 2.0})
    with pytest.raises(ParameterError, match="thrust-to-weight"):
        simulate(s)


@pytest.mark.parametrize("record_every, chunk_s", [(1, 0.25), (7, 0.3), (10, 1.0), (3, 10.0)])
def test_chunked_run_equals_one_shot(record_every, chunk_s):
    h = 225.6778925418009
    scenarios = [
        Scenario(controller={"type": "integral_lqr"}, plant={"mass_scale": 1.1},
                 vehicle={"preset": "os4", "motor_time_constant_s": 0.02},
                 disturbances={"gust_std_m_s": 0.5, "attitude_noise_rad": 0.002, "position_noise_m": 0.01},
                 reference={"type": "step", "from_m": (0, 0, 0), "to_m": (1, 0, 1), "at_s": 0.5}, seed=3, duration_s=2.5),
        Scenario(controller={"type": "open_loop", "rotor_speeds_rad_s": (h, 278.0, h, 100.0)}, duration_s=2.5),
        Scenario(controller={"type": "pd"}, initial_state={"position_m": (1, 0, 0)}, duration_s=2.5),
    ]
    one_shot = simulate_batch(scenarios, record_every=record_every)
    chunks = []
    chunked = simulate_batch(scenarios, record_every=record_every, chunk_s=chunk_s,
                             on_chunk=lambda t, rows: chunks.append((t.copy(), rows.copy())))
    np.testing.assert_array_equal(chunked.records, one_shot.records)
    np.testing.assert_array_equal(chunked.accumulators, one_shot.accumulators)
    np.testing.assert_array_equal(chunked.status, one_shot.status)
    assert one_shot.metrics[1]["diverged"]  # the spinning member stops mid-run either way
    # The chunks cover the run in order; each starts where the previous one ended.
    assert chunks[0][0][0] == 0.0 and chunks[-1][0][-1] == pytest.approx(one_shot.time_s[-1])
    for (t_a, _), (t_b, _) in zip(chunks, chunks[1:]):
        assert t_b[0] == t_a[-1]
    assert (len(chunks) > 1) == (chunk_s < 2.5)


def test_non_finite_state_is_reported_not_returned():
    # ω×Iω of a 1e200 rad/s spin overflows in the first RK4 step. The schema refuses such a spin (its
    # plausible range); a caller that skips validation still gets a reported divergence, never NaN.
    s = Scenario(controller={"type": "open_loop"}, initial_state=InitialState.model_construct(body_rates_rad_s=(1e200, 1e200, 0.0)), duration_s=1.0)
    run = simulate(s)
    assert run.metrics["diverged"] and run.metrics["divergence_reason"].startswith("state became non-finite")
    assert run.metrics["diverged_at_s"] == pytest.approx(s.physics_dt_s)
    assert np.all(np.isfinite(run.series())) and run.time_s[-1] < run.metrics["diverged_at_s"]
    assert all(np.isfinite(v) for v in run.metrics["rms_error_m"].values())


def test_huge_quaternion_components_normalise_without_overflow():
    s = Scenario(initial_state={"quaternion": (1e200, 0.0, 0.0, 1e200)})
    np.testing.assert_allclose(s.initial_state.quaternion, (2**-0.5, 0.0, 0.0, 2**-0.5))


def test_pack_batch_keeps_one_row_per_distinct_parameter_vector():
    """A Monte Carlo batch shares one design: one parameter row, however many members; distinct
    designs keep their own rows, equal ones (other objects, same numbers) share, and every member
    flies its own."""
    from sim_core.simulate import pack_batch

    base = Scenario(controller={"type": "fuzzy"}, duration_s=0.05)
    design = build_controller(base)
    packed = pack_batch([base] * 50, [design] * 50)
    assert packed.parameters.shape[0] == 1
    assert np.array_equal(packed.parameter_index, np.zeros(50))
    assert np.array_equal(packed.parameters[0, : design.parameters.size], design.parameters)

    pd = Scenario(controller={"type": "pd"}, duration_s=0.05)
    stiff = Scenario(controller={"type": "pd", "position_kp_1_s2": (4.0, 4.0, 9.0)}, duration_s=0.05)
    scenarios = [pd, stiff, base, pd, stiff]
    controllers = [build_controller(s) for s in scenarios]  # five objects, three distinct vectors
    packed = pack_batch(scenarios, controllers)
    assert packed.parameters.shape[0] == 3
    assert list(packed.parameter_index) == [0, 1, 2, 0, 1]
    for i, c in enumerate(controllers):
        row = packed.parameters[packed.parameter_index[i]]
        assert np.array_equal(row[: c.parameters.size], c.parameters) and not row[c.parameters.size:].any()
    batch = simulate_batch(scenarios, controllers=controllers)
    for i, s in enumerate(scenarios):
        single = simulate(s)
        assert np.array_equal(batch[i].states, single.states) and np.array_equal(batch[i].inputs, single.inputs), i
