"""Template of a controller: copy this module to add one (as RotorPy's ``controller_template.py``).

A controller is **one module and one registry entry**. This module is complete and works (it
hovers: thrust for the weight, attitude held level by a PD on the attitude error), but it is not
registered. To add a controller:

1. Copy this file to ``sim_core/controllers/<name>.py`` and rename ``TemplateSettings``; give the
   settings' ``type`` tag the controller's name and ``KIND`` an integer no entry uses.
2. Write the design (Python, once per flight: :meth:`TemplateSettings.build`) and the law
   (compiled, every control step: :func:`law`). They meet in one flat parameter vector whose
   pieces a :class:`~sim_core.layout.Layout` names (:data:`PARAMETERS`); the law's working space is
   laid out too (:data:`SCRATCH`, checked against the space there is at import).
3. Add one ``ControllerEntry`` to ``_ENTRIES`` in :mod:`sim_core.controllers.registry` with
   ``KIND``, ``law``, a label, its :class:`~sim_core.controllers.registry.Capabilities`, and
   ``search_space=SEARCH_SPACE`` (what ``quadsat tune`` may vary), ``firmware=FIRMWARE`` if it can
   be written as C (a :class:`~sim_core.controllers.firmware_adapter.FirmwareAdapter`). Nothing else changes:
   the scenario schema, the kernel's dispatch, compare, tuning, the firmware generator, the API's
   presets and the page read the registry.

``tests/test_controller_registry.py`` then checks the entry (kind, law, capabilities) and
``tests/test_docstrings.py`` its docstrings.
"""
from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from sim_core.compiled import allocation_free
from sim_core.controllers.base import (DEFAULT_CONTEXT, INPUT_LIMITS_SIZE, Controller, DesignContext, clip_inputs,
                                       default_input_limits)
from sim_core.controllers.common import attitude_error, law_scratch
from sim_core.layout import X_BODY_RATE, X_QUATERNION, Layout
from sim_core.tuning.space import gain
from sim_core.vehicle import GRAVITY_M_S2, V_INERTIA, V_MASS, VehicleParameters

# The kernel id: unique among the registry's entries (the registry refuses a duplicate).
KIND = 99

# --- parameter layout: what the design hands the law ------------------------------------------------
PARAMETERS = Layout(("attitude_kp", 1),          # 1/s², per rad of 2·q_e
                    ("rate_kd", 1),              # 1/s
                    ("limits", INPUT_LIMITS_SIZE))
P_ATTITUDE_KP = PARAMETERS.offset("attitude_kp")
P_RATE_KD = PARAMETERS.offset("rate_kd")
P_LIMITS = PARAMETERS.offset("limits")

# --- the law's working space (sim_core.controllers.common.SCRATCH's first floats) -------------------
SCRATCH = law_scratch("template", ("q_level", 4), ("attitude_error", 3))
S_Q_LEVEL = SCRATCH.offset("q_level")
S_ATTITUDE_ERROR = SCRATCH.offset("attitude_error")

# --- what tuning may vary (sim_core.tuning.space's building blocks) ----------------------------------
SEARCH_SPACE = (gain("attitude_kp", "attitude_kp_1_s2", (), "1/s²", "attitude stiffness"),
                gain("rate_kd", "rate_kd_1_s", (), "1/s", "body-rate damping"))


class TemplateSettings(BaseModel):
    """Settings of the template controller (pydantic: validated at the edge, each field documented)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    type: Literal["template"] = "template"
    attitude_kp_1_s2: float = Field(100.0, gt=0, le=1e4, description="Attitude stiffness (1/s², per rad of 2·q_e).")
    rate_kd_1_s: float = Field(20.0, gt=0, le=1e3, description="Body-rate damping (1/s).")

    def build(self, nominal: VehicleParameters, context: DesignContext = DEFAULT_CONTEXT) -> Controller:
        """The controller for ``nominal``: its parameter vector and the design facts users see.

        Parameters
        ----------
        nominal : VehicleParameters
            The vehicle the design assumes (the plant flown may differ).
        context : DesignContext
            What the design may need of the flight (reference type, heading at t = 0); unused here.

        Returns
        -------
        Controller
        """
        params = PARAMETERS.pack(attitude_kp=self.attitude_kp_1_s2, rate_kd=self.rate_kd_1_s,
                                 limits=default_input_limits(nominal))
        return Controller(KIND, nominal, params, info={"settings": self.model_dump(mode="json")}, name="template")


@allocation_free
def law(t, x, ref, nominal, params, memory, dt, u, scratch):
    """Thrust for the weight, level attitude by PD; writes ``u`` and returns 1 if it was clipped.

    Compiled without reference counting (:func:`sim_core.compiled.allocation_free`): no allocation,
    scalars and slices of the vectors it is given only. ``x`` state (17,), ``ref`` reference sample
    (15,), ``nominal`` vehicle vector, ``params`` :data:`PARAMETERS`, ``memory`` internal states
    (none here), ``dt`` control period (s), ``u`` output ``U`` (4,), ``scratch``
    :data:`sim_core.controllers.common.SCRATCH` (this law's :data:`SCRATCH` first).

    Parameters
    ----------
    t, x, ref, nominal, params, memory, dt, u, scratch
        The law signature (:func:`sim_core.controllers.kernel.control_law_into`): time (s), state
        (17,), reference sample (15,), nominal vehicle vector, this controller's parameter vector
        (:data:`PARAMETERS`), its memory (none), control period (s), output ``U`` (4,), and the scratch
        (:data:`sim_core.controllers.common.SCRATCH`, this law's :data:`SCRATCH` first).

    Returns
    -------
    int
        1 if the command was clipped (or the tilt limited), else 0.
    """
    q_level = scratch[S_Q_LEVEL:S_Q_LEVEL + 4]
    q_level[0] = 1.0
    for i in range(1, 4):
        q_level[i] = 0.0
    e = scratch[S_ATTITUDE_ERROR:S_ATTITUDE_ERROR + 3]
    attitude_error(x[X_QUATERNION:X_QUATERNION + 4], q_level, e)
    u[0] = nominal[V_MASS] * GRAVITY_M_S2
    for i in range(3):
        inertia = nominal[V_INERTIA + 4 * i]
        u[1 + i] = inertia * (-params[P_ATTITUDE_KP] * 2.0 * e[i] - params[P_RATE_KD] * x[X_BODY_RATE + i])
    return clip_inputs(u, params[P_LIMITS:P_LIMITS + INPUT_LIMITS_SIZE])
