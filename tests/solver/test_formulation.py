"""The overflow-cost formulations of the MPC: the paper's accumulated overflow (eq. 45)
and the priority variant, their cost terms and what they do on a constructed two-storm state."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from solver.model import LinearModel, build_model
from solver.network import load_network
from solver.qp import FORMULATIONS, MPCProblem, MPCSettings, formulation_settings

N = 24


@pytest.fixture(scope="module")
def model() -> LinearModel:
    return build_model(load_network("astlingen"))


def tight(**options: Any) -> MPCSettings:
    return MPCSettings(
        horizon=N, solver="clarabel", cost_scale=1.0, eps=1e-10, retry_solver=None, **options
    )


def qw_weights(p: MPCProblem) -> np.ndarray:
    """The linear cost of qw, (N, nt), without the river/creek flow term."""
    a, b = p.off["qw"]
    return p.q0[a:b].reshape(p.N, p.nt)


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"overflow_cost": "peak"}, "overflow_cost"),
        ({"late_weight": -0.5}, "late_weight"),
        ({"late_weight": math.inf}, "late_weight"),
        ({"terminal_weight": math.nan}, "terminal_weight"),
        ({"terminal_weight": -1.0}, "terminal_weight"),
    ],
)
def test_bad_settings_name_the_field(change: dict[str, Any], field: str) -> None:
    with pytest.raises(ValueError, match=field):
        MPCSettings(**change)


def test_formulations_are_named_settings() -> None:
    paper = formulation_settings("paper", MPCSettings(overflow_cost="priority", horizon=12))
    assert paper.overflow_cost == "accumulated" and paper.horizon == 12
    assert paper.formulation == "paper"
    assert formulation_settings("priority").formulation == "priority"
    assert MPCSettings(overflow_cost="priority").formulation == "custom"  # no tail, no name
    assert formulation_settings("priority", MPCSettings(horizon=6)).tail_steps == 12
    assert MPCSettings(overflow_cost="volume").formulation == "custom"
    assert set(FORMULATIONS) == {"paper", "priority"}
    with pytest.raises(ValueError, match="formulation"):
        formulation_settings("shortest")


def test_the_paper_discounts_late_overflows_by_up_to_n(model: LinearModel) -> None:
    paper = qw_weights(MPCProblem(model, tight(overflow_cost="accumulated")))
    prio = qw_weights(MPCProblem(model, tight(overflow_cost="priority", late_weight=1.0)))
    flat = qw_weights(MPCProblem(model, tight(overflow_cost="volume")))
    W = np.array([t.overflow_weight for t in model.network.tanks])
    dt = model.dt
    # eq. 45: qw[k] weighted W dt (N - k) (plus the river/creek flow's 2)
    np.testing.assert_allclose(paper - 2.0, np.outer(N - np.arange(N), W) * dt)
    np.testing.assert_allclose(flat - 2.0, np.outer(np.full(N, N), W) * dt)
    np.testing.assert_allclose(prio - 2.0, np.outer(N - np.arange(N) + N, W) * dt)
    # the inversion: in the paper T6's last-step overflow (W 10000) costs less than T1's (1000)
    # at the first step; with the priority cost it never does
    t1, t6 = 0, 5
    assert paper[-1, t6] < paper[0, t1]
    assert prio[-1, t6] > prio[0, t1]
    assert prio[-1, 1:].min() > prio[0, t1]  # every other tank's last against T1's first
    # late_weight 0 is the paper's cost
    zero = qw_weights(MPCProblem(model, tight(overflow_cost="priority", late_weight=0.0)))
    np.testing.assert_allclose(zero, paper)


def test_the_terminal_value_is_zero_at_an_empty_tank(model: LinearModel) -> None:
    base = MPCProblem(model, tight(overflow_cost="priority"))
    term = MPCProblem(model, tight(overflow_cost="priority", terminal_weight=0.05))
    diff = term.q0 - base.q0
    nx, nt = model.nx, model.nt
    xs = term.off["x"][0]
    last = np.arange(xs + (N - 1) * nx, xs + (N - 1) * nx + nt)  # V[N] of every tank
    W = np.array([t.overflow_weight for t in model.network.tanks])
    # linear in V[N]: per m3 left, 0.05 of a first-step overflow (V[N] is scaled by 1 / dt)
    np.testing.assert_allclose(diff[last], 0.05 * W * (N + N) * model.dt)
    others = np.delete(diff, last)
    assert not others.any()
    z = np.ones(term.nz)
    z[last] = 0.0  # every tank empty at the end: the terminal cost is zero
    assert float(diff @ z) == 0.0
    z[last[5]] = 600.0 / model.dt  # T6 full (600 m3) at the end
    assert float(diff @ z) == pytest.approx(0.05 * 10000.0 * 2 * N * 600.0)


def test_priority_does_not_hold_the_water_the_paper_holds_between_two_storms(
    model: LinearModel,
) -> None:
    """Tanks at 80 %, a storm in the first half hour, dry, a second storm from step 20: the
    paper's plan holds more water in the upstream tanks through the gap and spills more of
    it there in the second storm (cheap at the end of its horizon); the priority plan sends it
    on to T1 (lower weight) and its planned overflow ranks lower on the priority measure."""
    net = model.network
    vmax = np.array([t.max_volume for t in net.tanks])
    W = np.array([t.overflow_weight for t in net.tanks])
    x0 = np.zeros(model.nx)
    x0[: model.nt] = 0.8 * vmax
    w = np.zeros((N, model.nw))
    w[:6] = 0.5
    w[20:] = 0.5
    paper = MPCProblem(model, tight(overflow_cost="accumulated")).solve(x0, w)
    prio = MPCProblem(model, tight(overflow_cost="priority")).solve(x0, w)
    assert paper.ok and prio.ok
    dt = model.dt
    held_paper = paper.x[19, 1 : model.nt].sum()  # upstream tanks before the second storm
    held_prio = prio.x[19, 1 : model.nt].sum()
    assert held_prio < held_paper - 200.0
    up_paper = paper.qw[:, 1:].sum() * dt
    up_prio = prio.qw[:, 1:].sum() * dt
    assert up_prio < up_paper - 100.0
    assert (prio.qw * W).sum() < (paper.qw * W).sum()


def test_make_controller_takes_a_formulation() -> None:
    from solver.controllers import MPCController, make_controller

    net = load_network("astlingen")
    c = make_controller("ccmpc", net, formulation="priority", horizon=6)
    assert isinstance(c, MPCController)
    assert c.settings.overflow_cost == "priority" and c.settings.horizon == 6 and c.settings.chance
    paper = make_controller("mpc", net, formulation="paper")
    assert isinstance(paper, MPCController) and paper.settings.overflow_cost == "accumulated"
    with pytest.raises(ValueError, match="formulation"):
        make_controller("mpc", net, formulation="fast")
    with pytest.raises(ValueError, match="overflow_cost"):
        make_controller("mpc", net, formulation="paper", overflow_cost="volume")
