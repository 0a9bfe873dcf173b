"""A tank's own chance-constraint slack weight (``[[tanks]] slack_weight``)."""

from __future__ import annotations

import warnings
from dataclasses import replace
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from solver.model import build_model
from solver.network import Network, NetworkError, load_network
from solver.qp import MPCProblem, MPCSettings, solve_reference


def with_t6(network: Network, weight: float) -> Network:
    tanks = tuple(replace(t, slack_weight=weight) if t.name == "T6" else t for t in network.tanks)
    return replace(network, tanks=tanks)


def test_the_description_carries_it_and_refuses_a_negative_one(tmp_path: Path) -> None:
    text = (resources.files("solver.network.shipped") / "astlingen.toml").read_text(
        encoding="utf-8"
    )
    tank = 'name = "T4"\n'
    assert text.count(tank) == 1
    own = tmp_path / "own.toml"
    own.write_text(text.replace(tank, tank + "slack_weight = 1000.0\n"), encoding="utf-8")
    net = load_network(str(own))
    weights = dict(zip([t.name for t in net.tanks], net.slack_weights(), strict=True))
    shipped = load_network("astlingen").tank("T6").slack_weight  # the description's own
    assert weights.pop("T4") == 1000.0 and weights.pop("T6") == shipped
    assert set(weights.values()) == {net.weights.slack}
    assert (net.slack_weights(own=False) == net.weights.slack).all()
    bad = tmp_path / "bad.toml"
    bad.write_text(own.read_text(encoding="utf-8").replace("1000.0", "-1.0"), encoding="utf-8")
    with pytest.raises(NetworkError, match="slack_weight"):
        load_network(str(bad))


@pytest.mark.parametrize("seed", [3, 4])
def test_the_fast_path_and_the_reference_price_it_alike(seed: int) -> None:
    net = with_t6(load_network("astlingen"), 1000.0)
    model = build_model(net)
    settings = MPCSettings(
        horizon=12,
        chance=True,
        solver="piqp",
        model_error="none",
        overflow_cost="accumulated",
        passive_anchor=False,
    )
    problem = MPCProblem(model, settings)
    plain = MPCProblem(build_model(load_network("astlingen")), settings)
    rng = np.random.default_rng(seed)
    vmax = np.array([t.max_volume for t in net.tanks])
    differ = 0
    for _ in range(4):
        x0 = np.zeros(model.nx)
        x0[: model.nt] = rng.uniform(0.6, 1.0, model.nt) * vmax
        w = np.abs(rng.normal(1.0, 1.0, (12, model.nw)))
        std = 0.5 * w / 3
        plan = problem.solve(x0, w, std)
        assert plan.ok, plan.status
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ref = solve_reference(model, x0, w, std, chance=True, gamma=0.9)
        assert ref.status == "optimal"
        assert abs(plan.objective - ref.objective) <= 1e-3 * max(1.0, abs(ref.objective))
        differ += abs(plan.objective - plain.solve(x0, w, std).objective) > 1e-6
    assert differ  # the weight is priced: some state costs more with it


def test_the_paper_formulation_keeps_the_papers_weight_and_the_tail_prices_the_tanks() -> None:
    from solver.qp import formulation_settings

    net = with_t6(load_network("astlingen"), 1000.0)
    model = build_model(net)
    i6 = net.tank_index["T6"]
    paper = MPCProblem(model, replace(formulation_settings("paper"), chance=True, horizon=6))
    assert (paper.slack_c == net.weights.slack).all()
    tail = MPCProblem(model, MPCSettings(chance=True, horizon=6, tail_steps=2))
    assert tail.slack_c[i6] == 1000.0
    dt, m, nt = model.dt, tail.settings.tail_every, model.nt
    for name, steps, per in (("c", 6, 1.0), ("cT", 2, m)):
        a = tail.off[name][0]
        costs = tail.q0[a : a + steps * nt].reshape(steps, nt)
        np.testing.assert_allclose(costs[:, i6], per * 1000.0 * dt)
        np.testing.assert_allclose(np.delete(costs, i6, axis=1), per * net.weights.slack * dt)
    with pytest.raises(ValueError, match="slack_weights must be one of"):
        MPCSettings(slack_weights="own")
