"""The Now page lists the active alarms as the API does: worst first (critical before warning),
then by onset, each group (active, acknowledged) in that order; an alarm that an escalation
re-opened says so, naming who had acknowledged it."""

from __future__ import annotations

from collections.abc import Iterator
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import pytest
from sqlalchemy import select

from backend.alarms.engine import acknowledge, reconcile
from backend.alarms.rules import Condition
from storage.db import make_engine, session_factory
from storage.models import Alarm
from tests.frontend.conftest import Server, dashboard_server

T0 = datetime(2026, 12, 13, 6, 0, tzinfo=UTC)


@pytest.fixture(scope="module")
def root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("now-alarm-order")


@pytest.fixture(scope="module")
def server(root: Path) -> Iterator[Server]:
    """A service of its own (no runs), its alarms written into its database."""
    with dashboard_server(root, "alarm-order") as (srv, _):
        yield srv


def at(minutes: int) -> datetime:
    return T0 + timedelta(minutes=minutes)


def cond(key: str, severity: str, onset: int | None = None) -> Condition:
    detail = {} if onset is None else {"onset": at(onset).isoformat()}
    return Condition(key, key.split(":")[0], severity, f"{key} ({severity})", detail)  # type: ignore[arg-type]


def test_the_page_lists_active_alarms_worst_first(new_tab: Any, server: Server, root: Path) -> None:
    engine = make_engine(f"sqlite:///{root / 'ccmpc.db'}")
    sessions = session_factory(engine)
    with sessions.begin() as s:
        reconcile(s, "astlingen", at(0), [cond("fill_high:T1", "warning")], set(), None)
        reconcile(
            s,
            "astlingen",
            at(5),
            [
                cond("cso_expected:T2", "critical", 40),
                cond("time_to_overflow:T3", "warning", 30),
                cond("cso_expected:T4", "critical", 20),
                cond("fallback_used", "critical"),
                cond("time_to_overflow:T5", "warning", 20),
            ],
            set(),
            None,
        )
        [old] = reconcile(s, "astlingen", at(6), [cond("forecast_old", "warning")], set(), None)
        acknowledge(s, old.alarm.id, "operator-1", at(7))
        # time_to_overflow:T5, acknowledged, turns critical: re-opened by the escalation
        t5 = next(a for a in s.scalars(select(Alarm)) if a.key == "time_to_overflow:T5")
        acknowledge(s, t5.id, "operator-2", at(7))
        [up] = reconcile(
            s, "astlingen", at(8), [cond("time_to_overflow:T5", "critical", 15)], set(), None
        )
        assert up.change == "escalated" and up.reopened
    engine.dispose()
    page = new_tab("read").open("#/now")
    page.wait_for_selector("#alarms-active li")
    active = [li.get_attribute("data-key") for li in page.locator("#alarms-active li").all()]
    assert active == [
        "fallback_used",  # critical, in effect since 06:05
        "time_to_overflow:T5",  # critical, from 06:15
        "cso_expected:T4",  # critical, from 06:20
        "cso_expected:T2",  # critical, from 06:40
        "fill_high:T1",  # warning, since 06:00
        "time_to_overflow:T3",  # warning, from 06:30
    ]
    acked = [li.get_attribute("data-key") for li in page.locator("#alarms-acknowledged li").all()]
    assert acked == ["forecast_old"]
    t5 = page.locator("#alarms-active li[data-key='time_to_overflow:T5']")
    assert "(acknowledged before by operator-2)" in t5.inner_text()
    assert t5.locator("button.ack").count() == 0  # a read token
