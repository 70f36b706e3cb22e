"""``quadsat warm-up``: compile the simulator once (numba), so that the first real run starts at once."""
from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("warm-up", help="Compile the simulator once (a tiny simulation); later runs load it from the cache.",
                       description="Runs a tiny simulation so that numba compiles the simulation loop and caches it on "
                                   "disk. bash scripts/run.sh and scripts/test.sh run it after installing.")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    # Imported here, not at module level: every `quadsat` command imports all command modules, and
    # loading the simulator (numba) would slow down `quadsat --help` and the other commands.
    from sim_core.warmup import main

    return main()
