"""An open alarm that changes is told again: a change of severity (time_to_overflow from
warning to critical) and a material change of a CSO's volume or onset are one delivered message
each (through the outbox, signed, once per target); a change for the worse re-opens the
acknowledgement, the history keeping the earlier one; changes below the thresholds are not
messages."""

from __future__ import annotations

from collections.abc import Iterator
from datetime import datetime, timedelta
from pathlib import Path
from typing import Any

import pytest
from pydantic import ValidationError
from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from backend.alarms.dispatcher import Dispatcher
from backend.alarms.email import compose
from backend.alarms.engine import acknowledge, publish
from backend.alarms.rules import Condition
from backend.alarms.subscriber import alarm_subscriber
from backend.alarms.webhook import verify
from backend.config import Settings
from backend.config.alarms import AlarmSettings, EmailTarget
from backend.services.exports_pixml import alarms_pixml
from storage.models import Alarm, Delivery
from tests.backend.alarm_helpers import (
    SECRET,
    Receiver,
    add_step,
    cso_plan,
    database,
    facts,
    reach_plan,
    receiver,
    step_at,
    webhook,
)


@pytest.fixture
def sessions(tmp_path: Path) -> sessionmaker[Session]:
    return database(tmp_path)


@pytest.fixture
def hook() -> Iterator[Receiver]:
    yield from receiver()


class Loop:
    """The alarm subscriber over hand-made steps, the dispatcher and a local receiver."""

    def __init__(self, sessions: sessionmaker[Session], settings: Settings) -> None:
        self.sessions = sessions
        self.settings = settings
        self.on_step = alarm_subscriber(settings)
        self.dispatcher = Dispatcher(sessions, settings)

    def step(self, k: int, plan: dict[str, Any] | None, **kw: Any) -> None:
        with self.sessions.begin() as s:
            self.on_step(s, facts(plan, time=step_at(k), step_id=add_step(s, step_at(k)), **kw))

    def alarm(self, key: str) -> Alarm:
        with self.sessions() as s:
            rows = s.scalars(select(Alarm).where(Alarm.key == key).order_by(Alarm.id)).all()
            assert len(rows) == 1, [(a.id, a.state) for a in rows]
            return rows[0]

    def acknowledge(self, alarm_id: int, by: str, when: datetime, note: str = "") -> None:
        with self.sessions.begin() as s:
            _, change = acknowledge(s, alarm_id, by, when, note)
            assert change is not None
            publish(s, self.settings.targets, [change], when)

    def events(self) -> list[str]:
        with self.sessions() as s:
            return [d.event for d in s.scalars(select(Delivery).order_by(Delivery.id))]


def _settings(tmp_path: Path, *targets: dict[str, Any], **alarms: Any) -> Settings:
    return Settings(database=tmp_path / "alarms.db", targets=list(targets), alarms=alarms)


