"""Live operations: the control steps of the operations loop, applied settings, overrides, and
the forecast a step plans with."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Any

from sqlalchemy import Select, func, select
from sqlalchemy.orm import Session

from storage.models import (
    AppliedSetting,
    Forecast,
    ForecastKind,
    Observation,
    OperationStep,
    Override,
)

#: how many forecasts issued before a step are looked at for one that still covers it
COVERING_CANDIDATES = 50


# --- steps ------------------------------------------------------------------------------------


def add_step(session: Session, **fields: Any) -> OperationStep:
    step = OperationStep(**fields)
    session.add(step)
    session.flush()
    return step


def step_at(session: Session, network: str, time: datetime) -> OperationStep | None:
    return session.scalar(
        select(OperationStep).where(OperationStep.network == network, OperationStep.time == time)
    )


def last_step(
    session: Session, network: str, before: datetime | None = None
) -> OperationStep | None:
    """The newest step of ``network`` by its time (strictly before ``before``, if given)."""
    stmt = select(OperationStep).where(OperationStep.network == network)
    if before is not None:
        stmt = stmt.where(OperationStep.time < before)
    return session.scalar(stmt.order_by(OperationStep.time.desc()).limit(1))


def steps_query(network: str) -> Select[Any]:
    """The steps of ``network``, newest first, for :func:`storage.repository.page`."""
    return (
        select(OperationStep)
        .where(OperationStep.network == network)
        .order_by(OperationStep.time.desc())
    )


# --- applied settings and overrides -------------------------------------------------------------


def add_applied(session: Session, **fields: Any) -> AppliedSetting:
    row = AppliedSetting(**fields)
    session.add(row)
    session.flush()
    return row


def applied_query(network: str) -> Select[Any]:
    return (
        select(AppliedSetting)
        .where(AppliedSetting.network == network)
        .order_by(AppliedSetting.time.desc(), AppliedSetting.id.desc())
    )


def add_override(session: Session, **fields: Any) -> Override:
    row = Override(**fields)
    session.add(row)
    session.flush()
    return row


def get_override(session: Session, override_id: int) -> Override | None:
    return session.get(Override, override_id)


def active_overrides(session: Session, network: str, at: datetime) -> list[Override]:
    """The overrides of ``network`` in force at ``at`` (started, not ended, not cancelled),
    oldest first (a later one on the same outlet wins)."""
    stmt = (
        select(Override)
        .where(
            Override.network == network,
            Override.start <= at,
            Override.until > at,
            Override.cancelled_at.is_(None),
        )
        .order_by(Override.start, Override.id)
    )
    return list(session.scalars(stmt))


def overrides_query(network: str) -> Select[Any]:
    return (
        select(Override)
        .where(Override.network == network)
        .order_by(Override.start.desc(), Override.id.desc())
    )


# --- the forecast of a step -------------------------------------------------------------------


def newest_covering(session: Session, network: str, at: datetime) -> Forecast | None:
    """The newest inflow forecast of ``network`` by issue (reference) time that was issued at or
    before ``at`` and whose rows still cover ``at`` (of two issued at the same time, the one
    stored last). A forecast issued after ``at`` is never returned."""
    stmt = (
        select(Forecast)
        .where(
            Forecast.network == network,
            Forecast.kind == ForecastKind.INFLOW,
            Forecast.reference_time.is_not(None),
            Forecast.reference_time <= at,
        )
        .order_by(Forecast.reference_time.desc(), Forecast.id.desc())
        .limit(COVERING_CANDIDATES)
    )
    for fc in session.scalars(stmt):
        ref = fc.reference_time
        assert ref is not None
        if (at - ref).total_seconds() < fc.steps * fc.dt:
            return fc
    return None


def last_contacts(session: Session, network: str, names: list[str]) -> dict[str, datetime | None]:
    """Each token name's newest contact (wall time): the newest arrival of an observation it
    sent (``sent_by``, never a batch's own label) or of an applied setting it posted (``by``,
    ``token:NAME``) for ``network``; None: never."""
    out: dict[str, datetime | None] = {}
    for name in names:
        times = [
            session.scalar(
                select(func.max(Observation.arrived_at)).where(
                    Observation.network == network, Observation.sent_by == name
                )
            ),
            session.scalar(
                select(func.max(AppliedSetting.created_at)).where(
                    AppliedSetting.network == network,
                    AppliedSetting.by.in_((name, f"token:{name}")),
                )
            ),
        ]
        found = [t if t.tzinfo is not None else t.replace(tzinfo=UTC) for t in times if t]
        out[name] = max(found) if found else None
    return out
