"""The repository's shared helpers: one page of any list, the job queue's attempt guards."""

from __future__ import annotations

import pytest

from storage import repository as repo
from storage.db import make_engine, session_factory, upgrade
from storage.models import JobKind, RunStatus


@pytest.fixture
def sessions(db_url: str):
    """SQLite and PostgreSQL (tests/conftest.py ``db_url``)."""
    eng = make_engine(db_url)
    upgrade(eng)
    yield session_factory(eng)
    eng.dispose()


def _runs(sessions, n: int, kind: str = JobKind.RUN) -> list[int]:
    with sessions.begin() as s:
        return [
            repo.create_run(s, kind=kind, controller="bc", params={}, event="oct2005").id
            for _ in range(n)
        ]


def test_page_cuts_the_query_in_its_order_and_counts_the_whole(sessions) -> None:
    ids = _runs(sessions, 7)
    _runs(sessions, 2, JobKind.PLAN)
    with sessions() as s:
        stmt = repo.runs_query(kinds=[JobKind.RUN])
        items, total = repo.page(s, stmt, 3, 2)
        assert total == 7 and [r.id for r in items] == ids[::-1][2:5]
        assert repo.page(s, stmt, 50, 10) == ([], 7)
        items, total = repo.page(s, repo.runs_query(), 100, 0)
        assert total == 9 and len(items) == 9


def test_a_claim_is_taken_once_and_guards_every_later_write(sessions) -> None:
    (run_id,) = _runs(sessions, 1)
    with sessions.begin() as s:
        assert repo.queued_ids(s, [JobKind.RUN], 10) == [run_id]
        assert repo.claim(s, run_id) == 1
    with sessions.begin() as s:
        assert repo.claim(s, run_id) is None  # already running
        assert repo.queued_ids(s, [JobKind.RUN], 10) == []
        assert repo.current_attempt(s, run_id, 2) is None  # a stale worker
        assert not repo.fail_attempt(s, run_id, 2, "stale")
        assert repo.requeue_attempt(s, run_id, 1, "the service stopped; re-queued")
    with sessions() as s:
        run = repo.get_run(s, run_id)
        assert run.status == RunStatus.QUEUED and run.attempts == 0
    with sessions.begin() as s:
        assert repo.claim(s, run_id) == 1
        assert repo.fail_attempt(s, run_id, None, "boom")
    with sessions() as s:
        run = repo.get_run(s, run_id)
        assert run.status == "failed" and run.error == "boom" and run.finished_at is not None


def test_cancel_requests_and_running_cancellation(sessions) -> None:
    a, b = _runs(sessions, 2)
    with sessions.begin() as s:
        repo.claim(s, a)
        assert repo.request_cancel(s, repo.get_run(s, a))  # running: asked to stop
        assert repo.request_cancel(s, repo.get_run(s, b))  # queued: cancelled now
    with sessions.begin() as s:
        assert repo.cancel_requested(s, [a, b]) == [a] and repo.cancel_requested(s, []) == []
        assert repo.get_run(s, b).status == "cancelled"
        assert not repo.request_cancel(s, repo.get_run(s, b))  # finished
        assert repo.cancel_running(s, a, "cancelled while running")
        assert not repo.cancel_running(s, a, "again")
    with sessions() as s:
        assert repo.running_jobs(s) == []


def test_tokens_and_ingestions(sessions) -> None:
    with sessions.begin() as s:
        t1 = repo.add_token(s, name="a", scope="read", token_hash="h1").id
        repo.add_token(s, name="b", scope="write", token_hash="h2")
        repo.add_ingestion(s, source="x", location="/f", status="ok", detail="stored")
    with sessions() as s:
        assert [t.name for t in repo.list_tokens(s)] == ["a", "b"]
        assert repo.token_by_hash(s, "h1").id == t1 and repo.token_by_hash(s, "nope") is None
        rows, total = repo.page(s, repo.ingestions_query(status="ok"), 10, 0)
        assert total == 1 and rows[0].problems == []
