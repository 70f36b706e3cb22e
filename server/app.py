"""The FastAPI application: :func:`create_app` wires settings, storage, the batch executor, the
routers, the error handlers, the web page and the viser live view together.

Every error answer has one shape, :class:`server.schemas.ErrorResponse`
(``{"detail": ..., "errors": [{"field", "message"}]}``); no request can make the server answer with
a traceback.
"""
from __future__ import annotations

import json
import logging
import math
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

from fastapi import Depends, FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import ValidationError
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from server.executor import BatchManager, QueueFull, RunSlots
from server.routers import batches, compare, controllers, health, live, mapping, presets, runs
from server.routers.deps import AppState, RequestError, require_token
from server.settings import Settings
from server.storage import Storage
from server.validation import describe_error, error_list, field_path
from sim_core.errors import ParameterError

log = logging.getLogger("quadsat.api")
REPOSITORY_WEB_DIR = Path(__file__).resolve().parents[1] / "web"


def _error(status: int, detail: str, errors: list[dict[str, str]] | None = None,
           headers: dict[str, str] | None = None) -> JSONResponse:
    return JSONResponse({"detail": detail, "errors": errors or []}, status_code=status, headers=headers)


def _request_errors(exc: RequestValidationError) -> list[dict[str, str]]:
    out = []
    body = getattr(exc, "body", None)
    for err in exc.errors():
        loc = tuple(err.get("loc", ()))
        if err.get("type") == "json_invalid":  # loc is ("body", character offset)
            reason = (err.get("ctx") or {}).get("error", "JSON decode error")
            out.append({"field": "(body)", "message": f"not valid JSON (character {loc[-1] if loc else 0}): {reason}"})
            continue
        if loc and loc[0] in ("body", "query", "path", "header"):
            err = {**err, "loc": loc[1:]}
        out.append(describe_error(err, body if loc and loc[0] == "body" else None))
    return out


class _NonFinite:
    """Marks a NaN, Infinity or overflowing number found in a JSON body."""

    def __init__(self, text: str) -> None:
        self.text = text


def _parse_float(text: str) -> float | _NonFinite:
    value = float(text)
    return value if math.isfinite(value) else _NonFinite(text)


def non_finite_fields(body: bytes) -> list[dict[str, str]]:
    """Errors for every NaN / Infinity / out-of-range number in a JSON body (JSON itself has none).

    Returns an empty list for bodies that are not JSON: the route's own validation reports those.
    """
    try:
        data = json.loads(body, parse_constant=_NonFinite, parse_float=_parse_float)
    except (ValueError, RecursionError):
        return []
    errors: list[dict[str, str]] = []
    stack: list[tuple[tuple[Any, ...], Any]] = [((), data)]
    while stack:
        loc, node = stack.pop()
        if isinstance(node, _NonFinite):
            errors.append({"field": field_path(loc) or "(body)",
                           "message": f"must be a finite number, got {node.text}"})
        elif isinstance(node, dict):
            stack.extend((loc + (k,), v) for k, v in node.items())
        elif isinstance(node, list):
            stack.extend((loc + (i,), v) for i, v in enumerate(node))
    return sorted(errors, key=lambda e: e["field"])


