"""``POST /api/controllers/design``: design a scenario's controller without flying it."""
from __future__ import annotations

from fastapi import APIRouter, Depends

from server.routers.deps import ERRORS, AppState, get_state
from server.schemas import ControllerDesign, json_safe
from sim_core.scenario import Scenario
from sim_core.simulate import build_controller

router = APIRouter(prefix="/api/controllers", tags=["controllers"],
                   responses={k: ERRORS[k] for k in (401, 413, 422)})


@router.post("/design", response_model=ControllerDesign, summary="Gains, closed-loop eigenvalues, controllability")
def design(scenario: Scenario, state: AppState = Depends(get_state)) -> ControllerDesign:
    """The controller of ``scenario`` built for its nominal vehicle: ``describe()`` of the design
    (for LQR: gains, closed-loop eigenvalues, controllability rank, Bryson weights)."""
    with state.run_slots:  # designs call compiled code and python-control: one at a time, like runs
        described = build_controller(scenario).describe()
    return ControllerDesign.model_validate(json_safe(described))
