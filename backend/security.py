"""What every response and every request goes through, whatever the route: security headers,
request-body limits, CORS (closed unless configured) and the rate limit on failed sign-ins.

- :class:`SecurityHeaders` adds ``X-Content-Type-Options: nosniff``, ``Referrer-Policy:
  no-referrer`` and ``X-Frame-Options: DENY`` to every response and a Content-Security-Policy to
  every HTML one, each only where the route did not set it already (the dashboard's routes set
  their own, and so do the API docs of :mod:`backend.apidocs`). HTML gets :data:`STRICT_CSP`
  (only ``'self'``).
- :class:`BodyLimit` refuses a request body above its limit with 413 before the route sees it
  (declared ``Content-Length``) or as soon as the streamed body passes it (chunked): uploads may
  be ``max_upload_bytes`` plus multipart overhead, every other body :data:`MAX_JSON_BODY`.
- :func:`install_cors` adds CORS only for the configured ``cors_origins``; without them no
  response carries ``Access-Control-Allow-Origin`` and a browser on another site cannot read any.
- :class:`FailureLimiter` counts requests whose bearer token is unknown or revoked, per client
  address, in a sliding window of one minute; at ``auth_failures_per_minute`` the address gets 429
  with ``Retry-After`` (before its token is even looked up) until the oldest failure is a minute
  old. A request without a token is not a guess and is not counted.
"""

from __future__ import annotations

import json
import math
import threading
import time
from collections import OrderedDict, deque
from collections.abc import Awaitable, Callable, Iterable, Iterator, MutableMapping
from typing import Any

from fastapi import FastAPI
from fastapi.middleware.cors import CORSMiddleware
from starlette.exceptions import HTTPException

Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]
ASGIApp = Callable[[Scope, Receive, Send], Awaitable[None]]

BASE_HEADERS = {
    "x-content-type-options": "nosniff",
    "referrer-policy": "no-referrer",
    "x-frame-options": "DENY",
}
STRICT_CSP = "; ".join(
    [
        "default-src 'self'",
        "script-src 'self'",
        "style-src 'self'",
        "img-src 'self'",
        "connect-src 'self'",
        "object-src 'none'",
        "base-uri 'none'",
        "form-action 'self'",
        "frame-ancestors 'none'",
    ]
)
MAX_JSON_BODY = 1_000_000  # bytes of a request body other than a forecast upload
MULTIPART_OVERHEAD = 64 * 1024  # boundaries and part headers around an upload's file
class SecurityHeaders:
    """Adds the headers of :data:`BASE_HEADERS` and a CSP on HTML, only where missing."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return

        async def send_with_headers(message: Message) -> None:
            if message["type"] == "http.response.start":
                headers = list(message.get("headers", []))
                names = {k.lower() for k, _ in headers}
                for name, value in BASE_HEADERS.items():
                    if name.encode() not in names:
                        headers.append((name.encode(), value.encode()))
                ctype = next((v for k, v in headers if k.lower() == b"content-type"), b"")
                if (
                    ctype.lower().startswith(b"text/html")
                    and b"content-security-policy" not in names
                ):
                    headers.append((b"content-security-policy", STRICT_CSP.encode()))
                message["headers"] = headers
            await send(message)

        await self.app(scope, receive, send_with_headers)


def _too_large(limit: int) -> str:
    return f"the request body is larger than the limit of {limit:,} bytes"


class _TooLarge(HTTPException):
    def __init__(self, limit: int) -> None:
        super().__init__(413, detail=_too_large(limit))


class BodyLimit:
    """413 for a request body above ``limit(scope)`` bytes, declared or streamed."""

    def __init__(self, app: ASGIApp, limit: Callable[[Scope], int]) -> None:
        self.app = app
        self.limit = limit

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["method"] in ("GET", "HEAD", "OPTIONS"):
            await self.app(scope, receive, send)
            return
        limit = self.limit(scope)
        declared = _content_length(scope)
        if declared is not None and declared > limit:
            await _send_413(send, limit)
            return
        seen = 0
        exceeded = False
        started = False

        async def counting_receive() -> Message:
            nonlocal seen, exceeded
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > limit:
                    exceeded = True
                    raise _TooLarge(limit)
            return message

        async def guarded_send(message: Message) -> None:
            nonlocal started
            if exceeded:  # whatever the route made of the cut-off body, the answer is 413
                if message["type"] == "http.response.start" and not started:
                    started = True
                    await _send_413(send, limit)
                return
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        try:
            await self.app(scope, counting_receive, guarded_send)
        except _TooLarge:
            if not started:
                await _send_413(send, limit)


def _content_length(scope: Scope) -> int | None:
    for name, value in scope.get("headers", []):
        if name.lower() == b"content-length":
            text = value.decode("latin-1").strip()
            return int(text) if text.isdigit() else None
    return None


async def _send_413(send: Send, limit: int) -> None:
    body = json.dumps({"detail": _too_large(limit)}).encode()
    await send(
        {
            "type": "http.response.start",
            "status": 413,
            "headers": [
                (b"content-type", b"application/json"),
                (b"content-length", str(len(body)).encode()),
                (b"connection", b"close"),
            ],
        }
    )
    await send({"type": "http.response.body", "body": body})


def install_cors(app: FastAPI, origins: list[str]) -> None:
    """CORS for ``origins`` only (none: no CORS headers at all). Tokens travel in the
    Authorization header, never in cookies, so credentials are not allowed."""
    if not origins:
        return
    app.add_middleware(
        CORSMiddleware,
        allow_origins=list(origins),
        allow_methods=["GET", "POST"],
        allow_headers=["Authorization", "Content-Type"],
        expose_headers=["Location", "Content-Location", "Retry-After"],
        allow_credentials=False,
        max_age=600,
    )


class FailureLimiter:
    """Failed authentications per client address in a sliding window (thread-safe; the sync
    dependencies run in a thread pool). At most ``max_clients`` addresses are tracked; past that
    the one whose latest failure is oldest is forgotten."""

    def __init__(
        self,
        window_s: float = 60.0,
        max_clients: int = 10_000,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.window_s = float(window_s)
        self.max_clients = int(max_clients)
        self.clock = clock
        self._failures: OrderedDict[str, deque[float]] = OrderedDict()
        self._lock = threading.Lock()

    def _recent(self, key: str, now: float) -> deque[float] | None:
        times = self._failures.get(key)
        if times is None:
            return None
        while times and times[0] <= now - self.window_s:
            times.popleft()
        if not times:
            del self._failures[key]
            return None
        return times

    def retry_after(self, key: str, limit: int) -> int | None:
        """Seconds until ``key`` may try again, or None if it may now."""
        if limit <= 0:
            return None
        with self._lock:
            now = self.clock()
            times = self._recent(key, now)
            if times is None or len(times) < limit:
                return None
            return max(1, math.ceil(times[-limit] + self.window_s - now))

    def failed(self, key: str) -> None:
        with self._lock:
            now = self.clock()
            times = self._recent(key, now)
            if times is None:
                times = self._failures[key] = deque(maxlen=1000)
            times.append(now)
            self._failures.move_to_end(key)
            while len(self._failures) > self.max_clients:
                self._failures.popitem(last=False)

    def reset(self) -> None:
        with self._lock:
            self._failures.clear()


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
    from backend import deps
    from backend.schemas import ErrorOut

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
            if deps.require_write in calls:
                codes += ["401", "403", "429"]
            elif deps.require_read in calls:
                codes += ["401", "429"]
            if calls & {deps.get_session, deps.require_read, deps.require_write}:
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
