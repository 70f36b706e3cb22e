"""What flying a formation costs against flying its members (issue 29: "a formation costs what its members cost").

    python bench/bench_formation.py [--repeat 3] [--example formation_docking]

Flies the example's members (integral LQR) four ways, each after a warm-up (compiled and cached):
as one ``simulate_batch`` call (what ``fly_formation`` does), one ``simulate`` call per member, the
whole ``fly_formation`` (shared map, scenarios, batch, member and pair metrics), and each member down
the single-satellite path (``emulation_scenario`` + ``simulate`` + metrics of its member request). Prints the median wall times
and their ratios measured in this one run (no thresholds: the machine is shared).
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from sim_core.satellite.emulation import emulation_scenario
from sim_core.satellite.formation import fly_formation, formation_scenarios, member_requests
from sim_core.satellite.request import MappingRequest
from sim_core.simulate import simulate, simulate_batch

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "satellite"


def median_s(fn, repeat: int) -> float:
    """Median wall time (s) of ``repeat`` calls of ``fn`` after one warm-up call."""
    fn()  # warm up
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--example", default="formation_docking")
    args = parser.parse_args()
    request = MappingRequest.model_validate(json.loads((EXAMPLES / f"{args.example}.json").read_text()))
    scenarios = formation_scenarios(request)
    batch = median_s(lambda: simulate_batch(scenarios).metrics, args.repeat)
    separate = median_s(lambda: [simulate(s).metrics for s in scenarios], args.repeat)
    whole = median_s(lambda: fly_formation(request), args.repeat)
    members = member_requests(request)
    single = median_s(lambda: [simulate(emulation_scenario(m, "integral_lqr")).metrics for m in members], args.repeat)
    print(f"{args.example}: {len(scenarios)} members, {scenarios[0].duration_s:g} s lab flight each")
    print(f"  one batch (simulate_batch + metrics)   {batch:8.3f} s")
    print(f"  one simulate per member (+ metrics)    {separate:8.3f} s   batch / separate = {batch / separate:.3f}")
    print(f"  fly_formation (scenarios, batch, pairs) {whole:8.3f} s   fly_formation / batch = {whole / batch:.3f}")
    print(f"  members down the single-satellite path {single:8.3f} s   fly_formation / single path = {whole / single:.3f}")


if __name__ == "__main__":
    main()
