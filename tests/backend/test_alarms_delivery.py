"""The outbox against real local servers: a webhook receiver (http.server) gets each alarm
change exactly once, signed; retries with backoff; giving up with the error; an SMTP server
(aiosmtpd) gets one e-mail per change, plain, over STARTTLS with a login and over SMTPS;
two dispatchers on one database never send one delivery twice."""

from __future__ import annotations

import contextlib
import socket
import ssl
import subprocess
import threading
from collections.abc import Iterator
from datetime import timedelta
from email import message_from_bytes, policy
from email.message import EmailMessage, Message
from pathlib import Path
from typing import Any

import pytest
from aiosmtpd.controller import Controller
from aiosmtpd.smtp import AuthResult, Envelope, LoginPassword
from aiosmtpd.smtp import Session as SmtpSession
from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from backend.alarms.dispatcher import Dispatcher
from backend.alarms.outbox import enqueue
from backend.alarms.subscriber import alarm_subscriber, settings_subscriber
from backend.alarms.webhook import verify
from backend.config import Settings
from storage.models import Delivery, utcnow
from tests.backend.alarm_helpers import (
    SECRET,
    T0,
    Clock,
    Receiver,
    add_step,
    database,
    facts,
    plan_dict,
    receiver,
    webhook,
)


@pytest.fixture
def sessions(tmp_path: Path) -> sessionmaker[Session]:
    return database(tmp_path)


@pytest.fixture
def hook() -> Iterator[Receiver]:
    yield from receiver()


def _settings(tmp_path: Path, *targets: dict[str, Any]) -> Settings:
    return Settings(database=tmp_path / "alarms.db", targets=list(targets))


def _steps(sessions: sessionmaker[Session], settings: Settings, n: int = 6) -> None:
    """``n`` steps: a fallback from step 1 to 3 (one alarm raised, then cleared), each step's
    settings to the targets that want them."""
    subs = [alarm_subscriber(settings), settings_subscriber(settings)]
    for k in range(n):
        t = T0 + timedelta(minutes=5 * k)
        with sessions.begin() as s:
            step = add_step(s, t)
            fallback = 1 <= k <= 3
            f = facts(
                None if fallback else plan_dict(0.1, 0.05),
                fill=0.1,
                time=t,
                step_id=step,
                source="fallback" if fallback else "plan",
                fallback_reason="no forecast covers the horizon" if fallback else None,
            )
            for sub in subs:
                sub(s, f)


def _rows(sessions: sessionmaker[Session]) -> list[Delivery]:
    with sessions() as s:
        return list(s.scalars(select(Delivery).order_by(Delivery.id)))


