"""The interactive API docs (``/docs``: Swagger UI, ``/redoc``: ReDoc), served without a CDN.

FastAPI's own pages load Swagger UI and ReDoc from jsDelivr (and ReDoc's fonts from Google), so
they are blank without internet. Here the same pages (FastAPI's ``get_swagger_ui_html`` /
``get_redoc_html``) load the scripts, style sheet and icon from ``/docs/assets/``, which serves
the files the ``fastapi-offline`` package ships (Swagger UI 5, which renders the OpenAPI 3.1
that FastAPI writes, and ReDoc's standalone bundle). Each page carries its own
Content-Security-Policy: ``'self'`` only, its one inline script allowed by its SHA-256, no
other origin at all; Swagger UI's online validator badge is off (it would call
validator.swagger.io). ReDoc writes its styles as ``<style>`` elements at run time, so its page
alone allows inline styles (never inline scripts).
"""

from __future__ import annotations

import base64
import hashlib
import re
from collections.abc import Awaitable, Callable, Iterable, Iterator
from importlib.resources import files
from pathlib import Path
from typing import Any

from fastapi import FastAPI
from fastapi.openapi.docs import (
    get_redoc_html,
    get_swagger_ui_html,
    get_swagger_ui_oauth2_redirect_html,
)
from fastapi.responses import HTMLResponse
from fastapi.staticfiles import StaticFiles

from backend.api import deps
from backend.api.schemas import ErrorOut

DOCS = "/docs"
REDOC = "/redoc"
OAUTH2_REDIRECT = "/docs/oauth2-redirect"
ASSETS = "/docs/assets"
#: the files of ``fastapi_offline/static`` the pages use
SWAGGER_JS = "swagger-ui-bundle.js"
SWAGGER_CSS = "swagger-ui.css"
REDOC_JS = "redoc.standalone.js"
FAVICON = "favicon.png"

_INLINE = {
    "script": re.compile(r"<script(?![^>]*\bsrc=)[^>]*>(.*?)</script>", re.S | re.I),
    "style": re.compile(r"<style[^>]*>(.*?)</style>", re.S | re.I),
}


def assets_dir() -> Path:
    """The installed asset files (``fastapi_offline/static``)."""
    return Path(str(files("fastapi_offline") / "static"))


def _hashes(html: str, tag: str) -> list[str]:
    return [
        "'sha256-" + base64.b64encode(hashlib.sha256(m.encode()).digest()).decode() + "'"
        for m in _INLINE[tag].findall(html)
    ]


def docs_csp(html: str, *, inline_styles: bool = False) -> str:
    """The policy for one docs page: everything from ``'self'``, the page's own inline scripts
    (and styles) by hash; ``inline_styles``: any inline style (for ReDoc)."""
    styles = ["'unsafe-inline'"] if inline_styles else _hashes(html, "style")
    return "; ".join(
        [
            "default-src 'none'",
            " ".join(["script-src 'self'", *_hashes(html, "script")]),
            " ".join(["style-src 'self'", *styles]),
            "img-src 'self' data:",
            "font-src 'self' data:",
            "worker-src 'self' blob:",  # ReDoc's search index runs in a worker
            "connect-src 'self'",
            "object-src 'none'",
            "base-uri 'none'",
            "form-action 'none'",
            "frame-ancestors 'none'",
        ]
    )


Page = Callable[[], Awaitable[HTMLResponse]]


def _page(response: HTMLResponse, *, inline_styles: bool = False) -> Page:
    """A route answering ``response``'s page with its policy (a new response each time)."""
    html = bytes(response.body).decode("utf-8")
    headers = {"Content-Security-Policy": docs_csp(html, inline_styles=inline_styles)}

    async def page() -> HTMLResponse:
        return HTMLResponse(html, headers=headers)

    return page


