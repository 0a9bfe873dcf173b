"""Alarm states over many steps: raised once, refreshed, cleared, raised anew; acknowledged;
one delivery per target and change; the subscribers the loop calls; the loop's watchdog."""

from __future__ import annotations

from dataclasses import replace
from datetime import timedelta
from pathlib import Path

import pytest
from sqlalchemy import func, select
from sqlalchemy.orm import Session, sessionmaker

from backend.alarms.dispatcher import Dispatcher
from backend.alarms.engine import acknowledge, publish, reconcile
from backend.alarms.rules import RULES, evaluate, evaluated
from backend.alarms.subscriber import alarm_subscriber, settings_subscriber
from backend.config import Settings
from backend.config.alarms import AlarmSettings
from backend.operations.facts import StepFacts, TankState
from backend.services.errors import Conflict, NotFound
from storage.models import Alarm, Delivery
from tests.backend.alarm_helpers import T0, Clock, add_step, database, facts, plan_dict, webhook

HOOKS = [
    webhook("hook-a", "http://127.0.0.1:9/a", events=["alarms", "settings"]),
    webhook("hook-b", "http://127.0.0.1:9/b"),
]


@pytest.fixture
def sessions(tmp_path: Path) -> sessionmaker[Session]:
    return database(tmp_path)


@pytest.fixture
def settings(tmp_path: Path) -> Settings:
    return Settings(database=tmp_path / "alarms.db", targets=HOOKS)


def deliveries(s: Session) -> list[Delivery]:
    return list(s.scalars(select(Delivery).order_by(Delivery.id)))


def alarms(s: Session) -> list[Alarm]:
    return list(s.scalars(select(Alarm).order_by(Alarm.id)))


def silent_t1(step_facts: StepFacts, minutes_old: float) -> StepFacts:
    st = TankState(100.0, "estimated", T0 - timedelta(minutes=5), minutes_old * 60.0)
    return replace(step_facts, state=step_facts.state | {"T1": st})


def test_one_alarm_per_condition_over_many_steps(
    sessions: sessionmaker[Session], settings: Settings
) -> None:
    """A silent sensor for 20 steps: one alarm, refreshed each step, one delivery per target
    when it is raised and one when it clears; when the sensor falls silent again, a new one."""
    on_step = alarm_subscriber(settings)
    plan = plan_dict(0.1, 0.05)
    for k in range(30):
        t = T0 + timedelta(minutes=5 * k)
        with sessions.begin() as s:
            step = add_step(s, t)
            f = facts(plan, fill=0.1, time=t, step_id=step)
            if 5 <= k < 25:
                f = silent_t1(f, 20 + 5 * (k - 5))
            on_step(s, f)
        with sessions() as s:
            rows = alarms(s)
            if k == 5:
                assert [(a.key, a.state) for a in rows] == [("observation_old:T1", "raised")]
                assert rows[0].step_id == step and rows[0].raised_at == t
            if k == 24:
                assert (
                    len(rows) == 1
                    and rows[0].updated_at == t
                    and rows[0].raised_at == T0 + timedelta(minutes=25)
                )
                assert rows[0].message.startswith("tank T1: newest level is 1 h 55 min old")
    with sessions() as s:
        [a] = alarms(s)
        assert a.state == "cleared" and a.cleared_at == T0 + timedelta(minutes=125)
        events = sorted((d.target, d.event) for d in deliveries(s))
        assert events == sorted(
            (t, f"alarm:{a.id}:{c}") for t in ("hook-a", "hook-b") for c in ("raised", "cleared")
        )
        raised = next(d for d in deliveries(s) if d.event.endswith("raised"))
        assert raised.payload["type"] == "alarm.raised"
        assert raised.payload["alarm"]["key"] == "observation_old:T1"
        assert raised.status == "pending" and raised.channel == "webhook"
    # silent again: a new alarm
    with sessions.begin() as s:
        t = T0 + timedelta(minutes=200)
        on_step(s, silent_t1(facts(plan, fill=0.1, time=t, step_id=add_step(s, t)), 30))
    with sessions() as s:
        assert [(a.key, a.state) for a in alarms(s)] == [
            ("observation_old:T1", "cleared"),
            ("observation_old:T1", "raised"),
        ]
        assert len(deliveries(s)) == 6


def test_only_the_rules_judged_can_clear(sessions: sessionmaker[Session]) -> None:
    rules = AlarmSettings()
    with sessions.begin() as s:
        f = facts(plan_dict(0.3, 0.2), fill=0.3, step_id=add_step(s, T0))
        raised = reconcile(s, "astlingen", T0, evaluate(f, rules), evaluated(f), f.step_id)
        first = {c.alarm.key for c in raised}  # the storm plan's spills (and near-overflows)
        assert {"cso_expected:T4", "cso_expected:T5"} <= first
        assert all(k.split(":")[0] in ("cso_expected", "time_to_overflow") for k in first)
        # the next step has no plan (the solve failed): the expected CSO is not cleared
        t = T0 + timedelta(minutes=5)
        g = facts(
            None,
            fill=0.3,
            time=t,
            step_id=add_step(s, t),
            source="fallback",
            fallback_reason="the solve failed",
        )
        changes = reconcile(s, "astlingen", t, evaluate(g, rules), evaluated(g), g.step_id)
        assert [(c.alarm.key, c.change) for c in changes] == [("fallback_used", "raised")]
        # a plan again, without a spill: both clear, and the fallback
        t2 = t + timedelta(minutes=5)
        h = facts(plan_dict(0.1, 0.05), fill=0.1, time=t2, step_id=add_step(s, t2))
        changes = reconcile(s, "astlingen", t2, evaluate(h, rules), evaluated(h), h.step_id)
        assert sorted((c.alarm.key, c.change) for c in changes) == sorted(
            [(k, "cleared") for k in first] + [("fallback_used", "cleared")]
        )
        # the watchdog's rule alone clears nothing else
        assert reconcile(s, "astlingen", t2, [], {"loop_not_running"}, None) == []
    assert set(RULES) >= {"cso_expected", "fallback_used"}


