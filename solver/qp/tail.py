"""A coarse tail on the horizon of :class:`~solver.qp.problem.MPCProblem`.

After the N fine steps (dt each) come ``M = tail_steps`` coarse steps of ``m = tail_every`` fine
steps each. Over a coarse step the controls and the overflows are held (move blocking), so the
state at its end is exactly the state after m fine steps with those inputs (scaled units, At =
D A D^-1 as in the problem)::

    x[t+1] = At^m x[t] + S But u[t] + S Bot qw[t] + sum_j At^(m-1-j) Bwt w[j],  S = sum_j At^j

with the forecast rows w[j] of the coarse step (known: the right-hand side). The tail's blocks
``xT, uT, qwT (, cT, sT)`` follow every block of the fine problem in z, its equality rows follow
the fine (and L1) rows and its inequality rows the fine ones (:class:`~solver.qp.layout.Layout`
names them all), so the fine part's layout, which :mod:`solver.qp.lp` reads, is the same with
and without a tail. The tail sets its columns' bounds and costs in the problem's vectors; its
rows (``Aeq``, ``G``, ``h_const``) the problem stacks under its own.

Constraints per coarse step, at its end volume V (tank bounds ``0 <= V <= Vmax``): for CC-MPC
``V + a_i qw_i <= Vmax - sigma Q + c`` (a_i = m for a controlled tank: the volume before its
own overflow is taken out) and, passive, ``V >= sigma Q - s``; the outflow bound of a
controlled tank holds at both the start and the end volume of the step (conservative, each with
its own sigma; ``tail_outflow="start"``: at the start only); the flow limits per coarse step.
sigma is the exact stacked standard deviation (:func:`solver.model.stacked`) at the fine step
ending the coarse one. Costs: each per-step term times m (the overflow cost of qw[t] is the sum
of the fine weights of the m steps it stands for, so eq. 45 counts over all N + M m fine steps);
the WWTP flow and the stored water (``MPCSettings.store_weight``) summed exactly over the m fine
states of the step; no roughness in the tail.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp

from solver.model import model_error_std, model_error_variance, tank_variance_maps
from solver.qp.data import QPData

if TYPE_CHECKING:
    from collections.abc import Mapping

    from solver.qp.problem import MPCProblem


def lifted(p: MPCProblem, m: int) -> tuple[np.ndarray, ...]:
    """At^m, S But, S Bot, [At^(m-1) Bwt .. Bwt] and sum_{l<m} (m - l) At^l (scaled)."""
    nx = p.nx
    powers = [np.eye(nx)]
    for _ in range(m):
        powers.append(p.At @ powers[-1])
    S = sum(powers[:m], np.zeros((nx, nx)))
    K = sum(((m - ll) * powers[ll] for ll in range(m)), np.zeros((nx, nx)))
    Bw = np.hstack([powers[m - 1 - j] @ p.Bwt for j in range(m)])
    return powers[m], S @ p.But, S @ p.Bot, Bw, K, S


class Tail:
    """The tail's rows, bounds and costs for a built fine problem; filled per solve."""

    def __init__(self, p: MPCProblem) -> None:
        s = p.settings
        self.M, self.m = s.tail_steps, s.tail_every
        self.A, self.Bu, self.Bo, self.Bw, K, S = lifted(p, self.m)
        nt = p.nt
        self.own = -np.diag(self.Bo[:nt, :nt]).copy()  # > 0: a tank's own overflow out
        # the box of solver.qp.lp needs overflows that only take water out
        self.valid = bool(np.all(self.Bo <= 1e-14) and np.all(self.own > 0))
        # the certificate's box (:meth:`box`): the lifted step's signed parts, once
        self._Ap, self._An = np.maximum(self.A, 0.0), np.minimum(self.A, 0.0)
        self._Bp, self._Bn = np.maximum(self.Bu, 0.0), np.minimum(self.Bu, 0.0)
        self._blocks: tuple[sp.spmatrix, list[tuple[sp.csr_matrix, np.ndarray, np.ndarray]]] | None
        self._blocks = None
        # the controls' terms of the box per coarse step, for the bounds they were taken at
        self._u_terms: tuple[np.ndarray, np.ndarray, list[tuple[np.ndarray, ...]]] | None = None
        self._equalities(p)
        self._inequalities(p)
        self._bounds(p)
        self._cost(p, K, S)
        self._variances(p)

    def _equalities(self, p: MPCProblem) -> None:
        """xT[t] - At^m x[start] - S But uT[t] - S Bot qwT[t] = known inflow (``Aeq``)."""
        nx, M, L = p.nx, self.M, p.layout
        blocks = []
        eye = sp.identity(nx, format="csr")
        for t in range(M):
            row = []
            start = L.state_after(t)
            for c0, mat in (
                (L.at("xT", t), eye),
                (start, -self.A),
                (L.at("uT", t), -self.Bu),
                (L.at("qwT", t), -self.Bo),
            ):
                coo = sp.coo_matrix(mat)
                row.append((coo.row + t * nx, coo.col + c0, coo.data))
            blocks += row
        r, c, v = (np.concatenate([b[j] for b in blocks]) for j in range(3))
        self.Aeq = sp.csc_matrix((v, (r, c)), shape=(M * nx, p.nz))

    def _inequalities(self, p: MPCProblem) -> None:
        """The tank limits with their slacks, the outflow bounds (start and end), the limits
        (``G``, ``h_const``: rows ``Layout.ineq_tail`` of the problem, in the layout's order)."""
        nt, dt, Q, N, L = p.nt, p.model.dt, p.Q, p.N, p.layout
        tanks, at = p.model.network.tanks, L.at
        r0 = L.ineq_tail.start
        rows: list[int] = []
        cols: list[int] = []
        vals: list[float] = []
        h: list[float] = []
        sig: list[tuple[int, int, float]] = []  # (row, index in [fine std | tail std], factor)

        def add(entries: list[tuple[int, float]], const: float) -> int:
            r = r0 + len(h)
            for c_, v_ in entries:
                rows.append(r - r0)
                cols.append(c_)
                vals.append(v_)
            h.append(const)
            return r

        for t in range(self.M):
            end_sig = N * nt + t * nt  # the tail std of V at the end of step t
            start_sig = (N - 1) * nt if t == 0 else N * nt + (t - 1) * nt
            for i, tk in enumerate(tanks):
                if not p.chance:
                    continue
                vi, qi = at("xT", t, i), at("qwT", t, i)
                ci, si = at("cT", t, i), at("sT", t, i)
                rr = add([(vi, 1.0), (qi, float(self.own[i])), (ci, -1.0)], float(p.vmax[i]))
                sig.append((rr, end_sig + i, -Q / dt))
                if not tk.controlled:
                    rr = add([(vi, -1.0), (si, -1.0)], 0.0)
                    sig.append((rr, end_sig + i, -Q / dt))
            for jj, j in enumerate(p.ctrl_tanks):
                ui = at("uT", t, jj)
                ends = [(L.state_after(t, j), start_sig), (at("xT", t, j), end_sig)]
                for a_l, b_l in p.segments[jj]:
                    for vol, sig_at in ends[: L.ends]:
                        entries = [(ui, 1.0), (vol, -b_l * dt)]
                        if p.chance:
                            entries.append((at("sT", t, j), -b_l * dt))
                        rr = add(entries, a_l)
                        if p.chance:
                            sig.append((rr, sig_at + j, -b_l * Q))
            for tanks_l, max_flow in p.flow_limits:
                add([(at("uT", t, jj), 1.0) for jj in tanks_l], max_flow)
        if r0 + len(h) != L.ineq_tail.stop:  # the rows that fill, box and polish read by kind
            raise RuntimeError("the tail's inequality rows are not in the order of the layout")
        self.G = sp.csc_matrix((vals, (rows, cols)), shape=(len(h), p.nz))
        self.h_const = np.array(h, dtype=float)
        a = np.array(sig, dtype=float).reshape(-1, 3)
        self.hs_rows, self.hs_idx, self.hs_fac = a[:, 0].astype(int), a[:, 1].astype(int), a[:, 2]

    def _bounds(self, p: MPCProblem) -> None:
        """The tail's columns of the problem's bounds (in place): as on the fine steps."""
        nt, blocks = p.nt, p.layout.blocks
        lb, ub = p.lb0, p.ub0
        for t in range(self.M):
            x0 = blocks["xT"].at(t)
            lb[x0 : x0 + nt], ub[x0 : x0 + nt] = 0.0, p.vmax
            u = blocks["uT"].step(t)
            lb[u], ub[u] = 0.0, p.umax
        for name in ("qwT", "cT", "sT"):
            if name in blocks:
                lb[blocks[name].span] = 0.0
        if p.chance:
            ub[blocks["sT"].span] = 0.0  # per solve

    def _cost(self, p: MPCProblem, K: np.ndarray, S: np.ndarray) -> None:
        """The tail's part of the problem's linear cost (in place; the module text)."""
        m, nt, nu, nx, dt, L = self.m, p.nt, p.nu, p.nx, p.model.dt, p.layout
        model, q = p.model, p.q0
        self.counted: list[float] = []  # steps of eq. 45 that each tail overflow counts in
        tanks = model.network.tanks
        w = model.network.weights
        W = np.array([tk.overflow_weight for tk in tanks])
        rw = np.array([model.network.receiving_waters.get(tk.receiving, 1.0) for tk in tanks])
        cw = p.x_cost  # the cost per scaled state after a fine step (WWTP flow, stored water)
        wx = cw @ (S @ p.At)  # sum_{j=1..m} cw At^j: on the start state
        wu = cw @ K @ p.But + m * w.wwtp_flow * model.wwtp_u
        wo = cw @ K @ p.Bot
        for t in range(self.M):
            k0 = p.N + t * m
            counted = sum(p.settings.steps_counted(k0 + j) for j in range(m))
            self.counted.append(counted)
            a = L.at("qwT", t)
            q[a : a + nt] += m * w.river_creek_flow * rw + W * dt * counted + wo
            a = L.at("uT", t)
            q[a : a + nu] += wu
            for i in range(nx):
                q[L.state_after(t, i)] += wx[i]
            if p.chance:
                a = L.at("cT", t)
                q[a : a + nt] += m * p.slack_c * dt
                a = L.at("sT", t)
                q[a : a + nt] += m * p.slack_s * dt

    def _variances(self, p: MPCProblem) -> None:
        """The squared sensitivities of the tail's end volumes, from the stacked prediction."""
        if not p.chance:
            return
        nt = p.nt
        ends = [p.N + (t + 1) * self.m - 1 for t in range(self.M)]
        self.Sx2, self.Sw2 = tank_variance_maps(p.model, p.Nf, ends)
        # the model error (solver/studies/calibration.py) widens the upper limits (11)/(26) only,
        # as on the fine steps
        self.var_e: np.ndarray | None = None
        if p.var_e is not None:
            e = model_error_std(p.model.network)
            full = model_error_variance(p.model, p.Nf, e).reshape(p.Nf, nt)
            self.var_e = full[ends].reshape(-1)

    # ------------------------------------------------------------------ per solve
    def beq(self, p: MPCProblem, w_all: np.ndarray) -> np.ndarray:
        """The known inflow of each coarse step (M*nx,)."""
        blocks = w_all[p.N :].reshape(self.M, self.m * p.nw)
        return (blocks @ self.Bw.T).reshape(-1)

    def std(self, var_x0: np.ndarray, var_w: np.ndarray) -> np.ndarray:
        """sigma of the tail's end volumes (M*nt,), m3."""
        var = self.Sx2 @ var_x0 + self.Sw2 @ var_w.reshape(-1)
        return np.sqrt(np.maximum(var, 0.0))

    def fill(
        self,
        p: MPCProblem,
        h: np.ndarray,
        lb: np.ndarray,
        ub: np.ndarray,
        std: np.ndarray,
        w_std_all: np.ndarray | None,
        var_x0: np.ndarray | None,
        fixed: Mapping[int, float] | None,
        fixed_at_most: bool,
    ) -> np.ndarray:
        """The tail's part of h and of the bounds (in place; returns lb, copied if changed)."""
        nt, M, L = p.nt, self.M, p.layout
        if p.chance:
            var_w = np.zeros((p.Nf, p.nw)) if w_std_all is None else w_std_all**2
            vx0 = np.zeros(p.nx) if var_x0 is None else np.asarray(var_x0, dtype=float)
            tail = self.std(vx0, var_w)
            both = np.concatenate([np.asarray(std).reshape(-1), tail])
            h[self.hs_rows] += self.hs_fac * both[self.hs_idx]
            if self.var_e is not None:  # the upper rows: step by step, tank by tank, like tail
                wide = np.sqrt(tail**2 + self.var_e)
                h[L.tail_upper_rows] -= p.Q / p.model.dt * (wide - tail)
            sig = tail.reshape(M, nt)
            prev = np.vstack([np.asarray(std).reshape(-1, nt)[-1:], sig[:-1]])
            bounds = np.where(L.passive_mask[None, :], sig, prev) * p.Q / p.model.dt
            ub[L.blocks["sT"].span] = np.maximum(bounds.reshape(-1), 0.0)
        if fixed:
            lb = lb.copy()
            for jj, flow in fixed.items():
                cols = L.blocks["uT"].series(jj)
                lb[cols] = 0.0 if fixed_at_most else float(flow)
                ub[cols] = float(flow)
                h[L.tail_outflow_rows[jj]] += 1e6  # never binds (problem.FREE_ROW)
        return lb

    # ------------------------------------------------------------------ LP certificate
    def box(self, p: MPCProblem, qp: QPData, lo: np.ndarray, hi: np.ndarray) -> None:
        """The tail's part of the certificate's box (in place), after the fine part's: interval
        arithmetic on the lifted step (overflows take water out: Bo <= 0), step by step (each
        starts where the one before ended); the controls' terms are kept from the last call
        while their bounds are the same (the QP's own, unless an outlet is pinned)."""
        nx, nu, nt, L, M = p.nx, p.nu, p.nt, p.layout, self.M
        Ap, An, Bp, Bn = self._Ap, self._An, self._Bp, self._Bn
        Bo_cells, own = self.Bo[nt:], self.own
        beq = qp.beq[L.eq_tail].reshape(M, nx)
        u_span = L.blocks["uT"].span
        ul, uh = lo[u_span], hi[u_span]
        cached = self._u_terms
        if cached is None or not (np.array_equal(cached[0], ul) and np.array_equal(cached[1], uh)):
            l2, h2 = ul.reshape(M, nu), uh.reshape(M, nu)
            terms: list[tuple[np.ndarray, ...]] = [
                (Bp @ h2[t], Bn @ l2[t], Bp @ l2[t], Bn @ h2[t]) for t in range(M)
            ]
            self._u_terms = (ul.copy(), uh.copy(), terms)
        else:
            terms = cached[2]
        xb, qb = L.blocks["xT"], L.blocks["qwT"]
        s0 = L.state_after(0)
        for t in range(M):
            pl, ph = lo[s0 : s0 + nx], hi[s0 : s0 + nx]
            bp_h, bn_l, bp_l, bn_h = terms[t]
            g_hi = beq[t] + Ap @ ph + An @ pl + bp_h + bn_l
            g_lo = beq[t] + Ap @ pl + An @ ph + bp_l + bn_h
            x0 = xb.start + t * nx
            q0 = qb.start + t * nt
            qw = np.maximum((g_hi[:nt] - lo[x0 : x0 + nt]) / own, 0.0)
            q_hi = hi[q0 : q0 + nt] = np.minimum(hi[q0 : q0 + nt], qw)
            cells = slice(x0 + nt, x0 + nx)
            lo[cells] = np.maximum(lo[cells], g_lo[nt:] + Bo_cells @ q_hi)
            hi[cells] = np.minimum(hi[cells], g_hi[nt:])
            s0 = x0
        if p.chance:  # every step's c at once (it reads the tanks' and overflows' highs)
            x_hi = hi[xb.span].reshape(M, nx)[:, :nt]
            need = x_hi + own * hi[qb.span].reshape(M, nt)
            need = need.reshape(-1) - qp.h[L.tail_upper_rows]
            hi[L.blocks["cT"].span] = np.maximum(need, 0.0)

    def unit_box(
        self,
        p: MPCProblem,
        cells_lo: tuple[np.ndarray, np.ndarray],
        cells_hi: tuple[np.ndarray, ...],
    ) -> tuple[np.ndarray, ...] | None:
        """The tail's box for every right-hand side in ``[-M, M]`` (fine and tail rows) as
        ``base + M slope``: the states' bounds (xT) and the overflows' highs (qwT), from the
        fine box's last cells ``(base, slope)`` in the same form. Interval arithmetic on the
        lifted step with every bound the QP's own; where an overflow's high clips at 0 the
        line keeps the unclipped slope (``max(a + b M, 0) <= max(a, 0) + b M`` for ``b >= 0``),
        so the box holds the exact one of :meth:`box` for every M >= 0 (tests/solver/
        test_lp_box.py). None when the form does not apply (cells bounded in the QP, an
        overflow that adds water to a cell): :meth:`box` then runs step by step."""
        nx, nu, nt, L, M = p.nx, p.nu, p.nt, p.layout, self.M
        xb, qb, ub_ = L.blocks["xT"], L.blocks["qwT"], L.blocks["uT"]
        lb0, ub0 = p.lb0, p.ub0
        x_lo = lb0[xb.span].reshape(M, nx)
        x_hi = ub0[xb.span].reshape(M, nx)
        fine = L.blocks["x"]
        last = fine.at(p.N - 1)  # the fine horizon's last state: where the tail starts
        cells = slice(last + nt, last + nx)
        bounded = np.isfinite(x_lo[:, nt:]).any() or np.isfinite(x_hi[:, nt:]).any()
        bounded = bounded or np.isfinite(lb0[cells]).any() or np.isfinite(ub0[cells]).any()
        Bo_cells = self.Bo[nt:]
        if bounded or np.any(Bo_cells > 0.0) or np.isfinite(ub0[qb.span]).any():
            return None
        Ap, An, Bp, Bn, own = self._Ap, self._An, self._Bp, self._Bn, self.own
        ul, uh = lb0[ub_.span].reshape(M, nu), ub0[ub_.span].reshape(M, nu)
        # the start state: tanks at their bounds (no slope), cells from the fine box
        flat = np.zeros(nt)
        pl_a = np.concatenate([lb0[last : last + nt], cells_lo[0]])
        ph_a = np.concatenate([ub0[last : last + nt], cells_hi[0]])
        pl_b, ph_b = np.concatenate([flat, cells_lo[1]]), np.concatenate([flat, cells_hi[1]])
        lo_a, lo_b = x_lo.copy(), np.zeros((M, nx))
        hi_a, hi_b = x_hi.copy(), np.zeros((M, nx))
        q_a, q_b = np.zeros((M, nt)), np.zeros((M, nt))
        ones = np.ones(nx)
        for t in range(M):
            g_hi_a = Ap @ ph_a + An @ pl_a + Bp @ uh[t] + Bn @ ul[t]
            g_hi_b = ones + Ap @ ph_b + An @ pl_b
            g_lo_a = Ap @ pl_a + An @ ph_a + Bp @ ul[t] + Bn @ uh[t]
            g_lo_b = -ones + Ap @ pl_b + An @ ph_b
            q_a[t] = np.maximum((g_hi_a[:nt] - x_lo[t, :nt]) / own, 0.0)
            q_b[t] = g_hi_b[:nt] / own
            lo_a[t, nt:] = g_lo_a[nt:] + Bo_cells @ q_a[t]
            lo_b[t, nt:] = g_lo_b[nt:] + Bo_cells @ q_b[t]
            hi_a[t, nt:], hi_b[t, nt:] = g_hi_a[nt:], g_hi_b[nt:]
            pl_a, pl_b, ph_a, ph_b = lo_a[t], lo_b[t], hi_a[t], hi_b[t]
        if np.any(q_b < 0.0) or np.any(hi_b < 0.0) or np.any(lo_b > 0.0):
            return None  # not monotone in M: the line would not hold the box
        return (
            lo_a.reshape(-1),
            lo_b.reshape(-1),
            hi_a.reshape(-1),
            hi_b.reshape(-1),
            q_a.reshape(-1),
            q_b.reshape(-1),
        )

    def box_at(
        self,
        p: MPCProblem,
        qp: QPData,
        lo: np.ndarray,
        hi: np.ndarray,
        unit: tuple[np.ndarray, ...],
        m: float,
    ) -> None:
        """The tail's part of the box from :meth:`unit_box` at ``M = max(m, max |tail beq|)``
        (in place): ``m`` is the fine part's M, the QP's bounds on the tail are its own."""
        L, M, nt = p.layout, self.M, p.nt
        m = max(m, float(np.abs(qp.beq[L.eq_tail]).max(initial=0.0)))
        lo_a, lo_b, hi_a, hi_b, q_a, q_b = unit
        xs, qs = L.blocks["xT"].span, L.blocks["qwT"].span
        lo[xs] = lo_a + m * lo_b
        hi[xs] = hi_a + m * hi_b
        q_hi = hi[qs] = q_a + m * q_b
        if p.chance:
            x_hi = hi[xs].reshape(M, -1)[:, :nt]
            need = x_hi + self.own * q_hi.reshape(M, nt)
            need = need.reshape(-1) - qp.h[L.tail_upper_rows]
            hi[L.blocks["cT"].span] = np.maximum(need, 0.0)

    def _outflow_blocks(
        self, p: MPCProblem, G: sp.spmatrix
    ) -> list[tuple[sp.csr_matrix, np.ndarray, np.ndarray]]:
        """Per coarse step, the outflow-bound rows of every controlled outlet of ``G`` (one CSR
        block), their indices and where each outlet's rows start in them, sliced once per
        matrix (G is the problem's own, the same at every solve). A tail outflow row reads its
        own outlet's control only, so all outlets of a step are lowered at once."""
        if self._blocks is None or self._blocks[0] is not G:
            Gr = sp.csr_matrix(G)
            u_rows = p.layout.tail_outflow_rows
            lines = [r.size // self.M for r in u_rows]
            per_step = []
            for t in range(self.M):
                parts = [rows[t * n : (t + 1) * n] for rows, n in zip(u_rows, lines, strict=True)]
                r = np.concatenate(parts)
                starts = np.cumsum([0] + [x.size for x in parts[:-1]])
                per_step.append((sp.csr_matrix(Gr[r]), r, starts))
            self._blocks = (G, per_step)
        return self._blocks[1]

    def polish(self, p: MPCProblem, qp: QPData, z: np.ndarray) -> np.ndarray:
        """The tail's states recomputed from its (clipped) inputs, outflows lowered to their
        bounds and overflows raised or lowered at the tank limits, as in lp.polish."""
        nx, nu, nt, L = p.nx, p.nu, p.nt, p.layout
        blocks = self._outflow_blocks(p, qp.G)
        beq = qp.beq[L.eq_tail].reshape(self.M, nx)
        for t in range(self.M):
            s0, x0 = L.state_after(t), L.at("xT", t)
            u0, q0 = L.at("uT", t), L.at("qwT", t)
            vlo, vhi = qp.lb[x0 : x0 + nt], qp.ub[x0 : x0 + nt]
            Gt, rows, starts = blocks[t]
            h_t, u_lb = qp.h[rows], qp.lb[u0 : u0 + nu]
            # the state before the step is final here: A x[t] once; A x + Bu u again only
            # after u changed (the same sums in the same order as recomputing them)
            a_x = self.A @ z[s0 : s0 + nx]
            a_xu = a_x + self.Bu @ z[u0 : u0 + nu]
            for _ in range(3):
                z[x0 : x0 + nx] = a_xu + self.Bo @ z[q0 : q0 + nt] + beq[t]
                over = np.maximum(z[x0 : x0 + nt] - vhi, 0.0)
                under = np.maximum(vlo - z[x0 : x0 + nt], 0.0)
                qw = z[q0 : q0 + nt].copy()
                z[q0 : q0 + nt] = np.maximum(
                    qw + (over - np.minimum(under, qw * self.own)) / self.own, 0.0
                )
                # a pass that moved neither qw (to the bit) nor u is a fixed point: the next
                # ones would repeat it exactly
                moved = z[q0 : q0 + nt].tobytes() != qw.tobytes()
                if moved:
                    z[x0 : x0 + nx] = a_xu + self.Bo @ z[q0 : q0 + nt] + beq[t]
                if rows.size:
                    excess = np.maximum(np.maximum.reduceat(Gt @ z - h_t, starts), 0.0)
                    hit = excess > 0.0
                    if hit.any():
                        u = z[u0 : u0 + nu]
                        z[u0 : u0 + nu] = np.where(hit, np.maximum(u - excess, u_lb), u)
                        a_xu = a_x + self.Bu @ z[u0 : u0 + nu]
                        moved = True
                if not moved:
                    break
        if p.chance:
            c = L.blocks["cT"].span
            xs = np.concatenate([z[L.at("xT", t) :][:nt] for t in range(self.M)])
            need = xs + np.tile(self.own, self.M) * z[L.blocks["qwT"].span]
            z[c] = np.maximum(z[c], need - qp.h[L.tail_upper_rows])
        return z
