"""People's accounts (issue 27, "the audit names tokens, not people"): ``ccmpc user``, passwords
kept as argon2 hashes only, the accounts and sessions on SQLite and PostgreSQL."""

from __future__ import annotations

import logging
from pathlib import Path

import pytest
from sqlalchemy import select
from typer.testing import CliRunner

import backend.cli as cli
from backend.config.accounts import AccountSettings
from backend.services import users
from storage.db import make_engine, session_factory, upgrade
from storage.models import User, UserSession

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