def test_each_alarm_change_reaches_the_webhook_once_signed(
    tmp_path: Path, sessions: sessionmaker[Session], hook: Receiver
) -> None:
    settings = _settings(tmp_path, webhook("ops", hook.url, events=["alarms", "settings"]))
    _steps(sessions, settings)
    d = Dispatcher(sessions, settings)
    assert d.deliver_due() == 8  # 6 steps' settings, the alarm raised and cleared
    assert d.deliver_due() == 0  # nothing twice
    with sessions.begin() as s:  # a step published again (a retried commit): nothing new
        t = T0 + timedelta(minutes=25)
        settings_subscriber(settings)(s, facts(None, time=t, step_id=add_step(s, t)))
    assert d.deliver_due() == 0
    assert len(hook.got) == 8
    for r in hook.got:
        assert verify(SECRET.encode(), r.body, r.headers["x-ccmpc-signature"])
        assert not verify(b"another secret", r.body, r.headers["x-ccmpc-signature"])
        assert r.headers["content-type"] == "application/json"
    kinds = [r.headers["x-ccmpc-event"] for r in hook.got]
    assert kinds.count("settings") == 6
    # each step's settings message: the step's own fields, the event stream's plus the forecast
    msgs = [r.json for r in hook.got if r.headers["x-ccmpc-event"] == "settings"][:6]
    assert [m["time"] for m in msgs] == [
        (T0 + timedelta(minutes=5 * k)).isoformat() for k in range(6)
    ]
    assert [m["source"] for m in msgs] == [
        "plan",
        "fallback",
        "fallback",
        "fallback",
        "plan",
        "plan",
    ]
    assert msgs[1]["fallback_reason"] == "no forecast covers the horizon"
    assert msgs[0]["fallback_reason"] is None and len({m["step_id"] for m in msgs}) == 6
    assert all(m["type"] == "settings" and m["network"] == "astlingen" for m in msgs)
    assert set(msgs[0]) == {
        "type",
        "network",
        "step_id",
        "time",
        "valid_until",
        "source",
        "settings",
        "plan_id",
        "fallback_reason",
        "forecast_id",
    }
    alarm_msgs = [r.json for r in hook.got if r.headers["x-ccmpc-event"].startswith("alarm.")]
    assert [m["change"] for m in alarm_msgs] == ["raised", "cleared"]
    assert (
        alarm_msgs[0]["alarm"]["message"]
        == "the safe rule (base case) is in force: no forecast covers the horizon"
    )
    assert alarm_msgs[1]["alarm"]["state"] == "cleared"
    ids = [r.headers["x-ccmpc-delivery"] for r in hook.got]
    assert len(set(ids)) == 8
    rows = _rows(sessions)
    assert {str(r.id) for r in rows} == set(ids)
    assert all(r.status == "sent" and r.attempts == 1 and r.sent_at is not None for r in rows)


def test_a_failing_receiver_gets_it_after_retries_recorded_once(
    tmp_path: Path, sessions: sessionmaker[Session]
) -> None:
    gen = receiver(fail=2)
    flaky = next(gen)
    try:
        settings = _settings(tmp_path, webhook("flaky", flaky.url, backoff_s=30, max_attempts=5))
        _steps(sessions, settings, n=2)  # one alarm raised
        wall = Clock(utcnow())
        d = Dispatcher(sessions, settings, wall=wall)
        assert d.deliver_due() == 1  # 500
        [row] = _rows(sessions)
        assert row.status == "pending" and row.attempts == 1
        assert row.last_error is not None and row.last_error.startswith("HTTP 500")
        assert row.next_attempt_at == pytest.approx(
            wall() + timedelta(seconds=30), abs=timedelta(seconds=1)
        )
        wall.advance(29)
        assert d.deliver_due() == 0  # not due yet
        wall.advance(2)
        assert d.deliver_due() == 1  # 500 again; the wait doubles
        [row] = _rows(sessions)
        assert row.next_attempt_at == pytest.approx(
            wall() + timedelta(seconds=60), abs=timedelta(seconds=1)
        )
        wall.advance(61)
        assert d.deliver_due() == 1  # 204
        wall.advance(3600)
        assert d.deliver_due() == 0
        [row] = _rows(sessions)
        assert (row.status, row.attempts, row.last_error) == ("sent", 3, None)
        assert [r.headers["x-test-answer"] for r in flaky.got] == ["500", "500", "204"]
        assert len({r.headers["x-ccmpc-delivery"] for r in flaky.got}) == 1  # one delivery
        assert len({r.body for r in flaky.got}) == 1  # the same message each time
    finally:
        gen.close()


def test_a_receiver_that_always_fails_ends_failed_with_the_error(
    tmp_path: Path, sessions: sessionmaker[Session]
) -> None:
    gen = receiver(fail=-1)
    broken = next(gen)
    # and a target nobody listens on
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        dead = f"http://127.0.0.1:{sock.getsockname()[1]}/"
    try:
        settings = _settings(
            tmp_path,
            webhook("broken", broken.url, backoff_s=1, max_attempts=3),
            webhook("dead", dead, backoff_s=1, max_attempts=2, timeout_s=2),
        )
        _steps(sessions, settings, n=2)
        wall = Clock(utcnow())
        d = Dispatcher(sessions, settings, wall=wall)
        for _ in range(6):
            d.deliver_due()
            wall.advance(10)
        rows = {r.target: r for r in _rows(sessions)}
        assert (rows["broken"].status, rows["broken"].attempts) == ("failed", 3)
        assert rows["broken"].last_error is not None
        assert rows["broken"].last_error.startswith("HTTP 500")
        assert (rows["dead"].status, rows["dead"].attempts) == ("failed", 2)
        assert rows["dead"].last_error is not None
        assert rows["dead"].last_error.startswith("ConnectError")
        assert len(broken.got) == 3
    finally:
        gen.close()


