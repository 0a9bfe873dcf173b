"""Access: every write refuses no token and a read token, enumerated from the app's
routes; every route refuses every scope too small for it (observe, operate too), the
scope each needs read from its dependencies; tokens compared in constant time and never logged;
CORS closed unless configured; security headers on every response; failed sign-ins rate limited
per client address."""

from __future__ import annotations

import logging
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import limits.storage.memory
import pytest
from fastapi import FastAPI
from fastapi.responses import HTMLResponse
from fastapi.testclient import TestClient
from pydantic import ValidationError

from backend.api import deps
from backend.api.docs import api_routes
from backend.api.security import (
    STRICT_CSP,
    FailureLimiter,
    SecurityHeaders,
    client_address,
)
from backend.config import Settings, load_settings
from backend.services import tokens as auth
from tests.backend.conftest import Api, _tokens, forecast_bytes, make_settings

V1 = "/api/v1"
WRITE_METHODS = {"POST", "PUT", "PATCH", "DELETE"}
BASE_HEADERS = {
    "x-content-type-options": "nosniff",
    "referrer-policy": "no-referrer",
    "x-frame-options": "DENY",
}


def _url(path_format: str) -> str:
    """A concrete URL for a route: every path parameter filled with 1."""
    return re.sub(r"\{[^}]+\}", "1", path_format)


def _routes(app: FastAPI) -> list[tuple[str, str, Any]]:
    out = []
    for route in api_routes(app):
        for method in sorted(route.methods):
            out.append((method, route.path_format, route))
    return out


# --- every route, enumerated ----------------------------------------------------------------------


def test_enumeration_covers_every_documented_operation(api: Api) -> None:
    """The enumeration below is only as good as its list of routes: it must hold every operation
    of the OpenAPI document (and the undocumented dashboard routes)."""
    listed = {(m, p) for m, p, _ in _routes(api.app)}
    documented = {
        (method.upper(), path)
        for path, ops in api.client.get("/openapi.json").json()["paths"].items()
        for method in ops
    }
    assert documented <= listed, documented - listed
    writes = {(m, p) for m, p in listed if m in WRITE_METHODS}
    assert {
        ("POST", f"{V1}/forecasts"),
        ("POST", f"{V1}/plans"),
        ("POST", f"{V1}/runs"),
        ("POST", f"{V1}/sweeps"),
        ("POST", f"{V1}/jobs/{{job_id}}/cancel"),
        ("POST", f"{V1}/sweeps/{{sweep_id}}/cancel"),
        ("POST", f"{V1}/ingestions/{{source}}/run"),
        *SIGN_IN,
    } <= writes


#: the only writes open to anyone: signing in and out (a person has no token yet)
SIGN_IN = {("POST", f"{V1}/auth/login"), ("POST", f"{V1}/auth/logout")}


def test_every_write_route_refuses_no_token_and_a_read_token(api: Api) -> None:
    writes = [(m, p) for m, p, r in _routes(api.app) if m in WRITE_METHODS]
    assert writes
    # signing in and out need no token: a sign-in without a name and password is 422, a
    # wrong one 401; a sign-out without a session has nothing to do
    assert {(m, p) for m, p, r in _routes(api.app) if m in WRITE_METHODS and not _needs(r)} == (
        SIGN_IN
    )
    assert api.client.post(f"{V1}/auth/login", json={}).status_code == 422
    wrong = api.client.post(f"{V1}/auth/login", json={"name": "x", "password": "y"})
    assert wrong.status_code == 401
    assert api.client.post(f"{V1}/auth/logout").status_code == 204
    for method, path in writes:
        if (method, path) in SIGN_IN:
            continue
        url = _url(path)
        none = api.client.request(method, url, json={})
        assert none.status_code == 401, (method, path, none.status_code, none.text)
        assert none.headers["www-authenticate"].startswith("Bearer")
        read = api.client.request(method, url, json={}, headers=api.read)
        assert read.status_code == 403, (method, path, read.status_code, read.text)
    assert api.count("forecasts") == 0 and api.count("runs") == 0 and api.count("sweeps") == 0


def test_every_api_read_refuses_no_token(api: Api) -> None:
    """Reads need a token too (unless --reads-open), all but the health checks."""
    reads = [
        (m, p)
        for m, p, _ in _routes(api.app)
        if m == "GET" and p.startswith(V1) and not p.startswith(f"{V1}/health")
    ]
    assert len(reads) >= 15
    for method, path in reads:
        r = api.client.request(method, _url(path))
        assert r.status_code == 401, (method, path, r.status_code)


