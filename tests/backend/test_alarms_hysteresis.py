"""Hysteresis: an open alarm of a threshold rule (fill_high, cso_expected, time_to_overflow)
clears only once its value is beyond the threshold by the rule's deadband (``[alarms]
fill_deadband_pct``, ``cso_deadband_m3``, ``time_to_overflow_deadband_s``); a closed one is
raised only past the threshold itself."""

from __future__ import annotations

from dataclasses import replace
from datetime import timedelta
from pathlib import Path
from typing import Any

import pytest
from pydantic import ValidationError
from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from backend.alarms.rules import evaluate
from backend.alarms.subscriber import Subscriber, alarm_subscriber
from backend.config import Settings
from backend.config.alarms import AlarmSettings
from backend.operations.facts import TankState
from storage.models import Alarm
from tests.backend.alarm_helpers import (
    T0,
    add_step,
    astlingen,
    cso_plan,
    database,
    facts,
    reach_plan,
    step_at,
)


def _fill(on_step: Subscriber, sessions: sessionmaker[Session], k: int, pct: float) -> None:
    """Step ``k`` with T1 observed at ``pct`` % (the others at 10 %), a quiet plan."""
    top = astlingen().tank("T1").max_volume
    plan = reach_plan(step_at(k), "T1", expected=None, upper=None)
    base = facts(plan, fill=0.1, time=step_at(k))
    state = base.state | {"T1": TankState(pct / 100.0 * top, "observed", step_at(k), 0.0)}
    with sessions.begin() as s:
        on_step(s, replace(base, state=state, step_id=add_step(s, step_at(k))))


def test_fill_high_clears_only_below_the_limit_minus_the_deadband(tmp_path: Path) -> None:
    """fill_high:T1 at 95 %: at exactly 90 % it holds (it cleared there before), at 85.5 %
    too; at 84.5 % it clears; 88 % raises nothing; 97.5 % raises a new alarm."""
    sessions = database(tmp_path)
    on_step = alarm_subscriber(Settings(database=tmp_path / "alarms.db"))
    fills = [95.0, 90.0, 85.5, 84.5, 88.0, 97.5]
    states = []
    for k, pct in enumerate(fills):
        _fill(on_step, sessions, k, pct)
        with sessions() as s:
            rows = s.scalars(select(Alarm).where(Alarm.key == "fill_high:T1").order_by(Alarm.id))
            states.append([a.state for a in rows])
    assert states == [
        ["raised"],
        ["raised"],
        ["raised"],
        ["cleared"],
        ["cleared"],
        ["cleared", "raised"],
    ]


def test_the_deadbands_in_the_rules() -> None:
    """Each threshold rule with its alarm open (``open_``) holds within its deadband and
    clears beyond it; closed, it raises only past the threshold."""
    rules = AlarmSettings()
    top = astlingen().tank("T1").max_volume

    def keys(f: Any, open_: dict[str, str] | None = None, r: AlarmSettings = rules) -> set[str]:
        return {c.key for c in evaluate(f, r, open_)}

    def at_fill(pct: float) -> Any:
        base = facts(reach_plan(T0, "T1", expected=None, upper=None), fill=0.1)
        return replace(
            base, state=base.state | {"T1": TankState(pct / 100 * top, "observed", T0, 0.0)}
        )

    held = {"fill_high:T1": "warning"}
    assert "fill_high:T1" not in keys(at_fill(90.0))
    assert "fill_high:T1" in keys(at_fill(90.0), held)
    assert "fill_high:T1" in keys(at_fill(85.0), held)  # "below" the limit minus the band
    assert "fill_high:T1" not in keys(at_fill(84.9), held)
    tight = AlarmSettings(fill_deadband_pct=1.0)
    assert "fill_high:T1" not in keys(at_fill(88.9), held, tight)

    # cso_expected: the band is half the threshold unless set
    def cso(volume: float) -> Any:
        return facts(cso_plan(T0, "T1", volume, T0 + timedelta(minutes=30)), fill=0.1)

    c_held = {"cso_expected:T1": "critical"}
    assert "cso_expected:T1" not in keys(cso(0.8))
    assert "cso_expected:T1" in keys(cso(0.8), c_held)
    assert "cso_expected:T1" in keys(cso(0.5), c_held)
    assert "cso_expected:T1" not in keys(cso(0.49), c_held)
    assert "cso_expected:T1" not in keys(cso(0.8), c_held, AlarmSettings(cso_deadband_m3=0.1))

    # time_to_overflow: 1800 s and a 300 s band; a critical one stays critical in the band
    def ttf(expected: int | None, upper: int | None) -> Any:
        return facts(reach_plan(T0, "T1", expected=expected, upper=upper), fill=0.1)

    def sev(f: Any, open_: dict[str, str] | None = None) -> str | None:
        got = [c for c in evaluate(f, rules, open_) if c.key == "time_to_overflow:T1"]
        return got[0].severity if got else None

    assert sev(ttf(None, 6)) is None  # 30 min: not sooner than the threshold
    assert sev(ttf(None, 6), {"time_to_overflow:T1": "warning"}) == "warning"
    assert sev(ttf(None, 7), {"time_to_overflow:T1": "warning"}) is None  # 35 min: beyond
    assert sev(ttf(6, 5)) == "warning"
    assert sev(ttf(6, 5), {"time_to_overflow:T1": "critical"}) == "critical"
    assert sev(ttf(7, 5), {"time_to_overflow:T1": "critical"}) == "warning"
    assert sev(ttf(5, 4), {"time_to_overflow:T1": "warning"}) == "critical"
    onset = [c for c in evaluate(ttf(5, 4), rules) if c.rule == "time_to_overflow"][0]
    assert onset.detail["onset"] == (T0 + timedelta(minutes=25)).isoformat()
    assert onset.detail["clears_at_s"] == 2100.0


@pytest.mark.parametrize(
    ("alarms", "error"),
    [
        ({"fill_pct": 90, "fill_deadband_pct": 90}, "fill_deadband_pct \\(90\\) must be below"),
        ({"cso_expected_m3": 1, "cso_deadband_m3": 1}, "cso_deadband_m3 \\(1\\) must be below"),
    ],
)
def test_deadbands_that_would_never_clear_are_refused(alarms: dict[str, float], error: str) -> None:
    with pytest.raises(ValidationError, match=error):
        AlarmSettings(**alarms)
