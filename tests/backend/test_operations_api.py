"""The clock, overrides, applied settings and the history over REST; the restart gap; the
staleness of plans by issue time on the service clock."""

from __future__ import annotations

import time
from datetime import datetime, timedelta
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from backend.operations.loop import OperationsLoop
from backend.operations.rules import safe_settings
from solver.network import Network
from storage.models import AppliedSetting, Run
from tests.backend.conftest import Api
from tests.backend.ops_helpers import T0, V1, OpsApi, fills, ops_app, step


@pytest.fixture
def ops(tmp_path: Path):
    with ops_app(tmp_path) as a:
        yield a


# --- the clock --------------------------------------------------------------------------------


def test_the_wall_clock_cannot_be_set(api: Api) -> None:
    got = api.get(f"{V1}/clock").json()
    assert got["mode"] == "wall" and got["set"] is True and got["time"] is not None
    r = api.client.put(
        f"{V1}/clock", json={"time": "2005-10-19T00:00:00Z", "speed": 1.0}, headers=api.write
    )
    assert r.status_code == 409 and "wall clock" in r.json()["detail"]


def test_the_replay_clock_runs_from_the_time_it_was_set(ops: OpsApi) -> None:
    got = ops.get(f"{V1}/clock").json()
    assert got == {"mode": "replay", "time": None, "speed": None, "set": False}
    body = {"time": "2005-10-19T06:00:00", "speed": 3600.0}  # no offset: UTC
    assert ops.client.put(f"{V1}/clock", json=body, headers=ops.read).status_code == 403
    assert ops.client.put(f"{V1}/clock", json=body, headers=ops.operate).status_code == 403
    r = ops.client.put(f"{V1}/clock", json=body, headers=ops.write)
    assert r.status_code == 200 and r.json()["set"] is True
    time.sleep(0.1)
    got = ops.get(f"{V1}/clock").json()
    elapsed = (datetime.fromisoformat(got["time"]) - T0).total_seconds()
    assert 300.0 <= elapsed < 3600.0 * 5 and got["speed"] == 3600.0
    for bad in (
        {"time": "2005-10-19T06:00:00Z", "speed": 0},
        {"time": "yesterday"},
        {"time": "9999-12-31T23:59:59Z"},
    ):
        r = ops.client.put(f"{V1}/clock", json=bad, headers=ops.write)
        assert r.status_code == 422, bad


def test_observation_ages_are_measured_on_the_service_clock(ops: OpsApi) -> None:
    ops.observe(step(0), {"T1": 100.0})
    ops.observe(step(2), {"T2": 50.0})
    ops.at(step(3))  # the replay clock, 2005: a wall-clock age would be ~20 years
    got = ops.get(f"{V1}/observations/latest").json()
    assert got["now"].startswith("2005-10-19T06:15")
    assert {i["sensor"]: i["age_s"] for i in got["items"]} == {"T1": 900.0, "T2": 300.0}
    asked = ops.get(f"{V1}/observations/latest", params={"now": step(1).isoformat()}).json()
    assert {i["sensor"]: i["age_s"] for i in asked["items"]} == {"T1": 300.0}


def _post_observations(ops: OpsApi, rows: list[dict[str, object]]) -> Any:
    return ops.client.post(f"{V1}/observations", json={"observations": rows}, headers=ops.write)


def _rain(t: datetime, value: float = 1.0) -> dict[str, object]:
    return {"time": t.isoformat(), "sensor": "RG1", "quantity": "rain", "value": value}


