"""Dispatch of the compiled control laws by ``kind``.

The simulation loops call :func:`control_law_into` every control step. Each law lives in its own
module with the signature ``law(t, x, ref, nominal, params, memory, dt, u, scratch) -> clipped``
and writes the commanded ``U`` into ``u``; ``scratch`` is :data:`SCRATCH_SIZE` floats of working
space the loops allocate once per member (a law allocating its small vectors on every call cost
more than its arithmetic). :func:`control_law` is the same with a scratch of its own, for callers
outside the loops. To add a controller: give it a new ``KIND`` and one branch here.
(Dispatching by an integer keeps the loop cacheable on disk; numba cannot cache a loop that
takes the law as a function argument.)
"""
from __future__ import annotations

import numba
import numpy as np

from sim_core.compiled import allocation_free
from sim_core.controllers import cascaded_pd, open_loop
from sim_core.controllers import integral_lqr, lqr
from sim_core.controllers import fuzzy, geometric
from sim_core.controllers.common import SCRATCH_YAW_TRIG, YAW_TRIG_SIZE


#: Floats of working space a law may use (the largest need: geometric's 48), then the heading's
#: sines and cosines the position loop keeps (:func:`sim_core.controllers.common.yaw_trig`).
SCRATCH_SIZE = SCRATCH_YAW_TRIG + YAW_TRIG_SIZE


@allocation_free
def clear_scratch(scratch):
    """Mark a fresh scratch's kept values as absent (the cache of :func:`~sim_core.controllers.common.yaw_trig`)."""
    for i in range(SCRATCH_YAW_TRIG, SCRATCH_SIZE):
        scratch[i] = np.nan


@allocation_free
def control_law_into(kind, t, x, ref, nominal, params, memory, dt, u, scratch):
    """Run controller ``kind`` for one vehicle with working space ``scratch`` (≥ :data:`SCRATCH_SIZE`
    floats, contents ignored); returns 1 if it clipped its command."""
    if kind == open_loop.KIND:
        return open_loop.law(t, x, ref, nominal, params, memory, dt, u, scratch)
    elif kind == cascaded_pd.KIND:
        return cascaded_pd.law(t, x, ref, nominal, params, memory, dt, u, scratch)
    elif kind == lqr.KIND:
        return lqr.law(t, x, ref, nominal, params, memory, dt, u, scratch)
    elif kind == integral_lqr.KIND:
        return integral_lqr.law(t, x, ref, nominal, params, memory, dt, u, scratch)
    elif kind == fuzzy.KIND:
        return fuzzy.law(t, x, ref, nominal, params, memory, dt, u, scratch)
    elif kind == geometric.KIND:
        return geometric.law(t, x, ref, nominal, params, memory, dt, u, scratch)
    # Unknown kinds command nothing; build-time validation makes this unreachable.
    for i in range(4):
        u[i] = 0.0
    return 0


@numba.njit(cache=True, error_model="numpy")
def control_law(kind, t, x, ref, nominal, params, memory, dt, u):
    """Run controller ``kind`` for one vehicle; returns 1 if it clipped its command."""
    scratch = np.empty(SCRATCH_SIZE)
    clear_scratch(scratch)
    return control_law_into(kind, t, x, ref, nominal, params, memory, dt, u, scratch)


@numba.njit(cache=True, error_model="numpy")
def control_batch(kind, t, x, ref, nominal, params, memory, dt, u):
    """:func:`control_law` over a batch with shared kind, nominal vehicle and parameters."""
    scratch = np.empty(SCRATCH_SIZE)
    clear_scratch(scratch)
    for i in range(x.shape[0]):
        control_law_into(kind, t, x[i], ref[i], nominal, params, memory[i], dt, u[i], scratch)
