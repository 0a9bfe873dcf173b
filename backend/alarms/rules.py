"""The alarm rules: a control step's facts in, the conditions that hold out.

A condition's ``key`` is its identity ("cso_expected:T1"): while a condition with that key
holds, it is one alarm (:mod:`backend.alarms.engine`). The rules judge only what the facts say;
which rules were judged at all (:func:`evaluated`) decides what may clear: without a plan the
plan's rules are not judged, so an expected CSO is not cleared by a failed solve.

Hysteresis: the threshold rules (``fill_high``, ``cso_expected``, ``time_to_overflow``) raise
past their threshold and, for an alarm already open (``open_``: its key and severity), hold
until the value is back beyond the threshold by the rule's deadband; a critical
``time_to_overflow`` turns warning only past the deadband too. The age rules
(``forecast_old``, ``observation_old``) need none: a fresh value resets the age to near zero.
:func:`material` says when an open alarm changed enough to be told again.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from datetime import datetime, timedelta
from typing import Any, Literal

from backend.config.alarms import AlarmSettings
from backend.config.operations import OperationsSettings
from backend.operations.facts import StepFacts
from backend.operations.overflow import time_to_overflow

Severity = Literal["warning", "critical"]
#: worst first: the order of active alarms (``GET /alarms``, the Now page)
SEVERITIES: tuple[Severity, ...] = ("critical", "warning")

#: every rule; "loop_not_running" and "gateway_silent" are the dispatcher's watchdog (a step
#: clears the first, never the second); "applied_off" and "actuator_fault" are judged on each
#: applied record
RULES = (
    "cso_expected",
    "fill_high",
    "time_to_overflow",
    "forecast_old",
    "observation_old",
    "sensor_missing",
    "fallback_used",
    "loop_not_running",
    "gateway_silent",
    "applied_off",
    "actuator_fault",
    "forecast_bias",
)
PLAN_RULES = frozenset({"cso_expected", "time_to_overflow"})
#: per rule, the detail values whose material change is told again (besides the severity)
TRACKED: dict[str, tuple[str, ...]] = {"cso_expected": ("volume_m3", "onset")}
#: judged outside the control steps (the watchdog, the applied records): a step neither
#: raises nor clears them
WATCH_ONLY = frozenset({"gateway_silent", "applied_off", "actuator_fault"})
#: judged on each applied record, per outlet
APPLIED_RULES = frozenset({"applied_off", "actuator_fault"})
#: an interval whose planned spill is below this (m3) is solver noise, not the onset
ONSET_M3 = 1e-3


@dataclass(frozen=True)
class Condition:
    """One alarm condition that holds at a step."""

    key: str  # the identity, e.g. "cso_expected:T1"
    rule: str  # one of RULES
    severity: Severity
    message: str  # for a person
    detail: dict[str, Any] = field(default_factory=dict)  # JSON-ready


def parse_time(value: Any) -> datetime | None:
    """A datetime, or an ISO time string as one; None for anything else."""
    if isinstance(value, datetime):
        return value
    if isinstance(value, str):
        try:
            return datetime.fromisoformat(value.replace("Z", "+00:00"))
        except ValueError:
            return None
    return None


def tracked(cond: Condition) -> dict[str, Any]:
    """What an alarm's message is judged against later: its severity and its rule's tracked
    detail values (:data:`TRACKED`)."""
    return {"severity": cond.severity} | {
        k: cond.detail[k] for k in TRACKED.get(cond.rule, ()) if k in cond.detail
    }


def material(
    before: Mapping[str, Any], cond: Condition, now: datetime, rules: AlarmSettings
) -> tuple[list[str], bool]:
    """How ``cond`` differs materially from ``before`` (:func:`tracked` of the last message):
    the reasons ("severity", "volume", "onset"; none: not material) and whether it is worse
    (a higher severity, more volume, an earlier onset). An onset already past counts as now,
    so a spill under way does not move its onset step by step."""
    reasons: list[str] = []
    worse = False
    was = before.get("severity")
    if isinstance(was, str) and was != cond.severity:
        reasons.append("severity")
        worse |= severity_rank(cond.severity) < severity_rank(was)
    if "volume_m3" in TRACKED.get(cond.rule, ()):
        old, new = before.get("volume_m3"), cond.detail.get("volume_m3")
        if isinstance(old, int | float) and isinstance(new, int | float):
            change = float(new) - float(old)
            if abs(change) >= rules.cso_volume_change_m3 and abs(change) >= (
                rules.cso_volume_change_pct / 100.0 * abs(float(old))
            ):
                reasons.append("volume")
                worse |= change > 0
    if "onset" in TRACKED.get(cond.rule, ()):
        t_old, t_new = parse_time(before.get("onset")), parse_time(cond.detail.get("onset"))
        if t_old is not None and t_new is not None:
            shift = (max(t_new, now) - max(t_old, now)).total_seconds()
            if abs(shift) >= rules.cso_onset_shift_s:
                reasons.append("onset")
                worse |= shift < 0
    return reasons, worse


def severity_rank(severity: str) -> int:
    """0 for the worst severity (an unknown one after every known)."""
    ranks: tuple[str, ...] = SEVERITIES
    return ranks.index(severity) if severity in ranks else len(ranks)


def rounded(x: float) -> int:
    """``x`` to the nearest whole number, halves up: the dashboard's ``Math.round``, so that a
    fill of 92.5 % is 93 % in an alarm and on the page (``round`` would give 92)."""
    return math.floor(x + 0.5)


def minutes(seconds: float) -> str:
    """A duration for a person: "25 min", "2 h 05 min", "now"."""
    if seconds <= 0:
        return "now"
    m = rounded(seconds / 60.0)
    if m < 60:
        return f"{max(m, 1)} min"
    return f"{m // 60} h {m % 60:02d} min"


def _iso(t: datetime | None) -> str | None:
    return t.isoformat() if t is not None else None


def _plan_time(facts: StepFacts, plan: dict[str, Any]) -> datetime:
    return parse_time(plan.get("time")) or facts.time


def usable_plan(facts: StepFacts) -> dict[str, Any] | None:
    """The step's plan when it has a trajectory (not missing, not a failed solve)."""
    plan = facts.plan
    if plan is None or plan.get("fallback"):
        return None
    return plan


