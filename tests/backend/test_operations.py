"""The operations loop on a replay clock: one plan per control step from the newest
observations (or the estimate) and the newest covering forecast; the safe rule when it cannot
plan; the settings in force and their expiry."""

from __future__ import annotations

from datetime import timedelta
from pathlib import Path

import numpy as np
import pytest

from backend.operations.facts import StepFacts
from backend.operations.loop import OperationsLoop
from backend.operations.rules import boundary, safe_settings
from solver.controllers import PlanControllers, plan_controller, state_vector
from solver.forecast import ForecastWindow
from solver.network import Network
from storage.models import OperationStep, Run
from tests.backend.ops_helpers import DT, HORIZON, T0, V1, OpsApi, fills, ops_app, step


@pytest.fixture
def ops(tmp_path: Path):
    with ops_app(tmp_path) as a:
        yield a


def _steps(api: OpsApi) -> list[OperationStep]:
    with api.app.state.sessions() as s:
        return list(s.query(OperationStep).order_by(OperationStep.time))


def test_the_grid_is_epoch_multiples_of_dt() -> None:
    assert boundary(T0 + timedelta(seconds=299.9), DT) == T0
    assert boundary(T0 + timedelta(seconds=300), DT) == T0 + timedelta(seconds=300)
    assert boundary(T0 - timedelta(seconds=0.1), DT) == T0 - timedelta(seconds=300)


def test_nothing_happens_before_the_replay_clock_is_set(ops: OpsApi) -> None:
    assert ops.loop.tick() is None
    cur = ops.current()
    assert cur["source"] == "fallback" and cur["expired"] is True and cur["step_id"] is None
    assert cur["settings"] == safe_settings(ops.loop.network)


def test_one_plan_per_step_from_the_newest_observation(ops: OpsApi, network: Network) -> None:
    fc = ops.forecast(T0 - timedelta(hours=1))
    ops.observe(step(-1), fills(0.1, network))
    ops.observe(step(0), fills(0.4, network))  # newer: this one counts
    ops.at(step(0) + timedelta(seconds=5))
    facts = ops.loop.tick()
    assert facts is not None and facts.time == step(0)
    assert facts.source == "plan" and facts.forecast_id == fc and facts.fallback_reason is None
    assert facts.valid_until == step(2)  # valid_steps = 2
    assert facts.forecast_age_s == pytest.approx(3600.0)
    for name, st in facts.state.items():
        assert st.source == "observed" and st.age_s == 0.0
        assert st.volume == pytest.approx(0.4 * network.tank(name).max_volume)
    assert ops.loop.tick() is None  # once per step
    ops.at(step(0) + timedelta(seconds=250))
    assert ops.loop.tick() is None
    rows = _steps(ops)
    assert len(rows) == 1
    with ops.app.state.sessions() as s:
        plan = s.get(Run, rows[0].plan_id)
        assert plan is not None and plan.kind == "plan" and plan.params["origin"] == "operations"
        assert plan.result["time"] == step(0).isoformat()
        assert plan.result["volumes"]["T3"][0] == pytest.approx(facts.state["T3"].volume)
    assert rows[0].inputs["forecast_id"] == fc and rows[0].inputs["horizon"] == HORIZON
    assert rows[0].inputs["observation_ages"] == {t: 0.0 for t in facts.state}
    # the next step, from its own observations
    ops.observe(step(1), fills(0.5, network))
    ops.at(step(1) + timedelta(seconds=1))
    second = ops.loop.tick()
    assert second is not None and second.time == step(1)
    assert len(_steps(ops)) == 2


def test_depths_are_converted_with_the_storage_curve(ops: OpsApi, network: Network) -> None:
    ops.forecast(T0)
    ops.observe(step(0), {t.name: 1.0 for t in network.tanks}, quantity="depth")
    ops.at(step(0))
    facts = ops.loop.tick()
    assert facts is not None
    for name, st in facts.state.items():
        assert st.volume == pytest.approx(network.tank(name).volume(1.0))


