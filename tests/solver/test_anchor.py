"""Passive outflows anchored at the measured volume (``MPCSettings.passive_anchor``)."""

from __future__ import annotations

import numpy as np
import pytest

from solver.controllers import MPCController
from solver.model import build_model
from solver.network import Network
from solver.qp import MPCProblem, MPCSettings, formulation_settings


def test_passive_out_moves_one_tanks_outflow_to_where_it_drains(network: Network) -> None:
    m = build_model(network)
    dt = m.dt
    t5, t1 = network.tank_index["T5"], network.tank_index["T1"]
    col = m.passive_out[:, t5]
    assert col[t5] == -dt
    cell = m.nt + m.delay_cells.index(("T1", network.tank("T5").delay))
    assert col[cell] == 1.0  # a flow into the delay cell of T1 (m3/s)
    assert np.count_nonzero(col) == 2
    assert np.count_nonzero(m.passive_out[:, t1]) == 1  # T1 drains to the plant
    for t in network.controlled:
        assert not m.passive_out[:, network.tank_index[t.name]].any()


def test_the_offset_is_what_the_line_misses_of_the_orifice(network: Network) -> None:
    m = build_model(network)
    full = np.array([t.max_volume for t in network.tanks])
    off = m.passive_offset(full)
    # T5's fitted beta drains the full tank faster than its orifice passes; T1's line is the
    # orifice's chord from empty to full: exact at the top, below the concave curve at part fill
    assert off[network.tank_index["T5"]] < -0.01
    assert off[network.tank_index["T1"]] == pytest.approx(0.0, abs=1e-9)
    assert m.passive_offset(0.3 * full)[network.tank_index["T1"]] > 0.0
    assert not off[[network.tank_index[t.name] for t in network.controlled]].any()
    # a volume measured below zero (sensor noise) passes nothing: the line's negative flow
    # (water out of nowhere) is cancelled
    low = -0.01 * full
    passive = [network.tank_index[t.name] for t in network.passive]
    beta = np.array([t.beta for t in network.tanks])
    np.testing.assert_allclose((beta * low + m.passive_offset(low))[passive], 0.0, atol=1e-15)


@pytest.mark.parametrize("anchor", [False, True])
def test_the_first_step_drains_a_passive_tank_by_its_orifice(network: Network, anchor: bool):
    m = build_model(network)
    problem = MPCProblem(m, MPCSettings(horizon=6, passive_anchor=anchor))
    x0 = np.zeros(m.nx)
    x0[: m.nt] = [0.95 * t.max_volume for t in network.tanks]
    plan = problem.solve(x0, np.zeros((6, m.nw)))
    t5 = network.tank("T5")
    i = network.tank_index["T5"]
    drained = (x0[i] - plan.x[0, i]) / m.dt
    orifice = t5.orifice.flow(1.0, t5.depth(x0[i]))
    if anchor:
        assert drained == pytest.approx(orifice, rel=1e-6)
    else:
        assert drained == pytest.approx(t5.beta * x0[i], rel=1e-6)
        assert abs(drained - orifice) > 0.01


def test_the_delay_cells_carry_the_anchored_outflow(network: Network) -> None:
    from solver.forecast import ForecastWindow

    vols = np.array([0.95 * t.max_volume for t in network.tanks])
    cells = {}
    for anchor in (False, True):
        ctl = MPCController(network, horizon=6, passive_anchor=anchor)
        zero = np.zeros((ctl.horizon, ctl.model.nw))
        window = ForecastWindow(zero, zero)
        ctl.act(vols, 0.0, window)
        ctl.act(vols, 300.0, window)
        cells[anchor] = ctl._cells.copy()
    m = build_model(network)
    t5 = network.tank("T5")
    first = m.delay_cells.index(("T1", t5.delay))
    v = vols[network.tank_index["T5"]]
    assert cells[False][first] == pytest.approx(t5.beta * v)
    assert cells[True][first] == pytest.approx(t5.orifice.flow(1.0, t5.depth(v)))


def test_the_paper_formulation_does_not_anchor() -> None:
    assert MPCSettings().passive_anchor
    assert not formulation_settings("paper").passive_anchor
    assert formulation_settings("priority").passive_anchor
    with pytest.raises(ValueError, match="passive_anchor"):
        MPCSettings(passive_anchor="yes")  # type: ignore[arg-type]