def test_times_beyond_max_future_s_of_the_service_clock_are_refused(ops: OpsApi) -> None:
    """On the replay clock: a rain value dated a year ahead is refused with its row and field,
    and with it the whole batch; up to max_future_s (300 s) ahead is accepted; before 1970 is
    refused; applied settings are bounded the same way."""
    ops.at(step(0))
    year_ahead = step(0) + timedelta(days=365)
    r = _post_observations(
        ops, [_rain(step(0)), _rain(year_ahead), _rain(step(0) - timedelta(days=365 * 105))]
    )
    assert r.status_code == 422, r.text
    problems = {(p["row"], p["field"]): p["msg"] for p in r.json()["detail"]}
    assert set(problems) == {(2, "time"), (3, "time")}
    assert (
        "max_future_s = 300 s ahead of the service clock (2005-10-19T06:00" in problems[2, "time"]
    )
    assert "before 1970-01-01T00:00:00Z" in problems[3, "time"]
    assert ops.get(f"{V1}/observations").json()["total"] == 0  # nothing of the batch
    r = _post_observations(ops, [_rain(step(0)), _rain(step(0) + timedelta(seconds=300))])
    assert r.status_code == 200 and r.json()["stored"] == 2, r.text
    assert _post_observations(ops, [_rain(step(0) + timedelta(seconds=301))]).status_code == 422
    url = f"{V1}/operations/applied"
    body = {"time": year_ahead.isoformat(), "settings": {"V2": 1.0}, "note": ""}
    r = ops.post(url, json=body, headers=ops.operate)
    assert r.status_code == 422 and r.json()["detail"][0]["field"] == "time", r.text
    assert "max_future_s" in r.json()["detail"][0]["msg"]
    body["time"] = "1901-01-01T00:00:00Z"
    assert ops.post(url, json=body, headers=ops.operate).status_code == 422
    body["time"] = step(1).isoformat()
    assert ops.post(url, json=body, headers=ops.operate).status_code == 201
    with ops.app.state.sessions() as s:
        assert s.query(AppliedSetting).count() == 1


def test_max_past_s_bounds_old_times_when_set(tmp_path: Path) -> None:
    with ops_app(tmp_path, max_past_s=3600.0, max_future_s=0.0) as ops:
        ops.at(step(0))
        r = _post_observations(ops, [_rain(step(0) - timedelta(seconds=3601))])
        assert r.status_code == 422
        assert "max_past_s = 3600 s before the service clock" in r.json()["detail"][0]["msg"]
        r = _post_observations(ops, [_rain(step(0) - timedelta(seconds=3600)), _rain(step(0))])
        assert r.status_code == 200, r.text
        assert _post_observations(ops, [_rain(step(0) + timedelta(seconds=1))]).status_code == 422


# --- overrides ----------------------------------------------------------------------------------


def test_an_override_is_fixed_in_the_plan_and_the_settings_in_force(
    ops: OpsApi, network: Network
) -> None:
    ops.forecast(T0, level=0.6)
    ops.observe(step(0), fills(0.3, network))
    ops.at(step(0) - timedelta(seconds=60))
    body = {"outlet": "V6", "setting": 0.0, "duration_s": 600, "reason": "works at T6"}
    assert ops.post(f"{V1}/operations/overrides", json=body, headers=ops.read).status_code == 403
    r = ops.post(f"{V1}/operations/overrides", json=body, headers=ops.operate)
    assert r.status_code == 201, r.text
    ov = r.json()
    assert ov["by"] == "token:operator-anna" and ov["active"] is True
    assert ov["until"] == (step(0) + timedelta(seconds=540)).isoformat()
    # in force at once, on top of the safe rule (no step yet)
    cur = ops.current()
    assert cur["settings"]["V6"] == 0.0 and [o["id"] for o in cur["overrides"]] == [ov["id"]]
    ops.at(step(0))
    facts = ops.loop.tick()
    assert facts is not None and facts.source == "override" and facts.settings["V6"] == 0.0
    assert facts.plan is not None
    np.testing.assert_allclose([f for f in facts.plan["flows"]["V6"]], 0.0, atol=1e-7)
    with ops.app.state.sessions() as s:
        run = s.get(Run, facts.plan_id)
        assert run is not None and run.params["fixed"] == {"V6": 0.0}
    cur = ops.current()
    assert cur["source"] == "override" and cur["settings"]["V6"] == 0.0
    assert cur["inputs"]["overrides"] == {"V6": 0.0}
    # it expires: the next step after its end plans V6 again
    ops.observe(step(1), fills(0.3, network))
    ops.observe(step(2), fills(0.35, network))
    ops.at(step(1))
    assert ops.loop.tick().source == "override"  # type: ignore[union-attr]
    ops.at(step(2))
    later = ops.loop.tick()
    assert later is not None and later.source == "plan" and later.settings["V6"] > 0.0
    assert ops.current()["overrides"] == []


