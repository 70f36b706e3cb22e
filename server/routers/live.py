"""``GET /api/live``: where the viser live 3D view listens."""
from __future__ import annotations

import logging

from fastapi import APIRouter, Depends, Request

from server.routers.deps import ERRORS, AppState, get_state
from server.schemas import LiveViewInfo

router = APIRouter(prefix="/api", tags=["live view"], responses={401: ERRORS[401]})
log = logging.getLogger("quadsat.api")
WILDCARD_HOSTS = ("0.0.0.0", "::", "[::]", "")


@router.get("/live", response_model=LiveViewInfo, summary="Address of the live 3D view")
def live(request: Request, state: AppState = Depends(get_state)) -> LiveViewInfo:
    view = state.live_view
    if view is None:
        return LiveViewInfo(enabled=False, url=None)
    try:
        port = int(view.port)  # read back: viser moves to the next free port when its port is busy
    except Exception:
        log.exception("live view: cannot read its port")
        return LiveViewInfo(enabled=False, url=None)
    host = state.settings.viser_host
    if host in WILDCARD_HOSTS:  # listening everywhere: point at the address the client used
        host = request.url.hostname or "127.0.0.1"
    if ":" in host and not host.startswith("["):
        host = f"[{host}]"
    return LiveViewInfo(enabled=True, url=f"http://{host}:{port}")
