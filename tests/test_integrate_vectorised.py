"""The vectorised batch loop equals the reference loop (sim_core.integrate.run_batch) bit for bit.

Every output of a call (recorded rows, satellite thrust, accumulators, status) and everything it
carries to the next call (state, controller memory, gusts, the satellite's memory) is compared
exactly, for every registered controller, with and without sensor noise, gusts, motor lag, body
drag, divergence and satellite-in-the-loop emulation, across block boundaries and block sizes.
"""
from __future__ import annotations

import json
from pathlib import Path

import numba
import numpy as np
import pytest

from sim_core import integrate_vectorised as fast
from sim_core.controllers.registry import REGISTRY
from sim_core.errors import ParameterError
from sim_core.integrate import ACCUMULATOR_SIZE, BatchArrays, ChunkArrays, _control_step_seed, run_batch
from sim_core.mixer import speeds_from_inputs
from sim_core.satellite.emulation import emulation_scenario
from sim_core.satellite.request import MappingRequest
from sim_core.scenario import InitialState, Scenario
from sim_core.simulate import RECORD_SIZE, SATELLITE_THRUST_SIZE, build_controller, pack_batch, simulate_batch

ROOT = Path(__file__).resolve().parents[1]
H = 225.6778925418009  # OS4 hover rotor speed (rad/s)
NOISE = {"gust_std_m_s": 0.8, "gust_time_constant_s": 0.3, "position_noise_m": 0.01, "velocity_noise_m_s": 0.02,
         "attitude_noise_rad": 0.003, "rate_noise_rad_s": 0.01}


def _members(controller: str, disturbed: bool) -> list[Scenario]:
    base = dict(controller={"type": controller}, duration_s=0.6,
                disturbances=NOISE if disturbed else {})
    return [
        Scenario(initial_state={"position_m": (0.5, -0.3, 0.2)}, seed=1, **base),
        Scenario(plant={"mass_scale": 1.15, "inertia_scale": 0.9}, seed=2,
                 reference={"type": "hover", "position_m": (0.0, 0.4, 1.0), "yaw_rad": 0.4}, **base),
        Scenario(vehicle={"preset": "os4", "motor_time_constant_s": 0.02, "body_drag_n_s_m": (0.1, 0.2, 0.3)},
                 seed=3, **base),
        Scenario(vehicle="crazyflie", initial_state={"position_m": (0.2, 0.1, 0.0)}, seed=4, **base),
    ]


def _run(kernel, scenarios, record_every=1, chunks=1, **call):
    """Pack and fly ``scenarios`` through ``kernel`` directly; returns every array it writes or carries."""
    controllers = [build_controller(s) for s in scenarios]
    packed = pack_batch(scenarios, controllers)
    first = scenarios[0]
    n = len(scenarios)
    rows = first.steps // record_every + 1
    rec = np.full((n, rows, RECORD_SIZE), -1.0)
    sat = np.full((n, rows, SATELLITE_THRUST_SIZE), -1.0)
    acc = np.zeros((n, ACCUMULATOR_SIZE))
    status = np.zeros((n, 2))
    total = first.control_steps
    size = -(-total // chunks)
    for k0 in range(0, total, size):
        kc = min(size, total - k0)
        s0, s1 = k0 * first.substeps, (k0 + kc) * first.substeps
        r0, r1 = s0 // record_every, s1 // record_every
        buf, sat_buf = rec[:, r0:r1 + 1].copy(), sat[:, r0:r1 + 1].copy()
        ref = packed.sample_reference(np.arange(s0, s1 + 1) * first.physics_dt_s)
        kernel(BatchArrays(packed.state, packed.plant, packed.nominal, packed.disturbances, packed.seeds,
                           packed.kinds, packed.parameters, packed.parameter_index, packed.memory, packed.gust,
                           packed.emulation, packed.emulation_memory, acc, status),
               ChunkArrays(ref, buf, sat_buf, first.physics_dt_s, first.substeps, k0, kc, record_every,
                           packed.limits.copy()), **call)
        rec[:, r0:r1 + 1], sat[:, r0:r1 + 1] = buf, sat_buf
    return {"records": rec, "satellite_thrust": sat, "accumulators": acc, "status": status, "state": packed.state,
            "memory": packed.memory, "gust": packed.gust, "emulation_memory": packed.emulation_memory}


def _assert_same(a: dict, b: dict) -> None:
    for name in a:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)


def _blocks(lanes):
    """The vectorised kernel with a given block size (the public entry point picks it from the threads)."""
    def kernel(*args):
        fast.run_blocks(*args, lanes)
    return kernel


@pytest.mark.parametrize("disturbed", [False, True], ids=["calm", "noise_and_gusts"])
@pytest.mark.parametrize("controller", sorted(REGISTRY))
def test_every_controller_equals_the_reference(controller, disturbed):
    scenarios = _members(controller, disturbed)
    reference = _run(run_batch, scenarios)
    _assert_same(_run(fast.run_batch_vectorised, scenarios), reference)
    assert np.isfinite(reference["records"]).all() and (reference["status"][:, 0] == 0).all()


