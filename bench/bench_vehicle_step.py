"""Cost of one control period of the software vehicle (``quadsat vehicle-sim``). Prints figures; asserts nothing.

    python bench/bench_vehicle_step.py [--steps 300]

The vehicle is stepped by the compiled loop (``integrate.run_batch``) one control period (10 RK4
steps at 1 kHz) per call. The loop is numba-parallel over members; with one member, starting the
parallel region's workers costs more than the step. Times ``--steps`` calls on numba's default
thread count and on one thread (what :func:`sim_core.flight.vehicle_sim.single_thread` sets),
alternately in one run, wall and CPU time per call, and their ratio; a period is 10 ms of real time.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numba
import numpy as np

from server.commands.vehicle_sim import vehicle_scenario
from sim_core.flight.vehicle_sim import Stepper

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=300)
    args = parser.parse_args()
    scenario, _ = vehicle_scenario(json.loads((ROOT / "examples/satellite/v_bar_approach_6u.json").read_text()),
                                   "integral_lqr")
    stepper = Stepper(scenario)
    reference = np.zeros(15)
    reference[0:3] = stepper.state[0:3]
    reference[11] = 1.0
    default = numba.config.NUMBA_NUM_THREADS
    stepper.step(reference)  # load the compiled loop
    figures: dict[int, list[tuple[float, float]]] = {default: [], 1: []}
    for _ in range(3):
        for threads in (default, 1):
            numba.set_num_threads(threads)
            wall, cpu = time.perf_counter(), time.process_time()
            for _ in range(args.steps):
                stepper.step(reference)
            figures[threads].append(((time.perf_counter() - wall) / args.steps, (time.process_time() - cpu) / args.steps))
    for threads, runs in figures.items():
        wall = np.median([w for w, _ in runs]) * 1e3
        cpu = np.median([c for _, c in runs]) * 1e3
        print(f"{threads} thread(s): {wall:.3f} ms wall, {cpu:.3f} ms CPU per 10 ms control period")
    ratio = np.median([w for w, _ in figures[default]]) / np.median([w for w, _ in figures[1]])
    print(f"default threads / one thread (wall): {ratio:.1f}x")


if __name__ == "__main__":
    main()
