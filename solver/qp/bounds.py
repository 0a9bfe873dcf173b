"""Rigorous lower bounds of an LP from any multipliers, and the finite box they need.

For ``min c'z + const`` subject to ``row_lo <= A z <= row_hi`` and ``z`` in a finite box
``[lo, hi]`` that holds an optimal point, every multiplier vector ``y`` gives

    c'z = y'(A z) + r'z,   r = c - A'y,
    f* >= const + sum_i min(y_i row_lo_i, y_i row_hi_i) + sum_j min(r_j lo_j, r_j hi_j).

``y`` need not be optimal or even dual feasible: ``r`` is recomputed from it, and a multiplier
whose row bound on the side it needs is infinite is projected to zero (weak duality for the
box-constrained Lagrangian). The bound is as rigorous as float64 arithmetic on these sums; the
solver's own tolerances do not enter. With ``y`` the solver's row duals at an optimal basis,
the bound meets the objective up to the dual infeasibility times the box width.

A convex QP is bounded the same way through the linearization of its cost at any point ``zb``
(:func:`qp_bound`): ``f(z) >= f(zb) + grad f(zb)'(z - zb)`` for every z.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from solver.qp.data import QPData


def lp_bound(
    c: np.ndarray,
    const: float,
    A: sp.spmatrix,
    row_lo: np.ndarray,
    row_hi: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    y: np.ndarray,
    transposed: bool = False,
) -> float:
    """The lower bound above; -inf when ``[lo, hi]`` is not finite where ``r`` needs it.
    ``transposed``: ``A`` is given as its transpose (A', e.g. kept in CSR for speed)."""
    y = np.array(y, dtype=float)
    pos, neg = y > 0, y < 0
    y[(pos & (row_lo == -np.inf)) | (neg & (row_hi == np.inf))] = 0.0
    pos, neg = y > 0, y < 0
    r = c - (A @ y if transposed else A.T @ y)
    rows = y[pos] @ row_lo[pos] + y[neg] @ row_hi[neg]
    up, down = r > 0, r < 0
    cols = r[up] @ lo[up] + r[down] @ hi[down]
    total = float(const + rows + cols)
    return total if np.isfinite(total) else -np.inf


def row_bounds(qp: QPData) -> tuple[np.ndarray, np.ndarray]:
    """row_lo, row_hi of :func:`rows_of` (without the matrix)."""
    lo = np.concatenate([qp.beq, np.full(qp.G.shape[0], -np.inf)])
    hi = np.concatenate([qp.beq, qp.h])
    return lo, hi


def rows_of(qp: QPData) -> tuple[sp.csr_matrix, np.ndarray, np.ndarray]:
    """The constraints of ``qp`` as ``row_lo <= A z <= row_hi``: equalities, then ``G z <= h``."""
    A = sp.vstack([qp.Aeq, qp.G], format="csr")
    return (A, *row_bounds(qp))


def qp_bound(qp: QPData, zb: np.ndarray, y: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    """A lower bound of the (convex) QP from the linearization of its cost at ``zb`` and the row
    multipliers ``y`` of :func:`rows_of` (e.g. the duals of a solve at ``zb``)."""
    grad = qp.P @ zb + qp.q
    const = qp.objective(zb) - float(grad @ zb)
    A, rlo, rhi = rows_of(qp)
    return lp_bound(grad, const, A, rlo, rhi, lo, hi, y)


def relative_gap(f: float, bound: float) -> float:
    """(f - bound) / max(1, |f|): how far the objective can be above the optimum."""
    if not (np.isfinite(f) and np.isfinite(bound)):
        return np.inf
    return (f - bound) / max(1.0, abs(f))
