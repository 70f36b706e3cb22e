"""``POST /api/mapping``: map a satellite maneuver onto the quadrotor lab (dynamic similarity)."""
# No ``from __future__ import annotations``: FastAPI must see the body models defined inside build_router.
import json
import logging
from typing import Any

from fastapi import APIRouter, Depends, Response

from server.routers.deps import ERRORS, NOT_AVAILABLE, AppState, RequestError, get_state
from server.schemas import json_safe

log = logging.getLogger("quadsat.api")


def json_response(result: Any) -> Response:
    """Strict JSON of a result model (non-finite numbers become null)."""
    data = result.model_dump() if hasattr(result, "model_dump") else result
    return Response(json.dumps(json_safe(data), allow_nan=False, separators=(",", ":")),
                    media_type="application/json")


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
    def mapping(request: MappingRequest, state: AppState = Depends(get_state)) -> Response:
        """Length and time scales, the scaled lab trajectory and every limit it meets — or which limit
        fails and by how much (``feasible`` false, ``reasons``)."""
        with state.run_slots:
            result = map_satellite(request)
        return json_response(result)

    return router
