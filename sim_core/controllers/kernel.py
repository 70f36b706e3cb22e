"""Dispatch of the compiled control laws by ``kind``, and the Python call path of a built controller.

The simulation loops call :func:`control_law_into` every control step. Each law lives in its own
module with the signature ``law(t, x, ref, nominal, params, memory, dt, u, scratch) -> clipped``
and writes the commanded ``U`` into ``u``; ``scratch`` is :data:`SCRATCH_SIZE` floats of working
space the loops allocate once per member (a law allocating its small vectors on every call cost
more than its arithmetic), laid out by :data:`sim_core.controllers.common.SCRATCH`.
:func:`control_law` is the same with a scratch of its own, for callers outside the loops, and
:func:`run_controller` runs a built :class:`~sim_core.controllers.base.Controller` on a batch.
The dispatch is built from the registry's entries (their ``kind`` and ``law``), so a new controller
needs no change here. (Dispatching by an integer keeps the loop cacheable on disk; numba cannot
cache a loop that takes the law as a function argument.)
"""
from __future__ import annotations

from typing import Any

import numba
import numpy as np

from sim_core.compiled import COMPILED, allocation_free
from sim_core.controllers.base import Controller
from sim_core.controllers.common import SCRATCH_SIZE, SCRATCH_YAW_TRIG
from sim_core.controllers.registry import REGISTRY
from sim_core.layout import REFERENCE_SIZE, STATE_SIZE

__all__ = ["SCRATCH_SIZE", "clear_scratch", "control_batch", "control_law", "control_law_into", "run_controller"]


@allocation_free
def clear_scratch(scratch):
    """Mark a fresh scratch's kept values as absent (the cache of :func:`~sim_core.controllers.common.yaw_trig`).

    Parameters
    ----------
    scratch : ndarray, shape (SCRATCH_SIZE,)
        Written in place.
    """
    for i in range(SCRATCH_YAW_TRIG, SCRATCH_SIZE):
        scratch[i] = np.nan


def _dispatch_chain(laws: tuple[tuple[int, Any], ...]) -> Any:
    """``dispatch(kind, t, x, ref, nominal, params, memory, dt, u, scratch)`` trying each ``(kind, law)`` in
    turn, compiled: the ``if kind == …`` chain, written once for whatever the registry holds.

    Each link is a small compiled closure over its kind, its law and the rest of the chain (numba
    freezes them as constants) that numba inlines into its caller (``inline="always"``), so
    :func:`control_law_into` is the ``if``/``elif`` chain it would be written as (called as
    functions, the links cost about 5 % more CPU per vehicle-step, bench/bench_vs_revision.py). The
    links are not cached on disk themselves (a closure's key would change every process); the
    functions calling the chain are, and a cached caller does not compile them again.
    """
    if not laws:
        def none(kind, t, x, ref, nominal, params, memory, dt, u, scratch):
            # Unknown kinds command nothing; build-time validation makes this unreachable.
            for i in range(4):
                u[i] = 0.0
            return 0
        return _LINK(none)
    (k, law), rest = laws[0], _dispatch_chain(laws[1:])

    def link(kind, t, x, ref, nominal, params, memory, dt, u, scratch):
        if kind == k:
            return law(t, x, ref, nominal, params, memory, dt, u, scratch)
        return rest(kind, t, x, ref, nominal, params, memory, dt, u, scratch)
    return _LINK(link)


_LINK = numba.njit(**{**COMPILED, "cache": False}, _nrt=False, inline="always")
_DISPATCH = _dispatch_chain(tuple((e.kind, e.law) for e in REGISTRY.values()))


@allocation_free
def control_law_into(kind, t, x, ref, nominal, params, memory, dt, u, scratch):
    """Run controller ``kind`` for one vehicle with working space ``scratch``.

    Parameters
    ----------
    kind : int
        The law's kernel id.
    t : float
        Time (s).
    x : ndarray, shape (17,)
        State ``[p, v, q, ω, Ω]``.
    ref : ndarray, shape (15,)
        Reference sample.
    nominal : ndarray
        Nominal vehicle vector.
    params : ndarray
        The controller's parameter vector.
    memory : ndarray
        Its internal states, updated in place.
    dt : float
        Control period (s).
    u : ndarray, shape (4,)
        Output: the commanded ``U``.
    scratch : ndarray, shape (≥ SCRATCH_SIZE,)
        Working space (contents ignored, but the kept heading values must be cleared once:
        :func:`clear_scratch`).

    Returns
    -------
    int
        1 if the law clipped its command (0 for an unknown kind, which commands nothing).
    """
    return _DISPATCH(kind, t, x, ref, nominal, params, memory, dt, u, scratch)


@numba.njit(cache=True, error_model="numpy")
def control_law(kind, t, x, ref, nominal, params, memory, dt, u):
    """:func:`control_law_into` with a scratch of its own.

    Parameters
    ----------
    kind, t, x, ref, nominal, params, memory, dt, u
        As :func:`control_law_into`.

    Returns
    -------
    int
        1 if the law clipped its command.
    """
    scratch = np.empty(SCRATCH_SIZE)
    clear_scratch(scratch)
    return control_law_into(kind, t, x, ref, nominal, params, memory, dt, u, scratch)


@numba.njit(cache=True, error_model="numpy")
def control_batch(kind, t, x, ref, nominal, params, memory, dt, u):
    """:func:`control_law` over a batch with shared kind, nominal vehicle and parameters.

    Parameters
    ----------
    kind, t, nominal, params, dt
        As :func:`control_law_into`, shared by the batch.
    x, ref, memory, u
        One row per member: states (N, 17), references (N, 15), memories (N, M), outputs (N, 4).
    """
    scratch = np.empty(SCRATCH_SIZE)
    clear_scratch(scratch)
    for i in range(x.shape[0]):
        control_law_into(kind, t, x[i], ref[i], nominal, params, memory[i], dt, u[i], scratch)


def run_controller(controller: Controller, t: float, state: np.ndarray, reference: np.ndarray, dt: float = 0.01,
                   memory: np.ndarray | None = None) -> np.ndarray:
    """Commanded inputs of a built controller for a batch: its compiled law, run from Python.

    Parameters
    ----------
    controller : Controller
        A built controller.
    t : float
        Time (s).
    state : ndarray, shape (N, 13) or (N, 17)
        States (rotor speeds default to 0).
    reference : ndarray, shape (N, 15) or (15,)
        Reference samples.
    dt : float
        Control period (s), used by laws with internal states.
    memory : ndarray, shape (N, memory_size), optional
        Internal states, updated in place; by default fresh ones (``initial_memory``) for this call.

    Returns
    -------
    ndarray, shape (N, 4)
        ``U`` (N, N·m).
    """
    state = np.atleast_2d(np.asarray(state, dtype=float))
    n = state.shape[0]
    full = np.zeros((n, STATE_SIZE))
    full[:, : state.shape[1]] = state
    ref = np.ascontiguousarray(np.broadcast_to(np.asarray(reference, dtype=float), (n, REFERENCE_SIZE)))
    if memory is None:
        memory = np.tile(controller.initial_memory(), (n, 1))
    u = np.zeros((n, 4))
    control_batch(controller.kind, float(t), full, ref, controller.nominal.to_vector(), controller.parameters,
                  memory, float(dt), u)
    return u
