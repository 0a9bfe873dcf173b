"""The LP side of :class:`~solver.qp.problem.MPCProblem`: the L1 roughness rows, the finite box
that holds an optimal point, and the dual-bound certificate of an LP solve.

L1 roughness (``MPCSettings.roughness == "l1"``): two blocks ``dp, dm >= 0`` of N*nu variables
with ``u[k] - u[k-1] - dp[k] + dm[k] = 0`` (``u[-1]`` = the previous control, on the right-hand
side) and cost ``l1_weight`` on each, so that ``dp + dm = |u[k] - u[k-1]|`` at an optimum.

The box (:func:`implied_box`): the bounds of the problem, and where it has none,
* delay cells and overflows: interval arithmetic on the dynamics, step by step (a cell is a sum
  of flows bounded by the boxes of the step before; a tank's overflow is at most what the tank
  could hold plus what could enter it, as its volume after the step is >= its lower bound);
* the chance slacks c and the differences dp, dm: their cost is positive and each enters rows
  that it only loosens, so every optimal point has them at the least value its other variables
  allow, which is at most the given bound.
Every optimal point lies in this box, which is all :func:`solver.qp.bounds.lp_bound` needs.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np
import scipy.sparse as sp

from solver.qp.bounds import lp_bound, relative_gap, rows_of
from solver.qp.data import QPData

if TYPE_CHECKING:
    from solver.qp.problem import MPCProblem


def l1_rows(N: int, nu: int, u_off: int, d_off: int, nz: int) -> sp.csc_matrix:
    """The N*nu rows ``u[k] - u[k-1] - dp[k] + dm[k] = 0`` (dp at ``d_off``, dm after it)."""
    n = N * nu
    eye = sp.identity(n, format="csr")
    diff = eye - sp.eye(n, k=-nu, format="csr")  # u[k] - u[k-1]
    blocks = sp.hstack([diff, -eye, eye], format="csr")
    cols = np.concatenate([np.arange(u_off, u_off + n), np.arange(d_off, d_off + 2 * n)])
    coo = blocks.tocoo()
    return sp.csc_matrix((coo.data, (coo.row, cols[coo.col])), shape=(n, nz))


class Certificate(NamedTuple):
    bound: float  # rigorous lower bound of the LP objective (unscaled)
    gap: float  # (f - bound) / max(1, |f|)
    violation: float  # largest constraint violation of the point (scaled units)
    ok: bool


class BoxMaker:
    """The per-solve finite box of one problem (see the module text)."""

    def __init__(self, p: MPCProblem) -> None:
        nt, nx = p.nt, p.nx
        Bo = p._Bot
        self.valid = bool(
            np.allclose(Bo[:nt], -np.eye(nt)) and not np.any(Bo[nt:]) and p.At.shape == (nx, nx)
        )
        self.p = p
        self.Ap, self.An = np.maximum(p.At, 0.0), np.minimum(p.At, 0.0)
        self.Bp, self.Bn = np.maximum(p._But, 0.0), np.minimum(p._But, 0.0)

    def box(self, qp: QPData, u_prev: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        p = self.p
        lo, hi = qp.lb.copy(), qp.ub.copy()
        if not self.valid:
            return lo, hi
        N, nx, nt, nu, o = p.N, p.nx, p.nt, p.nu, p.off
        xs, us, qs = o["x"][0], o["u"][0], o["qw"][0]
        beq = qp.beq[: N * nx].reshape(N, nx)
        x_lo = x_hi = np.zeros(nx)  # x~0 is in beq[0]
        for k in range(N):
            ul, uh = lo[us + k * nu : us + (k + 1) * nu], hi[us + k * nu : us + (k + 1) * nu]
            g_hi = beq[k] + self.Bp @ uh + self.Bn @ ul
            g_lo = beq[k] + self.Bp @ ul + self.Bn @ uh
            if k > 0:
                g_hi = g_hi + self.Ap @ x_hi + self.An @ x_lo
                g_lo = g_lo + self.Ap @ x_lo + self.An @ x_hi
            a = xs + k * nx
            tl, th = lo[a : a + nx], hi[a : a + nx]
            q = slice(qs + k * nt, qs + (k + 1) * nt)
            hi[q] = np.minimum(hi[q], np.maximum(g_hi[:nt] - tl[:nt], 0.0))
            # cells: the interval of their row; tanks: their bounds
            x_lo = np.concatenate([tl[:nt], np.maximum(tl[nt:], g_lo[nt:])])
            x_hi = np.concatenate([th[:nt], np.minimum(th[nt:], g_hi[nt:])])
            lo[a + nt : a + nx], hi[a + nt : a + nx] = x_lo[nt:], x_hi[nt:]
        if p.chance:  # c >= V + qw - h of its row, at its least at an optimum
            a, b = o["c"]
            x_t = hi[xs : xs + N * nx].reshape(N, nx)[:, :nt].reshape(-1)
            need = x_t + hi[qs : qs + N * nt] - qp.h[p._c_rows]
            hi[a:b] = np.maximum(need, 0.0)
        if p.l1:
            a, b = o["dp"][0], o["dm"][1]
            top = float(np.max(hi[us : us + N * nu], initial=0.0))
            top += 0.0 if u_prev is None else float(np.max(np.abs(u_prev), initial=0.0))
            hi[a:b] = top
        return lo, hi


def quadratic_cost(p: MPCProblem, z: np.ndarray, u_prev: np.ndarray | None) -> float:
    """The cost of eq. 43/47 (quadratic roughness) at a point of the L1 problem ``p``: its L1
    term replaced by the quadratic one (what :attr:`Plan.objective` reports)."""
    o, N, nu = p.off, p.N, p.nu
    q_lin = p.q0.copy()
    q_lin[o["dp"][0] : o["dm"][1]] = 0.0
    u = z[o["u"][0] : o["u"][1]].reshape(N, nu)
    up = np.zeros(nu) if u_prev is None else np.asarray(u_prev, dtype=float)
    du = np.diff(np.vstack([up[None, :], u]), axis=0)
    return float(q_lin @ z + p._R * np.sum(du * du))


def certify(
    p: MPCProblem,
    qp: QPData,
    scaled: QPData,
    z: np.ndarray,
    y: np.ndarray,
    u_prev: np.ndarray | None,
) -> Certificate:
    """The dual bound of ``qp`` (an LP) from the row multipliers ``y`` of the ``scaled`` one
    (:func:`~solver.qp.bounds.rows_of` order) and the acceptance test of ``p.settings``."""
    lo, hi = p.box_maker.box(qp, u_prev)
    A, rlo, rhi = rows_of(scaled)
    bound = lp_bound(scaled.q, scaled.const, A, rlo, rhi, lo, hi, y) * p.cost_scale
    f = qp.objective(z)
    gap = relative_gap(f, bound)
    viol = qp.violation(z)
    s = p.settings
    return Certificate(bound, gap, viol, viol <= s.cert_violation and gap <= s.cert_gap)
