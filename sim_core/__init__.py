"""quadsat simulation core: a pure library (no web imports).

Conventions are fixed by docs/DESIGN.md (§2–§5): SI units, inertial z up, body x forward / y left / z up,
scalar-first Hamilton quaternions (body -> inertial), state ``x = [p(3), v(3), q(4), w(3)]``
with a leading batch axis.
"""
from __future__ import annotations

import os
import sys

from sim_core.compile_cache import LOCATOR_SETTING  # imports nothing of sim_core, nor numba


def _configure_numba_cache() -> None:
    # numba's on-disk cache checks only the source of the file that defines a function, not the
    # kernels it calls from other files nor the module-level constants (layout offsets) it froze
    # into the machine code. sim_core.compile_cache keys each function's cache folder on the sources
    # its machine code can depend on, so an edit recompiles what depends on it, and only that.
    # (A hash of every sim_core source once keyed one folder for all: any edit recompiled all.)
    if os.environ.get("NUMBA_CACHE_LOCATOR_CLASSES"):
        return
    os.environ["NUMBA_CACHE_LOCATOR_CLASSES"] = LOCATOR_SETTING
    config = sys.modules.get("numba.core.config")
    if config is not None:  # numba read its settings already: read them again before any sim_core kernel is defined
        config.reload_config()


def _configure_numba_target() -> None:
    # LLVM tunes AVX-512 machines to 256-bit vectors (older chips slowed their clock on 512-bit
    # code). The vectorised kernel's lane loops are arithmetic-bound, and 512-bit vectors make its
    # RK4 step about a fifth faster (bench/bench_sim.py), with the same results bit for bit: without
    # fast-math, vector width changes no rounding. An explicit NUMBA_CPU_NAME / NUMBA_CPU_FEATURES wins.
    if "NUMBA_CPU_FEATURES" in os.environ or "NUMBA_CPU_NAME" in os.environ:
        return
    from llvmlite import binding

    features = binding.get_host_cpu_features()
    if features.get("avx512f"):
        os.environ["NUMBA_CPU_FEATURES"] = features.flatten() + ",-prefer-256-bit"


_configure_numba_cache()
_configure_numba_target()

from sim_core.errors import ParameterError  # noqa: E402

__all__ = ["ParameterError"]
