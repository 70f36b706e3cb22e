"""The one controller interface.

A controller is built once from the *nominal* vehicle parameters and its settings, then called
each control step with ``(t, state batch, reference batch)`` and returns the commanded inputs
``U = (U1 N, U2 N·m, U3 N·m, U4 N·m)`` for the batch. The plant may differ from the nominal
vehicle: that is how parametric uncertainty is studied.

For speed the control law itself is a compiled function (``law(t, x, ref, nominal, params,
memory, dt, u, scratch) -> clipped``) dispatched by ``kind`` in :mod:`sim_core.controllers.kernel`, so the
simulation loop runs it without returning to Python. A Python controller object only carries:

- ``kind``: the kernel id;
- ``parameters``: a flat float64 vector (gains, limits, lookup tables) the law reads;
- ``memory_size`` / ``initial_memory``: internal states (integrators) the law updates in place.

Calling the object runs the same compiled law, so the Python path and the simulation loop can
never disagree.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from sim_core.compiled import allocation_free
from sim_core.layout import Layout
from sim_core.mixer import hover_torque_authority
from sim_core.vehicle import VehicleParameters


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
    """

    name: str = "controller"

    def __init__(self, kind: int, nominal: VehicleParameters, parameters: np.ndarray, memory_size: int = 0,
                 info: dict[str, Any] | None = None) -> None:
        self.kind = int(kind)
        self.nominal = nominal
        self.parameters = np.ascontiguousarray(parameters, dtype=float)
        if not np.all(np.isfinite(self.parameters)):
            raise ValueError(f"{self.name}: controller parameters are not finite")
        self.memory_size = int(memory_size)
        self.info = info or {}
        self._memory: np.ndarray | None = None

    def initial_memory(self) -> np.ndarray:
        """Internal state at t = 0 (zeros unless a controller says otherwise)."""
        return np.zeros(self.memory_size)

    def reset(self) -> None:
        """Forget the internal state of the Python call path."""
        self._memory = None

    def __call__(self, t: float, state: np.ndarray, reference: np.ndarray, dt: float = 0.01,
                 memory: np.ndarray | None = None) -> np.ndarray:
        """Commanded inputs for a batch.

        Parameters
        ----------
        t : float
            Time (s).
        state : ndarray, shape (N, 13) or (N, 17)
        reference : ndarray, shape (N, 15) or (15,)
        dt : float
            Control period (s), used by laws with internal states.
        memory : ndarray, shape (N, memory_size), optional
            Internal states, updated in place; by default the object keeps its own.

        Returns
        -------
        ndarray, shape (N, 4)
        """
        # local: the kernel imports every controller module, and each of them imports this one
        from sim_core.controllers.kernel import control_batch

        state = np.atleast_2d(np.asarray(state, dtype=float))
        n = state.shape[0]
        full = np.zeros((n, 17))
        full[:, : state.shape[1]] = state
        ref = np.ascontiguousarray(np.broadcast_to(np.asarray(reference, dtype=float), (n, 15)))
        if memory is None:
            if self._memory is None or self._memory.shape[0] != n:
                self._memory = np.tile(self.initial_memory(), (n, 1))
            memory = self._memory
        u = np.zeros((n, 4))
        control_batch(self.kind, float(t), full, ref, self.nominal.to_vector(), self.parameters, memory, float(dt), u)
        return u

    def describe(self) -> dict[str, Any]:
        """JSON-ready summary: name, kind and design facts."""
        return {"type": self.name, **self.info}


# Input limits block of every parameter vector: [U1min, U1max, U2max, U3max, U4max].
INPUT_LIMITS = Layout(("U1_min", 1), ("U1_max", 1), ("U2_max", 1), ("U3_max", 1), ("U4_max", 1))
INPUT_LIMITS_SIZE = INPUT_LIMITS.size
L_U1_MIN = INPUT_LIMITS.offset("U1_min")
L_U1_MAX = INPUT_LIMITS.offset("U1_max")
L_TORQUE_MAX = INPUT_LIMITS.offset("U2_max")   # U2max, U3max, U4max follow


def input_limits_info(limits: np.ndarray) -> dict[str, float]:
    """``{"U1_min", "U1_max", "U2_max", "U3_max", "U4_max"}`` (N, N·m) of an input limits block (JSON-ready)."""
    return {name: float(value) for name, value in INPUT_LIMITS.unpack(np.asarray(limits, dtype=float)).items()}


@allocation_free
def clip_inputs(u, limits):
    """Clip ``U1`` to ``[limits[0], limits[1]]`` and ``|U2..U4|`` to ``limits[2..4]``; 1 if anything was clipped."""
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
    thrust-priority mixer can always deliver without giving up thrust."""
    roll_pitch_max, yaw_max = hover_torque_authority(nominal)
    return INPUT_LIMITS.pack(U1_min=nominal.thrust_min_n, U1_max=nominal.thrust_max_n,
                             U2_max=roll_pitch_max, U3_max=roll_pitch_max, U4_max=yaw_max)