def test_a_severity_escalation_is_delivered_once_and_reopens_the_acknowledgement(
    tmp_path: Path, sessions: sessionmaker[Session], hook: Receiver
) -> None:
    """time_to_overflow:T1 goes from "possible in 25 min" (warning) to "expected in 15 min"
    (critical) within the same alarm, after it was acknowledged: one more signed webhook, the
    alarm raised again and unacknowledged, the acknowledgement kept in its history; a second
    acknowledgement is a message of its own."""
    loop = Loop(sessions, _settings(tmp_path, webhook("ops", hook.url)))
    loop.step(0, reach_plan(step_at(0), "T1", expected=None, upper=5))
    first = loop.alarm("time_to_overflow:T1")
    assert first.severity == "warning" and "possible in 25 min" in first.message
    loop.acknowledge(first.id, "operator-1", step_at(0) + timedelta(minutes=1), "watching T1")
    assert loop.dispatcher.deliver_due() == 2  # raised, acknowledged
    loop.step(1, reach_plan(step_at(1), "T1", expected=3, upper=2))
    loop.step(2, reach_plan(step_at(2), "T1", expected=2, upper=1))  # still critical: nothing new
    assert loop.dispatcher.deliver_due() == 1
    assert loop.dispatcher.deliver_due() == 0
    assert [r.json["change"] for r in hook.got] == ["raised", "acknowledged", "escalated"]
    assert all(verify(SECRET.encode(), r.body, r.headers["x-ccmpc-signature"]) for r in hook.got)
    msg = hook.got[2]
    assert msg.headers["x-ccmpc-event"] == "alarm.escalated"
    body = msg.json
    assert body["alarm"]["id"] == first.id and body["alarm"]["severity"] == "critical"
    assert body["alarm"]["message"] == "tank T1 at 30 %: overflow expected in 15 min"
    assert body["previous"] == {"severity": "warning"} and body["reasons"] == ["severity"]
    assert body["reopened"] is True
    assert body["alarm"]["state"] == "raised" and body["alarm"]["acknowledged_by"] is None
    alarm = loop.alarm("time_to_overflow:T1")  # the same alarm, not a new one
    assert alarm.id == first.id and alarm.state == "raised"
    assert alarm.acknowledged_at is None and "acknowledged_note" not in alarm.detail
    changes = [(e["change"], e.get("by"), e.get("note")) for e in alarm.detail["history"]]
    assert changes == [
        ("raised", None, None),
        ("acknowledged", "operator-1", "watching T1"),
        ("escalated", None, None),
    ]
    # acknowledged again: its own message (the second acknowledgement)
    loop.acknowledge(alarm.id, "operator-2", step_at(2) + timedelta(minutes=1))
    assert loop.dispatcher.deliver_due() == 1
    assert loop.events()[-1] == f"alarm:{alarm.id}:acknowledged:2"
    assert hook.got[-1].json["alarm"]["acknowledged_by"] == "operator-2"
    assert len(hook.got) == 4


def test_a_cso_volume_or_onset_change_is_told_only_when_material(
    tmp_path: Path, sessions: sessionmaker[Session], hook: Receiver
) -> None:
    """cso_expected:T1, acknowledged at 267 m3: 300 m3 (+12 %) is no message; 439 m3 is one
    (escalated), and re-opens it; the onset 10 min earlier is another; acknowledged again, 300 m3
    (-33 %) is an "updated" that keeps the acknowledgement; each to every target once."""
    loop = Loop(
        sessions, _settings(tmp_path, webhook("ops", hook.url), webhook("b", hook.url + "/b"))
    )
    onset = step_at(12)
    loop.step(0, cso_plan(step_at(0), "T1", 267.0, onset))
    alarm = loop.alarm("cso_expected:T1")
    loop.acknowledge(alarm.id, "operator-1", step_at(0))
    loop.step(1, cso_plan(step_at(1), "T1", 300.0, onset))  # below 25 %: nothing
    loop.step(2, cso_plan(step_at(2), "T1", 320.0, onset))  # 267 -> 320: +20 %, still nothing
    assert loop.alarm("cso_expected:T1").state == "acknowledged"
    assert loop.dispatcher.deliver_due() == 4  # raised, acknowledged; two targets
    loop.step(3, cso_plan(step_at(3), "T1", 439.0, onset))
    after = loop.alarm("cso_expected:T1")
    assert after.state == "raised" and after.acknowledged_by is None
    assert loop.dispatcher.deliver_due() == 2  # one per target
    body = hook.got[-1].json
    assert body["change"] == "escalated" and body["reasons"] == ["volume"]
    assert body["previous"] == {
        "severity": "critical",
        "volume_m3": 267.0,
        "onset": onset.isoformat(),
    }
    assert body["alarm"]["detail"]["volume_m3"] == pytest.approx(439.0)
    # the next comparison is with the message just sent (439), not with 267
    loop.step(4, cso_plan(step_at(4), "T1", 450.0, onset))
    assert loop.dispatcher.deliver_due() == 0
    loop.step(5, cso_plan(step_at(5), "T1", 450.0, onset - timedelta(minutes=10)))
    assert loop.dispatcher.deliver_due() == 2
    assert hook.got[-1].json["reasons"] == ["onset"] and hook.got[-1].json["change"] == "escalated"
    # acknowledged again; better news (300 m3, -33 %) is told and keeps the acknowledgement
    loop.acknowledge(alarm.id, "operator-2", step_at(5))
    assert loop.dispatcher.deliver_due() == 2
    loop.step(6, cso_plan(step_at(6), "T1", 300.0, onset - timedelta(minutes=10)))
    assert loop.dispatcher.deliver_due() == 2
    body = hook.got[-1].json
    assert body["change"] == "updated" and body["reasons"] == ["volume"]
    assert body["reopened"] is False
    kept = loop.alarm("cso_expected:T1")
    assert kept.state == "acknowledged" and kept.acknowledged_by == "operator-2"
    events = loop.events()
    assert len(events) == 12 and len(set(zip(events, range(12), strict=True))) == 12
    per_target = sorted(events)
    assert per_target.count(f"alarm:{alarm.id}:escalated") == 2  # one per target
    assert per_target.count(f"alarm:{alarm.id}:escalated:2") == 2
    assert per_target.count(f"alarm:{alarm.id}:updated") == 2
    assert len(hook.got) == 12


