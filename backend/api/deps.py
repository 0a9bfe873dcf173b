"""Dependencies shared by the routes: the session, the settings, the runner, the caller, and the
query parameters several routes share."""

from __future__ import annotations

import hmac
from collections.abc import AsyncIterator
from typing import Annotated, Any
from urllib.parse import urlsplit

from fastapi import Depends, HTTPException, Path, Query, Request, status
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy.orm import Session, sessionmaker

from backend.api.schemas import MAX_ID
from backend.api.security import MULTIPART_OVERHEAD, client_address, too_large
from backend.config import Settings
from backend.ingest import Ingestor
from backend.jobs import JobRunner
from backend.services import tokens as auth
from backend.services import users
from backend.services.errors import Invalid
from backend.services.networks import Networks
from backend.vocabulary import Status
from solver.network import Network

# ids, offsets and id filters are bounded by SQLite's largest integer (a larger one cannot even
# be sent to the database)
IdPath = Annotated[int, Path(ge=1, le=MAX_ID)]
OffsetQuery = Annotated[int, Query(ge=0, le=MAX_ID)]
Offset = OffsetQuery
Limit = Annotated[int, Query(ge=1, le=500)]
StatusQuery = Annotated[Status | None, Query(alias="status")]

#: the 401 for a token this server does not know: what to check, naming nothing of the server
UNKNOWN_TOKEN = (
    "unknown or revoked token: tokens are kept per database, and this server accepts only "
    "those created in the database it was started with (`ccmpc token create --db DB`, with "
    "DB the file given to `ccmpc serve --db`)"
)
bearer = HTTPBearer(auto_error=False, description="a token from `ccmpc token create`")


# The dependencies that only look something up are ``async def``: FastAPI runs a plain ``def``
# dependency in its thread pool, one thread hop (and a wake-up of the event loop) each, which a
# busy CPU makes cost milliseconds per request (docs/benchmarks.md, issue 30). The session is
# opened and closed on the event loop too (no database round trip: the connection is taken on
# first use, in the route's thread, and closing it returns it to the pool).


async def get_session(request: Request) -> AsyncIterator[Session]:
    with request.app.state.sessions() as session:
        yield session


async def get_sessions(request: Request) -> sessionmaker[Session]:
    """The session factory itself (for a route that must not fail when the database does)."""
    return request.app.state.sessions


async def get_settings(request: Request) -> Settings:
    return request.app.state.settings


async def get_runner(request: Request) -> JobRunner:
    return request.app.state.runner


async def get_network(request: Request) -> Network:
    return request.app.state.network


async def get_networks(request: Request) -> Networks:
    return request.app.state.networks


async def get_ingestor(request: Request) -> Ingestor:
    return request.app.state.ingestor


SessionDep = Annotated[Session, Depends(get_session)]
SessionMakerDep = Annotated[sessionmaker[Session], Depends(get_sessions)]
SettingsDep = Annotated[Settings, Depends(get_settings)]
RunnerDep = Annotated[JobRunner, Depends(get_runner)]
NetworkDep = Annotated[Network, Depends(get_network)]
NetworksDep = Annotated[Networks, Depends(get_networks)]
#: ``?network=NAME`` of an upload or a list (None: the default network, or every network)
NetworkQuery = Annotated[
    str | None, Query(max_length=255, description="a network's name (GET /api/v1/networks)")
]
IngestorDep = Annotated[Ingestor, Depends(get_ingestor)]
Credentials = Annotated[HTTPAuthorizationCredentials | None, Depends(bearer)]


#: the session cookie of a signed-in person (POST /api/v1/auth/login) and the header that an
#: unsafe request with it must carry: the session's CSRF token (from the login or GET /auth/me)
SESSION_COOKIE = "ccmpc_session"
CSRF_HEADER = "X-CSRF-Token"
SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
SESSION_ENDED = (
    "the session has ended (signed out, idle too long, expired or disabled): sign in again"
)


def cross_site(request: Request) -> str | None:
    """Why a browser's request comes from another site (None: it does not): ``Sec-Fetch-Site``
    other than same-origin or none (typed or bookmarked), or an ``Origin`` whose host is not
    the one the request was sent to (``Host``; ``Origin: null`` included). A session cookie
    never authorizes such a request."""
    site = request.headers.get("sec-fetch-site")
    if site is not None and site not in ("same-origin", "none"):
        return f"Sec-Fetch-Site is {site}"
    origin = request.headers.get("origin")
    if origin is not None:
        # the host (and port) the browser asked for; not the scheme, which a proxy that
        # terminates TLS changes (https outside, http here)
        host = request.headers.get("host", request.url.netloc).lower()
        if urlsplit(origin.strip()).netloc.lower() != host:
            return f"Origin {origin} is not this server's"
    return None


def session_principal(request: Request, session_id: str, needed: str | None) -> auth.Principal:
    """The person of a session cookie, checked: from this site only, the CSRF token on unsafe
    methods, the role's scope for ``needed`` (None: any)."""
    settings: Settings = request.app.state.settings
    why = cross_site(request)
    if why is not None:
        raise HTTPException(
            status.HTTP_403_FORBIDDEN,
            detail=f"a session cookie is not accepted from another site ({why})",
        )
    with request.app.state.sessions.begin() as session:
        principal = users.verify_session(session, session_id, settings.accounts)
    if principal is None:
        raise HTTPException(
            status.HTTP_401_UNAUTHORIZED,
            detail=SESSION_ENDED,
            headers={"WWW-Authenticate": "Bearer"},
        )
    if request.method not in SAFE_METHODS:
        sent = request.headers.get(CSRF_HEADER, "")
        if not (principal.csrf and hmac.compare_digest(sent.encode(), principal.csrf.encode())):
            raise HTTPException(
                status.HTTP_403_FORBIDDEN,
                detail=f"a {request.method} with a session cookie needs the {CSRF_HEADER} "
                "header with the session's CSRF token (from the login, or GET /api/v1/auth/me)",
            )
    if needed is not None and not principal.allows(needed):
        raise HTTPException(
            status.HTTP_403_FORBIDDEN,
            detail=f"user {principal.name!r} (role {principal.role}) has {principal.scope} "
            f"scope; this needs {needed}",
        )
    return principal


