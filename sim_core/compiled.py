"""How the simulation's functions are compiled: numba's options in one place.

Every compiled function is cached on disk and uses numpy's floating-point error model (a zero
divisor gives inf or NaN, which the divergence check reports, instead of raising inside the loop).

:func:`allocation_free` is for the functions of the control step (control laws, their shared
math, the mixer, the sensor model): they allocate nothing and keep no array, so they are compiled
without numba's reference counting. With it, every array a function receives or slices costs an
atomic increment and decrement; in the control laws, which slice their parameter vectors into
blocks, that was over half of the time of a control step (docs/DESIGN.md §16). Such a function
cannot allocate (numba refuses to compile ``np.empty`` in it) and must not return or store an array.
"""
from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar

import numba

F = TypeVar("F", bound=Callable[..., Any])

#: Options of every compiled function (``numba.njit(**COMPILED)``).
COMPILED = {"cache": True, "error_model": "numpy"}


def allocation_free(function: F | None = None, *, inline: str = "never") -> Any:
    """Compile ``function`` with :data:`COMPILED` and without reference counting.

    Parameters
    ----------
    function : callable, optional
        Used as ``@allocation_free`` or ``@allocation_free(inline="always")``.
    inline : {"never", "always"}
        numba's inlining at its own level (``"always"`` where LLVM would not inline, e.g. to
        let a lane loop vectorise).

    Returns
    -------
    numba dispatcher, or a decorator when ``function`` is omitted.
    """
    decorator = numba.njit(**COMPILED, inline=inline, _nrt=False)
    return decorator if function is None else decorator(function)
