"""Two `ccmpc serve` processes on one PostgreSQL database (the session's server, tests/pg.py):
jobs are claimed once across them, a killed instance's job is re-run by the other once its lease
has expired (the other's running jobs untouched), and the leader lease moves the scheduled
ingestion to the survivor without ingesting anything twice."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from sqlalchemy import text

from storage.db import make_engine, session_factory, upgrade
from tests.backend.conftest import forecast_bytes
from tests.pg import PgServer

pytestmark = pytest.mark.slow
LEASE_S = 3.0
# runs posted to the two instances (2 workers each): 4 start at once, the rest wait in the queue
RUNS = 10


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Instance:
    def __init__(self, tmp: Path, name: str, url: str, sim_workdir: Path, ingest: Path) -> None:
        self.name, self.port = name, _free_port()
        self.base = f"http://127.0.0.1:{self.port}"
        self.dir = tmp / name
        self.dir.mkdir()
        self.log = self.dir / "serve.log"
        self.config = self.dir / "ccmpc.toml"
        self.config.write_text(
            f'database = "{url}"\ninstance_id = "{name}"\nlease_s = {LEASE_S}\n'
            f'networks = ["astlingen", "theta"]\nworkers = 2\npoll_s = 0.2\n'
            f'workdir = "{sim_workdir}"\n'
            f'[[ingest]]\nname = "drop"\nfolder = "{ingest}"\nglob = "*.csv"\ninterval_s = 0.5\n'
        )
        self.proc: subprocess.Popen[bytes] | None = None

    def start(self) -> None:
        self.proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "backend.cli",
                "serve",
                "--config",
                str(self.config),
                "--port",
                str(self.port),
            ],
            cwd=self.dir,
            stdout=self.log.open("ab"),
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            try:
                if httpx.get(f"{self.base}/api/v1/health/ready", timeout=1).status_code == 200:
                    return
            except httpx.HTTPError:
                pass
            assert self.proc.poll() is None, self.log.read_text()
            time.sleep(0.2)
        raise AssertionError(self.log.read_text())

    def kill(self) -> None:
        assert self.proc is not None
        os.killpg(self.proc.pid, signal.SIGKILL)  # the service and its worker processes
        self.proc.wait(10)

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(20)
            except subprocess.TimeoutExpired:
                self.kill()


@pytest.fixture
def two(pg_server: PgServer, tmp_path: Path, sim_workdir: Path) -> Iterator[tuple[Any, ...]]:
    url = pg_server.database()
    engine = make_engine(url)
    upgrade(engine)
    sessions = session_factory(engine)
    from backend.services.tokens import create_token

    with sessions.begin() as s:
        _, token = create_token(s, "ops", "write")
    drop = tmp_path / "drop"
    drop.mkdir()
    a = Instance(tmp_path, "a", url, sim_workdir, drop)
    b = Instance(tmp_path, "b", url, sim_workdir, drop)
    a.start()
    b.start()
    try:
        yield a, b, sessions, {"Authorization": f"Bearer {token}"}, drop
    finally:
        a.stop()
        b.stop()
        engine.dispose()


def _rows(sessions: Any, sql: str) -> list[Any]:
    with sessions() as s:
        return list(s.execute(text(sql)))


def _until(check: Any, timeout: float, what: str) -> Any:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        got = check()
        if got:
            return got
        time.sleep(0.1)
    raise AssertionError(f"not within {timeout} s: {what}")


def test_runs_are_done_once_and_a_killed_instance_s_job_moves_over(two: Any) -> None:
    a, b, sessions, h, _ = two
    ids = []
    for i in range(RUNS):
        inst = (a, b)[i % 2]
        r = httpx.post(
            f"{inst.base}/api/v1/runs",
            headers=h,
            timeout=30,
            json={"network": "theta", "controller": "static"},
        )
        assert r.status_code in (201, 202), r.text
        ids.append(r.json()["id"])
    # a mid-run: kill it (and its workers) while it runs a job
    running_a = _until(
        lambda: _rows(
            sessions, "SELECT id FROM runs WHERE status = 'running' AND claimed_by = 'a'"
        ),
        60,
        "a job running on a",
    )
    running_b = [
        r.id
        for r in _rows(
            sessions, "SELECT id FROM runs WHERE status = 'running' AND claimed_by = 'b'"
        )
    ]
    a.kill()
    killed_at = time.time()
    orphans = {r.id for r in running_a}

    def all_done() -> bool:
        done = _rows(
            sessions, "SELECT count(*) FROM runs WHERE status IN ('done', 'failed', 'cancelled')"
        )
        return done[0][0] == RUNS

    _until(all_done, 240, f"all {RUNS} runs finished")
    rows = {
        r.id: r
        for r in _rows(sessions, "SELECT id, status, attempts, claimed_by, started_at FROM runs")
    }
    assert sorted(rows) == sorted(ids)  # none lost, none extra
    assert all(r.status == "done" for r in rows.values()), rows
    for rid in orphans:  # re-run by b, after a's lease expired
        assert rows[rid].attempts == 2 and rows[rid].claimed_by == "b"
        assert rows[rid].started_at.timestamp() >= killed_at + LEASE_S * 0.5 - 1  # naive UTC
    others = [r for rid, r in rows.items() if rid not in orphans]
    assert all(r.attempts == 1 for r in others), others  # exactly once
    assert all(rows[rid].attempts == 1 and rows[rid].claimed_by == "b" for rid in running_b)
    counts = {
        "runs": len(rows),
        "attempts": sum(r.attempts for r in rows.values()),
        "re-run": len(orphans),
        "by_b": sum(r.claimed_by == "b" for r in rows.values()),
    }
    print("two instances:", counts)
    assert counts["attempts"] == RUNS + len(orphans)


def test_the_leader_lease_moves_the_schedules_without_double_ingestion(two: Any) -> None:
    a, b, sessions, _, drop = two

    def leader() -> str | None:
        rows = _rows(
            sessions,
            "SELECT holder FROM leases WHERE name = 'leader' "
            "AND expires_at > now() AT TIME ZONE 'UTC'",
        )
        return rows[0][0] if rows else None

    first = _until(leader, 10, "a leader")
    (drop / "one.csv").write_bytes(forecast_bytes(seed=1))
    _until(lambda: _rows(sessions, "SELECT id FROM forecasts"), 20, "the first file ingested")
    time.sleep(2)  # both instances' schedulers keep firing; only the leader passes
    lead, other = (a, b) if first == "a" else (b, a)
    lead.kill()
    killed = time.monotonic()
    _until(lambda: leader() == other.name, LEASE_S * 2 + 2, "the other takes over")
    took = time.monotonic() - killed
    (drop / "two.csv").write_bytes(forecast_bytes(seed=2))
    _until(
        lambda: len(_rows(sessions, "SELECT id FROM forecasts")) == 2,
        20,
        "the second file ingested by the new leader",
    )
    time.sleep(2)
    forecasts = _rows(sessions, "SELECT count(*) FROM forecasts")[0][0]
    ok = _rows(
        sessions,
        "SELECT source, location, count(*) FROM ingestions WHERE status = 'ok' "
        "GROUP BY source, location",
    )
    print(
        "leader:",
        first,
        "->",
        other.name,
        f"after {took:.1f} s;",
        "forecasts",
        forecasts,
        "ingested",
        [tuple(r) for r in ok],
    )
    assert forecasts == 2
    assert len(ok) == 2 and all(r[2] == 1 for r in ok)  # each file once
    assert took <= LEASE_S + 2


def test_the_cli_takes_a_database_url_and_hides_its_password(
    pg_server: PgServer, tmp_path: Path
) -> None:
    url = pg_server.database().replace("postgres@", "postgres:s3cret@")  # trust: any password
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "backend.cli",
            "token",
            "create",
            "--name",
            "ops",
            "--scope",
            "read",
            "--db",
            url,
            "--create",
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert r.returncode == 0, r.stderr
    assert "Database: postgresql+psycopg://postgres:***@127.0.0.1" in r.stderr
    assert "s3cret" not in r.stderr and list(tmp_path.iterdir()) == []  # no file made
    engine = make_engine(url)
    with engine.connect() as c:
        assert c.execute(text("SELECT count(*) FROM tokens")).scalar() == 1
    engine.dispose()
    from backend.config import Settings

    assert Settings(database=url).database_url == url
    assert Settings(database=tmp_path / "a.db").database == tmp_path / "a.db"
