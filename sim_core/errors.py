"""The one error type for physically impossible or malformed parameters."""
from __future__ import annotations


class ParameterError(ValueError):
    """A parameter is invalid.

    Parameters
    ----------
    field : str
        Dotted name of the offending field, e.g. ``"vehicle.mass_kg"``.
    reason : str
        What is wrong with it, in words a user can act on.
    """

    def __init__(self, field: str, reason: str) -> None:
        self.field = field
        self.reason = reason
        super().__init__(f"{field}: {reason}")


class SimulationDiverged(RuntimeError):
    """Raised only where a caller asked for strict runs; results normally carry the divergence."""