# --- every route, every scope ---------------------------------------------------------

#: the scope each guard of backend.api.deps needs
GUARDS = {
    deps.require_read: "read",
    deps.require_write: "write",
    deps.require_observe: "observe",
    deps.require_operate: "operate",
    deps.require_forecast: "forecast",
}
#: the only writes below "write": what a SCADA gateway and an operator may do
OBSERVE_WRITES = {("POST", f"{V1}/observations")}
FORECAST_WRITES = {("POST", f"{V1}/forecasts")}
OPERATE_WRITES = {
    ("POST", f"{V1}/alarms/{{alarm_id}}/acknowledge"),
    ("POST", f"{V1}/operations/applied"),
    ("POST", f"{V1}/operations/overrides"),
    ("DELETE", f"{V1}/operations/overrides/{{override_id}}"),
}


def _needs(route: Any) -> set[str]:
    """The scopes a route's guards need (its dependencies, walked to the bottom)."""
    out: set[str] = set()
    stack = [route.dependant]
    while stack:
        dep = stack.pop()
        if dep.call in GUARDS:
            out.add(GUARDS[dep.call])
        stack.extend(dep.dependencies)
    return out


def _scoped(api: Api) -> dict[str, dict[str, str]]:
    with api.app.state.sessions.begin() as s:
        return {
            scope: {"Authorization": f"Bearer {auth.create_token(s, scope, scope)[1]}"}
            for scope in auth.SCOPES
        }


def _signed_in(api: Api, role: str) -> tuple[TestClient, dict[str, str]]:
    """A browser of a person with ``role``: a client holding the session cookie, and the
    headers of its unsafe requests (the session's CSRF token)."""
    from backend.services import users

    with api.app.state.sessions.begin() as s:
        users.add_user(s, f"person-{role}", role, "a long password", "cli:test")
    client = TestClient(api.app)
    r = client.post(
        f"{V1}/auth/login", json={"name": f"person-{role}", "password": "a long password"}
    )
    assert r.status_code == 200, r.text
    return client, {"X-CSRF-Token": r.json()["csrf_token"]}


def test_every_route_refuses_every_scope_too_small(api: Api) -> None:
    """Each route, with each scope, and with the session of a person of each role: refused
    (403) unless the scope (the role's scope) grants what the route's guard needs; when it
    does, the guard lets it through (a bad body or an unknown id answers, not 401/403). New
    routes are walked as they are added."""
    from backend.services.users import ROLES

    tokens = _scoped(api)
    guarded = [(m, p, _needs(r)) for m, p, r in _routes(api.app) if _needs(r)]
    assert len(guarded) >= 25
    callers = {scope: (api.client, headers) for scope, headers in tokens.items()}
    callers |= {f"role {role}": _signed_in(api, role) for role in ROLES}
    scope_of = {caller: ROLES.get(caller[5:], caller) for caller in callers}
    allowed: dict[str, set[tuple[str, str]]] = {caller: set() for caller in callers}
    for method, path, needs in guarded:
        assert len(needs) == 1, (method, path, needs)  # one guard per route
        [need] = needs
        for caller, (client, headers) in callers.items():
            scope = scope_of[caller]
            # valid JSON (a body that does not parse is refused before any guard) that no
            # route's model accepts: an allowed write fails validation instead of acting
            r = client.request(method, _url(path), json=[], headers=headers)
            if need in auth.GRANTS[scope]:
                allowed[caller].add((method, path))
                assert r.status_code not in (401, 403), (caller, method, path, r.text)
            else:
                assert r.status_code == 403, (caller, method, path, r.status_code, r.text)
                assert f"has {scope} scope; this needs {need}" in r.json()["detail"]
    # a person is allowed exactly what a token of the role's scope is
    for role, scope in ROLES.items():
        assert allowed[f"role {role}"] == allowed[scope], role
    writes = {scope: {x for x in got if x[0] in WRITE_METHODS} for scope, got in allowed.items()}
    # observe: observations only, and no read at all; forecast: forecast uploads only
    assert allowed["observe"] <= OBSERVE_WRITES, allowed["observe"]
    assert allowed["forecast"] == FORECAST_WRITES, allowed["forecast"]
    # operate: every read, and of the writes only acknowledging, applied settings, overrides
    assert writes["operate"] <= OPERATE_WRITES, writes["operate"] - OPERATE_WRITES
    assert ("POST", f"{V1}/alarms/{{alarm_id}}/acknowledge") in writes["operate"]
    reads = {x for x in allowed["write"] if x[0] == "GET"}
    assert allowed["read"] == reads and allowed["operate"] - writes["operate"] == reads
    # read: no write; write: everything
    assert writes["read"] == set()
    assert allowed["write"] == {(m, p) for m, p, _ in guarded}
    for table in ("forecasts", "runs", "sweeps", "alarms", "deliveries"):
        assert api.count(table) == 0, table


