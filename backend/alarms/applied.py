"""An applied record (``POST /operations/applied``: what a gateway's actuators report) stored,
and judged against the settings in force at its time: an outlet further than
``[alarms] applied_tolerance`` from them raises "applied_off:OUTLET", a later record of that
outlet within the tolerance clears it; a problem the record reports for an outlet (a failed
write, a feedback away from its setpoint, none) raises "actuator_fault:OUTLET", a later record
that names the outlet without one clears it; the outlets a record does not name keep their
alarms."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from datetime import datetime
from typing import Any

from sqlalchemy.orm import Session

from backend.alarms.engine import publish, reconcile
from backend.alarms.rules import APPLIED_RULES, Condition, Severity, actuator_fault, applied_off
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
    problems: Sequence[Mapping[str, Any]] = (),
) -> AppliedSetting:
    """Store the record (:func:`backend.operations.service.add_applied`) and reconcile its
    outlets' "applied_off" and "actuator_fault" alarms; the caller commits."""
    row = ops_service.add_applied(
        session,
        network,
        time=time,
        settings=applied,
        note=note,
        by=by,
        bounds=bounds,
        problems=problems,
    )
    if not settings.alarms.enabled:
        return row
    rules = settings.alarms.resolved(settings.operations)
    in_force = ops_service.in_force_at(session, network, time)
    stored = list(row.problems or [])
    found = applied_off(network.name, time, dict(row.settings), in_force, by, rules)
    found += actuator_fault(network.name, time, stored, by)
    # the outlets each rule judged: applied_off those with a setting, actuator_fault those
    # with a setting or a problem
    named = {"applied_off": set(row.settings)}
    named["actuator_fault"] = named["applied_off"] | {str(p["outlet"]) for p in stored}
    carried = [  # the open alarms of outlets this record says nothing about
        Condition(a.key, a.rule, _severity(a.severity), a.message, dict(a.detail or {}))
        for a in alarm_repo.open_alarms(session, network.name).values()
        if a.rule in APPLIED_RULES and (a.detail or {}).get("outlet") not in named[a.rule]
    ]
    at = now if now is not None else time
    changes = reconcile(session, network.name, at, found + carried, APPLIED_RULES, None, rules)
    publish(session, list(settings.targets), changes, at)
    return row


def _severity(text: str) -> Severity:
    return "critical" if text == "critical" else "warning"
