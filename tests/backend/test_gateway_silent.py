"""The service's side of the gateways: ``[alarms] gateways`` (their tokens' names) are
watched by the dispatcher's watchdog; one whose observations and applied settings stopped
arriving for longer than ``gateway_silent_s`` (wall time) raises ``gateway_silent:NAME``, its
next contact clears it, a control step does neither; ``/operations/current`` shows each
watched gateway's last contact for the Now page. An applied record whose outlet is away from
the setting in force at its time raises ``applied_off:OUTLET``."""

from __future__ import annotations

from datetime import timedelta
from pathlib import Path

import pytest
from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from backend.alarms.dispatcher import Dispatcher
from backend.alarms.rules import RULES, applied_off, evaluated, gateway_silent
from backend.alarms.subscriber import alarm_subscriber
from backend.config import Settings
from backend.config.alarms import AlarmSettings
from storage.models import Alarm, AppliedSetting, Observation
from tests.backend.alarm_helpers import T0, Clock, add_step, database, facts, plan_dict
from tests.backend.ops_helpers import ops_app

RULES_ON = AlarmSettings(gateways=["plc-observe", "plc-operate"], gateway_silent_s=600)


def test_the_rule_counts_from_the_last_contact_or_the_watchs_start() -> None:
    contacts = {"plc-observe": T0 - timedelta(minutes=5), "plc-operate": None}
    assert gateway_silent("astlingen", T0, contacts, T0, RULES_ON) == []
    later = T0 + timedelta(minutes=8)
    (cond,) = gateway_silent("astlingen", later, contacts, T0, RULES_ON)
    assert cond.key == "gateway_silent:plc-observe" and cond.severity == "critical"
    assert cond.message == (
        "network astlingen: gateway plc-observe silent for 13 min (last contact 2005-10-19 "
        "05:55 UTC)"
    )
    assert cond.detail["threshold_s"] == 600
    conds = gateway_silent("astlingen", T0 + timedelta(minutes=20), contacts, T0, RULES_ON)
    assert [c.key for c in conds] == ["gateway_silent:plc-observe", "gateway_silent:plc-operate"]
    assert "never heard" in conds[1].message
    assert "gateway_silent" in RULES
    assert "gateway_silent" not in evaluated(facts(plan_dict(0.1, 0.05)))  # not a step's


def _alarms(sessions: sessionmaker[Session]) -> list[Alarm]:
    with sessions() as s:
        return list(s.scalars(select(Alarm).order_by(Alarm.id)))


def test_the_watchdog_raises_and_clears_gateway_silent(tmp_path: Path) -> None:
    sessions = database(tmp_path)
    settings = Settings(
        database=tmp_path / "alarms.db",
        operations={"enabled": True},
        alarms={"gateways": ["plc-observe"], "gateway_silent_s": 600},
    )
    clock, wall = Clock(T0), Clock(T0)
    dog = Dispatcher(sessions, settings, now=clock, wall=wall)
    with sessions.begin() as s:
        add_step(s, T0)  # the loop runs: no loop_not_running
        s.add(
            Observation(
                network="astlingen", sensor="T1", quantity="depth", time=T0, value=1.0,
                unit="m", source="plc-observe", arrived_at=T0,
            )
        )  # fmt: skip
    assert dog.watch() == 0
    wall.advance(601)
    assert dog.watch() == 1
    (a,) = _alarms(sessions)
    assert a.key == "gateway_silent:plc-observe" and a.state == "raised"
    with sessions.begin() as s:  # a control step does not clear it
        alarm_subscriber(settings)(
            s, facts(plan_dict(0.1, 0.05), fill=0.1, step_id=add_step(s, T0))
        )
    assert _alarms(sessions)[0].state == "raised"
    with sessions.begin() as s:  # the gateway calls again: an applied record arrives
        s.add(
            AppliedSetting(
                network="astlingen", time=T0, settings={"V2": 1.0}, by="plc-observe",
                created_at=wall(),
            )
        )  # fmt: skip
    assert dog.watch() == 1
    assert _alarms(sessions)[0].state == "cleared"


def test_current_shows_each_watched_gateways_last_contact(tmp_path: Path) -> None:
    with ops_app(tmp_path) as api:
        api.app.state.settings.alarms.gateways = ["operator-anna", "plc-observe"]
        api.at(T0)
        r = api.client.post(
            "/api/v1/operations/applied",
            json={"time": "2005-10-19T06:00:00Z", "settings": {"V2": 0.5}, "note": ""},
            headers=api.operate,
        )
        assert r.status_code == 201, r.text
        gateways = api.current()["gateways"]
    assert [g["name"] for g in gateways] == ["operator-anna", "plc-observe"]
    anna, plc = gateways
    assert anna["last_contact"] is not None and not anna["silent"] and anna["age_s"] < 60
    assert plc == {"name": "plc-observe", "last_contact": None, "age_s": None, "silent": True}


def test_applied_off_compares_with_the_setting_in_force_at_the_records_time() -> None:
    in_force = {"V2": 0.25, "V3": 0.65}
    conds = applied_off("astlingen", T0, {"V2": 0.27, "V3": 0.95}, in_force, "plc", RULES_ON)
    (v3,) = conds  # V2 within the 0.05 tolerance
    assert v3.key == "applied_off:V3" and v3.severity == "warning"
    assert v3.detail["difference"] == pytest.approx(0.30)
    assert v3.message == (
        "network astlingen: V3 is at 0.95 where 0.65 is in force (difference +0.30; plc at "
        "06:00 UTC)"
    )
    assert "applied_off" not in evaluated(facts(plan_dict(0.1, 0.05)))  # not a step's


