"""Whether the database answers (for the health endpoints)."""

from __future__ import annotations

from sqlalchemy import text
from sqlalchemy.orm import Session, sessionmaker


def database_ok(sessions: sessionmaker[Session]) -> bool:
    try:
        with sessions() as s:
            s.execute(text("SELECT 1"))
    except Exception:
        return False
    return True
