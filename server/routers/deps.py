"""What the routers share: the application state, the token check and the error types."""
from __future__ import annotations

import dataclasses
import math
import secrets
from typing import Any

from fastapi import Depends, HTTPException, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from server.executor import BatchManager, RunSlots
from server.schemas import ErrorResponse
from server.settings import Settings
from server.storage import Storage
from sim_core.scenario import Scenario

_bearer = HTTPBearer(auto_error=False, description="The server's API token (QUADSAT_API_TOKEN).")

# Documented error answers, reused by every route.
ERRORS: dict[int | str, dict[str, Any]] = {
    401: {"model": ErrorResponse, "description": "Missing or wrong API token."},
    413: {"model": ErrorResponse, "description": "Request body too large."},
    422: {"model": ErrorResponse, "description": "Invalid request: each error names the field and the reason."},
}
NOT_FOUND = {404: {"model": ErrorResponse, "description": "Unknown id."}}
QUEUE_FULL = {429: {"model": ErrorResponse, "description": "Too many jobs queued; retry later."}}


@dataclasses.dataclass
class AppState:
    """Everything a request may need, created by the app's lifespan."""

    settings: Settings
    storage: Storage
    batches: BatchManager
    run_slots: RunSlots
    live_view: Any = None
    mapping_slots: RunSlots | None = None
    """Mapping previews wait here, not behind single runs (a preview takes milliseconds, a run seconds)."""


class RequestError(Exception):
    """A request the server refuses, with per-field reasons (rendered as :class:`ErrorResponse`)."""

    def __init__(self, status_code: int, detail: str, errors: list[dict[str, str]] | None = None,
                 headers: dict[str, str] | None = None) -> None:
        super().__init__(detail)
        self.status_code = status_code
        self.detail = detail
        self.errors = errors or []
        self.headers = headers


def invalid(field: str, message: str) -> RequestError:
    """A 422 naming one field."""
    return RequestError(422, "invalid request", [{"field": field, "message": message}])


def not_found(kind: str, item_id: str) -> HTTPException:
    return HTTPException(404, f"no {kind} with id {item_id!r}")


async def get_state(request: Request) -> AppState:
    """The application state (async: a dependency that blocks nothing needs no worker thread)."""
    return request.app.state.quadsat


async def require_token(request: Request,
                  credentials: HTTPAuthorizationCredentials | None = Depends(_bearer)) -> None:
    """When a token is configured, require ``Authorization: Bearer <token>``."""
    token = request.app.state.quadsat.settings.token
    if token is None:
        return
    given = credentials.credentials if credentials is not None else ""
    if not secrets.compare_digest(given.encode(), token.encode()):
        raise HTTPException(401, "missing or wrong API token (send 'Authorization: Bearer <token>')",
                            headers={"WWW-Authenticate": "Bearer"})


async def known_query_only(request: Request) -> None:
    """422 naming each query parameter the route does not take (a typo such as ``?limt=5`` would
    otherwise be ignored without a word)."""
    route = request.scope.get("route")
    dependant = getattr(route, "dependant", None)
    if dependant is None or not request.query_params:
        return
    known = {param.alias for param in dependant.query_params}
    unknown = sorted(set(request.query_params) - known)
    if unknown:
        takes = f"this route takes {', '.join(sorted(known))}" if known else "this route takes no query parameters"
        raise RequestError(422, "invalid request", [{"field": f"query.{name}", "message": f"unknown query parameter; {takes}"}
                                                    for name in unknown])


def check_duration(duration_s: float, settings: Settings, field: str) -> None:
    """422 when a scenario asks for more simulated time than the server allows."""
    if not math.isfinite(duration_s) or duration_s > settings.max_duration_s:
        raise invalid(field, f"{duration_s:g} s exceeds this server's limit of {settings.max_duration_s:g} s "
                             "(QUADSAT_MAX_DURATION_S)")


def check_memory(needed_bytes: float, settings: Settings, field: str, what: str = "this run",
                 remedy: str = "shorten duration_s or lower physics_rate_hz") -> None:
    """422 naming ``field`` when ``what`` would need more memory than ``QUADSAT_MAX_MEMORY_MB``."""
    needed_mb = needed_bytes / 2**20
    if needed_mb > settings.max_memory_mb:
        raise invalid(field, f"{what} would need about {needed_mb:,.0f} MiB, over this server's limit of "
                             f"{settings.max_memory_mb:,.0f} MiB (QUADSAT_MAX_MEMORY_MB); {remedy}")


def default_duration_s(settings: Settings) -> float:
    """The ``duration_s`` this server flies when a scenario gives none: the schema's default, or the
    server's limit where that is lower (the OpenAPI document publishes the same)."""
    return min(float(Scenario.model_fields["duration_s"].default), settings.max_duration_s)


def server_scenario(scenario: Scenario, settings: Settings, field: str) -> Scenario:
    """``scenario`` as this server flies it: :func:`default_duration_s` when it gives no
    ``duration_s``, checked against the duration limit. The field still counts as not given
    (``model_fields_set``), so a satellite emulation completed afterwards derives its own.

    Raises
    ------
    RequestError
        422 naming ``field`` when the duration is over the limit or shorter than a control period.
    """
    if "duration_s" not in scenario.model_fields_set and scenario.duration_s > settings.max_duration_s:
        given = set(scenario.model_fields_set)
        scenario = scenario.model_copy(update={"duration_s": default_duration_s(settings)})
        object.__setattr__(scenario, "__pydantic_fields_set__", given)  # still not given by the sender
        if scenario.control_steps < 1:
            raise invalid(field, f"this server's default of {scenario.duration_s:g} s (QUADSAT_MAX_DURATION_S) "
                                 "is shorter than one control period: give duration_s")
    check_duration(scenario.duration_s, settings, field)
    return scenario
