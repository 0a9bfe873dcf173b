"""The alarm rules on hand-made step facts with real astlingen plans, and the [alarms] and
[[targets]] settings."""

from __future__ import annotations

from dataclasses import replace
from datetime import timedelta
from pathlib import Path

import pytest
from pydantic import ValidationError

from backend.alarms.rules import (
    PLAN_RULES,
    RULES,
    WATCH_ONLY,
    Condition,
    evaluate,
    evaluated,
    loop_not_running,
    minutes,
)
from backend.config import Settings, load_settings
from backend.config.alarms import AlarmSettings, EmailTarget, WebhookTarget
from backend.config.operations import OperationsSettings
from backend.operations.facts import TankState
from tests.backend.alarm_helpers import T0, astlingen, facts, plan_dict

RULES_DEFAULT = AlarmSettings()


def by_key(conds: list[Condition]) -> dict[str, Condition]:
    keys = [c.key for c in conds]
    assert len(keys) == len(set(keys)), keys  # one condition per key
    return {c.key: c for c in conds}


def test_a_quiet_step_raises_nothing() -> None:
    assert evaluate(facts(plan_dict(0.1, 0.05), fill=0.1), RULES_DEFAULT) == []


def test_cso_expected_per_tank_with_volume_and_onset() -> None:
    plan = plan_dict(0.3, 0.2)
    got = by_key(evaluate(facts(plan, fill=0.3), RULES_DEFAULT))
    cso = {k: c for k, c in got.items() if c.rule == "cso_expected"}
    dt = plan["dt"]
    for tank, rates in plan["overflow"].items():
        volume = sum(rates) * dt
        key = f"cso_expected:{tank}"
        if volume <= 1.0:
            assert key not in cso
            continue
        c = cso[key]
        k = next(i for i, q in enumerate(rates) if q * dt > 1e-3)
        onset = T0 + timedelta(seconds=k * dt)
        assert c.severity == "critical"
        assert c.detail["volume_m3"] == pytest.approx(volume, abs=1e-3)
        assert c.detail["onset"] == onset.isoformat()
        assert c.message == (
            f"tank {tank}: CSO of {volume:,.0f} m3 expected from {onset:%H:%M} UTC (in {k * 5} min)"
        )
    assert {"cso_expected:T4", "cso_expected:T5"} <= set(cso)  # this plan spills there
    # a higher threshold than the spill: no alarm
    high = RULES_DEFAULT.model_copy(update={"cso_expected_m3": 1000.0})
    assert not [c for c in evaluate(facts(plan, fill=0.3), high) if c.rule == "cso_expected"]


def test_a_spill_in_the_first_interval_is_expected_now() -> None:
    got = by_key(evaluate(facts(plan_dict(0.95, 1.0), fill=0.95), RULES_DEFAULT))
    assert got["cso_expected:T2"].message.endswith("expected now")
    assert got["cso_expected:T2"].detail["onset_in_s"] == 0.0


def test_time_to_overflow_expected_and_its_quantile() -> None:
    """Per tank, the plan's times to overflow (backend.operations.overflow, the one definition)
    against the threshold: "critical" where the expected volume reaches the top in time,
    "warning" where only its gamma-quantile does, nothing otherwise; a storm plan has both."""
    from backend.operations.overflow import time_to_overflow

    plan = plan_dict(0.3, 0.2)
    ttf = time_to_overflow(plan, T0, T0)
    for threshold in (3300.0, 1600.0):
        rules = RULES_DEFAULT.model_copy(update={"time_to_overflow_s": threshold})
        got = by_key(evaluate(facts(plan, fill=0.3), rules))
        levels = []
        for tank, t in ttf.items():
            c = got.get(f"time_to_overflow:{tank}")
            exp, up = t["expected"], t["upper"]
            if exp is not None and exp < threshold:
                assert c is not None and c.severity == "critical", tank
                assert c.message == f"tank {tank} at 30 %: overflow expected in {minutes(exp)}"
            elif up is not None and up < threshold:
                assert c is not None and c.severity == "warning", tank
                assert c.message == (
                    f"tank {tank} at 30 %: overflow possible in {minutes(up)} (90 % quantile)"
                )
            else:
                assert c is None, tank
                continue
            assert c.detail["expected_s"] == exp and c.detail["upper_s"] == up
            levels.append(c.severity)
        if threshold == 3300.0:
            assert {"critical", "warning"} <= set(levels)  # the storm plan has both kinds