def test_an_applied_record_off_the_settings_in_force_raises_applied_off(tmp_path: Path) -> None:
    """No step yet: the safe rule (the base case) is in force; an applied record with V3 away
    from it raises applied_off:V3, one with V3 back clears it, and a record that does not name
    V2 leaves V2's alarm open."""
    safe = {"V2": 0.2366, "V3": 0.6508}
    with ops_app(tmp_path) as api:
        api.at(T0 + timedelta(minutes=1))

        def applied(settings: dict[str, float]) -> list[tuple[str, str]]:
            body = {"time": "2005-10-19T06:01:00Z", "settings": settings, "note": "gw"}
            r = api.client.post("/api/v1/operations/applied", json=body, headers=api.operate)
            assert r.status_code == 201, r.text
            items = api.get("/api/v1/alarms", params={"rule": "applied_off"}).json()["items"]
            return sorted((a["key"], a["state"]) for a in items)

        assert applied(safe | {"V3": 0.95}) == [("applied_off:V3", "raised")]
        assert applied({"V3": 0.66}) == [("applied_off:V3", "cleared")]
        assert applied({"V2": 0.9}) == [("applied_off:V2", "raised"), ("applied_off:V3", "cleared")]
        assert applied({"V3": 0.65}) == [
            ("applied_off:V2", "raised"),
            ("applied_off:V3", "cleared"),
        ]


def test_an_applied_records_problems_are_stored_and_raise_actuator_fault(tmp_path: Path) -> None:
    """The gateway's own judgement, structured: a failed write (critical) and a feedback away
    from its setpoint (warning) each raise actuator_fault:OUTLET and are stored with the record
    (the difference computed); a record of only problems is taken; a later record that names
    the outlet without one clears it, one that does not name it leaves it open. Bad problems
    are refused with the field named, and nothing is stored."""
    with ops_app(tmp_path) as api:
        api.at(T0 + timedelta(minutes=1))

        def applied(body: dict[str, object]) -> list[tuple[str, str, str]]:
            body = {"time": "2005-10-19T06:01:00Z", "note": "gw"} | body
            r = api.client.post("/api/v1/operations/applied", json=body, headers=api.operate)
            assert r.status_code == 201, r.text
            items = api.get("/api/v1/alarms", params={"rule": "actuator_fault"}).json()["items"]
            return sorted((a["key"], a["state"], a["severity"]) for a in items)

        stuck = {"outlet": "V3", "kind": "feedback_off", "setpoint": 0.65, "feedback": 0.05}
        locked = {
            "outlet": "V6",
            "kind": "write_failed",
            "setpoint": 0.43,
            "detail": "BadNotWritable",
        }
        first = {
            "settings": {"V2": 0.24, "V3": 0.05},
            "problems": [stuck | {"tolerance": 0.02}, locked],
        }
        assert applied(first) == [
            ("actuator_fault:V3", "raised", "warning"),
            ("actuator_fault:V6", "raised", "critical"),
        ]
        record = api.get("/api/v1/operations/history").json()["applied"]["items"][0]
        v3, v6 = record["problems"]
        assert v3 == {
            "outlet": "V3", "kind": "feedback_off", "setpoint": 0.65, "feedback": 0.05,
            "difference": pytest.approx(-0.6), "tolerance": 0.02, "detail": "",
        }  # fmt: skip
        assert v6["kind"] == "write_failed" and v6["detail"] == "BadNotWritable"
        (alarm,) = [
            a
            for a in api.get("/api/v1/alarms", params={"rule": "actuator_fault"}).json()["items"]
            if a["key"] == "actuator_fault:V6"
        ]
        assert alarm["message"] == (
            "network astlingen: V6: its setpoint could not be written (setpoint 0.43; "
            "BadNotWritable); reported by token:operator-anna at 06:01 UTC"
        )
        # only problems, no setting confirmed (the plant unreachable): taken, V6 still raised
        assert applied({"settings": {}, "problems": [locked]})[1][1] == "raised"
        # V3 back within its tolerance and named: cleared; V6 not named: open
        assert applied({"settings": {"V3": 0.65}}) == [
            ("actuator_fault:V3", "cleared", "warning"),
            ("actuator_fault:V6", "raised", "critical"),
        ]
        assert applied({"settings": {"V6": 0.43}})[1][:2] == ("actuator_fault:V6", "cleared")
        count = len(api.get("/api/v1/operations/history").json()["applied"]["items"])
        for problems, field in (
            ([stuck | {"outlet": "V9"}], "problems.0.outlet"),
            ([stuck, stuck | {"kind": "no_feedback"}], "problems.1.outlet"),
            ([{"outlet": "V3", "kind": "feedback_off", "setpoint": 0.6}], "problems.0.feedback"),
            ([stuck | {"kind": "stuck"}], "kind"),
            ([stuck | {"feedback": "nan"}], "feedback"),
            ([], "settings"),
        ):
            body = {"time": "2005-10-19T06:02:00Z", "settings": {}, "problems": problems}
            r = api.client.post("/api/v1/operations/applied", json=body, headers=api.operate)
            assert r.status_code == 422 and field in r.text, (problems, r.text)
        assert len(api.get("/api/v1/operations/history").json()["applied"]["items"]) == count
