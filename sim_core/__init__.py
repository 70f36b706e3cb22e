"""quadsat simulation core: a pure library (no web imports).

Conventions are fixed by docs/DESIGN.md (§2–§5): SI units, inertial z up, body x forward / y left / z up,
scalar-first Hamilton quaternions (body -> inertial), state ``x = [p(3), v(3), q(4), w(3)]``
with a leading batch axis.
"""
from __future__ import annotations

import hashlib
import os
from pathlib import Path


def _configure_numba_cache() -> None:
    # numba's on-disk cache only checks the timestamp of the file that defines a cached
    # function, not of the kernels it calls from other files. Keying the cache folder on a hash
    # of every module that uses numba makes a stale kernel impossible (pure-numpy modules do not
    # take part, so editing them costs no recompilation).
    if "NUMBA_CACHE_DIR" in os.environ:
        return
    digest = hashlib.sha1()
    for path in sorted(Path(__file__).parent.rglob("*.py")):
        source = path.read_bytes()
        if b"numba" in source:
            digest.update(path.name.encode() + source)
    root = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "quadsat" / "numba"
    os.environ["NUMBA_CACHE_DIR"] = str(root / digest.hexdigest()[:16])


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
