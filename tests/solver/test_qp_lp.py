"""The back ends against the audited optimum (solver/qp/audit.py), the HiGHS LP path's
certificate and fall-back, and its kept basis.

States: 16 recorded in closed loops of oct2005 (tests/solver/data/qp_states.json, 8 MPC and 8
CC-MPC, half with a full tank; written by ``python bench/lp_weight.py --dump``) and seeded
random ones (some tanks exactly full). An error is ``max(f - lower, upper - f) / max(1,
|upper|)``, the largest distance from the optimum that the audited bracket allows.

OSQP is not in the comparison: first order, it reaches 1e-4 on a small share of these states
even rescaled and warm-started (``bench/solvers.py`` shows its errors), so
a bound on its error would test nothing but its iteration cap. Its infeasible case is in
test_qp_backends.py.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from solver.model import build_model
from solver.network import load_network
from solver.qp import (
    Audit,
    Auditor,
    HighsBackend,
    MPCProblem,
    MPCSettings,
    lp_bound,
    polish,
    relative_gap,
    row_bounds,
)
from solver.qp.audit import HIGHS_TOL, highs_options
from solver.qp.highs import ITERATION_LIMIT

DATA = Path(__file__).parent / "data" / "qp_states.json"
N = 24
#: the largest error allowed, per back end with the project's settings. HiGHS: certified to
#: 1e-6 on its LP, violation <= 1e-12; the L1 stand-in for the roughness adds up to ~1.4e-5
#: (bench/lp_weight.py), so the issue's 1e-4. PIQP and Clarabel at eps 1e-7 return points that
#: violate constraints by up to ~1e-8, and at T1's overflow weight (7.2e6 per m3/s) that buys a
#: cost up to 2.2e-3 below the optimum of a dry-weather state (recorded MPC state 6): 5e-3.
TOL = {"highs": 1e-4, "clarabel": 5e-3, "piqp": 5e-3}
#: a point with violation <= 1e-12 can buy ~1e-12 * 7.2e6 of cost: "below the lower bound"
#: means below by more than this (relative)
BELOW = 1e-6
Case = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]


@pytest.fixture(scope="module")
def model():
    return build_model(load_network("astlingen"))


def recorded(ctrl: str) -> list[Case]:
    def arr(s: dict, key: str) -> np.ndarray:
        return np.array(s[key], dtype=float)

    data = json.loads(DATA.read_text())[ctrl]
    return [
        (arr(s, "x0"), arr(s, "w_mean"), arr(s, "w_std"), arr(s, "var_x0"), arr(s, "u_prev"))
        for s in data
    ]


def random_states(model, n: int, seed: int) -> list[Case]:
    """Seeded states: fills in [0, 1] with every third tank exactly full, inflows from dry to
    heavy, a previous control, no cell water."""
    rng = np.random.default_rng(seed)
    vmax = np.array([t.max_volume for t in model.network.tanks])
    out = []
    for j in range(n):
        fill = rng.uniform(0.0, 1.0, model.nt)
        fill[j % 3 :: 3] = 1.0
        x0 = np.zeros(model.nx)
        x0[: model.nt] = fill * vmax
        w = rng.uniform(0.0, 0.05 + 0.3 * (j % 3), (N, model.nw))
        umax = np.array([t.max_flow for t in model.network.controlled])
        out.append((x0, w, w / 6, np.zeros(model.nx), rng.uniform(0, 1, model.nu) * umax))
    return out


@pytest.fixture(scope="module")
def cases(model) -> dict[str, list[tuple[Case, Audit]]]:
    """Per controller: every state with its audit."""
    out = {}
    for ctrl, chance in (("mpc", False), ("ccmpc", True)):
        auditor = Auditor(model, MPCSettings(horizon=N, chance=chance))
        states = recorded(ctrl) + random_states(model, 6, seed=7 if chance else 3)
        out[ctrl] = [(s, auditor.audit(*s)) for s in states]
    return out


def error(f: float, a: Audit) -> float:
    return max(f - a.lower, a.upper - f) / max(1.0, abs(a.upper))


def test_the_audit_brackets_the_optimum_tightly(cases):
    """A point with violation <= 1e-12 and a rigorous bound at most 2e-5 apart (relative) on
    every state; the recorded ones include full tanks. Without the cost of stored water every
    bracket is within 2.4e-6 (the next test holds the recorded MPC states to 1e-5); with the
    default one recorded MPC state 4 is 1.25e-5 wide (4.6e-5 at store_weight 1e-4): the best
    point is then HiGHS's L1 plan (Clarabel's, closer to the bound, costs more once polished
    into the constraints), at the distance of :data:`TOL`'s L1 stand-in."""
    assert sum(json.loads(DATA.read_text())["mpc"][i]["full"] for i in range(8)) >= 3
    for ctrl, items in cases.items():
        for _, a in items:
            assert a.z is not None and a.violation <= 1e-12, (ctrl, a.status)
            # below zero by the points' violations: with the default cost recorded MPC state
            # 7's point (violation 7e-16, T1's weight 7.2e6 per m3/s) is 5e-9 below the bound
            # of 1406, state 6's (8.9e-16; HiGHS at 1e-10) 1.2e-8 below that of -6.407: what
            # a violation of 1e-15 on two rows at T1's weight is worth (1.4e-8), not more
            assert a.upper - a.lower >= -1e-11 * max(1.0, abs(a.upper)) - 2e-8, (ctrl, a.width)
            assert a.width <= 2e-5, (ctrl, a.width)


