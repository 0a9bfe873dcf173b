"""Shared fixtures: the network and one work directory for the whole session.

The session work directory holds the perfect-forecast cache (``cache/``), so the uncontrolled
SWMM run behind each event's perfect forecast happens once per test session, not once per test.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from solver.network import Network, load_network
from tests import pg
from tests.pg import PgServer


@pytest.fixture(scope="session")
def network() -> Network:
    return load_network("astlingen")


@pytest.fixture(scope="session")
def sim_workdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A work directory shared by the session's simulations (outside the source tree)."""
    return tmp_path_factory.mktemp("simulations")


# --- the databases: SQLite files and a PostgreSQL server the session starts (tests/pg.py) -------

DATABASES = ("sqlite", "postgresql")


@pytest.fixture(scope="session")
def pg_server() -> Iterator[PgServer]:
    """One PostgreSQL server for the session (Debian's postgresql; .ci/run installs it)."""
    if not pg.available():
        raise RuntimeError(f"PostgreSQL is not installed ({pg.PG_BIN}); apt-get install postgresql")
    with pg.server() as server:
        yield server


@pytest.fixture(params=DATABASES)
def db_url(request: pytest.FixtureRequest, tmp_path: Path) -> str:
    """A new empty database's SQLAlchemy URL: a SQLite file, or a fresh PostgreSQL database."""
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'test.db'}"
    server: PgServer = request.getfixturevalue("pg_server")
    return server.database()


@pytest.fixture(params=DATABASES)
def db_url_migrated(request: pytest.FixtureRequest, tmp_path: Path) -> str:
    """As ``db_url``; on PostgreSQL already at the newest schema (faster: a template's copy)."""
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'test.db'}"
    server: PgServer = request.getfixturevalue("pg_server")
    return server.migrated()
