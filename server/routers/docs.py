"""``/docs``: Swagger UI served from files in this repository (``web/vendor/swagger-ui``), never a CDN,
so the interactive API documentation works on a machine without internet access.

FastAPI's own ``/docs`` loads Swagger UI from jsdelivr; the app turns it off (``docs_url=None``) and
includes this router instead, which renders the same page with
:func:`fastapi.openapi.docs.get_swagger_ui_html` pointed at the vendored assets.
"""
from __future__ import annotations

from pathlib import Path

from fastapi import APIRouter, HTTPException
from fastapi.openapi.docs import get_swagger_ui_html, get_swagger_ui_oauth2_redirect_html
from fastapi.responses import FileResponse, HTMLResponse

SWAGGER_DIR = Path(__file__).resolve().parents[2] / "web" / "vendor" / "swagger-ui"
ASSET_PREFIX = "/docs/assets"
ASSETS = {  # file name -> media type: only these are served
    "swagger-ui-bundle.js": "text/javascript",
    "swagger-ui.css": "text/css",
    "favicon-32x32.png": "image/png",
}


def build_router(title: str, openapi_url: str = "/openapi.json") -> APIRouter:
    """The docs page, its OAuth2 redirect and its assets.

    Parameters
    ----------
    title : str
        The app's title (the page shows "<title> — API docs").
    openapi_url : str
        Where the OpenAPI document is served.
    """
    router = APIRouter(include_in_schema=False)

    @router.get("/docs")
    def docs() -> HTMLResponse:
        return get_swagger_ui_html(
            openapi_url=openapi_url, title=f"{title} — API docs",
            swagger_js_url=f"{ASSET_PREFIX}/swagger-ui-bundle.js", swagger_css_url=f"{ASSET_PREFIX}/swagger-ui.css",
            swagger_favicon_url=f"{ASSET_PREFIX}/favicon-32x32.png", oauth2_redirect_url="/docs/oauth2-redirect")

    @router.get("/docs/oauth2-redirect")
    def oauth2_redirect() -> HTMLResponse:
        return get_swagger_ui_oauth2_redirect_html()

    @router.get(ASSET_PREFIX + "/{name}")
    def asset(name: str) -> FileResponse:
        if name not in ASSETS or not (SWAGGER_DIR / name).is_file():
            raise HTTPException(404, f"no docs asset {name!r}")
        return FileResponse(SWAGGER_DIR / name, media_type=ASSETS[name],
                            headers={"Cache-Control": "public, max-age=86400"})

    return router
