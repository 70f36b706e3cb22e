"""Open loop: constant rotor speeds."""
from __future__ import annotations

from typing import TYPE_CHECKING, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from sim_core.compiled import allocation_free
from sim_core.controllers.base import Controller
from sim_core.errors import ParameterError
from sim_core.mixer import inputs_from_speeds
from sim_core.vehicle import V_ARM, V_DRAG_COEFF, V_THRUST_COEFF, VehicleParameters

if TYPE_CHECKING:
    from sim_core.scenario import Scenario

KIND = 0


class OpenLoopSettings(BaseModel):
    """Fly with constant rotor speeds (rad/s); by default the nominal hover speed."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    type: Literal["open_loop"] = "open_loop"
    rotor_speeds_rad_s: tuple[float, float, float, float] | None = Field(
        None, description="Rotor speeds Ω1..Ω4 (rad/s); null: nominal hover speed on all four.")

    def build(self, nominal: VehicleParameters, scenario: Scenario | None = None) -> Controller:
        speeds = self.rotor_speeds_rad_s or (nominal.hover_rotor_speed_rad_s,) * 4
        for i, s in enumerate(speeds):
            if not np.isfinite(s) or s < 0:
                raise ParameterError(("rotor_speeds_rad_s", i), f"must be finite and non-negative, got {s}")
        c = Controller(KIND, nominal, np.array(speeds, dtype=float), info={"rotor_speeds_rad_s": list(speeds)})
        c.name = "open_loop"
        return c


@allocation_free
def law(t, x, ref, nominal, params, memory, dt, u, scratch):
    """U of the constant rotor speeds, mixed with the nominal coefficients (the mixer inverts it exactly)."""
    inputs_from_speeds(params[:4], nominal[V_THRUST_COEFF], nominal[V_DRAG_COEFF], nominal[V_ARM], u)
    return 0
