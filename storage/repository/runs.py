"""Runs (closed loops, plans, run-off jobs, sweep members), their traces, and sweeps."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from datetime import datetime
from typing import Any

import numpy as np
from sqlalchemy import Select, select
from sqlalchemy.orm import Session

from storage.arrays import from_bytes, to_bytes
from storage.models import JobKind, Run, RunStatus, Sweep, Trace, utcnow

STATUSES = tuple(RunStatus)


def create_run(
    session: Session,
    *,
    kind: str,
    controller: str,
    params: Mapping[str, Any],
    event: str | None = None,
    forecast_id: int | None = None,
    sweep_id: int | None = None,
    network: str = "astlingen",
) -> Run:
    run = Run(
        network=network,
        kind=kind,
        controller=controller,
        params=dict(params),
        event=event,
        forecast_id=forecast_id,
        sweep_id=sweep_id,
        status=RunStatus.QUEUED,
    )
    session.add(run)
    session.flush()
    return run


def get_run(session: Session, run_id: int) -> Run | None:
    return session.get(Run, run_id)


def set_status(session: Session, run: Run, status: str, error: str | None = None) -> None:
    if status not in STATUSES:
        raise ValueError(f"status must be one of {', '.join(STATUSES)}, not {status!r}")
    run.status = status
    now = utcnow()
    if status == RunStatus.RUNNING:
        run.started_at = now
    if RunStatus(status).finished:
        run.finished_at = now
    if error is not None:
        run.error = error


def set_progress(session: Session, run: Run, percent: float, sim_time: float) -> None:
    run.progress = float(min(100.0, max(0.0, percent)))
    run.sim_time = float(sim_time)


def request_cancel(session: Session, run: Run) -> bool:
    """Cancel a queued job now, or ask the runner to stop a running one; False if finished."""
    if run.status == RunStatus.QUEUED:
        set_status(session, run, RunStatus.CANCELLED, error="cancelled before it ran")
        return True
    if run.status == RunStatus.RUNNING:
        run.cancel_requested = True
        return True
    return False


def save_result(
    session: Session,
    run: Run,
    *,
    kpis: Mapping[str, Any],
    timings: Mapping[str, Any],
    traces: Mapping[str, np.ndarray],
) -> None:
    """KPIs, timings and every trace of a finished run; marks it done. One transaction with the
    caller's commit: if anything fails, nothing of the result is kept."""
    for name, values in traces.items():
        arr = np.asarray(values)
        if arr.ndim != 1:
            raise ValueError(f"trace {name!r} must be one-dimensional, got shape {arr.shape}")
        session.add(Trace(run_id=run.id, name=name, data=to_bytes(arr)))
    run.kpis = dict(kpis)
    run.timings = dict(timings)
    run.progress = 100.0
    set_status(session, run, RunStatus.DONE)
    session.flush()


def add_plan(
    session: Session,
    *,
    controller: str,
    params: Mapping[str, Any],
    forecast_id: int,
    result: dict[str, Any],
    timings: dict[str, Any],
    network: str = "astlingen",
) -> Run:
    """A plan, done as it is stored (a plan is solved at once, not queued)."""
    run = create_run(
        session,
        kind=JobKind.PLAN,
        controller=controller,
        params=params,
        forecast_id=forecast_id,
        network=network,
    )
    run.status = RunStatus.DONE
    run.progress = 100.0
    run.started_at = run.finished_at = utcnow()
    run.result = result
    run.timings = timings
    session.flush()
    return run


def newest_plan(session: Session, network: str | None = None) -> Run | None:
    """The plan stored last (of ``network``; None: of any network)."""
    stmt = select(Run).where(Run.kind == JobKind.PLAN)
    if network is not None:
        stmt = stmt.where(Run.network == network)
    return session.scalar(stmt.order_by(Run.id.desc()).limit(1))


def runoff_job(session: Session, forecast_id: int) -> Run | None:
    """The run-off job of rain forecast ``forecast_id``, if one was queued."""
    return session.scalar(
        select(Run).where(Run.kind == JobKind.RUNOFF, Run.forecast_id == forecast_id).limit(1)
    )


def load_traces(
    session: Session, run_id: int, names: Iterable[str] | None = None
) -> dict[str, np.ndarray]:
    stmt = select(Trace).where(Trace.run_id == run_id)
    if names is not None:
        stmt = stmt.where(Trace.name.in_(list(names)))
    return {t.name: from_bytes(t.data) for t in session.scalars(stmt)}


def trace_names(session: Session, run_ids: list[int]) -> dict[int, list[str]]:
    """The trace names (sorted) of several runs in one query (a list page must not ask once
    per run)."""
    out: dict[int, list[str]] = {i: [] for i in run_ids}
    rows = session.execute(
        select(Trace.run_id, Trace.name).where(Trace.run_id.in_(run_ids)).order_by(Trace.name)
    )
    for run_id, name in rows:
        out[run_id].append(name)
    return out


def runs_query(
    *,
    kinds: Iterable[str] | None = None,
    status: str | None = None,
    controller: str | None = None,
    event: str | None = None,
    sweep_id: int | None = None,
    created_after: datetime | None = None,
    created_before: datetime | None = None,
    network: str | None = None,
) -> Select[Any]:
    """Runs, newest first, for :func:`storage.repository.page`; each filter given narrows."""
    stmt = select(Run)
    if kinds is not None:
        stmt = stmt.where(Run.kind.in_(list(kinds)))
    for column, value in (
        (Run.status, status),
        (Run.controller, controller),
        (Run.event, event),
        (Run.sweep_id, sweep_id),
        (Run.network, network),
    ):
        if value is not None:
            stmt = stmt.where(column == value)
    if created_after is not None:
        stmt = stmt.where(Run.created_at >= created_after)  # UTCDateTime converts
    if created_before is not None:
        stmt = stmt.where(Run.created_at < created_before)
    return stmt.order_by(Run.id.desc())


def list_runs(
    session: Session,
    *,
    status: str | None = None,
    controller: str | None = None,
    event: str | None = None,
    kind: str | None = None,
    limit: int = 50,
    offset: int = 0,
) -> list[Run]:
    stmt = runs_query(
        kinds=None if kind is None else [kind], status=status, controller=controller, event=event
    )
    return list(session.scalars(stmt.limit(limit).offset(offset)))


# --- sweeps --------------------------------------------------------------------------------------


def add_sweep(
    session: Session,
    *,
    name: str,
    family: str,
    title: str,
    params: dict[str, Any],
    network: str = "astlingen",
) -> Sweep:
    sweep = Sweep(name=name, family=family, title=title, params=params, network=network)
    session.add(sweep)
    session.flush()
    return sweep


def get_sweep(session: Session, sweep_id: int) -> Sweep | None:
    return session.get(Sweep, sweep_id)


def sweep_members(session: Session, sweep_id: int) -> list[Run]:
    """The runs of a sweep, oldest first."""
    return list(session.scalars(select(Run).where(Run.sweep_id == sweep_id).order_by(Run.id)))


def sweeps_query(network: str | None = None) -> Select[Any]:
    """Sweeps (of ``network``; None: of any), newest first, for :func:`storage.repository.page`."""
    stmt = select(Sweep)
    if network is not None:
        stmt = stmt.where(Sweep.network == network)
    return stmt.order_by(Sweep.id.desc())
