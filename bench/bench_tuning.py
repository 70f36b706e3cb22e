"""Tuning speed: trials per second and the share of the search's time spent in the compiled simulator.

Runs ``quadsat tune``'s search (:func:`sim_core.tuning.search.tune`) on an example scenario after one
warm-up search (numba's cache load, python-control's import), and prints trials/s, the time split
(simulator, controller designs, metrics, the rest: optuna and bookkeeping) and the simulator's share
(target > 80 %). Each generation of candidates × Monte Carlo plants is one ``simulate_batch`` call.

    .venv/bin/python bench/bench_tuning.py [--example lqr_circle.json] [--trials 64] [--population 16]
                                           [--monte-carlo 8] [--controller lqr]
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from sim_core.tuning.search import TuningSpec, tune

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--example", default="lqr_circle.json")
    parser.add_argument("--controller", default=None)
    parser.add_argument("--trials", type=int, default=64)
    parser.add_argument("--population", type=int, default=16)
    parser.add_argument("--monte-carlo", type=int, default=8, dest="monte_carlo")
    args = parser.parse_args()
    scenario = json.loads((ROOT / "examples" / args.example).read_text())
    mass = scenario.get("plant", {}).get("mass_scale", 1.0)
    spec = TuningSpec(scenario=scenario, controller=args.controller, trials=args.trials, population=args.population,
                      monte_carlo={"runs": args.monte_carlo, "seed": 0,
                                   "mass_scale": {"mean": mass, "std": 0.05 * mass, "low": 0.5 * mass, "high": 1.5 * mass}})
    warm = spec.model_copy(update={"trials": 2, "population": 2, "monte_carlo": spec.monte_carlo.model_copy(update={"runs": 1})})
    t0 = time.perf_counter()
    tune(warm)
    print(f"warm-up search (numba cache, python-control import): {time.perf_counter() - t0:.1f} s")
    result = tune(spec)
    t = result["timing"]
    members = args.trials * args.monte_carlo
    simulated = members * spec.scenario.duration_s
    print(f"{args.example}, {result['controller']}: {args.trials} trials × {args.monte_carlo} plants "
          f"({args.population} per generation, {spec.scenario.duration_s:g} s at {spec.scenario.physics_rate_hz:g} Hz each)")
    print(f"  wall {t['wall_s']:.2f} s: {t['trials_per_s']:.2f} trials/s, {members / t['wall_s']:.1f} flights/s, "
          f"{simulated / t['wall_s']:.0f} simulated s per s")
    rest = t["wall_s"] - t["simulator_s"] - t["design_s"] - t["metrics_s"]
    print(f"  simulator {t['simulator_s']:.2f} s, designs {t['design_s']:.2f} s, metrics {t['metrics_s']:.2f} s, "
          f"optuna and the rest {rest:.2f} s")
    print(f"  share in the simulator: {100 * t['simulator_share']:.1f} % (target > 80 %)")
    print(f"  front: {len(result['pareto'])} points, {sum(p['dominates_default'] for p in result['pareto'])} "
          f"better than the untuned design in every objective")


if __name__ == "__main__":
    main()
