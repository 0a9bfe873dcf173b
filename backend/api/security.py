"""What every response and every request goes through, whatever the route: security headers,
request-body limits, CORS (closed unless configured) and the rate limit on failed sign-ins.

- :class:`SecurityHeaders` adds ``X-Content-Type-Options: nosniff``, ``Referrer-Policy:
  no-referrer`` and ``X-Frame-Options: DENY`` to every response and a Content-Security-Policy to
  every HTML one, each only where the route did not set it already (the dashboard's routes set
  their own, and so do the API docs of :mod:`backend.api.docs`). HTML gets :data:`STRICT_CSP`
  (only ``'self'``).
- :class:`BodyLimit` refuses a request body above its limit with 413 before the route sees it
  (declared ``Content-Length``) or as soon as the streamed body passes it (chunked): uploads may
  be ``max_upload_bytes`` plus multipart overhead, every other body :data:`MAX_JSON_BODY`. The
  message states the configured limit (:func:`too_large`), never the overhead.
- :func:`install_cors` adds CORS only for the configured ``cors_origins``; without them no
  response carries ``Access-Control-Allow-Origin`` and a browser on another site cannot read any.
- :class:`FailureLimiter` counts requests whose bearer token is unknown or revoked, and
  sign-ins with a wrong name or password (POST /api/v1/auth/login), per client address, in a
  moving window of one minute; past ``auth_failures_per_minute`` such requests get 429 with
  ``Retry-After`` until the oldest failure is a minute old. A valid token is looked up first and
  always accepted, so no one is refused for someone else's failures; a request without a token
  is not a guess and is not counted. A sign-in from an address past the limit is refused before
  its password is checked. :func:`client_address` is the address counted: the peer's, or, from a
  configured trusted proxy only, the forwarded one.
"""

from __future__ import annotations

import ipaddress
import json
import math
import time
from collections.abc import Awaitable, Callable, Iterable, MutableMapping
from dataclasses import dataclass
from typing import Any

from fastapi import FastAPI
from fastapi.middleware.cors import CORSMiddleware
from limits import RateLimitItemPerMinute
from limits.storage import MemoryStorage
from limits.strategies import MovingWindowRateLimiter
from starlette.exceptions import HTTPException

Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]
ASGIApp = Callable[[Scope, Receive, Send], Awaitable[None]]
IPNetwork = ipaddress.IPv4Network | ipaddress.IPv6Network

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


def too_large(what: str, limit: int) -> str:
    """The 413's message: the limit as configured (an upload's is the file's size, whatever
    the multipart overhead the request may add), in bytes and MB as docs/api.md states it."""
    size = f"{limit:,} bytes" + (f" ({limit / 1e6:g} MB)" if limit >= 1_000_000 else "")
    return f"the {what} is larger than the limit of {size}"


@dataclass(frozen=True)
class BodyCap:
    """How large a request body may be: ``allowed`` bytes, refused with ``detail``."""

    allowed: int
    detail: str


class _TooLarge(HTTPException):
    def __init__(self, cap: BodyCap) -> None:
        super().__init__(413, detail=cap.detail)


class BodyLimit:
    """413 for a request body above ``limit(scope).allowed`` bytes, declared or streamed."""

    def __init__(self, app: ASGIApp, limit: Callable[[Scope], BodyCap]) -> None:
        self.app = app
        self.limit = limit

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["method"] in ("GET", "HEAD", "OPTIONS"):
            await self.app(scope, receive, send)
            return
        cap = self.limit(scope)
        declared = _content_length(scope)
        if declared is not None and declared > cap.allowed:
            await _send_413(send, cap)
            return
        seen = 0
        exceeded = False
        started = False

        async def counting_receive() -> Message:
            nonlocal seen, exceeded
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > cap.allowed:
                    exceeded = True
                    raise _TooLarge(cap)
            return message

        async def guarded_send(message: Message) -> None:
            nonlocal started
            if exceeded:  # whatever the route made of the cut-off body, the answer is 413
                if message["type"] == "http.response.start" and not started:
                    started = True
                    await _send_413(send, cap)
                return
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        try:
            await self.app(scope, counting_receive, guarded_send)
        except _TooLarge:
            if not started:
                await _send_413(send, cap)


def _content_length(scope: Scope) -> int | None:
    for name, value in scope.get("headers", []):
        if name.lower() == b"content-length":
            text = value.decode("latin-1").strip()
            return int(text) if text.isdigit() else None
    return None


