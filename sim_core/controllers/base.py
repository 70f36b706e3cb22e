"""The one controller interface.

A controller is built once from the *nominal* vehicle parameters, its settings and a small
:class:`DesignContext` (what the design needs to know of the flight: the reference's type and its
heading at t = 0), then called each control step with ``(t, state batch, reference batch)`` and
returns the commanded inputs ``U = (U1 N, U2 N·m, U3 N·m, U4 N·m)`` for the batch. The plant may
differ from the nominal vehicle: that is how parametric uncertainty is studied.

For speed the control law itself is a compiled function (``law(t, x, ref, nominal, params,
memory, dt, u, scratch) -> clipped``) dispatched by ``kind`` in :mod:`sim_core.controllers.kernel`, so the
simulation loop runs it without returning to Python. A :class:`Controller` only carries:

- ``kind``: the kernel id;
- ``parameters``: a flat float64 vector (gains, limits, lookup tables) the law reads;
- ``memory_size`` / ``initial_memory``: internal states (integrators) the law updates in place.

:func:`sim_core.controllers.kernel.run_controller` runs the same compiled law from Python, so the
Python path and the simulation loop can never disagree. (This module knows no law and no kernel:
every law module imports it.)
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from sim_core.compiled import allocation_free
from sim_core.errors import ParameterError
from sim_core.layout import Layout
from sim_core.mixer import hover_torque_authority
from sim_core.vehicle import VehicleParameters


@dataclasses.dataclass(frozen=True)
class DesignContext:
    """What a controller's design needs to know of the flight besides the nominal vehicle.

    Built by :attr:`sim_core.scenario.Scenario.design_context`; the default is a hover at heading 0.

    Attributes
    ----------
    reference_type : str
        The reference's ``type`` tag (``"hover"``, ``"attitude_step"``, …): an ``attitude_mode`` of
        ``"auto"`` flies attitude-only on ``"attitude_step"``.
    initial_yaw_rad : float
        The reference's heading at t = 0 (rad): the LQR family linearises about it.

    Raises
    ------
    ParameterError
        A heading that is not finite.
    """

    reference_type: str = "hover"
    initial_yaw_rad: float = 0.0

    def __post_init__(self) -> None:
        if not math.isfinite(self.initial_yaw_rad):
            raise ParameterError("reference", f"the heading at t = 0 is not finite ({self.initial_yaw_rad!r})")


DEFAULT_CONTEXT = DesignContext()
"""A hover at heading 0: the context of a design made without a scenario."""


class Controller:
    """A built controller (see module docstring).

    Parameters
    ----------
    kind : int
        Kernel id (``sim_core.controllers.kernel``).
    nominal : VehicleParameters
        The vehicle the design assumes.
    parameters : ndarray, shape (P,)
        Flat parameter vector for the compiled law.
    memory_size : int
        Number of internal states.
    info : dict, optional
        JSON-ready design facts (gains, eigenvalues, …) reported to users.
    name : str
        The controller's type tag.

    Raises
    ------
    ValueError
        Parameters that are not finite.
    """

    def __init__(self, kind: int, nominal: VehicleParameters, parameters: np.ndarray, memory_size: int = 0,
                 info: dict[str, Any] | None = None, name: str = "controller") -> None:
        self.kind = int(kind)
        self.name = name
        self.nominal = nominal
        self.parameters = np.ascontiguousarray(parameters, dtype=float)
        if not np.all(np.isfinite(self.parameters)):
            raise ValueError(f"{self.name}: controller parameters are not finite")
        self.memory_size = int(memory_size)
        self.info = info or {}

    def initial_memory(self) -> np.ndarray:
        """Internal state at t = 0.

        Returns
        -------
        ndarray, shape (memory_size,)
            Zeros unless a controller says otherwise.
        """
        return np.zeros(self.memory_size)

    def describe(self) -> dict[str, Any]:
        """JSON-ready summary.

        Returns
        -------
        dict
            ``{"type": name, **info}``: the type and the design facts.
        """
        return {"type": self.name, **self.info}


# Input limits block of every parameter vector: [U1min, U1max, U2max, U3max, U4max].
INPUT_LIMITS = Layout(("U1_min", 1), ("U1_max", 1), ("U2_max", 1), ("U3_max", 1), ("U4_max", 1))
INPUT_LIMITS_SIZE = INPUT_LIMITS.size
L_U1_MIN = INPUT_LIMITS.offset("U1_min")
L_U1_MAX = INPUT_LIMITS.offset("U1_max")
L_TORQUE_MAX = INPUT_LIMITS.offset("U2_max")   # U2max, U3max, U4max follow


def input_limits_info(limits: np.ndarray) -> dict[str, float]:
    """``{"U1_min", "U1_max", "U2_max", "U3_max", "U4_max"}`` (N, N·m) of an input limits block (JSON-ready).

    Parameters
    ----------
    limits : ndarray, shape (5,)
        :data:`INPUT_LIMITS` block.

    Returns
    -------
    dict of str to float
    """
    return {name: float(value) for name, value in INPUT_LIMITS.unpack(np.asarray(limits, dtype=float)).items()}


@allocation_free
def clip_inputs(u, limits):
    """Clip ``U1`` to ``[limits[0], limits[1]]`` and ``|U2..U4|`` to ``limits[2..4]``; 1 if anything was clipped.

    Parameters
    ----------
    u : ndarray, shape (4,)
        The command, clipped in place.
    limits : ndarray, shape (5,)
        :data:`INPUT_LIMITS` block.

    Returns
    -------
    int
        1 if anything was clipped.
    """
    clipped = 0
    if u[0] < limits[L_U1_MIN]:
        u[0] = limits[L_U1_MIN]
        clipped = 1
    elif u[0] > limits[L_U1_MAX]:
        u[0] = limits[L_U1_MAX]
        clipped = 1
    for i in range(1, 4):
        m = limits[L_TORQUE_MAX + i - 1]
        if u[i] > m:
            u[i] = m
            clipped = 1
        elif u[i] < -m:
            u[i] = -m
            clipped = 1
    return clipped


def default_input_limits(nominal: VehicleParameters) -> np.ndarray:
    """``[U1min, U1max, U2max, U3max, U4max]`` of a vehicle: the thrust range and the torque
    available around hover (:func:`sim_core.mixer.hover_torque_authority`), which is what the

    Parameters
    ----------
    nominal : VehicleParameters

    Returns
    -------
    ndarray, shape (5,)
        :data:`INPUT_LIMITS` block (N, N·m).
    """
    roll_pitch_max, yaw_max = hover_torque_authority(nominal)
    return INPUT_LIMITS.pack(U1_min=nominal.thrust_min_n, U1_max=nominal.thrust_max_n,
                             U2_max=roll_pitch_max, U3_max=roll_pitch_max, U4_max=yaw_max)
