"""Tables (SQLAlchemy 2.0): forecasts, runs (closed loops, plans, sweep members; their status is
the job's), traces (one compact array per series and run), sweeps, tokens, users and their sessions.

Arrays are stored as ``.npy`` bytes (see :mod:`storage.arrays`), not one row per value.
"""

from __future__ import annotations

from datetime import UTC, datetime
from enum import StrEnum
from typing import Any

from sqlalchemy import JSON, DateTime, Dialect, ForeignKey, Index, LargeBinary, String, Text, text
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

    @property
    def waiting(self) -> bool:
        """In the queue: no worker has taken it yet."""
        return self is RunStatus.QUEUED

    @property
    def succeeded(self) -> bool:
        """Finished with a result (its KPIs, traces or plan)."""
        return self is RunStatus.DONE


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
    # the service instance running it (its lease "instance:<id>" in ``leases``); None: queued,
    # finished, or claimed before instances had ids
    claimed_by: Mapped[str | None] = mapped_column(String(255))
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
    scope: Mapped[str] = mapped_column(String(16))  # backend.services.tokens.SCOPES
    token_hash: Mapped[str] = mapped_column(String(128), unique=True)
    revoked: Mapped[bool] = mapped_column(default=False)


class User(Base):
    """A person's account (``ccmpc user``): the role maps to a scope
    (backend.services.users.ROLES); only the password's argon2 hash is kept."""

    __tablename__ = "users"

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(64), unique=True)
    role: Mapped[str] = mapped_column(String(16))  # read, operate, admin
    password_hash: Mapped[str] = mapped_column(String(255))
    disabled: Mapped[bool] = mapped_column(default=False)
    failed_attempts: Mapped[int] = mapped_column(default=0)  # since the last success or lock
    locked_until: Mapped[datetime | None] = mapped_column(default=None)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    changed_at: Mapped[datetime] = mapped_column(default=utcnow)
    changed_by: Mapped[str] = mapped_column(String(255), default="")  # who made the change


