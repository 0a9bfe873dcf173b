"""The cost of stored water (``MPCSettings.store_weight``, docs/results.md "Draining early"):
where it sits in the cost, on the fine steps and summed over the coarse tail's fine states, that a
plan drains strictly earlier with it, that the CVXPY reference prices it alike, and the closed loop
on theta where no flow limit binds (all open spills nothing; the MPCs must not spill more)."""

from __future__ import annotations

import math
import warnings
from dataclasses import replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from solver.model import LinearModel, build_model
from solver.network import Network, load_network
from solver.qp import FORMULATIONS, MPCProblem, MPCSettings, formulation_settings, solve_reference

N = 12


@pytest.fixture(scope="module")
def model() -> LinearModel:
    return build_model(load_network("astlingen"))


@pytest.fixture(scope="module")
def one_tank() -> LinearModel:
    """theta's P1 alone, draining straight to the treatment plant, with no flow limit."""
    net = load_network("theta")
    one = replace(net, tanks=net.tanks[:1], inflows=net.inflows[:1], limits=(), wwtp_tanks=("P1",))
    return build_model(one)


@pytest.mark.parametrize("value", [-1e-6, math.nan, math.inf])
def test_a_bad_store_weight_names_the_field(value: float) -> None:
    with pytest.raises(ValueError, match="store_weight"):
        MPCSettings(store_weight=value)


def test_the_paper_has_none_and_the_default_formulation_has_it() -> None:
    assert FORMULATIONS["paper"]["store_weight"] == 0.0
    assert formulation_settings("paper").store_weight == 0.0
    default = MPCSettings().store_weight
    assert default > 0.0 and formulation_settings("priority").store_weight == default
    assert replace(formulation_settings("priority"), store_weight=0.0).formulation == "custom"
    assert isinstance(MPCSettings(store_weight=1).store_weight, float)


def test_the_term_is_on_every_tanks_volume_after_each_fine_step(model: LinearModel) -> None:
    """Per scaled state (V / dt) after each step: store_weight |wwtp_flow|; nothing else."""
    a = 1e-3
    base = MPCProblem(model, MPCSettings(horizon=N, store_weight=0.0))
    term = MPCProblem(model, MPCSettings(horizon=N, store_weight=a))
    diff = term.q0 - base.q0
    nx, nt, dt = model.nx, model.nt, model.dt
    xs = term.off["x"][0]
    tanks = (xs + np.arange(N)[:, None] * nx + np.arange(nt)[None, :]).reshape(-1)
    wwtp = abs(model.network.weights.wwtp_flow)
    np.testing.assert_allclose(diff[tanks], a * wwtp, rtol=1e-12)
    assert not np.delete(diff, tanks).any()  # the delay cells, u, qw, the L1 differences
    # per m3 held for a step: store_weight times a m3 sent to the WWTP (|wwtp_flow| / dt)
    volumes = np.random.default_rng(3).uniform(0, 1000, (N, nt))
    z = np.zeros(term.nz)
    z[tanks] = (volumes / dt).reshape(-1)
    assert float(diff @ z) == pytest.approx(a * wwtp / dt * volumes.sum(), rel=1e-12)


def test_the_tail_sums_it_over_the_fine_states_of_its_steps(model: LinearModel) -> None:
    """With held inputs and no inflow, the tail's part of the term equals the term of every fine
    state the coarse steps stand for, stepped with the model itself."""
    a, M, m = 1e-3, 3, 4
    settings = MPCSettings(horizon=N, tail_steps=M, tail_every=m)
    base = MPCProblem(model, replace(settings, store_weight=0.0))
    term = MPCProblem(model, replace(settings, store_weight=a))
    diff = term.q0 - base.q0
    rng = np.random.default_rng(5)
    vmax = base.vmax * model.dt
    x = np.concatenate([rng.uniform(0.2, 0.9, model.nt) * vmax, rng.uniform(0, 0.3, model.nx - 6)])
    L, d, zero = term.layout, term.d, np.zeros(model.nw)
    z = np.zeros(term.nz)
    held = 0.0  # m3 x steps in the tanks over all N + M m fine steps
    for k in range(N):
        u, qw = rng.uniform(0, 0.05, model.nu), np.zeros(model.nt)
        x = model.step(x, u, qw, zero)
        held += x[: model.nt].sum()
        z[L.at("x", k) : L.at("x", k) + model.nx] = d * x
        z[L.at("u", k) : L.at("u", k) + model.nu] = u
    for t in range(M):
        u, qw = rng.uniform(0, 0.05, model.nu), rng.uniform(0, 0.01, model.nt)
        for _ in range(m):
            x = model.step(x, u, qw, zero)
            held += x[: model.nt].sum()
        z[L.at("xT", t) : L.at("xT", t) + model.nx] = d * x
        z[L.at("uT", t) : L.at("uT", t) + model.nu] = u
        z[L.at("qwT", t) : L.at("qwT", t) + model.nt] = qw
    wwtp = abs(model.network.weights.wwtp_flow)
    # diff is a difference of two costs whose overflow weights (W dt x steps counted, up to
    # 1e8 per m3/s) dwarf the term: its rounding, not the term's, sets the tolerance
    rounding = 8 * np.finfo(float).eps * float(np.abs(term.q0) @ np.abs(z))
    assert rounding < 1e-6 * a * wwtp / model.dt * held
    assert float(diff @ z) == pytest.approx(a * wwtp / model.dt * held, rel=1e-12, abs=rounding)