def test_a_forecast_token_uploads_forecasts_and_nothing_else(api: Api) -> None:
    """A forecasting system's token: its upload is stored (201); a run, the replay clock and
    a read are refused (403), and nothing else is stored."""
    headers = _scoped(api)["forecast"]
    up = api.client.post(
        f"{V1}/forecasts", content=forecast_bytes(), headers={**headers, "content-type": "text/csv"}
    )
    assert up.status_code == 201, up.text
    assert api.count("forecasts") == 1
    for method, url in (
        ("POST", f"{V1}/runs"),
        ("PUT", f"{V1}/clock"),
        ("GET", f"{V1}/forecasts"),
        ("POST", f"{V1}/observations"),
    ):
        r = api.client.request(method, url, json={}, headers=headers)
        assert r.status_code == 403, (method, url, r.status_code, r.text)
    assert api.count("runs") == 0


def test_tokens_of_the_new_scopes_from_the_command_line(tmp_path: Path) -> None:
    """``ccmpc token create --scope observe|operate|forecast``: a token the service accepts
    with exactly that scope."""
    from typer.testing import CliRunner

    import backend.cli as cli
    from storage.db import make_engine, session_factory

    db = tmp_path / "svc.db"
    for scope in ("observe", "operate", "forecast"):
        made = CliRunner().invoke(
            cli.app,
            [
                "token",
                "create",
                "--name",
                f"gw-{scope}",
                "--scope",
                scope,
                "--db",
                str(db),
                "--create",
            ],
        )
        assert made.exit_code == 0, made.output
        secret = made.stdout.strip()
        with session_factory(make_engine(f"sqlite:///{db}"))() as s:
            who = auth.verify(s, secret)
        assert who is not None and (who.name, who.scope) == (f"gw-{scope}", scope)
    bad = CliRunner().invoke(
        cli.app, ["token", "create", "--name", "x", "--scope", "admin", "--db", str(db)]
    )
    assert bad.exit_code == 2 and "admin" in bad.output


# --- tokens ---------------------------------------------------------------------------------------


def test_tokens_are_compared_as_hashes_in_constant_time(api: Api, monkeypatch) -> None:
    seen: list[tuple[str, str]] = []
    real = auth.hmac.compare_digest

    def spy(a: str, b: str) -> bool:
        seen.append((a, b))
        return real(a, b)

    monkeypatch.setattr(auth.hmac, "compare_digest", spy)
    secret = api.read["Authorization"].split()[1]
    with api.app.state.sessions() as s:
        assert auth.verify(s, secret) is not None
        assert auth.verify(s, secret + "x") is None  # unknown: no row, nothing to compare
    assert seen == [(auth.hash_token(secret), auth.hash_token(secret))]
    assert all(secret not in a and secret not in b for a, b in seen)


