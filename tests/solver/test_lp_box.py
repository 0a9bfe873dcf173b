"""The certificate's box of the coarse tail as a line in M (solver/qp/tail.py, ``unit_box``)
holds the step-by-step box (``Tail.box``) on every tail column, so the dual bound it gives is
as rigorous; with a pinned outlet the step-by-step box is used."""

from __future__ import annotations

import numpy as np
import pytest

from solver.model import build_model
from solver.network import load_network
from solver.qp import MPCProblem, MPCSettings, formulation_settings


@pytest.fixture(scope="module", params=[False, True], ids=["mpc", "ccmpc"])
def problem(request) -> MPCProblem:
    model = build_model(load_network("astlingen"))
    s = formulation_settings("priority", MPCSettings(chance=request.param, solver="highs"))
    return MPCProblem(model, s)


def states(p: MPCProblem, n: int, seed: int):
    """Seeded states: fills from empty to full (every third tank full), dry to heavy inflows,
    some water in the delay cells, a previous control."""
    rng = np.random.default_rng(seed)
    vmax = np.array([t.max_volume for t in p.model.network.tanks])
    for j in range(n):
        fill = rng.uniform(0.0, 1.0, p.nt)
        fill[j % 3 :: 3] = 1.0
        x0 = np.zeros(p.nx)
        x0[: p.nt] = fill * vmax
        x0[p.nt :] = rng.uniform(0.0, 0.5, p.nx - p.nt) * (j % 2)
        w = rng.uniform(0.0, 0.05 + 0.6 * (j % 4), (p.Nf, p.nw))
        yield x0, w, w / 6, np.zeros(p.nx), rng.uniform(0.0, 1.0, p.nu) * p.umax


def exact_tail(p: MPCProblem, qp, lo: np.ndarray, hi: np.ndarray):
    """The step-by-step tail box on top of the fine part of ``lo``, ``hi``."""
    tail = slice(p.layout.blocks["xT"].start, p.nz)
    lo2, hi2 = lo.copy(), hi.copy()
    lo2[tail], hi2[tail] = qp.lb[tail], qp.ub[tail]
    assert p.tail is not None
    p.tail.box(p, qp, lo2, hi2)
    return lo2, hi2


def test_the_line_holds_the_step_by_step_box(problem):
    p = problem
    bm = p.box_maker
    assert bm._tail_unit() is not None  # Astlingen: the line applies
    tail = slice(p.layout.blocks["xT"].start, p.nz)
    wider = 0
    for s in states(p, 24, seed=5):
        qp, _ = p.data(*s)
        lo, hi = bm.box(qp, s[4])
        lo2, hi2 = exact_tail(p, qp, lo, hi)
        assert np.all(np.isfinite(lo[tail]) | ~np.isfinite(lo2[tail]))
        tol = 1e-9 * (1.0 + np.abs(lo2[tail]))
        assert np.all(lo[tail] <= lo2[tail] + tol)
        tol = 1e-9 * (1.0 + np.abs(hi2[tail]))
        assert np.all(hi[tail] >= hi2[tail] - tol)
        wider += int(np.any(hi[tail] > hi2[tail] + tol))
    assert wider > 0  # the line is a coarser box, not the same one


def test_plans_are_still_certified(problem):
    p = problem
    for s in states(p, 8, seed=11):
        plan = p.solve(*s)
        assert plan.ok and not plan.retried
        assert plan.gap is not None and plan.gap <= p.settings.cert_gap


def test_a_pinned_outlet_takes_the_step_by_step_box(problem):
    p = problem
    s = next(states(p, 1, seed=2))
    qp, _ = p.data(*s, fixed={0: 0.1})
    lo, hi = p.box_maker.box(qp, s[4])
    lo2, hi2 = exact_tail(p, qp, lo, hi)
    np.testing.assert_array_equal(lo, lo2)
    np.testing.assert_array_equal(hi, hi2)
