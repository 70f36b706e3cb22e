"""The fuzzy attitude rule base (scikit-fuzzy) and its compiled lookup surface.

One axis of the fuzzy attitude controller maps two normalised inputs to one normalised output:

- ``error`` in [-1, 1]: attitude error (reference minus measured), divided by its full scale;
- ``rate`` in [-1, 1]: rate of that error, divided by its full scale;
- ``torque`` in [-1, 1]: commanded torque as a fraction of the axis torque limit.

Each variable has 7 triangular sets NB NM NS ZE PS PM PB with peaks evenly spaced on [-1, 1]
and feet at the neighbouring peaks (a partition of unity on the inputs). The 49 Mamdani rules
follow the classic diagonal table of a fuzzy PD law: the output set index is
``clip(i + j - 3, 0, 6)`` for error set ``i`` and rate set ``j``, so a positive error or a
positive error rate both ask for positive torque. Inference: product for AND, clipping (min)
activation of the consequent sets, bounded-sum accumulation of rules that share a consequent,
max union of the clipped sets, centroid defuzzification. The output universe extends one
half-set beyond ±1 so that NB and PB are whole triangles and a single fully-fired extreme rule
defuzzifies to exactly ±1: the surface is bounded by ±1 by construction, which makes
"torque = limit × surface" bounded by the axis limit.

Why these operators (measured on 20 000 random points against ``compute()``):

- scikit-fuzzy's default max accumulation makes min-AND Mamdani on this table *not*
  monotone: the torque dips by up to 0.007 of full scale as the error grows (near
  error = rate = -0.5), which an attitude controller must not do. Bounded-sum accumulation
  (BSUM of IEC 61131-7) removes the dips; the surface is monotone in both inputs.
- min-AND puts kinks along the diagonals of every rule cell, where no grid helps (bilinear
  error 0.011 to 0.015 at 97 to 121 breakpoints); product-AND is smooth inside a cell, and its
  remaining kinks lie on the set peaks, which a grid with ``(G - 1)`` divisible by 6 contains.

Grid: the default ``G = 97`` (peaks at breakpoints 0, 16, 32, …, 96) is within 1e-3 of
``compute()`` everywhere; ``G = 101`` (peaks between breakpoints) is only within 1.1e-2 though it
is larger, and ``G = 121`` is within 7e-4. The universes have 301 points so that the peaks are
samples of the discretised sets.

scikit-fuzzy's ``ControlSystemSimulation.compute()`` costs ~25 to 50 ms per call, far too slow
for a control loop, so the rule base is evaluated once on a ``G × G`` grid (scikit-fuzzy accepts
array inputs, so that is one vectorised ``compute()``, a few seconds) and the control law
interpolates the table bilinearly (:func:`bilinear`). Tables are cached in-process and on
disk (``$XDG_CACHE_HOME/quadsat/fuzzy``, default ``~/.cache/quadsat/fuzzy``), keyed by a hash
of everything that defines them, so a run never pays for compiling.
"""
from __future__ import annotations

import hashlib
import json
import os
import tempfile
import threading
import warnings
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from sim_core.compile_cache import PACKAGE_DIR, cache_key
from sim_core.compiled import allocation_free

SET_NAMES = ("NB", "NM", "NS", "ZE", "PS", "PM", "PB")
SET_COUNT = len(SET_NAMES)
SET_PEAKS = np.linspace(-1.0, 1.0, SET_COUNT)
SET_HALF_WIDTH = 2.0 / (SET_COUNT - 1)
OUTPUT_UNIVERSE_HALF_SPAN = 1.0 + SET_HALF_WIDTH
DEFAULT_GRID_SIZE = 97
DEFAULT_UNIVERSE_POINTS = 301

