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


def loop_answer(ctl: MPCController, x0, mean, std, var_x0, offset=None) -> bool:
    """:meth:`MPCController.clear_ahead` with the step loop instead of the product (and
    without the cheap bound before it)."""
    rollout, bound = ctl._rollout, ctl._bound
    fast = rollout.clear
    rollout.clear = rollout.clear_loop  # type: ignore[method-assign]
    ctl._bound = None
    try:
        return ctl.clear_ahead(x0, mean, std, var_x0, offset)
    finally:
        rollout.clear = fast  # type: ignore[method-assign]
        ctl._bound = bound


def bound_answer(ctl: MPCController, x0, mean, std, var_x0, offset=None) -> bool:
    """The cheap bound's answer alone (:class:`OpenBound`, True: certainly clear)."""
    assert ctl._bound is not None
    m, p = ctl.model, ctl.problem
    if offset is None and ctl.settings.passive_anchor:
        offset = m.passive_offset(x0[: m.nt])
    mean, std = mean[: ctl.steps], std[: ctl.steps]
    if p.chance:
        return ctl._bound.clear(x0, mean + p.Q * std, offset, var_x0, std**2)
    return ctl._bound.clear(x0, mean, offset)


@pytest.mark.parametrize("chance", [False, True])
@pytest.mark.parametrize("outflow_limit", ["linear", "orifice"])
def test_rollout_matches_the_step_loop(network: Network, chance: bool, outflow_limit: str):
    ctl = MPCController(network, chance=chance, horizon=24, outflow_limit=outflow_limit)
    ctl._bound = None  # the product against the loop (the bound: the tests below)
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


def dry_states(ctl: MPCController, n: int, seed: int):
    """Seeded dry-weather states: tanks below a tenth full, inflows of 10 to 30 l/s, their
    deviation a fifth of them, some water in the delay cells and some variance."""
    rng = np.random.default_rng(seed)
    m = ctl.model
    vmax = np.array([t.max_volume for t in m.network.tanks])
    for _ in range(n):
        x0 = np.zeros(m.nx)
        x0[: m.nt] = rng.uniform(0.0, 0.1, m.nt) * vmax
        x0[m.nt :] = rng.uniform(0.0, 0.05, m.nx - m.nt)
        mean = rng.uniform(0.01, 0.03, (ctl.horizon, m.nw))
        std = 0.2 * mean
        var_x0 = np.concatenate([np.zeros(m.nt), rng.uniform(0, 1e-4, m.nx - m.nt)])
        yield x0, mean, std, var_x0


@pytest.mark.parametrize("chance", [False, True])
@pytest.mark.parametrize("outflow_limit", ["linear", "orifice"])
def test_bound_says_clear_only_where_the_rollout_does(
    network: Network, chance: bool, outflow_limit: str
):
    """:class:`OpenBound` never says clear where the step loop says not: on seeded states from
    empty to full and dry to heavy rain, and at the edge of the bound itself (the inflow
    scaled up until the bound just holds, by bisection). In dry weather it decides almost
    every state (it would be no use otherwise)."""
    ctl = MPCController(network, chance=chance, horizon=24, outflow_limit=outflow_limit)
    assert ctl._bound is not None and ctl._bound.usable
    said = []
    for x0, mean, std, var_x0 in states(ctl, 300, seed=11 + chance):
        if bound_answer(ctl, x0, mean, std, var_x0):
            said.append(1)
            assert loop_answer(ctl, x0, mean, std, var_x0)
    assert said  # the bound holds somewhere among these
    # the orifice's bound lines are concave: the one the bound takes lies well above the
    # outflow at small volumes, and the bound decides only the driest states
    f = 1.0 if outflow_limit == "linear" else 0.25
    dry = [
        bound_answer(ctl, f * x0, f * mean, f * std, var_x0)
        for x0, mean, std, var_x0 in dry_states(ctl, 100, seed=5)
    ]
    assert np.mean(dry) > 0.9
    edges = 0
    for x0, mean, std, var_x0 in dry_states(ctl, 40, seed=9):
        lo, hi = 0.0, 1e4  # the inflow's scale: the bound holds at lo, not at hi
        x0 = f * x0
        if not bound_answer(ctl, x0, lo * mean, lo * std, var_x0):
            continue
        for _ in range(50):
            mid = 0.5 * (lo + hi)
            if bound_answer(ctl, x0, mid * mean, mid * std, var_x0):
                lo = mid
            else:
                hi = mid
        assert bound_answer(ctl, x0, lo * mean, lo * std, var_x0)
        assert loop_answer(ctl, x0, lo * mean, lo * std, var_x0)
        edges += 1
    assert edges > 30