def test_no_token_appears_in_any_log(api: Api, caplog: pytest.LogCaptureFixture) -> None:
    """Requests with valid, wrong-scope, unknown and revoked tokens, succeeding and failing (201,
    403, 401, 404, 409, 422), with every logger at DEBUG and SQLAlchemy logging its statements
    and parameters: no secret is in any record."""
    bogus = "ccmpc_" + "A" * 43
    with api.app.state.sessions.begin() as s:
        row, revoked = auth.create_token(s, "soon-revoked", "write")
    with api.app.state.sessions.begin() as s:
        auth.revoke(s, row.id)
    secrets = [api.write["Authorization"][7:], api.read["Authorization"][7:], bogus, revoked]
    sql = logging.getLogger("sqlalchemy.engine")
    old = sql.level
    sql.setLevel(logging.DEBUG)
    try:
        with caplog.at_level(logging.DEBUG):
            up = api.post(f"{V1}/forecasts", files={"file": ("f.csv", forecast_bytes())})
            assert up.status_code == 201
            run = api.post(f"{V1}/runs", json={"controller": "static"})
            assert run.status_code == 202
            assert api.post(f"{V1}/runs", json={}, headers=api.read).status_code == 403
            assert (
                api.get(f"{V1}/runs", headers={"Authorization": f"Bearer {bogus}"}).status_code
                == 401
            )
            assert (
                api.get(f"{V1}/runs", headers={"Authorization": f"Bearer {revoked}"}).status_code
                == 401
            )
            assert api.get(f"{V1}/runs/999").status_code == 404
            job = run.json()["id"]
            assert api.post(f"{V1}/jobs/{job}/cancel").status_code == 200
            assert api.post(f"{V1}/jobs/{job}/cancel").status_code == 409
            assert api.post(f"{V1}/runs", json={"event": "nope"}).status_code == 422
            assert api.post(f"{V1}/forecasts", content=b"garbage").status_code == 422
    finally:
        sql.setLevel(old)
    assert len(caplog.records) > 10  # the statements were logged
    for record in caplog.records:
        text = " ".join(
            [record.getMessage(), repr(record.args), record.exc_text or "", str(record.msg)]
        )
        for secret in secrets:
            assert secret not in text, record


def test_uvicorn_access_log_has_no_headers() -> None:
    """The access log line is the client, the request line and the status: no header (so no
    Authorization) is in it. The real server's log is checked in test_rel_load."""
    from uvicorn.config import LOGGING_CONFIG

    fmt = LOGGING_CONFIG["formatters"]["access"]["fmt"]
    fields = set(re.findall(r"%\((\w+)\)", fmt))
    assert fields <= {"levelprefix", "client_addr", "request_line", "status_code"}, fmt


# --- failed sign-ins ------------------------------------------------------------------------------


class Clock:
    """The wall clock of the limiter and of ``limits``' memory storage, moved by hand."""

    def __init__(self) -> None:
        self.now = 1_000_000.0

    def __call__(self) -> float:
        return self.now

    def time(self) -> float:
        return self.now


@pytest.fixture
def clock(api: Api, monkeypatch: pytest.MonkeyPatch) -> Clock:
    c = Clock()
    monkeypatch.setattr(limits.storage.memory, "time", c)  # only that module's name
    api.app.state.auth_limiter.clock = c
    return c


BAD = {"Authorization": "Bearer ccmpc_wrong"}


def test_failed_sign_ins_are_rate_limited_per_address(api: Api, clock: Clock) -> None:
    limit = api.app.state.settings.auth_failures_per_minute
    assert limit == 20
    for _ in range(limit):
        assert api.get(f"{V1}/runs", headers=BAD).status_code == 401
        clock.now += 1.0
    blocked = api.get(f"{V1}/runs", headers=BAD)
    assert blocked.status_code == 429
    # a valid token from the same address is never refused for the failures
    assert api.get(f"{V1}/runs").status_code == 200
    assert api.post(f"{V1}/plans", json={}).status_code == 422  # a write goes through too
    assert blocked.headers["retry-after"] == "41"  # the first failure has left the window then
    assert api.get(f"{V1}/runs", headers=BAD).status_code == 429  # the guesses still wait
    # another address is not affected
    other = TestClient(api.app, client=("10.0.0.7", 4321))
    assert other.get(f"{V1}/runs", headers=api.read).status_code == 200
    assert other.get(f"{V1}/runs", headers=BAD).status_code == 401
    # no token at all is not a guess: it is answered 401 and not counted
    for _ in range(3 * limit):
        assert other.get(f"{V1}/runs").status_code == 401
    assert other.get(f"{V1}/runs", headers=BAD).status_code == 401
    # the window moves: once the oldest failures are a minute old, the address may try again
    clock.now += 39.5
    assert api.get(f"{V1}/runs", headers=BAD).status_code == 429  # not quite a minute
    clock.now += 1.0
    assert api.get(f"{V1}/runs", headers=BAD).status_code == 401  # counted again
    assert api.get(f"{V1}/runs", headers=BAD).status_code == 429


