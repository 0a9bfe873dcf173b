"""Engine and sessions: SQLite (WAL, foreign keys on) by default, or PostgreSQL (psycopg 3,
``postgresql+psycopg://...``: a connection pool checked before use); schema by Alembic
migrations, the same on both.

No engine is built at import time: the service, the CLI and the tests each call
:func:`make_engine` with their own URL and :func:`upgrade` to bring the schema to the newest
revision (a database made by an older version is migrated, a new file is created).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from alembic import command
from alembic.config import Config
from sqlalchemy import Engine, create_engine, event
from sqlalchemy.orm import Session, sessionmaker

MIGRATIONS = Path(__file__).with_name("migrations")
BUSY_TIMEOUT_MS = 5000
POOL_SIZE = 5  # connections kept open per process (database servers)
POOL_OVERFLOW = 10  # more while busy
POOL_RECYCLE_S = 1800


def sqlite_url(path: str | Path) -> str:
    return f"sqlite:///{Path(path)}"


def make_engine(url: str) -> Engine:
    """An engine for ``url``; for SQLite with WAL journaling, foreign keys and a busy timeout,
    for a database server with a pool that drops connections the server closed."""
    if url.startswith("sqlite"):
        engine = create_engine(url)
    else:
        engine = create_engine(
            url,
            pool_size=POOL_SIZE,
            max_overflow=POOL_OVERFLOW,
            pool_pre_ping=True,
            pool_recycle=POOL_RECYCLE_S,
        )
    if engine.dialect.name == "sqlite":

        @event.listens_for(engine, "connect")
        def _pragmas(dbapi_conn: Any, _record: Any) -> None:
            cur = dbapi_conn.cursor()
            cur.execute("PRAGMA journal_mode=WAL")
            cur.execute("PRAGMA foreign_keys=ON")
            cur.execute(f"PRAGMA busy_timeout={BUSY_TIMEOUT_MS}")
            cur.close()

    return engine


def alembic_config(engine: Engine) -> Config:
    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS))
    cfg.attributes["engine"] = engine
    return cfg


def upgrade(engine: Engine, revision: str = "head") -> None:
    """Create or migrate the schema to ``revision``."""
    command.upgrade(alembic_config(engine), revision)


def session_factory(engine: Engine) -> sessionmaker[Session]:
    return sessionmaker(engine, expire_on_commit=False)
