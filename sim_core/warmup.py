"""Compile the simulator once, ahead of its first use.

(This module avoids naming the JIT library in its text: :mod:`sim_core` keys the compiled cache on
every module that does, and this one compiles nothing itself.)

The compiled loop (:func:`sim_core.integrate_vectorised.run_blocks`, the default kernel of
:func:`sim_core.simulate.simulate_batch`, with every control law it dispatches) is
built by the JIT compiler the first time a simulation runs, which takes from ~10 s to a few minutes
depending on the machine, and is then cached on disk (``NUMBA_CACHE_DIR``, chosen by :mod:`sim_core`
under ``~/.cache/quadsat/``; docs/DESIGN.md §16). Running a tiny
simulation right after installation moves that wait to install time, where it is announced, instead
of a newcomer's first ``quadsat simulate`` sitting silent.

Run it as ``quadsat warm-up`` or ``python -m sim_core.warmup``.
"""
from __future__ import annotations

import dataclasses
import os
import sys
import time
from pathlib import Path
from typing import TextIO

from sim_core.integrate_vectorised import run_blocks
from sim_core.scenario import Scenario
from sim_core.simulate import simulate_batch

WARMUP_DURATION_S = 0.02
"""Simulated time of the warm-up run: two control steps at the default rates are enough to compile."""


@dataclasses.dataclass(frozen=True)
class WarmupReport:
    """What a warm-up did.

    Attributes
    ----------
    compiled : bool
        True when the loop was compiled (no usable cache entry), False when it was loaded.
    wall_s : float
        Wall-clock time of the warm-up run (s).
    cache_dir : str
        Folder of the compiler's on-disk cache.
    """

    compiled: bool
    wall_s: float
    cache_dir: str


def is_cached() -> bool:
    """True when the compiler's cache folder already holds an index for the compiled loop.

    The index can still be stale (the loop is then compiled anyway, and :func:`warm_up` says so);
    this only chooses the message shown before the run.
    """
    return any(Path(run_blocks._cache.cache_path).glob(f"*.{run_blocks.__name__}-*.nbi"))


def warm_up() -> WarmupReport:
    """Run a tiny two-member batch so that the compiled loop is built (or loaded) and cached.

    Two members with sensor noise and gusts take the same code path as any batch or single run
    (a single run is a batch of one), so nothing is compiled again on first real use.

    Returns
    -------
    WarmupReport
    """
    misses_before = sum(run_blocks.stats.cache_misses.values())
    start = time.perf_counter()
    scenarios = [
        Scenario(controller={"type": "pd"}, duration_s=WARMUP_DURATION_S,
                 disturbances={"gust_std_m_s": 0.1, "position_noise_m": 1e-3}, seed=seed)
        for seed in (0, 1)
    ]
    simulate_batch(scenarios)
    wall_s = time.perf_counter() - start
    compiled = sum(run_blocks.stats.cache_misses.values()) > misses_before
    return WarmupReport(compiled=compiled, wall_s=wall_s, cache_dir=os.environ.get("NUMBA_CACHE_DIR", ""))


def main(stream: TextIO | None = None) -> int:
    """Announce the compilation, run :func:`warm_up` and say how long it took.

    Parameters
    ----------
    stream : text stream, optional
        Where the messages go (default: standard error, so standard output stays clean).

    Returns
    -------
    int
        Exit status, 0.
    """
    stream = sys.stderr if stream is None else stream
    if is_cached():
        print("quadsat: loading the compiled simulator…", file=stream, flush=True)
    else:
        print("quadsat: compiling the simulator once… (from ~10 s to a few minutes; later starts load it "
              "from the cache)", file=stream, flush=True)
    report = warm_up()
    verb = "compiled" if report.compiled else "already compiled, loaded from the cache"
    print(f"quadsat: simulator {verb} in {report.wall_s:.1f} s (cache: {report.cache_dir})", file=stream, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