def test_a_spill_under_way_does_not_move_its_onset_and_small_volumes_need_the_floor(
    tmp_path: Path, sessions: sessionmaker[Session]
) -> None:
    """A spill that has begun: each step's plan starts now, so its onset follows the clock;
    that is no message. 20 -> 28 m3 is +40 % but less than cso_volume_change_m3 (10)."""
    loop = Loop(sessions, _settings(tmp_path, webhook("ops", "http://127.0.0.1:9/")))
    for k in range(6):
        loop.step(k, cso_plan(step_at(k), "T1", 300.0, step_at(k)))  # spilling now, every step
    loop.step(6, cso_plan(step_at(6), "T2", 20.0, step_at(10)))
    loop.step(7, cso_plan(step_at(7), "T2", 28.0, step_at(10)))
    events = loop.events()
    assert sorted(e.split(":")[2] for e in events) == ["cleared", "raised", "raised"]


def test_a_lower_threshold_from_the_settings() -> None:
    rules = AlarmSettings(cso_volume_change_pct=10, cso_volume_change_m3=0, cso_onset_shift_s=300)
    from backend.alarms.rules import material

    cond = Condition(
        "cso_expected:T1",
        "cso_expected",
        "critical",
        "",
        {"volume_m3": 300.0, "onset": step_at(4).isoformat()},
    )
    before = {"severity": "critical", "volume_m3": 267.0, "onset": step_at(5).isoformat()}
    assert material(before, cond, step_at(0), rules) == (["volume", "onset"], True)
    assert material(before, cond, step_at(0), AlarmSettings()) == ([], False)


def test_a_change_threshold_must_be_positive() -> None:
    with pytest.raises(ValidationError, match="cso_volume_change_pct"):
        AlarmSettings(cso_volume_change_pct=0)


def test_the_email_and_the_export_of_a_reopened_alarm(
    tmp_path: Path, sessions: sessionmaker[Session]
) -> None:
    """The e-mail says escalated, what changed and from what; the PI-XML export keeps both
    acknowledgements of the alarm an escalation re-opened."""
    mail = {
        "kind": "email",
        "name": "on-call",
        "host": "127.0.0.1",
        "sender": "ccmpc@example.org",
        "to": ["duty@example.org"],
    }
    loop = Loop(sessions, _settings(tmp_path, mail))
    loop.step(0, reach_plan(step_at(0), "T1", expected=None, upper=5))
    first = loop.alarm("time_to_overflow:T1")
    loop.acknowledge(first.id, "operator-1", step_at(0))
    loop.step(1, reach_plan(step_at(1), "T1", expected=3, upper=2))
    loop.acknowledge(first.id, "operator-2", step_at(2))
    with sessions() as s:
        rows = list(s.scalars(select(Delivery).order_by(Delivery.id)))
        assert [r.event.split(":", 2)[2] for r in rows] == [
            "raised",
            "acknowledged",
            "escalated",
            "acknowledged:2",
        ]
        target = loop.settings.targets[0]
        assert isinstance(target, EmailTarget)
        msg = compose(target, rows[2].id, rows[2].payload)
        assert msg["Subject"] == (
            "[ccmpc CRITICAL] astlingen: escalated: tank T1 at 30 %: overflow expected in 15 min"
        )
        body = msg.get_content()
        assert "escalated  severity (was: severity warning)" in body
        assert "the earlier acknowledgement no longer holds" in body and "history" not in body
        xml = alarms_pixml([loop.alarm("time_to_overflow:T1")])
    assert b'comment="acknowledged by operator-1"' in xml
    assert b'comment="acknowledged by operator-2"' in xml
