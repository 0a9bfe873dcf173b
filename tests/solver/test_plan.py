"""Operational plans: one solve from a measured state."""

from __future__ import annotations

import numpy as np
import pytest

from solver.controllers import (
    MPCController,
    PlanControllers,
    make_controller,
    make_plan,
    plan_controller,
    plan_rows,
    previous_flows,
    state_vector,
    volumes_from_depths,
)
from solver.forecast import ForecastWindow
from solver.qp import MPCSettings


def _window(level: float, n: int = 24, std: float = 0.0) -> ForecastWindow:
    return ForecastWindow(np.full((n, 6), level), np.full((n, 6), std))


def test_dry_weather_plan_opens_fully_and_expects_no_cso(network) -> None:
    vols = {t.name: 0.05 * t.max_volume for t in network.tanks}
    plan = make_plan(network, vols, _window(0.02, n=96), controller="mpc")
    assert plan.settings == {"V2": 1.0, "V3": 1.0, "V4": 1.0, "V6": 1.0}
    assert plan.total_expected_cso < 1.0
    assert not plan.fallback and not plan.warnings
    assert plan.planned_with is not None and plan.planned_with["tail"] is True
    assert plan.volumes.shape == (25, 6)
    np.testing.assert_allclose(plan.volumes[0], state_vector(network, vols))


def test_storm_plan_warns_of_cso_and_matches_the_closed_loop_controller(network) -> None:
    vols = {t.name: 0.6 * t.max_volume for t in network.tanks}
    window = _window(1.5, std=0.3)
    plan = make_plan(network, vols, window, controller="ccmpc", gamma=0.9)
    assert plan.total_expected_cso > 100.0
    assert any("CSO expected" in w for w in plan.warnings)
    # the CC-MPC tightens by the forecast uncertainty: the deviation grows along the horizon
    assert (np.diff(plan.volume_std[:, 1]) >= -1e-9).all() and plan.volume_std[-1, 1] > 0
    ref = MPCController(network, MPCSettings(chance=True, horizon=24, gamma=0.9, skip_fill=0.0))
    action = ref.act(state_vector(network, vols), 0.0, window)
    for name, s in action.settings.items():
        assert plan.settings[name] == pytest.approx(s, abs=1e-6)
    # the planned volumes never exceed a tank's maximum
    vmax = np.array([t.max_volume for t in network.tanks])
    assert (plan.volumes <= vmax * (1 + 1e-6) + 1e-6).all()
    d = plan.to_dict()
    assert set(d["volumes"]) == {t.name for t in network.tanks}
    assert len(d["flows"]["V2"]) == 24


def test_depths_convert_with_tank_area(network) -> None:
    t2 = network.tank("T2")
    assert volumes_from_depths(network, {"T2": 2.0}) == {"T2": pytest.approx(2.0 * t2.area)}


@pytest.mark.parametrize(
    ("change", "needle"),
    [
        ({"T9": 1.0}, "unknown tank"),
        ({"T2": -1.0}, "volumes.T2"),
        ({"T2": 1e9}, "above the tank's maximum"),
    ],
)
def test_bad_state_is_rejected_naming_the_tank(network, change, needle) -> None:
    vols = {t.name: 0.0 for t in network.tanks} | change
    with pytest.raises(ValueError, match=needle):
        make_plan(network, vols, _window(0.1))


def test_missing_tank_and_short_window_are_rejected(network) -> None:
    vols = {t.name: 0.0 for t in network.tanks[1:]}
    with pytest.raises(ValueError, match="missing tank"):
        make_plan(network, vols, _window(0.1))
    full = {t.name: 0.0 for t in network.tanks}
    with pytest.raises(ValueError, match="horizon needs 24"):
        make_plan(network, full, _window(0.1, n=10))
    with pytest.raises(ValueError, match="previous_settings"):
        make_plan(network, full, _window(0.1), previous_settings={"V9": 0.5})


def test_previous_settings_are_the_previous_control_of_the_solve(network) -> None:
    """The plan with previous settings is the controller's solve with those flows as u_prev."""
    vols = {t.name: 0.5 * t.max_volume for t in network.tanks}
    window = _window(0.8, std=0.1)
    previous = {"V2": 0.3, "V3": 0.6, "V4": 0.2, "V6": 0.9}
    plan = make_plan(network, vols, window, controller="mpc", previous_settings=previous)
    x = state_vector(network, vols)
    ref = MPCController(network, MPCSettings(skip_fill=0.0))
    ref.reset(u_prev=previous_flows(network, x, previous))
    action = ref.act(x, 0.0, window)
    assert plan.settings == pytest.approx(action.settings, abs=1e-9)
    assert plan.objective == pytest.approx(ref.last_plan.objective, rel=1e-12)
    assert previous_flows(network, x, None) is None


