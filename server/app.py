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
import secrets
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

from fastapi import Depends, FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from fastapi.staticfiles import StaticFiles
from pydantic import ValidationError
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.middleware.trustedhost import TrustedHostMiddleware
from starlette.routing import Match, Mount
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from server.executor import BatchManager, QueueFull, RunSlots
from server.routers import batches, compare, controllers, docs, health, live, mapping, presets, runs, scenarios
from server.routers import flight
from server.routers import tuning  # registers the "tuning" job kind (server/tuning_jobs.py)
from server.routers.deps import AppState, RequestError, known_query_only, require_token
from server.settings import Settings
from server.storage import Storage
from server.validation import describe_errors, error_list, field_path
from sim_core.errors import ParameterError

log = logging.getLogger("quadsat.api")
REPOSITORY_WEB_DIR = Path(__file__).resolve().parents[1] / "web"


def _error(status: int, detail: str, errors: list[dict[str, str]] | None = None,
           headers: dict[str, str] | None = None) -> JSONResponse:
    return JSONResponse({"detail": detail, "errors": errors or []}, status_code=status, headers=headers)


def _request_errors(exc: RequestValidationError) -> list[dict[str, str]]:
    out = []
    body = getattr(exc, "body", None)
    in_body, elsewhere = [], []
    for err in exc.errors():
        loc = tuple(err.get("loc", ()))
        if err.get("type") == "json_invalid":  # loc is ("body", character offset)
            reason = (err.get("ctx") or {}).get("error", "JSON decode error")
            out.append({"field": "(body)", "message": f"not valid JSON (character {loc[-1] if loc else 0}): {reason}"})
            continue
        if loc and loc[0] in ("body", "query", "path", "header"):
            (in_body if loc[0] == "body" else elsewhere).append({**err, "loc": loc[1:]})
        else:
            elsewhere.append(err)
    # all of the body's errors at once, so that a union's members become one error at the union
    return out + describe_errors(in_body, body) + describe_errors(elsewhere)


class _NonFinite:
    """Marks a NaN, Infinity or overflowing number found in a JSON body."""

    def __init__(self, text: str) -> None:
        self.text = text


def _parse_float(text: str) -> float | _NonFinite:
    value = float(text)
    return value if math.isfinite(value) else _NonFinite(text)


MAX_JSON_DEPTH = 32  # scenarios nest about 6 deep; deeper bodies are refused before any parser recurses


def _top_field(loc: tuple[Any, ...]) -> str:
    return field_path(loc[:1]) or "(body)"


def body_errors(body: bytes) -> list[dict[str, str]]:
    """Errors of a JSON body that no route can report itself, each naming its field.

    A body that is not UTF-8, nests deeper than :data:`MAX_JSON_DEPTH`, or holds NaN, Infinity
    or numbers too large for a float. Bodies that are not JSON at all give an empty list: the
    route's own validation reports those (422, ``json_invalid``).
    """
    try:
        text = body.decode("utf-8")
    except UnicodeDecodeError as exc:
        return [{"field": "(body)", "message": f"not UTF-8 text (byte {exc.start}: {exc.reason}); send UTF-8 JSON"}]
    try:
        data = json.loads(text, parse_constant=_NonFinite, parse_float=_parse_float)
    except RecursionError:
        return [{"field": "(body)", "message": f"nested deeper than {MAX_JSON_DEPTH} levels"}]
    except ValueError:
        return []
    errors: list[dict[str, str]] = []
    stack: list[tuple[tuple[Any, ...], Any]] = [((), data)]
    too_deep: set[str] = set()
    while stack:
        loc, node = stack.pop()
        if isinstance(node, _NonFinite):
            errors.append({"field": field_path(loc) or "(body)",
                           "message": f"must be a finite number, got {node.text}"})
        elif isinstance(node, (dict, list)) and len(loc) >= MAX_JSON_DEPTH:
            too_deep.add(_top_field(loc))
        elif isinstance(node, dict):
            stack.extend((loc + (k,), v) for k, v in node.items())
        elif isinstance(node, list):
            stack.extend((loc + (i,), v) for i, v in enumerate(node))
    errors.extend({"field": field, "message": f"nested deeper than {MAX_JSON_DEPTH} levels"} for field in too_deep)
    return sorted(errors, key=lambda e: e["field"])


