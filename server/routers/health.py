"""``GET /api/health``: liveness, open even when a token is set."""
from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

from fastapi import APIRouter, Depends

from server.routers.deps import AppState, get_state
from server.schemas import Health

router = APIRouter(prefix="/api", tags=["health"])


def _version() -> str:
    try:
        return version("quadsat")
    except PackageNotFoundError:
        return "unknown"


@router.get("/health", response_model=Health, summary="Is the server up?")
def health(state: AppState = Depends(get_state)) -> Health:
    return Health(version=_version(), executor=state.settings.executor, database=state.storage.backend,
                  live_view=state.live_view is not None, auth_required=state.settings.token is not None)
