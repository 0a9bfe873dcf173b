"""Plans, settings in force (operation steps) and alarms as Delft-FEWS PI-XML time series
(FORMATS.md "Export"). Location ids are the network's names (tanks, outlets, alarm
keys); a FEWS import maps them with its own id map."""

from __future__ import annotations

from collections.abc import Sequence
from datetime import datetime, timedelta
from typing import Any

from solver.formats import OutSeries, series_xml
from storage.models import Alarm, AlarmState, OperationStep
from storage.repository.alarms import history

SEVERITY = {"warning": 1.0, "critical": 2.0}  # the value of an alarm event; 0: cleared


def _f(v: Any) -> float:
    return float("nan") if v is None else float(v)


def plan_pixml(plan: dict[str, Any], time_zone: float = 0.0) -> bytes:
    """A plan (``PlanOut`` as a dict): per tank the planned volume and its gamma-quantile
    (``volume``, ``volume_upper``, m3, instantaneous at the step boundaries, from the plan's
    time); per outlet the planned flow (``flow``, m3/s, step means stamped at the step's end)
    and the setting to apply now (``setting``, one event at the plan's time)."""
    t0: datetime = plan["time"]
    dt = float(plan["dt"])
    out: list[OutSeries] = []
    for tank in plan["tanks"]:
        for par, key in (("volume", "volumes"), ("volume_upper", "volume_upper")):
            vals = [_f(v) for v in plan[key][tank]]
            times = [t0 + timedelta(seconds=k * dt) for k in range(len(vals))]
            out.append(OutSeries(tank, par, "m3", times, vals, "instantaneous", dt, forecast=t0))
    for outlet, flows in plan["flows"].items():
        vals = [_f(v) for v in flows]
        ends = [t0 + timedelta(seconds=(k + 1) * dt) for k in range(len(vals))]
        out.append(OutSeries(outlet, "flow", "m3/s", ends, vals, "mean", dt, forecast=t0))
    for outlet, setting in plan["settings"].items():
        out.append(
            OutSeries(
                outlet, "setting", "-", [t0], [float(setting)], "instantaneous", None, forecast=t0
            )
        )
    return series_xml(out, time_zone)


def steps_pixml(steps: Sequence[OperationStep], time_zone: float = 0.0) -> bytes:
    """The settings in force: per outlet a nonequidistant ``setting`` series, one event per
    operation step (its start), the step's source (plan, fallback, override) as the comment."""
    ordered = sorted(steps, key=lambda s: s.time)
    outlets = sorted({o for s in ordered for o in s.settings})
    out = []
    for outlet in outlets:
        rows = [s for s in ordered if outlet in s.settings]
        out.append(
            OutSeries(
                outlet,
                "setting",
                "-",
                [s.time for s in rows],
                [float(s.settings[outlet]) for s in rows],
                "instantaneous",
                None,
                flags=["0" if s.source == "plan" else "3" for s in rows],
                comments=[f"{s.source}; plan {s.plan_id}" if s.plan_id else s.source for s in rows],
            )
        )
    return series_xml(out, time_zone)


def alarms_pixml(alarms: Sequence[Alarm], time_zone: float = 0.0) -> bytes:
    """Alarms: per alarm key a nonequidistant ``alarm.<rule>`` series; an event at
    ``raised_at`` (value 1 warning, 2 critical; the message as the comment), at
    each acknowledgement of its history (same value, comment "acknowledged by ..."; an
    escalation re-opens an alarm, the earlier acknowledgement stays) and at ``cleared_at``
    (value 0)."""
    out = []
    for a in sorted(alarms, key=lambda a: (a.key, a.raised_at)):
        level = SEVERITY.get(a.severity, 1.0)
        times, values, comments = [a.raised_at], [level], [a.message[:500]]
        acks = [e for e in history(a) if e.get("change") == "acknowledged"]
        if not acks and a.acknowledged_at is not None:  # an alarm older than its history
            acks = [{"at": a.acknowledged_at.isoformat(), "by": a.acknowledged_by}]
        for e in acks:  # every acknowledgement, also those an escalation re-opened
            times.append(datetime.fromisoformat(str(e["at"])))
            values.append(level)
            comments.append(f"acknowledged by {e.get('by') or '?'}")
        if a.state == AlarmState.CLEARED and a.cleared_at is not None:
            times.append(a.cleared_at)
            values.append(0.0)
            comments.append("cleared")
        out.append(
            OutSeries(
                a.key,
                f"alarm.{a.rule}",
                "-",
                times,
                values,
                "instantaneous",
                None,
                comments=comments,
            )
        )
    return series_xml(out, time_zone)