class RequestBodyGuard:
    """Check request bodies before any route reads them.

    Answers 413 to bodies over ``max_bytes`` (declared or streamed) and 422 to JSON bodies that are
    not UTF-8, nest too deep, or hold NaN, Infinity or numbers too large for a float, naming each
    such field (:func:`body_errors`).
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
            errors = body_errors(data)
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


def token_required(path: str) -> bool:
    """Every /api route but the liveness probe needs the token (when one is set)."""
    return (path == "/api" or path.startswith("/api/")) and path != "/api/health"


class TokenGuard:
    """Answer 401 to an /api request without the server's token before anything reads its body.

    Runs outside :class:`RequestBodyGuard`, so an unauthenticated client learns nothing about
    body limits or validation. The routes' ``require_token`` dependency stays for the OpenAPI
    security scheme.
    """

    def __init__(self, app: ASGIApp, token: str) -> None:
        self.app = app
        self.expected = f"Bearer {token}".encode()

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        # Every method, OPTIONS included: a CORS preflight is answered by the CORS middleware outside this one.
        if scope["type"] != "http" or not token_required(scope.get("path", "")):
            await self.app(scope, receive, send)
            return
        given = b""
        for name, value in scope.get("headers", ()):
            if name == b"authorization":
                given = value
                break
        scheme, _, credentials = given.partition(b" ")
        if scheme.lower() == b"bearer" and secrets.compare_digest(b"Bearer " + credentials.strip(), self.expected):
            await self.app(scope, receive, send)
            return
        response = _error(401, "missing or wrong API token (send 'Authorization: Bearer <token>')",
                          headers={"WWW-Authenticate": "Bearer"})
        await response(scope, _no_receive, send)


class SingleHostGuard:
    """Answer 400 to a request with more than one Host header (RFC 9112 §3.2), before the trusted-host
    check, which reads only the first of them."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] in ("http", "websocket") and sum(name == b"host" for name, _ in scope.get("headers", ())) > 1:
            if scope["type"] == "websocket":
                await send({"type": "websocket.close", "code": 1008})
                return
            from starlette.responses import PlainTextResponse

            await PlainTextResponse("Invalid host header: more than one Host header", status_code=400)(
                scope, _no_receive, send)
            return
        await self.app(scope, receive, send)


HTTP_METHODS = ("DELETE", "GET", "PATCH", "POST", "PUT")


class WebFiles(StaticFiles):
    """The web page at ``/``; a path under ``/api`` that no route serves gets the API's own 404 or
    405 (with ``Allow``), never the page's."""

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        path = scope.get("path", "")
        if scope["type"] == "http" and (path == "/api" or path.startswith("/api/")):
            routes = [r for r in scope["app"].router.routes if not isinstance(r, Mount)]
            allowed = [method for method in HTTP_METHODS
                       if any(r.matches({**scope, "method": method})[0] == Match.FULL for r in routes)]
            if allowed:
                response = _error(405, "Method Not Allowed", headers={"Allow": ", ".join(allowed)})
            else:
                response = _error(404, f"Not Found: no API route {path}")
            await response(scope, receive, send)
            return
        await super().__call__(scope, receive, send)


def _require_tags(components: dict[str, Any]) -> None:
    """Members of a discriminated union (``controller``, ``reference``, ``maneuver``) need their
    ``type``: pydantic refuses a body without it, so the schema says it is required and has no default."""
    for node in components.values():
        tag = node.get("properties", {}).get("type")
        if isinstance(tag, dict) and "const" in tag:
            tag.pop("default", None)
            required = node.setdefault("required", [])
            if "type" not in required:
                required.insert(0, "type")


def _drop_security(schema: dict[str, Any]) -> None:
    """No bearer security where the server has no token."""
    for path in schema.get("paths", {}).values():
        for operation in path.values():
            if isinstance(operation, dict):
                operation.pop("security", None)
                responses = operation.get("responses", {})
                responses.pop("401", None)
    schema.get("components", {}).pop("securitySchemes", None)


def with_components(schema: dict[str, Any], components: dict[str, Any]) -> dict[str, Any]:
    """``schema`` with the JSON schemas ``components`` added to ``components.schemas`` (for bodies a
    route reads itself, e.g. ``POST /api/runs``'s formation); names already there are kept.

    Parameters
    ----------
    schema : dict
        The OpenAPI document.
    components : dict
        ``{name: JSON schema}``, their references as ``#/components/schemas/{name}``.

    Returns
    -------
    dict
        ``schema`` itself, completed.
    """
    target = schema.setdefault("components", {}).setdefault("schemas", {})
    for name, component in components.items():
        target.setdefault(name, component)
    return schema


