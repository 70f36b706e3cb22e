"""What a controller tells the firmware generator: its C law, its constants block and its test memory.

A controller that can be exported as C declares a :class:`FirmwareAdapter` in its own module (e.g.
``sim_core.controllers.lqr.FIRMWARE``) and its registry entry carries it; the generator
(:mod:`sim_core.firmware.generator`) writes the header, test vectors and program of any adapter
without knowing which controller it is. The helpers here write C literals and the position-loop
block every position controller shares.

It lives with the controllers (it imports only :mod:`~sim_core.controllers.base` and
:mod:`~sim_core.controllers.common`) so that the controller modules can import it and the generator
can import the registry without a cycle.
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence

import numpy as np

from sim_core.controllers.base import Controller
from sim_core.controllers.common import (OUTER, OUTER_ACCELERATION_FF, OUTER_INTEGRAL_GAIN, OUTER_LOOP_SIZE,
                                         OUTER_POSITION_GAIN, OUTER_REFERENCE_TILT_FF, OUTER_TILT_MAX,
                                         OUTER_VELOCITY_FF, OUTER_VELOCITY_GAIN)

LawRunner = Callable[[Controller, np.ndarray, np.ndarray, np.ndarray], int]
"""``run(controller, state (17,), reference (15,), memory)``: the compiled law once, memory updated in place."""


@dataclasses.dataclass(frozen=True)
class FirmwareAdapter:
    """How one controller is written as C.

    Attributes
    ----------
    title : str
        One line for the header's first comment.
    laws : str
        C source of the law (:mod:`sim_core.firmware.templates`).
    constants : callable
        ``constants(controller) -> str``: the header's block of gains, limits and tables.
    test_memory : callable
        ``test_memory(controller, state (P, 13), reference (P, 15), scale (P,), rng, run) -> (P, M)``:
        the controller memory the test inputs start from (``scale`` is 5 for the points far off
        hover, 1 otherwise; ``run`` a :data:`LawRunner`).
    """

    title: str
    laws: str
    constants: Callable[[Controller], str]
    test_memory: Callable[..., np.ndarray] = dataclasses.field(default=lambda c, state, *args: np.zeros(
        (len(state), c.memory_size)))


def c_literal(value: float) -> str:
    """A C double literal that parses back to exactly ``value``.

    Parameters
    ----------
    value : float

    Returns
    -------
    str

    Raises
    ------
    ValueError
        A value that is not finite.
    """
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"cannot export a non-finite value {v!r}")
    text = repr(v)
    if "e" not in text and "." not in text:
        text += ".0"
    return text


def c_array(name: str, ctype: str, values: Sequence[float], per_line: int = 6, comment: str = "") -> str:
    """A C function returning a static constant array (C99 has no ``constexpr``).

    Parameters
    ----------
    name : str
        The function's name.
    ctype : str
        Element type.
    values : sequence of float
    per_line : int
        Values per source line.
    comment : str
        Comment above the function.

    Returns
    -------
    str
    """
    literals = [c_literal(v) for v in values]
    body = ",\n".join("        " + ", ".join(literals[i:i + per_line]) for i in range(0, len(literals), per_line))
    doc = f"/* {comment} */\n" if comment else ""
    return (f"{doc}static inline const {ctype} *{name}(void)\n{{\n"
            f"    static const {ctype} values[{len(literals)}] = {{\n{body}\n    }};\n    return values;\n}}\n")


def layout_defines(prefix: str, offsets: dict[str, int]) -> str:
    """``#define QS_<prefix>_<NAME> offset`` lines of a layout.

    Parameters
    ----------
    prefix : str
    offsets : dict of str to int

    Returns
    -------
    str
    """
    return "\n".join(f"#define QS_{prefix}_{k} {v}" for k, v in offsets.items())


def outer_constants(params: np.ndarray, start: int) -> str:
    """The position-loop block (:data:`sim_core.controllers.common.OUTER`) at ``params[start:]`` as C.

    Parameters
    ----------
    params : ndarray
        A controller's parameter vector.
    start : int
        Offset of its position-loop block.

    Returns
    -------
    str
    """
    block = params[start:start + OUTER_LOOP_SIZE]
    layout = {name.upper(): offset for name, offset in OUTER.offsets().items()}
    kp = block[OUTER_POSITION_GAIN:OUTER_POSITION_GAIN + 9]
    kv = block[OUTER_VELOCITY_GAIN:OUTER_VELOCITY_GAIN + 9]
    ki = block[OUTER_INTEGRAL_GAIN:OUTER_INTEGRAL_GAIN + 9]
    comment = (f"position loop block: Kp 3x3 (1/s^2) at {OUTER_POSITION_GAIN}, Kv 3x3 (1/s) at "
               f"{OUTER_VELOCITY_GAIN}, tilt limit {math.degrees(block[OUTER_TILT_MAX]):.4g} deg at "
               f"{OUTER_TILT_MAX}, velocity / acceleration feed-forward flags at {OUTER_VELOCITY_FF}, "
               f"{OUTER_ACCELERATION_FF}, Ki 3x3 (1/s^3) at {OUTER_INTEGRAL_GAIN}, reference-tilt flag at "
               f"{OUTER_REFERENCE_TILT_FF}.\n"
               f"   diag Kp = {np.diag(kp.reshape(3, 3)).round(6).tolist()}, diag Kv = {np.diag(kv.reshape(3, 3)).round(6).tolist()}, "
               f"diag Ki = {np.diag(ki.reshape(3, 3)).round(6).tolist()}")
    return "\n".join([
        "/* --- position loop (outer) ------------------------------------------------------------------ */",
        layout_defines("OUTER", layout),
        c_array("qs_outer_loop", "qs_real", block, 6, comment),
    ])
