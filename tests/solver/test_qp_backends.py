"""The QP back ends: the retry of a failed solve, and what each back end and the controller do
with an infeasible QP."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from solver.controllers import MPCController
from solver.forecast import ForecastWindow
from solver.model import build_model
from solver.network import load_network
from solver.qp import (
    SOLVERS,
    ClarabelBackend,
    MPCProblem,
    MPCSettings,
    PiqpBackend,
    QPData,
    Solution,
    make_backend,
)

BC_SETTINGS = load_network("astlingen").bc_settings or {}  # the benchmark's base case

TOL_TIGHT = 1e-6


@pytest.fixture(scope="module")
def model():
    return build_model(load_network("astlingen"))


class Spy:
    """A back end that records every call of the one it wraps."""

    def __init__(self, inner) -> None:
        self.inner = inner
        self.name = inner.name
        self.solutions: list[Solution] = []

    def solve(self, qp: QPData) -> Solution:
        self.solutions.append(self.inner.solve(qp))
        return self.solutions[-1]


class FailsFirst:
    """Fails (no point, status SCRIPTED_FAIL) on its first ``n`` solves, then solves with PIQP."""

    name = "fails-first"

    def __init__(self, n: int) -> None:
        self.n = n
        self.calls = 0
        self.inner = make_backend("piqp", 1e-7)

    def solve(self, qp: QPData) -> Solution:
        self.calls += 1
        if self.calls <= self.n:
            return Solution(None, "SCRIPTED_FAIL", False, 7)
        return self.inner.solve(qp)


def state(model, fill: float = 0.6, level: float = 1.0):
    vmax = np.array([t.max_volume for t in model.network.tanks])
    x0 = np.zeros(model.nx)
    x0[: model.nt] = fill * vmax
    return x0, np.full((12, model.nw), level), np.full(model.nu, 0.05)


def rel(a: float, b: float) -> float:
    return abs(a - b) / max(1.0, abs(b))


def test_a_failed_solve_is_retried_and_the_retry_solution_used(model):
    """The first back end fails once: the retry back end is called once, its point is the plan,
    the status and iterations tell both; the next solve needs no retry."""
    x0, w, up = state(model)
    settings = MPCSettings(horizon=12, solver="piqp")
    assert settings.retry is not None
    retry = Spy(make_backend("clarabel", settings.retry.eps))
    first = FailsFirst(1)
    p = MPCProblem(model, settings, backend=first, retry_backend=retry)
    plan = p.solve(x0, w, None, None, up)
    assert len(retry.solutions) == 1 and first.calls == 1
    used = retry.solutions[0]
    assert plan.ok and plan.retried
    np.testing.assert_array_equal(plan.z, used.z)
    assert plan.status == f"SCRIPTED_FAIL; retried with clarabel: {used.status}"
    assert plan.iterations == 7 + used.iterations
    tight = MPCProblem(
        model,
        MPCSettings(horizon=12, solver="clarabel", cost_scale=1.0, eps=1e-10, retry_solver=None),
    )
    assert rel(plan.objective, tight.solve(x0, w, None, None, up).objective) < TOL_TIGHT
    again = p.solve(x0, w, None, None, up)
    assert again.ok and not again.retried and len(retry.solutions) == 1 and first.calls == 2
    assert rel(again.objective, plan.objective) < TOL_TIGHT


def test_without_a_retry_solver_a_failure_is_returned(model):
    x0, w, up = state(model)
    p = MPCProblem(model, MPCSettings(horizon=12, retry_solver=None), backend=FailsFirst(1))
    plan = p.solve(x0, w, None, None, up)
    assert not plan.ok and not plan.retried and plan.status == "SCRIPTED_FAIL"
    assert np.isnan(plan.objective) and np.isnan(plan.u).all() and p.retry_problem() is None


def test_the_recorded_piqp_stall_is_finished_by_the_retry(model):
    """A recorded all-tanks-full state where PIQP hit its iteration limit: with the project's
    settings the retry solver is called and finishes it at the tight reference's optimum; PIQP
    capped at one iteration (certain to fail) gives the same plan."""
    data = json.loads((Path(__file__).parent / "data" / "piqp_stall.json").read_text())
    x0, w, up = (np.array(data[k]) for k in ("x0", "w_mean", "u_prev"))
    tight = MPCProblem(
        model,
        MPCSettings(horizon=24, solver="clarabel", cost_scale=1.0, eps=1e-10, retry_solver=None),
    )
    best = tight.solve(x0, w, None, None, up)
    for backend in (None, PiqpBackend(max_iter=1)):
        retry = Spy(ClarabelBackend(1e-9, 1e-9, 1e-9))
        settings = MPCSettings(horizon=24, solver="piqp")
        p = MPCProblem(model, settings, backend=backend, retry_backend=retry)
        plan = p.solve(x0, w, None, None, up)
        assert len(retry.solutions) == 1, "PIQP no longer stalls here: refresh piqp_stall.json"
        assert plan.retried and plan.ok, plan.status
        assert plan.status.startswith("PIQP_MAX_ITER_REACHED; retried with clarabel: ")
        np.testing.assert_array_equal(plan.z, retry.solutions[0].z)
        assert rel(plan.objective, best.objective) < TOL_TIGHT


# What each back end says about an infeasible QP (inflows so negative that the tanks would go
# below empty even with every outlet shut). PIQP does not detect this infeasibility: it runs to
# its iteration limit (tried up to 5000). Every back end returns a finite point, which the plan
# keeps, with ok False.
INFEASIBLE_STATUS = {
    "piqp": "PIQP_MAX_ITER_REACHED",
    "clarabel": "PrimalInfeasible",
    "osqp": "primal infeasible",
    "highs": "Infeasible",
}
#: what the controller's status gives as the reason, by first solver (the QP path retries with
#: Clarabel; HiGHS falls back to that path)
QP_PATH = "PIQP_MAX_ITER_REACHED; retried with clarabel: PrimalInfeasible"
FALLBACK_REASON = {
    "piqp": QP_PATH,
    "clarabel": "PrimalInfeasible",
    "osqp": "primal infeasible; retried with clarabel: PrimalInfeasible",
    "highs": f"highs Infeasible -> piqp: {QP_PATH}",
}


def infeasible(model):
    x0 = np.zeros(model.nx)
    x0[: model.nt] = 100.0
    return x0, np.full((12, model.nw), -5.0)


@pytest.mark.parametrize("chance", [False, True], ids=["mpc", "ccmpc"])
@pytest.mark.parametrize("solver", SOLVERS)
def test_each_back_end_reports_an_infeasible_qp(model, solver, chance):
    x0, w = infeasible(model)
    settings = MPCSettings(horizon=12, chance=chance, solver=solver, retry_solver=None)
    plan = MPCProblem(model, settings).solve(x0, w, np.abs(w) / 6)
    assert not plan.ok and not plan.retried
    assert plan.status == INFEASIBLE_STATUS[solver]


def test_an_infeasible_qp_goes_to_the_retry_which_fails_too(model):
    x0, w = infeasible(model)
    plan = MPCProblem(model, MPCSettings(horizon=12, solver="piqp")).solve(x0, w)
    assert not plan.ok and plan.retried
    assert plan.status == "PIQP_MAX_ITER_REACHED; retried with clarabel: PrimalInfeasible"


@pytest.mark.parametrize("solver", SOLVERS)
def test_the_controller_falls_back_to_the_base_case_on_an_infeasible_qp(model, solver):
    """No usable plan: base-case settings, no planned flows or prediction, the solver's reason in
    the status; the flows the base case passed are the next solve's previous control."""
    net = model.network
    settings = MPCSettings(horizon=12, chance=True, solver=solver, skip_fill=0.0)
    ctl = MPCController(net, settings)
    x0, w = infeasible(model)
    vols = x0[: model.nt]
    action = ctl.act(vols, 0.0, ForecastWindow(w, np.abs(w) / 6))
    reason = FALLBACK_REASON[solver]
    assert action.status == f"fallback: solver status {reason}"
    assert action.solved and action.planned_flow is None and action.prediction is None
    assert action.settings == BC_SETTINGS
    assert action.solver is not None and action.solver.retried == (solver != "clarabel")
    assert action.info == {"solver_status": reason, "retried": solver != "clarabel"}
    bc_flows = [
        t.orifice.flow(BC_SETTINGS[t.orifice.name], vols[net.tank_index[t.name]] / t.area)
        for t in net.controlled
    ]
    np.testing.assert_allclose(ctl.u_prev, bc_flows)
    ctl.reset()  # the delay cells carry the negative inflow: the next QP would be infeasible too
    wet = ForecastWindow(np.full((12, 6), 1.0), np.full((12, 6), 1.0 / 6))
    assert ctl.act(vols, 0.0, wet).status.startswith("ok")
