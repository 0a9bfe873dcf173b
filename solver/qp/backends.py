"""The QP solvers behind one protocol: PIQP, Clarabel and OSQP (and HiGHS for the LP form,
solver/qp/highs.py).

A back end is set up with the matrices of the first QP it solves and afterwards only updates
the vectors (the constraint layout of an :class:`~solver.qp.problem.MPCProblem` is fixed), so one
instance belongs to one problem. Every solver setting is a constructor argument and an attribute;
:func:`make_backend` gives the project's defaults for a solver name and tolerance.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np
import scipy.sparse as sp

from solver.qp.data import QPData, Solution
from solver.qp.settings import SOLVERS


class Backend(Protocol):
    name: str

    def solve(self, qp: QPData) -> Solution: ...


class PiqpBackend:
    """PIQP (sparse interior point): the LP path's fall-back; fast, and stops at ``max_iter``."""

    name = "piqp"

    def __init__(self, eps_abs: float = 1e-7, eps_rel: float = 1e-8, max_iter: int = 100) -> None:
        self.eps_abs = eps_abs
        self.eps_rel = eps_rel
        # typical solves take 15-60 iterations; the rest go to the retry solver
        self.max_iter = max_iter
        self._solver: Any = None

    def solve(self, qp: QPData) -> Solution:
        import piqp

        xl, xu = qp.lb, qp.ub
        if self._solver is None:
            s = piqp.SparseSolver()
            s.settings.eps_abs = self.eps_abs
            s.settings.eps_rel = self.eps_rel
            s.settings.verbose = False
            s.settings.max_iter = self.max_iter
            s.setup(qp.P, qp.q, qp.Aeq, qp.beq, qp.G, None, qp.h, xl, xu)
            self._solver = s
        else:
            self._solver.update(c=qp.q, b=qp.beq, h_u=qp.h, x_l=xl, x_u=xu)
        st = self._solver.solve()
        return Solution(
            np.array(self._solver.result.x),
            str(st).split(".")[-1],
            st == piqp.PIQP_SOLVED,
            int(self._solver.result.info.iter),
        )


class ClarabelBackend:
    """Clarabel (interior point, conic form): slower than PIQP, robust; the retry solver.

    The bounds become rows of the nonnegative cone; presolve stays off so that the constraint
    layout stays fixed for the vector updates."""

    name = "clarabel"

    def __init__(
        self, tol_gap_abs: float = 1e-7, tol_gap_rel: float = 1e-7, tol_feas: float = 1e-7
    ) -> None:
        self.tol_gap_abs = tol_gap_abs
        self.tol_gap_rel = tol_gap_rel
        self.tol_feas = tol_feas
        self._solver: Any = None

    @staticmethod
    def conic_rhs(qp: QPData) -> np.ndarray:
        """b of ``A z + s = b``: equalities, inequalities, then the finite bounds."""
        lbf, ubf = np.isfinite(qp.lb), np.isfinite(qp.ub)
        return np.concatenate([qp.beq, qp.h, -qp.lb[lbf], qp.ub[ubf]])

    @staticmethod
    def conic_matrix(qp: QPData) -> sp.csc_matrix:
        lbf, ubf = np.isfinite(qp.lb), np.isfinite(qp.ub)
        eye = sp.identity(qp.n, format="csr")
        return sp.vstack([qp.Aeq, qp.G, -eye[lbf], eye[ubf]], format="csc")

    def solve(self, qp: QPData) -> Solution:
        import clarabel

        b = self.conic_rhs(qp)
        if self._solver is None:
            A = self.conic_matrix(qp)
            st = clarabel.DefaultSettings()
            st.verbose = False
            st.tol_gap_abs = self.tol_gap_abs
            st.tol_gap_rel = self.tol_gap_rel
            st.tol_feas = self.tol_feas
            st.presolve_enable = False
            cones = [
                clarabel.ZeroConeT(qp.Aeq.shape[0]),
                clarabel.NonnegativeConeT(A.shape[0] - qp.Aeq.shape[0]),
            ]
            self._solver = clarabel.DefaultSolver(
                sp.triu(qp.P, format="csc"), qp.q, A, b, cones, st
            )
        else:
            self._solver.update(q=qp.q, b=b)
        sol = self._solver.solve()
        status = str(sol.status)
        return Solution(
            np.array(sol.x), status, status in ("Solved", "AlmostSolved"), int(sol.iterations)
        )


class OsqpBackend:
    """OSQP (ADMM, first order): cheap iterations, many of them at tight tolerances."""

    name = "osqp"

    def __init__(
        self,
        eps_abs: float = 1e-7,
        eps_rel: float = 1e-7,
        max_iter: int = 200000,
        polishing: bool = True,
        warm_starting: bool = True,
    ) -> None:
        self.eps_abs = eps_abs
        self.eps_rel = eps_rel
        self.max_iter = max_iter
        self.polishing = polishing
        self.warm_starting = warm_starting
        self._solver: Any = None

    def solve(self, qp: QPData) -> Solution:
        import osqp

        lo = np.concatenate([qp.beq, np.full(qp.G.shape[0], -np.inf), qp.lb])
        hi = np.concatenate([qp.beq, qp.h, qp.ub])
        if self._solver is None:
            eye = sp.identity(qp.n, format="csc")
            A = sp.vstack([qp.Aeq, qp.G, eye], format="csc")
            s = osqp.OSQP()
            s.setup(
                sp.triu(qp.P, format="csc"),
                qp.q,
                A,
                lo,
                hi,
                verbose=False,
                eps_abs=self.eps_abs,
                eps_rel=self.eps_rel,
                max_iter=self.max_iter,
                polishing=self.polishing,
                warm_starting=self.warm_starting,
            )
            self._solver = s
        else:
            self._solver.update(q=qp.q, l=lo, u=hi)
        res = self._solver.solve()
        status = str(res.info.status)
        return Solution(
            np.array(res.x), status, status.lower().startswith("solved"), int(res.info.iter)
        )


def make_backend(solver: str, eps: float) -> Backend:
    """The back end ``solver`` with the project's settings for tolerance ``eps``."""
    if solver == "piqp":
        return PiqpBackend(eps_abs=eps, eps_rel=eps * 1e-1)
    if solver == "clarabel":
        return ClarabelBackend(tol_gap_abs=eps, tol_gap_rel=eps, tol_feas=eps)
    if solver == "osqp":
        return OsqpBackend(eps_abs=eps, eps_rel=eps)
    if solver == "highs":  # feasibility tolerances 1e-3 eps: 1e-10 at the default eps
        from solver.qp.highs import HighsBackend

        return HighsBackend(primal_tol=eps * 1e-3, dual_tol=eps * 1e-3)
    raise ValueError(f"unknown solver {solver!r}; choose one of {', '.join(SOLVERS)}")
