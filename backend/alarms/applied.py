"""An applied record (``POST /operations/applied``: what a gateway's actuators report) stored,
and judged against the settings in force at its time: an outlet further than
``[alarms] applied_tolerance`` from them raises "applied_off:OUTLET", a later record of that
outlet within the tolerance clears it; the outlets a record does not name keep their alarms."""

from __future__ import annotations

from datetime import datetime

from sqlalchemy.orm import Session

from backend.alarms.engine import publish, reconcile
from backend.alarms.rules import Condition, Severity, applied_off
from backend.config import Settings
from backend.operations import service as ops_service
from solver.formats import NO_BOUNDS, TimeBounds
from solver.network import Network
from storage.models import AppliedSetting
from storage.repository import alarms as alarm_repo


def record_applied(
    session: Session,
    settings: Settings,
    network: Network,
    now: datetime | None,
    *,
    time: datetime,
    applied: dict[str, float],
    note: str,
    by: str,
    bounds: TimeBounds = NO_BOUNDS,
) -> AppliedSetting:
    """Store the record (:func:`backend.operations.service.add_applied`) and reconcile its
    outlets' "applied_off" alarms; the caller commits."""
    row = ops_service.add_applied(
        session, network, time=time, settings=applied, note=note, by=by, bounds=bounds
    )
    if not settings.alarms.enabled:
        return row
    rules = settings.alarms.resolved(settings.operations)
    in_force = ops_service.in_force_at(session, network, time)
    found = applied_off(network.name, time, dict(row.settings), in_force, by, rules)
    carried = [  # the open alarms of outlets this record says nothing about
        Condition(a.key, a.rule, _severity(a.severity), a.message, dict(a.detail or {}))
        for a in alarm_repo.open_alarms(session, network.name).values()
        if a.rule == "applied_off" and (a.detail or {}).get("outlet") not in row.settings
    ]
    at = now if now is not None else time
    changes = reconcile(session, network.name, at, found + carried, {"applied_off"}, None, rules)
    publish(session, list(settings.targets), changes, at)
    return row


def _severity(text: str) -> Severity:
    return "critical" if text == "critical" else "warning"
