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
    # function, not of the kernels it calls from other files, nor of the module-level constants
    # (layout offsets, limits) it froze into the machine code. Keying the cache folder on a hash
    # of every sim_core module makes a stale kernel impossible. (Hashing only the modules that
    # mention numba missed the control laws once they were compiled through
    # sim_core.compiled.allocation_free: an edited law kept running its old machine code.)
    if "NUMBA_CACHE_DIR" in os.environ:
        return
    os.environ["NUMBA_CACHE_DIR"] = str(numba_cache_dir())


def numba_cache_dir(package: Path | None = None) -> Path:
    """The folder of the compiled kernels for the sources of ``package``.

    Parameters
    ----------
    package : Path, optional
        Folder of the package's sources (default: this ``sim_core``).

    Returns
    -------
    Path
        ``~/.cache/quadsat/numba/<hash>`` (under ``$XDG_CACHE_HOME`` when set), the hash taken over
        the relative path and text of every ``.py`` file of the package: any edit selects a new folder.
    """
    digest = hashlib.sha1()
    package = package or Path(__file__).parent
    for path in sorted(package.rglob("*.py")):
        digest.update(path.relative_to(package).as_posix().encode() + b"\0" + path.read_bytes())
    root = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "quadsat" / "numba"
    return root / digest.hexdigest()[:16]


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
