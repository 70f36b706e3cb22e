"""Compile the simulator once, ahead of its first use.

(This module avoids naming the JIT library in its text: :mod:`sim_core` keys the compiled cache on
every module that does, and this one compiles nothing itself.)

The compiled loop (:func:`sim_core.integrate_vectorised.run_blocks` for batches and
:func:`~sim_core.integrate_vectorised.run_block` for a batch of one block, the default kernel of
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
import sys
import time
from pathlib import Path
from typing import TextIO

from sim_core.compile_cache import cache_root
from sim_core.integrate_vectorised import run_block, run_blocks
from sim_core.scenario import Scenario
from sim_core.simulate import simulate_batch

ENTRY_POINTS = (run_blocks, run_block)
"""The compiled functions a simulation calls first: a batch of several blocks, or of one."""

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
    return all(any(Path(f._cache.cache_path).glob(f"*.{f.__name__}-*.nbi")) for f in ENTRY_POINTS)


def warm_up() -> WarmupReport:
    """Run a tiny two-member batch and a single run so that the compiled loop is built (or loaded) and cached.

    Members with sensor noise and gusts take the code path of any batch or single run (a single
    run is a batch of one, flown on the calling thread), so nothing is compiled again on first
    real use.

    Returns
    -------
    WarmupReport
    """
    misses_before = sum(sum(f.stats.cache_misses.values()) for f in ENTRY_POINTS)
    start = time.perf_counter()
    scenarios = [
        Scenario(controller={"type": "pd"}, duration_s=WARMUP_DURATION_S,
                 disturbances={"gust_std_m_s": 0.1, "position_noise_m": 1e-3}, seed=seed)
        for seed in (0, 1)
    ]
    simulate_batch(scenarios)
    simulate_batch(scenarios[:1])
    wall_s = time.perf_counter() - start
    compiled = sum(sum(f.stats.cache_misses.values()) for f in ENTRY_POINTS) > misses_before
    return WarmupReport(compiled=compiled, wall_s=wall_s, cache_dir=str(cache_root()))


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