def test_an_override_can_be_cancelled_and_bad_ones_are_refused(
    ops: OpsApi, network: Network
) -> None:
    url = f"{V1}/operations/overrides"
    body = {"outlet": "V3", "setting": 1.0, "duration_s": 3600, "reason": "flush"}
    r = ops.post(url, json=body, headers=ops.operate)
    assert r.status_code == 409  # the replay clock is not set
    ops.at(T0)
    for bad, field in (
        ({**body, "outlet": "V9"}, "outlet"),
        ({**body, "setting": 1.5}, "setting"),
        ({**body, "duration_s": 0}, "duration_s"),
        ({**body, "reason": ""}, "reason"),
    ):
        r = ops.post(url, json=bad, headers=ops.operate)
        assert r.status_code == 422, bad
        assert any(d.get("field") == field for d in r.json()["detail"]), r.json()
    assert ops.count("overrides") == 0
    ov = ops.post(url, json=body, headers=ops.operate).json()
    assert ops.current()["settings"]["V3"] == 1.0
    assert ops.client.delete(f"{url}/{ov['id']}", headers=ops.read).status_code == 403
    r = ops.client.delete(f"{url}/{ov['id']}", headers=ops.operate)
    assert r.status_code == 200 and r.json()["cancelled_by"] == "token:operator-anna"
    assert r.json()["active"] is False
    assert ops.client.delete(f"{url}/{ov['id']}", headers=ops.operate).status_code == 409
    assert ops.client.delete(f"{url}/999", headers=ops.operate).status_code == 404
    assert ops.current()["settings"] == safe_settings(network)
    listed = ops.get(url).json()
    assert listed["total"] == 1 and listed["items"][0]["cancelled_at"] is not None


# --- applied settings -------------------------------------------------------------------------


def test_applied_settings_are_logged_with_the_token_name(ops: OpsApi) -> None:
    url = f"{V1}/operations/applied"
    body = {"time": "2005-10-19T06:05:00Z", "settings": {"V2": 1.0, "V3": 0.4}, "note": "SCADA"}
    assert ops.post(url, json=body, headers=ops.read).status_code == 403
    r = ops.post(url, json=body, headers=ops.operate)
    assert r.status_code == 201, r.text
    assert r.json()["by"] == "token:operator-anna" and r.json()["settings"] == {
        "V2": 1.0,
        "V3": 0.4,
    }
    for bad in (
        {**body, "settings": {"V9": 1.0}},
        {**body, "settings": {"V2": 2.0}},
        {**body, "settings": {}},
        {**body, "time": "soon"},
    ):
        assert ops.post(url, json=bad, headers=ops.operate).status_code == 422, bad
    with ops.app.state.sessions() as s:
        rows = s.query(AppliedSetting).all()
        assert len(rows) == 1 and rows[0].time == step(1) and rows[0].note == "SCADA"
    hist = ops.get(f"{V1}/operations/history").json()
    assert (
        hist["applied"]["total"] == 1 and hist["applied"]["items"][0]["by"] == "token:operator-anna"
    )


# --- the restart gap ----------------------------------------------------------------------------


def test_a_restart_resumes_and_the_gap_shows_in_the_history(ops: OpsApi, network: Network) -> None:
    ops.forecast(T0 - timedelta(minutes=5), steps=96)
    for k in (0, 1):
        ops.observe(step(k), fills(0.2, network))
        ops.at(step(k))
        assert ops.loop.tick() is not None
    # the service stops; four steps later a new loop (a restarted service) takes over
    again = OperationsLoop(
        ops.app.state.settings, ops.app.state.sessions, ops.app.state.networks, ops.clock
    )
    ops.at(step(6) + timedelta(seconds=5))
    cur = ops.current()
    assert cur["expired"] is True and cur["source"] == "fallback"  # expired safely meanwhile
    ops.observe(step(6), fills(0.25, network))
    facts = again.tick()
    assert facts is not None and facts.source == "plan"
    gap = (
        f"no plan from {step(2).isoformat()} to {step(6).isoformat()}: the service was not running"
    )
    assert gap in facts.warnings
    hist = ops.get(f"{V1}/operations/history").json()
    steps = hist["steps"]["items"]
    assert [s["time"] for s in steps] == [
        step(6).isoformat(),
        step(1).isoformat(),
        step(0).isoformat(),
    ]
    assert [s["missed_before"] for s in steps] == [4, 0, None]
    assert hist["gaps"] == [
        {"from": step(2).isoformat(), "to": step(6).isoformat(), "missed_steps": 4}
    ]
    assert steps[0]["source"] == "plan" and gap in steps[0]["warnings"]
    # paged
    page = ops.get(f"{V1}/operations/history", params={"limit": 1, "offset": 1}).json()
    assert page["steps"]["total"] == 3
    assert [s["time"] for s in page["steps"]["items"]] == [step(1).isoformat()]
    assert page["steps"]["items"][0]["missed_before"] == 0
    # a restart right after a step continues the estimate chain from the stored row
    third = OperationsLoop(
        ops.app.state.settings, ops.app.state.sessions, ops.app.state.networks, ops.clock
    )
    ops.observe(step(7), fills(0.25, network))
    ops.at(step(7))
    nxt = third.tick()
    assert nxt is not None and not any("not running" in w for w in nxt.warnings)