def evaluated(facts: StepFacts) -> set[str]:
    """The rules :func:`evaluate` judges for these facts (the others keep their alarms)."""
    seen = set(RULES) - WATCH_ONLY
    if usable_plan(facts) is None:
        seen -= PLAN_RULES
    if facts.learning is None:  # the paper's uncertainty: nothing learned to judge
        seen.discard("forecast_bias")
    return seen


def _fill(facts: StepFacts, tank: str) -> float:
    st = facts.state.get(tank)
    top = facts.network.tank(tank).max_volume
    return 100.0 * st.volume / top if st is not None and top > 0 else float("nan")


def _cso(
    facts: StepFacts, plan: dict[str, Any], rules: AlarmSettings, open_: Mapping[str, str]
) -> list[Condition]:
    out = []
    dt = float(plan["dt"])
    start = _plan_time(facts, plan)
    for tank, rates in plan.get("overflow", {}).items():
        spills = [float(q) * dt if q is not None and math.isfinite(q) else 0.0 for q in rates]
        volume = sum(spills)
        key = f"cso_expected:{tank}"
        if not (volume > rules.cso_expected_m3 or (key in open_ and volume >= rules.cso_clear_m3)):
            continue
        k = next((i for i, v in enumerate(spills) if v > ONSET_M3), 0)
        onset = start + timedelta(seconds=k * dt)
        lead = (onset - facts.time).total_seconds()
        when = "now" if lead <= 0 else f"from {onset:%H:%M} UTC (in {minutes(lead)})"
        out.append(
            Condition(
                key=key,
                rule="cso_expected",
                severity="critical",
                message=f"tank {tank}: CSO of {volume:,.0f} m3 expected {when}",
                detail={
                    "tank": tank,
                    "volume_m3": round(volume, 3),
                    "onset": onset.isoformat(),
                    "onset_in_s": lead,
                    "threshold_m3": rules.cso_expected_m3,
                    "clears_below_m3": rules.cso_clear_m3,
                },
            )
        )
    return out


