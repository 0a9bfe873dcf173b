"""The skip rule's rollout in one matrix product answers as the step loop that defines it."""

from __future__ import annotations

import numpy as np
import pytest

from solver.controllers import MPCController
from solver.forecast import ForecastWindow
from solver.network import Network


def states(ctl: MPCController, n: int, seed: int):
    """Seeded states and forecasts from dry weather to heavy rain, with empty and full tanks."""
    rng = np.random.default_rng(seed)
    m = ctl.model
    vmax = np.array([t.max_volume for t in m.network.tanks])
    for i in range(n):
        x0 = np.zeros(m.nx)
        fill = [0.0, 0.05, 0.3, 0.7, 0.95][i % 5]
        x0[: m.nt] = np.clip(rng.normal(fill, 0.1, m.nt), 0.0, 1.0) * vmax
        x0[m.nt :] = rng.uniform(0, 0.3, m.nx - m.nt)
        level = [0.0, 0.02, 0.2, 0.6, 1.5, 4.0][i % 6]
        mean = np.abs(rng.normal(level, level + 1e-3, (ctl.horizon, m.nw)))
        std = rng.uniform(0.0, 0.5, (ctl.horizon, m.nw)) * mean
        var_x0 = np.concatenate([np.zeros(m.nt), rng.uniform(0, 0.01, m.nx - m.nt)])
        yield x0, mean, std, var_x0


def loop_answer(ctl: MPCController, x0, mean, std, var_x0) -> bool:
    """:meth:`MPCController.clear_ahead` with the step loop instead of the product."""
    rollout = ctl._rollout
    fast = rollout.clear
    rollout.clear = rollout.clear_loop  # type: ignore[method-assign]
    try:
        return ctl.clear_ahead(x0, mean, std, var_x0)
    finally:
        rollout.clear = fast  # type: ignore[method-assign]


@pytest.mark.parametrize("chance", [False, True])
@pytest.mark.parametrize("outflow_limit", ["linear", "orifice"])
def test_rollout_matches_the_step_loop(network: Network, chance: bool, outflow_limit: str):
    ctl = MPCController(network, chance=chance, horizon=24, outflow_limit=outflow_limit)
    answers, loops = [], []
    loop = ctl._rollout.clear_loop

    def counted(*args):
        loops.append(1)
        return loop(*args)

    for x0, mean, std, var_x0 in states(ctl, 300, seed=7 + chance):
        ctl._rollout.clear_loop = counted  # type: ignore[method-assign]
        fast = ctl.clear_ahead(x0, mean, std, var_x0)
        ctl._rollout.clear_loop = loop  # type: ignore[method-assign]
        assert fast == loop_answer(ctl, x0, mean, std, var_x0)
        answers.append(fast)
    # both answers occur; the product decides most, its fallback (an outlet leaving its line:
    # clipped at 0 under the chance margin, another line binding) some
    assert 0.1 < np.mean(answers) < 0.9
    assert len(loops) < 0.5 * len(answers)
    if chance or outflow_limit == "orifice":  # MPC's linear bound has one line, never clipped
        assert loops


def test_act_skips_exactly_where_the_loop_says_clear(network: Network):
    """Through act(): the status says 'clear ahead' exactly when the loop answers True."""
    ctl = MPCController(network, horizon=24)
    for x0, mean, std, var_x0 in states(ctl, 40, seed=3):
        ctl.reset()  # no water in the delay cells, nothing carried over
        x0[ctl.model.nt :] = 0.0
        expected = loop_answer(ctl, x0, mean, std, np.zeros_like(var_x0))
        action = ctl.act(x0[: ctl.model.nt], 0.0, ForecastWindow(mean, std))
        assert action.status.startswith("ok: clear ahead") == expected