def test_a_step_waits_for_its_observations_within_the_grace(ops: OpsApi, network: Network) -> None:
    ops.forecast(T0 - timedelta(hours=1))
    ops.observe(step(-1), fills(0.2, network))  # last step's: young enough, but before t_k
    ops.at(step(0) + timedelta(seconds=10))
    assert ops.loop.tick() is None  # waiting: 10 s < grace 30 s
    ops.observe(step(0), {t.name: 0.3 * t.max_volume for t in network.tanks[:5]})  # not T6
    assert ops.loop.tick() is None
    ops.at(step(0) + timedelta(seconds=31))
    facts = ops.loop.tick()
    assert facts is not None and facts.source == "plan"
    assert facts.state["T6"].source == "observed" and facts.state["T6"].age_s == 300.0
    assert facts.state["T1"].volume == pytest.approx(0.3 * network.tank("T1").max_volume)
    assert any("from T6 within the grace" in w for w in facts.warnings)


def test_all_observations_in_make_the_step_at_once(ops: OpsApi, network: Network) -> None:
    ops.forecast(T0)
    ops.at(step(0) + timedelta(seconds=1))
    assert ops.loop.tick() is None
    ops.observe(step(0), fills(0.2, network))
    assert ops.loop.tick() is not None  # no need to wait out the grace


def test_a_silent_sensor_is_estimated_and_flagged(tmp_path: Path, network: Network) -> None:
    with ops_app(tmp_path, observation_max_age_s=200.0) as ops:
        ops.forecast(T0 - timedelta(minutes=30), level=0.5)
        ops.observe(step(0), fills(0.3, network))
        ops.at(step(0))
        first = ops.loop.tick()
        assert first is not None and first.estimated == []
        predicted = _steps(ops)[0].inputs["predicted"]
        others = {t.name: 0.35 * t.max_volume for t in network.tanks if t.name != "T3"}
        ops.observe(step(1), others)  # T3 is silent
        ops.at(step(1) + timedelta(seconds=31))
        second = ops.loop.tick()
        assert second is not None and second.estimated == ["T3"]
        assert second.source == "plan"
        t3 = second.state["T3"]
        assert t3.volume == pytest.approx(predicted["T3"])
        assert t3.time == step(0) and t3.age_s == 300.0
        assert any(w.startswith("T3: no observation within 200 s") for w in second.warnings)
        row = _steps(ops)[1]
        assert row.state["T3"]["source"] == "estimated" and row.inputs["estimated"] == ["T3"]
        # still silent: the estimate is chained from the previous step's prediction
        ops.observe(step(2), others)
        ops.at(step(2) + timedelta(seconds=31))
        third = ops.loop.tick()
        assert third is not None and third.estimated == ["T3"]
        assert third.state["T3"].volume == pytest.approx(row.inputs["predicted"]["T3"])
        assert third.state["T3"].age_s == 600.0
        # the plan made from an estimate is stale and says why
        got = ops.get(f"{V1}/plans/{third.plan_id}").json()
        assert "the state of T3 was an estimate, not an observation" in got["stale_reasons"]
        # the sensor returns
        ops.observe(step(3), fills(0.4, network))
        ops.at(step(3))
        fourth = ops.loop.tick()
        assert fourth is not None and fourth.estimated == []


def test_a_tank_never_observed_falls_back_and_says_why(tmp_path: Path, network: Network) -> None:
    with ops_app(tmp_path) as ops:
        ops.forecast(T0)
        ops.observe(step(0), {t.name: 100.0 for t in network.tanks if t.name != "T5"})
        ops.at(step(0) + timedelta(seconds=31))
        facts = ops.loop.tick()
        assert facts is not None and facts.source == "fallback" and facts.plan_id is None
        assert facts.fallback_reason is not None and "T5" in facts.fallback_reason
        assert facts.settings == safe_settings(network)