def _overflow_time(
    facts: StepFacts, plan: dict[str, Any], rules: AlarmSettings, open_: Mapping[str, str]
) -> list[Condition]:
    out = []
    limit = rules.time_to_overflow_s
    band = rules.time_to_overflow_deadband_s
    reached = time_to_overflow(plan, _plan_time(facts, plan), facts.time)
    for tank, found in reached.items():
        exp, upper = found["expected"], found["upper"]
        key = f"time_to_overflow:{tank}"
        was = open_.get(key)
        hold = limit + band if was is not None else limit  # an open alarm holds to here
        critical = limit + band if was == "critical" else limit
        if exp is not None and exp < critical:
            severity: Severity = "critical"
            what = "overflow now" if exp <= 0 else f"overflow expected in {minutes(exp)}"
            at = exp
        elif upper is not None and upper < hold:
            severity = "warning"
            q = int(round(100 * float(plan.get("gamma", 0.0))))
            what = f"overflow possible in {minutes(upper)} ({q} % quantile)"
            at = upper
        else:
            continue
        fill = _fill(facts, tank)
        out.append(
            Condition(
                key=key,
                rule="time_to_overflow",
                severity=severity,
                message=f"tank {tank} at {rounded(fill)} %: {what}",
                detail={
                    "tank": tank,
                    "expected_s": exp,
                    "upper_s": upper,
                    "fill_pct": fill,
                    "gamma": plan.get("gamma"),
                    "threshold_s": limit,
                    "clears_at_s": limit + band,
                    "onset": (facts.time + timedelta(seconds=at)).isoformat(),
                },
            )
        )
    return out


def _fill_high(facts: StepFacts, rules: AlarmSettings, open_: Mapping[str, str]) -> list[Condition]:
    out = []
    for tank, st in facts.state.items():
        fill = _fill(facts, tank)
        key = f"fill_high:{tank}"
        if not (fill > rules.fill_pct or (key in open_ and fill >= rules.fill_clear_pct)):
            continue
        note = " (estimated)" if st.source == "estimated" else ""
        out.append(
            Condition(
                key=key,
                rule="fill_high",
                severity="warning",
                message=f"tank {tank} at {rounded(fill)} %{note} (limit {rules.fill_pct:g} %)",
                detail={
                    "tank": tank,
                    "fill_pct": fill,
                    "volume_m3": st.volume,
                    "source": st.source,
                    "threshold_pct": rules.fill_pct,
                    "clears_below_pct": rules.fill_clear_pct,
                },
            )
        )
    return out


def _sensors(facts: StepFacts, max_age: float) -> list[Condition]:
    out = []
    for tank, st in facts.state.items():
        estimate = "; the plan uses an estimate" if st.source == "estimated" else ""
        if st.time is None:
            out.append(
                Condition(
                    key=f"sensor_missing:{tank}",
                    rule="sensor_missing",
                    severity="warning",
                    message=f"tank {tank}: no level received{estimate}",
                    detail={"tank": tank, "source": st.source},
                )
            )
        elif st.source == "estimated" or (st.age_s is not None and st.age_s > max_age):
            age = st.age_s if st.age_s is not None else (facts.time - st.time).total_seconds()
            out.append(
                Condition(
                    key=f"observation_old:{tank}",
                    rule="observation_old",
                    severity="warning",
                    message=f"tank {tank}: newest level is {minutes(age)} old "
                    f"(limit {minutes(max_age)}){estimate}",
                    detail={
                        "tank": tank,
                        "age_s": age,
                        "last": _iso(st.time),
                        "source": st.source,
                        "threshold_s": max_age,
                    },
                )
            )
    return out


def _forecast(facts: StepFacts, max_age: float) -> list[Condition]:
    age = facts.forecast_age_s
    if facts.forecast_id is not None and age is not None and age <= max_age:
        return []
    message = (
        "no forecast for the horizon"
        if facts.forecast_id is None or age is None
        else f"the newest forecast is {minutes(age)} old (limit {minutes(max_age)})"
    )
    return [
        Condition(
            key="forecast_old",
            rule="forecast_old",
            severity="warning",
            message=message,
            detail={"forecast_id": facts.forecast_id, "age_s": age, "threshold_s": max_age},
        )
    ]