def test_satellite_in_the_loop_equals_the_reference():
    request = MappingRequest.model_validate(
        json.loads((ROOT / "examples" / "satellite" / "v_bar_approach_6u.json").read_text()))
    design = emulation_scenario(request, controller="integral_lqr", physics_rate_hz=500, control_rate_hz=50)
    flown = design.model_copy(update={"reference": design.reference.model_copy(update={
        "perturbation": design.reference.perturbation.model_copy(update={
            "mass_scale": 1.3, "thrust_scale": 0.8, "thrust_misalignment_deg": (2.0, -1.0, 0.5)})})})
    noisy = emulation_scenario(request, controller="pd", physics_rate_hz=500, control_rate_hz=50,
                               disturbances=NOISE, seed=5)
    scenarios = [design, flown, noisy]
    assert all(s.reference.emulation_vector()[0] > 0.5 for s in scenarios)  # E_MODE: in the loop
    reference = _run(run_batch, scenarios, record_every=design.substeps, chunks=3)
    _assert_same(_run(fast.run_batch_vectorised, scenarios, record_every=design.substeps, chunks=3), reference)
    assert np.abs(reference["satellite_thrust"]).max() > 0.0


def _diverging_mix(n: int) -> list[Scenario]:
    """Members that spin up, fall, overflow or fly calmly, each with its own reference."""
    kinds = [
        dict(controller={"type": "open_loop", "rotor_speeds_rad_s": (H, 278.0, H, 100.0)}),
        dict(controller={"type": "open_loop", "rotor_speeds_rad_s": (0, 0, 0, 0)},
             initial_state={"rotor_speeds_rad_s": (0, 0, 0, 0)}),
        dict(controller={"type": "open_loop"}, initial_state=InitialState.model_construct(body_rates_rad_s=(1e200, 1e200, 0.0))),
        dict(controller={"type": "pd"}, disturbances={"gust_std_m_s": 0.5, "rate_noise_rad_s": 0.01}),
        dict(controller={"type": "lqr"}, vehicle={"preset": "os4", "motor_time_constant_s": 0.01}),
    ]
    return [Scenario(duration_s=1.5, seed=i, reference={"type": "hover", "position_m": (0.01 * i, 0.0, 1.0)},
                     divergence={"max_distance_m": 5.0}, **kinds[i % len(kinds)]) for i in range(n)]


@pytest.mark.parametrize("lanes", [1, 3, fast.LANES])
def test_divergence_and_block_sizes_equal_the_reference(lanes):
    scenarios = _diverging_mix(fast.LANES + 6)  # more members than one block holds
    reference = _run(run_batch, scenarios, record_every=3, chunks=4)
    codes = reference["status"][:, 0]
    assert {1, 2, 3} <= set(codes[:5].astype(int)) and (codes[3::5] == 0).all()
    _assert_same(_run(_blocks(lanes), scenarios, record_every=3, chunks=4), reference)


@pytest.mark.parametrize("member", range(5), ids=["spin_up", "fall", "overflow", "gusty_pd", "lagged_lqr"])
def test_a_single_member_equals_the_reference(member, monkeypatch):
    """A batch of one block runs on the calling thread (``run_block``), never through the thread pool."""
    def pool(*args):
        raise AssertionError("a single member went through the parallel loop")

    monkeypatch.setattr(fast, "run_blocks", pool)
    scenarios = _diverging_mix(5)[member:member + 1]
    reference = _run(run_batch, scenarios, record_every=3, chunks=2)
    _assert_same(_run(fast.run_batch_vectorised, scenarios, record_every=3, chunks=2), reference)