def test_a_gap_after_a_replay_clock_jump_says_the_clock_skipped_it(
    ops: OpsApi, network: Network
) -> None:
    """The same loop, running all along: the replay clock set from step 1 to step 6 skips four
    steps, and the history says so (it said the service was not running)."""
    ops.forecast(T0 - timedelta(minutes=5), steps=96)
    for k in (0, 1):
        ops.observe(step(k), fills(0.2, network))
        ops.at(step(k))
        assert ops.loop.tick() is not None
    ops.observe(step(6), fills(0.25, network))
    ops.at(step(6))
    facts = ops.loop.tick()
    assert facts is not None
    gaps = [w for w in facts.warnings if w.startswith("no plan from")]
    assert gaps == [
        f"no plan from {step(2).isoformat()} to {step(6).isoformat()}: the replay clock was set "
        "past them (PUT /api/v1/clock)"
    ]


# --- staleness by issue time on the service clock ----------------------------------------------


def test_a_fresh_plan_is_not_stale_when_an_older_forecast_arrives_later(
    ops: OpsApi, network: Network
) -> None:
    """A plan made a second ago was "stale" because an older-issued forecast arrived
    later with a higher id; and a plan's age is judged on the service clock."""
    current = ops.forecast(T0)
    ops.at(T0 + timedelta(seconds=1))
    plan = ops.post(f"{V1}/plans", json={"volumes": fills(0.1, network)}).json()
    assert plan["forecast_id"] == current and plan["stale"] is False
    late = ops.forecast(T0 - timedelta(hours=2), seed=7)
    assert late > current
    got = ops.get(f"{V1}/plans/{plan['id']}").json()
    assert got["stale"] is False and got["stale_reasons"] == []
    # the loop ignores the late one too: it plans with the newest issued
    ops.observe(T0, fills(0.1, network))
    ops.at(T0 + timedelta(seconds=2))
    facts = ops.loop.tick()
    assert facts is not None and facts.forecast_id == current
    assert ops.get(f"{V1}/plans/{facts.plan_id}").json()["stale"] is False
    # two hours later on the service clock (the wall clock has not moved): stale, made 2 h ago
    ops.at(T0 + timedelta(hours=2, seconds=1))
    got = ops.get(f"{V1}/plans/{plan['id']}").json()
    assert got["stale"] is True and got["stale_reasons"] == ["this plan was made 2.0 h ago"]


def test_overrides_and_applied_settings_through_a_session_name_the_person(ops: OpsApi) -> None:
    """A person signed in (the dashboard's session cookie and its CSRF token): the override,
    its cancellation and an applied setting are recorded as ``user:NAME``, a token's as
    ``token:NAME``, in the answers and in the history."""
    from fastapi.testclient import TestClient

    from backend.services import users

    with ops.app.state.sessions.begin() as s:
        users.add_user(s, "anna", "operate", "a long password", "cli:test")
    person = TestClient(ops.app)
    login = person.post(f"{V1}/auth/login", json={"name": "anna", "password": "a long password"})
    csrf = {"X-CSRF-Token": login.json()["csrf_token"]}
    ops.at(T0)
    url = f"{V1}/operations/overrides"
    body = {"outlet": "V3", "setting": 1.0, "duration_s": 3600, "reason": "flush"}
    ov = person.post(url, json=body, headers=csrf)
    assert ov.status_code == 201, ov.text
    assert ov.json()["by"] == "user:anna"
    gone = person.delete(f"{url}/{ov.json()['id']}", headers=csrf)
    assert gone.status_code == 200 and gone.json()["cancelled_by"] == "user:anna"
    applied = {"time": "2005-10-19T06:05:00Z", "settings": {"V2": 1.0}, "note": "by hand"}
    mine = person.post(f"{V1}/operations/applied", json=applied, headers=csrf)
    assert mine.status_code == 201 and mine.json()["by"] == "user:anna"
    gateway = ops.post(f"{V1}/operations/applied", json=applied, headers=ops.operate)
    assert gateway.json()["by"] == "token:operator-anna"
    hist = ops.get(f"{V1}/operations/history").json()
    assert sorted(a["by"] for a in hist["applied"]["items"]) == ["token:operator-anna", "user:anna"]
    assert [o["by"] for o in ops.get(url).json()["items"]] == ["user:anna"]