def test_a_target_removed_from_the_settings_fails_its_deliveries(
    tmp_path: Path, sessions: sessionmaker[Session], hook: Receiver
) -> None:
    _steps(sessions, _settings(tmp_path, webhook("old", hook.url)), n=2)
    Dispatcher(sessions, _settings(tmp_path)).deliver_due()
    [row] = _rows(sessions)
    assert row.status == "failed" and row.last_error == "target 'old' is no longer configured"
    assert hook.got == []


def test_two_dispatchers_never_send_one_delivery_twice(
    tmp_path: Path, sessions: sessionmaker[Session]
) -> None:
    gen = receiver(delay_s=0.005)
    rec = next(gen)
    try:
        settings = _settings(tmp_path, webhook("ops", rec.url, events=["settings"]))
        with sessions.begin() as s:
            for k in range(40):
                enqueue(s, settings.targets, f"step:{k}", "settings", {"type": "settings", "k": k})
        a, b = Dispatcher(sessions, settings), Dispatcher(sessions, settings)
        made: list[int] = []
        start = threading.Barrier(2)

        def run(d: Dispatcher) -> None:
            start.wait()
            made.append(d.deliver_due())

        threads = [threading.Thread(target=run, args=(d,)) for d in (a, b)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(60)
        assert sum(made) == 40 and all(m > 0 for m in made), made  # both worked, no overlap
        ids = [r.headers["x-ccmpc-delivery"] for r in rec.got]
        assert len(ids) == 40 and len(set(ids)) == 40
        assert sorted(r.json["k"] for r in rec.got) == list(range(40))
        assert all(r.status == "sent" and r.attempts == 1 for r in _rows(sessions))
    finally:
        gen.close()


# --- e-mail -----------------------------------------------------------------------------


class Inbox:
    """An aiosmtpd handler that keeps every message."""

    def __init__(self) -> None:
        self.messages: list[tuple[Envelope, Message]] = []

    async def handle_DATA(  # noqa: N802 (aiosmtpd's name)
        self, server: Any, session: SmtpSession, envelope: Envelope
    ) -> str:
        content = envelope.original_content or b""
        self.messages.append((envelope, message_from_bytes(content, policy=policy.default)))
        return "250 OK"


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def _login(server: Any, session: Any, envelope: Any, mechanism: str, auth_data: Any) -> AuthResult:
    ok = isinstance(auth_data, LoginPassword) and (
        bytes(auth_data.login),
        bytes(auth_data.password),
    ) == (b"ccmpc", b"smtp-pw")
    return AuthResult(success=ok, handled=False)  # the server answers 235 or 535


@pytest.fixture(scope="module")
def cert(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A self-signed certificate for 127.0.0.1 (the openssl command line; the venv has
    neither ``cryptography`` nor ``trustme``)."""
    d = tmp_path_factory.mktemp("tls")
    key, crt = d / "key.pem", d / "cert.pem"
    subprocess.run(
        [
            "openssl",
            "req",
            "-x509",
            "-newkey",
            "rsa:2048",
            "-nodes",
            "-keyout",
            str(key),
            "-out",
            str(crt),
            "-days",
            "2",
            "-subj",
            "/CN=127.0.0.1",
            "-addext",
            "subjectAltName=IP:127.0.0.1",
        ],
        check=True,
        capture_output=True,
    )
    return crt, key


def _mail_target(port: int, **kw: Any) -> dict[str, Any]:
    return {
        "kind": "email",
        "name": "on-call",
        "host": "127.0.0.1",
        "port": port,
        "sender": "ccmpc@example.org",
        "to": ["ops@example.org", "duty@example.org"],
        "timeout_s": 5,
        **kw,
    }


def _check_mails(inbox: Inbox, rows: list[Delivery]) -> None:
    assert [m["Subject"] for _, m in inbox.messages] == [
        "[ccmpc CRITICAL] astlingen: the safe rule (base case) is in force: no forecast "
        "covers the horizon",
        "[ccmpc CRITICAL] astlingen: cleared: the safe rule (base case) is in force: no "
        "forecast covers the horizon",
    ]
    env, first = inbox.messages[0]
    assert env.rcpt_tos == ["ops@example.org", "duty@example.org"]
    assert env.mail_from == "ccmpc@example.org"
    assert isinstance(first, EmailMessage)
    body = first.get_content()
    assert "state      raised" in body and "reason: no forecast covers the horizon" in body
    assert "http" not in body  # no links
    assert [m["X-Ccmpc-Delivery"] for _, m in inbox.messages] == [str(r.id) for r in rows]
    assert all(r.status == "sent" and r.channel == "email" for r in rows)


@contextlib.contextmanager
def _smtp(security: str, cert: tuple[Path, Path]) -> Iterator[tuple[Inbox, int]]:
    """A local SMTP server: plain, STARTTLS required with a login, or SMTPS."""
    inbox, port = Inbox(), _free_port()
    kw: dict[str, Any] = {}
    if security != "none":
        ctx = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
        ctx.load_cert_chain(*cert)
        kw = (
            {"ssl_context": ctx}
            if security == "ssl"
            else {
                "tls_context": ctx,
                "require_starttls": True,
                "authenticator": _login,
                "auth_require_tls": True,
            }
        )
    server = Controller(inbox, hostname="127.0.0.1", port=port, **kw)
    server.start()
    try:
        yield inbox, port
    finally:
        server.stop()


@pytest.mark.parametrize("security", ["none", "starttls", "ssl"])
def test_one_email_per_alarm_change(
    security: str, tmp_path: Path, sessions: sessionmaker[Session], cert: tuple[Path, Path]
) -> None:
    extra: dict[str, Any] = {} if security == "none" else {"ca_file": str(cert[0])}
    if security == "starttls":
        extra |= {"username": "ccmpc", "password": "smtp-pw"}
    with _smtp(security, cert) as (inbox, port):
        settings = _settings(tmp_path, _mail_target(port, security=security, **extra))
        _steps(sessions, settings)  # the e-mail target does not want the settings
        d = Dispatcher(sessions, settings)
        assert d.deliver_due() == 2 and d.deliver_due() == 0
    _check_mails(inbox, _rows(sessions))


def test_starttls_refuses_a_wrong_login_and_an_untrusted_certificate(
    tmp_path: Path, sessions: sessionmaker[Session], cert: tuple[Path, Path]
) -> None:
    crt = cert[0]
    with _smtp("starttls", cert) as (inbox, port):
        wrong = _settings(
            tmp_path,
            _mail_target(
                port,
                security="starttls",
                ca_file=str(crt),
                username="ccmpc",
                password="nope",
                max_attempts=1,
            ),
        )
        _steps(sessions, wrong, n=2)
        Dispatcher(sessions, wrong).deliver_due()
        [bad] = _rows(sessions)
        assert bad.status == "failed" and bad.last_error is not None
        assert bad.last_error.startswith("SMTPAuthenticationError")
        untrusted = _settings(tmp_path, _mail_target(port, security="starttls", name="x"))
        with sessions.begin() as s:
            enqueue(s, untrusted.targets, "alarm:0:raised", "alarms", {"alarm": {}})
        Dispatcher(sessions, untrusted).deliver_due()
        assert "CERTIFICATE_VERIFY_FAILED" in (_rows(sessions)[1].last_error or "")
    assert inbox.messages == []
