"""People's accounts and their sessions (only hashes of passwords and session ids are kept)."""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import delete, select
from sqlalchemy.orm import Session

from storage.models import User, UserSession


def add_user(
    session: Session, *, name: str, role: str, password_hash: str, by: str, at: datetime
) -> User:
    row = User(
        name=name,
        role=role,
        password_hash=password_hash,
        created_at=at,
        changed_at=at,
        changed_by=by,
    )
    session.add(row)
    session.flush()
    return row


def user_by_name(session: Session, name: str) -> User | None:
    return session.scalar(select(User).where(User.name == name))


def list_users(session: Session) -> list[User]:
    """Every account, oldest first (for ``ccmpc user list``)."""
    return list(session.scalars(select(User).order_by(User.id)))


def add_session(
    session: Session, *, user_id: int, session_hash: str, at: datetime, expires_at: datetime
) -> UserSession:
    row = UserSession(
        user_id=user_id,
        session_hash=session_hash,
        created_at=at,
        last_seen=at,
        expires_at=expires_at,
    )
    session.add(row)
    session.flush()
    return row


def session_by_hash(session: Session, session_hash: str) -> UserSession | None:
    return session.scalar(select(UserSession).where(UserSession.session_hash == session_hash))


def end_sessions(
    session: Session,
    *,
    user_id: int | None = None,
    session_hash: str | None = None,
    before: datetime | None = None,
) -> int:
    """Delete the sessions of a user, one session, or those that expired before ``before``."""
    stmt = delete(UserSession)
    if user_id is not None:
        stmt = stmt.where(UserSession.user_id == user_id)
    if session_hash is not None:
        stmt = stmt.where(UserSession.session_hash == session_hash)
    if before is not None:
        stmt = stmt.where(UserSession.expires_at < before)
    return int(session.execute(stmt).rowcount or 0)  # type: ignore[attr-defined]
