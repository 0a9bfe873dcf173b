"""HiGHS (dual simplex) on the LP form of the problem, with the basis kept between solves.

The model is passed once; every later solve changes only the costs, the column bounds and the
row bounds in place, so HiGHS starts from the previous optimal basis (one instance belongs to
one :class:`~solver.qp.problem.MPCProblem`, which lives for a whole closed-loop run, skip gaps
included). Presolve is off: it would discard the basis. The returned ``Solution.y`` are the row
duals (``c - A'y`` = reduced costs) that :mod:`solver.qp.lp` turns into a certificate.

A solve stops at :data:`ITERATION_LIMIT` simplex iterations, a bound that does not depend on
the machine's load; one that reaches it returns no point ("Iteration limit reached") and goes to
the QP path like any failed solve. The wall-clock :data:`TIME_LIMIT` is a guard far above it.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Mapping
from typing import Any

import numpy as np

from solver.qp.bounds import rows_of
from solver.qp.data import QPData, Solution

#: simplex iterations a solve may take before it goes to the QP path (the deterministic bound:
#: the same LPs stop at the same iteration on any machine and load). Measured (docs/benchmarks.md,
#: "Issue 30, session 2"): Astlingen's largest solve takes 793 (oct2005 and aug2008, MPC and
#: CC-MPC, a cold start), bench/scale.py's K = 24 network 3,732, K = 96 12,008 (its first
#: solve, from no basis; one of its 144 later solves reached the limit in a loop with cold
#: restarts)
ITERATION_LIMIT = 20_000
#: s per solve: a last-resort guard only, far above what ITERATION_LIMIT takes (wall-clock time
#: depends on the machine's load, so a solve that reaches it is not reproducible)
TIME_LIMIT = 300.0

_quiet = False


def _new_highs() -> Any:
    """A Highs instance; the library's banner (printed on stdout by the first one in a
    process) is sent to /dev/null so that it cannot mix with a command's output."""
    global _quiet
    import highspy

    if _quiet:
        return highspy.Highs()
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            h = highspy.Highs()
    finally:
        os.dup2(saved, 1)
        os.close(saved)
    _quiet = True
    return h


