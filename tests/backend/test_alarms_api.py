"""Alarms over REST: listed (filters, pages, the active ones worst first), read, acknowledged
with the operate scope (not read, not observe), 409 once cleared; the outbox's deliveries; the
dispatcher that starts with the service delivers an acknowledgement to a local receiver."""

from __future__ import annotations

import logging
import time
from collections.abc import Iterator
from datetime import datetime, timedelta
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from backend.alarms.dispatcher import Dispatcher
from backend.alarms.engine import reconcile
from backend.alarms.rules import Condition
from backend.alarms.subscriber import alarm_subscriber
from backend.alarms.webhook import verify
from backend.app import create_app
from backend.operations.clock import ReplayClock
from backend.services.tokens import create_token
from tests.backend.alarm_helpers import (
    SECRET,
    T0,
    Receiver,
    add_step,
    facts,
    plan_dict,
    receiver,
    webhook,
)
from tests.backend.conftest import make_settings

V1 = "/api/v1"


def _bearer(secret: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {secret}"}


class Ops:
    def __init__(self, client: TestClient) -> None:
        self.client = client
        with self.app.state.sessions.begin() as s:
            self.tokens = {
                scope: _bearer(create_token(s, f"{scope}-token", scope)[1])
                for scope in ("read", "observe", "operate", "write")
            }

    @property
    def app(self) -> Any:
        return self.client.app

    def step(self, k: int, **kw: Any) -> None:
        """Control step ``k`` (5 min each) through the alarm subscriber."""
        t = T0 + timedelta(minutes=5 * k)
        with self.app.state.sessions.begin() as s:
            f = facts(kw.pop("plan", plan_dict(0.1, 0.05)), time=t, step_id=add_step(s, t), **kw)
            alarm_subscriber(self.app.state.settings)(s, f)


@pytest.fixture
def hook() -> Iterator[Receiver]:
    yield from receiver()


@pytest.fixture
def ops(tmp_path: Path, hook: Receiver) -> Iterator[Ops]:
    settings = make_settings(tmp_path, targets=[webhook("ops", hook.url)])
    app = create_app(settings, start_jobs=False)
    with TestClient(app) as client:
        yield Ops(client)


def test_list_filter_and_read_alarms(ops: Ops) -> None:
    ops.step(0, fill=0.95, plan=plan_dict(0.95, 1.0))  # 6 CSOs, 6 overflows, 6 fills
    ops.step(1, fill=0.1, source="fallback", fallback_reason="the solve failed", plan=None)
    read = ops.tokens["read"]
    r = ops.client.get(f"{V1}/alarms", headers=read, params={"limit": 5})
    assert r.status_code == 200
    page = r.json()
    assert page["total"] == 19 and len(page["items"]) == 5
    assert [a["severity"] for a in page["items"]] == ["critical"] * 5  # the worst first
    assert page["items"][0]["raised_at"] == "2005-10-19T06:00:00Z"  # a spill from now
    # the step without a plan cleared the fills (judged on the state), not the plan's alarms
    states = {
        a["key"]: a["state"]
        for a in ops.client.get(f"{V1}/alarms", headers=read, params={"limit": 50}).json()["items"]
    }
    assert states["fill_high:T1"] == "cleared" and states["cso_expected:T1"] == "raised"
    cso = ops.client.get(
        f"{V1}/alarms", headers=read, params={"rule": "cso_expected", "state": "raised"}
    ).json()
    assert cso["total"] == 6 and {a["key"] for a in cso["items"]} == {
        f"cso_expected:T{i}" for i in range(1, 7)
    }
    assert (
        ops.client.get(f"{V1}/alarms", headers=read, params={"network": "other"}).json()["total"]
        == 0
    )
    bad = ops.client.get(f"{V1}/alarms", headers=read, params={"rule": "nope"})
    assert bad.status_code == 422 and bad.json()["detail"][0]["field"] == "query.rule"
    one = cso["items"][0]
    got = ops.client.get(f"{V1}/alarms/{one['id']}", headers=read).json()
    assert got == one and got["detail"]["volume_m3"] > 1.0
    assert ops.client.get(f"{V1}/alarms/999", headers=read).status_code == 404
    assert ops.client.get(f"{V1}/alarms", headers=ops.tokens["observe"]).status_code == 403
    assert ops.client.get(f"{V1}/alarms").status_code == 401


def test_acknowledge_over_rest_by_scope(ops: Ops, hook: Receiver) -> None:
    ops.step(0, fill=0.1, source="fallback", fallback_reason="expired", plan=None)
    [alarm] = ops.client.get(f"{V1}/alarms", headers=ops.tokens["read"]).json()["items"]
    url = f"{V1}/alarms/{alarm['id']}/acknowledge"
    for scope in ("read", "observe"):
        r = ops.client.post(url, headers=ops.tokens[scope], json={"note": "x"})
        assert r.status_code == 403, (scope, r.text)
    assert ops.client.post(url).status_code == 401
    r = ops.client.post(url, headers=ops.tokens["operate"], json={"note": "crew on site"})
    assert r.status_code == 200, r.text
    acked = r.json()
    assert acked["state"] == "acknowledged" and acked["acknowledged_by"] == "token:operate-token"
    assert acked["detail"]["acknowledged_note"] == "crew on site"
    assert acked["acknowledged_at"] is not None
    again = ops.client.post(url, headers=ops.tokens["write"])  # no body: fine, unchanged
    assert again.status_code == 200 and again.json()["acknowledged_by"] == "token:operate-token"
    extra = ops.client.post(url, headers=ops.tokens["operate"], json={"notes": "typo"})
    assert extra.status_code == 422
    ops.step(1, fill=0.1)  # a plan again: the fallback clears
    gone = ops.client.post(url, headers=ops.tokens["operate"])
    assert gone.status_code == 409 and "cleared at 2005-10-19 06:05:00" in gone.json()["detail"]
    assert (
        ops.client.post(f"{V1}/alarms/999/acknowledge", headers=ops.tokens["operate"]).status_code
        == 404
    )
    # the outbox: raised, acknowledged, cleared for the one target, each once
    d = ops.client.get(f"{V1}/deliveries", headers=ops.tokens["read"]).json()
    assert [x["event"] for x in d["items"]] == [
        f"alarm:{alarm['id']}:{c}" for c in ("cleared", "acknowledged", "raised")
    ]
    assert {x["status"] for x in d["items"]} == {"pending"}
    assert ops.app.state.dispatcher.deliver_due() == 3
    assert [r.json["change"] for r in hook.got] == ["raised", "acknowledged", "cleared"]
    assert all(verify(SECRET.encode(), r.body, r.headers["x-ccmpc-signature"]) for r in hook.got)
    sent = ops.client.get(
        f"{V1}/deliveries", headers=ops.tokens["read"], params={"status": "sent", "event": "alarm:"}
    ).json()
    assert sent["total"] == 3
    targets = ops.client.get(f"{V1}/deliveries/targets", headers=ops.tokens["read"]).json()
    assert targets == [
        {
            "name": "ops",
            "kind": "webhook",
            "events": ["alarms"],
            "pending": 0,
            "sent": 3,
            "failed": 0,
        }
    ]
    assert ops.client.get(f"{V1}/deliveries", headers=ops.tokens["observe"]).status_code == 403


def test_the_service_starts_the_dispatcher(tmp_path: Path, hook: Receiver) -> None:
    """With the service's threads running (no job workers), an acknowledgement made over REST
    reaches the receiver by itself."""
    settings = make_settings(
        tmp_path, workers=0, targets=[webhook("ops", hook.url)], alarms={"outbox_poll_s": 0.1}
    )
    app = create_app(settings)
    with TestClient(app) as client:
        o = Ops(client)
        o.step(0, fill=0.1, source="fallback", plan=None)
        [alarm] = client.get(f"{V1}/alarms", headers=o.tokens["read"]).json()["items"]
        r = client.post(f"{V1}/alarms/{alarm['id']}/acknowledge", headers=o.tokens["operate"])
        assert r.status_code == 200
        deadline = time.monotonic() + 20
        while len(hook.got) < 2 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert [r.json["change"] for r in hook.got] == ["raised", "acknowledged"]
        assert app.state.dispatcher.running
    assert not app.state.dispatcher.running  # stopped with the service


def test_active_alarms_are_listed_worst_first(ops: Ops) -> None:
    """GET /alarms: the active alarms (raised or acknowledged) by severity, critical first,
    then by onset (a CSO's, an expected overflow's; else when raised), then the cleared ones,
    newest first; pages cut that one order, and a state filter keeps it."""

    def cond(key: str, severity: str, onset_min: int | None = None) -> Condition:
        detail = {} if onset_min is None else {"onset": at(onset_min).isoformat()}
        return Condition(key, key.split(":")[0], severity, key, detail)  # type: ignore[arg-type]

    def at(minutes: int) -> datetime:
        return T0 + timedelta(minutes=minutes)

    steps: list[tuple[int, list[Condition], set[str]]] = [
        (0, [cond("fill_high:T1", "warning"), cond("cso_expected:T2", "critical", 40)], set()),
        (0, [cond("observation_old:T6", "warning")], set()),
        (
            5,
            [
                cond("time_to_overflow:T3", "warning", 30),
                cond("cso_expected:T4", "critical", 20),
                cond("fallback_used", "critical"),
                cond("forecast_old", "warning"),
            ],
            set(),
        ),
        (10, [cond("sensor_missing:T5", "warning")], set()),
        (15, [], {"observation_old"}),  # cleared at 06:15
        (20, [], {"sensor_missing"}),  # cleared at 06:20
    ]
    with ops.app.state.sessions.begin() as s:
        for minute, conds, clears in steps:
            reconcile(s, "astlingen", at(minute), conds, clears, add_step(s, at(minute)))
    read = ops.tokens["read"]
    every = ops.client.get(f"{V1}/alarms", headers=read).json()
    keys = [a["key"] for a in every["items"]]
    assert keys == [
        "fallback_used",  # critical, in effect since 06:05
        "cso_expected:T4",  # critical, from 06:20
        "cso_expected:T2",  # critical, from 06:40
        "fill_high:T1",  # warning, since 06:00
        "forecast_old",  # warning, since 06:05
        "time_to_overflow:T3",  # warning, from 06:30
        "sensor_missing:T5",  # cleared 06:20 (raised 06:10)
        "observation_old:T6",  # cleared 06:15 (raised 06:00)
    ]
    assert every["total"] == 8
    # acknowledged alarms stay in their place among the active ones
    t2 = every["items"][2]["id"]
    assert ops.client.post(
        f"{V1}/alarms/{t2}/acknowledge", headers=ops.tokens["operate"]
    ).is_success
    again = ops.client.get(f"{V1}/alarms", headers=read).json()["items"]
    assert [a["key"] for a in again] == keys and again[2]["state"] == "acknowledged"
    # pages cut the one order
    pages = [
        ops.client.get(f"{V1}/alarms", headers=read, params={"limit": 3, "offset": o}).json()
        for o in (0, 3, 6)
    ]
    assert [a["key"] for p in pages for a in p["items"]] == keys
    assert {p["total"] for p in pages} == {8}
    raised = ops.client.get(f"{V1}/alarms", headers=read, params={"state": "raised"}).json()
    assert [a["key"] for a in raised["items"]] == [k for k in keys[:6] if k != "cso_expected:T2"]
    cleared = ops.client.get(f"{V1}/alarms", headers=read, params={"state": "cleared"}).json()
    assert [a["key"] for a in cleared["items"]] == keys[6:] and cleared["total"] == 2
    warn = ops.client.get(f"{V1}/alarms", headers=read, params={"rule": "cso_expected"}).json()
    assert [a["key"] for a in warn["items"]] == ["cso_expected:T4", "cso_expected:T2"]


def test_an_unset_replay_clock_is_a_409_and_one_log_line(
    tmp_path: Path, hook: Receiver, caplog: pytest.LogCaptureFixture
) -> None:
    """Before a twin sets the replay clock (PUT /clock), acknowledging answers 409 saying so
    (it was a 500), and the dispatcher's watchdog says once that it waits (it logged a
    traceback every tick)."""
    ops = {"enabled": True, "clock": "replay"}
    settings = make_settings(tmp_path, targets=[webhook("ops", hook.url)], operations=ops)
    app = create_app(settings, start_jobs=False)
    with TestClient(app) as client:
        o = Ops(client)
        o.step(0, fill=0.1, source="fallback", fallback_reason="expired", plan=None)
        [alarm] = client.get(f"{V1}/alarms", headers=o.tokens["read"]).json()["items"]
        url = f"{V1}/alarms/{alarm['id']}/acknowledge"
        r = client.post(url, headers=o.tokens["operate"])
        assert r.status_code == 409, r.text
        assert r.json()["detail"] == (
            "the replay clock is not set yet: an acknowledgement is stamped with the service "
            "clock; set it first (PUT /api/v1/clock)"
        )
        clock = ReplayClock()
        d = Dispatcher(app.state.sessions, settings, now=clock.now)
        caplog.set_level(logging.DEBUG)
        for _ in range(5):
            d.tick()
        said = [r for r in caplog.records if "dispatcher" in r.getMessage()]
        assert [r.getMessage() for r in said] == [
            "alarm dispatcher: the watchdog waits for the service clock: the replay clock is "
            "not set yet (PUT /api/v1/clock)"
        ]
        assert said[0].levelno == logging.INFO and said[0].exc_info is None
        clock.set(T0)
        d.tick()  # the watch runs; a later unset clock would be said again
        assert not [r for r in caplog.records if r.levelno >= logging.ERROR]
