"""Alarm states: raised, acknowledged, cleared; one alarm per (network, key) until it clears.

:func:`reconcile` turns the conditions of one evaluation into changes of the stored alarms,
:func:`acknowledge` is an operator's; :func:`publish` puts each change into the outbox of every
target subscribed to "alarms" (event ``alarm:{id}:{change}``, the n-th of a kind
``alarm:{id}:{change}:{n}``, so exactly once per target).

An open alarm whose condition changed materially since its last message (its severity, or a
CSO's volume or onset: :func:`backend.alarms.rules.material`) is "escalated" (worse) or
"updated" (better): a delivered change that re-opens an acknowledged alarm (raised again, not
acknowledged). Every change is kept in the alarm's ``detail["history"]`` (when, who, the note,
the severity and the tracked values), so a re-opened alarm keeps its earlier acknowledgement.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from datetime import datetime
from typing import Any, Literal

from sqlalchemy.orm import Session

from backend.alarms.outbox import enqueue
from backend.alarms.rules import TRACKED, Condition, material, parse_time, severity_rank, tracked
from backend.config.alarms import AlarmSettings, EmailTarget, WebhookTarget
from backend.services.errors import Conflict, NotFound
from storage.models import Alarm, AlarmState
from storage.repository import alarms as alarm_repo
from storage.repository.alarms import history

ChangeName = Literal["raised", "acknowledged", "escalated", "updated", "cleared"]
#: detail keys the engine or an operator set: kept when a condition's detail is refreshed
KEPT = ("acknowledged_note", "history")
#: the history's entries that were messages about the condition (what a change is judged by)
TOLD = ("raised", "escalated", "updated")


@dataclass(frozen=True)
class Change:
    """One alarm's change: of state, or of its condition (escalated, updated: ``previous``
    is what the last message said, ``reasons`` what changed, ``reopened`` whether it undid an
    acknowledgement). ``n``: the how-manyth change of its kind in the alarm's life."""

    alarm: Alarm
    change: ChangeName
    n: int = 1
    previous: dict[str, Any] | None = None
    reasons: tuple[str, ...] = ()
    reopened: bool = False

    @property
    def event(self) -> str:
        tail = f":{self.n}" if self.n > 1 else ""
        return f"alarm:{self.alarm.id}:{self.change}{tail}"


def _iso(t: datetime) -> str:
    return t.isoformat()


def _record(alarm: Alarm, entry: dict[str, Any], drop: Iterable[str] = ()) -> int:
    """Append ``entry`` to the alarm's history (without the detail keys ``drop``); how many
    changes of its kind the alarm has had."""
    past = history(alarm) + [entry]
    gone = set(drop)
    detail = {k: v for k, v in (alarm.detail or {}).items() if k not in gone}
    alarm.detail = detail | {"history": past}
    return sum(1 for e in past if e.get("change") == entry["change"])


def last_told(alarm: Alarm) -> dict[str, Any]:
    """What the alarm's last message said about its condition (:func:`tracked`): from its
    history, else (an alarm older than its history) its stored severity and detail."""
    keys = ("severity", *TRACKED.get(alarm.rule, ()))
    for entry in reversed(history(alarm)):
        if entry.get("change") in TOLD:
            return {k: entry[k] for k in keys if k in entry}
    detail = alarm.detail or {}
    return {"severity": alarm.severity} | {k: detail[k] for k in keys[1:] if k in detail}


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


def onset_of(alarm: Alarm) -> datetime:
    """When the alarm's condition takes effect: a CSO's onset, the expected (or the
    quantile's) overflow of time_to_overflow; else when it was raised (it is in effect)."""
    return parse_time((alarm.detail or {}).get("onset")) or alarm.raised_at


def worst_first(alarms: Iterable[Alarm]) -> list[Alarm]:
    """Active alarms in the order a person should look at them: by severity, worst first
    (``rules.SEVERITIES``), then by onset (:func:`onset_of`), then by when raised."""
    return sorted(alarms, key=lambda a: (severity_rank(a.severity), onset_of(a), a.raised_at, a.id))


