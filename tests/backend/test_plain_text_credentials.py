"""Credentials never travel without TLS (issue 31): an e-mail login with ``security = "none"``,
a webhook (its messages signed with the secret) over ``http://`` and a URL source with
credentials over ``http://`` are refused when the settings are loaded, unless the host is
loopback or the target or source says ``allow_insecure = true`` (then a warning)."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import pytest
from pydantic import ValidationError

from backend.config import IngestSource, Settings, load_settings
from backend.config.transport import is_loopback, not_public, redact_url

MAIL: dict[str, Any] = {
    "kind": "email",
    "name": "on-call",
    "port": 25,
    "security": "none",
    "username": "ccmpc",
    "password": "smtp-pw",
    "sender": "ccmpc@example.org",
    "to": ["duty@example.org"],
}
HOOK: dict[str, Any] = {"kind": "webhook", "name": "scada", "secret": "hook-key"}
REFUSED = "credentials would go to {} without TLS; use TLS"


def test_an_email_login_without_tls_is_refused() -> None:
    with pytest.raises(ValidationError, match=REFUSED.format("smtp.example.org")):
        Settings(targets=[MAIL | {"host": "smtp.example.org"}])
    without_password = {k: v for k, v in MAIL.items() if k != "password"}
    with pytest.raises(ValidationError, match="without TLS"):  # a login all the same
        Settings(targets=[without_password | {"host": "smtp.example.org"}])
    for ok in (
        MAIL | {"host": "smtp.example.org", "security": "starttls", "port": 587},
        MAIL | {"host": "smtp.example.org", "security": "ssl", "port": 465},
        {k: v for k, v in MAIL.items() if k not in ("username", "password")}
        | {"host": "relay.example.org"},  # no login: a relay that takes anyone's mail
        MAIL | {"host": "127.0.0.1"},
        MAIL | {"host": "localhost"},
        MAIL | {"host": "::1"},
    ):
        assert Settings(targets=[ok]).targets[0].name == "on-call"


def test_a_webhook_over_http_is_refused() -> None:
    with pytest.raises(ValidationError, match=REFUSED.format("scada.example.org")):
        Settings(targets=[HOOK | {"url": "http://scada.example.org/ccmpc"}])
    for url in ("https://scada.example.org/ccmpc", "http://127.0.0.1:8080/hook"):
        assert Settings(targets=[HOOK | {"url": url}]).targets[0].name == "scada"


def test_allow_insecure_takes_them_with_a_warning(caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.WARNING, logger="ccmpc.config")
    s = Settings(
        targets=[
            MAIL | {"host": "smtp.example.org", "allow_insecure": True},
            HOOK | {"url": "http://scada.example.org/ccmpc", "allow_insecure": True},
        ]
    )
    assert [t.name for t in s.targets] == ["on-call", "scada"]
    warned = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert warned == [
        "target 'on-call': credentials go to smtp.example.org without TLS (allow_insecure = "
        "true); anyone on the path can read them",
        "target 'scada': credentials go to scada.example.org without TLS (allow_insecure = "
        "true); anyone on the path can read them",
    ]
    assert "smtp-pw" not in caplog.text and "hook-key" not in caplog.text


def test_a_url_source_with_credentials_over_http_is_refused(
    monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture, tmp_path: Path
) -> None:
    monkeypatch.setenv("CCMPC_TEST_FEED_TOKEN", "Bearer feed-token")
    creds = {"headers_env": {"Authorization": "CCMPC_TEST_FEED_TOKEN"}}
    with pytest.raises(ValueError, match=REFUSED.format("feed.example.org")):
        IngestSource(name="feed", url="http://feed.example.org/x.csv", **creds)
    assert IngestSource(name="feed", url="https://feed.example.org/x.csv", **creds).headers
    assert IngestSource(name="local", url="http://127.0.0.1:9000/x.csv", **creds).headers
    assert IngestSource(name="public", url="http://feed.example.org/x.csv")  # no credentials
    caplog.set_level(logging.WARNING, logger="ccmpc.config")
    cfg = tmp_path / "ccmpc.toml"
    cfg.write_text(
        '[[ingest]]\nname = "feed"\nurl = "http://feed.example.org/x.csv"\n'
        'headers_env = { "Authorization" = "CCMPC_TEST_FEED_TOKEN" }\nallow_insecure = true\n'
    )
    [src] = load_settings(cfg).ingest
    assert src.headers == {"Authorization": "Bearer feed-token"}
    assert "ingest source 'feed': credentials go to feed.example.org without TLS" in caplog.text
    assert "feed-token" not in caplog.text


@pytest.mark.parametrize(
    ("url", "shown"),
    [
        ("https://feed.example.org/a/b.csv", "https://feed.example.org/a/b.csv"),
        (
            "https://u:pw@feed.example.org:8443/x?api_key=K&run=1#frag",
            "https://***@feed.example.org:8443/x?api_key=***&run=***",
        ),
        ("http://[::1]:80/x?token", "http://[::1]:80/x?***"),
        ("/data/forecasts/*.csv", "/data/forecasts/*.csv"),
    ],
)
def test_redact_url(url: str, shown: str) -> None:
    assert redact_url(url) == shown


def test_loopback_and_public_addresses() -> None:
    import ipaddress

    assert is_loopback("127.0.0.2") and is_loopback("LOCALHOST") and is_loopback("[::1]")
    assert not is_loopback("localhost.example.org") and not is_loopback("10.0.0.1")
    assert not_public(ipaddress.ip_address("8.8.8.8")) is None
    assert not_public(ipaddress.ip_address("100.64.0.1")) == "not a public address"
    assert not_public(ipaddress.ip_address("2002:7f00:1::1")) == "a loopback address"  # 6to4
