"""Service fixtures: the app on a temporary SQLite file, tokens, and a forecast file.

``api`` runs the app without its job runner (jobs stay queued, so endpoint tests are fast and
exact); ``live_api`` runs it with real worker processes.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from backend.app import create_app
from backend.config import Settings
from backend.config.operations import OperationsSettings
from backend.services.tokens import create_token
from solver.formats import inflow_csv

INFLOWS = ("w1", "w2", "w3", "w4", "w5", "w6")
REF = datetime(2005, 10, 19, tzinfo=UTC)  # the oct2005 event's start


class Api:
    """A TestClient with the tokens of the test database."""

    def __init__(self, client: TestClient, write: str, read: str) -> None:
        self.client = client
        self.write = {"Authorization": f"Bearer {write}"}
        self.read = {"Authorization": f"Bearer {read}"}

    @property
    def app(self) -> Any:
        return self.client.app

    def get(self, url: str, **kw: Any) -> Any:
        kw.setdefault("headers", self.read)
        return self.client.get(url, **kw)

    def post(self, url: str, **kw: Any) -> Any:
        kw.setdefault("headers", self.write)
        return self.client.post(url, **kw)

    def count(self, table: str) -> int:
        from sqlalchemy import text

        with self.app.state.sessions() as s:
            return int(s.execute(text(f"SELECT count(*) FROM {table}")).scalar_one())

    def wait(self, job_id: int, timeout: float = 120.0) -> dict[str, Any]:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            job = self.get(f"/api/v1/jobs/{job_id}").json()
            if job["status"] in ("done", "failed", "cancelled"):
                return job
            time.sleep(0.25)
        raise AssertionError(f"job {job_id} did not finish in {timeout} s: {job}")


def _tokens(app: Any) -> tuple[str, str]:
    with app.state.sessions.begin() as s:
        _, write = create_token(s, "test-writer", "write")
        _, read = create_token(s, "test-reader", "read")
    return write, read


def make_settings(tmp_path: Path, **kw: Any) -> Settings:
    kw.setdefault("database", tmp_path / "ccmpc.db")
    # the TestClient reads a response to its end: an event stream ends after its first events
    kw.setdefault("operations", OperationsSettings(events_max_s=0.3))
    return Settings(workdir=tmp_path / "work", **kw)


@pytest.fixture
def api(tmp_path: Path) -> Iterator[Api]:
    app = create_app(make_settings(tmp_path), start_jobs=False)
    with TestClient(app) as client:
        yield Api(client, *_tokens(app))


@pytest.fixture
def api_both(db_url_migrated: str, tmp_path: Path) -> Iterator[Api]:
    """``api`` on SQLite and on PostgreSQL (tests/conftest.py ``db_url_migrated``); a module runs
    on both by defining its ``api`` fixture as this one."""
    app = create_app(make_settings(tmp_path, database=db_url_migrated), start_jobs=False)
    with TestClient(app) as client:
        yield Api(client, *_tokens(app))


@pytest.fixture
def live_api(tmp_path: Path, sim_workdir: Path) -> Iterator[Api]:
    """With two worker processes; the perfect-forecast cache is shared with the session."""
    settings = make_settings(tmp_path, workers=2, poll_s=0.2)
    settings.workdir = sim_workdir
    app = create_app(settings)
    with TestClient(app) as client:
        yield Api(client, *_tokens(app))


def forecast_bytes(
    steps: int = 48,
    level: float = 0.2,
    ref: datetime = REF,
    seed: int = 0,
) -> bytes:
    rng = np.random.default_rng(seed)
    mean = level * (1.0 + rng.random((steps, len(INFLOWS))))
    return inflow_csv(ref, 300.0, INFLOWS, mean, 0.1 * mean)


@pytest.fixture
def csv_forecast() -> Callable[..., bytes]:
    return forecast_bytes


def iso(t: datetime, minutes: int = 0) -> str:
    return (t + timedelta(minutes=minutes)).strftime("%Y-%m-%dT%H:%M:%SZ")
