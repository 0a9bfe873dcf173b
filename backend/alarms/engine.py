"""Alarm states: raised, acknowledged, cleared; one alarm per (network, key) until it clears.

:func:`reconcile` turns the conditions of one evaluation into changes of the stored alarms,
:func:`acknowledge` is an operator's; :func:`publish` puts each change into the outbox of every
target subscribed to "alarms" (event ``alarm:{id}:{change}``, so exactly once per target).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from datetime import datetime
from typing import Any, Literal

from sqlalchemy.orm import Session

from backend.alarms.outbox import enqueue
from backend.alarms.rules import Condition
from backend.config.alarms import EmailTarget, WebhookTarget
from backend.services.errors import Conflict, NotFound
from storage.models import Alarm, AlarmState
from storage.repository import alarms as alarm_repo

ChangeName = Literal["raised", "acknowledged", "cleared"]
#: detail keys an operator set: kept when a condition's detail is refreshed
KEPT = ("acknowledged_note",)


@dataclass(frozen=True)
class Change:
    """One alarm's change of state."""

    alarm: Alarm
    change: ChangeName

    @property
    def event(self) -> str:
        return f"alarm:{self.alarm.id}:{self.change}"


def alarm_dict(alarm: Alarm) -> dict[str, Any]:
    """An alarm as JSON (the REST answer and the outbox's message)."""

    def iso(t: datetime | None) -> str | None:
        return t.isoformat() if t is not None else None

    return {
        "id": alarm.id,
        "network": alarm.network,
        "key": alarm.key,
        "rule": alarm.rule,
        "severity": alarm.severity,
        "state": alarm.state,
        "message": alarm.message,
        "detail": dict(alarm.detail or {}),
        "raised_at": iso(alarm.raised_at),
        "updated_at": iso(alarm.updated_at),
        "acknowledged_at": iso(alarm.acknowledged_at),
        "acknowledged_by": alarm.acknowledged_by,
        "cleared_at": iso(alarm.cleared_at),
        "step_id": alarm.step_id,
    }


def reconcile(
    session: Session,
    network: str,
    now: datetime,
    active: Sequence[Condition],
    rules_seen: Iterable[str],
    step_id: int | None,
) -> list[Change]:
    """Bring the stored alarms of ``network`` in line with the conditions ``active`` now:
    a new condition raises an alarm, one seen again refreshes its alarm (no change), an open
    alarm of a rule in ``rules_seen`` whose condition is gone is cleared. The caller commits."""
    seen = set(rules_seen)
    current = alarm_repo.open_alarms(session, network)
    changes: list[Change] = []
    keys = set()
    for cond in active:
        if cond.key in keys:  # one condition per key and evaluation
            continue
        keys.add(cond.key)
        alarm = current.get(cond.key)
        if alarm is None:
            alarm = Alarm(
                network=network,
                key=cond.key,
                rule=cond.rule,
                severity=cond.severity,
                state=AlarmState.RAISED.value,
                message=cond.message,
                detail=dict(cond.detail),
                raised_at=now,
                updated_at=now,
                step_id=step_id,
            )
            session.add(alarm)
            session.flush()
            changes.append(Change(alarm, "raised"))
        else:
            kept = {k: v for k, v in (alarm.detail or {}).items() if k in KEPT}
            alarm.severity = cond.severity
            alarm.message = cond.message
            alarm.detail = dict(cond.detail) | kept
            alarm.updated_at = now
    for key, alarm in current.items():
        if key not in keys and alarm.rule in seen:
            alarm.state = AlarmState.CLEARED.value
            alarm.cleared_at = now
            alarm.updated_at = now
            changes.append(Change(alarm, "cleared"))
    session.flush()
    return changes


def acknowledge(
    session: Session, alarm_id: int, by: str, now: datetime, note: str = ""
) -> tuple[Alarm, Change | None]:
    """An operator has seen the alarm: raised -> acknowledged (the change); acknowledged
    again: no change. A cleared alarm cannot be acknowledged (409)."""
    alarm = alarm_repo.get_alarm(session, alarm_id)
    if alarm is None:
        raise NotFound(f"no alarm {alarm_id}")
    if alarm.state == AlarmState.CLEARED:
        raise Conflict(
            f"alarm {alarm_id} cleared at {alarm.cleared_at:%Y-%m-%d %H:%M:%S}; "
            "there is nothing to acknowledge"
        )
    if alarm.state == AlarmState.ACKNOWLEDGED:
        return alarm, None
    alarm.state = AlarmState.ACKNOWLEDGED.value
    alarm.acknowledged_at = now
    alarm.acknowledged_by = by
    if note:
        alarm.detail = dict(alarm.detail or {}) | {"acknowledged_note": note}
    session.flush()
    return alarm, Change(alarm, "acknowledged")


def publish(
    session: Session,
    targets: Sequence[WebhookTarget | EmailTarget],
    changes: Iterable[Change],
    now: datetime | None = None,
) -> int:
    """Each change into the outbox of every target subscribed to "alarms"; how many
    deliveries were queued."""
    n = 0
    for ch in changes:
        payload = {
            "type": f"alarm.{ch.change}",
            "change": ch.change,
            "time": (now or ch.alarm.updated_at).isoformat(),
            "alarm": alarm_dict(ch.alarm),
        }
        n += len(enqueue(session, targets, ch.event, "alarms", payload))
    return n