def reconcile(
    session: Session,
    network: str,
    now: datetime,
    active: Sequence[Condition],
    rules_seen: Iterable[str],
    step_id: int | None,
    rules: AlarmSettings | None = None,
) -> list[Change]:
    """Bring the stored alarms of ``network`` in line with the conditions ``active`` now:
    a new condition raises an alarm, one seen again refreshes its alarm (a change only when it
    differs materially from its last message, by ``rules``' thresholds: escalated or updated,
    and no longer acknowledged), an open alarm of a rule in ``rules_seen`` whose condition is
    gone is cleared. The caller commits."""
    thresholds = rules or AlarmSettings()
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
            entry = {"change": "raised", "at": _iso(now), "message": cond.message}
            _record(alarm, entry | tracked(cond))
            session.add(alarm)
            session.flush()
            changes.append(Change(alarm, "raised"))
        else:
            before = last_told(alarm)
            reasons, worse = material(before, cond, now, thresholds)
            kept = {k: v for k, v in (alarm.detail or {}).items() if k in KEPT}
            alarm.severity = cond.severity
            alarm.message = cond.message
            alarm.detail = dict(cond.detail) | kept
            alarm.updated_at = now
            if reasons:
                changes.append(_changed(alarm, cond, now, before, reasons, worse))
    for key, alarm in current.items():
        if key not in keys and alarm.rule in seen:
            alarm.state = AlarmState.CLEARED.value
            alarm.cleared_at = now
            alarm.updated_at = now
            _record(alarm, {"change": "cleared", "at": _iso(now)})
            changes.append(Change(alarm, "cleared"))
    session.flush()
    return changes


def _changed(
    alarm: Alarm,
    cond: Condition,
    now: datetime,
    before: dict[str, Any],
    reasons: list[str],
    worse: bool,
) -> Change:
    """An open alarm's condition changed materially: escalated or updated. An escalation
    raises it again if it was acknowledged (the acknowledgement stays in the history); an
    update (better news: a lower severity, less volume, a later onset) is delivered and keeps
    the acknowledgement, so that nobody on shift acknowledges good news."""
    name: ChangeName = "escalated" if worse else "updated"
    reopened = worse and alarm.state == AlarmState.ACKNOWLEDGED
    if reopened:
        alarm.state = AlarmState.RAISED.value
        alarm.acknowledged_at = None
        alarm.acknowledged_by = None
    entry = {
        "change": name,
        "at": _iso(now),
        "message": cond.message,
        "reasons": list(reasons),
        "reopened": reopened,
    } | tracked(cond)
    n = _record(alarm, entry, drop=("acknowledged_note",) if reopened else ())
    return Change(alarm, name, n, dict(before), tuple(reasons), reopened)


def acknowledge(
    session: Session, alarm_id: int, by: str, now: datetime, note: str = ""
) -> tuple[Alarm, Change | None]:
    """An operator has seen the alarm: raised -> acknowledged (the change); acknowledged
    again: no change. A cleared alarm cannot be acknowledged (409). An alarm re-opened by an
    escalation is acknowledged anew (its n-th acknowledgement)."""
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
    n = _record(alarm, {"change": "acknowledged", "at": _iso(now), "by": by, "note": note})
    if note:
        alarm.detail = dict(alarm.detail or {}) | {"acknowledged_note": note}
    session.flush()
    return alarm, Change(alarm, "acknowledged", n)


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
        payload: dict[str, Any] = {
            "type": f"alarm.{ch.change}",
            "change": ch.change,
            "time": (now or ch.alarm.updated_at).isoformat(),
            "alarm": alarm_dict(ch.alarm),
        }
        if ch.previous is not None:
            payload |= {
                "previous": ch.previous,
                "reasons": list(ch.reasons),
                "reopened": ch.reopened,
            }
        n += len(enqueue(session, targets, ch.event, "alarms", payload))
    return n