def _late_storm(n: int) -> ForecastWindow:
    """Light inflow for 2 h, then a storm (heaviest at T3 and T4): where the tail matters."""
    mean = np.tile([0.5, 0.7, 0.15, 0.3, 1.0, 1.0], (n, 1))
    mean[24:] = [2.5, 1.6, 4.0, 3.9, 2.8, 2.6]
    return ForecastWindow(mean, 0.1 * mean)


TAIL_STATE = {"T1": 525, "T2": 510, "T3": 800, "T4": 390, "T5": 310, "T6": 270}


def test_a_long_forecast_is_planned_by_simulates_controller(network) -> None:
    """With the rows of the horizon and the tail, the plan is the first action of ``ccmpc
    simulate``'s controller (make_controller, the default formulation with its tail); with
    fewer real rows (a repeated last row does not count) the same formulation without the
    tail, and the plan says why."""
    x = state_vector(network, TAIL_STATE)
    long = _late_storm(96)
    plan = make_plan(network, TAIL_STATE, long, controller="ccmpc", gamma=0.9)
    sim = make_controller("ccmpc", network, horizon=24, gamma=0.9)
    assert sim.horizon == plan_rows(24) == 96  # type: ignore[attr-defined]
    action = sim.act(x, 0.0, long)
    assert action.status == "ok"
    assert plan.settings == pytest.approx(action.settings, abs=1e-9)
    assert plan.planned_with is not None and plan.planned_with["tail"] is True
    assert not any("coarse tail" in w for w in plan.warnings)
    # the same rows, only 90 of them real: no tail (and the no-tail controller's action)
    short = make_plan(network, TAIL_STATE, long, controller="ccmpc", gamma=0.9, covered=90)
    ref = plan_controller(network, "ccmpc", 0.9, 24).act(x, 0.0, long)
    assert short.settings == pytest.approx(ref.settings, abs=1e-9)
    assert short.settings["V3"] < 0.5 < plan.settings["V3"]  # the tail drains T3 before its storm
    words = "the forecast covers 7.5 h, the tail needs 8 h: planned without the coarse tail"
    assert short.planned_with is not None and short.planned_with["reason"] == words
    assert short.planned_with["tail"] is False and words in short.warnings


def test_switching_between_tail_and_no_tail_keeps_the_carried_state(network) -> None:
    """Long, short, long forecasts in turn: each step's action is that of a lone controller of
    the kind chosen whose history applied the same settings (outlets fixed to them), so the
    delay cells and the previous flows go on across a switch as in one closed loop."""
    pair = PlanControllers(network, "ccmpc", 0.9, 24)
    rng = np.random.default_rng(4)
    states = [
        state_vector(network, {t.name: rng.uniform(0.3, 0.8) * t.max_volume for t in network.tanks})
        for _ in range(4)
    ]
    covered = [96, 30, 96, 30]  # tail, none, tail, none
    window = _late_storm(96)
    done: list[dict[str, float]] = []
    for k, x in enumerate(states):
        ctrl, action, choice = pair.act(x, window, covered=covered[k])
        assert choice.tail is (covered[k] == 96) and ctrl is (
            pair.full if choice.tail else pair.short
        )
        # the reference: a lone controller of that kind fed the same steps, the earlier ones
        # with every outlet fixed at what the pair applied
        ref = plan_controller(network, "ccmpc", 0.9, 24, tail=choice.tail)
        for j in range(k):
            ref.act(states[j], 0.0, window, fixed=done[j])
        want = ref.act(x, 0.0, window)
        assert action.settings == pytest.approx(want.settings, abs=1e-7), k
        np.testing.assert_allclose(ctrl.u_prev, ref.u_prev, rtol=1e-9, atol=1e-12)
        done.append(dict(action.settings))
    # without the hand-over the cells would be forgotten: a fresh controller differs
    fresh = plan_controller(network, "ccmpc", 0.9, 24)
    fresh.act(states[3], 0.0, window)
    assert not np.allclose(fresh._cells, pair.short._cells)  # noqa: SLF001
