"""``POST /api/mapping``: map a satellite maneuver onto the quadrotor lab (dynamic similarity).

A formation request (``satellites`` given) answers :class:`~sim_core.satellite.formation.FormationMappingResult`
(one shared map for every member, each member's mapping, each pair's planned range and separation).
"""
import functools
import json
from typing import Any

from fastapi import APIRouter, Depends, Response

from server.routers.deps import ERRORS, AppState, get_state
from server.schemas import json_safe
from pydantic import ValidationError

from sim_core.errors import ParameterError
from sim_core.satellite.formation import FormationMappingResult, map_formation, member_requests, plan_formation
from sim_core.satellite.emulation import emulation_scenario
from sim_core.satellite.mapping import MappingResult, map_satellite
from sim_core.satellite.request import MappingRequest
from sim_core.satellite.vehicle_loop import scenario_acceleration_response

LOOP_CONTROLLER = "integral_lqr"
"""Controller whose acceleration lag the mapping's loop report uses (the CLI's default)."""


@functools.lru_cache(maxsize=32)
def _vehicle_response(vehicle_json: str, tilt_limit_deg: float) -> Any:
    """The quadrotor's acceleration response under :data:`LOOP_CONTROLLER` (cached: the page maps as one types)."""
    request = MappingRequest.model_validate({"vehicle": json.loads(vehicle_json),
                                             "lab": {"emulation_tilt_limit_deg": tilt_limit_deg}})
    return scenario_acceleration_response(emulation_scenario(request, controller=LOOP_CONTROLLER))


def json_response(result: Any) -> Response:
    """Strict JSON of a result model (non-finite numbers become null)."""
    data = result.model_dump() if hasattr(result, "model_dump") else result
    return Response(json.dumps(json_safe(data), allow_nan=False, separators=(",", ":")),
                    media_type="application/json")


def build_router() -> APIRouter:
    """The mapping router."""
    router = APIRouter(prefix="/api", tags=["mapping"], responses={k: ERRORS[k] for k in (401, 413, 422)})

    @router.post("/mapping", response_model=MappingResult | FormationMappingResult,
                 summary="Map a satellite maneuver (or a formation of satellites) onto the lab")
    def mapping(request: MappingRequest, state: AppState = Depends(get_state)) -> Response:
        """Length and time scales, the scaled lab trajectory and every limit it meets — or which limit
        fails and by how much (``feasible`` false, ``reasons``). ``plant`` is the quadrotor as flown
        (for an emulation of the request); ``loop`` the GNC's bandwidth in lab time and the
        stability bound with the integral LQR's acceleration lag on the quadrotor's model.

        A formation (``satellites``, optionally ``vehicles`` and ``plants``, one per satellite) answers
        its shared map (``length_scale``, ``time_scale``), ``members`` (each member's mapping as above,
        in the shared map), ``pairs`` (each pair's planned range and lab separation, the closest one
        and when) and ``reasons`` (each member's, prefixed ``satellites[i]:``, and the separation's)."""
        if request.is_formation:
            return json_response(_map_formation(request, state))
        try:
            lag = _vehicle_response(request.vehicle.model_dump_json(), request.lab.emulation_tilt_limit_deg)
        except (ValidationError, ParameterError):
            lag = None  # the mapping itself says what is wrong
        with state.mapping_slots or state.run_slots:  # its own queue: previews never wait behind runs
            result = map_satellite(request, vehicle=lag)
        return json_response(result)

    return router


def _map_formation(request: MappingRequest, state: AppState) -> FormationMappingResult:
    """The mapping of a formation request, each member's loop report with its own vehicle's lag.

    The formation is planned once (its members' twin tracks flown once) for the members' vehicle
    responses and the mapping."""
    plan = None
    try:
        plan = plan_formation(request)
        responses = [_vehicle_response(m.vehicle.model_dump_json(), m.lab.emulation_tilt_limit_deg)
                     for m in member_requests(request, plan)]
    except (ValidationError, ParameterError):
        responses = None  # the mapping itself says what is wrong (a plan that fails fails there again)
    with state.mapping_slots or state.run_slots:
        return map_formation(request, responses=responses, plan=plan)
