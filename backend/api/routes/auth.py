"""Signing in and out (people's accounts of ``ccmpc user``) and who the caller is.

A sign-in sets the session cookie (HttpOnly, SameSite=Strict, Secure over https or with
``[accounts] cookie_secure = true``) and answers the session's CSRF token, which every unsafe
request with the cookie must send as ``X-CSRF-Token`` (backend.api.deps). Machines use bearer
tokens and never the cookie.
"""

from __future__ import annotations

import json
from datetime import datetime, timedelta
from typing import Any, Literal

from fastapi import APIRouter, HTTPException, Request, Response, status
from pydantic import BaseModel, Field, ValidationError
from starlette.concurrency import run_in_threadpool
from starlette.exceptions import HTTPException as StarletteHTTPException

from backend.api.deps import (
    SESSION_COOKIE,
    SESSION_ENDED,
    Reader,
    client_of,
    cross_site,
    session_principal,
)
from backend.api.schemas import ErrorOut, WhoAmI
from backend.config import Settings
from backend.services import users

router = APIRouter(tags=["auth"])
WRONG = "wrong name or password"


class LoginRequest(BaseModel):
    name: str = Field(min_length=1, max_length=64)
    password: str = Field(min_length=1, max_length=1024)


class LoginOut(BaseModel):
    name: str
    role: Literal["read", "operate", "admin"]
    scope: Literal["read", "operate", "write"]
    csrf_token: str = Field(description="send as X-CSRF-Token with every POST, PUT, DELETE")
    expires_at: datetime = Field(description="the session's absolute end (idle ends it sooner)")


async def _credentials(request: Request) -> LoginRequest:
    ctype = request.headers.get("content-type", "").split(";")[0].strip().lower()
    try:
        if ctype in ("application/x-www-form-urlencoded", "multipart/form-data"):
            try:
                form = await request.form(max_files=0, max_fields=10)
            except StarletteHTTPException as exc:  # too many fields, a file, a broken body
                raise ValueError(exc.detail) from exc
            data: Any = {k: v for k, v in form.items() if isinstance(v, str)}
        else:
            data = json.loads(await request.body() or b"null")
        return LoginRequest.model_validate(data)
    except (ValueError, ValidationError) as exc:  # json's errors are ValueErrors
        raise HTTPException(
            status.HTTP_422_UNPROCESSABLE_CONTENT,
            detail=f"a sign-in needs `name` and `password` (JSON or a form): {_why(exc)}",
        ) from exc


def _why(exc: Exception) -> str:
    """What was wrong with a sign-in's body, in one line (never the values sent)."""
    if isinstance(exc, ValidationError):
        return "; ".join(
            f"{'.'.join(map(str, e['loc'])) or 'body'}: {e['msg']}" for e in exc.errors()
        )
    return str(exc).splitlines()[0][:200] if str(exc) else type(exc).__name__


def _secure(request: Request, settings: Settings) -> bool:
    mode = settings.accounts.cookie_secure
    return request.url.scheme == "https" if mode == "auto" else bool(mode)


def _too_many(wait: int, what: str) -> HTTPException:
    return HTTPException(
        status.HTTP_429_TOO_MANY_REQUESTS,
        detail=f"{what}; retry in {wait} s",
        headers={"Retry-After": str(wait)},
    )


_CREDENTIALS = LoginRequest.model_json_schema()


@router.post(
    "/auth/login",
    response_model=LoginOut,
    responses={
        401: {"model": ErrorOut, "description": "wrong name or password"},
        403: {"model": ErrorOut, "description": "from another site"},
        422: {"model": ErrorOut, "description": "no name or password"},
        429: {"model": ErrorOut, "description": "too many failures: address or account"},
    },
    openapi_extra={
        "requestBody": {
            "required": True,
            "content": {
                "application/json": {"schema": _CREDENTIALS},
                "application/x-www-form-urlencoded": {"schema": _CREDENTIALS},
            },
        }
    },
)
async def login(request: Request, response: Response) -> LoginOut:
    """Sign a person in (JSON or form: `name`, `password`): sets the session cookie. Failures
    count per client address (the failed sign-in limit) and per account (`[accounts]
    lock_after` in a row lock it for `lock_s`)."""
    settings: Settings = request.app.state.settings
    why = cross_site(request)
    if why is not None:
        raise HTTPException(
            status.HTTP_403_FORBIDDEN, detail=f"no sign-in from another site ({why})"
        )
    creds = await _credentials(request)
    limiter = request.app.state.auth_limiter
    client = client_of(request)
    per_minute = settings.auth_failures_per_minute
    wait = limiter.waiting(client, per_minute)
    if wait is not None:
        raise _too_many(wait, "too many failed sign-ins from this address")

    def check() -> users.Login:
        with request.app.state.sessions.begin() as session:
            return users.login(session, creds.name, creds.password, settings.accounts)

    got = await run_in_threadpool(check)  # argon2 takes tens of milliseconds
    if got.locked_s:
        raise _too_many(got.locked_s, "this account is locked after repeated failed sign-ins")
    if got.principal is None or got.session_id is None:
        wait = limiter.failed(client, per_minute)
        if wait is not None:
            raise _too_many(wait, "too many failed sign-ins from this address")
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, detail=WRONG)
    max_age = int(settings.accounts.session_max_s)
    response.set_cookie(
        SESSION_COOKIE,
        got.session_id,
        max_age=max_age,
        path="/",
        httponly=True,
        secure=_secure(request, settings),
        samesite="strict",
    )
    response.headers["Cache-Control"] = "no-store"
    p = got.principal
    return LoginOut(
        name=p.name,
        role=p.role,
        scope=p.scope,
        csrf_token=p.csrf or "",
        expires_at=users.now() + timedelta(seconds=max_age),
    )


@router.post(
    "/auth/logout",
    status_code=204,
    responses={403: {"model": ErrorOut, "description": "without the CSRF token"}},
)
def logout(request: Request, response: Response) -> Response:
    """End the caller's session (its cookie is cleared); nothing to do without one. Needs the
    session's X-CSRF-Token while the session lasts."""
    session_id = request.cookies.get(SESSION_COOKIE)
    if session_id:
        try:
            session_principal(request, session_id, None)  # from this site, with the CSRF token
        except HTTPException as exc:
            if exc.detail != SESSION_ENDED:
                raise
        else:
            with request.app.state.sessions.begin() as session:
                users.logout(session, session_id)
    out = Response(status_code=204)
    out.delete_cookie(SESSION_COOKIE, path="/", httponly=True, samesite="strict")
    return out


@router.get("/auth/me", response_model=WhoAmI)
def whoami(principal: Reader, request: Request) -> WhoAmI:
    """Who the caller is and what it may do (the dashboard hides writes for reads): a machine's
    token, a signed-in person (with the session's CSRF token) or anonymous (reads open)."""
    return WhoAmI(
        name=principal.name,
        kind=principal.kind,
        by=principal.by,
        scope=principal.scope,
        role=principal.role,
        token_id=principal.token_id,
        csrf_token=principal.csrf,
        reads_open=bool(request.app.state.settings.reads_open),
    )
