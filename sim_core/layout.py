"""Named layouts of the flat float64 vectors the compiled (numba) kernels read.

The kernels take plain vectors (state, reference sample, vehicle, disturbances, controller
parameters) because numba handles them fastest. A :class:`Layout` names the pieces of such a
vector once, from ``(name, size)`` pairs in order, and gives their offsets; the modules turn the
offsets into module-level integer constants (``X_QUATERNION = STATE.offset("quaternion")``),
which numba folds into the compiled code as literals, so a named index costs nothing at run time.
:meth:`Layout.pack` and :meth:`Layout.unpack` build and read vectors by name on the Python side.

Booleans are stored as ``1.0`` / ``0.0`` (:meth:`Layout.pack` converts them) and read in the
kernels with :func:`is_set`.

The layouts every kernel shares are here:

- :data:`STATE`: ``x = [p(3), v(3), q(4), ω(3), Ω(4)]`` (inertial position and velocity, attitude
  body -> inertial scalar first, body rates, rotor speeds);
- :data:`REFERENCE`: one reference sample ``[p(3), v(3), a(3), yaw, yaw_rate, q_ref(4)]``;
- :data:`DISTURBANCES`: the disturbances of one batch member (read by the simulation loop).

This module imports nothing from ``sim_core``, so any module can use it without an import cycle.
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numba
import numpy as np


class Layout:
    """Offsets of consecutive named fields in a flat vector.

    Parameters
    ----------
    *fields : tuple of (str, int)
        ``(name, size)`` in order; sizes are positive.

    Raises
    ------
    ValueError
        On a repeated name or a size below 1.

    Examples
    --------
    >>> lay = Layout(("gain", 3), ("limit", 1))
    >>> lay.offset("limit"), lay.size
    (3, 4)
    >>> lay.unpack(lay.pack(gain=(1.0, 2.0, 3.0), limit=True))["limit"]
    1.0
    """

    def __init__(self, *fields: tuple[str, int]) -> None:
        self._offsets: dict[str, int] = {}
        self._sizes: dict[str, int] = {}
        offset = 0
        for name, size in fields:
            if name in self._offsets:
                raise ValueError(f"layout field {name!r} appears twice")
            if int(size) != size or size < 1:
                raise ValueError(f"layout field {name!r}: size must be a positive integer, got {size!r}")
            self._offsets[name] = offset
            self._sizes[name] = int(size)
            offset += int(size)
        self.size = offset

    @property
    def names(self) -> tuple[str, ...]:
        """Field names in order."""
        return tuple(self._offsets)

    def offset(self, name: str) -> int:
        """Index of the first element of field ``name`` in the flat vector.

        Parameters
        ----------
        name : str
            A field of the layout.

        Returns
        -------
        int
            The offset, the sum of the sizes of the fields before it.

        Raises
        ------
        KeyError
            If the layout has no such field.
        """
        return self._offsets[name]

    def field_size(self, name: str) -> int:
        """Number of elements of field ``name``.

        Parameters
        ----------
        name : str
            A field of the layout.

        Returns
        -------
        int
            Its size (at least 1).

        Raises
        ------
        KeyError
            If the layout has no such field.
        """
        return self._sizes[name]

    def slice(self, name: str) -> slice:
        """``slice`` of field ``name`` (for Python-side indexing, ``vector[..., lay.slice(name)]``).

        Parameters
        ----------
        name : str
            A field of the layout.

        Returns
        -------
        slice
            ``slice(offset, offset + size)``.

        Raises
        ------
        KeyError
            If the layout has no such field.
        """
        start = self._offsets[name]
        return slice(start, start + self._sizes[name])

    def offsets(self) -> dict[str, int]:
        """``{name: offset}`` in order (e.g. for ``#define`` lines of a C header)."""
        return dict(self._offsets)

    def pack(self, values: Mapping[str, Any] | None = None, **kwargs: Any) -> np.ndarray:
        """A vector with the named fields filled in (missing fields are zero; booleans become 1.0 / 0.0).

        Parameters
        ----------
        values : mapping of str to scalar or array_like, optional
            ``{field: value}``; a value is flattened and must hold the field's size of numbers.
        **kwargs
            More ``field=value`` pairs; they win over ``values`` on a repeated name.

        Returns
        -------
        ndarray, shape (size,)
            The float64 vector.

        Raises
        ------
        KeyError
            On a name the layout does not have.
        ValueError
            On a value whose size differs from its field's.
        """
        out = np.zeros(self.size)
        for name, value in {**(values or {}), **kwargs}.items():
            if name not in self._offsets:
                raise KeyError(f"layout has no field {name!r}; fields: {list(self._offsets)}")
            start, size = self._offsets[name], self._sizes[name]
            if size == 1 and isinstance(value, (float, int)):  # bool is an int: 1.0 / 0.0
                out[start] = value
                continue
            flat = np.asarray(value, dtype=float).ravel()
            if flat.size != size:
                raise ValueError(f"layout field {name!r} holds {size} values, got {flat.size}")
            out[start:start + size] = flat
        return out

    def pack_rows(self, rows: int, values: Mapping[str, Any]) -> np.ndarray:
        """``rows`` vectors at once, one per row.

        Each named field's value has a leading axis of ``rows`` (a scalar field may also be a sequence
        of ``rows`` numbers); missing fields are zero.

        Parameters
        ----------
        rows : int
            Number of vectors (the batch size).
        values : mapping of str to array_like
            ``{field: value}`` with ``value`` reshapeable to ``(rows, field size)``.

        Returns
        -------
        ndarray, shape (rows, size)
            The float64 vectors.

        Raises
        ------
        KeyError
            On a name the layout does not have.
        ValueError
            On a value whose shape is not ``rows`` times its field's size.
        """
        out = np.zeros((rows, self.size))
        for name, value in values.items():
            if name not in self._offsets:
                raise KeyError(f"layout has no field {name!r}; fields: {list(self._offsets)}")
            start, size = self._offsets[name], self._sizes[name]
            block = np.asarray(value, dtype=float).reshape(rows, -1)
            if block.shape[1] != size:
                raise ValueError(f"layout field {name!r} holds {size} values per row, got {block.shape[1]}")
            out[:, start:start + size] = block
        return out

    def unpack(self, vector: np.ndarray) -> dict[str, float | np.ndarray]:
        """``{name: value}`` of a vector, the inverse of :meth:`pack`.

        Parameters
        ----------
        vector : ndarray, shape (..., n) with n >= size
            One vector (or rows of vectors); values past the layout's size are ignored.

        Returns
        -------
        dict of str to float or ndarray
            Python floats for size-1 fields of a single vector, copies of the slices otherwise
            (shape ``(..., field size)``).

        Raises
        ------
        ValueError
            If the vector is shorter than the layout.
        """
        vector = np.asarray(vector, dtype=float)
        if vector.shape[-1] < self.size:
            raise ValueError(f"vector has {vector.shape[-1]} values, the layout needs {self.size}")
        out: dict[str, float | np.ndarray] = {}
        for name in self._offsets:
            part = vector[..., self.slice(name)]
            out[name] = float(part[0]) if self._sizes[name] == 1 and part.ndim == 1 else part.copy()
        return out


@numba.njit(cache=True, error_model="numpy")
def is_set(value):
    """Whether a boolean stored as a float (``1.0`` true, ``0.0`` false) is true (compiled).

    Parameters
    ----------
    value : float
        The stored flag.

    Returns
    -------
    bool
        ``value > 0.5``.
    """
    return value > 0.5


STATE = Layout(("position", 3), ("velocity", 3), ("quaternion", 4), ("body_rate", 3), ("rotor_speed", 4))
X_POSITION = STATE.offset("position")
X_VELOCITY = STATE.offset("velocity")
X_QUATERNION = STATE.offset("quaternion")
X_BODY_RATE = STATE.offset("body_rate")
X_ROTOR_SPEED = STATE.offset("rotor_speed")
RIGID_BODY_STATE_SIZE = X_ROTOR_SPEED      # 13: without the rotor speeds
STATE_SIZE = STATE.size                    # 17

REFERENCE = Layout(("position", 3), ("velocity", 3), ("acceleration", 3), ("yaw", 1), ("yaw_rate", 1),
                   ("quaternion", 4))
R_POSITION = REFERENCE.offset("position")
R_VELOCITY = REFERENCE.offset("velocity")
R_ACCELERATION = REFERENCE.offset("acceleration")
R_YAW = REFERENCE.offset("yaw")
R_YAW_RATE = REFERENCE.offset("yaw_rate")
R_QUATERNION = REFERENCE.offset("quaternion")
REFERENCE_SIZE = REFERENCE.size            # 15

# Disturbance vector layout (per member).
DISTURBANCES = Layout(
    ("force", 3),             # constant external force, inertial (N)
    ("torque", 3),            # constant external torque, body (N·m)
    ("wind", 3),              # constant wind velocity, inertial (m/s)
    ("gust_std", 1),          # gust velocity standard deviation per axis (m/s)
    ("gust_time", 1),         # gust correlation time (s), first-order Gauss-Markov
    ("noise_position", 1),    # sensor noise standard deviations: position (m)
    ("noise_velocity", 1),    # velocity (m/s)
    ("noise_attitude", 1),    # attitude, small-angle (rad)
    ("noise_rate", 1),        # body rates (rad/s)
)
D_FORCE = DISTURBANCES.offset("force")
D_TORQUE = DISTURBANCES.offset("torque")
D_WIND = DISTURBANCES.offset("wind")
D_GUST_STD = DISTURBANCES.offset("gust_std")
D_GUST_TIME = DISTURBANCES.offset("gust_time")
D_NOISE_POSITION = DISTURBANCES.offset("noise_position")
D_NOISE_VELOCITY = DISTURBANCES.offset("noise_velocity")
D_NOISE_ATTITUDE = DISTURBANCES.offset("noise_attitude")
D_NOISE_RATE = DISTURBANCES.offset("noise_rate")
DISTURBANCE_SIZE = DISTURBANCES.size
