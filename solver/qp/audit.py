"""The audited optimum of one MPC / CC-MPC problem: a bracket [lower, upper] of its optimal cost.

* upper: the cost (eq. 43/47, quadratic roughness) of the best candidate point whose largest
  constraint violation is at most ``MAX_VIOLATION`` (1e-12, scaled units) after polishing.
  Candidates: Clarabel at 1e-12 (looser if it stops short) on the QP, and HiGHS at 1e-10 on the
  L1 form (its point, without the difference variables, is a point of the QP). 1e-10 is the
  smallest feasibility tolerance HiGHS accepts: it refuses 1e-11 (``setOptionValue`` returns
  ``kError``) and keeps its default of 1e-7, which earlier audits ran at; an option HiGHS refuses
  is now an error (:func:`highs_options`). Polishing clips
  each variable into its bounds and recomputes the predicted states from the dynamics, so the
  equalities hold to rounding; what the inequalities then say is measured, not assumed.
* lower: the larger of two rigorous bounds (:mod:`solver.qp.bounds`): the linearization of the
  QP's cost at Clarabel's point with Clarabel's duals, and the LP without the roughness term
  (roughness >= 0 everywhere) with HiGHS's duals.

"Within 1e-4 of the optimum" is then ``(f - lower) / max(1, |lower|) <= 1e-4`` for a point that
is feasible to the tolerance, and ``f < lower`` means the point buys its cost with infeasibility.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse as sp

from solver.model import LinearModel
from solver.qp.backends import ClarabelBackend
from solver.qp.bounds import lp_bound, rows_of
from solver.qp.data import QPData
from solver.qp.highs import HighsBackend
from solver.qp.lp import polish
from solver.qp.problem import MPCProblem
from solver.qp.settings import MPCSettings

MAX_VIOLATION = 1e-12
CLARABEL_TOLS = (1e-12, 1e-11, 1e-10)
HIGHS_TOL = 1e-10  # primal and dual feasibility: HiGHS's lower bound for both options


def highs_options(tol: float = HIGHS_TOL) -> dict[str, float]:
    """HiGHS's feasibility tolerances at ``tol``, as :class:`~solver.qp.highs.HighsBackend`
    options: it checks each when it sets it, and a value HiGHS refuses (below its lower bound
    of 1e-10, say) stops the solve with ``ValueError`` naming the option, where HiGHS alone
    would keep its default (1e-7) and say so only in a log the back end turns off."""
    return {"primal_feasibility_tolerance": tol, "dual_feasibility_tolerance": tol}


def _highs(tol: float) -> HighsBackend:
    """A cold-started HiGHS back end at ``tol`` (the tolerances passed as checked options)."""
    return HighsBackend(tol, tol, warm=False, options=highs_options(tol))


@dataclass
class Audit:
    lower: float  # rigorous lower bound of the optimal cost
    upper: float  # cost of the best point with violation <= MAX_VIOLATION (nan: none)
    z: np.ndarray | None  # that point (the QP's layout)
    violation: float  # its violation
    source: str  # "clarabel" or "highs"; "" without a point
    status: str  # what the solvers said

    @property
    def width(self) -> float:
        """(upper - lower) / max(1, |upper|): how tight the bracket is."""
        return (self.upper - self.lower) / max(1.0, abs(self.upper))

    def error(self, f: float) -> float:
        """How far the cost ``f`` is above the optimum at most: (f - lower) / max(1, |lower|)."""
        return (f - self.lower) / max(1.0, abs(self.lower))


class Auditor:
    """The audits of one controller configuration (keeps its solvers between audits)."""

    def __init__(
        self, model: LinearModel, settings: MPCSettings, highs_tol: float = HIGHS_TOL
    ) -> None:
        base = replace(settings, retry_solver=None, cost_scale=1.0, eps=1e-10)
        self.qp = MPCProblem(model, replace(base, solver="clarabel", roughness="quadratic"))
        self.flat_P = sp.csc_matrix((self.qp.nz, self.qp.nz))
        self.l1 = MPCProblem(
            model,
            replace(base, solver="highs", roughness="l1"),
            backend=_highs(highs_tol),
        )
        flat = replace(base, solver="highs", roughness="l1", l1_weight=0.0)
        self.flat = MPCProblem(model, flat, backend=_highs(highs_tol))
        self.lin = _highs(highs_tol)  # the QP's cost linearized at the best point
        self.lin_scale = MPCProblem(model, replace(settings, cost_scale=None)).cost_scale

    def polish(self, z: np.ndarray, qp: QPData) -> np.ndarray:
        """``z`` (a point of the QP, or of the L1 LP: its tail is dropped) polished."""
        return polish(self.qp, qp, z[: self.qp.nz])

    def clarabel(self, qp: QPData) -> tuple[np.ndarray | None, np.ndarray | None, str]:
        """Clarabel's point and conic duals at the tightest tolerance that solves."""
        import clarabel

        A = ClarabelBackend.conic_matrix(qp)
        b = ClarabelBackend.conic_rhs(qp)
        neq = qp.Aeq.shape[0]
        cones = [clarabel.ZeroConeT(neq), clarabel.NonnegativeConeT(A.shape[0] - neq)]
        status = "none"
        for tol in CLARABEL_TOLS:
            st = clarabel.DefaultSettings()
            st.verbose, st.presolve_enable, st.max_iter = False, False, 400
            st.tol_gap_abs = st.tol_gap_rel = st.tol_feas = tol
            sol = clarabel.DefaultSolver(sp.triu(qp.P, format="csc"), qp.q, A, b, cones, st).solve()
            status = f"clarabel {sol.status} at {tol:g}"
            if str(sol.status) == "Solved":
                return np.array(sol.x), np.array(sol.z), status
        return None, None, status

    def conic_bound(self, qp: QPData, z: np.ndarray, duals: np.ndarray) -> float:
        """The QP's bound from Clarabel's duals (``P z + q + A' dual = 0``, dual >= 0 on the
        inequality rows ``A z <= b``) through the cost's linearization at ``z``."""
        A = ClarabelBackend.conic_matrix(qp)
        b = ClarabelBackend.conic_rhs(qp)
        neq = qp.Aeq.shape[0]
        lo = np.concatenate([b[:neq], np.full(b.size - neq, -np.inf)])
        grad = qp.P @ z + qp.q
        const = qp.objective(z) - float(grad @ z)
        box_lo, box_hi = self.qp.box_maker.box(qp, None)
        return lp_bound(grad, const, A, lo, b, box_lo, box_hi, -duals)

    def linear_bound(self, qp: QPData, z: np.ndarray) -> float:
        """The QP's bound from HiGHS's duals of the LP with the cost linearized at ``z``: tight
        when ``z`` is optimal (then it is optimal for that LP too)."""
        grad = qp.P @ z + qp.q
        f = 1.0 / self.lin_scale
        lin = QPData(self.flat_P, grad * f, qp.Aeq, qp.beq, qp.G, qp.h, qp.lb, qp.ub)
        sol = self.lin.solve(lin)
        if sol.y is None:
            return -math.inf
        box_lo, box_hi = self.qp.box_maker.box(qp, None)
        A, rlo, rhi = rows_of(qp)
        const = qp.objective(z) - float(grad @ z)
        return lp_bound(grad, const, A, rlo, rhi, box_lo, box_hi, sol.y / f)

    def audit(
        self,
        x0: np.ndarray,
        w_mean: np.ndarray,
        w_std: np.ndarray | None = None,
        var_x0: np.ndarray | None = None,
        u_prev: np.ndarray | None = None,
        fixed: Mapping[int, float] | None = None,
    ) -> Audit:
        args = (x0, w_mean, w_std, var_x0, u_prev, fixed)
        qp, _ = self.qp.data(*args)
        z_c, duals, status = self.clarabel(qp)
        lowers, points = [], []
        if z_c is not None and duals is not None:
            lowers.append(self.conic_bound(qp, z_c, duals))
            points.append(("clarabel", z_c))
        plan = self.l1.solve(*args)
        status += f"; highs {plan.status}"
        if plan.z is not None:
            points.append(("highs", plan.z[: self.qp.nz]))
        flat = self.flat.solve(*args)
        if flat.bound is not None:
            # the LP's bound is of its own cost: eq. 43 without the roughness, which is >= 0
            lowers.append(flat.bound)
        best: tuple[float, np.ndarray | None, float, str] = (math.inf, None, math.inf, "")
        for name, z in points:
            zp = self.polish(z, qp)
            viol = qp.violation(zp)
            f = qp.objective(zp)
            if viol <= MAX_VIOLATION and f < best[0]:
                best = (f, zp, viol, name)
        if best[1] is not None:
            lowers.append(self.linear_bound(qp, best[1]))
        upper = best[0] if best[1] is not None else math.nan
        lower = max(lowers) if lowers else -math.inf
        return Audit(lower, upper, best[1], best[2], best[3], status)
