"""``POST /api/mapping``: map a satellite maneuver onto the quadrotor lab (dynamic similarity)."""
import json
from typing import Any

from fastapi import APIRouter, Depends, Response

from server.routers.deps import ERRORS, AppState, get_state
from server.schemas import json_safe
from sim_core.satellite.mapping import MappingResult, map_satellite
from sim_core.satellite.specification import MappingRequest


def json_response(result: Any) -> Response:
    """Strict JSON of a result model (non-finite numbers become null)."""
    data = result.model_dump() if hasattr(result, "model_dump") else result
    return Response(json.dumps(json_safe(data), allow_nan=False, separators=(",", ":")),
                    media_type="application/json")


def build_router() -> APIRouter:
    """The mapping router."""
    router = APIRouter(prefix="/api", tags=["mapping"], responses={k: ERRORS[k] for k in (401, 413, 422)})

    @router.post("/mapping", response_model=MappingResult, summary="Map a satellite maneuver onto the lab")
    def mapping(request: MappingRequest, state: AppState = Depends(get_state)) -> Response:
        """Length and time scales, the scaled lab trajectory and every limit it meets — or which limit
        fails and by how much (``feasible`` false, ``reasons``)."""
        with state.mapping_slots or state.run_slots:  # its own queue: previews never wait behind runs
            result = map_satellite(request)
        return json_response(result)

    return router