def publish_limits(schema: dict[str, Any], settings: Settings) -> dict[str, Any]:
    """Make the OpenAPI schema as strict as the server: its request limits, its defaults, the
    rules pydantic enforces beyond field constraints (a union member's required ``type``, exactly
    one of ``monte_carlo`` or ``sweep``), and security only where a token is configured, so
    generated clients and forms cannot drift."""
    from server.routers.deps import default_duration_s

    components = schema.get("components", {}).get("schemas", {})

    def prop(model: str, name: str) -> dict[str, Any] | None:
        return components.get(model, {}).get("properties", {}).get(name)

    if (duration := prop("Scenario", "duration_s")) is not None:
        duration["maximum"] = min(float(duration.get("maximum", math.inf)), settings.max_duration_s)
        duration["default"] = default_duration_s(settings)
    if (runs := prop("MonteCarloSpec", "runs")) is not None:
        runs["maximum"] = min(int(runs.get("maximum", settings.max_batch_size)), settings.max_batch_size)
        if runs.get("default", 0) > runs["maximum"]:  # the library's default is over this server's limit: say so
            runs.pop("default")
            components["MonteCarloSpec"].setdefault("required", []).append("runs")
    if (values := prop("SweepSpec", "values")) is not None:
        values["maxItems"] = min(int(values.get("maxItems", settings.max_batch_size)), settings.max_batch_size)
    for name in ("BatchSpec", "BatchSpec-Input", "BatchSpec-Output"):
        if name in components:
            components[name]["oneOf"] = [
                {"required": ["monte_carlo"], "properties": {"monte_carlo": {"type": "object"},
                                                             "sweep": {"type": "null"}}},
                {"required": ["sweep"], "properties": {"sweep": {"type": "object"},
                                                       "monte_carlo": {"type": "null"}}}]
            components[name]["description"] = (components[name].get("description", "")
                                               + " Exactly one of monte_carlo or sweep.").strip()
    _require_tags(components)
    if settings.token is None:
        _drop_security(schema)
    return schema


def _host_patterns(hosts: list[str]) -> list[str]:
    # Starlette compares the Host header's name as sent: IPv6 addresses come in brackets.
    return [f"[{h}]" if ":" in h else h for h in hosts]


def _start_live_view(settings: Settings) -> Any:
    try:
        from server.live_view import LiveView
    except ImportError as exc:
        log.warning("live view unavailable: %s", exc)
        return None
    try:
        view = LiveView(host=settings.viser_host, port=settings.viser_port)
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
                     run_slots=RunSlots(settings.max_waiting_runs, settings.run_wait_s),
                     mapping_slots=RunSlots(settings.max_waiting_runs, settings.run_wait_s))

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        runs.recover_pending_series(storage)  # rows committed by a server that stopped before their series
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

    app = FastAPI(title="quadsat", version=health._version(), lifespan=lifespan, docs_url=None, redoc_url=None,  # /docs: docs.py (vendored); ReDoc needs a CDN: none
                  description="Emulate a satellite's fixed-attitude relative motion with a quadrotor: single runs, "
                              "Monte Carlo and sweep batches, controller design and comparison, satellite mapping. "
                              "When the server has an API token, send `Authorization: Bearer <token>` "
                              "on every /api route but /api/health. Requests whose Host header is not one of the "
                              "server's names (QUADSAT_ALLOWED_HOSTS; loopback names by default) get a plain-text "
                              "400 'Invalid host header' on every route.")
    app.state.quadsat = state
    app.state.live_view = None
    build_openapi = app.openapi

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            app.openapi_schema = publish_limits(with_components(build_openapi(), {**runs.openapi_components(),
                                                                               **batches.openapi_components()}),
                                                 settings)
        return app.openapi_schema

    app.openapi = openapi
    _install_error_handlers(app)

    app.include_router(health.router, dependencies=[Depends(known_query_only)])
    app.include_router(docs.build_router(app.title, app.openapi_url))  # Swagger UI from vendored files
    api = [Depends(require_token), Depends(known_query_only)]
    for router in (live.router, presets.router, runs.router, batches.router, mapping.build_router(),
                   controllers.router, compare.build_router(), scenarios.router):
        app.include_router(router, dependencies=api)
    app.include_router(flight.router, dependencies=api)  # GET /api/runs/{id}/flight
    app.include_router(tuning.router, dependencies=api)  # POST /api/tuning

    app.add_middleware(RequestBodyGuard, max_bytes=settings.max_request_bytes)
    if settings.token:  # outside the body guard: authentication first
        app.add_middleware(TokenGuard, token=settings.token)
    # Against DNS rebinding: a page whose name resolves to 127.0.0.1 still sends its own Host.
    app.add_middleware(TrustedHostMiddleware, allowed_hosts=_host_patterns(settings.trusted_hosts))
    app.add_middleware(SingleHostGuard)  # outside the trusted-host check, which reads the first Host only
    if settings.cors_origins:  # closed unless origins are configured; outermost so refusals carry CORS headers
        from fastapi.middleware.cors import CORSMiddleware

        app.add_middleware(CORSMiddleware, allow_origins=settings.cors_origins, allow_methods=["GET", "POST", "DELETE"],
                           allow_headers=["Authorization", "Content-Type"])

    web_dir = Path(settings.web_dir) if settings.web_dir else REPOSITORY_WEB_DIR
    if (web_dir / "index.html").is_file():
        app.mount("/", WebFiles(directory=web_dir, html=True), name="web")  # last: /api and /docs win
    return app