class HighsBackend:
    """HiGHS simplex (dual by default) for an LP (``qp.P`` must be zero)."""

    name = "highs"

    def __init__(
        self,
        primal_tol: float = 1e-10,
        dual_tol: float = 1e-10,
        strategy: int = 1,  # simplex_strategy: 1 dual, 4 primal
        warm: bool = True,
        time_limit: float = TIME_LIMIT,  # s, per solve
        iteration_limit: int = ITERATION_LIMIT,  # simplex iterations, per solve
        options: Mapping[str, Any] | None = None,
    ) -> None:
        self.primal_tol = primal_tol
        self.dual_tol = dual_tol
        self.strategy = strategy
        self.warm = warm  # False: forget the basis before every solve (cold starts)
        self.time_limit = time_limit
        if iteration_limit < 0:
            raise ValueError(f"HighsBackend: iteration_limit must be >= 0, got {iteration_limit}")
        self.iteration_limit = int(iteration_limit)
        # further HiGHS options (name -> value), set after the project's own and over them
        self.options = dict(options or {})
        self._h: Any = None
        self._last: tuple[np.ndarray, ...] = ()
        self._const = 0.0

    def _setup(self, qp: QPData) -> None:
        import highspy

        if qp.P.nnz and np.any(qp.P.data):
            raise ValueError("the highs back end solves LPs: the problem has a quadratic cost")
        A, lo, hi = rows_of(qp)
        A = A.tocsc()
        h = _new_highs()
        for name, value in (
            ("output_flag", False),
            ("presolve", "off"),
            ("solver", "simplex"),
            ("simplex_strategy", self.strategy),
            ("primal_feasibility_tolerance", self.primal_tol),
            ("dual_feasibility_tolerance", self.dual_tol),
            ("time_limit", self.time_limit),
            ("simplex_iteration_limit", self.iteration_limit),
            ("threads", 1),
            *self.options.items(),
        ):  # every option checked: HiGHS keeps its default for one it refuses (e.g. 1e-11)
            if h.setOptionValue(name, value) == highspy.HighsStatus.kError:
                raise ValueError(f"HiGHS refused the option {name} = {value!r}")
        lp = highspy.HighsLp()
        lp.num_col_, lp.num_row_ = qp.n, A.shape[0]
        lp.col_cost_, lp.col_lower_, lp.col_upper_ = qp.q, qp.lb, qp.ub
        lp.row_lower_, lp.row_upper_ = lo, hi
        lp.offset_ = qp.const
        lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
        lp.a_matrix_.start_ = A.indptr
        lp.a_matrix_.index_ = A.indices
        lp.a_matrix_.value_ = A.data
        h.passModel(lp)
        h.disableCallbacks()  # highspy's Python callbacks cost ~1 ms a solve; none is used
        self._h = h
        self._last = (qp.q.copy(), qp.lb.copy(), qp.ub.copy(), qp.beq.copy(), qp.h.copy())
        self._const = qp.const
        self._neq = qp.beq.size
        self._n = qp.n

    def _update(self, qp: QPData) -> None:
        """Pass HiGHS only the costs and bounds that changed since the last solve (an unchanged
        cost keeps the basis dual feasible: the dual simplex goes on from it). The row bounds
        are those of :func:`~solver.qp.bounds.row_bounds`: ``beq`` on both sides of the
        equalities, ``(-inf, h]`` for ``G z <= h``; only the changed entries are compared and
        built. ``beq`` and ``h`` are kept as copies (a caller may change them in place), the
        costs and column bounds by reference."""
        h, (q0, lb0, ub0, beq0, h0) = self._h, self._last
        if not self.warm:
            h.clearSolver()
        i = np.flatnonzero(qp.q != q0).astype(np.int32)
        if i.size:
            h.changeColsCost(i.size, i, qp.q[i])
        i = np.flatnonzero((qp.lb != lb0) | (qp.ub != ub0)).astype(np.int32)
        if i.size:
            h.changeColsBounds(i.size, i, qp.lb[i], qp.ub[i])
        e = np.flatnonzero(qp.beq != beq0)
        g = np.flatnonzero(qp.h != h0)
        if e.size or g.size:
            rows = np.concatenate([e, g + self._neq]).astype(np.int32)
            lo = np.concatenate([qp.beq[e], np.full(g.size, -np.inf)])
            hi = np.concatenate([qp.beq[e], qp.h[g]])
            h.changeRowsBounds(rows.size, rows, lo, hi)
        if qp.const != self._const:
            h.changeObjectiveOffset(qp.const)
        self._last, self._const = (qp.q, qp.lb, qp.ub, qp.beq.copy(), qp.h.copy()), qp.const

    def solve(self, qp: QPData) -> Solution:
        if self._h is None:
            self._setup(qp)
        else:
            self._update(qp)
        return self._run()

    def solve_cold(self, qp: QPData) -> Solution:
        """The same LP again from no basis (after a warm solve the certificate refused: the
        kept basis can end at a point that uses the tolerance where T1 is full)."""
        self.solve(qp)  # the model up to date (no-op solve when it already is)
        self._h.clearSolver()
        sol = self._run()
        return sol._replace(status=f"{sol.status} (cold restart)")

    def _run(self) -> Solution:
        h = self._h
        # HiGHS checks time_limit against its run clock, which adds up over every run() of an
        # instance: a fixed limit of 10 s failed every solve after the instance's first 10 s
        # in HiGHS (a one-year series, a network of 24 tanks), each then going to the QP
        # fall-back. The limit is per solve: the clock so far plus time_limit. (The iteration
        # count is HiGHS's per run: simplex_iteration_limit holds for each solve as it is.)
        h.setOptionValue("time_limit", h.getRunTime() + self.time_limit)
        h.run()
        status = h.modelStatusToString(h.getModelStatus())
        iters = int(h.getInfoValue("simplex_iteration_count")[1])
        if status != "Optimal":
            return Solution(None, status, False, iters)
        sol = h.getSolution()
        z = np.fromiter(sol.col_value, dtype=float, count=self._n)
        y = np.fromiter(sol.row_dual, dtype=float, count=self._neq + self._last[4].size)
        return Solution(z, status, True, iters, y=y)
