"""The model-error variance of the chance constraints (solver/studies/calibration.py) and its QP
use."""

from __future__ import annotations

import numpy as np
import pytest

from solver.evaluation import KPIs
from solver.model import build_model, model_error_std, model_error_variance
from solver.network import Network
from solver.plant import SimulationResult
from solver.qp import MPCProblem, MPCSettings
from solver.studies import residuals, tail_std


def test_process_noise_accumulates_on_a_controlled_tank_and_decays_on_a_passive(
    network: Network,
) -> None:
    model = build_model(network)
    nt, N = model.nt, 6
    e = np.zeros(nt)
    i2, i1 = network.tank_index["T2"], network.tank_index["T1"]
    e[i2] = 2.0
    var = model_error_variance(model, N, e).reshape(N, nt)
    # T2 holds its volume (A = 1): the variance is k e^2 after k steps, and nothing else moves
    np.testing.assert_allclose(var[:, i2], 4.0 * np.arange(1, N + 1))
    assert np.all(var[:, np.arange(nt) != i2] == 0.0)  # T2's outflow is controlled: no spread
    e[:] = 0.0
    e[i1] = 3.0
    a = 1.0 - network.dt * network.tanks[i1].beta  # T1 drains beta V: geometric sum
    var = model_error_variance(model, N, e).reshape(N, nt)
    expected = 9.0 * np.cumsum(a ** (2 * np.arange(N)))
    np.testing.assert_allclose(var[:, i1], expected)
    with pytest.raises(ValueError, match="one standard deviation per tank"):
        model_error_variance(model, N, np.ones(nt + 1))
    with pytest.raises(ValueError, match="finite and >= 0"):
        model_error_variance(model, N, -np.ones(nt))


def test_identified_error_widens_only_the_upper_limits(network: Network) -> None:
    model = build_model(network)
    N = 4
    paper = MPCProblem(model, MPCSettings(chance=True, horizon=N, model_error="none"))
    calib = MPCProblem(model, MPCSettings(chance=True, horizon=N, model_error="identified"))
    x0 = np.zeros(model.nx)
    x0[: model.nt] = [0.5 * t.max_volume for t in network.tanks]
    w = np.full((N, model.nw), 0.3)
    qp0, std0 = paper.data(x0, w, 0.1 * w)
    qp1, std1 = calib.data(x0, w, 0.1 * w)
    e = model_error_std(network)
    var_e = model_error_variance(model, N, e).reshape(N, model.nt)
    np.testing.assert_allclose(std1, np.sqrt(std0**2 + var_e))
    upper = paper.layout.upper_rows
    dh = qp1.h - qp0.h
    np.testing.assert_allclose(
        dh[upper], -paper.Q / model.dt * (std1 - std0).reshape(-1), rtol=1e-12
    )
    others = np.setdiff1d(np.arange(dh.size), upper)
    assert np.all(dh[others] == 0.0)  # (10), (29) and the slack bounds keep the paper's sigma
    np.testing.assert_array_equal(qp1.ub, qp0.ub)
    assert np.all(dh[upper] < 0.0)  # every tank of Astlingen has an identified error


def test_shipped_numbers_cover_every_tank(network: Network, tmp_path) -> None:
    """Astlingen's description gives every tank a model error; a description without them
    (theta) has none, and a derived one (the paper-like series) keeps Astlingen's."""
    from solver.network import load_network
    from solver.studies import PAPER_LIKE, build_recipe

    e = model_error_std(network)
    assert e.shape == (len(network.tanks),) and np.all(e > 0.0)
    assert not model_error_std(load_network("theta")).any()
    series = build_recipe(network, PAPER_LIKE, tmp_path)
    np.testing.assert_array_equal(model_error_std(load_network(str(series.toml))), e)
    with pytest.raises(ValueError, match="model_error"):
        MPCSettings(model_error="fitted")


def test_residuals_use_the_volume_before_the_overflow_near_the_limit(network: Network) -> None:
    n, dt = 6, float(network.dt)
    tr: dict[str, np.ndarray] = {}
    for t in network.tanks:
        vmax = t.max_volume
        tr[f"V_{t.name}"] = np.full(n, 0.5 * vmax)
        tr[f"pred_V_{t.name}"] = np.full(n, 0.5 * vmax)
        tr[f"cso_{t.name}"] = np.zeros(n)
        tr[f"pred_cso_{t.name}"] = np.zeros(n)
    vmax = network.tank("T1").max_volume
    tr["V_T1"][:] = vmax  # full in SWMM from step 0
    tr["pred_V_T1"][[1, 2, 3]] = [vmax - 2.0, vmax, 0.95 * vmax]
    tr["cso_T1"][[1, 2]] = [3.0 / dt, 5.0 / dt]  # SWMM spills 3 m3, then 5 m3
    tr["pred_cso_T1"][2] = 1.0 / dt  # the plan expected 1 m3 of it
    tr["pred_V_T1"][4] = np.nan  # no plan at this step
    res = SimulationResult({}, KPIs({}, 0, 0, 0, 0), tr, {})
    r = residuals(res, network)
    np.testing.assert_allclose(r["T1"], [5.0, 4.0, 0.05 * vmax])
    assert r["T2"].size == 0  # never predicted near the limit


def test_tail_std_matches_the_normal_quantile() -> None:
    rng = np.random.default_rng(0)
    x = rng.normal(0.0, 4.0, 200_000)
    assert tail_std([x[:1000], x[1000:]]) == pytest.approx(4.0, rel=0.02)
    assert tail_std([-np.abs(x)]) == 0.0  # the model never underestimates: no error to add
    assert tail_std([]) == 0.0


def test_paper_formulation_keeps_the_paper_sigma() -> None:
    from solver.qp import formulation_settings

    base = MPCSettings(chance=True, model_error="identified")
    assert formulation_settings("paper", base).model_error == "none"
    with pytest.raises(ValueError, match="model_error must be one of"):
        MPCSettings(model_error="fitted")


def test_mpc_and_unidentified_networks_are_unchanged(network: Network) -> None:
    from solver.qp import formulation_settings

    model = build_model(network)
    assert MPCProblem(model, MPCSettings(chance=False, horizon=3)).var_e is None
    assert MPCProblem(model, MPCSettings(chance=True, horizon=3)).var_e is not None
    assert MPCSettings().formulation == "custom"  # the default is not the paper's sigma
    assert formulation_settings("paper").formulation == "paper"
