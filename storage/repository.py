"""The only place that reads and writes rows. Functions take a Session and commit nothing
themselves unless they say so: the caller owns the transaction, so a failure rolls back whole.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable, Mapping
from datetime import datetime
from typing import Any

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from storage.arrays import from_bytes, to_bytes
from storage.models import Forecast, Run, Trace, utcnow

STATUSES = ("queued", "running", "done", "failed", "cancelled")


def content_hash(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def add_forecast(
    session: Session,
    *,
    raw: bytes,
    source: str,
    kind: str,
    inflows: Iterable[str],
    mean: np.ndarray,
    std: np.ndarray,
    dt: float,
    name: str = "",
    media_type: str = "",
    reference_time: datetime | None = None,
    meta: Mapping[str, Any] | None = None,
    members: np.ndarray | None = None,
    parent_id: int | None = None,
) -> tuple[Forecast, bool]:
    """Store a parsed forecast beside its raw file; an identical file is not stored twice.

    Returns ``(forecast, created)``; ``created`` is False when a forecast with the same content
    hash already exists (that one is returned).
    """
    digest = content_hash(raw)
    existing = session.scalar(select(Forecast).where(Forecast.content_hash == digest))
    if existing is not None:
        return existing, False
    mean = np.asarray(mean, dtype=float)
    std = np.asarray(std, dtype=float)
    names = list(inflows)
    if mean.shape != std.shape or mean.ndim != 2 or mean.shape[1] != len(names):
        raise ValueError(
            f"mean {mean.shape} and std {std.shape} must both be (steps, {len(names)})"
        )
    fc = Forecast(
        source=source,
        kind=kind,
        name=name,
        content_hash=digest,
        raw=raw,
        media_type=media_type,
        reference_time=reference_time,
        dt=float(dt),
        steps=int(mean.shape[0]),
        inflows=names,
        mean=to_bytes(mean),
        std=to_bytes(std),
        meta=dict(meta or {}),
        members=to_bytes(np.asarray(members, dtype=float)) if members is not None else None,
        parent_id=parent_id,
    )
    session.add(fc)
    session.flush()
    return fc, True


def forecast_arrays(fc: Forecast) -> tuple[np.ndarray, np.ndarray]:
    return from_bytes(fc.mean), from_bytes(fc.std)


def newest_forecast(session: Session, kind: str = "inflow") -> Forecast | None:
    return session.scalar(
        select(Forecast).where(Forecast.kind == kind).order_by(Forecast.id.desc()).limit(1)
    )


def create_run(
    session: Session,
    *,
    kind: str,
    controller: str,
    params: Mapping[str, Any],
    event: str | None = None,
    forecast_id: int | None = None,
    sweep_id: int | None = None,
) -> Run:
    run = Run(
        kind=kind,
        controller=controller,
        params=dict(params),
        event=event,
        forecast_id=forecast_id,
        sweep_id=sweep_id,
        status="queued",
    )
    session.add(run)
    session.flush()
    return run


def set_status(session: Session, run: Run, status: str, error: str | None = None) -> None:
    if status not in STATUSES:
        raise ValueError(f"status must be one of {', '.join(STATUSES)}, not {status!r}")
    run.status = status
    now = utcnow()
    if status == "running":
        run.started_at = now
    if status in ("done", "failed", "cancelled"):
        run.finished_at = now
    if error is not None:
        run.error = error


def set_progress(session: Session, run: Run, percent: float, sim_time: float) -> None:
    run.progress = float(min(100.0, max(0.0, percent)))
    run.sim_time = float(sim_time)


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
    set_status(session, run, "done")
    session.flush()


def load_traces(
    session: Session, run_id: int, names: Iterable[str] | None = None
) -> dict[str, np.ndarray]:
    stmt = select(Trace).where(Trace.run_id == run_id)
    if names is not None:
        stmt = stmt.where(Trace.name.in_(list(names)))
    return {t.name: from_bytes(t.data) for t in session.scalars(stmt)}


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
    stmt = select(Run)
    for column, value in (
        (Run.status, status),
        (Run.controller, controller),
        (Run.event, event),
        (Run.kind, kind),
    ):
        if value is not None:
            stmt = stmt.where(column == value)
    return list(session.scalars(stmt.order_by(Run.id.desc()).limit(limit).offset(offset)))
