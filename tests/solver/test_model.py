"""The internal model: parameters from the .inp, mass balance, delays, variance propagation."""

from __future__ import annotations

import numpy as np
import pytest

from solver.model import build_model, predict_std, stacked
from solver.network import load_network
from solver.qp import covariance_std


@pytest.fixture(scope="module")
def net():
    return load_network("astlingen")


@pytest.fixture(scope="module")
def model(net):
    return build_model(net)


def test_parameters_come_from_the_inp(net):
    t1 = net.tank("T1")
    assert t1.area == 140.0 and t1.max_volume == pytest.approx(700.0)
    # V1: 0.09 m x 0.3048 m side orifice, Cd 1, full head 5 m - 0.045 m to the centroid
    assert t1.max_flow == pytest.approx(0.09 * 0.3048 * np.sqrt(2 * 9.81 * (5 - 0.045)))
    assert t1.beta == pytest.approx(t1.max_flow / 700.0)
    assert [t.name for t in net.controlled] == ["T2", "T3", "T4", "T6"]
    assert all(t.beta * net.dt <= 1.0 for t in net.tanks)  # the paper's assumption for (36)


def test_topology_is_derived_from_the_inp(net):
    down = {t.name: t.downstream for t in net.tanks}
    assert down == {"T1": "WWTP", "T2": "T1", "T3": "T1", "T4": "T1", "T5": "T1", "T6": "T3"}
    assert {w.name: w.tank for w in net.inflows} == {
        "w1": "T1",
        "w2": "T2",
        "w3": "T3",
        "w4": "T4",
        "w5": "T5",
        "w6": "T6",
    }
    assert set(net.events) == {"aug2000", "oct2000", "oct2005", "aug2008"}


def test_mass_balance_of_one_step(model):
    rng = np.random.default_rng(0)
    nt, dt = model.nt, model.dt
    for _ in range(50):
        x = rng.uniform(0, 500, model.nx)
        x[nt:] = rng.uniform(0, 0.5, model.nx - nt)
        u = rng.uniform(0, 0.1, model.nu)
        qw = rng.uniform(0, 0.2, nt)
        w = rng.uniform(0, 1.0, model.nw)
        x1 = model.step(x, u, qw, w)
        stored0 = x[:nt].sum() + dt * x[nt:].sum()  # tanks + water on its way in the delays
        stored1 = x1[:nt].sum() + dt * x1[nt:].sum()
        wwtp = model.wwtp_x @ x + model.wwtp_u @ u
        assert stored1 - stored0 == pytest.approx(dt * (w.sum() - qw.sum() - wwtp), abs=1e-9)


@pytest.mark.parametrize(
    ("source", "target", "delay"),
    [("T2", "T1", 1), ("T3", "T1", 2), ("T4", "T1", 2), ("T6", "T3", 3)],
)
def test_control_pulse_arrives_after_its_delay(model, net, source, target, delay):
    """A pulse of control flow at step 0 reaches the downstream tank ``delay`` steps later."""
    ctrl = [t.name for t in net.controlled]
    u = np.zeros((8, model.nu))
    u[0, ctrl.index(source)] = 0.1
    x = np.zeros(model.nx)
    x[net.tank_index[source]] = 500.0
    ti = net.tank_index[target]
    arrivals = []
    for k in range(8):
        xn = model.step(x, u[k], np.zeros(model.nt), np.zeros(model.nw))
        if target != "T1":  # T1 drains passively; look at what enters instead
            arrivals.append(xn[ti] - x[ti])
        else:
            arrivals.append(xn[ti] - model.A[ti, ti] * x[ti])
        x = xn
    arrivals = np.array(arrivals)
    assert np.flatnonzero(arrivals > 1e-12).tolist() == [delay]
    assert arrivals[delay] == pytest.approx(0.1 * model.dt)


def test_inflow_w1_enters_t1_two_steps_late_and_w2_at_once(model, net):
    for name, tank, delay in (("w1", "T1", 2), ("w2", "T2", 0), ("w6", "T6", 0)):
        j = [w.name for w in net.inflows].index(name)
        x = np.zeros(model.nx)
        w = np.zeros((6, model.nw))
        w[0, j] = 1.0
        seen = []
        for k in range(6):
            xn = model.step(x, np.zeros(model.nu), np.zeros(model.nt), w[k])
            ti = net.tank_index[tank]
            seen.append(xn[ti] - model.A[ti, ti] * x[ti])
            x = xn
        assert np.flatnonzero(np.abs(seen) > 1e-12)[0] == delay, name


def test_variance_matches_monte_carlo(model):
    """Exact stacked variance (eq. 50) against sampling the same linear model."""
    rng = np.random.default_rng(42)
    N, nt = 12, model.nt
    pred = stacked(model, N)
    mean_w = rng.uniform(0.05, 1.0, (N, model.nw))
    std_w = 0.5 * mean_w / 3
    var_x0 = np.zeros(model.nx)
    var_x0[nt:] = 0.01**2  # uncertain water already in the delay cells
    x0 = np.zeros(model.nx)
    x0[:nt] = 300.0
    x0[nt:] = 0.2
    u = np.full((N, model.nu), 0.05)
    sigma = predict_std(pred, var_x0, std_w.reshape(-1) ** 2).reshape(N, model.nx)[:, :nt]

    S = 20000
    X = np.tile(x0, (S, 1)) + rng.standard_normal((S, model.nx)) * np.sqrt(var_x0)
    samples = []
    for k in range(N):
        W = mean_w[k] + std_w[k] * rng.standard_normal((S, model.nw))
        X = X @ model.A.T + u[k] @ model.Bu.T + W @ model.Bw.T
        samples.append(X[:, :nt].std(axis=0))
    mc = np.array(samples)
    # standard error of a sample std is sigma / sqrt(2 S) ~ 0.5 %; allow 3 %
    np.testing.assert_allclose(mc, sigma, rtol=0.03)
    # the covariance recursion of the reference is an independent exact algorithm
    np.testing.assert_allclose(covariance_std(model, var_x0, std_w**2), sigma, rtol=1e-9)


def test_step_recursion_drops_only_t1_covariance(model, net):
    """Eqs. (8)/(23) step by step equal the exact variance except for T1 (fed by T5)."""
    rng = np.random.default_rng(1)
    N = 10
    var_w = rng.uniform(0.001, 0.01, (N, model.nw))
    exact = predict_std(stacked(model, N), np.zeros(model.nx), var_w.reshape(-1)).reshape(N, -1)
    var = np.zeros(model.nx)
    approx = []
    for k in range(N):
        var = model.step_variance(var, var_w[k])
        approx.append(np.sqrt(var))
    approx = np.array(approx)
    others = [i for i, t in enumerate(net.tanks) if t.name != "T1"]
    np.testing.assert_allclose(approx[:, others], exact[:, others], rtol=1e-12)
    assert (approx[:, 0] <= exact[:, 0] + 1e-12).all()  # dropping a positive covariance
