"""The skip rule on a network with a flow limit (theta's 0.5 m3/s, the test networks' plant).

Open, the outlets crossing a limit must send at most ``skip_fill`` of its max_flow at every
step of the rollout, and now by the orifices' own curves; where they do and no tank gets near
full, the step opens fully without a solve, as on Astlingen. Before, a network with a limit
solved at every step.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from solver.controllers import MPCController, make_controller
from solver.controllers.rollout import OpenRollout
from solver.evaluation import volume_over_limits
from solver.forecast import ForecastWindow
from solver.network import Network, load_network
from solver.plant import RunParams, closed_loop, perfect_forecast
from solver.plant.params import forecast_for
from solver.swmm import write_event_copy
from tests.solver.test_rollout import bound_answer, loop_answer

DATA = Path(__file__).parent / "data"


@pytest.fixture(scope="module")
def theta() -> Network:
    return load_network("theta")


def states(ctl: MPCController, n: int, seed: int):
    """Seeded states and forecasts at theta's scale: tanks from empty to a few percent full
    (where its orifices open pass from nothing to several times the limit), inflows from
    none to heavy."""
    rng = np.random.default_rng(seed)
    m = ctl.model
    vmax = np.array([t.max_volume for t in m.network.tanks])
    for i in range(n):
        x0 = np.zeros(m.nx)
        fill = [0.0, 0.002, 0.01, 0.03, 0.1][i % 5]
        x0[: m.nt] = np.clip(rng.normal(fill, fill / 2 + 1e-4, m.nt), 0.0, 1.0) * vmax
        x0[m.nt :] = rng.uniform(0, 0.02, m.nx - m.nt)
        level = [0.0, 0.005, 0.02, 0.08, 0.3, 1.0][i % 6]
        mean = np.abs(rng.normal(level, level + 1e-4, (ctl.horizon, m.nw)))
        std = rng.uniform(0.0, 0.5, (ctl.horizon, m.nw)) * mean
        var_x0 = np.concatenate([np.zeros(m.nt), rng.uniform(0, 1e-4, m.nx - m.nt)])
        yield x0, mean, std, var_x0


def without_limits(ctl: MPCController) -> OpenRollout:
    """The controller's rollout with the same inputs but no flow limit."""
    r = ctl._rollout
    return OpenRollout(
        r.model, list(r.ctrl), r.seg_a, r.seg_b, r.umax, r.horizon, r.limit, first=r.first
    )


@pytest.mark.parametrize("chance", [False, True])
@pytest.mark.parametrize("outflow_limit", ["linear", "orifice"])
def test_rollout_with_a_limit_matches_the_step_loop(
    theta: Network, chance: bool, outflow_limit: str
) -> None:
    """The product with the limit's rows answers as the step loop on seeded states, the limit
    decides some of them (clear by the volumes alone), and the cheap bound is never clear
    where the loop is not."""
    ctl = MPCController(theta, chance=chance, horizon=24, outflow_limit=outflow_limit)
    assert ctl._rollout.cap.tolist() == [pytest.approx(0.9 * 0.5)]
    bound = ctl._bound
    ctl._bound = None  # the product against the loop first
    free = without_limits(ctl)
    answers, by_limit, by_bound = [], 0, 0
    for x0, mean, std, var_x0 in states(ctl, 300, seed=11 + chance):
        fast = ctl.clear_ahead(x0, mean, std, var_x0)
        assert fast == loop_answer(ctl, x0, mean, std, var_x0)
        answers.append(fast)
        ctl._rollout, limited = free, ctl._rollout  # the same step loop without the limit
        if not fast and loop_answer(ctl, x0, mean, std, var_x0):
            by_limit += 1  # clear by the volumes, not by the limit
        ctl._rollout = limited
        ctl._bound = bound
        if bound_answer(ctl, x0, mean, std, var_x0):
            by_bound += 1
            assert fast  # the bound is sufficient: never clear where the rollout is not
        ctl._bound = None
    assert 0.1 < np.mean(answers) < 0.9
    assert by_limit > 10 and by_bound > 10


