"""Monte Carlo over forecast noise: the violation count on constructed traces, and a short run."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from solver.evaluation import KPIs
from solver.plant import RunParams, SimulationResult, run
from solver.studies import (
    MIN_VOLUME,
    MonteCarloReport,
    monte_carlo,
    serial_executor,
    violations,
)


def _traces(network, n: int = 10) -> dict[str, np.ndarray]:
    tr: dict[str, np.ndarray] = {}
    for t in network.tanks:
        tr[f"pred_cso_{t.name}"] = np.zeros(n)
        tr[f"pred_upper_{t.name}"] = np.full(n, 0.5 * t.max_volume)
        tr[f"cso_{t.name}"] = np.zeros(n)
    return tr


def test_violations_count_only_unplanned_overflow(network) -> None:
    tr = _traces(network)
    vmax = network.tank("T2").max_volume
    tr["pred_upper_T2"][[2, 3, 4]] = 0.95 * vmax  # near the limit
    tr["cso_T2"][[3, 7]] = 2 * MIN_VOLUME / 300.0  # overflowed although none was planned
    tr["pred_cso_T2"][4] = 0.5  # planned overflow: not a violation
    tr["cso_T2"][4] = 1.0
    tr["cso_T2"][8] = 0.5 * MIN_VOLUME / 300.0  # below the rounding threshold
    tr["pred_cso_T3"][:] = np.nan  # no prediction at all (e.g. a failed solve)
    res = SimulationResult({}, KPIs({}, 0, 0, 0, 0), tr, {})
    v = violations(res, network)
    assert (v["T2"].steps, v["T2"].violated) == (9, 2)
    assert (v["T2"].near_steps, v["T2"].near_violated) == (2, 1)
    assert v["T2"].frequency == pytest.approx(2 / 9) and v["T2"].near_frequency == 0.5
    assert v["T3"].steps == 0 and v["T3"].frequency is None


def test_met_counts_only_plans_that_needed_no_slack(network) -> None:
    tr = _traces(network)
    vmax = network.tank("T1").max_volume
    tr["pred_upper_T1"][[1, 2, 3, 4]] = [0.95 * vmax, vmax, 1.01 * vmax, 1.02 * vmax]
    tr["cso_T1"][[2, 3, 4]] = 2 * MIN_VOLUME / 300.0  # full in SWMM: spills at 2, 3 and 4
    res = SimulationResult({}, KPIs({}, 0, 0, 0, 0), tr, {})
    v = violations(res, network)["T1"]
    assert (v.near_steps, v.near_violated) == (4, 3)
    assert (v.met_steps, v.met_violated) == (2, 1)  # steps 3, 4 bought a slack c
    assert v.met_frequency == 0.5
    params = {"gamma": 0.9, "controller": "ccmpc", "event": "x", "bound": 0.5, "scale": 1.0}
    rep = MonteCarloReport(params | {"offset": 0.0}, [0], [1.0], [1.0], {"T1": v})
    assert rep.to_dict()["chance_constraints"]["T1"]["met_frequency"] == 0.5
    assert "| T1 | 10 | 3 | 0.300 | 4 | 3 | 0.750 |  | 2 | 1 | 0.500 |" in rep.to_markdown()


def test_expected_frequency_is_the_plans_own_overflow_probability(network) -> None:
    from solver.model import truncated_quantile

    tr = _traces(network)
    vmax = network.tank("T4").max_volume
    q = truncated_quantile(0.9)
    tr["pred_V_T4"] = np.full(10, 0.5 * vmax)
    # step 1: the quantile at the maximum (P = 1 - gamma); step 2: the mean at it (P = 1/2);
    # step 3: a quantile above 90 % whose sigma puts the maximum 3 sigma out (P ~ 0.0013)
    tr["pred_V_T4"][[1, 2, 3]] = [0.9 * vmax, vmax, 0.85 * vmax]
    tr["pred_upper_T4"][[1, 2, 3]] = [vmax, 1.1 * vmax, 0.85 * vmax + 0.05 * q * vmax]
    tr["cso_T4"][2] = 2 * MIN_VOLUME / 300.0
    res = SimulationResult({}, KPIs({}, 0, 0, 0, 0), tr, {})
    v = violations(res, network, q)["T4"]
    assert v.near_steps == 3 and v.near_frequency == pytest.approx(1 / 3)
    assert v.near_expected == pytest.approx(0.1 + 0.5 + 0.00135, abs=2e-3)
    assert v.near_expected_frequency == pytest.approx(v.near_expected / 3)
    # MPC (no sigma: Q 0) and traces without the planned mean predict nothing but the mean
    assert violations(res, network, 0.0)["T4"].near_expected == 0.0
    assert violations(res, network)["T4"].near_expected_frequency is None
    del tr["pred_V_T4"]
    assert violations(res, network, q)["T4"].near_expected_frequency is None


def test_mpc_and_ccmpc_see_the_same_seeded_draw(sim_workdir: Path) -> None:
    a = run(RunParams(event="oct2005", controller="mpc", seed=3, horizon=12), sim_workdir)
    b = run(RunParams(event="oct2005", controller="ccmpc", seed=3, horizon=12), sim_workdir)
    np.testing.assert_array_equal(a.traces["w_mean_w2"], b.traces["w_mean_w2"])
    assert (a.traces["w_std_w2"] == 0).all() and (b.traces["w_std_w2"] > 0).any()
    assert not np.array_equal(a.traces["w_mean_w2"], a.traces["w_actual_w2"])


@pytest.mark.slow
def test_short_monte_carlo(network, sim_workdir: Path) -> None:
    base = RunParams(event="oct2005", controller="ccmpc", horizon=12)
    rep = monte_carlo(base, 3, network, sim_workdir, seed=10, executor=serial_executor)
    d = rep.to_dict()
    assert rep.seeds == [10, 11, 12] and not rep.failed and len(rep.totals) == 3
    assert len(set(rep.totals)) == 3  # the draws differ
    q = d["total_cso"]
    assert q["p5"] <= q["median"] <= q["p95"]
    assert d["one_minus_gamma"] == pytest.approx(0.1)
    cc = d["chance_constraints"]
    assert set(cc) == {t.name for t in network.tanks}
    assert all(v["steps"] > 1000 and 0 <= v["violated"] <= v["steps"] for v in cc.values())
    assert "| T2 |" in rep.to_markdown()
    with pytest.raises(ValueError, match="controller"):
        monte_carlo(RunParams(controller="bc"), 2, network, sim_workdir)