def _bias(facts: StepFacts, rules: AlarmSettings) -> list[Condition]:
    """``[operations] uncertainty = "learned"``: per inflow whose correction is in use, a
    learned bias outside the band at some lead time (the forecasting system has drifted)."""
    learning = facts.learning or {}
    band, off = float(rules.forecast_scale_band), float(rules.forecast_offset_m3s)
    leads = list(learning.get("leads") or [])
    out: list[Condition] = []
    for name, got in dict(learning.get("inflows") or {}).items():
        if not got.get("used"):
            continue
        scales = [float(a) if a is not None else 1.0 for a in got.get("scale") or []]
        offsets = [float(b) if b is not None else 0.0 for b in got.get("offset_m3s") or []]
        bad_a = [i for i, a in enumerate(scales) if not 1.0 / band <= a <= band]
        bad_b = [i for i, b in enumerate(offsets) if abs(b) > off]
        if not bad_a and not bad_b:
            continue
        worst_a = max(scales, key=lambda a: abs(math.log(a)) if a > 0 else math.inf)
        worst_b = max(offsets, key=abs)
        parts = []
        if bad_a:
            parts.append(f"a multiplicative bias of {worst_a:.2f} (band {1 / band:.2f}-{band:.2f})")
        if bad_b:
            parts.append(f"an additive bias of {worst_b:+.3f} m3/s (band +-{off:g})")
        out.append(
            Condition(
                key=f"forecast_bias:{name}",
                rule="forecast_bias",
                severity="warning",
                message=f"the forecast of {name} has drifted: " + " and ".join(parts),
                detail={
                    "inflow": name,
                    "scale": worst_a,
                    "offset_m3s": worst_b,
                    "scale_band": band,
                    "offset_band_m3s": off,
                    "leads": [leads[i] for i in sorted(set(bad_a) | set(bad_b)) if i < len(leads)],
                },
            )
        )
    return out


def _fallback(facts: StepFacts) -> list[Condition]:
    if facts.source != "fallback":
        return []
    reason = facts.fallback_reason or "no valid plan"
    rule = facts.network.safe_rule  # by its name: the settings are in the detail
    return [
        Condition(
            key="fallback_used",
            rule="fallback_used",
            severity="critical",
            message=f"the safe rule ({rule.label}) is in force: {reason}",
            detail={
                "reason": reason,
                "safe_rule": rule.kind,
                "safe_rule_title": rule.title,
                "settings": dict(facts.settings),
                "valid_until": facts.valid_until.isoformat(),
            },
        )
    ]


def evaluate(
    facts: StepFacts, rules: AlarmSettings, open_: Mapping[str, str] | None = None
) -> list[Condition]:
    """The conditions that hold at this step (every rule but the watchdog's); ``open_``: the
    severity of each alarm open before this step, by key (the threshold rules' hysteresis)."""
    held: Mapping[str, str] = open_ or {}
    defaults = OperationsSettings()
    obs_age = rules.observation_max_age_s or defaults.observation_max_age_s
    fc_age = rules.forecast_max_age_s or defaults.forecast_max_age_s
    out: list[Condition] = []
    plan = usable_plan(facts)
    if plan is not None:
        out += _cso(facts, plan, rules, held)
        out += _overflow_time(facts, plan, rules, held)
    out += _fill_high(facts, rules, held)
    out += _sensors(facts, obs_age)
    out += _forecast(facts, fc_age)
    out += _fallback(facts)
    out += _bias(facts, rules)
    return out


def loop_not_running(
    network: str, now: datetime, last_step: datetime | None, since: datetime, rules: AlarmSettings
) -> Condition | None:
    """The watchdog's condition: no control step for ``loop_silent_s`` (``since``: when the
    watch began, for a loop that never made a step)."""
    ref = last_step if last_step is not None else since
    silent = (now - ref).total_seconds()
    if silent <= rules.loop_silent_s:
        return None
    last = f"last step {last_step:%Y-%m-%d %H:%M}" if last_step is not None else "no step yet"
    return Condition(
        key="loop_not_running",
        rule="loop_not_running",
        severity="critical",
        message=f"network {network}: the operations loop made no step for {minutes(silent)} "
        f"({last})",
        detail={
            "last_step": _iso(last_step),
            "silent_s": silent,
            "threshold_s": rules.loop_silent_s,
        },
    )


