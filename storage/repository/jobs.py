"""The job queue: claiming, attempts, re-queueing and failing ``runs`` rows of the runner's kinds.

Every write for a job that a worker may be running is guarded by its attempt number: a stale
worker (cancelled, or the job re-run meanwhile) can never overwrite the current one.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from sqlalchemy import select, update
from sqlalchemy.orm import Session

from storage.models import RUNNER_KINDS, Run, RunStatus, utcnow
from storage.repository.runs import set_status


def is_current(run: Run | None, attempt: int | None) -> bool:
    """The row is still running under this attempt (``None``: any attempt)."""
    return (
        run is not None
        and run.status == RunStatus.RUNNING
        and (attempt is None or run.attempts == attempt)
    )


def current_attempt(session: Session, run_id: int, attempt: int | None) -> Run | None:
    """Job ``run_id`` if it is still running under ``attempt``, else None."""
    run = session.get(Run, run_id)
    return run if is_current(run, attempt) else None


def queued_ids(session: Session, kinds: Iterable[str], limit: int) -> list[int]:
    """Up to ``limit`` queued jobs of ``kinds``, oldest first."""
    return list(
        session.scalars(
            select(Run.id)
            .where(Run.status == RunStatus.QUEUED, Run.kind.in_(list(kinds)))
            .order_by(Run.id)
            .limit(limit)
        )
    )


def claim(session: Session, run_id: int, instance: str | None = None) -> int | None:
    """Take queued job ``run_id`` for ``instance`` (atomically: two runners on one database
    never both get it); returns its attempt number, or None if it was not queued any more.

    On PostgreSQL the row is locked first (``SELECT ... FOR UPDATE SKIP LOCKED``: a row another
    instance is claiming is skipped, not waited for); on SQLite the guarded update is atomic."""
    if session.get_bind().dialect.name == "postgresql":
        locked = session.scalar(
            select(Run.id)
            .where(Run.id == run_id, Run.status == RunStatus.QUEUED)
            .with_for_update(skip_locked=True)
        )
        if locked is None:
            return None
    res: Any = session.execute(
        update(Run)
        .where(Run.id == run_id, Run.status == RunStatus.QUEUED)
        .values(
            claimed_by=instance,
            status=RunStatus.RUNNING,
            attempts=Run.attempts + 1,
            started_at=utcnow(),
            progress=0.0,
            sim_time=0.0,
        )
        .execution_options(synchronize_session=False)
    )
    if res.rowcount != 1:
        return None
    return int(session.scalar(select(Run.attempts).where(Run.id == run_id)) or 0)


def running_jobs(session: Session, lock: bool = False) -> list[Run]:
    """Jobs marked running (after a restart: left by the service that stopped); ``lock``: rows
    locked for this transaction (PostgreSQL; skipping those another instance has locked)."""
    stmt = select(Run).where(Run.status == RunStatus.RUNNING, Run.kind.in_(list(RUNNER_KINDS)))
    if lock and session.get_bind().dialect.name == "postgresql":
        stmt = stmt.with_for_update(skip_locked=True)
    return list(session.scalars(stmt))


def requeue(session: Session, run: Run, reason: str) -> None:
    """Back in the queue from the start; the attempt it had counts."""
    run.status = RunStatus.QUEUED
    run.progress = 0.0
    run.sim_time = 0.0
    run.error = reason
    run.claimed_by = None


def requeue_attempt(session: Session, run_id: int, attempt: int, reason: str) -> bool:
    """Back in the queue if still running under ``attempt``, which does not count (the service
    stopped it, the job did not fail)."""
    run = current_attempt(session, run_id, attempt)
    if run is None:
        return False
    run.status = RunStatus.QUEUED
    run.attempts = max(0, run.attempts - 1)
    run.progress = 0.0
    run.error = reason
    run.claimed_by = None
    return True


def fail_attempt(session: Session, run_id: int, attempt: int | None, reason: str) -> bool:
    """Failed with ``reason`` if still running under ``attempt``."""
    run = current_attempt(session, run_id, attempt)
    if run is None:
        return False
    set_status(session, run, RunStatus.FAILED, error=reason)
    return True


def cancel_requested(session: Session, run_ids: Iterable[int]) -> list[int]:
    """Those of ``run_ids`` whose cancellation was asked for."""
    ids = list(run_ids)
    if not ids:
        return []
    return list(session.scalars(select(Run.id).where(Run.id.in_(ids), Run.cancel_requested)))


def cancel_running(session: Session, run_id: int, reason: str) -> bool:
    """Cancelled with ``reason`` if it is (still) running."""
    run = session.get(Run, run_id)
    if run is None or run.status != RunStatus.RUNNING:
        return False
    set_status(session, run, RunStatus.CANCELLED, error=reason)
    return True