def test_an_unknown_token_is_told_where_tokens_come_from(api: Api, tmp_path: Path) -> None:
    """The 401 says the token is unknown and where a token for this server must be created
    , naming nothing of the server: not its database, not the token sent."""
    with api.app.state.sessions.begin() as s:
        row, revoked = auth.create_token(s, "gone", "read")
        auth.revoke(s, row.id)
    answers = [
        api.get(f"{V1}/runs", headers={"Authorization": f"Bearer {t}"})
        for t in ("ccmpc_wrong", revoked)
    ]
    for r in answers:
        assert r.status_code == 401
        assert r.headers["www-authenticate"] == 'Bearer error="invalid_token"'
        detail = r.json()["detail"]
        assert detail.startswith("unknown or revoked token: tokens are kept per database")
        assert "ccmpc token create --db" in detail and "ccmpc serve --db" in detail
        db = Path(api.app.state.settings.database)
        for secret in (str(tmp_path), db.name, "ccmpc_wrong", revoked, "gone"):
            assert secret not in detail
    assert answers[0].json() == answers[1].json()  # a revoked token looks like a guessed one


def test_rate_limit_can_be_turned_off(api: Api, clock: Clock) -> None:
    api.app.state.settings.auth_failures_per_minute = 0
    assert all(api.get(f"{V1}/runs", headers=BAD).status_code == 401 for _ in range(30))


def _via(api: Api, proxy: str, headers: dict[str, str]) -> Any:
    return TestClient(api.app, client=(proxy, 443), headers=headers)


@pytest.mark.parametrize(
    "forwarded",
    [
        lambda ip: {"X-Forwarded-For": f"{ip}, 10.1.2.3"},  # the client, then an inner proxy
        lambda ip: {"Forwarded": f'for="{ip}:4711";proto=https, for=10.1.2.3'},
    ],
    ids=["x-forwarded-for", "forwarded"],
)
def test_behind_a_trusted_proxy_each_client_is_counted_alone(
    api: Api, clock: Clock, forwarded: Any
) -> None:
    """Behind a reverse proxy every request comes from the proxy's address: one bad client
    must not lock everyone out. The forwarded address is used, from the trusted proxies only."""
    api.app.state.settings.trusted_proxies = ["10.0.0.0/8"]
    limit = api.app.state.settings.auth_failures_per_minute
    guesser = _via(api, "10.0.0.2", forwarded("203.0.113.5"))
    for _ in range(limit):
        assert guesser.get(f"{V1}/runs", headers=BAD).status_code == 401
    assert guesser.get(f"{V1}/runs", headers=BAD).status_code == 429
    neighbour = _via(api, "10.0.0.2", forwarded("198.51.100.7"))
    assert neighbour.get(f"{V1}/runs", headers=BAD).status_code == 401
    assert neighbour.get(f"{V1}/runs", headers=api.read).status_code == 200
    # the proxy's own address is not the one counted
    assert _via(api, "10.0.0.2", {}).get(f"{V1}/runs", headers=BAD).status_code == 401


def test_forwarded_headers_from_anyone_else_are_ignored(api: Api, clock: Clock) -> None:
    """Without trusted proxies (the default) a client cannot pick a new address per guess."""
    assert api.app.state.settings.trusted_proxies == []
    limit = api.app.state.settings.auth_failures_per_minute
    for k in range(limit):
        spoof = {"X-Forwarded-For": f"192.0.2.{k}", "Forwarded": f"for=192.0.2.{k}"}
        assert api.get(f"{V1}/runs", headers=BAD | spoof).status_code == 401
    assert api.get(f"{V1}/runs", headers=BAD | {"X-Forwarded-For": "192.0.2.99"}).status_code == 429
    # and a trusted list does not trust a peer outside it
    api.app.state.settings.trusted_proxies = ["10.0.0.0/8"]
    assert api.get(f"{V1}/runs", headers=BAD | {"X-Forwarded-For": "192.0.2.98"}).status_code == 429