class RequestBodyGuard:
    """Check request bodies before any route reads them.

    Answers 413 to bodies over ``max_bytes`` (declared or streamed) and 422 to JSON bodies holding
    NaN, Infinity or numbers too large for a float, naming each such field.
    """

    def __init__(self, app: ASGIApp, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        content_type = b""
        for name, value in scope.get("headers", ()):
            if name == b"content-length":
                try:
                    declared = int(value)
                except ValueError:
                    declared = -1
                if declared > self.max_bytes:
                    await self._refuse(send)
                    return
            elif name == b"content-type":
                content_type = value.lower()
        chunks: list[bytes] = []
        size = 0
        more = True
        while more:
            message = await receive()
            if message["type"] == "http.disconnect":
                return
            body = message.get("body", b"")
            size += len(body)
            if size > self.max_bytes:
                await self._refuse(send)
                return
            chunks.append(body)
            more = message.get("more_body", False)
        data = b"".join(chunks)
        if data and (not content_type or b"json" in content_type):
            errors = non_finite_fields(data)
            if errors:
                await _error(422, "invalid request", errors)({"type": "http"}, _no_receive, send)
                return
        replayed = False

        async def replay() -> Message:
            nonlocal replayed
            if not replayed:
                replayed = True
                return {"type": "http.request", "body": data, "more_body": False}
            return await receive()

        await self.app(scope, replay, send)

    async def _refuse(self, send: Send) -> None:
        response = _error(413, f"request body larger than {self.max_bytes} bytes (QUADSAT_MAX_REQUEST_BYTES)",
                          [{"field": "(body)", "message": f"at most {self.max_bytes} bytes"}])
        await response({"type": "http"}, _no_receive, send)


async def _no_receive() -> Message:
    return {"type": "http.disconnect"}


def _start_live_view(settings: Settings) -> Any:
    try:
        from server.live_view import LiveView
    except ImportError as exc:
        log.warning("live view unavailable: %s", exc)
        return None
    try:
        view = LiveView(host=settings.host, port=settings.viser_port)
        view.start()
    except Exception:
        log.exception("live view failed to start; the API runs without it")
        return None
    log.info("live view on port %s", getattr(view, "port", settings.viser_port))
    return view


def _install_error_handlers(app: FastAPI) -> None:
    @app.exception_handler(RequestValidationError)
    async def _validation(_: Request, exc: RequestValidationError) -> JSONResponse:
        return _error(422, "invalid request", _request_errors(exc))

    @app.exception_handler(ValidationError)
    async def _pydantic(_: Request, exc: ValidationError) -> JSONResponse:
        return _error(422, "invalid request", error_list(exc))

    @app.exception_handler(ParameterError)
    async def _parameter(_: Request, exc: ParameterError) -> JSONResponse:
        return _error(422, "invalid request", error_list(exc))

    @app.exception_handler(RequestError)
    async def _request(_: Request, exc: RequestError) -> JSONResponse:
        return _error(exc.status_code, exc.detail, exc.errors, exc.headers)

    @app.exception_handler(QueueFull)
    async def _queue_full(_: Request, exc: QueueFull) -> JSONResponse:
        return _error(429, f"queue full: {exc}; retry later", headers={"Retry-After": "5"})

    @app.exception_handler(StarletteHTTPException)
    async def _http(_: Request, exc: StarletteHTTPException) -> JSONResponse:
        return _error(exc.status_code, str(exc.detail), headers=getattr(exc, "headers", None))

    @app.exception_handler(Exception)
    async def _internal(request: Request, exc: Exception) -> JSONResponse:
        log.error("unhandled error on %s %s", request.method, request.url.path, exc_info=exc)
        return _error(500, "internal server error (logged on the server)")


def create_app(settings: Settings | None = None) -> FastAPI:
    """Build the quadsat application.

    Parameters
    ----------
    settings : Settings, optional
        Defaults to :class:`Settings` read from ``QUADSAT_*`` environment variables.

    Returns
    -------
    FastAPI
        ``app.state.quadsat`` holds the :class:`~server.routers.deps.AppState`; the batch
        coordinator and the live view start with the app's lifespan and stop with it.
    """
    settings = settings or Settings()
    storage = Storage(settings.resolved_database_url)
    state = AppState(settings=settings, storage=storage, batches=BatchManager(storage, settings),
                     run_slots=RunSlots(settings.max_waiting_runs))

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        recovered = state.batches.start()
        if recovered:
            log.info("resuming %d unfinished batches", len(recovered))
        state.live_view = _start_live_view(settings) if settings.live_view else None
        app.state.live_view = state.live_view
        try:
            yield
        finally:
            view, state.live_view = state.live_view, None
            app.state.live_view = None
            if view is not None:
                try:
                    view.stop()
                except Exception:
                    log.exception("live view: stop failed")
            state.batches.stop()
            storage.close()

    app = FastAPI(title="quadsat", version=health._version(), lifespan=lifespan,
                  description="Emulate a satellite's fixed-attitude relative motion with a quadrotor: single runs, "
                              "Monte Carlo and sweep batches, controller design and comparison, satellite mapping. "
                              "When the server has an API token, send `Authorization: Bearer <token>` "
                              "on every /api route but /api/health.")
    app.state.quadsat = state
    app.state.live_view = None
    _install_error_handlers(app)

    app.include_router(health.router)
    for router in (live.router, presets.router, runs.router, batches.router, mapping.build_router(),
                   controllers.router, compare.build_router()):
        app.include_router(router, dependencies=[Depends(require_token)])

    app.add_middleware(RequestBodyGuard, max_bytes=settings.max_request_bytes)
    if settings.cors_origins:  # closed unless origins are configured; outermost so refusals carry CORS headers
        from fastapi.middleware.cors import CORSMiddleware

        app.add_middleware(CORSMiddleware, allow_origins=settings.cors_origins, allow_methods=["GET", "POST", "DELETE"],
                           allow_headers=["Authorization", "Content-Type"])

    web_dir = Path(settings.web_dir) if settings.web_dir else REPOSITORY_WEB_DIR
    if (web_dir / "index.html").is_file():
        from fastapi.staticfiles import StaticFiles

        app.mount("/", StaticFiles(directory=web_dir, html=True), name="web")  # last: /api and /docs win
    return app
