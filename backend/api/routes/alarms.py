"""Alarms (list, read, acknowledge) and the outbox's deliveries."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Body, Query, Request
from pydantic import BaseModel, ConfigDict, Field

from backend.alarms.engine import acknowledge, publish, worst_first
from backend.alarms.rules import RULES
from backend.api.deps import (
    IdPath,
    Limit,
    NetworkQuery,
    Offset,
    Operator,
    Reader,
    SessionDep,
    SettingsDep,
)
from backend.api.schemas import Page, Utc
from backend.operations.clock import ClockNotSet
from backend.services.errors import Conflict, NotFound
from storage.models import AlarmState, utcnow
from storage.repository import alarms as alarm_repo
from storage.repository.common import page

router = APIRouter(tags=["alarms"])
AlarmStateName = Literal["raised", "acknowledged", "cleared"]  # storage.models.AlarmState
DeliveryStatusName = Literal["pending", "sent", "failed"]  # storage.models.DeliveryStatus
RuleName = Literal[RULES]  # type: ignore[valid-type]


class AlarmOut(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    id: int
    network: str
    key: str = Field(description='the condition, e.g. "cso_expected:T1"; one open alarm each')
    rule: str
    severity: Literal["warning", "critical"]
    state: AlarmStateName
    message: str
    detail: dict[str, Any]
    raised_at: Utc
    updated_at: Utc = Field(description="the condition last seen (service clock)")
    acknowledged_at: Utc | None
    acknowledged_by: str | None
    cleared_at: Utc | None
    step_id: int | None


class AcknowledgeIn(BaseModel):
    model_config = ConfigDict(extra="forbid")

    note: str = Field("", max_length=2000)


class DeliveryOut(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    id: int
    target: str
    channel: str
    event: str
    status: DeliveryStatusName
    attempts: int
    next_attempt_at: Utc
    last_error: str | None
    created_at: Utc
    sent_at: Utc | None
    payload: dict[str, Any]


class TargetOut(BaseModel):
    name: str
    kind: str
    events: list[str]
    pending: int
    sent: int
    failed: int


def service_now(request: Request) -> datetime:
    """The service clock: the operations clock when there is one (replay), else wall time."""
    return service_now_of(request.app)


def service_now_of(app: Any) -> datetime:
    """:func:`service_now` of an app (the dispatcher's clock)."""
    clock = getattr(app.state, "clock", None)
    if clock is None:
        return utcnow()
    now = clock.now
    value = now() if callable(now) else now
    return value if isinstance(value, datetime) else utcnow()  # a replay clock not yet set


@router.get("/alarms", response_model=Page[AlarmOut])
def list_alarms(
    session: SessionDep,
    _: Reader,
    state: AlarmStateName | None = None,
    network: NetworkQuery = None,
    rule: RuleName | None = None,
    limit: Limit = 50,
    offset: Offset = 0,
) -> Page[AlarmOut]:
    """Alarms: the active ones (raised or acknowledged) first, worst first (critical before
    warning), then by onset (a CSO's, an expected overflow's; else when raised); then the
    cleared ones, newest first."""
    active = [s for s in alarm_repo.OPEN if state in (None, s)]
    rows = worst_first(alarm_repo.alarms_in(session, active, network=network, rule=rule))
    n_active = len(rows)
    items = rows[offset : offset + limit]
    total = n_active
    if state in (None, AlarmState.CLEARED):
        stmt = alarm_repo.alarms_query(state=AlarmState.CLEARED.value, network=network, rule=rule)
        cleared, n_cleared = page(session, stmt, limit - len(items), max(0, offset - n_active))
        items += cleared
        total += n_cleared
    return Page[AlarmOut](
        items=[AlarmOut.model_validate(r) for r in items], total=total, limit=limit, offset=offset
    )


@router.get("/alarms/{alarm_id}", response_model=AlarmOut)
def read_alarm(alarm_id: IdPath, session: SessionDep, _: Reader) -> AlarmOut:
    row = alarm_repo.get_alarm(session, alarm_id)
    if row is None:
        raise NotFound(f"no alarm {alarm_id}")
    return AlarmOut.model_validate(row)


@router.post(
    "/alarms/{alarm_id}/acknowledge",
    response_model=AlarmOut,
    responses={409: {"description": "the alarm has cleared, or the replay clock is not set"}},
)
def acknowledge_alarm(
    alarm_id: IdPath,
    request: Request,
    session: SessionDep,
    settings: SettingsDep,
    who: Operator,
    body: Annotated[AcknowledgeIn | None, Body()] = None,
) -> AlarmOut:
    """An operator has seen the alarm (raised -> acknowledged; again: unchanged). The change
    is delivered to the alarm targets. With a replay clock, only once it is set (the
    acknowledgement is stamped with the service clock)."""
    try:
        now = service_now(request)
    except ClockNotSet:
        raise Conflict(
            "the replay clock is not set yet: an acknowledgement is stamped with the service "
            "clock; set it first (PUT /api/v1/clock)"
        ) from None
    note = body.note if body is not None else ""
    alarm, change = acknowledge(session, alarm_id, who.by, now, note)
    if change is not None:
        publish(session, settings.targets, [change], now)
    session.commit()
    return AlarmOut.model_validate(alarm)


@router.get("/deliveries", response_model=Page[DeliveryOut])
def list_deliveries(
    session: SessionDep,
    _: Reader,
    target: Annotated[str | None, Query(max_length=255)] = None,
    status: DeliveryStatusName | None = None,
    event: Annotated[
        str | None, Query(max_length=255, description="a prefix: alarm:, step:")
    ] = None,
    limit: Limit = 50,
    offset: Offset = 0,
) -> Page[DeliveryOut]:
    """The outbox, newest first: each message to each target, its attempts and status."""
    stmt = alarm_repo.deliveries_query(target=target, status=status, event=event)
    rows, total = page(session, stmt, limit, offset)
    items = [DeliveryOut.model_validate(r) for r in rows]
    return Page[DeliveryOut](items=items, total=total, limit=limit, offset=offset)


@router.get("/deliveries/targets", response_model=list[TargetOut])
def delivery_targets(session: SessionDep, settings: SettingsDep, _: Reader) -> list[TargetOut]:
    """Each configured target and how many of its messages are pending, sent and failed."""
    counts = alarm_repo.delivery_counts(session, [t.name for t in settings.targets])
    return [
        TargetOut(name=t.name, kind=t.kind, events=list(t.events), **counts[t.name])
        for t in settings.targets
    ]
