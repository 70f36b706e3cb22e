"""Batch throughput of this tree against an earlier revision's, on the same machine, in one run.
Prints figures; asserts nothing (machines are shared and noisy).

    python bench/bench_vs_revision.py [--rev 08b151a] [--controllers pd,lqr,...] [--sizes 100,1000,10000]

The revision is checked out into a temporary ``git worktree`` (removed afterwards) and each tree
runs in a fresh interpreter of this environment with only its own sources on the path (and its
own compiled cache, which the first run of an old tree fills: a minute or so). The trees take
turns, configuration by configuration, so that both see the same load. The default revision is
the tree issue 17 (performance) was filed against, whose only batch loop was the scalar one.

Each configuration is the issue's measurement: ``simulate_batch`` of N members of 1 s at 1 kHz
physics and 100 Hz control (mass scale spread 5 %, one controller design shared as in a Monte
Carlo batch, records kept sparse), best of ``--repeat``. Every repeat flies fresh members, new
copies with new plants as a Monte Carlo expands them, so that what a tree derives per member
(the plant vehicle) is timed rather than found in a cache filled by the repeat before. The
trees take turns ``--rounds`` times per configuration, in alternating order, and each tree's
best is kept. Printed are the vehicle-steps per second end to end (packing, the compiled loop
and the result) and in the compiled loop alone (``BatchResult.wall_time_s``), the CPU time per
vehicle-step end to end (all threads; steadier than wall time on a shared machine), and this
tree's figures over the revision's.
"""
from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from revision_tree import ROOT, revision_tree, run_worker

ISSUE_17_FILED_AT = "08b151a"

# Run in a fresh interpreter with one tree's sources first on sys.path; only public API that both
# the old and the new trees have (Scenario, build_controller, simulate_batch, BatchResult.wall_time_s).
WORKER = r"""
import json, sys, time
import numpy as np
import sim_core
from sim_core.scenario import Scenario
from sim_core.simulate import build_controller, simulate_batch

kind, n, repeat = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
scenario = Scenario(controller={"type": kind}, initial_state={"position_m": (1.0, 0.5, -0.5)},
                    duration_s=1.0, physics_rate_hz=1000, control_rate_hz=100)
design = build_controller(scenario)
rng = np.random.default_rng(0)


def fresh_members():  # as a Monte Carlo expands them: new plants, nothing derived from them yet
    return [scenario.model_copy(update={"plant": scenario.plant.model_copy(update={"mass_scale": float(m)})})
            for m in rng.normal(1.0, 0.05, n)]


simulate_batch(fresh_members()[:2], record_every=scenario.steps, controllers=[design] * 2)  # compile / load the cache
wall = loop = cpu = float("inf")
for _ in range(repeat):
    members = fresh_members()
    start, start_cpu = time.perf_counter(), time.process_time()
    result = simulate_batch(members, record_every=scenario.steps, controllers=[design] * n)
    wall = min(wall, time.perf_counter() - start)
    cpu = min(cpu, time.process_time() - start_cpu)
    loop = min(loop, result.wall_time_s)
steps = n * scenario.steps
print(json.dumps({"tree": sim_core.__file__, "end_to_end": steps / wall, "loop": steps / loop, "cpu_ns": cpu / steps * 1e9}))
"""


def measure(tree: Path, kind: str, n: int, repeat: int) -> dict[str, float]:
    """One configuration in a fresh interpreter that imports ``tree``'s sources."""
    return run_worker(tree, WORKER, [kind, str(n), str(repeat)], timeout_s=1800)


def best_of_rounds(old: Path, new: Path, kind: str, n: int, repeat: int, rounds: int
                   ) -> tuple[dict[str, float], dict[str, float]]:
    """Each tree's best figures over ``rounds`` turns, the trees alternating which goes first."""
    best: dict[Path, dict[str, float]] = {}
    for r in range(rounds):
        for tree in ((old, new) if r % 2 == 0 else (new, old)):
            figures = measure(tree, kind, n, repeat)
            kept = best.setdefault(tree, figures)
            for key in ("end_to_end", "loop"):
                kept[key] = max(kept[key], figures[key])
            kept["cpu_ns"] = min(kept["cpu_ns"], figures["cpu_ns"])
    return best[old], best[new]


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--rev", default=ISSUE_17_FILED_AT, help="Revision to compare against (default: the tree "
                                                                 "issue 17 was filed against).")
    parser.add_argument("--controllers", default="pd,lqr,integral_lqr,fuzzy,geometric,open_loop")
    parser.add_argument("--sizes", default="100,1000,10000")
    parser.add_argument("--repeat", type=int, default=3, help="Timed batches per interpreter (best kept).")
    parser.add_argument("--rounds", type=int, default=2, help="Turns per tree and configuration (best kept).")
    args = parser.parse_args()
    kinds = args.controllers.split(",")
    sizes = [int(n) for n in args.sizes.split(",")]

    with tempfile.TemporaryDirectory() as scratch, revision_tree(args.rev, Path(scratch)) as old:
        print(f"this tree ({ROOT}) against {args.rev}, M vehicle-steps/s "
              f"(end to end | compiled loop), best of {args.repeat} x {args.rounds} rounds, fresh members every batch")
        print(f"{'':>20} | {'end to end, M/s':^24} | {'compiled loop, M/s':^24} | {'CPU ns / step':^24}")
        print(f"{'controller':>13} {'N':>6}" + f" | {args.rev:>9} {'this':>7} {'ratio':>6}" * 3)
        for kind in kinds:
            for n in sizes:
                before, after = best_of_rounds(old, ROOT, kind, n, args.repeat, args.rounds)
                print(f"{kind:>13} {n:>6} | {before['end_to_end'] / 1e6:9.2f} {after['end_to_end'] / 1e6:7.2f} "
                      f"{after['end_to_end'] / before['end_to_end']:6.2f} | {before['loop'] / 1e6:9.2f} "
                      f"{after['loop'] / 1e6:7.2f} {after['loop'] / before['loop']:6.2f} | "
                      f"{before['cpu_ns']:9.0f} {after['cpu_ns']:7.0f} {before['cpu_ns'] / after['cpu_ns']:6.2f}",
                      flush=True)


if __name__ == "__main__":
    main()