def test_fill_high_from_the_state_now() -> None:
    plan = plan_dict(0.1, 0.05)
    st = facts(plan, fill=0.1)
    t3 = astlingen().tank("T3").max_volume
    st = replace(st, state=st.state | {"T3": TankState(0.93 * t3, "estimated", None, None)})
    got = by_key(evaluate(st, RULES_DEFAULT))
    assert got["fill_high:T3"].message == "tank T3 at 93 % (estimated) (limit 90 %)"
    assert got["fill_high:T3"].severity == "warning"
    assert not [k for k in got if k.startswith("fill_high:") and k != "fill_high:T3"]
    assert "fill_high:T3" not in by_key(
        evaluate(st, RULES_DEFAULT.model_copy(update={"fill_pct": 95.0}))
    )


def test_a_half_percent_rounds_up_as_on_the_page() -> None:
    """A fill of exactly 92.5 % is "93 %" in the alarm, as the Now page's Math.round shows it
    (Python's round gave 92); 150 s is "3 min"."""
    st = facts(plan_dict(0.1, 0.05), fill=0.1)
    t3 = astlingen().tank("T3").max_volume
    st = replace(st, state=st.state | {"T3": TankState(0.925 * t3, "observed", None, None)})
    assert by_key(evaluate(st, RULES_DEFAULT))["fill_high:T3"].message.startswith("tank T3 at 93 %")
    assert minutes(150.0) == "3 min" and minutes(90.0) == "2 min"


def test_old_and_missing_observations() -> None:
    plan = plan_dict(0.1, 0.05)
    base = facts(plan, fill=0.1)
    old = TankState(70.0, "estimated", T0 - timedelta(minutes=25), 1500.0)
    never = TankState(80.0, "estimated", None, None)
    aging = TankState(90.0, "observed", T0 - timedelta(minutes=20), 1200.0)
    st = replace(base, state=base.state | {"T1": old, "T2": never, "T4": aging})
    got = by_key(evaluate(st, RULES_DEFAULT))
    assert (
        got["observation_old:T1"].message
        == "tank T1: newest level is 25 min old (limit 15 min); the plan uses an estimate"
    )
    assert (
        got["sensor_missing:T2"].message == "tank T2: no level received; the plan uses an estimate"
    )
    assert got["observation_old:T4"].message == "tank T4: newest level is 20 min old (limit 15 min)"
    assert {k for k in got if k.split(":")[0] in ("observation_old", "sensor_missing")} == {
        "observation_old:T1",
        "sensor_missing:T2",
        "observation_old:T4",
    }
    # the alarm's own age, when set, wins over the loop's
    lax = RULES_DEFAULT.model_copy(update={"observation_max_age_s": 1300.0})
    assert "observation_old:T4" not in by_key(evaluate(st, lax))
    assert "observation_old:T1" in by_key(evaluate(st, lax))  # still estimated


def test_forecast_old_and_missing() -> None:
    plan = plan_dict(0.1, 0.05)
    assert not by_key(evaluate(facts(plan, fill=0.1, forecast_age_s=3500.0), RULES_DEFAULT))
    old = by_key(evaluate(facts(plan, fill=0.1, forecast_age_s=4500.0), RULES_DEFAULT))
    assert old["forecast_old"].message == "the newest forecast is 1 h 15 min old (limit 1 h 00 min)"
    none = by_key(
        evaluate(facts(None, fill=0.1, forecast_id=None, forecast_age_s=None), RULES_DEFAULT)
    )
    assert none["forecast_old"].message == "no forecast for the horizon"
    # the operations' age is the default; resolved() fills it in
    ops = OperationsSettings(forecast_max_age_s=600.0)
    rules = RULES_DEFAULT.resolved(ops)
    assert rules.forecast_max_age_s == 600.0 and rules.observation_max_age_s == 900.0
    assert "forecast_old" in by_key(evaluate(facts(plan, fill=0.1, forecast_age_s=700.0), rules))


def test_fallback_used_and_what_is_judged_without_a_plan() -> None:
    st = facts(None, fill=0.1, source="fallback", fallback_reason="the solve failed")
    got = by_key(evaluate(st, RULES_DEFAULT))
    assert got["fallback_used"].severity == "critical"
    assert got["fallback_used"].message == "the safe rule (base case) is in force: the solve failed"
    # no plan: its alarms neither raise nor clear (nor the watchdog's gateway_silent, nor
    # forecast_bias without a learned uncertainty)
    paper = {"forecast_bias"}
    assert evaluated(st) == set(RULES) - PLAN_RULES - WATCH_ONLY - paper
    failed = plan_dict(0.1, 0.05) | {"fallback": True}
    assert evaluated(facts(failed)) == set(RULES) - PLAN_RULES - WATCH_ONLY - paper
    assert evaluated(facts(plan_dict(0.1, 0.05))) == set(RULES) - WATCH_ONLY - paper