class UserSession(Base):
    """A signed-in person's session: the cookie's random id is kept as its SHA-256 only."""

    __tablename__ = "sessions"
    __table_args__ = (Index("ix_sessions_user", "user_id"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    session_hash: Mapped[str] = mapped_column(String(128), unique=True)
    user_id: Mapped[int] = mapped_column(ForeignKey("users.id", ondelete="CASCADE"))
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    last_seen: Mapped[datetime] = mapped_column(default=utcnow)
    expires_at: Mapped[datetime] = mapped_column()  # the absolute end

    user: Mapped[User] = relationship()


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


# --- live operations: observations, the operations log, overrides, alarms --------------


class Quantity(StrEnum):
    """What an observation measures; stored in SI units (the value and unit sent are kept
    beside)."""

    DEPTH = "depth"  # m, a tank's water depth above its invert
    VOLUME = "volume"  # m3, a tank's stored volume
    FLOW = "flow"  # m3/s, the flow in a link
    RAIN = "rain"  # mm/h, a rain gauge's intensity


class StepSource(StrEnum):
    """Where the settings in force of one control step came from."""

    PLAN = "plan"  # the operations loop's plan of this step
    FALLBACK = "fallback"  # the network's safe rule (no valid plan: expired, failed, no input)
    OVERRIDE = "override"  # at least one outlet held by an operator's override


class AlarmState(StrEnum):
    RAISED = "raised"
    ACKNOWLEDGED = "acknowledged"
    CLEARED = "cleared"


class DeliveryStatus(StrEnum):
    PENDING = "pending"
    SENT = "sent"
    FAILED = "failed"  # gave up after the target's attempts


class Observation(Base):
    """One measured value of one sensor at one time; unique by (network, sensor, quantity,
    time): a re-sent value changes nothing, a different value for the same key is a new
    revision (``revised`` counts them) and the value in force here. Every value it ever had is
    a row of :class:`ObservationRevision`, the newest being the one in force."""

    __tablename__ = "observations"
    __table_args__ = (
        Index("ux_observations_key", "network", "sensor", "quantity", "time", unique=True),
        Index("ix_observations_time", "network", "time"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    network: Mapped[str] = mapped_column(String(255))
    sensor: Mapped[str] = mapped_column(String(255))  # a tank, link or rain gauge of the network
    quantity: Mapped[str] = mapped_column(String(16))  # Quantity
    time: Mapped[datetime]  # when it was measured (UTC)
    value: Mapped[float]  # SI: m, m3, m3/s, mm/h
    unit: Mapped[str] = mapped_column(String(16), default="")  # the SI unit of ``value``
    # the value and unit as sent (e.g. 55 cm for a depth of 0.55 m); None: not known (a row
    # stored without them; before revision 0007 only the unit sent was kept)
    sent_value: Mapped[float | None]
    sent_unit: Mapped[str] = mapped_column(String(16), default="", server_default="")
    arrived_at: Mapped[datetime] = mapped_column(default=utcnow)  # when the service got it
    # the batch's own label (free text from its sender), else who sent it
    source: Mapped[str] = mapped_column(String(255), default="")
    # who sent it: the token's or the ingest source's name, never from the batch; "" before 0006
    sent_by: Mapped[str] = mapped_column(String(255), default="", server_default="")
    revised: Mapped[int] = mapped_column(default=0)


class ObservationRevision(Base):
    """One value an observation was sent with, kept for good: ``revision`` 0 is the first
    value, each different value sent later for the same key the next; the highest is the one
    in force (and the observation's own value). A control step records the ids of those it
    planned from (``OperationStep.planned_from``)."""

    __tablename__ = "observation_revisions"
    __table_args__ = (Index("ux_observation_revisions", "observation_id", "revision", unique=True),)

    id: Mapped[int] = mapped_column(primary_key=True)
    observation_id: Mapped[int] = mapped_column(ForeignKey("observations.id", ondelete="CASCADE"))
    revision: Mapped[int]
    value: Mapped[float]  # SI
    unit: Mapped[str] = mapped_column(String(16), default="")  # the SI unit
    sent_value: Mapped[float | None]
    sent_unit: Mapped[str] = mapped_column(String(16), default="")
    arrived_at: Mapped[datetime] = mapped_column(default=utcnow)  # when the service got it
    source: Mapped[str] = mapped_column(String(255), default="")  # the batch's label
    # who sent it (the token's or the ingest source's name, never from the batch)
    sent_by: Mapped[str] = mapped_column(String(255), default="", server_default="")


class OperationStep(Base):
    """One control step of the operations loop: the settings in force from ``time`` until
    ``valid_until``, where they came from and the inputs behind them."""

    __tablename__ = "operation_steps"
    __table_args__ = (Index("ux_operation_steps_time", "network", "time", unique=True),)

    id: Mapped[int] = mapped_column(primary_key=True)
    network: Mapped[str] = mapped_column(String(255))
    time: Mapped[datetime]  # the control step's start (the service clock's time)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)  # wall time it was made
    valid_until: Mapped[datetime]
    source: Mapped[str] = mapped_column(String(16))  # StepSource
    settings: Mapped[dict[str, Any]] = mapped_column(default=dict)  # outlet -> setting in [0, 1]
    plan_id: Mapped[int | None] = mapped_column(ForeignKey("runs.id"))  # the plan (runs row)
    forecast_id: Mapped[int | None] = mapped_column(ForeignKey("forecasts.id"))
    # per tank: {"volume": m3, "source": "observed" | "estimated", "time": iso, "age_s": s}
    state: Mapped[dict[str, Any]] = mapped_column(default=dict)
    inputs: Mapped[dict[str, Any]] = mapped_column(default=dict)  # ages, controller, gamma, ...
    warnings: Mapped[list[Any]] = mapped_column(default=list)
    # what the step planned from, enough to plan it again (backend.operations.replay): the
    # observation revisions, the forecast and its rows, the overrides, the estimates and the
    # controller's carried state; None: a step made before revision 0008
    planned_from: Mapped[dict[str, Any] | None] = mapped_column(JSON)


class AppliedSetting(Base):
    """What was actually applied at an outlet, as reported by the operator or the plant."""

    __tablename__ = "applied_settings"
    __table_args__ = (Index("ix_applied_time", "network", "time"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    network: Mapped[str] = mapped_column(String(255))
    time: Mapped[datetime]
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    settings: Mapped[dict[str, Any]] = mapped_column(default=dict)  # outlet -> setting
    by: Mapped[str] = mapped_column(String(255), default="")  # the token's name
    note: Mapped[str] = mapped_column(Text, default="")
    # what went wrong at the actuators, as the sender reported it: [{"outlet", "kind"
    # (write_failed | feedback_off | no_feedback), "setpoint", "feedback", "difference",
    # "tolerance", "detail"}]; [] before revision 0010
    problems: Mapped[list[Any]] = mapped_column(default=list, server_default=text("'[]'"))


class Override(Base):
    """An operator holds one outlet at a setting from ``start`` to ``until`` (or until
    cancelled); the plans made meanwhile keep that outlet fixed."""

    __tablename__ = "overrides"
    __table_args__ = (Index("ix_overrides_until", "network", "until"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    network: Mapped[str] = mapped_column(String(255))
    outlet: Mapped[str] = mapped_column(String(255))
    setting: Mapped[float]
    start: Mapped[datetime]
    until: Mapped[datetime]
    reason: Mapped[str] = mapped_column(Text)
    by: Mapped[str] = mapped_column(String(255), default="")
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    cancelled_at: Mapped[datetime | None]
    cancelled_by: Mapped[str | None] = mapped_column(String(255))


class Alarm(Base):
    """One alarm condition's life: raised, acknowledged, cleared. At most one alarm per
    (network, key) is not cleared (the de-duplication)."""

    __tablename__ = "alarms"
    __table_args__ = (Index("ix_alarms_key", "network", "key", "state"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    network: Mapped[str] = mapped_column(String(255))
    key: Mapped[str] = mapped_column(String(255))  # the condition, e.g. "cso_expected:T1"
    rule: Mapped[str] = mapped_column(String(64))
    severity: Mapped[str] = mapped_column(String(16))  # warning | critical
    state: Mapped[str] = mapped_column(String(16), default=AlarmState.RAISED)  # AlarmState
    message: Mapped[str] = mapped_column(Text)
    detail: Mapped[dict[str, Any]] = mapped_column(default=dict)
    raised_at: Mapped[datetime]  # service clock
    updated_at: Mapped[datetime]  # service clock: the condition last seen
    acknowledged_at: Mapped[datetime | None]
    acknowledged_by: Mapped[str | None] = mapped_column(String(255))
    cleared_at: Mapped[datetime | None]
    step_id: Mapped[int | None] = mapped_column(ForeignKey("operation_steps.id"))  # the cause


class Delivery(Base):
    """One message to one target (the outbox): an alarm's change or the settings in force,
    sent at least once and recorded once (unique by target and event)."""

    __tablename__ = "deliveries"
    __table_args__ = (
        Index("ux_deliveries_event", "target", "event", unique=True),
        Index("ix_deliveries_due", "status", "next_attempt_at"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    target: Mapped[str] = mapped_column(String(255))  # a configured target's name
    channel: Mapped[str] = mapped_column(String(16))  # webhook | email | mqtt
    event: Mapped[str] = mapped_column(String(255))  # e.g. "alarm:12:raised", "step:345"
    payload: Mapped[dict[str, Any]] = mapped_column(default=dict)
    status: Mapped[str] = mapped_column(String(16), default=DeliveryStatus.PENDING)
    attempts: Mapped[int] = mapped_column(default=0)
    next_attempt_at: Mapped[datetime] = mapped_column(default=utcnow)  # wall time
    last_error: Mapped[str | None] = mapped_column(Text)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    sent_at: Mapped[datetime | None]


class Lease(Base):
    """A named lease held by one service instance until ``expires_at`` (wall time), renewed by
    its holder and taken over by another once expired: ``instance:<id>`` (the instance is alive:
    its running jobs are its own) and ``leader`` (the one instance running the operations loop
    and the scheduled ingestion)."""

    __tablename__ = "leases"

    name: Mapped[str] = mapped_column(String(255), primary_key=True)
    holder: Mapped[str] = mapped_column(String(255))
    expires_at: Mapped[datetime]
    renewed_at: Mapped[datetime] = mapped_column(default=utcnow)