def test_the_audit_runs_highs_at_the_tolerance_it_asks_for(model, cases):
    """The audit's HiGHS solves (the L1 plan, the flat LP's bound, the linearized cost) run at
    1e-10, not at HiGHS's default 1e-7; a tolerance HiGHS refuses (1e-11: below its lower
    bound) stops the audit at its first HiGHS solve, with the option's name and value."""
    state = cases["mpc"][0][0]
    auditor = Auditor(model, MPCSettings(horizon=N, chance=False))
    auditor.audit(*state)
    for backend in (auditor.l1.backend, auditor.flat.backend, auditor.lin):
        for name in ("primal_feasibility_tolerance", "dual_feasibility_tolerance"):
            assert backend._h.getOptionValue(name)[1] == HIGHS_TOL == 1e-10, name
    assert highs_options(1e-9) == dict.fromkeys(
        ("primal_feasibility_tolerance", "dual_feasibility_tolerance"), 1e-9
    )
    refused = Auditor(model, MPCSettings(horizon=N, chance=False), highs_tol=1e-11)
    with pytest.raises(ValueError, match="HiGHS refused the option primal_feasibility_tolerance"):
        refused.audit(*state)


def test_the_audit_is_tight_without_the_cost_of_stored_water(model):
    """The recorded MPC states audited with store_weight 0: every bracket within 1e-5."""
    auditor = Auditor(model, MPCSettings(horizon=N, store_weight=0.0))
    for s in recorded("mpc"):
        a = auditor.audit(*s)
        assert a.z is not None and a.violation <= 1e-12, a.status
        assert -1e-12 <= a.width <= 1e-5, a.width


@pytest.mark.parametrize("ctrl", ["mpc", "ccmpc"])
@pytest.mark.parametrize("solver", ["highs", "piqp", "clarabel"])
def test_each_back_end_is_within_its_tolerance_of_the_audit(model, cases, solver, ctrl):
    """The project's settings for each solver (with its retry / fall-back): every plan ok and
    within TOL[solver] of the audited optimum; HiGHS's never below the rigorous lower bound."""
    p = MPCProblem(model, MPCSettings(horizon=N, chance=ctrl == "ccmpc", solver=solver))
    for s, a in cases[ctrl]:
        plan = p.solve(*s)
        assert plan.ok, plan.status
        assert error(plan.objective, a) <= TOL[solver], (plan.status, error(plan.objective, a))
        if solver == "highs":
            assert plan.objective >= a.lower - BELOW * max(1.0, abs(a.lower))