def _principal(
    request: Request, creds: HTTPAuthorizationCredentials | None, needed: str
) -> auth.Principal:
    settings: Settings = request.app.state.settings
    if creds is None:
        session_id = request.cookies.get(SESSION_COOKIE)
        if session_id:
            return session_principal(request, session_id, needed)
        if needed == "read" and settings.reads_open:
            return auth.Principal(None, "anonymous", "read", kind="anonymous")
        raise HTTPException(
            status.HTTP_401_UNAUTHORIZED,
            detail=f"a bearer token with {needed} scope (or a person's session: sign in) is "
            "required",
            headers={"WWW-Authenticate": "Bearer"},
        )
    with request.app.state.sessions() as session:
        principal = auth.verify(session, creds.credentials)
    if principal is None:
        # a valid token is never refused: only requests with an unknown one are counted, per
        # client address (behind a trusted proxy: the forwarded one)
        limiter = getattr(request.app.state, "auth_limiter", None)
        if limiter is not None:
            wait = limiter.failed(client_of(request), settings.auth_failures_per_minute)
            if wait is not None:
                raise HTTPException(
                    status.HTTP_429_TOO_MANY_REQUESTS,
                    detail="too many requests with an unknown or revoked token from this "
                    f"address; retry in {wait} s",
                    headers={"Retry-After": str(wait)},
                )
        raise HTTPException(
            status.HTTP_401_UNAUTHORIZED,
            detail=UNKNOWN_TOKEN,
            headers={"WWW-Authenticate": 'Bearer error="invalid_token"'},
        )
    if not principal.allows(needed):
        raise HTTPException(
            status.HTTP_403_FORBIDDEN,
            detail=f"token {principal.name!r} has {principal.scope} scope; this needs {needed}",
        )
    return principal


def client_of(request: Request) -> str:
    """The client address the failed sign-in limiter counts (behind a trusted proxy: the
    forwarded one)."""
    return client_address(
        request.client.host if request.client is not None else None,
        request.headers.items(),  # every header, repeated ones too
        request.app.state.settings.trusted_proxies,
    )


def require_read(request: Request, creds: Credentials) -> auth.Principal:
    return _principal(request, creds, "read")


def require_write(request: Request, creds: Credentials) -> auth.Principal:
    return _principal(request, creds, "write")


def require_observe(request: Request, creds: Credentials) -> auth.Principal:
    return _principal(request, creds, "observe")


def require_operate(request: Request, creds: Credentials) -> auth.Principal:
    return _principal(request, creds, "operate")


def require_forecast(request: Request, creds: Credentials) -> auth.Principal:
    return _principal(request, creds, "forecast")


Reader = Annotated[auth.Principal, Depends(require_read)]
Writer = Annotated[auth.Principal, Depends(require_write)]
Observer = Annotated[auth.Principal, Depends(require_observe)]  # posts observations
Operator = Annotated[auth.Principal, Depends(require_operate)]  # acknowledges, overrides
Forecaster = Annotated[auth.Principal, Depends(require_forecast)]  # uploads forecasts


def problems_error(problems: list[dict[str, Any]], where: str = "body") -> HTTPException:
    """422 in FastAPI's shape (``detail`` is a list with ``loc`` and ``msg``), plus the row,
    column or field each problem names; the same body as a service's
    :class:`~backend.services.errors.Invalid` (for errors found before a service is called)."""
    detail = Invalid.of(problems, where, "").detail()
    return HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, detail=detail)


async def read_upload(request: Request, limit: int) -> tuple[bytes, str, str]:
    """An uploaded file, sent as the body or as the ``file`` field of a multipart form:
    (bytes, media type, file name; "" when sent as the body). 413 past ``limit`` bytes, as
    soon as the header or the bytes read say so."""
    too_big = HTTPException(
        status.HTTP_413_CONTENT_TOO_LARGE,
        detail=too_large("upload", limit),
    )
    length = request.headers.get("content-length")
    ctype = request.headers.get("content-type", "")
    overhead = MULTIPART_OVERHEAD if ctype.startswith("multipart/") else 0
    if length is not None and length.isdigit() and int(length) > limit + overhead:
        raise too_big
    if ctype.startswith("multipart/form-data"):
        try:
            form = await request.form(max_files=1, max_fields=10)
        except Exception as exc:
            raise HTTPException(422, detail=f"cannot read the multipart body: {exc}") from exc
        file = form.get("file")
        if file is None or isinstance(file, str):
            raise problems_error(
                [{"msg": "a multipart upload needs a `file` field", "field": "file"}]
            )
        data = await file.read(limit + 1)
        if len(data) > limit:
            raise too_big
        return data, file.content_type or "", file.filename or ""
    chunks: list[bytes] = []
    size = 0
    async for chunk in request.stream():
        size += len(chunk)
        if size > limit:
            raise too_big
        chunks.append(chunk)
    return b"".join(chunks), ctype.split(";")[0].strip(), ""