_rule_table = np.clip(np.add.outer(np.arange(SET_COUNT), np.arange(SET_COUNT)) - (SET_COUNT // 2), 0, SET_COUNT - 1)
RULE_TABLE: np.ndarray = _rule_table
"""(7, 7) int: output set index of the rule "error is set i AND rate is set j"."""
RULE_TABLE.setflags(write=False)

_memory_cache: dict[str, np.ndarray] = {}


def bounded_sum(*memberships):
    """Bounded-sum accumulation ``min(1, Σ μ)`` of rules that conclude the same output set.

    Parameters
    ----------
    *memberships : ndarray
        Memberships of the rules concluding one set.
    """
    return np.fmin(1.0, np.sum(np.broadcast_arrays(*memberships), axis=0))
_lock = threading.Lock()


@contextmanager
def _quiet_skfuzzy():
    """Silence the one numpy DeprecationWarning scikit-fuzzy 0.5 raises inside ``compute()``.

    ``skfuzzy/control/controlsystem.py`` calls ``np.maximum(a, b, out)`` with ``out`` positional,
    which numpy 2.4 deprecates; nothing else is filtered.
    """
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Passing more than 2 positional arguments to np.maximum",
                                category=DeprecationWarning)
        yield


def _triangles(variable, universe: np.ndarray) -> None:
    import skfuzzy  # lazy: scikit-fuzzy (~1 s) is needed only while a fuzzy surface is designed

    for name, peak in zip(SET_NAMES, SET_PEAKS):
        variable[name] = skfuzzy.trimf(universe, [peak - SET_HALF_WIDTH, peak, peak + SET_HALF_WIDTH])


def build_rule_base(universe_points: int = DEFAULT_UNIVERSE_POINTS):
    """The 49-rule Mamdani system of one axis as a scikit-fuzzy ``ControlSystem``.

    Parameters
    ----------
    universe_points : int
        Points of the discretised universes (the output's resolution for the centroid).

    Returns
    -------
    skfuzzy.control.ControlSystem
        Antecedents ``error`` and ``rate`` on [-1, 1], consequent ``torque`` on
        ``[-OUTPUT_UNIVERSE_HALF_SPAN, OUTPUT_UNIVERSE_HALF_SPAN]`` (centroid).
    """
    # networkx is imported by skfuzzy.control without being declared by scikit-fuzzy; quadsat
    # declares it in pyproject.toml.
    from skfuzzy import control

    inputs = np.linspace(-1.0, 1.0, universe_points)
    outputs = np.linspace(-OUTPUT_UNIVERSE_HALF_SPAN, OUTPUT_UNIVERSE_HALF_SPAN, universe_points)
    error = control.Antecedent(inputs, "error")
    rate = control.Antecedent(inputs, "rate")
    torque = control.Consequent(outputs, "torque", defuzzify_method="centroid")
    torque.accumulation_method = bounded_sum
    for variable, universe in ((error, inputs), (rate, inputs), (torque, outputs)):
        _triangles(variable, universe)
    rules = [
        control.Rule(error[SET_NAMES[i]] & rate[SET_NAMES[j]], torque[SET_NAMES[RULE_TABLE[i, j]]],
                     and_func=np.multiply)
        for i in range(SET_COUNT) for j in range(SET_COUNT)
    ]
    return control.ControlSystem(rules)


def library_output(error: np.ndarray, rate: np.ndarray, universe_points: int = DEFAULT_UNIVERSE_POINTS,
                   vectorised: bool = False) -> np.ndarray:
    """scikit-fuzzy's own inference at normalised inputs (clipped to [-1, 1]).

    Parameters
    ----------
    error, rate : array_like, same shape
        Normalised inputs.
    universe_points : int
        As :func:`build_rule_base`.
    vectorised : bool
        One array ``compute()`` (fast) instead of one scalar ``compute()`` per point (~50 ms
        each, the library's documented path; used to check the surface).

    Returns
    -------
    ndarray
        Normalised torque, same shape as the inputs.
    """
    from skfuzzy import control  # lazy, as in _triangles

    e = np.clip(np.asarray(error, dtype=float), -1.0, 1.0)
    r = np.clip(np.asarray(rate, dtype=float), -1.0, 1.0)
    e, r = np.broadcast_arrays(e, r)
    simulation = control.ControlSystemSimulation(build_rule_base(universe_points))
    with _quiet_skfuzzy():
        if vectorised:
            simulation.input["error"] = e.ravel()
            simulation.input["rate"] = r.ravel()
            simulation.compute()
            return np.asarray(simulation.output["torque"], dtype=float).reshape(e.shape)
        out = np.empty(e.size)
        for k, (ek, rk) in enumerate(zip(e.ravel(), r.ravel())):
            simulation.input["error"] = float(ek)
            simulation.input["rate"] = float(rk)
            simulation.compute()
            out[k] = simulation.output["torque"]
    return out.reshape(e.shape)


def surface_key(grid_size: int = DEFAULT_GRID_SIZE, universe_points: int = DEFAULT_UNIVERSE_POINTS,
                package: Path = PACKAGE_DIR) -> str:
    """Hash of everything that defines a surface: the source of the code computing it, the grid, the library.

    Parameters
    ----------
    grid_size : int
        Breakpoints per input.
    universe_points : int
        Points of the discretised universes.
    package : Path
        The ``sim_core`` folder whose sources are hashed (default: this one).

    Returns
    -------
    str
        20 hex digits. The code is keyed by :func:`sim_core.compile_cache.cache_key` of
        :func:`_compile` (this module's text and every ``sim_core`` source it reads), so an edit to
        the rules, the sets or the inference selects a new table instead of serving the old one.
    """
    import skfuzzy  # lazy, as in _triangles

    spec = {
        "code": cache_key(package / "controllers" / "fuzzy_surface.py", ("_compile",), package),
        "sets": SET_NAMES,
        "peaks": SET_PEAKS.tolist(),
        "half_width": SET_HALF_WIDTH,
        "output_half_span": OUTPUT_UNIVERSE_HALF_SPAN,
        "rules": RULE_TABLE.tolist(),
        "and": "product",
        "accumulation": "bounded_sum",
        "defuzzify": "centroid",
        "grid_size": int(grid_size),
        "universe_points": int(universe_points),
        "skfuzzy": skfuzzy.__version__,
    }
    return hashlib.sha256(json.dumps(spec, sort_keys=True).encode()).hexdigest()[:20]


def cache_directory() -> Path:
    """Folder of the on-disk surface cache."""
    root = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    return root / "quadsat" / "fuzzy"


def grid(grid_size: int = DEFAULT_GRID_SIZE) -> np.ndarray:
    """Breakpoints of the table on each normalised input, ``linspace(-1, 1, grid_size)``.

    Parameters
    ----------
    grid_size : int
        Breakpoints per input.

    Returns
    -------
    ndarray, shape (grid_size,)
        ``linspace(-1, 1, grid_size)``.
    """
    return np.linspace(-1.0, 1.0, int(grid_size))


def _compile(grid_size: int, universe_points: int) -> np.ndarray:
    g = grid(grid_size)
    e, r = np.meshgrid(g, g, indexing="ij")
    table = library_output(e, r, universe_points, vectorised=True)
    # The rule base is exactly odd (table[i, j] = -table[G-1-i, G-1-j]); averaging removes the
    # rounding noise of the discretised universes so that zero inputs give exactly zero torque.
    table = 0.5 * (table - table[::-1, ::-1])
    return np.ascontiguousarray(np.clip(table, -1.0, 1.0))


def fuzzy_surface(grid_size: int = DEFAULT_GRID_SIZE, universe_points: int = DEFAULT_UNIVERSE_POINTS,
                  use_disk_cache: bool = True) -> np.ndarray:
    """The compiled surface: ``table[i, j]`` = normalised torque at ``(grid[i], grid[j])``.

    Parameters
    ----------
    grid_size : int
        Breakpoints per input (G); the table is G × G.
    universe_points : int
        Discretisation of the fuzzy universes (see :func:`build_rule_base`).
    use_disk_cache : bool
        Read and write the on-disk cache (the in-process cache is always used).

    Returns
    -------
    ndarray, shape (G, G), read-only
    """
    grid_size = int(grid_size)
    universe_points = int(universe_points)
    if grid_size < 2:
        raise ValueError("grid_size must be at least 2")
    if universe_points < 3:
        raise ValueError("universe_points must be at least 3")
    key = surface_key(grid_size, universe_points)
    with _lock:
        table = _memory_cache.get(key)
        if table is not None:
            return table
        path = cache_directory() / f"surface-{key}.npy"
        table = None
        if use_disk_cache and path.exists():
            try:
                loaded = np.load(path, allow_pickle=False)
                if loaded.shape == (grid_size, grid_size) and np.all(np.isfinite(loaded)):
                    table = loaded
            except (OSError, ValueError):
                table = None
        if table is None:
            table = _compile(grid_size, universe_points)
            if use_disk_cache:
                _write_atomically(path, table)
        table = np.ascontiguousarray(table, dtype=float)
        table.setflags(write=False)
        _memory_cache[key] = table
        return table


def _write_atomically(path: Path, table: np.ndarray) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".npy.tmp")
        with os.fdopen(fd, "wb") as fh:
            np.save(fh, table, allow_pickle=False)
        os.replace(tmp, path)
    except OSError:
        # A read-only home only costs recompiling next time.
        pass


