"""A batch member's metrics are a single run's, and do not depend on how the batch was cut or where it ran.

Members record exactly the rows the recorded-row metrics use (``sim_core.metrics.metric_record_every``:
evenly spaced, the run's final step among them); a single run records every step and computes its
metrics on the same rows. The phase fits and LQR costs sum each member's rows on their own, so the
chunk size (1, 7, 50, 256) and the executor (this process, the Dask path of ``server.executor``)
give the same bits.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from server.executor import chunk_ranges, run_chunk_job
from sim_core.metrics import metric_record_every
from sim_core.simulate import simulate
from sim_core.uncertainty import BatchSpec, expand, member_record_every, run_batch_spec, run_chunk

REL, ABS = 1e-12, 1e-15

CIRCLE = {"controller": {"type": "lqr"}, "duration_s": 5.0, "physics_rate_hz": 500, "control_rate_hz": 100,
          "reference": {"type": "circle", "center_m": [0, 0, 1], "radius_m": 0.5, "period_s": 1.0},
          "initial_state": {"position_m": [0.5, 0, 1]},
          "disturbances": {"position_noise_m": 0.002, "wind_m_s": [1.0, 0, 0], "gust_std_m_s": 0.5}, "seed": 4}
STEP = {**CIRCLE, "reference": {"type": "step", "from_m": [0, 0, 0], "to_m": [0.5, 0, 1], "at_s": 0.5},
        "initial_state": {}}


def _spec(scenario, runs):
    return BatchSpec.model_validate({"scenario": scenario, "monte_carlo": {
        "runs": runs, "seed": 11, "mass_scale": {"mean": 1.0, "std": 0.1}}})


def assert_close(got, expected, where=""):
    if isinstance(expected, dict):
        assert list(got) == list(expected), where
        for key in expected:
            assert_close(got[key], expected[key], f"{where}.{key}")
    elif isinstance(expected, float):
        assert type(got) is float and abs(got - expected) <= max(REL * abs(expected), ABS), \
            f"{where}: {got!r} != {expected!r}"
    else:
        assert got == expected, f"{where}: {got!r} != {expected!r}"


def test_members_record_the_final_step_on_the_metric_grid():
    spec = _spec(CIRCLE, 2)
    member = expand(spec, 0, 1)[0]
    every = member_record_every(member)
    assert every == metric_record_every(member.steps) == 2 and member.steps % every == 0
    # 10 s at 1 kHz used to record every 6th step and end at 9.996 s; now the grid ends on the run's end.
    assert metric_record_every(10_000) == 5
    for steps in (999, 2000, 2001, 10_000, 12_345, 60_000):
        k = metric_record_every(steps)
        assert steps % k == 0 and steps // k + 1 <= 2001


@pytest.mark.parametrize("scenario", [CIRCLE, STEP], ids=["circle", "step"])
def test_member_metrics_equal_the_single_run_metrics(scenario):
    spec = _spec(scenario, 3)
    members = run_chunk(spec, 0, 3)
    for i in range(3):
        single = simulate(expand(spec, i, i + 1)[0]).metrics
        assert_close(members[i], single, f"member {i}")
    periodic = scenario is CIRCLE
    assert (members[0]["steady_state_error_m"]["x"] is None) is periodic
    assert (members[0]["mean_radial_error_m"] is not None) is periodic


def test_members_are_bit_identical_whatever_the_chunk_size_and_executor():
    distributed = pytest.importorskip("distributed")
    spec = _spec(CIRCLE, 260)
    reference, _ = run_batch_spec(spec, chunk_size=256)
    phases = {m["phase_lag_s"]["x"] for m in reference}
    assert len(phases) == 260  # the members differ: the comparison below is not of equal copies
    for size in (1, 7, 50):
        metrics, _ = run_batch_spec(spec, chunk_size=size)
        assert metrics == reference, f"chunk size {size}"
    # The Dask path: the executor's worker entry point on a Dask worker, chunks of 50.
    spec_json = spec.model_dump_json()
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        futures = [client.submit(run_chunk_job, spec_json, start, stop, pure=False)
                   for start, stop in chunk_ranges(spec.size, 50)]
        dask_metrics = [m for future in futures for m in future.result()]
    assert dask_metrics == reference
    assert all(math.isfinite(m["phase_lag_s"]["x"]) for m in reference)
    assert np.isfinite([m["lqr_cost"] for m in reference]).all()


def test_replay_saturation_counts_the_time_any_axis_exceeds_once():
    from sim_core.satellite.emulation import exceedance_time_s

    # x exceeds over 0-4 s, y over 2-5 s and 7-8 s: 6 s with some axis saturated, not 8 s.
    assert exceedance_time_s([(0.0, 4.0), (2.0, 5.0), (7.0, 8.0)]) == pytest.approx(6.0)
    assert exceedance_time_s([(1.0, 2.0), (1.2, 1.5)]) == pytest.approx(1.0)
    assert exceedance_time_s([]) == 0.0
