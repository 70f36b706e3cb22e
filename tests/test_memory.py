"""Bounded memory: a sweep whose members' references differ, and a single long run, hold their
reference one chunk at a time, so peak memory does not grow with the duration (issue 14, item 1).

Each shape runs in its own fresh interpreter, which reports its peak RSS before and after the run
(``ru_maxrss``); the growth is compared across durations and with the memory estimate the server
uses to refuse oversized requests.
"""
from __future__ import annotations

import functools
import json
import subprocess
import sys

import pytest

from sim_core.scenario import Scenario
from sim_core.simulate import REFERENCE_CHUNK_BYTES, estimate_memory_bytes
from sim_core.trajectories.base import REFERENCE_SIZE

MIB = 2**20
PROBE = r"""
import json, resource, sys
from sim_core.scenario import Scenario
from sim_core.simulate import simulate
from sim_core.uncertainty import BatchSpec, run_chunk
shape = json.loads(sys.argv[1])
scenario = {"controller": {"type": "pd"}, "reference": {"type": "hover", "position_m": [0.0, 0.0, 1.0]},
            "physics_rate_hz": shape["rate"], "control_rate_hz": 500, "duration_s": 0.01}
simulate(Scenario.model_validate(scenario))  # load the compiled loop and metrics before measuring
scenario["duration_s"] = shape["duration"]
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
if shape["members"] > 1:
    values = [1.0 + 0.01 * i for i in range(shape["members"])]
    spec = BatchSpec.model_validate({"scenario": scenario, "sweep": {"parameter": "reference.position_m.2",
                                                                      "values": values}})
    metrics = run_chunk(spec, 0, shape["members"])
else:
    metrics = [simulate(Scenario.model_validate(scenario), record_every=shape["record_every"]).metrics]
after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
assert len(metrics) == shape["members"] and all(m["energy_j"] > 0 for m in metrics)
print(json.dumps({"growth_bytes": (after - before) * 1024}))
"""


@functools.cache
def _probe(shape_json: str) -> int:
    out = subprocess.run([sys.executable, "-c", PROBE, shape_json], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])["growth_bytes"]


def peak_growth_bytes(**shape) -> int:
    """Peak RSS growth (bytes) of one run of ``shape`` in a fresh interpreter (cached per shape)."""
    return _probe(json.dumps(shape, sort_keys=True))


def reference_bytes(members: int, duration_s: float, rate_hz: float) -> int:
    return members * int(duration_s * rate_hz + 1) * REFERENCE_SIZE * 8


@pytest.mark.parametrize("members, rate, short_s, long_s, record_every", [
    (8, 8000, 5.0, 20.0, None),   # the sweep shape of the issue (reference.position_m.2, 8 kHz), reduced
    (1, 10000, 15.0, 120.0, 400),  # a single long run, thinned rows as the API stores them
])
def test_peak_memory_grows_sub_linearly_with_duration(members, rate, short_s, long_s, record_every):
    short = peak_growth_bytes(members=members, rate=rate, duration=short_s, record_every=record_every)
    long = peak_growth_bytes(members=members, rate=rate, duration=long_s, record_every=record_every)
    held_once = reference_bytes(members, long_s, rate) - reference_bytes(members, short_s, rate)
    assert held_once > 3 * REFERENCE_CHUNK_BYTES  # the shape is big enough to tell the two designs apart
    # Holding the reference at every physics step would add `held_once` (twice over while stacking).
    assert long - short < held_once / 4, (short / MIB, long / MIB, held_once / MIB)


def test_estimate_covers_the_measured_growth():
    duration_s, members, rate = 20.0, 8, 8000
    scenario = Scenario.model_validate({"controller": {"type": "pd"}, "physics_rate_hz": rate,
                                        "control_rate_hz": 500, "duration_s": duration_s})
    record_every = -(-scenario.steps // 2000)
    estimate = estimate_memory_bytes(scenario, members, record_every, references=members)
    measured = peak_growth_bytes(members=members, rate=rate, duration=duration_s, record_every=None)
    assert measured <= estimate + 32 * MIB, (measured / MIB, estimate / MIB)
    # and the estimate does not grow with the duration either
    longer = scenario.model_copy(update={"duration_s": 600.0})
    assert estimate_memory_bytes(longer, members, -(-longer.steps // 2000), members) < 2 * estimate


def test_reference_sampled_per_chunk_gives_the_one_shot_result_bit_for_bit(monkeypatch):
    import numpy as np

    import sim_core.simulate as simulate_module
    from sim_core.simulate import simulate_batch

    members = [Scenario.model_validate({
        "controller": {"type": "pd"}, "duration_s": 1.0, "physics_rate_hz": 2000, "control_rate_hz": 200,
        "reference": {"type": "circle", "radius_m": 0.5 + 0.1 * i, "period_s": 2.0},
        "disturbances": {"gust_std_m_s": 0.2}, "seed": i}) for i in range(3)]
    one_shot = simulate_batch(members, record_every=5)
    monkeypatch.setattr(simulate_module, "REFERENCE_CHUNK_BYTES", 1)  # smallest chunks: one recorded row each
    assert simulate_module.chunk_control_steps(members[0], 5, 3, None) == 1
    chunked = simulate_batch(members, record_every=5)
    for name in ("records", "reference", "accumulators", "status", "time_s", "satellite_thrust"):
        assert np.array_equal(getattr(chunked, name), getattr(one_shot, name), equal_nan=True), name