@pytest.mark.parametrize("solver", ["highs", "piqp"])
def test_a_full_tank_with_no_inflow_drains_strictly_earlier(one_tank: LinearModel, solver: str):
    """The default formulation (a 12 x 30 min tail): without the term nothing prefers draining
    now to draining in the tail, and HiGHS's plan holds the tank full over the fine horizon
    (PIQP's, with the quadratic roughness, drains it by 114 m3 in two hours); with it every
    planned volume is lower, by 10 m3 or more, and the tank is empty within the fine horizon
    (HiGHS: within half an hour; PIQP ramps its flow up against the roughness)."""
    s = replace(formulation_settings("priority"), solver=solver)
    with_term, without = MPCProblem(one_tank, s), MPCProblem(one_tank, replace(s, store_weight=0))
    x0, w = np.array([1000.0]), np.zeros((with_term.Nf, 1))
    early = with_term.solve(x0, w, w, None, np.zeros(1))
    late = without.solve(x0, w, w, None, np.zeros(1))
    assert early.ok and late.ok
    v_early, v_late = early.x[:, 0], late.x[:, 0]
    assert (v_early < v_late - 10.0).all()
    assert v_early[-1] < 50.0  # empty within the fine horizon
    if solver == "highs":  # the defect: held full while the tail could drain it
        np.testing.assert_allclose(v_late, 1000.0, atol=1e-6)
        assert v_early[N // 2] < 50.0  # empty within half an hour


@pytest.mark.parametrize("chance", [False, True], ids=["mpc", "ccmpc"])
def test_the_reference_formulation_prices_it_alike(model: LinearModel, chance: bool) -> None:
    """The fast path against the CVXPY reference with the same term (the paper's cost
    otherwise), and the term priced: the optimum changes with it."""
    paper: dict[str, Any] = dict(
        model_error="none", overflow_cost="accumulated", passive_anchor=False
    )
    a = 1e-3
    settings = MPCSettings(horizon=N, chance=chance, solver="piqp", store_weight=a, **paper)
    problem = MPCProblem(model, settings)
    plain = MPCProblem(model, replace(settings, store_weight=0.0))
    rng = np.random.default_rng(11 + chance)
    vmax = np.array([t.max_volume for t in model.network.tanks])
    changed = 0
    for level in (0.05, 0.6):
        x0 = np.zeros(model.nx)
        x0[: model.nt] = rng.uniform(0.3, 0.9, model.nt) * vmax
        w = np.abs(rng.normal(level, level, (N, model.nw)))
        std = 0.5 * w / 3
        up = rng.uniform(0, 0.1, model.nu)
        plan = problem.solve(x0, w, std, None, up)
        assert plan.ok, plan.status
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ref = solve_reference(model, x0, w, std, None, up, chance=chance, store_weight=a)
        assert ref.status == "optimal"
        assert abs(plan.objective - ref.objective) <= 1e-4 * max(1.0, abs(ref.objective))
        changed += abs(plan.objective - plain.solve(x0, w, std, None, up).objective) > 1e-3
    assert changed == 2


# --------------------------------------------------------------------------------------------
# closed loop


def theta_with_limit(tmp_path: Path, max_flow: float) -> str:
    """A copy of the shipped theta whose limit on link 8 is ``max_flow`` (its pipe: 6.766)."""
    text = (resources.files("solver.network.shipped") / "theta.toml").read_text(encoding="utf-8")
    old = "max_flow = 0.5 "
    assert text.count(old) == 1
    path = tmp_path / f"theta_{max_flow:g}.toml"
    path.write_text(text.replace(old, f"max_flow = {max_flow} "), encoding="utf-8")
    return str(path)


def tolerance(result: Any) -> float:
    """SWMM's flow-routing continuity error of the run times its inflow volume (m3)."""
    balance = result.kpis.mass_balance()
    assert balance is not None
    return abs(result.kpis.continuity["continuity_error_pct"]) / 100.0 * balance.inflow


@pytest.mark.slow
@pytest.mark.parametrize("max_flow", [None, 6.766], ids=["shipped", "pipe"])
def test_the_mpcs_spill_no_more_than_all_open_on_theta(
    tmp_path: Path, sim_workdir: Path, max_flow: float | None
) -> None:
    from solver.plant import RunParams, run

    network = "theta" if max_flow is None else theta_with_limit(tmp_path, max_flow)
    static = run(RunParams(network=network, controller="static"), sim_workdir)
    for name in ("mpc", "ccmpc"):
        r = run(RunParams(network=network, controller=name), sim_workdir)
        assert r.kpis.total_spill <= static.kpis.total_spill + tolerance(r), (name, r.kpis.total)
        assert r.kpis.wwtp >= static.kpis.wwtp - tolerance(r) - 1.0, name


def test_a_network_is_what_the_copy_says(tmp_path: Path) -> None:
    net: Network = load_network(theta_with_limit(tmp_path, 6.766))
    assert [(lim.link, lim.max_flow) for lim in net.limits] == [("8", 6.766)]
