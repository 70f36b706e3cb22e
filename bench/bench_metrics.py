"""Cost of the run metrics per member, ``compute_metrics(batch)``, this tree against an earlier revision, in one run.
Prints figures; asserts nothing (machines are shared and noisy: compare the ratios of one run).

    python bench/bench_metrics.py [--rev 21a79be] [--sizes 1,100,1000,10000] [--repeat 3]

Configurations (PD, one controller design shared as in a Monte Carlo batch, mass scale spread 5 %):

- ``step 1 s``: a step of the reference, 1 s at 1 kHz physics, every physics step recorded (1001 rows);
- ``circle 1 s``: a circle of period 0.45 s on the same grid (the shortest run with a whole period after
  the first, so the phase-lag fit runs);
- ``step 10 s`` and ``circle 10 s`` (period 2 s): 10 s at 1 kHz thinned to 2001 recorded rows, as
  ``sim_core.uncertainty`` keeps them (``BATCH_RECORDED_ROWS``).

The metrics are what is timed, not the flight: this tree flies :data:`FLOWN` members per configuration
once, and a batch of N members repeats their records (N = 10,000 of the 10 s runs hold 3.4 GB of
records). Each tree times ``compute_metrics`` of the same records in a fresh interpreter of this
environment with only its own sources on the path (the revision checked out into a temporary
``git worktree``, removed afterwards); the trees take turns configuration by configuration, so that
both see the same load. Printed: µs per member, best of ``--repeat``, and the revision's over this tree's.
"""
from __future__ import annotations

import argparse
import json
import math
import tempfile
from pathlib import Path

import numpy as np
from revision_tree import ROOT, revision_tree, run_worker
BEFORE_BATCHED_METRICS = "21a79be"
FLOWN = 64  # distinct members flown per configuration; a batch of N repeats them
CONFIGS = {
    "step 1 s": ({"type": "step", "from_m": (0.0, 0.0, 0.0), "to_m": (1.0, 0.5, 1.0), "at_s": 0.1}, 1.0, 1001),
    "circle 1 s": ({"type": "circle", "center_m": (0.0, 0.0, 1.0), "radius_m": 0.2, "period_s": 0.45}, 1.0, 1001),
    "step 10 s": ({"type": "step", "from_m": (0.0, 0.0, 0.0), "to_m": (1.0, 0.5, 1.0), "at_s": 1.0}, 10.0, 2001),
    "circle 10 s": ({"type": "circle", "center_m": (0.0, 0.0, 1.0), "radius_m": 1.0, "period_s": 2.0}, 10.0, 2001),
}

# Run in a fresh interpreter with one tree's sources first on sys.path; only API that both the old and
# the new trees have (Scenario, build_controller, BatchResult, compute_metrics).
WORKER = r"""
import json, sys, time
import numpy as np
import sim_core
from sim_core.metrics import compute_metrics
from sim_core.scenario import Scenario
from sim_core.simulate import BatchResult, build_controller

path, sizes, repeat = sys.argv[1], [int(n) for n in sys.argv[2].split(",")], int(sys.argv[3])
flown = np.load(path)
scenarios = [Scenario.model_validate_json(s) for s in json.loads(str(flown["scenarios"]))]
design = build_controller(scenarios[0])
figures = {}


def batch_of(n):
    pick = np.arange(n) % len(scenarios)
    return BatchResult(scenarios=[scenarios[i] for i in pick], controllers=[design] * n, time_s=flown["time_s"],
                       records=records[pick], reference=flown["reference"], accumulators=flown["accumulators"][pick],
                       status=flown["status"][pick], record_every=int(flown["record_every"]), wall_time_s=0.0)


records = flown["records"]
compute_metrics(batch_of(2))  # first calls (imports, LAPACK set-up) are not timed
for n in sizes:
    batch = batch_of(n)
    best = float("inf")
    for _ in range(repeat):
        start = time.perf_counter()
        compute_metrics(batch)
        best = min(best, time.perf_counter() - start)
    figures[n] = best / n * 1e6
    del batch
print(json.dumps({"tree": sim_core.__file__, "us_per_member": figures}))
"""


def fly(name: str, path: Path) -> None:
    """Fly :data:`FLOWN` members of configuration ``name`` with this tree and save what the metrics read."""
    from sim_core.scenario import Scenario
    from sim_core.simulate import build_controller, simulate_batch

    reference, duration_s, rows = CONFIGS[name]
    base = Scenario(controller={"type": "pd"}, reference=reference, duration_s=duration_s, physics_rate_hz=1000,
                    control_rate_hz=100)
    scales = np.random.default_rng(0).normal(1.0, 0.05, FLOWN)
    members = [base.model_copy(update={"plant": base.plant.model_copy(update={"mass_scale": float(m)})})
               for m in scales]
    record_every = max(1, math.ceil(base.steps / (rows - 1)))
    batch = simulate_batch(members, record_every=record_every, controllers=[build_controller(base)] * FLOWN)
    np.savez(path, scenarios=json.dumps([m.model_dump_json() for m in members]), time_s=batch.time_s,
             records=batch.records, reference=batch.reference, accumulators=batch.accumulators,
             status=batch.status, record_every=record_every)


def measure(tree: Path, flown: Path, sizes: list[int], repeat: int) -> dict[int, float]:
    """µs per member of ``compute_metrics`` for each size, in a fresh interpreter that imports ``tree``'s sources."""
    figures = run_worker(tree, WORKER, [str(flown), ",".join(map(str, sizes)), str(repeat)], timeout_s=3600)
    return {int(n): us for n, us in figures["us_per_member"].items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rev", default=BEFORE_BATCHED_METRICS, help="revision to compare against (default: the "
                                                                      "tree before the metrics were batched)")
    parser.add_argument("--sizes", default="1,100,1000,10000", help="comma-separated batch sizes")
    parser.add_argument("--configs", default=",".join(CONFIGS), help="comma-separated configurations")
    parser.add_argument("--repeat", type=int, default=3, help="timed calls per size (best kept)")
    args = parser.parse_args()
    sizes = [int(n) for n in args.sizes.split(",")]

    with tempfile.TemporaryDirectory() as scratch, revision_tree(args.rev, Path(scratch)) as old:
        print(f"compute_metrics, µs per member: {args.rev} against this tree ({ROOT}), best of {args.repeat}")
        print(f"{'configuration':>13} {'rows':>5} {'N':>6} | {args.rev:>9} {'this':>8} {'ratio':>6}")
        for k, name in enumerate(args.configs.split(",")):
            flown = Path(scratch) / f"flown_{k}.npz"
            fly(name, flown)
            rows = CONFIGS[name][2]
            trees = (old, ROOT) if k % 2 == 0 else (ROOT, old)
            figures = {tree: measure(tree, flown, sizes, args.repeat) for tree in trees}
            for n in sizes:
                before, after = figures[old][n], figures[ROOT][n]
                print(f"{name:>13} {rows:>5} {n:>6} | {before:9.1f} {after:8.1f} {before / after:6.1f}", flush=True)
            flown.unlink()


if __name__ == "__main__":
    main()
