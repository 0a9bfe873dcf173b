"""The coarse horizon tail (solver/qp/tail.py): off is today's problem, the lifted step is m fine
steps with held inputs, a solve with a tail is feasible, and PIQP and HiGHS agree on it."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from solver.controllers import MPCController
from solver.forecast import ForecastWindow
from solver.model import build_model
from solver.network import load_network
from solver.qp import MPCProblem, MPCSettings

DATA = Path(__file__).parent / "data" / "qp_states.json"
M, EVERY = 4, 6


@pytest.fixture(scope="module")
def model():
    return build_model(load_network("astlingen"))


def states(ctrl: str) -> list[tuple[np.ndarray, ...]]:
    data = json.loads(DATA.read_text())[ctrl]
    keys = ("x0", "w_mean", "w_std", "var_x0", "u_prev")
    return [tuple(np.array(s[k], dtype=float) for k in keys) for s in data]


def padded(a: np.ndarray, rows: int) -> np.ndarray:
    """The window extended to ``rows`` by its last row (what InflowForecast.window does)."""
    return np.vstack([a, np.repeat(a[-1:], rows - len(a), axis=0)])


@pytest.mark.parametrize("chance", [False, True])
@pytest.mark.parametrize("solver", ["piqp", "highs"])
def test_tail_off_is_the_fine_problem(model, chance: bool, solver: str) -> None:
    """tail_steps = 0 builds the same matrices whatever tail_every says, and a tail leaves the
    fine part's rows, bounds and layout as they are (the tail's blocks and rows come after)."""
    base = MPCSettings(chance=chance, solver=solver)
    off = MPCProblem(model, base)
    other = MPCProblem(model, replace(base, tail_every=2))
    on = MPCProblem(model, replace(base, tail_steps=M, tail_every=EVERY))
    x0, w, ws, vx, up = states("ccmpc" if chance else "mpc")[3]
    a, _ = off.data(x0, w, ws, vx, up)
    b, _ = other.data(x0, w, ws, vx, up)
    for name in ("P", "Aeq", "G"):
        assert (getattr(a, name) != getattr(b, name)).nnz == 0
    for name in ("q", "beq", "h", "lb", "ub"):
        assert np.array_equal(getattr(a, name), getattr(b, name))
    assert off.tail is None and off.nz == on.off["xT"][0]
    assert all(on.off[k] == v for k, v in off.off.items())
    c, _ = on.data(x0, padded(w, on.Nf), padded(ws, on.Nf), vx, up)
    n, ne, ng = off.nz, a.Aeq.shape[0], a.G.shape[0]
    assert (c.Aeq[:ne, :n] != a.Aeq).nnz == 0 and c.Aeq[:ne, n:].nnz == 0
    assert (c.G[:ng, :n] != a.G).nnz == 0 and c.G[:ng, n:].nnz == 0
    assert np.array_equal(c.beq[:ne], a.beq) and np.array_equal(c.h[:ng], a.h)
    assert np.array_equal(c.lb[:n], a.lb) and np.array_equal(c.ub[:n], a.ub)
    sol_a, sol_b = off.solve(x0, w, ws, vx, up), other.solve(x0, w, ws, vx, up)
    assert np.array_equal(sol_a.u, sol_b.u) and sol_a.objective == sol_b.objective


def test_lifted_step_is_m_fine_steps(model) -> None:
    """The coarse step's matrices give the state after m fine steps with u and qw held and the
    inflow of each fine step, on Astlingen's model, from a random state."""
    p = MPCProblem(model, MPCSettings(tail_steps=2, tail_every=EVERY))
    tail = p.tail
    assert tail is not None
    rng = np.random.default_rng(7)
    x = rng.uniform(0, 1, model.nx) * np.r_[p.vmax * model.dt, np.ones(model.nx - model.nt)]
    u, qw = rng.uniform(0, 0.5, model.nu), rng.uniform(0, 0.2, model.nt)
    w = rng.uniform(0, 2.0, (EVERY, model.nw))
    fine = x.copy()
    for j in range(EVERY):
        fine = model.step(fine, u, qw, w[j])
    d = p.d  # the problem's scaling of the state (tank volumes / dt)
    coarse = (tail.A @ (d * x) + tail.Bu @ u + tail.Bo @ qw + tail.Bw @ w.reshape(-1)) / d
    np.testing.assert_allclose(coarse, fine, rtol=1e-12, atol=1e-9)
    assert tail.valid and np.all(tail.own > 0)


