"""A throwaway PostgreSQL server for the tests: Debian's postgresql binaries, ``initdb`` into a
temporary folder, ``pg_ctl start`` on a free local port (trust authentication, 127.0.0.1 only),
one fresh database per test (``CREATE DATABASE`` from a migrated template), stopped at the end.

The binaries refuse to run as root: then they run as the ``postgres`` user (``runuser``).
"""

from __future__ import annotations

import contextlib
import itertools
import os
import shutil
import socket
import subprocess
import tempfile
from collections.abc import Iterator
from pathlib import Path

PG_BIN = Path("/usr/lib/postgresql/15/bin")
_names = itertools.count()


def available() -> bool:
    return (PG_BIN / "initdb").exists()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class PgServer:
    """One server; :meth:`database` makes a fresh database and returns its SQLAlchemy URL."""

    def __init__(self) -> None:
        self.root = Path(tempfile.mkdtemp(prefix="ccmpc-pg-"))
        self.data = self.root / "data"
        self.port = _free_port()
        self._as_user: list[str] = []
        self._template = ""
        if os.geteuid() == 0:
            os.chmod(self.root, 0o755)
            shutil.chown(self.root, "postgres", "postgres")
            self._as_user = ["runuser", "-u", "postgres", "--"]

    def _run(self, *args: str) -> None:
        subprocess.run([*self._as_user, *args], check=True, capture_output=True, timeout=60)

    def start(self) -> None:
        self._run(
            str(PG_BIN / "initdb"),
            "-D",
            str(self.data),
            "-U",
            "postgres",
            "--auth=trust",
            "-E",
            "UTF8",
            "--no-sync",
        )
        opts = (
            f"-c listen_addresses=127.0.0.1 -p {self.port} -k {self.root} -c fsync=off "
            "-c synchronous_commit=off -c full_page_writes=off -c max_connections=200"
        )
        self._run(
            str(PG_BIN / "pg_ctl"),
            "-D",
            str(self.data),
            "-l",
            str(self.root / "log"),
            "-o",
            opts,
            "-w",
            "-t",
            "30",
            "start",
        )

    def stop(self) -> None:
        with contextlib.suppress(Exception):
            self._run(str(PG_BIN / "pg_ctl"), "-D", str(self.data), "-m", "immediate", "stop")
        shutil.rmtree(self.root, ignore_errors=True)

    def url(self, name: str) -> str:
        return f"postgresql+psycopg://postgres@127.0.0.1:{self.port}/{name}"

    def migrated(self) -> str:
        """A new database with the newest schema (a copy of one migrated once per session: the
        migrations themselves are tested on empty databases); its URL."""
        if not self._template:
            from storage.db import make_engine, upgrade

            url = self.database()
            engine = make_engine(url)
            upgrade(engine)
            engine.dispose()  # a template must have no connections
            self._template = url.rsplit("/", 1)[1]
        return self.database(self._template)

    def database(self, template: str = "template1") -> str:
        """A new empty (or ``template``'s copy) database; its URL."""
        import psycopg

        name = f"t{os.getpid()}_{next(_names)}"
        with psycopg.connect(
            f"host=127.0.0.1 port={self.port} user=postgres dbname=postgres", autocommit=True
        ) as conn:
            conn.execute(f'CREATE DATABASE "{name}" TEMPLATE "{template}"')
        return self.url(name)


@contextlib.contextmanager
def server() -> Iterator[PgServer]:
    pg = PgServer()
    try:
        pg.start()
        yield pg
    finally:
        pg.stop()
