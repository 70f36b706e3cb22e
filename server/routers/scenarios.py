"""``POST /api/scenarios/validate``: check a scenario exactly as ``POST /api/runs`` would, without flying it.

The page sends its form here (debounced, as it does for the mapping preview) and shows the server's
own words next to each field, so it needs no copy of the server's validators. A valid scenario comes
back completed: every default filled in and, for a satellite emulation, what follows from the
mapping (:func:`sim_core.satellite.emulation.emulation_scenario`): the lab flight duration
λ_T × the maneuver's duration when ``duration_s`` is not given, the start on the scaled trajectory
when ``initial_state`` is not given, and the controller's tilt limit from the lab.
"""
from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Depends, Query
from pydantic import BaseModel, Field, ValidationError

from server.routers.deps import ERRORS, AppState, RequestError, check_duration, get_state, server_scenario
from server.validation import error_list
from sim_core.satellite.emulation import emulation_scenario
from sim_core.satellite.request import MappingRequest
from sim_core.scenario import Scenario
from sim_core.uncertainty import BatchSpec, expand

router = APIRouter(prefix="/api/scenarios", tags=["scenarios"], responses={k: ERRORS[k] for k in (401, 413, 422)})

MAX_MEMBERS_PER_PAGE = 1000

# Top-level fields an emulation derives from the satellite, the lab and the quadrotor.
_EMULATION_OWN = ("vehicle", "controller", "reference")


class ValidatedScenario(BaseModel):
    """A scenario the server accepts, completed."""

    scenario: dict[str, Any] = Field(..., description="The scenario as POST /api/runs would fly it.")


def complete_scenario(scenario: Scenario) -> Scenario:
    """The scenario as it is flown: a satellite emulation gets what follows from its mapping.

    Parameters
    ----------
    scenario : Scenario
        A validated scenario; which top-level fields the sender gave is read from
        ``scenario.model_fields_set``.

    Returns
    -------
    Scenario
        ``scenario`` itself unless its reference is a satellite; then the emulation scenario of its
        satellite, lab and vehicle flown by its controller, with every top-level field the sender
        gave kept (``duration_s`` and ``initial_state`` only replace the derived ones when given).

    Raises
    ------
    pydantic.ValidationError, ParameterError
        When the completed scenario is invalid (e.g. a lab flight longer than the limit).
    """
    reference = scenario.reference
    if getattr(reference, "type", None) != "satellite":
        return scenario
    request = MappingRequest(satellite=reference.satellite, lab=reference.lab, vehicle=scenario.vehicle,
                             satellite_controller=reference.satellite_controller)
    given = {name: getattr(scenario, name) for name in scenario.model_fields_set if name not in _EMULATION_OWN}
    completed = emulation_scenario(request, controller=scenario.controller, **given)
    # The satellite's perturbation (how the flown satellite differs from its GNC's design) is not part of
    # a mapping request; carry it over.
    return completed.model_copy(update={"reference": completed.reference.model_copy(
        update={"perturbation": reference.perturbation})})


@router.post("/validate", response_model=ValidatedScenario,
             summary="Check a scenario as POST /api/runs would and answer it completed")
def validate_scenario(scenario: Scenario, state: AppState = Depends(get_state)) -> ValidatedScenario:
    """422 with one ``{field, message}`` per problem (the same list ``POST /api/runs`` answers),
    or 200 with the completed scenario. Nothing is simulated or stored."""
    submitted = scenario.model_dump(mode="json")
    scenario = server_scenario(scenario, state.settings, "duration_s")
    try:
        completed = complete_scenario(scenario)
    except ValidationError as exc:
        raise RequestError(422, "invalid request", error_list(exc, submitted)) from exc
    check_duration(completed.duration_s, state.settings, "duration_s")
    return ValidatedScenario(scenario=completed.model_dump(mode="json"))


class MemberPlant(BaseModel):
    """One batch member's drawn plant (scale factors of the flown plant over the nominal one)."""

    index: int
    plant: dict[str, Any]
    scenario: dict[str, Any] | None = Field(None, description="The member's whole scenario (with ?scenarios=true).")


class MemberPlantPage(BaseModel):
    total: int = Field(..., description="Members the spec has.")
    offset: int
    members: list[MemberPlant]


@router.post("/expand", response_model=MemberPlantPage,
             summary="The plants a batch spec draws for its members (what each member flew)")
def expand_members(spec: BatchSpec, offset: int = Query(0, ge=0, le=10**6),
                   limit: int = Query(MAX_MEMBERS_PER_PAGE, ge=1, le=MAX_MEMBERS_PER_PAGE),
                   scenarios: bool = Query(False, description="Include each member's whole scenario "
                                                              "(to fly one again, e.g. in the live view).")
                   ) -> MemberPlantPage:
    """Members ``offset`` … ``offset + limit − 1`` of the batch ``POST /api/batches`` runs for this
    spec (the draws are deterministic per member), each with its plant. Nothing is simulated."""
    stop = min(spec.size, offset + limit)
    members = expand(spec, offset, stop) if offset < stop else []
    return MemberPlantPage(total=spec.size, offset=offset, members=[
        MemberPlant(index=offset + i, plant=m.plant.model_dump(mode="json"),
                    scenario=m.model_dump(mode="json") if scenarios else None)
        for i, m in enumerate(members)])
