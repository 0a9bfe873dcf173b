"""What the operations routes do: the settings in force (with expiry and the safe rule), the
history, overrides and applied settings. Plain functions over a Session that raise the
services' ``NotFound``, ``Conflict`` and ``Invalid``; the caller commits."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from datetime import UTC, datetime, timedelta
from typing import Any

from sqlalchemy.orm import Session

from backend.operations.overflow import time_to_overflow
from backend.operations.rules import held, safe_in_force, safe_settings
from backend.services.errors import Conflict, Invalid, NotFound
from solver.formats import NO_BOUNDS, TimeBounds
from solver.network import Network
from storage import repository as repo
from storage.models import AppliedSetting, OperationStep, Override, Run, StepSource
from storage.repository import operations as ops_repo

#: the longest override (a manual setting must come back to the plan eventually)
MAX_OVERRIDE_S = 7 * 24 * 3600.0


def _iso(t: datetime | None) -> str | None:
    return None if t is None else t.isoformat()


def current(session: Session, network: Network, now: datetime | None) -> dict[str, Any]:
    """The settings in force at ``now`` (service clock; None: a replay clock not set yet): the
    newest step's, or the safe rule when there is none or it has expired; overrides in force
    at ``now`` hold their outlets either way."""
    step = ops_repo.last_step(session, network.name)
    expired = step is None or now is None or now >= step.valid_until
    overrides = ops_repo.active_overrides(session, network.name, now) if now is not None else []
    fixed = held(overrides)
    warnings: list[str] = list(step.warnings) if step is not None else []
    if expired:
        settings = safe_settings(network) | fixed
        source = str(StepSource.FALLBACK)
        why = (
            "no control step yet"
            if step is None
            else "the service clock is not set"
            if now is None
            else f"the settings of the step at {step.time.isoformat()} expired at "
            f"{step.valid_until.isoformat()}"
        )
        warnings.append(safe_in_force(network, why))
    else:
        assert step is not None
        settings = {k: float(v) for k, v in step.settings.items()} | fixed
        source = (
            step.source
            if not fixed or step.source == StepSource.FALLBACK
            else str(StepSource.OVERRIDE)
        )
    return {
        "network": network.name,
        "time": _iso(step.time) if step is not None else None,
        "valid_until": _iso(step.valid_until) if step is not None else None,
        "source": source,
        "settings": settings,
        "expired": expired,
        "plan_id": step.plan_id if step is not None else None,
        "forecast_id": step.forecast_id if step is not None else None,
        "state": dict(step.state) if step is not None else {},
        "inputs": dict(step.inputs) if step is not None else {},
        "planned_from": planned_from_out(step),
        # which controller planned the step and why (the coarse tail, or none: a short forecast)
        "planned_with": (step.inputs or {}).get("planned_with") if step is not None else None,
        # [operations] uncertainty: "paper", or "learned" with what the error model held at the
        # step (per inflow: biases, spread, evidence, coverage by lead time; the last realized
        # inflows reconstructed from the levels)
        "uncertainty": (step.inputs or {}).get("uncertainty", "paper") if step else None,
        "learning": (step.inputs or {}).get("learning") if step is not None else None,
        "warnings": warnings,
        "step_id": step.id if step is not None else None,
        "now": _iso(now),
        "overrides": [override_out(o, now) for o in overrides],
        "time_to_overflow": step_overflow(session, step),
        # the network's safe rule: what a fallback applies, by its name (rule, label, title),
        # its settings and the flow it passes through each limit with every tank full
        "safe_rule": network.safe_rule.to_dict(),
    }


def step_overflow(
    session: Session, step: OperationStep | None
) -> dict[str, dict[str, float | None]]:
    """Seconds from the step's time until its plan's expected volume and gamma-quantile reach
    each tank's top (the alarm rule's definition; {} without a plan or for a fallback)."""
    if step is None or step.plan_id is None:
        return {}
    run = session.get(Run, step.plan_id)
    plan = run.result if run is not None else None
    if not plan or plan.get("fallback") or "time" not in plan:
        return {}
    start = datetime.fromisoformat(str(plan["time"]).replace("Z", "+00:00"))
    return time_to_overflow(plan, _utc(start), _utc(step.time))


def _utc(t: datetime) -> datetime:
    return t if t.tzinfo is not None else t.replace(tzinfo=UTC)


def planned_from_out(step: OperationStep | None) -> dict[str, Any] | None:
    """What the step planned from (the observation revisions, the forecast and its rows, the
    overrides, the estimates, the controller) without the controller's carried state (it is
    in the database for a replay); None: no step, or one made before storage revision 0007."""
    if step is None or not step.planned_from:
        return None
    out = dict(step.planned_from)
    out["controller"] = {
        k: v for k, v in dict(out.get("controller") or {}).items() if k != "carried"
    }
    return out


def step_out(step: OperationStep, missed_before: int | None = None) -> dict[str, Any]:
    return {
        "id": step.id,
        "network": step.network,
        "time": _iso(step.time),
        "valid_until": _iso(step.valid_until),
        "created_at": _iso(step.created_at),
        "source": step.source,
        "settings": dict(step.settings),
        "plan_id": step.plan_id,
        "forecast_id": step.forecast_id,
        "state": dict(step.state),
        "inputs": dict(step.inputs),
        "planned_from": planned_from_out(step),
        "warnings": list(step.warnings),
        # control steps with no row between this one and the one before it (None: the oldest)
        "missed_before": missed_before,
    }


def override_out(o: Override, now: datetime | None) -> dict[str, Any]:
    active = now is not None and o.cancelled_at is None and o.start <= now < o.until
    return {
        "id": o.id,
        "network": o.network,
        "outlet": o.outlet,
        "setting": o.setting,
        "start": _iso(o.start),
        "until": _iso(o.until),
        "reason": o.reason,
        "by": o.by,
        "created_at": _iso(o.created_at),
        "cancelled_at": _iso(o.cancelled_at),
        "cancelled_by": o.cancelled_by,
        "active": active,
    }


def applied_out(a: AppliedSetting) -> dict[str, Any]:
    return {
        "id": a.id,
        "network": a.network,
        "time": _iso(a.time),
        "settings": dict(a.settings),
        "by": a.by,
        "note": a.note,
        "problems": list(a.problems or []),
        "created_at": _iso(a.created_at),
    }


def history(
    session: Session, network: Network, now: datetime | None, limit: int, offset: int
) -> dict[str, Any]:
    """Steps (with the steps missed before each), applied settings and overrides, newest first;
    each list is one page of ``limit`` from ``offset`` with its total."""
    rows, total = repo.page(session, ops_repo.steps_query(network.name), limit + 1, offset)
    dt = network.dt
    steps, gaps = [], []
    for i, step in enumerate(rows[:limit]):
        older = rows[i + 1] if i + 1 < len(rows) else None
        missed = None
        if older is not None:
            missed = max(0, round((step.time - older.time).total_seconds() / dt) - 1)
            if missed:
                gaps.append(
                    {
                        "from": _iso(older.time + timedelta(seconds=dt)),
                        "to": _iso(step.time),
                        "missed_steps": missed,
                    }
                )
        steps.append(step_out(step, missed))
    applied, n_applied = repo.page(session, ops_repo.applied_query(network.name), limit, offset)
    overrides, n_over = repo.page(session, ops_repo.overrides_query(network.name), limit, offset)
    return {
        "network": network.name,
        "limit": limit,
        "offset": offset,
        "steps": {"items": steps, "total": total},
        "gaps": gaps,
        "applied": {"items": [applied_out(a) for a in applied], "total": n_applied},
        "overrides": {"items": [override_out(o, now) for o in overrides], "total": n_over},
    }


def _controlled(network: Network, outlet: str, field: str) -> None:
    known = [t.orifice.name for t in network.controlled]
    if outlet not in known:
        raise Invalid(field, f"unknown controlled outlet {outlet!r}; known: {known}")


def _setting(value: float, field: str) -> float:
    if not 0.0 <= float(value) <= 1.0:
        raise Invalid(field, f"a setting must be in [0, 1], got {value}")
    return float(value)


def add_override(
    session: Session,
    network: Network,
    now: datetime | None,
    *,
    outlet: str,
    setting: float,
    duration_s: float,
    reason: str,
    by: str,
) -> Override:
    """An override from ``now`` (service clock) for ``duration_s``."""
    if now is None:
        raise Conflict("the service clock is not set yet (PUT /api/v1/clock)")
    _controlled(network, outlet, "outlet")
    value = _setting(setting, "setting")
    if not 0 < duration_s <= MAX_OVERRIDE_S:
        raise Invalid("duration_s", f"must be > 0 and at most {MAX_OVERRIDE_S:g} s")
    if not reason.strip():
        raise Invalid("reason", "give the reason for the override")
    return ops_repo.add_override(
        session,
        network=network.name,
        outlet=outlet,
        setting=value,
        start=now,
        until=now + timedelta(seconds=duration_s),
        reason=reason.strip(),
        by=by,
    )


def cancel_override(session: Session, override_id: int, now: datetime | None, by: str) -> Override:
    o = ops_repo.get_override(session, override_id)
    if o is None:
        raise NotFound(f"override {override_id} does not exist")
    if o.cancelled_at is not None:
        raise Conflict(f"override {override_id} was cancelled already")
    o.cancelled_at = now if now is not None else o.start
    o.cancelled_by = by
    session.flush()
    return o


def add_applied(
    session: Session,
    network: Network,
    *,
    time: datetime,
    settings: dict[str, float],
    note: str,
    by: str,
    bounds: TimeBounds = NO_BOUNDS,
    problems: Sequence[Mapping[str, Any]] = (),
) -> AppliedSetting:
    """What was actually applied at ``time`` (every outlet must be a controlled one; the time
    within ``bounds``, the ``[operations]`` ones: ``OperationsSettings.time_bounds``), with
    what went wrong at the actuators (:func:`clean_problems`)."""
    t = time.replace(tzinfo=UTC) if time.tzinfo is None else time.astimezone(UTC)
    if bounds.earliest is not None and t < bounds.earliest:
        raise Invalid("time", f"time {_iso(t)} is {bounds.too_early}")
    if bounds.latest is not None and t > bounds.latest:
        raise Invalid("time", f"time {_iso(t)} is {bounds.too_late}")
    if not settings and not problems:
        raise Invalid("settings", "give at least one outlet's setting (or a problem)")
    clean = {}
    for outlet, value in settings.items():
        _controlled(network, outlet, f"settings.{outlet}")
        clean[outlet] = _setting(value, f"settings.{outlet}")
    found = clean_problems(network, problems)
    return ops_repo.add_applied(
        session, network=network.name, time=time, settings=clean, by=by, note=note, problems=found
    )


#: the fields a problem needs besides its outlet and kind
PROBLEM_NEEDS = {"write_failed": ("setpoint",), "feedback_off": ("setpoint", "feedback")}


def clean_problems(network: Network, problems: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """The problems of an applied record as stored: each outlet a controlled one and named
    once, what its kind needs given (``feedback_off``: setpoint and feedback, whose
    difference is stored), the outlets in order."""
    out: dict[str, dict[str, Any]] = {}
    for i, p in enumerate(problems):
        outlet, kind = str(p.get("outlet")), str(p.get("kind"))
        _controlled(network, outlet, f"problems.{i}.outlet")
        if outlet in out:
            raise Invalid(f"problems.{i}.outlet", f"{outlet} has more than one problem")
        for key in PROBLEM_NEEDS.get(kind, ()):
            if p.get(key) is None:
                raise Invalid(f"problems.{i}.{key}", f"a {kind} problem needs its {key}")
        setpoint, feedback = p.get("setpoint"), p.get("feedback")
        diff = feedback - setpoint if setpoint is not None and feedback is not None else None
        out[outlet] = {
            "outlet": outlet,
            "kind": kind,
            "setpoint": setpoint,
            "feedback": feedback,
            "difference": diff,
            "tolerance": p.get("tolerance"),
            "detail": str(p.get("detail") or ""),
        }
    return [out[k] for k in sorted(out)]


def gateways(
    session: Session, network: Network, names: list[str], silent_s: float, wall: datetime
) -> list[dict[str, Any]]:
    """The watched gateways (batch sources or token names) with their last contact (when their
    observations or applied settings arrived), its age at ``wall`` and whether it is older
    than ``silent_s`` (the "gateway_silent" alarm's threshold)."""
    out = []
    for name, last in ops_repo.last_contacts(session, network.name, names).items():
        age = (wall - last).total_seconds() if last is not None else None
        out.append(
            {
                "name": name,
                "last_contact": _iso(last),
                "age_s": age,
                "silent": age is None or age > silent_s,
            }
        )
    return out


def in_force_at(session: Session, network: Network, t: datetime) -> dict[str, float]:
    """The settings in force at ``t``: the newest step at or before ``t`` until its
    ``valid_until``, else the safe rule; the overrides in force at ``t`` hold their outlets."""
    step = ops_repo.last_step(session, network.name, before=t + timedelta(microseconds=1))
    fixed = held(ops_repo.active_overrides(session, network.name, t))
    if step is None or t >= _utc(step.valid_until):
        return safe_settings(network) | fixed
    return {k: float(v) for k, v in step.settings.items()} | fixed
