"""Fixed outlets (a manual override): the QP holds their flow at what the fixed setting passes
and optimizes the others around them; nothing changes when nothing is fixed."""

from __future__ import annotations

import numpy as np
import pytest

from solver.controllers import MPCController, make_plan, state_vector
from solver.forecast import ForecastWindow
from solver.network import Network
from solver.qp import MPCSettings

HORIZON = 8


def _window(level: float, std: float = 0.0) -> ForecastWindow:
    return ForecastWindow(np.full((HORIZON, 6), level), np.full((HORIZON, 6), std))


def _ctrl(network: Network, chance: bool = True) -> MPCController:
    return MPCController(
        network, MPCSettings(horizon=HORIZON, chance=chance, gamma=0.9, skip_fill=0.0)
    )


def _volumes(network: Network, fill: float) -> np.ndarray:
    return state_vector(network, {t.name: fill * t.max_volume for t in network.tanks})


@pytest.mark.parametrize("chance", [False, True])
def test_a_fixed_outlet_passes_its_pinned_flow_over_the_horizon(
    network: Network, chance: bool
) -> None:
    x = _volumes(network, 0.5)
    ctrl = _ctrl(network, chance)
    tk = network.tank("T3")
    pinned = tk.orifice.flow(0.3, tk.depth(x[network.tank_index["T3"]]))
    action = ctrl.act(x, 0.0, _window(0.8, 0.1), fixed={"V3": 0.3})
    assert action.status.startswith("ok"), action.status
    assert action.settings["V3"] == 0.3
    assert action.planned_flow is not None
    assert action.planned_flow["V3"] == pytest.approx(pinned, rel=1e-6)
    plan = ctrl.last_plan
    assert plan is not None and plan.ok
    jj = [t.name for t in network.controlled].index("T3")
    np.testing.assert_allclose(plan.u[:, jj], pinned, rtol=1e-5, atol=1e-7)
    # the outflow of the other outlets is still optimized (not all at the pinned flow)
    others = [j for j in range(plan.u.shape[1]) if j != jj]
    assert not np.allclose(plan.u[:, others], pinned)


def test_closing_an_outlet_raises_the_planned_upstream_volume(network: Network) -> None:
    vols = {t.name: 0.3 * t.max_volume for t in network.tanks}
    free = make_plan(network, vols, _window(0.6), controller="mpc", horizon=HORIZON)
    held = make_plan(
        network, vols, _window(0.6), controller="mpc", horizon=HORIZON, fixed={"V6": 0.0}
    )
    i = network.tank_index["T6"]
    assert not held.fallback and held.settings["V6"] == 0.0
    np.testing.assert_allclose(held.flows["V6"], 0.0, atol=1e-7)
    let_out = float(free.flows["V6"].sum() * network.dt)
    assert let_out > 300.0  # the free plan lets water out of T6 ...
    # ... which the closed outlet keeps in T6 (or spills: planned overflow)
    kept = (
        held.volumes[-1, i]
        - free.volumes[-1, i]
        + (held.expected_cso["T6"] - free.expected_cso["T6"])
    )
    assert kept == pytest.approx(let_out, rel=1e-3)
    # the held plan is optimal over a smaller feasible set: it costs more and expects more CSO
    # (V2 and V4 are at their limits in both plans and V3 stays shut in the LP's vertex; the QP's
    # V3 differed only in its degenerate last steps)
    assert held.objective is not None and free.objective is not None
    assert held.objective > free.objective
    assert held.total_expected_cso > free.total_expected_cso + 100.0


def test_a_pinned_flow_that_would_empty_the_tank_is_at_most_that_flow(network: Network) -> None:
    x = _volumes(network, 0.02)
    ctrl = _ctrl(network, chance=False)
    action = ctrl.act(x, 0.0, _window(0.0), fixed={"V2": 1.0})
    assert action.status.startswith("ok"), action.status
    assert "at most" in action.status
    assert action.settings["V2"] == 1.0
    plan = ctrl.last_plan
    assert plan is not None and plan.ok
    assert (plan.x[:, : len(network.tanks)] >= -1e-6).all()


def test_nothing_fixed_is_the_same_solve(network: Network) -> None:
    x = _volumes(network, 0.6)
    a = _ctrl(network).act(x, 0.0, _window(1.2, 0.2))
    b = _ctrl(network).act(x, 0.0, _window(1.2, 0.2), fixed={})
    assert a.settings == b.settings and a.planned_flow == b.planned_flow


def test_an_unknown_or_bad_fixed_outlet_is_refused(network: Network) -> None:
    x = _volumes(network, 0.5)
    with pytest.raises(ValueError, match="unknown controlled outlet"):
        _ctrl(network).act(x, 0.0, _window(0.5), fixed={"V9": 0.5})
    with pytest.raises(ValueError, match=r"fixed.V2"):
        _ctrl(network).act(x, 0.0, _window(0.5), fixed={"V2": 1.5})
