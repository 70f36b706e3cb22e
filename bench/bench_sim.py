"""Speed of the simulation core. Prints figures; asserts nothing (machines are shared and noisy).

    python bench/bench_sim.py [--repeat 5]

- single run: 10 s at 1 kHz physics, 100 Hz closed-loop control (PD), wall time and real-time factor;
- batch throughput: vehicle-steps per second for N = 1, 100, 1000, 10000 (PD, 1 kHz, records kept
  sparse as a Monte Carlo batch does).
Compile time is excluded: each configuration runs once before it is timed.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from sim_core.scenario import Scenario
from sim_core.simulate import simulate, simulate_batch


def best_of(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()

    scenario = Scenario(controller={"type": "pd"}, initial_state={"position_m": (1.0, 0.5, -0.5)},
                        duration_s=10.0, physics_rate_hz=1000, control_rate_hz=100)
    simulate(scenario)  # compile / load the cache
    wall = best_of(lambda: simulate(scenario), args.repeat)
    loop = simulate(scenario).batch.wall_time_s
    print(f"single run, 10 s @ 1 kHz closed loop: {wall * 1e3:.1f} ms end to end "
          f"({loop * 1e3:.1f} ms in the compiled loop), real-time factor {10.0 / wall:.0f}x")

    short = scenario.model_copy(update={"duration_s": 1.0})
    for n in (1, 100, 1000, 10000):
        rng = np.random.default_rng(0)
        members = [short.model_copy(update={"plant": short.plant.model_copy(update={"mass_scale": float(m)})})
                   for m in rng.normal(1.0, 0.05, n)]
        simulate_batch(members[:1], record_every=short.steps)
        elapsed = best_of(lambda: simulate_batch(members, record_every=short.steps), max(1, args.repeat // 2))
        steps = n * short.steps
        print(f"batch N={n:>5}: {steps / elapsed / 1e6:6.2f} M vehicle-steps/s ({elapsed * 1e3:.0f} ms for {steps:,} steps)")


if __name__ == "__main__":
    main()
