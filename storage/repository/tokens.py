"""API tokens (only their hashes are stored) and ingestion outcomes."""

from __future__ import annotations

from typing import Any

from sqlalchemy import Select, select
from sqlalchemy.orm import Session

from storage.models import Ingestion, Token


def add_token(session: Session, *, name: str, scope: str, token_hash: str) -> Token:
    row = Token(name=name, scope=scope, token_hash=token_hash)
    session.add(row)
    session.flush()
    return row


def token_by_hash(session: Session, token_hash: str) -> Token | None:
    return session.scalar(select(Token).where(Token.token_hash == token_hash))


def get_token(session: Session, token_id: int) -> Token | None:
    return session.get(Token, token_id)


def list_tokens(session: Session) -> list[Token]:
    """Every token, oldest first (for ``ccmpc token list``)."""
    return list(session.scalars(select(Token).order_by(Token.id)))


# --- ingestions ----------------------------------------------------------------------------------


def add_ingestion(
    session: Session,
    *,
    source: str,
    location: str,
    status: str,
    detail: str,
    problems: list[Any] | None = None,
    forecast_id: int | None = None,
    plan_id: int | None = None,
) -> Ingestion:
    row = Ingestion(
        source=source,
        location=location,
        status=status,
        detail=detail,
        problems=problems or [],
        forecast_id=forecast_id,
        plan_id=plan_id,
    )
    session.add(row)
    session.flush()
    return row


def ingestions_query(*, source: str | None = None, status: str | None = None) -> Select[Any]:
    """Ingestion outcomes, newest first, for :func:`storage.repository.page`."""
    stmt = select(Ingestion)
    if source is not None:
        stmt = stmt.where(Ingestion.source == source)
    if status is not None:
        stmt = stmt.where(Ingestion.status == status)
    return stmt.order_by(Ingestion.id.desc())