def gateway_silent(
    network: str,
    now: datetime,
    contacts: dict[str, datetime | None],
    since: datetime,
    rules: AlarmSettings,
) -> list[Condition]:
    """One condition per watched gateway (``[alarms] gateways``: batch sources or token names)
    whose last
    contact (``contacts``, wall time; ``since``: when the watch began, for one never heard
    from) is older than ``gateway_silent_s`` at ``now`` (wall time)."""
    out = []
    for name in rules.gateways:
        last = contacts.get(name)
        silent = (now - (last if last is not None else since)).total_seconds()
        if silent <= rules.gateway_silent_s:
            continue
        when = f"last contact {last:%Y-%m-%d %H:%M} UTC" if last is not None else "never heard"
        out.append(
            Condition(
                key=f"gateway_silent:{name}",
                rule="gateway_silent",
                severity="critical",
                message=f"network {network}: gateway {name} silent for {minutes(silent)} ({when})",
                detail={
                    "gateway": name,
                    "last_contact": _iso(last),
                    "silent_s": silent,
                    "threshold_s": rules.gateway_silent_s,
                },
            )
        )
    return out


def applied_off(
    network: str,
    time: datetime,
    applied: dict[str, float],
    in_force: dict[str, float],
    by: str,
    rules: AlarmSettings,
) -> list[Condition]:
    """One condition per outlet of an applied record (what its actuator reports at ``time``)
    further than ``applied_tolerance`` from the setting in force then."""
    out = []
    for outlet, value in sorted(applied.items()):
        target = in_force.get(outlet)
        if target is None or abs(value - target) <= rules.applied_tolerance + 1e-9:
            continue
        diff = value - target
        out.append(
            Condition(
                key=f"applied_off:{outlet}",
                rule="applied_off",
                severity="warning",
                message=f"network {network}: {outlet} is at {value:.2f} where {target:.2f} is in "
                f"force (difference {diff:+.2f}; {by or 'applied'} at {time:%H:%M} UTC)",
                detail={
                    "outlet": outlet,
                    "applied": value,
                    "in_force": target,
                    "difference": diff,
                    "by": by,
                    "time": _iso(time),
                    "tolerance": rules.applied_tolerance,
                },
            )
        )
    return out


#: what each kind of actuator problem says, and its severity
_FAULTS: dict[str, tuple[str, Severity]] = {
    "write_failed": ("its setpoint could not be written", "critical"),
    "feedback_off": ("its feedback stays away from the setpoint", "warning"),
    "no_feedback": ("it reports no feedback", "warning"),
}


def actuator_fault(
    network: str, time: datetime, problems: list[dict[str, Any]], by: str
) -> list[Condition]:
    """One condition per outlet an applied record reports a problem for (the sender's own
    judgement: a setpoint it could not write is critical, a feedback away from its setpoint
    beyond its tolerance or none at all a warning)."""
    out = []
    for p in problems:
        outlet, kind = str(p["outlet"]), str(p["kind"])
        what, severity = _FAULTS.get(kind, (kind, "warning"))
        facts = []
        if p.get("setpoint") is not None:
            facts.append(f"setpoint {p['setpoint']:.2f}")
        if p.get("feedback") is not None:
            facts.append(f"feedback {p['feedback']:.2f}")
        if p.get("difference") is not None:
            facts.append(f"difference {p['difference']:+.2f}")
        if p.get("tolerance") is not None:
            facts.append(f"tolerance {p['tolerance']:.2f}")
        if p.get("detail"):
            facts.append(str(p["detail"])[:200])
        said = f" ({'; '.join(facts)})" if facts else ""
        out.append(
            Condition(
                key=f"actuator_fault:{outlet}",
                rule="actuator_fault",
                severity=severity,
                message=f"network {network}: {outlet}: {what}{said}; reported by "
                f"{by or 'the plant'} at {time:%H:%M} UTC",
                detail=dict(p) | {"by": by, "time": _iso(time)},
            )
        )
    return out
