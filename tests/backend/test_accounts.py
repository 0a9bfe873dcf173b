"""People's accounts (issue 27, "the audit names tokens, not people"): ``ccmpc user``, passwords
kept as argon2 hashes only, the accounts and sessions on SQLite and PostgreSQL."""

from __future__ import annotations

import logging
from collections.abc import Iterator
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import func, select
from typer.testing import CliRunner

import backend.cli as cli
from backend.app import create_app
from backend.config.accounts import AccountSettings
from backend.services import users
from storage.db import make_engine, session_factory, upgrade
from storage.models import Run, User, UserSession
from tests.backend.alarm_helpers import plan_dict
from tests.backend.conftest import make_settings
from tests.backend.test_alarms_api import Ops

V1 = "/api/v1"

PASSWORD = "correct horse battery"


def _cli(*args: str, stdin: str | None = None) -> object:
    return CliRunner().invoke(cli.app, list(args), input=stdin)


def test_user_commands_round_trip(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    """add (from stdin and from the prompt), list, passwd (with a new role), disable: each is
    in the database the service uses, the password only as an argon2 hash, in no output or log
    line; no database is created without --create."""
    db = str(tmp_path / "svc.db")
    missing = _cli("user", "list", "--db", str(tmp_path / "none.db"))
    assert missing.exit_code == 2 and "--create" in missing.output
    assert not (tmp_path / "none.db").exists()
    with caplog.at_level(logging.DEBUG):
        add = _cli(
            "user",
            "add",
            "anna",
            "--role",
            "operate",
            "--password-stdin",
            "--db",
            db,
            "--create",
            stdin=PASSWORD + "\n",
        )
        assert add.exit_code == 0, add.output
        prompted = _cli(
            "user", "add", "ben", "--role", "read", "--db", db, stdin=f"{PASSWORD}\n{PASSWORD}\n"
        )
        assert prompted.exit_code == 0, prompted.output
        again = _cli(
            "user",
            "add",
            "anna",
            "--role",
            "read",
            "--password-stdin",
            "--db",
            db,
            stdin=PASSWORD + "\n",
        )
        assert again.exit_code == 2 and "exists already" in again.output
        short = _cli(
            "user", "add", "cleo", "--role", "read", "--password-stdin", "--db", db, stdin="short\n"
        )
        assert short.exit_code == 2 and "at least 8" in short.output
        bad_role = _cli("user", "add", "dan", "--role", "write", "--db", db)
        assert bad_role.exit_code == 2
        listed = _cli("user", "list", "--db", db)
        assert listed.exit_code == 0
        lines = listed.stdout.splitlines()
        assert lines[1].split()[:2] == ["operate", "active"] and lines[1].endswith("anna")
        assert lines[2].split()[:2] == ["read", "active"] and lines[2].endswith("ben")
        assert "cli:" in lines[1]  # who made the change
        passwd = _cli(
            "user",
            "passwd",
            "anna",
            "--role",
            "admin",
            "--password-stdin",
            "--db",
            db,
            stdin="another password\n",
        )
        assert passwd.exit_code == 0, passwd.output
        nobody = _cli("user", "passwd", "zed", "--password-stdin", "--db", db, stdin="x" * 9)
        assert nobody.exit_code == 2 and "no user 'zed'" in nobody.output
        off = _cli("user", "disable", "ben", "--db", db)
        assert off.exit_code == 0, off.output
    outputs = [r.output for r in (add, prompted, again, short, listed, passwd, off)]
    for text in [*outputs, *(r.getMessage() for r in caplog.records)]:
        assert PASSWORD not in text and "another password" not in text
    sessions = session_factory(make_engine(f"sqlite:///{db}"))
    settings = AccountSettings()
    with sessions.begin() as s:
        rows = {u.name: u for u in s.scalars(select(User))}
        assert rows["anna"].role == "admin" and not rows["anna"].disabled
        assert rows["ben"].disabled and rows["ben"].changed_by.startswith("cli:")
        for row in rows.values():
            assert row.password_hash.startswith("$argon2id$")
            assert PASSWORD not in row.password_hash
        assert users.login(s, "anna", PASSWORD, settings).principal is None  # the old one
        good = users.login(s, "anna", "another password", settings)
        assert good.principal is not None and good.principal.scope == "write"
        assert good.principal.by == "user:anna"
        assert users.login(s, "ben", PASSWORD, settings).principal is None  # disabled
    on = _cli("user", "passwd", "ben", "--password-stdin", "--db", db, stdin=PASSWORD + "\n")
    assert on.exit_code == 0
    with sessions.begin() as s:
        assert users.login(s, "ben", PASSWORD, settings).principal is not None  # enabled again


def test_accounts_and_sessions_on_both_databases(db_url: str) -> None:
    """The 0007 tables on SQLite and PostgreSQL: a session's id is kept as a hash only; a
    disabled user's sessions end."""
    engine = make_engine(db_url)
    upgrade(engine)
    sessions = session_factory(engine)
    settings = AccountSettings()
    with sessions.begin() as s:
        users.add_user(s, "anna", "operate", PASSWORD, "cli:test")
        got = users.login(s, "anna", PASSWORD, settings)
    assert got.session_id is not None and got.principal is not None
    with sessions.begin() as s:
        [row] = s.scalars(select(UserSession))
        assert row.session_hash == users.hash_session(got.session_id)
        assert got.session_id not in row.session_hash
        who = users.verify_session(s, got.session_id, settings)
        assert who is not None and (who.name, who.role, who.scope) == ("anna", "operate", "operate")
        assert users.verify_session(s, got.session_id + "x", settings) is None
        users.disable(s, "anna", "cli:test")
    with sessions.begin() as s:
        assert users.verify_session(s, got.session_id, settings) is None
        assert list(s.scalars(select(UserSession))) == []
    engine.dispose()


# --- signing in over the API ------------------------------------------------------------------


class Wall:
    """The accounts' wall clock (backend.services.users.now), moved by hand."""

    def __init__(self) -> None:
        self.at = datetime(2026, 12, 1, 8, 0, tzinfo=UTC)

    def __call__(self) -> datetime:
        return self.at

    def move(self, seconds: float) -> None:
        self.at += timedelta(seconds=seconds)


@pytest.fixture
def wall(monkeypatch: pytest.MonkeyPatch) -> Wall:
    clock = Wall()
    monkeypatch.setattr(users, "now", clock)
    return clock


@pytest.fixture
def app(tmp_path: Path) -> Iterator[Any]:
    application = create_app(make_settings(tmp_path), start_jobs=False)
    with TestClient(application):
        with application.state.sessions.begin() as s:
            users.add_user(s, "anna", "operate", PASSWORD, "cli:test")
            users.add_user(s, "root", "admin", PASSWORD, "cli:test")
        yield application


def _login(client: TestClient, name: str = "anna", password: str = PASSWORD, **kw: Any) -> Any:
    return client.post(f"{V1}/auth/login", json={"name": name, "password": password}, **kw)


def _cookie_attributes(response: Any) -> dict[str, str]:
    [header] = [v for k, v in response.headers.multi_items() if k == "set-cookie"]
    name_value, *attrs = [part.strip() for part in header.split(";")]
    out = {"_": name_value}
    for attr in attrs:
        key, _, value = attr.partition("=")
        out[key.lower()] = value
    return out


def test_login_sets_a_strict_http_only_cookie_secure_over_https(app: Any) -> None:
    """The session cookie: HttpOnly, SameSite=Strict, Path=/, Secure when served over https
    (not over plain http, where a browser would drop it); the answer names the person and
    carries the CSRF token; GET /auth/me with the cookie names the person."""
    plain = TestClient(app)
    r = _login(plain)
    assert r.status_code == 200, r.text
    attrs = _cookie_attributes(r)
    assert attrs["_"].startswith("ccmpc_session=") and len(attrs["_"]) > 40
    assert "httponly" in attrs and attrs["samesite"].lower() == "strict" and attrs["path"] == "/"
    assert "secure" not in attrs
    body = r.json()
    assert (body["name"], body["role"], body["scope"]) == ("anna", "operate", "operate")
    me = plain.get(f"{V1}/auth/me").json()
    assert (me["kind"], me["name"], me["role"], me["by"]) == (
        "user",
        "anna",
        "operate",
        "user:anna",
    )
    assert me["csrf_token"] == body["csrf_token"] and me["token_id"] is None
    tls = TestClient(app, base_url="https://ops.example.org")
    secure = _login(tls)
    assert secure.status_code == 200
    assert "secure" in _cookie_attributes(secure)
    assert tls.get(f"{V1}/auth/me").json()["name"] == "anna"
    # a form works too
    form = TestClient(app).post(f"{V1}/auth/login", data={"name": "anna", "password": PASSWORD})
    assert form.status_code == 200 and "ccmpc_session" in form.cookies


def test_a_wrong_password_n_times_locks_the_account(app: Any, wall: Wall) -> None:
    """``lock_after`` (5) wrong passwords in a row lock the account for ``lock_s``: even the
    right password is refused (429, Retry-After) until then; each failure counts in the failed
    sign-in limit of the address too."""
    settings = app.state.settings.accounts
    assert (settings.lock_after, settings.lock_s) == (5, 900)
    client = TestClient(app)
    for _ in range(4):
        assert _login(client, password="wrong password").status_code == 401
    assert _login(client).status_code == 200  # a success resets the count
    for _ in range(5):
        r = _login(client, password="wrong password")
        assert r.status_code == 401 and r.json()["detail"] == "wrong name or password"
    locked = _login(client)
    assert locked.status_code == 429 and locked.headers["retry-after"] == "900"
    assert "locked" in locked.json()["detail"]
    assert _login(client, "root").status_code == 200  # another account is not locked
    wall.move(899)
    assert _login(client).status_code == 429
    wall.move(2)
    assert _login(client).status_code == 200


def test_failed_sign_ins_count_in_the_address_limit(app: Any) -> None:
    """Wrong names and passwords count per address like unknown tokens; past the limit a
    sign-in is refused before its password is checked, the right one too."""
    app.state.settings.auth_failures_per_minute = 3
    client = TestClient(app)
    for name in ("nobody", "x", "y"):
        assert _login(client, name).status_code == 401  # unknown names are failures too
    refused = _login(client)
    assert refused.status_code == 429 and "this address" in refused.json()["detail"]
    assert client.get(f"{V1}/runs", headers={"Authorization": "Bearer ccmpc_x"}).status_code == 429
    other = TestClient(app, client=("10.0.0.9", 1234))
    assert _login(other).status_code == 200


def test_sessions_expire_idle_and_absolute(app: Any, wall: Wall) -> None:
    """A session ends after ``session_idle_s`` (8 h) unused and ``session_max_s`` (24 h) after
    the sign-in, however busy; then 401 and the dashboard signs in again."""
    settings = app.state.settings.accounts
    assert (settings.session_idle_s, settings.session_max_s) == (8 * 3600, 24 * 3600)
    idle = TestClient(app)
    assert _login(idle).status_code == 200
    wall.move(8 * 3600 - 60)
    assert idle.get(f"{V1}/runs").status_code == 200  # used: idle time starts again
    wall.move(8 * 3600 - 60)
    assert idle.get(f"{V1}/runs").status_code == 200
    wall.move(8 * 3600 + 1)
    gone = idle.get(f"{V1}/runs")
    assert gone.status_code == 401 and "sign in again" in gone.json()["detail"]
    busy = TestClient(app)
    assert _login(busy).status_code == 200
    for _ in range(23):
        wall.move(3600)
        assert busy.get(f"{V1}/runs").status_code == 200
    wall.move(3601)
    assert busy.get(f"{V1}/runs").status_code == 401


def test_logout_ends_the_session(app: Any) -> None:
    """After POST /auth/logout (with the CSRF token) the old cookie is refused, even if a
    client keeps sending it; the cookie is cleared."""
    client = TestClient(app)
    csrf = _login(client).json()["csrf_token"]
    cookie = client.cookies["ccmpc_session"]
    assert client.post(f"{V1}/auth/logout").status_code == 403  # no CSRF token
    assert client.get(f"{V1}/runs").status_code == 200
    out = client.post(f"{V1}/auth/logout", headers={"X-CSRF-Token": csrf})
    assert out.status_code == 204
    cleared = _cookie_attributes(out)
    assert cleared["_"] in ('ccmpc_session=""', "ccmpc_session=") and cleared["max-age"] == "0"
    replay = TestClient(app, cookies={"ccmpc_session": cookie})
    assert replay.get(f"{V1}/runs").status_code == 401
    with app.state.sessions() as s:
        assert list(s.scalars(select(UserSession))) == []


def test_a_post_with_the_cookie_needs_the_csrf_token_and_this_site(app: Any) -> None:
    """With the session cookie, an unsafe request without the CSRF header, with a wrong one, or
    from another site (Origin, Sec-Fetch-Site) is 403 and changes nothing; reads need no header
    but are refused from another site too; the same POST with the header passes the guard."""
    client = TestClient(app)
    csrf = _login(client, "root").json()["csrf_token"]
    url = f"{V1}/plans"
    for headers in ({}, {"X-CSRF-Token": "0" * 64}, {"X-CSRF-Token": ""}):
        r = client.post(url, json={}, headers=headers)
        assert r.status_code == 403, (headers, r.text)
        assert "X-CSRF-Token" in r.json()["detail"]
    ok = {"X-CSRF-Token": csrf}
    for site in (
        {"Origin": "https://evil.example"},
        {"Sec-Fetch-Site": "cross-site"},
        {"Sec-Fetch-Site": "same-site"},
    ):
        r = client.post(url, json={}, headers=ok | site)
        assert r.status_code == 403 and "another site" in r.json()["detail"], site
        assert client.get(f"{V1}/runs", headers=site).status_code == 403
        assert _login(TestClient(app), headers=site).status_code == 403  # no login CSRF
    for site in ({"Origin": "null"}, {"Origin": "http://testserver.evil.example"}):
        assert client.post(url, json={}, headers=ok | site).status_code == 403, site
    same = {"Origin": "http://testserver", "Sec-Fetch-Site": "same-origin"}
    assert client.post(url, json={}, headers=ok | same).status_code == 422  # through the guard
    # behind a proxy that terminates TLS the page's origin is https, the request here http
    tls = {"Origin": "https://testserver"}
    assert client.post(url, json={}, headers=ok | tls).status_code == 422
    assert client.get(f"{V1}/runs").status_code == 200
    # a read-role person past the CSRF check is still refused a write
    assert app.state.sessions is not None
    with app.state.sessions.begin() as s:
        users.add_user(s, "rea", "read", PASSWORD, "cli:test")
    reader = TestClient(app)
    token = _login(reader, "rea").json()["csrf_token"]
    r = reader.post(url, json={}, headers={"X-CSRF-Token": token})
    assert r.status_code == 403 and "has read scope; this needs write" in r.json()["detail"]
    with app.state.sessions() as s:
        assert s.scalar(select(func.count()).select_from(Run)) == 0


def test_an_acknowledgement_through_a_session_names_the_person(app: Any) -> None:
    """The audit: an alarm acknowledged by a signed-in person is ``user:anna``, by a machine's
    token ``token:NAME``; the same for an applied setting (the operations log)."""
    ops = Ops(TestClient(app))
    ops.step(0, fill=0.95, plan=plan_dict(0.95, 1.0))
    alarms = ops.client.get(f"{V1}/alarms", headers=ops.tokens["read"]).json()["items"]
    first, second = alarms[0], alarms[1]
    person = TestClient(app)
    csrf = _login(person).json()["csrf_token"]
    r = person.post(
        f"{V1}/alarms/{first['id']}/acknowledge", json={}, headers={"X-CSRF-Token": csrf}
    )
    assert r.status_code == 200, r.text
    assert r.json()["acknowledged_by"] == "user:anna"
    m = ops.client.post(
        f"{V1}/alarms/{second['id']}/acknowledge", json={}, headers=ops.tokens["operate"]
    )
    assert m.json()["acknowledged_by"] == "token:operate-token"
    history = ops.client.get(f"{V1}/alarms/{first['id']}", headers=ops.tokens["read"]).json()
    assert "user:anna" in str(history)


def test_no_password_or_session_id_is_logged(app: Any, caplog: pytest.LogCaptureFixture) -> None:
    """Sign-ins that succeed and fail, requests with the cookie and a sign-out, with every
    logger at DEBUG and SQLAlchemy logging its parameters: neither the password nor the
    session id is in any record, and the database holds neither."""
    sql = logging.getLogger("sqlalchemy.engine")
    old = sql.level
    sql.setLevel(logging.DEBUG)
    client = TestClient(app)
    try:
        with caplog.at_level(logging.DEBUG):
            assert _login(client, password="wrong " + PASSWORD).status_code == 401
            r = _login(client)
            sid = client.cookies["ccmpc_session"]
            assert client.get(f"{V1}/runs").status_code == 200
            csrf = r.json()["csrf_token"]
            assert (
                client.post(f"{V1}/auth/logout", headers={"X-CSRF-Token": csrf}).status_code == 204
            )
    finally:
        sql.setLevel(old)
    assert len(caplog.records) > 5
    for record in caplog.records:
        text = " ".join([record.getMessage(), repr(record.args), record.exc_text or ""])
        assert PASSWORD not in text and sid not in text, record
    db = Path(app.state.settings.database).read_bytes()
    assert PASSWORD.encode() not in db and sid.encode() not in db


def test_an_unknown_name_checks_a_dummy_hash(app: Any, monkeypatch: pytest.MonkeyPatch) -> None:
    """A sign-in with an unknown name, a disabled account or a locked one verifies a password
    against a hash as a known name does (argon2's cost either way), and answers as a wrong
    password does: the answer's time does not tell which names exist."""
    seen: list[str] = []
    real = users._verify

    def spy(digest: str, password: str) -> bool:
        seen.append(digest)
        return real(digest, password)

    monkeypatch.setattr(users, "_verify", spy)
    client = TestClient(app)
    unknown = _login(client, "nobody")
    wrong = _login(client, "anna", "wrong password")
    assert unknown.status_code == wrong.status_code == 401
    assert unknown.json() == wrong.json()
    assert len(seen) == 2 and all(d.startswith("$argon2id$") for d in seen)
    assert seen[0] == users._dummy_hash() and seen[1] != seen[0]


def test_a_malformed_sign_in_is_a_422_that_says_why(app: Any) -> None:
    """A form of too many fields (starlette's own 400 before) or without a password: 422 with
    what is wrong, no session, the password never echoed."""
    with TestClient(app) as client:
        fields = {f"f{i}": "x" for i in range(11)} | {"name": "anna", "password": PASSWORD}
        many = client.post(f"{V1}/auth/login", data=fields)
        assert many.status_code == 422, many.text
        assert "Too many fields" in many.json()["detail"]
        assert PASSWORD not in many.text and "set-cookie" not in many.headers
        short = client.post(f"{V1}/auth/login", json={"name": "anna"})
        assert short.status_code == 422 and "password" in short.json()["detail"]
