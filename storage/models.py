"""Tables (SQLAlchemy 2.0): forecasts, runs (closed loops, plans, sweep members; their status is
the job's), traces (one compact array per series and run), sweeps, tokens.

Arrays are stored as ``.npy`` bytes (see :mod:`storage.arrays`), not one row per value.
"""

from __future__ import annotations

from datetime import UTC, datetime
from enum import StrEnum
from typing import Any

from sqlalchemy import JSON, DateTime, Dialect, ForeignKey, Index, LargeBinary, String, Text
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship
from sqlalchemy.types import TypeDecorator


def utcnow() -> datetime:
    return datetime.now(UTC)


class UTCDateTime(TypeDecorator[datetime]):
    """Stored as naive UTC (SQLite has no time zones), always returned aware in UTC."""

    impl = DateTime
    cache_ok = True

    def process_bind_param(self, value: datetime | None, dialect: Dialect) -> datetime | None:
        if value is None:
            return None
        if value.tzinfo is not None:
            value = value.astimezone(UTC)
        return value.replace(tzinfo=None)

    def process_result_value(self, value: datetime | None, dialect: Dialect) -> datetime | None:
        return value.replace(tzinfo=UTC) if value is not None else None


class RunStatus(StrEnum):
    """The status of a ``runs`` row (a job's life); stored as these strings."""

    QUEUED = "queued"
    RUNNING = "running"
    DONE = "done"
    FAILED = "failed"
    CANCELLED = "cancelled"

    @property
    def finished(self) -> bool:
        return self in (RunStatus.DONE, RunStatus.FAILED, RunStatus.CANCELLED)


class JobKind(StrEnum):
    """What a ``runs`` row is: a closed loop, an operational plan, or a run-off computation."""

    RUN = "run"
    PLAN = "plan"
    RUNOFF = "runoff"


#: the kinds the job runner executes (a plan is solved at once, when it is asked for)
RUNNER_KINDS: tuple[JobKind, ...] = (JobKind.RUN, JobKind.RUNOFF)


class ForecastKind(StrEnum):
    INFLOW = "inflow"  # m3/s per inflow point
    RAIN = "rain"  # mm/h per rain gauge


class IngestionStatus(StrEnum):
    """The outcome of one file of an ingestion pass (see :mod:`backend.ingest`)."""

    OK = "ok"
    UNCHANGED = "unchanged"
    REJECTED = "rejected"
    ERROR = "error"


class Base(DeclarativeBase):
    type_annotation_map = {
        dict[str, Any]: JSON,
        list[Any]: JSON,
        datetime: UTCDateTime,
    }


class Forecast(Base):
    __tablename__ = "forecasts"

    id: Mapped[int] = mapped_column(primary_key=True)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    source: Mapped[str] = mapped_column(String(32))  # upload | ingest | perfect | synthetic
    kind: Mapped[str] = mapped_column(String(16))  # ForecastKind
    name: Mapped[str] = mapped_column(String(255), default="")
    content_hash: Mapped[str] = mapped_column(String(64), unique=True)
    raw: Mapped[bytes | None] = mapped_column(LargeBinary)  # the file as uploaded
    media_type: Mapped[str] = mapped_column(String(64), default="")
    reference_time: Mapped[datetime | None]
    dt: Mapped[float]
    steps: Mapped[int]
    inflows: Mapped[list[Any]]  # inflow point names, column order of mean/std
    mean: Mapped[bytes] = mapped_column(LargeBinary)  # (steps, n) m3/s (rain: mm/h)
    std: Mapped[bytes] = mapped_column(LargeBinary)
    meta: Mapped[dict[str, Any]] = mapped_column(default=dict)
    # rain forecasts given as an ensemble: (members, steps, gauges) mm/h
    members: Mapped[bytes | None] = mapped_column(LargeBinary)
    # an inflow forecast computed from a rain forecast points at it
    parent_id: Mapped[int | None] = mapped_column(ForeignKey("forecasts.id"))
    # the network this row belongs to (a name of the service's ``networks`` setting)
    network: Mapped[str] = mapped_column(
        String(255), default="astlingen", server_default="astlingen", index=True
    )


