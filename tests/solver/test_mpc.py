"""The MPC / CC-MPC QP: constraints hold at the optimum, and the fast path equals the CVXPY
reference formulation on many states and forecasts."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from solver.controllers import MPCController
from solver.forecast import ForecastWindow
from solver.model import build_model, truncated_quantile
from solver.network import load_network
from solver.qp import MPCProblem, MPCSettings, solve_reference

BC_SETTINGS = load_network("astlingen").bc_settings or {}  # the benchmark's base case

TOL_REF = 1e-4  # fast path vs the CVXPY formulation (solved by PIQP through CVXPY)
TOL_TIGHT = 1e-6  # fast path vs Clarabel at 1e-10 on the unscaled cost (the tight reference)


def tight_settings(horizon: int, **options) -> MPCSettings:
    """The tight reference: Clarabel at 1e-10 on the unscaled cost, no retry."""
    return MPCSettings(
        horizon=horizon, solver="clarabel", cost_scale=1.0, eps=1e-10, retry_solver=None, **options
    )


@pytest.fixture(scope="module")
def model():
    return build_model(load_network("astlingen"))


def cases(model, n: int, seed: int):
    """Seeded states and forecasts from dry weather to heavy rain."""
    rng = np.random.default_rng(seed)
    vmax = np.array([t.max_volume for t in model.network.tanks])
    for i in range(n):
        x0 = np.zeros(model.nx)
        x0[: model.nt] = rng.uniform(0, 1, model.nt) * vmax
        x0[model.nt :] = rng.uniform(0, 0.3, model.nx - model.nt)
        level = [0.02, 0.2, 0.6, 1.5][i % 4]
        yield x0, np.abs(rng.normal(level, level, (12, model.nw))), rng.uniform(0, 0.1, model.nu)


def rel(a: float, b: float) -> float:
    return abs(a - b) / max(1.0, abs(b))


def check_plan_constraints(problem: MPCProblem, plan, x0, w_mean, chance: bool) -> None:
    net = problem.model.network
    dt = problem.model.dt
    V = plan.x[:, : problem.nt]
    Vprev = np.vstack([x0[None, : problem.nt], V[:-1]])
    vmax = np.array([t.max_volume for t in net.tanks])
    tol = 1e-5 * dt
    assert (V >= -tol).all() and (V <= vmax + tol).all()  # (4), (12), (17), (25), (27)
    assert (plan.qw >= -1e-7).all()
    umax = np.array([t.max_flow for t in net.controlled])
    ci = [net.tank_index[t.name] for t in net.controlled]
    assert (plan.u >= -1e-7).all() and (plan.u <= umax + 1e-7).all()  # (18), (28)
    Q = problem.Q
    lines = [t.outflow_segments() for t in net.controlled]

    def bound(v: np.ndarray) -> np.ndarray:  # f(V) per controlled tank, (N, nu)
        return np.column_stack(
            [np.min([a + b * v[:, j] for a, b in lines[j]], axis=0) for j in range(len(lines))]
        )

    if not chance:
        assert (plan.u <= bound(Vprev[:, ci]) + 1e-6).all()  # (19)
        return
    sig = plan.std
    sig_prev = np.vstack([np.zeros((1, problem.nt)), sig[:-1]])
    pre = V + dt * plan.qw
    assert (pre <= vmax - sig * Q + plan.c + tol).all()  # (11), (26)
    v_eff = Vprev[:, ci] - sig_prev[:, ci] * Q + plan.s[:, ci]
    assert (plan.u <= bound(v_eff) + 1e-6).all()  # (29)
    pi = [i for i, t in enumerate(net.tanks) if not t.controlled]
    assert (V[:, pi] >= sig[:, pi] * Q - plan.s[:, pi] - tol).all()  # (10)
    assert (plan.s[:, pi] <= sig[:, pi] * Q + tol).all()  # (13)
    assert (plan.s[:, ci] <= sig_prev[:, ci] * Q + tol).all()  # (30)
    assert (plan.c >= -tol).all() and (plan.s >= -1e-6).all()


@pytest.mark.parametrize("limit", ["orifice", "linear"])
@pytest.mark.parametrize("chance", [False, True], ids=["mpc", "ccmpc"])
def test_fast_path_equals_reference_and_constraints_hold(model, chance, limit):
    opts = dict(chance=chance, outflow_limit=limit)
    # the reference is the paper's cost (eq. 45, no cost of stored water) and sigma (eq. 50)
    paper = dict(
        model_error="none", overflow_cost="accumulated", passive_anchor=False, store_weight=0.0
    )
    problem = MPCProblem(model, MPCSettings(horizon=12, gamma=0.9, solver="piqp", **opts, **paper))
    tight = MPCProblem(model, tight_settings(12, **opts, **paper))
    errors, tight_errors = [], []
    for x0, w, u_prev in cases(model, 8 if limit == "orifice" else 4, seed=7 + chance):
        std = 0.5 * w / 3
        plan = problem.solve(x0, w, std, None, u_prev)
        assert plan.ok, plan.status
        if limit == "orifice":
            check_plan_constraints(problem, plan, x0, w, chance)
        qp, _ = problem.data(x0, w, std, None, u_prev)
        assert qp.violation(plan.z) < 1e-6
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ref = solve_reference(model, x0, w, std, None, u_prev, gamma=0.9, **opts)
        assert ref.status == "optimal"
        errors.append(rel(plan.objective, ref.objective))
        # the fast path never ends above the reference formulation's optimum (minimization)
        assert plan.objective <= ref.objective + 1e-6 * max(1.0, abs(ref.objective))
        np.testing.assert_allclose(plan.std, ref.std, rtol=1e-9, atol=1e-9)
        best = tight.solve(x0, w, std, None, u_prev)
        assert best.ok
        tight_errors.append(rel(plan.objective, best.objective))
    assert max(errors) < TOL_REF, errors
    assert max(tight_errors) < TOL_TIGHT, tight_errors


def test_vectors_only_change_between_solves(model):
    """Re-solving the built problem gives what a freshly built one gives."""
    settings = MPCSettings(horizon=12, chance=True)
    problem = MPCProblem(model, settings)
    data = list(cases(model, 4, seed=11))
    first = [problem.solve(x0, w, 0.5 * w / 3, None, up).objective for x0, w, up in data]
    for (x0, w, up), obj in zip(data, first, strict=True):
        fresh = MPCProblem(model, settings).solve(x0, w, 0.5 * w / 3, None, up)
        assert rel(fresh.objective, obj) < 1e-7


def test_more_confidence_keeps_more_room_in_the_tanks(model):
    """A larger gamma tightens the upper tank limit: the planned volumes do not grow."""
    x0 = np.zeros(model.nx)
    x0[: model.nt] = [400, 600, 1500, 300, 250, 350]
    w = np.full((12, model.nw), 0.3)
    totals = []
    for gamma in (0.6, 0.9, 1.0):
        p = MPCProblem(model, MPCSettings(horizon=12, chance=True, gamma=gamma))
        plan = p.solve(x0, w, 0.5 * w / 3, None, np.zeros(model.nu))
        assert plan.ok
        assert p.Q == pytest.approx(truncated_quantile(gamma))
        totals.append(plan.x[:, 1 : model.nt].sum())  # controlled and T5 upstream volumes
    assert totals[0] >= totals[1] - 1e-3 >= totals[2] - 2e-3


def test_controller_turns_the_plan_into_settings(model):
    net = model.network
    ctl = MPCController(net, MPCSettings(chance=True, horizon=12, skip_fill=0.0))
    vols = np.array([300.0, 800.0, 2000.0, 400.0, 250.0, 500.0])
    w = ForecastWindow(np.full((12, 6), 0.2), np.full((12, 6), 0.2 / 6))
    act = ctl.act(vols, 0.0, w)
    assert act.solved and act.status == "ok"
    assert set(act.settings) == {"V2", "V3", "V4", "V6"}
    for jj, t in enumerate(net.controlled):
        s = act.settings[t.orifice.name]
        assert 0.0 <= s <= 1.0
        q = act.planned_flow[t.orifice.name]
        depth = vols[net.tank_index[t.name]] / t.area
        if s < 1.0:  # the orifice equation inverted at the present head
            assert t.orifice.flow(s, depth) == pytest.approx(q, rel=1e-6)
        else:  # fully open only when the plan asks for all the model's bound allows
            assert q >= ctl._limit_now(jj, vols[net.tank_index[t.name]]) * (1 - 1e-4)
    # the flows applied now are the previous control of the next solve
    applied = [
        t.orifice.flow(act.settings[t.orifice.name], vols[net.tank_index[t.name]] / t.area)
        for t in net.controlled
    ]
    np.testing.assert_allclose(ctl.u_prev, applied)


def test_keyword_overrides_equal_the_settings_object(model):
    net = model.network
    a = MPCController(net, MPCSettings(chance=True, horizon=12, skip_fill=0.0))
    b = MPCController(net, chance=True, horizon=12, skip_fill=0.0)
    assert a.settings == b.settings and a.name == b.name == "ccmpc" and b.horizon == 12
    with pytest.raises(TypeError):
        MPCController(net, horizn=12)


def test_clear_weather_skips_the_solve_and_opens(model):
    net = model.network
    ctl = MPCController(net, MPCSettings(chance=True, horizon=12))
    dry = ForecastWindow(np.full((12, 6), 0.01), np.full((12, 6), 0.01 / 6))
    act = ctl.act(np.array([20.0, 30.0, 60.0, 10.0, 10.0, 15.0]), 0.0, dry)
    assert not act.solved and all(v == 1.0 for v in act.settings.values())
    assert act.solver is None and set(act.info) == {"overflow"}
    wet = ForecastWindow(np.full((12, 6), 1.0), np.full((12, 6), 1.0 / 6))
    assert ctl.act(np.array([20.0, 30.0, 60.0, 10.0, 10.0, 15.0]), 300.0, wet).solved


@pytest.mark.parametrize(
    ("change", "needle"),
    [
        ({"horizon": 0}, "horizon"),
        ({"solver": "gurobi"}, "unknown solver"),
        ({"retry_solver": "gurobi"}, "unknown retry solver"),
        ({"gamma": 1.5}, "gamma"),
        ({"outflow_limit": "cubic"}, "outflow_limit"),
        ({"overflow_cost": "peak"}, "overflow_cost"),
    ],
)
def test_bad_settings_are_rejected(change, needle):
    with pytest.raises(ValueError, match=needle):
        MPCSettings(**change)


def test_the_retry_settings_are_the_tight_unscaled_ones():
    retry = MPCSettings(horizon=12, chance=True, solver="piqp").retry
    assert retry == MPCSettings(
        horizon=12, chance=True, solver="clarabel", eps=1e-9, cost_scale=1.0, retry_solver=None
    )
    assert MPCSettings(solver="clarabel").retry is None  # the same solver: no retry
    assert MPCSettings(solver="piqp", retry_solver=None).retry is None
    assert MPCSettings(retry_solver=None).retry is None  # the default (highs) likewise


def test_a_solve_over_its_deadline_falls_back_to_the_base_case(network) -> None:
    vols = np.array([0.8 * t.max_volume for t in network.tanks])
    window = ForecastWindow(np.full((24, 6), 1.5), np.full((24, 6), 0.2))
    late = MPCController(network, MPCSettings(chance=True, deadline=0.0, skip_fill=0.0))
    action = late.act(vols, 0.0, window)
    assert action.status.startswith("fallback: the solve took")
    assert "deadline of 0 s" in action.status
    assert action.settings == {k: BC_SETTINGS[k] for k in ("V2", "V3", "V4", "V6")}
    on_time = MPCController(network, MPCSettings(chance=True, deadline=60.0, skip_fill=0.0))
    ok = on_time.act(vols, 0.0, window)
    assert ok.status.startswith("ok") and ok.info["upper_V"].shape == (6,)
    # the chance-constrained one-step-ahead quantile lies above the expectation
    assert (ok.info["upper_V"] >= ok.info["expected_V"] - 1e-9).all()
    assert ok.prediction is not None
    np.testing.assert_array_equal(ok.prediction.upper_volume, ok.info["upper_V"])


def test_a_controller_resumed_from_what_another_carried_acts_as_it_does(network) -> None:
    """``carried`` is exact through JSON: a fresh controller resumed from it makes the same
    step (the delay cells, their variance and the flows applied last carry over)."""
    import json

    from solver.controllers import plan_controller

    rng = np.random.default_rng(7)
    vmax = np.array([t.max_volume for t in network.tanks])
    first = plan_controller(network, "ccmpc", 0.9, 8)
    for _ in range(3):  # water in the delay cells
        x = vmax * rng.uniform(0.3, 0.8, len(vmax))
        mean = rng.uniform(0.1, 0.8, (8, len(network.inflows)))
        first.act(x, 0.0, ForecastWindow(mean, 0.1 * mean))
    carried = json.loads(json.dumps(first.carried()))
    assert any(abs(v) > 0 for v in carried["cells"])
    second = plan_controller(network, "ccmpc", 0.9, 8)
    second.resume(carried)
    x = vmax * 0.7
    mean = rng.uniform(0.1, 0.8, (8, len(network.inflows)))
    a = first.act(x, 0.0, ForecastWindow(mean, 0.1 * mean))
    b = second.act(x, 0.0, ForecastWindow(mean, 0.1 * mean))
    assert a.settings.keys() == b.settings.keys()
    for name, s in a.settings.items():
        assert b.settings[name] == pytest.approx(s, abs=1e-7)
    after_a, after_b = first.carried(), second.carried()
    for key in ("cells", "var_cells", "u_prev"):
        assert after_b[key] == pytest.approx(after_a[key], abs=1e-9), key
