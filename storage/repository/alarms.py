"""Alarms and the outbox (deliveries): the queries of :mod:`backend.alarms`.

A delivery is claimed by one compare-and-set UPDATE (``status = 'pending'`` and the attempts
the claimer read): two dispatchers on one database never both claim one attempt. A claim
moves ``next_attempt_at`` a lease ahead, so a dispatcher that dies while sending leaves the
row due again after the lease (delivered at least once; the receiver de-duplicates by id).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from datetime import UTC, datetime, timedelta
from typing import Any

from sqlalchemy import Select, func, select, update
from sqlalchemy.orm import Session

from storage.models import Alarm, AlarmState, Delivery, DeliveryStatus, OperationStep

OPEN = (AlarmState.RAISED.value, AlarmState.ACKNOWLEDGED.value)


def open_alarms(session: Session, network: str) -> dict[str, Alarm]:
    """The alarms of ``network`` not cleared, by key (at most one per key)."""
    rows = session.scalars(
        select(Alarm).where(Alarm.network == network, Alarm.state.in_(OPEN)).order_by(Alarm.id)
    )
    return {row.key: row for row in rows}


def history(alarm: Alarm) -> list[dict[str, Any]]:
    """The alarm's changes (``detail["history"]``, kept by :mod:`backend.alarms.engine`),
    oldest first: raised, acknowledged (by, note), escalated, updated, cleared, each with its
    time ``at`` (service clock, ISO); empty for an alarm stored before they were kept."""
    value = (alarm.detail or {}).get("history")
    return list(value) if isinstance(value, list) else []


def get_alarm(session: Session, alarm_id: int) -> Alarm | None:
    return session.get(Alarm, alarm_id)


def alarms_query(
    *,
    state: str | None = None,
    network: str | None = None,
    rule: str | None = None,
    states: Sequence[str] | None = None,
) -> Select[Any]:
    """Alarms (of ``state``, or of any of ``states``), newest first, for
    :func:`storage.repository.common.page`."""
    stmt = select(Alarm)
    if state is not None:
        stmt = stmt.where(Alarm.state == state)
    if states is not None:
        stmt = stmt.where(Alarm.state.in_(list(states)))
    if network is not None:
        stmt = stmt.where(Alarm.network == network)
    if rule is not None:
        stmt = stmt.where(Alarm.rule == rule)
    return stmt.order_by(Alarm.raised_at.desc(), Alarm.id.desc())


def alarms_in(
    session: Session,
    states: Sequence[str],
    *,
    network: str | None = None,
    rule: str | None = None,
) -> list[Alarm]:
    """Every alarm of one of ``states`` (unpaged: for the open ones, at most one per key)."""
    return list(session.scalars(alarms_query(network=network, rule=rule, states=states)))


def newest_step_time(session: Session, network: str) -> datetime | None:
    """The start of the newest control step of ``network`` (None: none yet)."""
    value: datetime | None = session.scalar(
        select(func.max(OperationStep.time)).where(OperationStep.network == network)
    )
    if value is not None and value.tzinfo is None:  # should func.max lose the column's type
        value = value.replace(tzinfo=UTC)
    return value


# --- the outbox -----------------------------------------------------------------------------


def add_delivery(
    session: Session,
    *,
    target: str,
    channel: str,
    event: str,
    payload: dict[str, Any],
    now: datetime,
) -> Delivery | None:
    """A new pending delivery of ``event`` to ``target``; None when it is already queued (the
    same event is delivered to a target once)."""
    exists = session.scalar(
        select(Delivery.id).where(Delivery.target == target, Delivery.event == event)
    )
    if exists is not None:
        return None
    row = Delivery(
        target=target,
        channel=channel,
        event=event,
        payload=payload,
        status=DeliveryStatus.PENDING.value,
        attempts=0,
        next_attempt_at=now,
        created_at=now,
    )
    session.add(row)
    session.flush()
    return row


def due_deliveries(session: Session, now: datetime, limit: int = 100) -> list[Delivery]:
    """Pending deliveries whose next attempt is due, oldest first."""
    return list(
        session.scalars(
            select(Delivery)
            .where(Delivery.status == DeliveryStatus.PENDING.value, Delivery.next_attempt_at <= now)
            .order_by(Delivery.next_attempt_at, Delivery.id)
            .limit(limit)
        )
    )


def claim(session: Session, delivery: Delivery, now: datetime, lease_s: float) -> bool:
    """Take one attempt of ``delivery`` (as read): True for exactly one claimer. Counts the
    attempt and moves its next attempt ``lease_s`` ahead."""
    result = session.execute(
        update(Delivery)
        .where(
            Delivery.id == delivery.id,
            Delivery.status == DeliveryStatus.PENDING.value,
            Delivery.attempts == delivery.attempts,
            Delivery.next_attempt_at <= now,
        )
        .values(attempts=delivery.attempts + 1, next_attempt_at=now + timedelta(seconds=lease_s))
        .execution_options(synchronize_session=False)
    )
    return int(getattr(result, "rowcount", 0) or 0) == 1


def finish(
    session: Session,
    delivery_id: int,
    attempt: int,
    *,
    now: datetime,
    error: str | None,
    retry_at: datetime | None,
) -> None:
    """Record the outcome of attempt ``attempt``: sent (``error`` None), retried at
    ``retry_at``, or failed (``retry_at`` None)."""
    if error is None:
        values: dict[str, Any] = {
            "status": DeliveryStatus.SENT.value,
            "sent_at": now,
            "last_error": None,
        }
    elif retry_at is not None:
        values = {"next_attempt_at": retry_at, "last_error": error}
    else:
        values = {"status": DeliveryStatus.FAILED.value, "last_error": error}
    session.execute(
        update(Delivery)
        .where(
            Delivery.id == delivery_id,
            Delivery.attempts == attempt,
            Delivery.status == DeliveryStatus.PENDING.value,
        )
        .values(**values)
        .execution_options(synchronize_session=False)
    )


def deliveries_query(
    *, target: str | None = None, status: str | None = None, event: str | None = None
) -> Select[Any]:
    """Deliveries, newest first."""
    stmt = select(Delivery)
    if target is not None:
        stmt = stmt.where(Delivery.target == target)
    if status is not None:
        stmt = stmt.where(Delivery.status == status)
    if event is not None:
        stmt = stmt.where(Delivery.event.startswith(event, autoescape=True))
    return stmt.order_by(Delivery.id.desc())


def delivery_counts(
    session: Session, targets: Iterable[str] | None = None
) -> dict[str, dict[str, int]]:
    """Per target: how many deliveries are pending, sent and failed."""
    stmt = select(Delivery.target, Delivery.status, func.count()).group_by(
        Delivery.target, Delivery.status
    )
    out: dict[str, dict[str, int]] = {
        t: {s.value: 0 for s in DeliveryStatus} for t in (targets or ())
    }
    for target, status, n in session.execute(stmt):
        out.setdefault(target, {s.value: 0 for s in DeliveryStatus})[status] = int(n)
    return out
