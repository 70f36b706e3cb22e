"""The ``polynomial`` reference: a piecewise 7th-order polynomial, as a Crazyflie flies it.

``rows`` is the Crazyflie table (``Duration, x^0..x^7, y^0..y^7, z^0..z^7, yaw^0..yaw^7``, one row
per piece, ascending powers of the piece's local time); ``quadsat export-flight --format crazyflie``
writes one. Position, velocity and acceleration come from the polynomials and their derivatives,
yaw and yaw rate from the yaw polynomial. Before ``start_s`` the first point is held, after the
last piece the last point (at rest), like the high-level commander.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Annotated, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, PrivateAttr, field_validator

from sim_core.errors import ParameterError
from sim_core.trajectories.base import pack_reference

if TYPE_CHECKING:
    from sim_core.flight.piecewise import PiecewisePolynomial

COEFFICIENT_BOUND = 1e12
Coefficient = Annotated[float, Field(ge=-COEFFICIENT_BOUND, le=COEFFICIENT_BOUND)]
Row = Annotated[list[Coefficient], Field(min_length=33, max_length=33)]


class PolynomialReference(BaseModel):
    """Fly a piecewise 7th-order polynomial trajectory (the Crazyflie table's rows)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    type: Literal["polynomial"] = "polynomial"
    rows: list[Row] = Field(
        default_factory=lambda: [[2.0] + [0.0] * 16 + [1.0] + [0.0] * 15], min_length=1, max_length=2000,
        description="Pieces: duration (s), then 8 ascending coefficients each for x, y, z (m) and yaw (rad) in the piece's local time.")
    start_s: float = Field(0.0, ge=0, le=3600, description="Time the first piece starts (s).")
    _polynomial: PiecewisePolynomial | None = PrivateAttr(None)

    @field_validator("rows")
    @classmethod
    def _durations(cls, v):
        for i, row in enumerate(v):
            if not 0 < row[0] <= 3600:
                raise ParameterError((i, 0), f"the duration (first number) must be in (0, 3600] s, got {row[0]}")
        return v

    def polynomial(self) -> PiecewisePolynomial:
        """The rows as a :class:`~sim_core.flight.piecewise.PiecewisePolynomial` (built once)."""
        if self._polynomial is None:
            # lazy: the fitting module (~10 ms to import) serves only polynomial references; the
            # scenario schema imports this module for every run (quadsat simulate)
            from sim_core.flight.piecewise import PiecewisePolynomial

            self._polynomial = PiecewisePolynomial.from_rows(np.asarray(self.rows, dtype=float), self.start_s)
        return self._polynomial

    @property
    def end_s(self) -> float:
        """Time the last piece ends (s)."""
        return self.polynomial().end_s

    def sample(self, t: np.ndarray) -> np.ndarray:
        """Reference samples of the piecewise polynomial: position and yaw with their time derivatives.

        ``p``, ``v``, ``a`` are the x, y, z polynomial and its first two derivatives; yaw and yaw rate
        the fourth polynomial and its derivative; ``q_ref`` the pure yaw rotation. Outside the pieces
        the values are what :meth:`~sim_core.flight.piecewise.PiecewisePolynomial.evaluate` gives
        there. Absurd coefficients give ``inf``, which the run then reports as a divergence.

        Parameters
        ----------
        t : ndarray, shape (S,)
            Times, s (simulation time from the start of the run).

        Returns
        -------
        ndarray, shape (S, 15)
            Reference samples ``[p (m), v (m/s), a (m/s²), yaw (rad), yaw rate (rad/s), q_ref]`` in
            the inertial frame, ``q_ref`` scalar first, body -> inertial (see
            :mod:`sim_core.trajectories.base`).
        """
        t = np.asarray(t, dtype=float)
        poly = self.polynomial()
        with np.errstate(over="ignore", invalid="ignore"):  # absurd coefficients give inf, which a run reports
            p, v, a = (poly.evaluate(t, d) for d in range(3))
            return pack_reference(t, p[:, :3], v[:, :3], a[:, :3], yaw=p[:, 3], yaw_rate=v[:, 3])