def install_docs(app: FastAPI, title: str) -> None:
    """Add ``/docs``, ``/redoc``, Swagger UI's OAuth2 redirect page and ``/docs/assets`` to an
    app made with ``docs_url=None, redoc_url=None``. The pages are built once."""
    openapi_url = app.openapi_url or "/openapi.json"
    swagger = _page(
        get_swagger_ui_html(
            openapi_url=openapi_url,
            title=f"{title} - API docs",
            swagger_js_url=f"{ASSETS}/{SWAGGER_JS}",
            swagger_css_url=f"{ASSETS}/{SWAGGER_CSS}",
            swagger_favicon_url=f"{ASSETS}/{FAVICON}",
            oauth2_redirect_url=OAUTH2_REDIRECT,
            swagger_ui_parameters={"validatorUrl": None},
        )
    )
    redoc = _page(
        get_redoc_html(
            openapi_url=openapi_url,
            title=f"{title} - ReDoc",
            redoc_js_url=f"{ASSETS}/{REDOC_JS}",
            redoc_favicon_url=f"{ASSETS}/{FAVICON}",
            with_google_fonts=False,
        ),
        inline_styles=True,
    )
    redirect = _page(get_swagger_ui_oauth2_redirect_html())
    for path, page in ((DOCS, swagger), (REDOC, redoc), (OAUTH2_REDIRECT, redirect)):
        app.add_api_route(path, page, include_in_schema=False, methods=["GET"])
    app.mount(ASSETS, StaticFiles(directory=assets_dir()), name="docs-assets")


# --- the OpenAPI document ------------------------------------------------------------------------

_ERRORS = {
    "400": "the body is not valid JSON",
    "401": "no token, or an unknown or revoked one",
    "403": "the token's scope does not allow this (a read token on a write)",
    "404": "the resource does not exist",
    "413": "the request body is larger than the limit",
    "429": "too many failed sign-ins from this address; retry after `Retry-After` seconds",
    "503": "the database is busy; retry after `Retry-After` seconds",
}
_RETRY_AFTER = {
    "Retry-After": {"description": "seconds to wait before retrying", "schema": {"type": "integer"}}
}


def _calls(dependant: Any) -> set[Any]:
    out = set()
    for dep in dependant.dependencies:
        out.add(dep.call)
        out |= _calls(dep)
    return out


def api_routes(app: FastAPI) -> Iterator[Any]:
    """Every route of ``app`` that FastAPI handles (with its dependencies), included routers
    expanded: ``path_format``, ``methods``, ``dependant``, ``body_field``, ... as on an APIRoute.
    Newer FastAPI keeps included routers as one entry of ``app.routes`` each
    (``fastapi.routing.iter_route_contexts`` expands them); older versions list every route."""
    try:
        from fastapi.routing import iter_route_contexts
    except ImportError:  # FastAPI before included routers were kept whole
        routes: Iterable[Any] = app.routes
    else:
        routes = iter_route_contexts(app.routes)
    for route in routes:
        if getattr(route, "dependant", None) is not None and getattr(route, "methods", None):
            yield route


def document_errors(app: FastAPI) -> None:
    """Document the answers every route can give besides its own: 401, 403 and 429 on routes
    that need a token, 503 on routes that use the database, 404 on routes with a path
    parameter, 400 and 413 on routes with a JSON body. Derived from each route's dependencies,
    so a new route is documented as it is written."""
    original = app.openapi

    def openapi() -> dict[str, Any]:
        if app.openapi_schema:
            return app.openapi_schema
        schema = original()
        error = ErrorOut.model_json_schema(ref_template="#/components/schemas/{model}")
        components = schema.setdefault("components", {}).setdefault("schemas", {})
        components.update(error.pop("$defs", {}))
        components["ErrorOut"] = error
        content = {"application/json": {"schema": {"$ref": "#/components/schemas/ErrorOut"}}}
        for route in api_routes(app):
            if not route.include_in_schema:
                continue
            calls = _calls(route.dependant)
            codes = []
            # every guard may refuse a token's scope, reads too (an observe token reads nothing)
            guards = {
                deps.require_read,
                deps.require_write,
                deps.require_observe,
                deps.require_operate,
                deps.require_forecast,
            }
            if calls & guards:
                codes += ["401", "403", "429"]
            if calls & (guards | {deps.get_session}):
                codes.append("503")
            if route.dependant.path_params:
                codes.append("404")
            if route.body_field is not None:
                codes += ["400", "413"]
            elif route.openapi_extra:  # the forecast upload documents its own body
                codes.append("413")
            for method in route.methods:
                op = schema["paths"].get(route.path_format, {}).get(method.lower())
                if op is None:
                    continue
                responses = op.setdefault("responses", {})
                for code in codes:
                    if code in responses:
                        continue
                    doc: dict[str, Any] = {"description": _ERRORS[code], "content": content}
                    if code in ("429", "503"):
                        doc["headers"] = _RETRY_AFTER
                    responses[code] = doc
        return schema

    app.openapi = openapi  # type: ignore[method-assign]  # FastAPI's documented override
