"""``POST /api/compare``: fly one scenario with several controllers and compare them."""
from typing import Any

from fastapi import APIRouter, Depends, Response
from pydantic import BaseModel, ConfigDict, Field

from server.routers.deps import ERRORS, AppState, check_duration, get_state
from server.routers.mapping import json_response
from sim_core.compare import DEFAULT_CONTROLLERS, DEFAULT_MAX_POINTS, ComparisonResult, compare_controllers
from sim_core.scenario import Scenario

MAX_CONTROLLERS = 16


class CompareRequest(BaseModel):
    """A scenario and the controllers to fly it with; the scenario's controller gives the outer-loop
    settings (feed-forward switches, tilt and rate limits) they all share unless a controller's own
    settings name them (``sim_core.compare.shared_settings``)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    scenario: Scenario
    controllers: list[str | dict[str, Any]] = Field(
        default_factory=lambda: list(DEFAULT_CONTROLLERS), min_length=1, max_length=MAX_CONTROLLERS,
        description="Controller type names (default settings plus the shared outer-loop settings) or settings "
                    "objects ({'type': 'fuzzy', ..., 'label': 'my fuzzy'}; the fields they give win), in table order.")
    max_points: int = Field(DEFAULT_MAX_POINTS, ge=2, le=100_000,
                            description="Most rows per run's returned series (metrics use every step).")


def build_router() -> APIRouter:
    """The compare router."""
    router = APIRouter(prefix="/api", tags=["compare"], responses={k: ERRORS[k] for k in (401, 413, 422)})

    @router.post("/compare", response_model=ComparisonResult, summary="Compare controllers on one scenario")
    def compare(request: CompareRequest, state: AppState = Depends(get_state)) -> Response:
        """One batch, one member per controller: the same plant, reference, start and time grid.
        Answers a table row per controller and each run's metrics and thinned series."""
        check_duration(request.scenario.duration_s, state.settings, "scenario.duration_s")
        with state.run_slots:
            result = compare_controllers(request.scenario, request.controllers, max_points=request.max_points)
        return json_response(result)

    return router
