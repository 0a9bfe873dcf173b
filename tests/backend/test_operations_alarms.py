"""The whole chain of live operations in one service: the operations loop plans from posted levels,
a tank's sensor falls silent, the plan uses the estimate, flags it, and an alarm is raised, then
cleared when the sensor returns; each change reaches a local webhook receiver (signed) and a
local SMTP server (aiosmtpd) exactly once."""

from __future__ import annotations

import hashlib
import hmac
import socket
from collections.abc import Iterator
from datetime import timedelta
from pathlib import Path

import pytest
from aiosmtpd.controller import Controller

from solver.network import Network, load_network
from storage.models import Alarm, Delivery
from tests.backend.alarm_helpers import SECRET, Receiver, receiver, webhook
from tests.backend.ops_helpers import T0, V1, fills, ops_app, step
from tests.backend.test_alarms_delivery import Inbox


@pytest.fixture(scope="module")
def network() -> Network:
    return load_network("astlingen")


@pytest.fixture
def hook() -> Iterator[Receiver]:
    yield from receiver()


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def test_a_silent_sensor_raises_an_alarm_delivered_once_and_cleared(
    tmp_path: Path, network: Network, hook: Receiver
) -> None:
    inbox = Inbox()
    port = _free_port()
    smtp = Controller(inbox, hostname="127.0.0.1", port=port)
    smtp.start()
    mail = {
        "kind": "email",
        "name": "on-call",
        "host": "127.0.0.1",
        "port": port,
        "security": "none",
        "sender": "ccmpc@example.org",
        "to": ["duty@example.org"],
        "timeout_s": 5,
    }
    targets = [webhook("scada", hook.url, events=["alarms"]), mail]
    try:
        with ops_app(tmp_path, observation_max_age_s=200.0, targets=targets) as ops:
            dispatcher = ops.app.state.dispatcher
            ops.forecast(T0 - timedelta(minutes=30), level=0.2)
            others = {t.name: 0.3 * t.max_volume for t in network.tanks if t.name != "T3"}
            ops.observe(step(0), fills(0.3, network))
            ops.at(step(0))
            assert ops.loop.tick() is not None
            for k in (1, 2, 3):  # T3 silent for three steps: one alarm, not three
                ops.observe(step(k), others)
                ops.at(step(k) + timedelta(seconds=31))  # past the grace
                facts = ops.loop.tick()
                assert facts is not None and facts.estimated == ["T3"]
                dispatcher.deliver_due()
            current = ops.current()
            assert current["state"]["T3"]["source"] == "estimated"
            active = ops.get(f"{V1}/alarms", params={"state": "raised"}).json()["items"]
            t3 = [a for a in active if a["key"].endswith(":T3")]
            assert len(t3) == 1 and t3[0]["rule"] in ("observation_old", "sensor_missing")
            key = t3[0]["key"]
            # the sensor returns: the alarm clears, and that is delivered once too
            ops.observe(step(4), fills(0.3, network))
            ops.at(step(4))
            assert ops.loop.tick().estimated == []
            dispatcher.deliver_due()
            assert dispatcher.deliver_due() == 0
            with ops.app.state.sessions() as s:
                alarms = [a for a in s.query(Alarm).all() if a.key == key]
                assert [a.state for a in alarms] == ["cleared"]
                rows = [
                    d
                    for d in s.query(Delivery).all()
                    if d.event.startswith(f"alarm:{alarms[0].id}:")
                ]
            assert sorted((d.target, d.event.rsplit(":", 1)[1], d.status) for d in rows) == [
                ("on-call", "cleared", "sent"),
                ("on-call", "raised", "sent"),
                ("scada", "cleared", "sent"),
                ("scada", "raised", "sent"),
            ]
    finally:
        smtp.stop()
    # the webhook got each change of this alarm once, signed with the target's secret
    mine = [r for r in hook.ok if r.json.get("alarm", {}).get("key") == key]
    assert [r.json["change"] for r in mine] == ["raised", "cleared"]
    for r in mine:
        sig = hmac.new(SECRET.encode(), r.body, hashlib.sha256).hexdigest()
        assert r.headers["x-ccmpc-signature"] == f"sha256={sig}"
    mails = [m for _, m in inbox.messages if "T3" in str(m["Subject"])]
    assert len(mails) == 2 and str(mails[1]["Subject"]).count("cleared") == 1
