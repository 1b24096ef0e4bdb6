"""The API documentation pages, served offline: Swagger UI at ``/docs`` and ReDoc at ``/redoc``.

FastAPI's own pages load their JavaScript and CSS from a CDN (and ReDoc Google's fonts), so on
a network without internet access they are blank. Here both pages are built with FastAPI's
``get_swagger_ui_html`` / ``get_redoc_html`` pointed at the assets that the installed
``fastapi-offline`` package ships (its ``static`` folder, found with :mod:`importlib.resources`),
served by :data:`ASSET_PREFIX` routes of this app; ReDoc without Google fonts, Swagger UI
without its online validator badge (an image from validator.swagger.io). Nothing on either page
leaves the server's origin. Register with :func:`install_docs` on an app built with
``docs_url=None, redoc_url=None``.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from functools import cache
from importlib import resources

from fastapi import FastAPI, HTTPException, Request, Response, status
from fastapi.openapi.docs import (
    get_redoc_html,
    get_swagger_ui_html,
    get_swagger_ui_oauth2_redirect_html,
)
from fastapi.responses import HTMLResponse

#: The package whose ``static`` folder holds the Swagger UI and ReDoc builds.
ASSET_PACKAGE = "fastapi_offline"
#: Where this app serves those files.
ASSET_PREFIX = "/static/docs"
DOCS_URL = "/docs"
REDOC_URL = "/redoc"
OAUTH2_REDIRECT_URL = "/docs/oauth2-redirect"
#: The files served, and their media types (nothing else of the folder is reachable).
ASSETS: dict[str, str] = {
    "swagger-ui-bundle.js": "text/javascript; charset=utf-8",
    "swagger-ui.css": "text/css; charset=utf-8",
    "redoc.standalone.js": "text/javascript; charset=utf-8",
    "favicon.png": "image/png",
}
#: Byte replacements in the packaged files: ReDoc's sidebar shows the Redocly logo from its CDN
#: (unconditionally), here a blank inline image, so the page makes no request off the server.
REWRITES: dict[str, tuple[tuple[bytes, bytes], ...]] = {
    "redoc.standalone.js": ((b"https://cdn.redoc.ly/redoc/logo-mini.svg",
                             b"data:image/svg+xml,%3Csvg%20xmlns%3D%27http%3A%2F%2Fwww.w3.org"
                             b"%2F2000%2Fsvg%27%20width%3D%271%27%20height%3D%271%27%2F%3E"),),
}
#: Browsers may keep an asset this long, s; it changes only with the installed package, and a
#: revalidation with If-None-Match answers 304.
ASSET_MAX_AGE_S = 86_400
#: Swagger UI settings on top of FastAPI's defaults: no online validator badge (it would load
#: an image from validator.swagger.io), "Try it out" open, request durations shown. The token
#: given to Authorize is not persisted (it would stay in the browser's localStorage).
SWAGGER_PARAMETERS: dict[str, object] = {
    "validatorUrl": None, "tryItOutEnabled": True, "displayRequestDuration": True}


@dataclass(frozen=True)
class Asset:
    """One file of the asset folder: its bytes, media type and entity tag."""

    body: bytes
    media_type: str
    etag: str


@cache
def asset(name: str) -> Asset:
    """The packaged file ``name`` (one of :data:`ASSETS`) with its :data:`REWRITES`, read once
    per process.

    Raises ``LookupError`` naming the package when the file is not installed."""
    media_type = ASSETS[name]
    path = resources.files(ASSET_PACKAGE).joinpath("static", name)
    try:
        body = path.read_bytes()
    except OSError as exc:
        raise LookupError(f"documentation asset {name!r} is missing from the installed "
                          f"{ASSET_PACKAGE!r} package ({exc}): reinstall fastapi-offline"
                          ) from None
    for old, new in REWRITES.get(name, ()):
        body = body.replace(old, new)
    return Asset(body, media_type, '"' + hashlib.sha256(body).hexdigest()[:32] + '"')


def _asset_url(request: Request, name: str) -> str:
    return f"{request.scope.get('root_path', '')}{ASSET_PREFIX}/{name}"


def install_docs(app: FastAPI) -> None:
    """Add ``/docs``, ``/docs/oauth2-redirect``, ``/redoc`` and the asset routes to ``app``
    (built with ``docs_url=None, redoc_url=None``; its ``openapi_url`` must be set)."""
    if app.openapi_url is None:
        raise ValueError("install_docs needs an app with an openapi_url")
    openapi_url = app.openapi_url
    title = app.title

    @app.get(DOCS_URL, include_in_schema=False, response_class=HTMLResponse)
    def swagger_ui(request: Request) -> HTMLResponse:
        root = request.scope.get("root_path", "")
        return get_swagger_ui_html(
            openapi_url=root + openapi_url, title=f"{title} - Swagger UI",
            swagger_js_url=_asset_url(request, "swagger-ui-bundle.js"),
            swagger_css_url=_asset_url(request, "swagger-ui.css"),
            swagger_favicon_url=_asset_url(request, "favicon.png"),
            oauth2_redirect_url=root + OAUTH2_REDIRECT_URL,
            swagger_ui_parameters=SWAGGER_PARAMETERS)

    @app.get(OAUTH2_REDIRECT_URL, include_in_schema=False, response_class=HTMLResponse)
    def swagger_ui_redirect() -> HTMLResponse:
        return get_swagger_ui_oauth2_redirect_html()

    @app.get(REDOC_URL, include_in_schema=False, response_class=HTMLResponse)
    def redoc(request: Request) -> HTMLResponse:
        root = request.scope.get("root_path", "")
        return get_redoc_html(
            openapi_url=root + openapi_url, title=f"{title} - ReDoc",
            redoc_js_url=_asset_url(request, "redoc.standalone.js"),
            redoc_favicon_url=_asset_url(request, "favicon.png"), with_google_fonts=False)

    @app.get(ASSET_PREFIX + "/{name}", include_in_schema=False)
    def docs_asset(name: str, request: Request) -> Response:
        """A packaged Swagger UI / ReDoc file; 404 for any other name."""
        if name not in ASSETS:
            raise HTTPException(status.HTTP_404_NOT_FOUND, detail="asset not found")
        found = asset(name)
        headers = {"ETag": found.etag, "Cache-Control": f"public, max-age={ASSET_MAX_AGE_S}"}
        if request.headers.get("if-none-match") == found.etag:
            return Response(status_code=status.HTTP_304_NOT_MODIFIED, headers=headers)
        return Response(found.body, media_type=found.media_type, headers=headers)