def test_open_outlets_over_a_limit_now_solve(theta: Network) -> None:
    """Where the rollout says clear but the orifices, fully open at the present depths, would
    pass more than skip_fill of the limit, the step solves; near empty it opens fully."""
    ctl = MPCController(theta, horizon=24)
    ctl.clear_ahead = lambda *args: True  # type: ignore[method-assign]  # the rollout's "clear"
    m = ctl.model
    window = ForecastWindow(np.zeros((ctl.horizon, m.nw)), np.zeros((ctl.horizon, m.nw)))
    vmax = np.array([t.max_volume for t in theta.tanks])
    full_open = sum(t.orifice.flow(1.0, t.depth(0.3 * t.max_volume)) for t in theta.controlled)
    assert full_open > 0.9 * 0.5  # theta's orifices pass far more than its link 8 takes
    ctl.reset()
    solved = ctl.act(0.3 * vmax, 0.0, window)
    assert solved.solved and solved.status == "ok"
    assert solved.planned_flow is not None
    flows = [float(v) for v in solved.planned_flow.values()]
    assert sum(flows) <= 0.5 * (1 + 1e-6)  # the plan keeps the limit
    ctl.reset()
    empty = np.full(m.nt, 1e-3)
    skipped = ctl.act(empty, 0.0, window)
    assert not skipped.solved and skipped.status == "ok: clear ahead, open fully"


@pytest.mark.slow
@pytest.mark.parametrize("where", ["theta", "weirtank"])
@pytest.mark.parametrize("name", ["mpc", "ccmpc"])
def test_skipping_on_a_limited_network_keeps_the_result(
    where: str, name: str, tmp_path: Path
) -> None:
    """On theta's own event and weirtank's, the rule skips most steps (theta: 936 solves ->
    under 200) and the run's KPIs are those of a solve at every step: flooding and the volume
    over the limit equal within 1 m3, the WWTP volume within 0.01 %."""
    net = load_network("theta" if where == "theta" else str(DATA / "weirtank.toml"))
    event = net.default_event
    actual = perfect_forecast(net, event, tmp_path)
    steer_by = forecast_for(RunParams(event=event, controller=name), actual)
    runs = {}
    for label, over in (("rule", {}), ("every", {"skip_fill": 0.0})):
        ctl = make_controller(name, net, **over)
        inp = write_event_copy(net.inp_path, tmp_path / f"{label}.inp", net.event(event))
        runs[label] = closed_loop(net, ctl, inp, steer_by, actual=actual)
    rule, every = runs["rule"], runs["every"]
    steps = every.timings["steps"]
    assert every.timings["solves"] == steps
    assert 0 < rule.timings["solves"] < 0.4 * steps
    a, b = rule.kpis, every.kpis
    assert a.flooding == pytest.approx(b.flooding, abs=1.0)
    assert a.wwtp == pytest.approx(b.wwtp, rel=1e-4)
    assert volume_over_limits(net, rule.traces) <= volume_over_limits(net, every.traces) + 1.0


def test_a_rollout_too_large_to_lift_rolls_out_by_the_loop(
    theta: Network, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Above LIFT_MAX_ENTRIES the rollout builds no lifted map and answers by the step loop
    (bench/scale.py's 96 tanks: the map would be 22 million entries, slower than the loop)."""
    from solver.controllers import rollout

    small = MPCController(theta, horizon=24)
    assert small._rollout.lifted
    monkeypatch.setattr(rollout, "LIFT_MAX_ENTRIES", 1_000)
    ctl = MPCController(theta, horizon=24)
    assert not ctl._rollout.lifted
    for x0, mean, std, var_x0 in states(ctl, 60, seed=5):
        assert ctl.clear_ahead(x0, mean, std, var_x0) == small.clear_ahead(x0, mean, std, var_x0)
    assert ctl._rollout._lifts == {} and small._rollout._lifts


def test_volume_over_limits_by_hand(theta: Network) -> None:
    """theta's limit (0.5 m3/s on link 8, P1 and P2): constructed mean flows of 0.3 + 0.3,
    0.2 + 0.2 and 0.4 + 0.35 m3/s over three 300 s steps, and a first step of NaN, put
    (0.1 + 0.25) * 300 = 105 m3 over it."""
    from solver.evaluation import TraceNames

    names = TraceNames(theta)
    o1, o2 = (t.orifice.name for t in theta.controlled)
    assert theta.dt == 300.0 and theta.limits[0].max_flow == 0.5
    traces = {
        names.realized_mean(o1): [np.nan, 0.3, 0.2, 0.4],
        names.realized_mean(o2): [np.nan, 0.3, 0.2, 0.35],
    }
    assert volume_over_limits(theta, traces) == pytest.approx(105.0, rel=1e-12)
