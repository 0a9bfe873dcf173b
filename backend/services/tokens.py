"""Bearer tokens with scopes, stored as SHA-256 hashes.

Scopes, least privilege first: ``observe`` (a SCADA gateway: post observations, nothing else),
``forecast`` (a forecasting system: upload forecasts, nothing else), ``read`` (every read),
``operate`` (reads, acknowledging alarms, posting applied settings and overrides), ``write``
(everything).

A token is 32 random bytes (``secrets.token_urlsafe``) behind the prefix ``ccmpc_``; it is shown
once, at creation, and only its hash is kept. With that much entropy a plain SHA-256 is the
right hash (a slow password hash protects guessable secrets, not random ones), and the look-up
by hash never compares the secret itself.
"""

from __future__ import annotations

import hashlib
import hmac
import secrets
from dataclasses import dataclass

from sqlalchemy.orm import Session

from storage import repository as repo
from storage.models import Token

PREFIX = "ccmpc_"
SCOPES = ("read", "write", "observe", "operate", "forecast")
#: what each scope may do (a route needs one of these)
GRANTS: dict[str, frozenset[str]] = {
    "observe": frozenset({"observe"}),
    "forecast": frozenset({"forecast"}),
    "read": frozenset({"read"}),
    "operate": frozenset({"read", "operate"}),
    "write": frozenset({"read", "write", "observe", "operate", "forecast"}),
}


def hash_token(token: str) -> str:
    return hashlib.sha256(token.encode("utf-8")).hexdigest()


def create_token(session: Session, name: str, scope: str) -> tuple[Token, str]:
    """A new token; returns the row and the secret (never stored)."""
    if scope not in SCOPES:
        raise ValueError(f"scope must be one of {', '.join(SCOPES)}, got {scope!r}")
    name = name.strip()
    if not name or len(name) > 255:
        raise ValueError("name must be 1 to 255 characters")
    secret = PREFIX + secrets.token_urlsafe(32)
    return repo.add_token(session, name=name, scope=scope, token_hash=hash_token(secret)), secret


@dataclass(frozen=True)
class Principal:
    """Who makes a request: a machine's token, a signed-in person (``kind`` "user", the scope
    of their role; backend.services.users) or no one (reads open)."""

    token_id: int | None  # None: a person, or anonymous (reads open)
    name: str
    scope: str
    kind: str = "token"  # token, user, anonymous
    role: str | None = None  # a person's role (read, operate, admin)
    csrf: str | None = None  # a person's session: the token unsafe requests must send

    def allows(self, needed: str) -> bool:
        return needed in GRANTS.get(self.scope, frozenset())

    @property
    def by(self) -> str:
        """How the audit names the caller: ``user:anna``, ``token:scada-1`` (or ``anonymous``)."""
        return self.name if self.kind == "anonymous" else f"{self.kind}:{self.name}"


def verify(session: Session, secret: str) -> Principal | None:
    """The token's principal, or None for an unknown or revoked token."""
    digest = hash_token(secret)
    row = repo.token_by_hash(session, digest)
    if row is None or row.revoked or not hmac.compare_digest(row.token_hash, digest):
        return None
    return Principal(row.id, row.name, row.scope)


def revoke(session: Session, token_id: int) -> bool:
    row = repo.get_token(session, token_id)
    if row is None:
        return False
    row.revoked = True
    return True