async def _send_413(send: Send, cap: BodyCap) -> None:
    body = json.dumps({"detail": cap.detail}).encode()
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
    Authorization header; a person's session cookie is for this site only, so credentials are
    not allowed (another site's page never reads an answer made with the cookie)."""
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
    """Requests with an unknown or revoked token per client address, in a moving window of one
    minute: ``limits``' moving-window strategy in memory (thread-safe; the sync dependencies
    run in a thread pool; an address's entries expire with its window). ``clock`` must be the
    clock ``limits`` uses (``time.time``); tests replace both."""

    NAMESPACE = "auth-failures"

    def __init__(self, clock: Callable[[], float] = time.time) -> None:
        self.clock = clock
        self._storage = MemoryStorage()
        self._limiter = MovingWindowRateLimiter(self._storage)

    def failed(self, key: str, limit: int) -> int | None:
        """Count one failure of ``key``: None while ``key`` has at most ``limit`` in the last
        minute (``limit`` 0: no limit), else the seconds until it may fail again (and this
        failure is not counted)."""
        if limit <= 0:
            return None
        item = RateLimitItemPerMinute(limit)
        if self._limiter.hit(item, self.NAMESPACE, key):
            return None
        stats = self._limiter.get_window_stats(item, self.NAMESPACE, key)
        # ``reset_time`` is the oldest failure's age of a minute, which still counts
        return max(1, math.floor(stats.reset_time - self.clock()) + 1)

    def waiting(self, key: str, limit: int) -> int | None:
        """None while ``key`` may fail once more, else the seconds until it may (counting
        nothing): a sign-in with a password is refused before it is checked, so that an
        address past the limit learns nothing from its guesses."""
        if limit <= 0:
            return None
        item = RateLimitItemPerMinute(limit)
        if self._limiter.test(item, self.NAMESPACE, key):
            return None
        stats = self._limiter.get_window_stats(item, self.NAMESPACE, key)
        return max(1, math.floor(stats.reset_time - self.clock()) + 1)

    def reset(self) -> None:
        self._storage.reset()


def _networks(proxies: Iterable[str]) -> list[IPNetwork]:
    return [ipaddress.ip_network(p, strict=False) for p in proxies]


def _address(text: str) -> ipaddress.IPv4Address | ipaddress.IPv6Address | None:
    try:
        return ipaddress.ip_address(text)
    except ValueError:
        return None


def _node(value: str) -> str:
    """One hop of ``Forwarded: for=`` or ``X-Forwarded-For`` without quotes, brackets or port:
    ``"[2001:db8::1]:4711"`` -> ``2001:db8::1``, ``192.0.2.1:80`` -> ``192.0.2.1``; a name
    that is no address (``unknown``, ``_hidden``) is kept as it is."""
    node = value.strip().strip('"').strip()
    if node.startswith("["):
        return node[1:].split("]", 1)[0]
    if node.count(":") == 1:  # IPv4 with a port (a bare IPv6 address has several colons)
        return node.split(":", 1)[0]
    return node


def forwarded_chain(headers: Iterable[tuple[str, str]]) -> list[str]:
    """The addresses a request passed, client first, from ``Forwarded`` (RFC 7239) if present,
    else from ``X-Forwarded-For``; ``headers``: (lower-case name, value) pairs."""
    pairs = list(headers)
    forwarded = [v for k, v in pairs if k == "forwarded"]
    if forwarded:
        hops = []
        for value in forwarded:
            for element in value.split(","):
                for param in element.split(";"):
                    name, _, node = param.partition("=")
                    if name.strip().lower() == "for" and node.strip():
                        hops.append(_node(node))
        return hops
    return [
        _node(hop)
        for k, v in pairs
        if k == "x-forwarded-for"
        for hop in v.split(",")
        if hop.strip()
    ]


def client_address(
    peer: str | None, headers: Iterable[tuple[str, str]], trusted_proxies: Iterable[str]
) -> str:
    """The address a request comes from: the peer's, unless the peer is one of the trusted
    proxies (addresses or CIDR networks); then the forwarded chain is read from the right, and
    the first hop that is not a trusted proxy is the client. Forwarded headers from anyone else
    are ignored, so a client cannot choose its own address."""
    nets = _networks(trusted_proxies)

    def trusted(hop: str) -> bool:
        ip = _address(hop)
        return ip is not None and any(ip in net for net in nets)

    if peer is None:
        return "unknown"
    if not nets or not trusted(peer):
        return peer
    hops = forwarded_chain(headers)
    for hop in reversed(hops):
        if not trusted(hop):
            return hop
    return hops[0] if hops else peer