class Sweep(Base):
    __tablename__ = "sweeps"

    id: Mapped[int] = mapped_column(primary_key=True)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    name: Mapped[str] = mapped_column(String(255))
    family: Mapped[str] = mapped_column(String(32))  # gamma | bound | scale | offset | grid
    title: Mapped[str] = mapped_column(String(255), default="")
    params: Mapped[dict[str, Any]] = mapped_column(default=dict)
    # the network this row belongs to (a name of the service's ``networks`` setting)
    network: Mapped[str] = mapped_column(
        String(255), default="astlingen", server_default="astlingen", index=True
    )
    runs: Mapped[list[Run]] = relationship(back_populates="sweep")


class Run(Base):
    __tablename__ = "runs"
    __table_args__ = (
        Index("ix_runs_status", "status"),
        Index("ix_runs_created", "created_at"),
        Index("ix_runs_kind", "kind"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    kind: Mapped[str] = mapped_column(String(16))  # JobKind
    status: Mapped[str] = mapped_column(String(16), default=RunStatus.QUEUED)  # RunStatus
    params: Mapped[dict[str, Any]] = mapped_column(default=dict)
    event: Mapped[str | None] = mapped_column(String(64))
    controller: Mapped[str] = mapped_column(String(16))
    forecast_id: Mapped[int | None] = mapped_column(ForeignKey("forecasts.id"))
    sweep_id: Mapped[int | None] = mapped_column(ForeignKey("sweeps.id"))
    progress: Mapped[float] = mapped_column(default=0.0)  # 0..100
    sim_time: Mapped[float] = mapped_column(default=0.0)  # simulated seconds reached
    error: Mapped[str | None] = mapped_column(Text)
    kpis: Mapped[dict[str, Any] | None] = mapped_column(JSON)
    timings: Mapped[dict[str, Any] | None] = mapped_column(JSON)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    started_at: Mapped[datetime | None]
    finished_at: Mapped[datetime | None]
    label: Mapped[str | None] = mapped_column(String(255))  # column label within its sweep
    result: Mapped[dict[str, Any] | None] = mapped_column(JSON)  # plans: the plan; runoff: ids
    attempts: Mapped[int] = mapped_column(default=0)  # times a worker started this job
    cancel_requested: Mapped[bool] = mapped_column(default=False)
    # the network this row belongs to (a name of the service's ``networks`` setting)
    network: Mapped[str] = mapped_column(
        String(255), default="astlingen", server_default="astlingen", index=True
    )

    sweep: Mapped[Sweep | None] = relationship(back_populates="runs")
    traces: Mapped[list[Trace]] = relationship(
        back_populates="run", cascade="all, delete-orphan", passive_deletes=True
    )


class Trace(Base):
    __tablename__ = "traces"

    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"), primary_key=True)
    name: Mapped[str] = mapped_column(String(64), primary_key=True)
    data: Mapped[bytes] = mapped_column(LargeBinary)  # .npy bytes of a 1-D array

    run: Mapped[Run] = relationship(back_populates="traces")


class Token(Base):
    __tablename__ = "tokens"

    id: Mapped[int] = mapped_column(primary_key=True)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    name: Mapped[str] = mapped_column(String(255))
    scope: Mapped[str] = mapped_column(String(16))  # read | write
    token_hash: Mapped[str] = mapped_column(String(128), unique=True)
    revoked: Mapped[bool] = mapped_column(default=False)


class Ingestion(Base):
    """One outcome of a scheduled (or manual) pass over a forecast source."""

    __tablename__ = "ingestions"
    __table_args__ = (Index("ix_ingestions_created", "created_at"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    source: Mapped[str] = mapped_column(String(255))  # configured source name
    location: Mapped[str] = mapped_column(Text)  # file path or URL
    status: Mapped[str] = mapped_column(String(16))  # IngestionStatus
    detail: Mapped[str] = mapped_column(Text, default="")
    problems: Mapped[list[Any]] = mapped_column(default=list)
    forecast_id: Mapped[int | None] = mapped_column(ForeignKey("forecasts.id"))
    plan_id: Mapped[int | None] = mapped_column(ForeignKey("runs.id"))