@pytest.mark.parametrize("ctrl", ["mpc", "ccmpc"])
def test_highs_plans_are_certified_and_the_bound_is_below_every_feasible_point(model, cases, ctrl):
    """Every HiGHS plan carries a bound within cert_gap of its LP objective; the bound is below
    the LP objective of the audited point (lifted into the LP: feasible there), and stays a
    valid bound with the duals perturbed (the projection), only looser."""
    p = MPCProblem(model, MPCSettings(horizon=N, chance=ctrl == "ccmpc", solver="highs"))
    for s, a in cases[ctrl]:
        plan = p.solve(*s)
        assert plan.ok and not plan.retried and plan.bound is not None and plan.gap is not None
        assert plan.gap <= p.settings.cert_gap
        qp, _ = p.data(*s)
        lifted = polish(p, qp, np.concatenate([a.z, np.zeros(p.nz - a.z.size)]))
        violation = qp.violation(lifted)
        assert violation <= 1e-12
        sol = p.backend.solve(p.scaled(qp))
        assert sol.y is not None
        # weak duality at a point feasible to within ``violation``: its objective is at least
        # the bound less what the duals (unscaled) make of that violation
        slack = p.cost_scale * float(np.abs(sol.y).sum()) * violation
        assert plan.bound <= qp.objective(lifted) + slack + 1e-12 * max(1.0, abs(plan.bound))
        # the duals of this very state, perturbed: still a bound, a looser one
        rng = np.random.default_rng(0)
        y = sol.y * (1.0 + 1e-3 * rng.standard_normal(sol.y.size)) + 1e-6 * rng.standard_normal(
            sol.y.size
        )
        lo, hi = p.box_maker.box(qp, s[4])
        sc = p.scaled(qp)
        loose = lp_bound(sc.q, sc.const, p.box_maker.AT, *row_bounds(sc), lo, hi, y, True)
        assert loose * p.cost_scale <= plan.bound + 1e-9 * max(1.0, abs(plan.bound))
        assert relative_gap(qp.objective(lifted), loose * p.cost_scale) < np.inf


def test_warm_starts_never_change_the_answer(model, cases):
    """The same states, shuffled, on one problem (kept basis) and on a fresh problem each
    (cold): the same costs within 1e-6, both certified."""
    rng = np.random.default_rng(11)
    for ctrl in ("mpc", "ccmpc"):
        settings = MPCSettings(horizon=N, chance=ctrl == "ccmpc", solver="highs")
        warm = MPCProblem(model, settings)
        items = cases[ctrl] * 2
        for j in rng.permutation(len(items)):
            s, _ = items[j]
            a = warm.solve(*s)
            b = MPCProblem(model, settings).solve(*s)
            assert a.ok and b.ok and not a.retried and not b.retried
            # the LP's optimum is the same; a degenerate LP may end on another optimal vertex,
            # whose eq.-43 cost differs within the L1 stand-in's error (1.5e-6 seen)
            qp, _ = warm.data(*s)
            la, lb = qp.objective(a.z), qp.objective(b.z)
            assert abs(la - lb) <= 1e-9 * max(1.0, abs(lb))
            assert abs(a.objective - b.objective) <= TOL["highs"] * max(1.0, abs(b.objective))


def test_the_basis_is_kept_between_solves(model, cases):
    """Solving the same state again takes no simplex iteration; forgetting the basis does."""
    s, _ = cases["ccmpc"][3]
    settings = MPCSettings(horizon=N, chance=True, solver="highs")
    p = MPCProblem(model, settings)
    first = p.solve(*s)
    again = p.solve(*s)
    assert first.iterations > 0 and again.iterations == 0
    cold = MPCProblem(model, settings, backend=HighsBackend(warm=False))
    cold.solve(*s)
    assert cold.solve(*s).iterations > 0


def test_further_highs_options_are_in_force_and_a_wrong_one_is_named(model, cases):
    """HighsBackend(options=...): set over the project's own; one HiGHS refuses stops the
    setup with its name and value (none is silently ignored)."""
    s, _ = cases["mpc"][0]
    settings = MPCSettings(horizon=N, chance=False, solver="highs")
    p = MPCProblem(model, settings, backend=HighsBackend(options={"simplex_strategy": 4}))
    assert p.solve(*s).ok
    assert p.backend._h.getOptionValue("simplex_strategy")[1] == 4
    assert p.backend._h.getOptionValue("presolve")[1] == "off"  # the project's own stay
    bad = MPCProblem(model, settings, backend=HighsBackend(options={"no_such_option": 1}))
    with pytest.raises(ValueError, match="HiGHS refused the option no_such_option = 1"):
        bad.solve(*s)