def test_acknowledge(sessions: sessionmaker[Session], settings: Settings) -> None:
    on_step = alarm_subscriber(settings)
    with sessions.begin() as s:
        on_step(s, facts(None, fill=0.1, step_id=add_step(s, T0), source="fallback"))
        [a] = alarms(s)
    later = T0 + timedelta(minutes=2)
    with sessions.begin() as s:
        alarm, change = acknowledge(s, a.id, "operator-1", later, "on my way")
        assert change is not None and change.event == f"alarm:{a.id}:acknowledged"
        assert publish(s, settings.targets, [change], later) == 2
        assert alarm.state == "acknowledged" and alarm.acknowledged_by == "operator-1"
    with sessions.begin() as s:
        again, none = acknowledge(s, a.id, "operator-2", later, "")
        assert none is None and again.acknowledged_by == "operator-1"  # unchanged
    # seen again at the next step: it stays acknowledged, the note stays
    t = T0 + timedelta(minutes=5)
    with sessions.begin() as s:
        on_step(s, facts(None, fill=0.1, time=t, step_id=add_step(s, t), source="fallback"))
        [a] = alarms(s)
        assert a.state == "acknowledged" and a.detail["acknowledged_note"] == "on my way"
        assert a.updated_at == t
    t = T0 + timedelta(minutes=10)
    with sessions.begin() as s:
        on_step(s, facts(plan_dict(0.1, 0.05), fill=0.1, time=t, step_id=add_step(s, t)))
    with sessions.begin() as s:
        with pytest.raises(Conflict, match="cleared at 2005-10-19 06:10:00"):
            acknowledge(s, a.id, "operator-1", t, "")
        with pytest.raises(NotFound):
            acknowledge(s, 999, "operator-1", t, "")
        kinds = sorted(d.event.split(":")[2] for d in deliveries(s))
        assert kinds == ["acknowledged"] * 2 + ["cleared"] * 2 + ["raised"] * 2


def test_settings_subscriber_queues_each_step_once(
    sessions: sessionmaker[Session], settings: Settings
) -> None:
    on_step = settings_subscriber(settings)
    with sessions.begin() as s:
        step = add_step(s, T0)
        f = facts(plan_dict(0.1, 0.05), fill=0.1, step_id=step)
        on_step(s, f)
        on_step(s, f)  # the same step again: nothing new
    with sessions() as s:
        [d] = deliveries(s)  # only hook-a wants settings
        assert (d.target, d.event) == ("hook-a", f"step:{step}")
        assert d.payload == {
            "type": "settings",
            "network": "astlingen",
            "step_id": step,
            "time": T0.isoformat(),
            "valid_until": (T0 + timedelta(minutes=10)).isoformat(),
            "source": "plan",
            "settings": f.settings,
            "fallback_reason": None,
            "plan_id": None,
            "forecast_id": 1,
        }


def test_the_watchdog_raises_when_the_loop_is_silent(
    sessions: sessionmaker[Session], tmp_path: Path
) -> None:
    clock = Clock(T0)
    off = Settings(database=tmp_path / "alarms.db", targets=HOOKS)
    assert Dispatcher(sessions, off, now=clock).watch() == 0  # operations not enabled
    on = Settings(database=tmp_path / "alarms.db", targets=HOOKS, operations={"enabled": True})
    dog = Dispatcher(sessions, on, now=clock)
    assert dog.network == "astlingen"
    assert dog.watch() == 0  # no step yet, but the watch just began
    clock.advance(900)
    assert dog.watch() == 0
    clock.advance(60)
    assert dog.watch() == 1
    clock.advance(300)
    assert dog.watch() == 0  # still the one alarm
    with sessions() as s:
        [a] = alarms(s)
        assert a.key == "loop_not_running" and a.state == "raised"
        assert a.message == (
            "network astlingen: the operations loop made no step for 21 min (no step yet)"
        )
        assert len(deliveries(s)) == 2
    # a step clears it: the subscriber (a step is made) or the watchdog (a fresh step seen)
    with sessions.begin() as s:
        step = add_step(s, clock())
        alarm_subscriber(on)(s, facts(plan_dict(0.1, 0.05), fill=0.1, time=clock(), step_id=step))
    with sessions() as s:
        assert alarms(s)[0].state == "cleared"
    clock.advance(1000)
    assert dog.watch() == 1  # silent again since that step
    with sessions.begin() as s:
        add_step(s, clock())
    assert dog.watch() == 1  # the watchdog clears it
    with sessions() as s:
        assert [a.state for a in alarms(s)] == ["cleared", "cleared"]
        assert s.scalar(select(func.count()).select_from(Delivery)) == 8