@pytest.mark.parametrize(
    ("peer", "headers", "client"),
    [
        ("10.0.0.2", [], "10.0.0.2"),  # a trusted proxy without a header: itself
        ("10.0.0.2", [("x-forwarded-for", "1.2.3.4")], "1.2.3.4"),
        # a client's own X-Forwarded-For is kept by the proxy, which appends the real address
        ("10.0.0.2", [("x-forwarded-for", "6.6.6.6, 1.2.3.4")], "1.2.3.4"),
        (
            "10.0.0.2",
            [("x-forwarded-for", "6.6.6.6"), ("x-forwarded-for", "1.2.3.4, 10.9.9.9")],
            "1.2.3.4",
        ),
        ("10.0.0.2", [("forwarded", 'for="[2001:db8:cafe::17]:4711"')], "2001:db8:cafe::17"),
        ("10.0.0.2", [("forwarded", "for=192.0.2.60:80;proto=http;by=10.0.0.2")], "192.0.2.60"),
        # Forwarded wins over X-Forwarded-For; an obfuscated name is kept as it is
        ("10.0.0.2", [("x-forwarded-for", "1.2.3.4"), ("forwarded", "for=_gw1")], "_gw1"),
        ("10.0.0.2", [("x-forwarded-for", "10.0.0.9")], "10.0.0.9"),  # all trusted: the first
        ("192.0.2.1", [("x-forwarded-for", "1.2.3.4")], "192.0.2.1"),  # peer not trusted
        (None, [], "unknown"),
    ],
)
def test_client_address(peer: str | None, headers: list[tuple[str, str]], client: str) -> None:
    assert client_address(peer, headers, ["10.0.0.0/8", "2001:db8:1::/48"]) == client
    if peer is not None:
        assert client_address(peer, headers, []) == peer  # none trusted: the peer


