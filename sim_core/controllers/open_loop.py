"""Open loop: constant rotor speeds."""
from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from sim_core.compiled import allocation_free
from sim_core.controllers.base import DEFAULT_CONTEXT, Controller, DesignContext
from sim_core.errors import ParameterError
from sim_core.mixer import inputs_from_speeds
from sim_core.vehicle import V_ARM, V_DRAG_COEFF, V_THRUST_COEFF, VehicleParameters

KIND = 0


class OpenLoopSettings(BaseModel):
    """Fly with constant rotor speeds (rad/s); by default the nominal hover speed."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    type: Literal["open_loop"] = "open_loop"
    rotor_speeds_rad_s: tuple[float, float, float, float] | None = Field(
        None, description="Rotor speeds Ω1..Ω4 (rad/s); null: nominal hover speed on all four.")

    def build(self, nominal: VehicleParameters, context: DesignContext = DEFAULT_CONTEXT) -> Controller:
        """The controller for ``nominal``.

        Parameters
        ----------
        nominal : VehicleParameters
            The vehicle whose hover speed is the default.
        context : DesignContext
            Unused (open loop needs nothing of the flight).

        Returns
        -------
        Controller

        Raises
        ------
        ParameterError
            A rotor speed that is negative or not finite.
        """
        speeds = self.rotor_speeds_rad_s or (nominal.hover_rotor_speed_rad_s,) * 4
        for i, s in enumerate(speeds):
            if not np.isfinite(s) or s < 0:
                raise ParameterError(("rotor_speeds_rad_s", i), f"must be finite and non-negative, got {s}")
        return Controller(KIND, nominal, np.array(speeds, dtype=float), info={"rotor_speeds_rad_s": list(speeds)},
                          name="open_loop")


@allocation_free
def law(t, x, ref, nominal, params, memory, dt, u, scratch):
    """U of the constant rotor speeds, mixed with the nominal coefficients (the mixer inverts it exactly).

    Parameters
    ----------
    t, x, ref, nominal, params, memory, dt, u, scratch
        The law signature (:func:`sim_core.controllers.kernel.control_law_into`): time (s), state
        (17,), reference sample (15,), nominal vehicle vector, this controller's parameter vector
        (the four rotor speeds, rad/s), its memory (none), control period (s), output ``U`` (4,), and the scratch
        (:data:`sim_core.controllers.common.SCRATCH`, unused).

    Returns
    -------
    int
        0: open loop clips nothing.
    """
    inputs_from_speeds(params[:4], nominal[V_THRUST_COEFF], nominal[V_DRAG_COEFF], nominal[V_ARM], u)
    return 0