def test_bound_with_negative_offsets_and_cells(network: Network):
    """Measured volumes a little below zero (the anchor's offsets then cancel the passive
    line's negative flow) and negative cells: still sound."""
    ctl = MPCController(network, chance=True, horizon=24)
    rng = np.random.default_rng(2)
    m = ctl.model
    checked = 0
    for _ in range(200):
        x0 = np.zeros(m.nx)
        x0[: m.nt] = rng.uniform(-5.0, 60.0, m.nt)
        x0[m.nt :] = rng.uniform(-0.05, 0.05, m.nx - m.nt)
        mean = rng.uniform(0.0, 0.03, (ctl.horizon, m.nw))
        std = rng.uniform(0.0, 0.5) * mean
        var_x0 = np.concatenate([np.zeros(m.nt), rng.uniform(0, 1e-3, m.nx - m.nt)])
        if bound_answer(ctl, x0, mean, std, var_x0):
            checked += 1
            assert loop_answer(ctl, x0, mean, std, var_x0)
    assert checked > 20


def test_bound_unusable_where_its_argument_fails(network: Network):
    """A bound line that falls with the volume: no bound (the rollout alone decides)."""
    from solver.controllers.rollout import OpenBound

    ctl = MPCController(network, horizon=24)
    m = ctl.model
    limit = ctl.skip_fill * ctl.problem.vmax * m.dt
    args = (m, ctl.ctrl, ctl._seg_a, -ctl._seg_b, ctl.problem.umax, 24, limit)
    bound = OpenBound(*args)
    assert not bound.usable
    x0 = np.zeros(m.nx)
    assert not bound.clear(x0, np.zeros((24, m.nw)))
    assert OpenBound(m, ctl.ctrl, ctl._seg_a, ctl._seg_b, ctl.problem.umax, 24, limit).usable


@pytest.mark.parametrize("chance", [False, True])
def test_bound_is_tight_on_a_passive_tank(network: Network, chance: bool):
    """Water into the passive T5 alone, at a constant rate: the bound is T5's exact linear
    response (no controlled outflow in it; the passive anchor off, whose first step the bound
    takes apart), so at the bound's edge the rollout is at its limit too, just clear; a little
    more inflow and neither says clear."""
    ctl = MPCController(network, chance=chance, horizon=24, passive_anchor=False)
    m = ctl.model
    w5 = [w.name for w in network.inflows].index("w5")
    x0 = np.zeros(m.nx)
    x0[network.tank_index["T5"]] = 100.0
    lo, hi = 0.0, 10.0
    shape = np.zeros((ctl.horizon, m.nw))
    shape[:, w5] = 1.0
    var_x0 = np.zeros(m.nx)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if bound_answer(ctl, x0, mid * shape, 0.1 * mid * shape, var_x0):
            lo = mid
        else:
            hi = mid
    assert loop_answer(ctl, x0, lo * shape, 0.1 * lo * shape, var_x0)
    more = lo * (1.0 + 1e-6)
    assert not loop_answer(ctl, x0, more * shape, 0.1 * more * shape, var_x0)