def test_loop_not_running_watch() -> None:
    rules = RULES_DEFAULT
    assert loop_not_running("astlingen", T0, T0 - timedelta(minutes=15), T0, rules) is None
    c = loop_not_running("astlingen", T0, T0 - timedelta(minutes=16), T0, rules)
    assert c is not None and c.key == "loop_not_running" and c.severity == "critical"
    assert c.message == (
        "network astlingen: the operations loop made no step for 16 min "
        "(last step 2005-10-19 05:44)"
    )
    never = loop_not_running("astlingen", T0, None, T0 - timedelta(hours=2), rules)
    assert never is not None and never.message.endswith("for 2 h 00 min (no step yet)")


def test_minutes() -> None:
    assert [minutes(s) for s in (0, -5, 20, 60, 1500, 3600, 7500)] == [
        "now",
        "now",
        "1 min",
        "1 min",
        "25 min",
        "1 h 00 min",
        "2 h 05 min",
    ]


# --- settings -------------------------------------------------------------------------------


TOML = """
[alarms]
fill_pct = 85
time_to_overflow_s = 1200

[[targets]]
kind = "webhook"
name = "scada"
url = "https://scada.example.org/ccmpc"
secret_env = "CCMPC_TEST_HOOK_SECRET"
events = ["alarms", "settings"]

[[targets]]
kind = "email"
name = "on-call"
host = "smtp.example.org"
port = 465
security = "ssl"
username = "ccmpc"
password_env = "CCMPC_TEST_SMTP_PASSWORD"
sender = "ccmpc@example.org"
to = ["a@example.org", "b@example.org"]
"""


def test_targets_from_toml_with_secrets_from_the_environment(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    cfg = tmp_path / "ccmpc.toml"
    cfg.write_text(TOML, encoding="utf-8")
    monkeypatch.setenv("CCMPC_TEST_HOOK_SECRET", "hook-key")
    monkeypatch.setenv("CCMPC_TEST_SMTP_PASSWORD", "smtp-pw")
    s = load_settings(cfg)
    assert s.alarms.fill_pct == 85 and s.alarms.cso_expected_m3 == 1.0
    hook, mail = s.targets
    assert isinstance(hook, WebhookTarget) and hook.key == b"hook-key"
    assert hook.wants("settings") and hook.wants("alarms")
    assert isinstance(mail, EmailTarget) and mail.password is not None
    assert mail.password.get_secret_value() == "smtp-pw" and not mail.wants("settings")
    assert "smtp-pw" not in repr(s) and "hook-key" not in repr(s)
    monkeypatch.delenv("CCMPC_TEST_SMTP_PASSWORD")
    with pytest.raises(ValidationError, match="password_env names 'CCMPC_TEST_SMTP_PASSWORD'"):
        load_settings(cfg)


@pytest.mark.parametrize(
    ("target", "error"),
    [
        ({"kind": "webhook", "name": "a", "url": "https://x.example"}, "needs its signing secret"),
        ({"kind": "webhook", "name": "a", "url": "ftp://x", "secret": "k"}, "http:// or https://"),
        (
            {"kind": "webhook", "name": "a", "url": "http://x", "secret": "k", "secret_env": "E"},
            "give secret or secret_env, not both",
        ),
        (
            {
                "kind": "email",
                "name": "m",
                "host": "h",
                "sender": "s@x",
                "to": ["t@x"],
                "events": ["settings"],
            },
            "events.0",
        ),
        (
            {"kind": "email", "name": "m", "host": "h", "sender": "s@x", "to": ["nobody"]},
            "'nobody' is not an e-mail address",
        ),
        ({"kind": "mqtt", "name": "q"}, "does not match any of the expected tags"),
    ],
)
def test_bad_targets_are_refused_naming_the_problem(target: dict[str, object], error: str) -> None:
    with pytest.raises(ValidationError, match=error):
        Settings(targets=[target])


def test_target_names_are_unique() -> None:
    t = {"kind": "webhook", "name": "a", "url": "https://x", "secret": "k"}
    with pytest.raises(ValidationError, match="targets: 'a' named more than once"):
        Settings(targets=[t, t])