def test_no_covering_forecast_falls_back(ops: OpsApi, network: Network) -> None:
    ops.forecast(step(1))  # issued after the step: must not be used
    ops.forecast(T0 - timedelta(hours=10), steps=24)  # ended two hours before the step
    ops.observe(step(0), fills(0.2, network))
    ops.at(step(0))
    facts = ops.loop.tick()
    assert facts is not None and facts.source == "fallback" and facts.forecast_id is None
    assert facts.fallback_reason is not None and "no inflow forecast" in facts.fallback_reason
    assert facts.settings == safe_settings(network) and network.bc_settings
    assert any(w.startswith("safe rule in force") for w in facts.warnings)
    cur = ops.current()
    assert cur["source"] == "fallback" and cur["expired"] is False
    assert cur["inputs"]["fallback_reason"] == facts.fallback_reason
    # the next step sees the forecast issued at its start
    ops.observe(step(1), fills(0.2, network))
    ops.at(step(1))
    nxt = ops.loop.tick()
    assert nxt is not None and nxt.source == "plan" and nxt.forecast_age_s == 0.0


def test_current_expires_into_the_safe_rule(ops: OpsApi, network: Network) -> None:
    ops.forecast(T0, level=1.0)
    ops.observe(step(0), fills(0.7, network))
    ops.at(step(0) + timedelta(seconds=3))
    facts = ops.loop.tick()
    assert facts is not None
    cur = ops.current()
    assert cur["source"] == "plan" and cur["expired"] is False
    assert cur["settings"] == facts.settings and cur["step_id"] == facts.step_id
    assert cur["valid_until"] == step(2).isoformat() and cur["plan_id"] == facts.plan_id
    assert cur["state"]["T1"]["source"] == "observed"
    ops.at(step(2))  # no new step: the settings expire
    cur = ops.current()
    assert cur["expired"] is True and cur["source"] == "fallback"
    assert cur["settings"] == safe_settings(network) != facts.settings
    assert any("expired" in w for w in cur["warnings"])


def test_subscribers_hear_of_each_step_after_it_is_stored(ops: OpsApi, network: Network) -> None:
    heard: list[tuple[int, int]] = []

    def broken(session: object, facts: StepFacts) -> None:
        raise RuntimeError("a broken subscriber")

    def count(session: object, facts: StepFacts) -> None:
        from sqlalchemy.orm import Session

        assert isinstance(session, Session)
        row = session.get(OperationStep, facts.step_id)
        assert row is not None  # committed before the subscribers are called
        heard.append((facts.step_id, len(facts.settings)))

    ops.app.state.step_subscribers.extend([broken, count])
    ops.forecast(T0)
    ops.observe(step(0), fills(0.2, network))
    ops.at(step(0))
    facts = ops.loop.tick()
    assert facts is not None and facts.plan is not None
    assert heard == [(facts.step_id, 4)]
    assert facts.plan["plan_id"] == facts.plan_id and facts.plan["time"] == step(0).isoformat()


def test_the_loop_is_the_closed_loop_controller(ops: OpsApi, network: Network) -> None:
    """Step after step, the settings equal those of one MPCController fed the same volumes and
    forecast windows (what `ccmpc simulate` does; the twin depends on it)."""
    ops.forecast(T0, steps=48, level=1.2, seed=5)
    with ops.app.state.sessions() as s:
        from storage import repository as repo
        from storage.models import Forecast

        fc = s.query(Forecast).one()
        mean, std = repo.forecast_arrays(fc)
    ref = plan_controller(network, "ccmpc", 0.95, HORIZON)
    ref.reset()
    rng = np.random.default_rng(1)
    for k in range(4):
        vols = {t.name: float(rng.uniform(0.2, 0.8)) * t.max_volume for t in network.tanks}
        ops.observe(step(k), vols)
        ops.at(step(k))
        facts = ops.loop.tick()
        assert facts is not None and facts.source == "plan"
        rows = np.clip(np.arange(k, k + HORIZON), 0, 47)
        action = ref.act(state_vector(network, vols), 0.0, ForecastWindow(mean[rows], std[rows]))
        assert facts.settings == pytest.approx(action.settings, abs=1e-9)


