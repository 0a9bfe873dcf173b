"""The types that differ between SQLite and PostgreSQL round-trip the same on both (times with
zones stored as naive UTC, the .npy arrays, JSON); leases are taken by one holder at a time;
a claim is taken once even by two sessions at the same moment."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta, timezone

import numpy as np
import pytest
from sqlalchemy import inspect, text

from storage import repository as repo
from storage.arrays import from_bytes, to_bytes
from storage.db import make_engine, session_factory, upgrade
from storage.models import Lease, Run, RunStatus, Trace
from storage.repository import jobs as jobs_repo
from storage.repository import leases as lease_repo


@pytest.fixture
def sessions(db_url: str):
    eng = make_engine(db_url)
    upgrade(eng)
    yield session_factory(eng)
    eng.dispose()


def test_times_arrays_and_json_round_trip(sessions) -> None:
    cest = timezone(timedelta(hours=2))
    t = datetime(2026, 7, 1, 14, 30, 15, 123456, tzinfo=cest)
    values = np.random.default_rng(3).normal(size=1151)
    with sessions.begin() as s:
        run = repo.create_run(
            s,
            kind="run",
            controller="static",
            params={"nested": {"a": [1, 2.5, None, "ü"]}},
            event="oct2005",
        )
        run.started_at = t
        s.add(Trace(run_id=run.id, name="V_T1", data=to_bytes(values)))
        rid = run.id
    with sessions() as s:
        run = s.get(Run, rid)
        assert run.started_at == t and run.started_at.tzinfo == UTC  # the same instant, in UTC
        assert run.started_at.hour == 12
        assert run.params == {"nested": {"a": [1, 2.5, None, "ü"]}}
        got = from_bytes(s.get(Trace, (rid, "V_T1")).data)
        assert got.dtype == values.dtype and np.array_equal(got, values)
        stored = s.execute(text("SELECT started_at FROM runs WHERE id = :i"), {"i": rid}).scalar()
        if isinstance(stored, str):  # SQLite: ISO text
            stored = datetime.fromisoformat(stored)
        assert stored.tzinfo is None and stored.hour == 12  # naive UTC on both databases
    cols = {c["name"]: c for c in inspect(sessions.kw["bind"]).get_columns("leases")}
    assert set(cols) == {"name", "holder", "expires_at", "renewed_at"}


def test_a_lease_has_one_holder_until_it_expires(sessions) -> None:
    t0 = datetime(2026, 1, 1, tzinfo=UTC)
    with sessions.begin() as s:
        assert lease_repo.take(s, "leader", "a", 10, now=t0)
    with sessions.begin() as s:
        assert not lease_repo.take(s, "leader", "b", 10, now=t0 + timedelta(seconds=5))
        assert lease_repo.take(s, "leader", "a", 10, now=t0 + timedelta(seconds=5))  # renewed
    with sessions.begin() as s:
        assert not lease_repo.take(s, "leader", "b", 10, now=t0 + timedelta(seconds=14))
        assert lease_repo.take(s, "leader", "b", 10, now=t0 + timedelta(seconds=16))  # expired
        assert lease_repo.holder_of(s, "leader", now=t0 + timedelta(seconds=17)) == "b"
        assert lease_repo.take(s, "instance:a", "a", 10, now=t0)
        assert lease_repo.take(s, "instance:b", "b", 10, now=t0 + timedelta(seconds=16))
        live = lease_repo.live_instances(s, ["a", "b", "c"], now=t0 + timedelta(seconds=17))
        assert live == {"b"}
    with sessions.begin() as s:
        lease_repo.release(s, "leader", "a")  # not a's any more: kept
        assert s.get(Lease, "leader").holder == "b"
        lease_repo.release(s, "leader", "b")
        assert s.get(Lease, "leader") is None


def test_two_sessions_claiming_at_once_get_the_job_once(sessions) -> None:
    with sessions.begin() as s:
        rid = repo.create_run(s, kind="run", controller="static", params={}, event="oct2005").id
    first, second = sessions(), sessions()
    try:
        got = jobs_repo.claim(first, rid, "a")  # holds its row lock until it commits
        assert got == 1
        if first.get_bind().dialect.name == "postgresql":
            assert jobs_repo.claim(second, rid, "b") is None  # skipped: locked, not waited for
        first.commit()
        assert jobs_repo.claim(second, rid, "b") is None  # not queued any more
        second.commit()
    finally:
        first.close()
        second.close()
    with sessions() as s:
        run = s.get(Run, rid)
        assert (run.status, run.attempts, run.claimed_by) == (RunStatus.RUNNING, 1, "a")
