"""``GET /api/health``: liveness, open even when a token is set."""
from __future__ import annotations

import functools
from importlib.metadata import PackageNotFoundError, version

from fastapi import APIRouter, Depends

from server.routers.deps import AppState, get_state
from server.schemas import Health

router = APIRouter(prefix="/api", tags=["health"])


@functools.cache
def _version() -> str:
    try:
        return version("quadsat")
    except PackageNotFoundError:
        return "unknown"


@router.get("/health", response_model=Health, summary="Is the server up?")
async def health(state: AppState = Depends(get_state)) -> Health:
    """Answered on the event loop from memory: no worker thread, no database, no run queue, so a
    liveness probe stays fast while every worker thread waits for the simulator."""
    return Health(version=_version(), executor=state.settings.executor, database=state.storage.backend,
                  live_view=state.live_view is not None, auth_required=state.settings.token is not None)