def test_simulate_batch_runs_either_kernel_alike():
    scenarios = _diverging_mix(7)
    a = simulate_batch(scenarios, record_every=2, chunk_s=0.25)
    b = simulate_batch(scenarios, record_every=2, kernel="reference")
    for name in ("records", "satellite_thrust", "accumulators", "status"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert a.metrics == b.metrics
    with pytest.raises(ParameterError) as info:
        simulate_batch(scenarios, kernel="fastest")
    assert info.value.field == "kernel"


@numba.njit(cache=True)
def _numba_normals(seed, count, out):
    np.random.seed(seed)
    for j in range(count):
        out[j] = np.random.standard_normal()


@numba.njit(cache=True)
def _lazy_normals(seeds, count, out, complete):
    low = np.zeros((fast.MT_WORDS + 1) * fast.LANES, dtype=fast.MT_WORD)
    words = np.zeros(fast.MT_WORDS * fast.LANES, dtype=fast.MT_WORD)
    lanes = seeds.shape[0]
    fast._mt_words(seeds, low, words, lanes)
    attempts = np.zeros(3 * fast.MT_ATTEMPTS * fast.LANES)
    picked = np.zeros(4 * fast.NORMAL_PAIRS * fast.LANES)
    normals = np.zeros(2 * fast.NORMAL_PAIRS * fast.LANES)
    fast._attempts_lanes(words, attempts, lanes)
    pairs = (count + 1) // 2
    for m in range(lanes):
        complete[m] = fast._lane_pairs(attempts, m, pairs, picked)
    fast._normals_lanes(picked, pairs, normals, lanes)
    for m in range(lanes):
        for j in range(count):
            out[m, j] = normals[j * fast.LANES + m]


def test_random_draws_equal_numbas_generator():
    count = fast.NORMALS_MAX
    ran_out = []
    for start in range(0, 4096, fast.LANES):
        seeds = np.array([_control_step_seed(11, k) for k in range(start, start + fast.LANES)], dtype=np.int64)
        out = np.empty((fast.LANES, count))
        complete = np.zeros(fast.LANES, dtype=np.bool_)
        _lazy_normals(seeds, count, out, complete)
        expected = np.empty(count)
        for m, seed in enumerate(seeds):
            _numba_normals(seed, count, expected)
            if complete[m]:
                np.testing.assert_array_equal(out[m], expected)
            else:
                ran_out.append(start + m)
    # A few control steps need more words than are computed ahead: the kernel then asks numba's generator.
    assert 0 < len(ran_out) < 0.02 * 4096
    # Fly a member whose first control step is such a case, against the reference.
    k = ran_out[0]
    member = Scenario(controller={"type": "pd"}, disturbances=NOISE, seed=11, duration_s=(k + 3) / 100.0)
    _assert_same(_run(fast.run_batch_vectorised, [member]), _run(run_batch, [member]))


def test_the_lane_mixer_equals_the_reference_mixer():
    """``_mix_lanes`` (both branches computed, one picked, across the lanes) gives the commands and the
    bound flag of ``speeds_from_inputs`` bit for bit: in range, every saturated branch, edge values."""
    rng = np.random.default_rng(5)
    b, d, arm = 2.98e-5, 1.14e-6, 0.23
    cases = []
    for scale in (1e-3, 0.05, 0.3, 2.0, 20.0):  # from well inside the range to far beyond it
        u = rng.normal(0.0, scale, (4 * fast.LANES, 4))
        u[:, 0] = np.abs(rng.normal(7.0, 7.0 * scale, 4 * fast.LANES))
        cases.append(u)
    edge = np.zeros((fast.LANES, 4))
    edge[1] = [np.nan, 0.0, 0.0, 0.0]
    edge[2] = [7.0, 0.0, 0.0, np.inf]
    edge[3] = [7.0, 0.0, 0.0, -0.0]
    edge[4] = [-1.0, 0.0, 0.0, 0.0]
    edge[5] = [7.0, 1.0, -1.0, 0.0]
    edge[6] = [1e3, 0.0, 0.0, 0.0]
    cases.append(edge)
    u = np.concatenate(cases)
    n = len(u)
    speed_min = np.where(rng.random(n) < 0.5, 0.0, rng.uniform(10.0, 100.0, n))
    speed_max = rng.uniform(300.0, 500.0, n)
    got = np.empty((n, 4))
    bound = np.empty(n)
    for start in range(0, n, fast.LANES):
        lanes = min(fast.LANES, n - start)
        mx = np.zeros(fast.MX_SIZE * fast.LANES)
        for m in range(lanes):
            i = start + m
            for j in range(4):
                mx[(fast.MX_U + j) * fast.LANES + m] = u[i, j]
            mx[fast.MX_B * fast.LANES + m] = b
            mx[fast.MX_D * fast.LANES + m] = d
            mx[fast.MX_ARM_B * fast.LANES + m] = arm * b
            mx[fast.MX_LO * fast.LANES + m] = speed_min[i] * speed_min[i]
            mx[fast.MX_HI * fast.LANES + m] = speed_max[i] * speed_max[i]
        fast._mix_lanes(mx, lanes)
        for m in range(lanes):
            got[start + m] = mx[fast.MX_CMD * fast.LANES + m:(fast.MX_CMD + 4) * fast.LANES:fast.LANES]
            bound[start + m] = mx[fast.MX_BOUND * fast.LANES + m]
    expected = np.empty((n, 4))
    expected_bound = np.empty(n)
    for i in range(n):
        expected_bound[i] = speeds_from_inputs(u[i].copy(), b, d, arm, speed_min[i], speed_max[i], expected[i])
    np.testing.assert_array_equal(got.view(np.int64), expected.view(np.int64))  # NaNs' bits too
    np.testing.assert_array_equal(bound, expected_bound)
    assert 0.2 * n < expected_bound.sum() < 0.8 * n  # both branches are exercised