@pytest.mark.parametrize("outflow", ["both", "start"])
@pytest.mark.parametrize("ctrl", ["mpc", "ccmpc"])
def test_tail_solve_is_feasible(model, ctrl: str, outflow: str) -> None:
    """A solve with a tail (HiGHS, certified) is feasible, and its first step obeys the tank
    bounds, the flow bounds and the outflow bound at the measured volume."""
    s = MPCSettings(chance=ctrl == "ccmpc", solver="highs", tail_steps=M, tail_outflow=outflow)
    p = MPCProblem(model, s)
    rows = {"both": 2, "start": 1}[outflow] * M * sum(len(sg) for sg in p.segments)
    assert p.tail is not None and sum(r.size for r in p.layout.tail_outflow_rows) == rows
    for x0, w, ws, vx, up in states(ctrl)[:4]:
        W, S = padded(w, p.Nf), padded(ws, p.Nf)
        plan = p.solve(x0, W, S, vx, up)
        qp, _ = p.data(x0, W, S, vx, up)
        assert plan.ok and plan.gap is not None and plan.gap <= 1e-6, plan.status
        assert plan.z is not None and qp.violation(plan.z) <= 1e-9
        nt = model.nt
        v1 = plan.x[0, :nt]
        assert np.all(v1 >= -1e-6) and np.all(v1 <= p.vmax * model.dt + 1e-6)
        assert np.all(plan.u[0] >= -1e-9) and np.all(plan.u[0] <= p.umax + 1e-9)
        assert np.all(plan.qw[0] >= -1e-9)
        bound = p.beta_ctrl * x0[p.ctrl_tanks]
        if ctrl == "ccmpc":  # the tightened bound is relaxed by the slack, at most sigma Q
            assert plan.s is not None
            bound = bound + p.beta_ctrl * plan.s[0, p.ctrl_tanks]
        assert np.all(plan.u[0] <= bound + 1e-6)


@pytest.mark.parametrize("ctrl", ["mpc", "ccmpc"])
def test_piqp_and_highs_agree_on_the_tail(model, ctrl: str) -> None:
    """The same tail problem solved by PIQP (quadratic roughness, its retry) and by HiGHS (L1
    roughness, certified): objectives within the QP tolerance of test_qp_lp (5e-3 relative)."""
    base = MPCSettings(chance=ctrl == "ccmpc", tail_steps=M)
    lp = MPCProblem(model, replace(base, solver="highs"))
    qp = MPCProblem(model, replace(base, solver="piqp"))
    for x0, w, ws, vx, up in states(ctrl):
        W, S = padded(w, lp.Nf), padded(ws, lp.Nf)
        a, b = lp.solve(x0, W, S, vx, up), qp.solve(x0, W, S, vx, up)
        assert a.ok and b.ok
        err = abs(a.objective - b.objective) / max(1.0, abs(a.objective))
        assert err <= 5e-3, (a.objective, b.objective)


def test_controller_reads_the_tail_window(model) -> None:
    """The controller asks for N + M m forecast rows (closed_loop hands it that many, padded at
    the event's end) and solves with them."""
    net = load_network("astlingen")
    c = MPCController(net, MPCSettings(solver="highs", tail_steps=2, tail_every=3, skip_fill=0))
    assert c.horizon == 24 + 2 * 3 and c.steps == 24
    x0, w, ws, _, _ = states("mpc")[1]
    act = c.act(x0[: model.nt], 0.0, ForecastWindow(padded(w, 30), padded(ws, 30)))
    assert act.status.startswith("ok"), act.status
    with pytest.raises(ValueError, match="forecast window must have shape"):
        c.problem.data(x0, w, ws)


def test_model_error_widens_the_tails_upper_rows_only(model) -> None:
    """The identified model error (solver/studies/calibration.py) tightens each coarse step's upper
    limit by Q (sqrt(sigma^2 + var_e) - sigma), its variance at that fine step; every other
    row of the tail is the paper's."""
    from solver.model import model_error_std, model_error_variance

    x0, w_mean, w_std, var_x0, u_prev = states("ccmpc")[0]
    base = MPCSettings(chance=True, solver="highs", tail_steps=M, tail_every=EVERY)
    rows = base.window
    args = (x0, padded(w_mean, rows), padded(w_std, rows), var_x0, u_prev)
    plain = MPCProblem(model, replace(base, model_error="none"))
    wide = MPCProblem(model, base)
    h0, h1 = plain.data(*args)[0].h, wide.data(*args)[0].h
    tail, upper = wide.tail, wide.layout.tail_upper_rows
    assert tail is not None and tail.var_e is not None
    moved = np.flatnonzero(~np.isclose(h0, h1, rtol=0, atol=1e-12))
    r0 = int(upper.min())  # the tail's first row (its first upper row)
    assert set(moved[moved >= r0].tolist()) == set(upper.tolist())  # those alone
    assert moved[moved < r0].size  # the fine part is widened as before
    e = model_error_std(model.network)
    var_e = model_error_variance(model, rows, e).reshape(rows, -1)
    sig = tail.std(var_x0, padded(w_std, rows) ** 2)
    ends = [base.horizon + (t + 1) * EVERY - 1 for t in range(M)]
    want = wide.Q / model.dt * (np.sqrt(sig**2 + var_e[ends].reshape(-1)) - sig)
    np.testing.assert_allclose(h0[upper] - h1[upper], want, rtol=1e-9, atol=1e-12)
