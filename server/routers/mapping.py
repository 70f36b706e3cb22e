"""``POST /api/mapping``: map a satellite maneuver onto the quadrotor lab (dynamic similarity)."""
from __future__ import annotations

import logging
from typing import Any

from fastapi import APIRouter, Depends

from server.routers.deps import ERRORS, NOT_AVAILABLE, AppState, RequestError, get_state
from server.schemas import json_safe

log = logging.getLogger("quadsat.api")


def build_router() -> APIRouter:
    """The mapping router; if the satellite mapping is not installed, a route that answers 501."""
    router = APIRouter(prefix="/api", tags=["mapping"], responses={k: ERRORS[k] for k in (401, 413, 422)})
    try:
        from sim_core.satellite.mapping import MappingResult, map_satellite
        from sim_core.satellite.spec import MappingRequest
    except ImportError as exc:
        log.warning("satellite mapping unavailable: %s", exc)
        missing = str(exc)

        @router.post("/mapping", responses=NOT_AVAILABLE, summary="Map a satellite maneuver onto the lab")
        def mapping_unavailable(body: dict[str, Any]) -> None:
            raise RequestError(501, f"the satellite mapping is not installed in this server ({missing})")

        return router

    @router.post("/mapping", response_model=MappingResult, summary="Map a satellite maneuver onto the lab")
    def mapping(request: MappingRequest, state: AppState = Depends(get_state)) -> Any:
        """Length and time scales, the scaled trajectory and the limits it meets — or which limit fails
        and by how much."""
        with state.run_slots:
            result = map_satellite(request)
        return json_safe(result) if not hasattr(result, "model_dump") else result

    return router