def clear_memory_cache() -> None:
    """Forget the in-process tables (the disk cache stays)."""
    with _lock:
        _memory_cache.clear()


@allocation_free
def bilinear(table, size, error, rate):
    """Bilinear interpolation of a flat row-major ``size × size`` table on ``[-1, 1]²``.

    Inputs beyond ±1 are clipped (the extreme sets saturate). No allocation.

    Parameters
    ----------
    table : ndarray, shape (G*G,)
        The surface, row-major, error index first.
    size : int
        ``G``.
    error, rate : float
        Normalised inputs (clipped to [-1, 1]).
    """
    if error > 1.0:
        error = 1.0
    elif error < -1.0:
        error = -1.0
    if rate > 1.0:
        rate = 1.0
    elif rate < -1.0:
        rate = -1.0
    scale = 0.5 * (size - 1)
    fe = (error + 1.0) * scale
    fr = (rate + 1.0) * scale
    i = int(fe)
    j = int(fr)
    if i > size - 2:
        i = size - 2
    if j > size - 2:
        j = size - 2
    te = fe - i
    tr = fr - j
    k = i * size + j
    v00 = table[k]
    v01 = table[k + 1]
    v10 = table[k + size]
    v11 = table[k + size + 1]
    return (1.0 - te) * ((1.0 - tr) * v00 + tr * v01) + te * ((1.0 - tr) * v10 + tr * v11)


@allocation_free
def _bilinear_many(table, size, error, rate, out):
    for k in range(error.shape[0]):
        out[k] = bilinear(table, size, error[k], rate[k])


def evaluate_surface(table: np.ndarray, error: np.ndarray, rate: np.ndarray) -> np.ndarray:
    """The compiled law's lookup (:func:`bilinear`) at many normalised points.

    Parameters
    ----------
    table : ndarray, shape (G, G)
    error, rate : array_like, same shape

    Returns
    -------
    ndarray, same shape as the inputs
    """
    table = np.ascontiguousarray(table, dtype=float)
    e, r = np.broadcast_arrays(np.asarray(error, dtype=float), np.asarray(rate, dtype=float))
    out = np.empty(e.size)
    _bilinear_many(table.ravel(), table.shape[0], np.ascontiguousarray(e.ravel()), np.ascontiguousarray(r.ravel()), out)
    return out.reshape(e.shape)
