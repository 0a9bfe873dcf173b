"""The LP side of :class:`~solver.qp.problem.MPCProblem`: the L1 roughness rows, the finite box
that holds an optimal point, and the dual-bound certificate of an LP solve.

L1 roughness (``MPCSettings.roughness == "l1"``): two blocks ``dp, dm >= 0`` of N*nu variables
with ``u[k] - u[k-1] - dp[k] + dm[k] = 0`` (``u[-1]`` = the previous control, on the right-hand
side) and cost ``l1_weight`` on each, so that ``dp + dm = |u[k] - u[k-1]|`` at an optimum.

The box (:meth:`BoxMaker.box`): the bounds of the problem, and where it has none,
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

from solver.qp.bounds import lp_bound, relative_gap, row_bounds
from solver.qp.data import QPData, Solution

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


#: one step's outflow-bound rows (BoxMaker.outflow_rows): block, rows, starts, outlets, columns
OutflowRows = tuple[sp.csr_matrix | None, np.ndarray, np.ndarray, np.ndarray, np.ndarray]


class Certificate(NamedTuple):
    bound: float  # rigorous lower bound of the LP objective (unscaled)
    gap: float  # (f - bound) / max(1, |f|)
    violation: float  # largest constraint violation of the point (scaled units)
    ok: bool
    z: np.ndarray  # the point certified: the solver's, or it polished when that was needed


def nilpotency(M: np.ndarray, limit: int) -> int:
    """The least L <= limit with |M|^L = 0 (``limit`` if there is none)."""
    P = np.abs(M)
    Q = np.eye(M.shape[0])
    for L in range(1, limit + 1):
        Q = Q @ P
        if not Q.any():
            return L
    return limit


class BoxMaker:
    """The per-solve finite box of one problem (see the module text), and its constraint
    matrix ``[Aeq; G]`` (transposed, for the reduced costs) kept for the bound."""

    def __init__(self, p: MPCProblem) -> None:
        nt, nx = p.nt, p.nx
        Bo = p.Bot
        self.valid = bool(np.allclose(Bo[:nt], -np.eye(nt)) and not np.any(Bo[nt:]))
        self.valid = self.valid and (p.tail is None or p.tail.valid)  # the coarse tail
        self.p = p
        Ap, An = np.maximum(p.At, 0.0), np.minimum(p.At, 0.0)
        self.Bp, self.Bn = np.maximum(p.But, 0.0).T, np.minimum(p.But, 0.0).T
        self.Tp, self.Tn = Ap[:, :nt].T, An[:, :nt].T  # tanks at k-1 -> every row at k
        self.Cp, self.Cn = Ap[:, nt:].T, An[:, nt:].T  # cells at k-1 -> every row at k
        # the cells' recursion settles after this many sweeps (a chain of delays)
        self.sweeps = nilpotency(p.At[nt:, nt:], p.N)
        self.AT = sp.csr_matrix(sp.vstack([p.Aeq, p.G]).T)
        steps = np.arange(p.N)[:, None] * nx
        self.cells = (p.off["x"][0] + steps + np.arange(nt, nx)[None, :]).reshape(-1)
        self._cached: tuple[np.ndarray, ...] | None = None
        self._outflow: tuple[sp.spmatrix, list[OutflowRows]] | None = None
        self._q_lin: tuple[np.ndarray, np.ndarray] | None = None
        self._tail: tuple[tuple[np.ndarray, ...] | None] | None = None

    def linear_cost(self) -> np.ndarray:
        """The problem's cost vector without its L1 term (:func:`quadratic_cost`), built once."""
        p = self.p
        if self._q_lin is None or self._q_lin[0] is not p.q0:
            q_lin = p.q0.copy()
            q_lin[p.off["dp"][0] : p.off["dm"][1]] = 0.0
            self._q_lin = (p.q0, q_lin)
        return self._q_lin[1]

    def outflow_rows(self, G: sp.spmatrix) -> list[OutflowRows]:
        """Per step k, the outflow-bound rows of ``G`` (:func:`polish`): their CSR block (None
        when a row of one outlet reads another outlet's u[k]), the rows, where each outlet's
        rows start in them, the outlets and their u[k] columns. Built once per matrix."""
        if self._outflow is not None and self._outflow[0] is G:
            return self._outflow[1]
        p = self.p
        N, nu, u0 = p.N, p.nu, p.off["u"][0]
        Gr = sp.csr_matrix(G)
        out: list[OutflowRows] = []
        for k in range(N):
            parts: list[np.ndarray] = []
            starts: list[int] = []
            jjs: list[int] = []
            for jj, rows in enumerate(p.layout.outflow_rows):
                n = rows.size // N
                if n:
                    starts.append(sum(r.size for r in parts))
                    parts.append(rows[k * n : (k + 1) * n])
                    jjs.append(jj)
            rk = np.concatenate(parts) if parts else np.zeros(0, dtype=int)
            jj_arr = np.array(jjs, dtype=int)
            Gk = Gr[rk]
            # which outlets' u[k] each row reads: its own only, or the block is not used
            us = Gk[:, u0 + k * nu : u0 + (k + 1) * nu].tocoo()
            owner = np.repeat(np.arange(jj_arr.size), np.diff(np.append(starts, rk.size)))
            own = bool(np.all(jj_arr[owner[us.row]] == us.col)) if rk.size else True
            cols = u0 + k * nu + jj_arr
            out.append(
                (sp.csr_matrix(Gk) if own else None, rk, np.array(starts, dtype=int), jj_arr, cols)
            )
        self._outflow = (G, out)
        return out

    def _core(
        self, b_lo: np.ndarray, b_hi: np.ndarray, lo: np.ndarray, hi: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Interval arithmetic on the dynamics with the right-hand side in [b_lo, b_hi]
        ((N, nx) each) and the variables' bounds lo, hi: the cells' (N, nc) lower and upper
        bounds and (N, nt) what each tank could hold before its overflow is taken out."""
        p = self.p
        N, nx, nt, nu, o = p.N, p.nx, p.nt, p.nu, p.off
        xs, us = o["x"][0], o["u"][0]
        ul, uh = lo[us : us + N * nu].reshape(N, nu), hi[us : us + N * nu].reshape(N, nu)
        xl, xh = lo[xs : xs + N * nx].reshape(N, nx), hi[xs : xs + N * nx].reshape(N, nx)
        # every row at k from the inflows, u[k] and the tanks at k-1 (x~0 is in beq[0])
        g_hi = b_hi + uh @ self.Bp + ul @ self.Bn
        g_lo = b_lo + ul @ self.Bp + uh @ self.Bn
        g_hi[1:] += xh[:-1, :nt] @ self.Tp + xl[:-1, :nt] @ self.Tn
        g_lo[1:] += xl[:-1, :nt] @ self.Tp + xh[:-1, :nt] @ self.Tn
        c_hi, c_lo = g_hi[:, nt:].copy(), g_lo[:, nt:].copy()
        for _ in range(self.sweeps):  # cells at k from cells at k-1, until settled
            new_hi, new_lo = g_hi[:, nt:].copy(), g_lo[:, nt:].copy()
            new_hi[1:] += c_hi[:-1] @ self.Cp[:, nt:] + c_lo[:-1] @ self.Cn[:, nt:]
            new_lo[1:] += c_lo[:-1] @ self.Cp[:, nt:] + c_hi[:-1] @ self.Cn[:, nt:]
            c_hi, c_lo = new_hi, new_lo
        c_hi, c_lo = np.minimum(c_hi, xh[:, nt:]), np.maximum(c_lo, xl[:, nt:])
        t_hi = g_hi[:, :nt].copy()
        t_hi[1:] += c_hi[:-1] @ self.Cp[:, :nt] + c_lo[:-1] @ self.Cn[:, :nt]
        return c_lo, c_hi, t_hi

    def _unit(self) -> tuple[np.ndarray, ...]:
        """The core at the problem's own bounds for a right-hand side in [0, 0] and the change
        per unit of M for one in [-M, M] (the core is affine in M where no bound clips)."""
        if self._cached is None:
            p = self.p
            shape = (p.N, p.nx)
            zero = self._core(np.zeros(shape), np.zeros(shape), p.lb0, p.ub0)
            one = self._core(-np.ones(shape), np.ones(shape), p.lb0, p.ub0)
            self._cached = (*zero, *(b - a for a, b in zip(zero, one, strict=True)))
        return self._cached

    def box(self, qp: QPData, u_prev: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        p = self.p
        lo, hi = qp.lb.copy(), qp.ub.copy()
        if not self.valid:
            return lo, hi
        N, nx, nt, o = p.N, p.nx, p.nt, p.off
        xs, qs = o["x"][0], o["qw"][0]
        beq = qp.beq[: N * nx].reshape(N, nx)
        xu = slice(xs, o["u"][1])  # the x and u blocks: the bounds the core reads
        usual = np.array_equal(qp.lb[xu], p.lb0[xu]) and np.array_equal(qp.ub[xu], p.ub0[xu])
        m = 0.0
        if usual:
            # the usual case: a coarser box, from max |beq| alone (the bound only needs a box
            # that holds an optimal point; its width enters the bound times ~1e-12)
            m = float(np.abs(beq).max(initial=0.0))
            c_lo0, c_hi0, t_hi0, d_lo, d_hi, d_t = self._unit()
            c_lo, c_hi, t_hi = c_lo0 + m * d_lo, c_hi0 + m * d_hi, t_hi0 + m * d_t
        else:  # pinned outlets: the exact intervals
            c_lo, c_hi, t_hi = self._core(beq, beq, lo, hi)
        xl = lo[xs : xs + N * nx].reshape(N, nx)
        qw = np.maximum(t_hi - xl[:, :nt], 0.0).reshape(-1)
        hi[qs : qs + N * nt] = np.minimum(hi[qs : qs + N * nt], qw)
        lo[self.cells], hi[self.cells] = c_lo.reshape(-1), c_hi.reshape(-1)
        if p.chance:  # c >= V + qw - h of its row, at its least at an optimum
            a, b = o["c"]
            x_hi = hi[xs : xs + N * nx].reshape(N, nx)[:, :nt].reshape(-1)
            hi[a:b] = np.maximum(x_hi + hi[qs : qs + N * nt] - qp.h[p.layout.upper_rows], 0.0)
        if p.l1:
            a, b = o["dp"][0], o["dm"][1]
            top = float(np.max(hi[o["u"][0] : o["u"][1]], initial=0.0))
            top += 0.0 if u_prev is None else float(np.max(np.abs(u_prev), initial=0.0))
            hi[a:b] = top
        if p.tail is not None:  # the coarse tail's blocks (solver/qp/tail.py)
            unit = self._tail_unit() if usual else None
            tail_cols = slice(o["xT"][0], o["uT"][1])  # the tail's x and u blocks
            if unit is not None and (
                np.array_equal(qp.lb[tail_cols], p.lb0[tail_cols])
                and np.array_equal(qp.ub[tail_cols], p.ub0[tail_cols])
            ):  # the usual case again: the tail's box as a line in max |beq|
                p.tail.box_at(p, qp, lo, hi, unit, m)
            else:
                p.tail.box(p, qp, lo, hi)
        return lo, hi

    def _tail_unit(self) -> tuple[np.ndarray, ...] | None:
        """The coarse tail's box as a line in M (:meth:`Tail.unit_box`), built on first use
        from the fine core's last cells; None where that form does not apply."""
        if self._tail is None:
            p = self.p
            assert p.tail is not None
            c_lo0, c_hi0, _, d_lo, d_hi, _ = self._unit()
            self._tail = (p.tail.unit_box(p, (c_lo0[-1], d_lo[-1]), (c_hi0[-1], d_hi[-1])),)
        return self._tail[0]


def polish(p: MPCProblem, qp: QPData, z: np.ndarray) -> np.ndarray:
    """``z`` clipped into its bounds with the dependent variables recomputed: the predicted
    states from the dynamics (a tank over its top by rounding overflows that much more, one
    below empty with an overflow overflows less), the chance slacks c at least what their rows
    need, the L1 differences from u. Removes a solver's tolerance-sized infeasibility (which
    T1's overflow weight turns into a cheaper objective) where it can; the caller measures what
    is left."""
    z = np.clip(z, qp.lb, qp.ub)
    N, nx, nu, nt, o = p.N, p.nx, p.nu, p.nt, p.off
    beq = qp.beq[: N * nx].reshape(N, nx)
    u = z[o["u"][0] : o["u"][1]].reshape(N, nu).copy()
    qw = z[o["qw"][0] : o["qw"][1]].reshape(N, nt).copy()
    x = np.zeros((N, nx))
    prev = np.zeros(nx)
    vlo, vhi = qp.lb[o["x"][0] : o["x"][0] + nt], qp.ub[o["x"][0] : o["x"][0] + nt]
    steps = p.box_maker.outflow_rows(qp.G)
    for k, (Gk, rk, starts, jjs, cols) in enumerate(steps):
        if k:  # the outflow bounds of u[k] read V[k] (now final): u lowered to meet them
            z[o["x"][0] + (k - 1) * nx : o["x"][0] + k * nx] = x[k - 1]
        if rk.size and Gk is None:  # rows reading another outlet's u[k]: one after the other
            for g, jj in enumerate(jjs):
                r = rk[starts[g] : starts[g + 1] if g + 1 < starts.size else rk.size]
                excess = float(np.max(qp.G[r] @ z - qp.h[r], initial=0.0))
                if excess > 0.0:
                    u[k, jj] = max(u[k, jj] - excess, qp.lb[cols[g]])
                    z[cols[g]] = u[k, jj]
        elif rk.size:  # each outlet's rows read only its own u[k]: all outlets at once
            lower = np.maximum(np.maximum.reduceat(Gk @ z - qp.h[rk], starts), 0.0)
            hit = lower > 0.0
            if hit.any():
                j, c = jjs[hit], cols[hit]
                u[k, j] = np.maximum(u[k, j] - lower[hit], qp.lb[c])
                z[c] = u[k, j]
        # x~[k+1] = At x~[k] + But u[k] + Bot qw[k] + beq[k] (beq[0] holds At x~0; Bot = -1
        # on the tanks, checked by BoxMaker.valid)
        prev = (p.At @ prev if k else 0.0) + p.But @ u[k] + p.Bot @ qw[k] + beq[k]
        over = np.maximum(prev[:nt] - vhi, 0.0)
        under = np.minimum(np.maximum(vlo - prev[:nt], 0.0), qw[k])
        qw[k] += over - under
        prev[:nt] += under - over
        x[k] = prev
    z[o["x"][0] : o["x"][1]] = x.reshape(-1)
    z[o["qw"][0] : o["qw"][1]] = qw.reshape(-1)
    z[o["u"][0] : o["u"][1]] = u.reshape(-1)
    if p.chance:  # v + qw - c <= h
        a, b = o["c"]
        need = x[:, :nt].reshape(-1) + qw.reshape(-1) - qp.h[p.layout.upper_rows]
        z[a:b] = np.maximum(z[a:b], need)
    if p.l1:
        up = qp.beq[N * nx : N * nx + nu]  # u[-1]
        du = np.diff(np.vstack([up[None, :], u]), axis=0).reshape(-1)
        z[o["dp"][0] : o["dp"][1]] = np.maximum(du, 0.0)
        z[o["dm"][0] : o["dm"][1]] = np.maximum(-du, 0.0)
    if p.tail is not None:  # the coarse tail's blocks (solver/qp/tail.py)
        z = p.tail.polish(p, qp, z)
    return z


def quadratic_cost(p: MPCProblem, z: np.ndarray, u_prev: np.ndarray | None) -> float:
    """The cost of eq. 43/47 (quadratic roughness) at a point of the L1 problem ``p``: its L1
    term replaced by the quadratic one (what :attr:`Plan.objective` reports)."""
    o, N, nu = p.off, p.N, p.nu
    q_lin = p.box_maker.linear_cost()
    u = z[o["u"][0] : o["u"][1]].reshape(N, nu)
    up = np.zeros(nu) if u_prev is None else np.asarray(u_prev, dtype=float)
    du = np.diff(np.vstack([up[None, :], u]), axis=0)
    return float(q_lin @ z + p.R * np.sum(du * du))


def certify(
    p: MPCProblem,
    qp: QPData,
    scaled: QPData,
    z: np.ndarray,
    y: np.ndarray,
    u_prev: np.ndarray | None,
) -> Certificate:
    """The dual bound of ``qp`` (an LP) from the row multipliers ``y`` of the ``scaled`` one
    (:func:`~solver.qp.bounds.rows_of` order) and the acceptance test of ``p.settings``: the
    point violates nothing by more than ``cert_violation`` (if the solver's does, it polished,
    :func:`polish`) and its objective is within ``cert_gap`` of the bound."""
    bm = p.box_maker
    lo, hi = bm.box(qp, u_prev)
    rlo, rhi = row_bounds(scaled)
    bound = lp_bound(scaled.q, scaled.const, bm.AT, rlo, rhi, lo, hi, y, transposed=True)
    bound *= p.cost_scale
    s = p.settings
    viol = qp.violation(z)
    if viol > s.cert_violation and bm.valid:
        z = polish(p, qp, z)
        viol = qp.violation(z)
    # an LP: the objective without the (zero) quadratic term, the same float as qp.objective
    f = float(qp.q @ z + qp.const) if not qp.P.nnz else qp.objective(z)
    gap = relative_gap(f, bound)
    return Certificate(bound, gap, viol, viol <= s.cert_violation and gap <= s.cert_gap, z)


def certified(
    p: MPCProblem, qp: QPData, scaled: QPData, sol: Solution, u_prev: np.ndarray | None
) -> tuple[str, bool, np.ndarray | None, Certificate | None, Solution]:
    """An LP back end's solve with its certificate; refused, once more from no basis
    (``solve_cold``) when the back end can and the LP has at most
    ``settings.cold_restart_columns`` columns. Status, ok, the point, certificate, solution."""
    cert = None
    for attempt in range(2):
        if attempt:
            cold = getattr(p.backend, "solve_cold", None)
            if cold is None or p.nz > p.settings.cold_restart_columns:
                break
            sol = cold(scaled)
        if sol.y is None or sol.z is None:
            return sol.status, False, sol.z, None, sol
        cert = certify(p, qp, scaled, sol.z, sol.y, u_prev)
        if cert.ok:
            return sol.status, sol.ok, cert.z, cert, sol
    assert cert is not None
    why = f"{sol.status} uncertified (gap {cert.gap:.1e}, violation {cert.violation:.1e})"
    return why, False, cert.z, cert, sol
