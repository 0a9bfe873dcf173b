"""People's accounts: passwords hashed with argon2 (argon2-cffi's ``PasswordHasher``, its
RFC 9106 low-memory profile), sessions behind an opaque random id, lock-out after repeated
failures.

A role maps to a scope of :mod:`backend.services.tokens` (:data:`ROLES`): ``read`` -> read,
``operate`` -> operate, ``admin`` -> write; a person's requests are allowed what a token of that
scope is. The session id is 32 random bytes (``secrets.token_urlsafe``) and, like a token, only
its SHA-256 is stored; the CSRF token of a session is derived from the id (an HMAC that only the
holder of the id can compute), so it needs no column and ends with the session.

A sign-in with an unknown name verifies the password against a dummy hash, so that it takes as
long as one with a known name. After ``lock_after`` failures in a row the account is locked for
``lock_s`` (no password is checked then); a success resets the count.
"""

from __future__ import annotations

import hashlib
import hmac
import re
import secrets
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from functools import cache

from argon2 import PasswordHasher
from argon2.exceptions import InvalidHashError, VerificationError
from sqlalchemy.orm import Session

from backend.config.accounts import AccountSettings
from backend.services.tokens import Principal
from storage import repository as repo
from storage.models import User

#: each role and the token scope it is given
ROLES: dict[str, str] = {"read": "read", "operate": "operate", "admin": "write"}
NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._@-]{0,63}")
MIN_PASSWORD = 8
#: how often a session's ``last_seen`` is written (idle time is measured to this precision)
TOUCH_S = 30.0


def now() -> datetime:
    """The wall clock (sessions and locks never follow the replay clock); tests replace it."""
    return datetime.now(UTC)


@cache
def hasher() -> PasswordHasher:
    return PasswordHasher()


@cache
def _dummy_hash() -> str:
    return hasher().hash(secrets.token_urlsafe(16))


def hash_session(session_id: str) -> str:
    return hashlib.sha256(session_id.encode("utf-8")).hexdigest()


def csrf_token(session_id: str) -> str:
    return hmac.new(session_id.encode("utf-8"), b"ccmpc-csrf", hashlib.sha256).hexdigest()


class AccountError(ValueError):
    """A refused ``ccmpc user`` change (the message says why)."""


def check_name(name: str) -> str:
    if not NAME.fullmatch(name):
        raise AccountError(
            "a user name is 1 to 64 letters, digits and . _ @ -, starting with a letter or digit"
        )
    return name


def check_password(password: str) -> str:
    if len(password) < MIN_PASSWORD:
        raise AccountError(f"a password needs at least {MIN_PASSWORD} characters")
    if len(password) > 1024:
        raise AccountError("a password has at most 1024 characters")
    return password


def add_user(session: Session, name: str, role: str, password: str, by: str) -> User:
    check_name(name)
    if role not in ROLES:
        raise AccountError(f"role must be one of {', '.join(ROLES)}, got {role!r}")
    if repo.user_by_name(session, name) is not None:
        raise AccountError(f"user {name!r} exists already")
    digest = hasher().hash(check_password(password))
    return repo.add_user(session, name=name, role=role, password_hash=digest, by=by, at=now())


def _user(session: Session, name: str) -> User:
    row = repo.user_by_name(session, name)
    if row is None:
        raise AccountError(f"no user {name!r}")
    return row


def _changed(row: User, by: str) -> None:
    row.changed_at = now()
    row.changed_by = by


def set_password(session: Session, name: str, password: str, by: str) -> User:
    """A new password; ends the user's sessions, lifts a lock and enables a disabled
    account."""
    row = _user(session, name)
    row.password_hash = hasher().hash(check_password(password))
    row.disabled = False
    row.failed_attempts = 0
    row.locked_until = None
    _changed(row, by)
    repo.end_sessions(session, user_id=row.id)
    return row


def set_role(session: Session, name: str, role: str, by: str) -> User:
    if role not in ROLES:
        raise AccountError(f"role must be one of {', '.join(ROLES)}, got {role!r}")
    row = _user(session, name)
    row.role = role
    _changed(row, by)
    repo.end_sessions(session, user_id=row.id)
    return row


def disable(session: Session, name: str, by: str) -> User:
    """The user can no longer sign in; their sessions end at once."""
    row = _user(session, name)
    row.disabled = True
    _changed(row, by)
    repo.end_sessions(session, user_id=row.id)
    return row


@dataclass(frozen=True)
class Login:
    """A sign-in's outcome: ``session_id`` (the cookie's value) and the principal, or why not:
    ``locked_s`` > 0 when the account is locked (seconds left)."""

    principal: Principal | None = None
    session_id: str | None = None
    locked_s: int = 0


def principal_of(row: User, session_id: str) -> Principal:
    return Principal(
        None, row.name, ROLES[row.role], kind="user", role=row.role, csrf=csrf_token(session_id)
    )


def login(session: Session, name: str, password: str, settings: AccountSettings) -> Login:
    """Check a name and password; on success a new session. The caller commits either way
    (a failure is counted)."""
    at = now()
    row = repo.user_by_name(session, name)
    if row is not None and row.locked_until is not None and row.locked_until > at:
        _verify(_dummy_hash(), password)  # as long as any other answer
        return Login(locked_s=max(1, int((row.locked_until - at).total_seconds() + 0.999)))
    ok = _verify(row.password_hash if row is not None else _dummy_hash(), password)
    if row is None or row.disabled or not ok:
        if row is not None and not row.disabled:
            row.failed_attempts += 1
            if row.failed_attempts >= settings.lock_after:
                row.failed_attempts = 0
                row.locked_until = at + timedelta(seconds=settings.lock_s)
        return Login()
    row.failed_attempts = 0
    row.locked_until = None
    if hasher().check_needs_rehash(row.password_hash):
        row.password_hash = hasher().hash(password)
    repo.end_sessions(session, before=at)  # expired sessions of anyone
    session_id = secrets.token_urlsafe(32)
    repo.add_session(
        session,
        user_id=row.id,
        session_hash=hash_session(session_id),
        at=at,
        expires_at=at + timedelta(seconds=settings.session_max_s),
    )
    return Login(principal_of(row, session_id), session_id)


def _verify(digest: str, password: str) -> bool:
    try:
        return hasher().verify(digest, password)
    except (VerificationError, InvalidHashError):
        return False


def verify_session(
    session: Session, session_id: str, settings: AccountSettings
) -> Principal | None:
    """The session's person, or None for an unknown, ended, idle or expired session or a
    disabled user. Marks the session as seen (the caller commits)."""
    row = repo.session_by_hash(session, hash_session(session_id))
    if row is None:
        return None
    at = now()
    idle = (at - row.last_seen).total_seconds()
    if row.expires_at <= at or idle >= settings.session_idle_s or row.user.disabled:
        session.delete(row)
        return None
    if idle >= TOUCH_S:
        row.last_seen = at
    return principal_of(row.user, session_id)


def logout(session: Session, session_id: str) -> bool:
    return repo.end_sessions(session, session_hash=hash_session(session_id)) > 0
