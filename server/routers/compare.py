"""``POST /api/compare``: fly one scenario with several controllers and compare them."""
import math
from typing import Any

from fastapi import APIRouter, Depends, Response
from pydantic import BaseModel, ConfigDict, Field

from server.routers.deps import ERRORS, AppState, check_memory, get_state, server_scenario
from server.routers.mapping import json_response
from sim_core.compare import (DEFAULT_CONTROLLERS, DEFAULT_MAX_POINTS, MAX_RECORDED_ROWS, ComparisonResult,
                              compare_controllers)
from sim_core.layout import REFERENCE_SIZE
from sim_core.scenario import Scenario
from sim_core.simulate import DELIVERED_COLUMNS, SERIES_COLUMNS, estimate_memory_bytes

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


ANSWER_BYTES_PER_VALUE = 160
"""Memory per value of the answer's series: the float and its list slot in the result, its copies by
``model_dump`` and ``json_safe``, and its text in the JSON body (measured about 130 bytes)."""


def compare_memory_bytes(scenario: Scenario, controllers: int, max_points: int) -> int:
    """Memory a comparison needs: its batch (one member per controller, as ``compare_controllers``
    records it) and its answer (every controller's thinned series, as Python objects and JSON text)."""
    record_every = max(1, math.ceil(scenario.steps / MAX_RECORDED_ROWS))
    rows = min(max_points, scenario.steps // record_every + 1)
    columns = len(SERIES_COLUMNS) + len(DELIVERED_COLUMNS) + REFERENCE_SIZE
    return (estimate_memory_bytes(scenario, controllers, record_every, 1)
            + controllers * rows * columns * ANSWER_BYTES_PER_VALUE)


def build_router() -> APIRouter:
    """The compare router."""
    router = APIRouter(prefix="/api", tags=["compare"], responses={k: ERRORS[k] for k in (401, 413, 422)})

    @router.post("/compare", response_model=ComparisonResult, summary="Compare controllers on one scenario")
    def compare(request: CompareRequest, state: AppState = Depends(get_state)) -> Response:
        """One batch, one member per controller: the same plant, reference, start and time grid.
        Answers a table row per controller and each run's metrics and thinned series."""
        scenario = server_scenario(request.scenario, state.settings, "scenario.duration_s")
        check_memory(compare_memory_bytes(scenario, len(request.controllers), request.max_points), state.settings,
                     "scenario.duration_s", f"comparing {len(request.controllers)} controllers",
                     "shorten duration_s, lower physics_rate_hz or max_points, or compare fewer controllers")
        with state.run_slots:
            result = compare_controllers(scenario, request.controllers, max_points=request.max_points)
        return json_response(result)

    return router