def test_trusted_proxies_setting(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CCMPC_TRUSTED_PROXIES", '["10.0.0.1", "192.168.0.0/16", "::1"]')
    assert load_settings().trusted_proxies == ["10.0.0.1/32", "192.168.0.0/16", "::1/128"]
    monkeypatch.delenv("CCMPC_TRUSTED_PROXIES")
    assert Settings().trusted_proxies == []
    with pytest.raises(ValidationError, match="trusted_proxies: 'proxy.local' is not an IP"):
        Settings(trusted_proxies=["proxy.local"])


def test_the_limiter_window_and_its_memory(monkeypatch: pytest.MonkeyPatch) -> None:
    clock = Clock()
    monkeypatch.setattr(limits.storage.memory, "time", clock)
    lim = FailureLimiter(clock=clock)
    assert [lim.failed("a", 3) for _ in range(4)] == [None, None, None, 61]
    assert lim.failed("b", 3) is None  # per key
    clock.now += 59.5
    assert lim.failed("a", 3) == 1
    clock.now += 0.6
    assert lim.failed("a", 3) is None  # the first failure left the window
    assert lim.failed("a", 0) is None  # 0: no limit
    lim.reset()
    assert lim.failed("a", 1) is None and lim.failed("a", 1) == 61


# --- CORS -----------------------------------------------------------------------------------------


def test_cors_is_closed_by_default(api: Api) -> None:
    origin = {"Origin": "https://elsewhere.example"}
    r = api.get(f"{V1}/runs", headers=api.read | origin)
    assert r.status_code == 200 and "access-control-allow-origin" not in r.headers
    pre = api.client.options(
        f"{V1}/runs",
        headers=origin
        | {
            "Access-Control-Request-Method": "GET",
            "Access-Control-Request-Headers": "authorization",
        },
    )
    assert pre.status_code >= 400 and "access-control-allow-origin" not in pre.headers


@pytest.fixture
def cors_api(tmp_path: Path) -> Iterator[Api]:
    settings = make_settings(tmp_path, cors_origins=["https://ops.example.org"])
    from backend.app import create_app

    app = create_app(settings, start_jobs=False)
    with TestClient(app) as client:
        yield Api(client, *_tokens(app))


def test_cors_for_configured_origins_only(cors_api: Api) -> None:
    ok = {"Origin": "https://ops.example.org"}
    r = cors_api.get(f"{V1}/runs", headers=cors_api.read | ok)
    assert r.headers["access-control-allow-origin"] == "https://ops.example.org"
    assert "access-control-allow-credentials" not in r.headers
    pre = cors_api.client.options(
        f"{V1}/runs",
        headers=ok
        | {
            "Access-Control-Request-Method": "POST",
            "Access-Control-Request-Headers": "authorization,content-type",
        },
    )
    assert pre.status_code == 200
    assert pre.headers["access-control-allow-origin"] == "https://ops.example.org"
    assert "authorization" in pre.headers["access-control-allow-headers"].lower()
    other = cors_api.get(f"{V1}/runs", headers=cors_api.read | {"Origin": "https://evil.example"})
    assert "access-control-allow-origin" not in other.headers


def test_cors_origins_setting(monkeypatch, tmp_path: Path) -> None:
    assert Settings().cors_origins == []
    monkeypatch.setenv("CCMPC_CORS_ORIGINS", '["https://a.example/", "http://127.0.0.1:5173"]')
    assert load_settings().cors_origins == ["https://a.example", "http://127.0.0.1:5173"]
    for bad in ("https://a.example/path", "a.example", "ftp://a.example"):
        with pytest.raises(ValidationError, match="cors_origins"):
            Settings(cors_origins=[bad])
    assert Settings(cors_origins=["*"]).cors_origins == ["*"]


# --- security headers -----------------------------------------------------------------------------


def test_security_headers_on_every_kind_of_response(api: Api) -> None:
    responses = [
        api.client.get(f"{V1}/health"),  # 200 JSON, no token
        api.client.get(f"{V1}/runs"),  # 401
        api.get(f"{V1}/runs/999"),  # 404
        api.get(f"{V1}/runs", params={"limit": 0}),  # 422
        api.client.get("/no/such/page"),  # 404 outside the API
        api.client.get("/openapi.json"),
        api.post(
            f"{V1}/plans",
            content=b"x" * 2_000_000,
            headers=api.write | {"Content-Type": "application/json"},
        ),  # 413, middleware
    ]
    assert [r.status_code for r in responses] == [200, 401, 404, 422, 404, 200, 413]
    for r in responses:
        for name, value in BASE_HEADERS.items():
            assert r.headers.get(name) == value, (r.request.url, name)
        assert "content-security-policy" not in r.headers  # JSON: no page to protect


ASSET_TYPES = {".js": "text/javascript", ".css": "text/css", ".png": "image/png"}


@pytest.mark.parametrize("path", ["/docs", "/redoc", "/docs/oauth2-redirect"])
def test_docs_pages_load_nothing_from_elsewhere(api: Api, path: str) -> None:
    """The API docs work offline: no external URL in the page, every file it names
    is served here with its type, and the policy allows nothing but this server and the
    page's own inline script (by its hash)."""
    r = api.client.get(path)
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
    html = r.text
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", html, re.I), html
    assert "cdn." not in html and "fonts.googleapis" not in html
    refs = re.findall(r"""(?:src|href)\s*=\s*["']([^"']+)["']""", html, re.I)
    if path != "/docs/oauth2-redirect":
        assert refs and all(ref.startswith("/docs/assets/") for ref in refs), refs
    for ref in refs:
        asset = api.client.get(ref)
        assert asset.status_code == 200, ref
        assert asset.headers["content-type"].startswith(ASSET_TYPES[Path(ref).suffix]), ref
        assert len(asset.content) > 1000
    parts = r.headers["content-security-policy"].split(";")
    csp = dict(part.strip().split(" ", 1) for part in parts)
    assert csp["default-src"] == "'none'" and csp["frame-ancestors"] == "'none'"
    for directive, sources in csp.items():
        assert "http" not in sources and "*" not in sources, (directive, sources)
    assert "'unsafe-inline'" not in csp["script-src"] and "'unsafe-eval'" not in csp["script-src"]
    inline = re.findall(r"<script(?![^>]*\bsrc=)[^>]*>", html)
    assert csp["script-src"].count("'sha256-") == len(inline)
    if path == "/docs":
        assert len(inline) == 1 and csp["style-src"] == "'self'"
        assert '"validatorUrl": null' in html  # no call to validator.swagger.io
    assert r.headers["x-frame-options"] == "DENY"


def test_headers_set_by_a_route_are_kept() -> None:
    """The dashboard's routes set their own CSP and headers: the middleware adds only what is
    missing, and gives HTML without a policy the strict one."""
    app = FastAPI()

    @app.get("/own", response_class=HTMLResponse)
    def own() -> HTMLResponse:
        return HTMLResponse(
            "<p>x</p>",
            headers={
                "Content-Security-Policy": "default-src 'none'",
                "X-Frame-Options": "SAMEORIGIN",
            },
        )

    @app.get("/plain", response_class=HTMLResponse)
    def plain() -> str:
        return "<p>y</p>"

    app.add_middleware(SecurityHeaders)
    client = TestClient(app)
    a = client.get("/own")
    assert a.headers["content-security-policy"] == "default-src 'none'"
    assert a.headers["x-frame-options"] == "SAMEORIGIN"
    assert a.headers["x-content-type-options"] == "nosniff"
    assert len(a.headers.get_list("x-frame-options")) == 1
    b = client.get("/plain")
    assert b.headers["content-security-policy"] == STRICT_CSP
    assert b.headers["referrer-policy"] == "no-referrer"