def test_the_time_limit_is_per_solve_not_per_instance(model, cases):
    """HiGHS's run clock adds up over the runs of one instance; the limit holds for each solve,
    so a long-lived problem (a year, an operations loop) keeps solving once the instance has
    spent more than time_limit in HiGHS altogether (before: every later solve "Time limit
    reached" and the QP fall-back)."""
    s, _ = cases["ccmpc"][3]
    limit = 0.2
    p = MPCProblem(
        model,
        MPCSettings(horizon=N, chance=True, solver="highs"),
        backend=HighsBackend(warm=False, time_limit=limit),  # cold: every solve costs time
    )
    runs = 0
    while p.backend._h is None or p.backend._h.getRunTime() < 2.0 * limit:
        plan = p.solve(*s)
        assert plan.ok and not plan.retried, (runs, plan.status)
        runs += 1
        assert runs < 100_000
    for _ in range(3):  # past twice the limit in all
        plan = p.solve(*s)
        assert plan.ok and not plan.retried and plan.status == "Optimal"


def test_a_solve_at_its_iteration_limit_falls_back_and_says_so(model, cases):
    """The iteration limit is the deterministic bound of a solve: with 1 iteration allowed the
    LP stops ("Iteration limit reached"), the QP path (PIQP) plans instead, the status and
    ``retried`` record it, and the plan is at the optimum; the same state again does the same.
    The project's own limit is far above what the state needs."""
    s, a = cases["ccmpc"][3]
    settings = MPCSettings(horizon=N, chance=True, solver="highs")
    p = MPCProblem(model, settings, backend=HighsBackend(warm=False, iteration_limit=1))
    for _ in range(2):
        plan = p.solve(*s)
        assert plan.ok and plan.retried
        assert plan.status == "highs Iteration limit reached -> piqp: PIQP_SOLVED"
        assert p.backend._h.getOptionValue("simplex_iteration_limit")[1] == 1
        assert error(plan.objective, a) <= TOL["piqp"]
    default = MPCProblem(model, settings)
    plan = default.solve(*s)
    assert plan.ok and not plan.retried and plan.status == "Optimal"
    assert 0 < plan.iterations < ITERATION_LIMIT // 10
    with pytest.raises(ValueError, match="iteration_limit must be >= 0, got -1"):
        HighsBackend(iteration_limit=-1)


def test_an_uncertified_solve_falls_back_to_the_qp_path(model, cases):
    """A certificate no solve can pass (cert_gap < 0): HiGHS once warm, once cold, then PIQP;
    the status says so and the plan is PIQP's, at the optimum."""
    s, a = cases["mpc"][0]
    p = MPCProblem(model, MPCSettings(horizon=N, solver="highs", cert_gap=-1.0))
    plan = p.solve(*s)
    assert plan.ok and plan.retried
    assert plan.status.startswith("highs Optimal (cold restart) uncertified (gap ")
    assert plan.status.endswith("-> piqp: PIQP_SOLVED")
    assert error(plan.objective, a) <= TOL["piqp"]


def test_above_cold_restart_columns_a_refused_solve_goes_straight_to_the_qp_path(model, cases):
    """MPCSettings.cold_restart_columns: an LP with more columns than that is not solved again
    from no basis when its certificate refuses the warm solve; the QP path plans at once and
    the status says why (without "(cold restart)"). A negative value is refused by name."""
    s, a = cases["mpc"][0]
    for columns, cold in ((10**9, True), (0, False)):
        settings = MPCSettings(
            horizon=N, solver="highs", cert_gap=-1.0, cold_restart_columns=columns
        )
        plan = MPCProblem(model, settings).solve(*s)
        assert plan.ok and plan.retried
        head = "highs Optimal (cold restart) uncertified" if cold else "highs Optimal uncertified"
        assert plan.status.startswith(head + " (gap "), plan.status
        assert plan.status.endswith("-> piqp: PIQP_SOLVED")
        assert error(plan.objective, a) <= TOL["piqp"]
    with pytest.raises(ValueError, match="cold_restart_columns must be >= 0, got -1"):
        MPCSettings(cold_restart_columns=-1)


