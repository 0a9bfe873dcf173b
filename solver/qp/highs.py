"""HiGHS (dual simplex) on the LP form of the problem, with the basis kept between solves.

The model is passed once; every later solve changes only the costs, the column bounds and the
row bounds in place, so HiGHS starts from the previous optimal basis (one instance belongs to
one :class:`~solver.qp.problem.MPCProblem`, which lives for a whole closed-loop run, skip gaps
included). Presolve is off: it would discard the basis. The returned ``Solution.y`` are the row
duals (``c - A'y`` = reduced costs) that :mod:`solver.qp.lp` turns into a certificate.
"""

from __future__ import annotations

import os
import sys
from typing import Any

import numpy as np

from solver.qp.backends import Solution
from solver.qp.bounds import row_bounds, rows_of
from solver.qp.data import QPData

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
        time_limit: float = 10.0,
    ) -> None:
        self.primal_tol = primal_tol
        self.dual_tol = dual_tol
        self.strategy = strategy
        self.warm = warm  # False: forget the basis before every solve (cold starts)
        self.time_limit = time_limit
        self._h: Any = None
        self._cols: np.ndarray | None = None
        self._rows: np.ndarray | None = None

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
            ("threads", 1),
        ):
            h.setOptionValue(name, value)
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
        self._h = h
        self._cols = np.arange(qp.n, dtype=np.int32)
        self._rows = np.arange(A.shape[0], dtype=np.int32)

    def solve(self, qp: QPData) -> Solution:
        if self._h is None:
            self._setup(qp)
        else:
            h, cols, rows = self._h, self._cols, self._rows
            assert cols is not None and rows is not None
            if not self.warm:
                h.clearSolver()
            lo, hi = row_bounds(qp)
            h.changeColsCost(cols.size, cols, qp.q)
            h.changeColsBounds(cols.size, cols, qp.lb, qp.ub)
            h.changeRowsBounds(rows.size, rows, lo, hi)
            h.changeObjectiveOffset(qp.const)
        h = self._h
        h.run()
        status = h.modelStatusToString(h.getModelStatus())
        iters = int(h.getInfo().simplex_iteration_count)
        if status != "Optimal":
            return Solution(None, status, False, iters)
        sol = h.getSolution()
        return Solution(np.asarray(sol.col_value), status, True, iters, y=np.asarray(sol.row_dual))