def test_the_loop_plans_with_the_tail_when_the_forecast_covers_it(
    ops: OpsApi, network: Network
) -> None:
    """The horizon (6 steps) and the coarse tail (12 x 6) need 78 rows (6.5 h) from the step:
    a 10-h forecast is planned by ccmpc simulate's controller (the default formulation with its
    tail), a 4-h one issued later without the tail (said in the step's inputs, a warning and
    `current`), the next 10-h one with the tail again; the settings are those of one
    PlanControllers fed the same volumes and rows, whose state goes on across the switches."""
    from storage import repository as repo
    from storage.models import Forecast

    gamma = float(ops.loop.ops.gamma)
    ref = PlanControllers(network, "ccmpc", gamma, HORIZON)
    assert ref.rows == 78
    rng = np.random.default_rng(2)
    plan = [(120, True), (48, False), (120, True), (120, True)]  # (rows issued at step k, tail)
    words = "the forecast covers 4 h, the tail needs 6.5 h: planned without the coarse tail"
    for k, (rows, tail) in enumerate(plan):
        fc_id = ops.forecast(step(k), steps=rows, level=1.0, seed=k)
        vols = {t.name: float(rng.uniform(0.3, 0.8)) * t.max_volume for t in network.tanks}
        ops.observe(step(k), vols)
        ops.at(step(k))
        facts = ops.loop.tick()
        assert facts is not None and facts.source == "plan" and facts.forecast_id == fc_id
        with ops.app.state.sessions() as s:
            mean, std = repo.forecast_arrays(s.get(Forecast, fc_id))
            row = s.get(OperationStep, facts.step_id)
            assert row is not None
            used = dict(row.inputs["planned_with"])
        idx = np.clip(np.arange(78), 0, rows - 1)
        _, action, choice = ref.act(
            state_vector(network, vols), ForecastWindow(mean[idx], std[idx]), covered=min(rows, 78)
        )
        assert facts.settings == pytest.approx(action.settings, abs=1e-9), k
        assert used["tail"] is tail and choice.tail is tail, k
        assert (words in facts.warnings) is (not tail) and (used["reason"] == words) is (not tail)
        assert used["needed_h"] == 6.5 and used["rows"] == (78 if tail else HORIZON)
        assert used["covered_h"] == rows * DT / 3600  # issued at the step: all its rows
        cur = ops.current()
        assert cur["planned_with"] == used and cur["inputs"]["planned_with"] == used
        assert (words in cur["warnings"]) is (not tail)


def test_the_loop_thread_makes_steps_by_itself(ops: OpsApi, network: Network) -> None:
    import time

    ops.forecast(T0)
    ops.observe(step(0), fills(0.2, network))
    ops.observe(step(1), fills(0.2, network))
    ops.clock.set(step(0) + timedelta(seconds=250), 200.0)  # 300 model s in 1.5 wall s
    ops.loop.ops.tick_s = 0.05
    ops.loop.start()
    try:
        deadline = time.monotonic() + 30
        while len(_steps(ops)) < 2 and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        ops.loop.stop()
    assert not ops.loop.running and ops.loop.errors == 0
    assert [r.time for r in _steps(ops)][:2] == [step(0), step(1)]


def test_an_unknown_operations_network_is_refused_at_start(tmp_path: Path) -> None:
    from backend.config import Settings
    from backend.services.networks import Networks, NetworksError

    settings = Settings(database=tmp_path / "x.db", operations={"enabled": True, "network": "x"})
    with pytest.raises(NetworksError, match="operations.network: 'x'"):
        OperationsLoop(settings, None, Networks.load(["astlingen"]), None)  # type: ignore[arg-type]