def test_an_infeasible_lp_says_so_and_uses_the_fall_back(model, cases):
    """Inflows so negative that the tanks would go below empty: HiGHS says Infeasible, the QP
    path says so too; the next feasible state is certified again from the same instance."""
    x0 = np.zeros(model.nx)
    x0[: model.nt] = 100.0
    w = np.full((N, model.nw), -5.0)
    p = MPCProblem(model, MPCSettings(horizon=N, chance=True, solver="highs"))
    plan = p.solve(x0, w, np.abs(w) / 6)
    assert not plan.ok and plan.retried
    assert plan.status == (
        "highs Infeasible -> piqp: PIQP_MAX_ITER_REACHED; retried with clarabel: PrimalInfeasible"
    )
    s, a = cases["ccmpc"][0]
    after = p.solve(*s)
    assert after.ok and not after.retried and error(after.objective, a) <= TOL["highs"]


def test_pinned_outlets_with_highs(model, cases):
    """A pinned outlet (a manual override) keeps its flow in the LP too; its cost is within
    TOL of the audited optimum with the same pin, and never above the QP path's by more than
    1e-5 (Clarabel at 1e-10 ends 7.5e-6 above HiGHS's point here with the default cost of stored
    water, 3e-5 at store_weight 1e-4)."""
    (x0, w, sd, vx, up), _ = cases["mpc"][2]
    pins = {1: 0.05}
    h = MPCProblem(model, MPCSettings(horizon=N, solver="highs")).solve(x0, w, sd, vx, up, pins)
    clarabel = MPCProblem(model, MPCSettings(horizon=N, solver="clarabel", eps=1e-10))
    q = clarabel.solve(x0, w, sd, vx, up, pins)
    assert h.ok and not h.retried
    np.testing.assert_allclose(h.u[:, 1], 0.05, atol=1e-12)
    a = Auditor(model, MPCSettings(horizon=N)).audit(x0, w, sd, vx, up, pins)
    assert error(h.objective, a) <= TOL["highs"]
    assert h.objective >= a.lower - BELOW * max(1.0, abs(a.lower))
    assert h.objective - q.objective <= 1e-5 * max(1.0, abs(q.objective))


def test_settings_of_the_lp_path():
    s = MPCSettings(solver="highs")
    assert MPCSettings().solver == "highs" and MPCSettings().l1  # the default is the LP path
    assert s.l1 and not MPCSettings(solver="piqp").l1
    assert MPCSettings(solver="piqp", roughness="l1").l1
    retry = s.retry
    assert retry is not None and retry.solver == "piqp" and not retry.l1
    assert retry.retry_solver == "clarabel" and retry.retry is not None
    assert MPCSettings(solver="highs", retry_solver=None).retry is None
    with pytest.raises(ValueError, match="roughness must be 'l1'"):
        MPCSettings(solver="highs", roughness="quadratic")
    with pytest.raises(ValueError, match="roughness must be"):
        MPCSettings(roughness="l2")


def test_the_highs_banner_never_reaches_stdout(tmp_path):
    """HiGHS prints a banner on stdout with its first instance; a solve prints nothing."""
    code = (
        "import numpy as np\n"
        "from solver.model import build_model\n"
        "from solver.network import load_network\n"
        "from solver.qp import MPCProblem, MPCSettings\n"
        "m = build_model(load_network('astlingen'))\n"
        "p = MPCProblem(m, MPCSettings(horizon=4, solver='highs'))\n"
        "x0 = np.zeros(m.nx); x0[: m.nt] = 100.0\n"
        "plan = p.solve(x0, np.full((4, m.nw), 0.1))\n"
        "assert plan.ok, plan.status\n"
    )
    root = Path(__file__).resolve().parents[2]
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env={"PYTHONPATH": str(root), "PATH": ""},
        check=True,
    )
    assert out.stdout == ""
