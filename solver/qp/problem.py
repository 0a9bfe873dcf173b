"""MPC (paper eqs. 43-46) and CC-MPC with slacks (eqs. 47-50) as one sparse QP, built once.

Decision vector, stacked by step k = 0..N-1 (the predicted states are variables, so the
constraint matrices keep a fixed banded sparsity pattern)::

    z = [ x~[1..N] | u[0..N-1] | qw[0..N-1] | c~[0..N-1] | s~[0..N-1] ]   (c, s only for CC-MPC)

(:class:`~solver.qp.layout.Layout` is the index map of z and of the constraint rows.)

Scaling: tank volumes and volume-like slacks are divided by dt ("m3/s for one step"), so the
mass balance has unit coefficients and volumes, flows and slacks are all O(0.01..10).
Only vectors change between solves: the equality right-hand side (initial state and expected
inflows), the inequality right-hand side and slack bounds (the chance-constraint tightening),
and the linear cost (the previous control, for the roughness term).

Constraints per tank i and step k (V = volume after step k, P = V + dt qw = volume before the
overflow is taken out, sigma from the exact stacked variance, Q = truncated-normal quantile):

* passive (T1, T5): ``V >= sigma Q - s`` (10), ``P <= Vmax - sigma Q + c`` (11),
  ``V <= Vmax`` (12), ``0 <= s <= sigma Q`` (13), ``qw, c >= 0`` (14)
* controlled: ``V >= 0`` (25), ``P <= Vmax - sigma Q + c`` (26), ``V <= Vmax`` (27),
  ``0 <= u <= umax`` (28), ``u <= f(E V[k] - sigma(V[k]) Q + s)`` (29),
  ``0 <= s <= sigma(V[k]) Q`` (30), ``qw, c >= 0`` (31)

Deterministic MPC drops c and s and the sigma terms: ``0 <= V <= Vmax``, ``u <= f(V[k])``.

``f`` bounds the outflow by the volume. The default ``outflow_limit="linear"`` is the paper's
line ``f(V) = beta V`` (19), and then ``beta s`` is exactly the paper's flow slack of (29)-(30).
``"orifice"`` uses the piecewise-linear interpolation of the real orifice curve instead (a few
lines ``u <= a_j + b_j (...)``, still a QP). The line passes only half the orifice's flow at a
quarter of the depth; on its own it made the MPC hold a standing dry-weather volume in every
tank. The controller (:class:`~solver.controllers.mpc.MPCController`) therefore opens an orifice
fully whenever the plan asks for all the bound allows; with that rule the two bounds give the
same closed-loop KPIs within what docs/controllers.md ("Modelling choices") measured, and the
line needs a quarter of the constraint rows, so it is the default. The slack s is a volume here for
every
tank; for a controlled tank it is weighted 10 beta per m3, i.e. 10 per m3/s of the paper's flow
slack.

Flow limits of the description (``[[limits]]``, e.g. theta's 0.5 m3/s downstream): ``sum u <=
max_flow`` per step over the controlled tanks whose outlet path crosses the limited link.

Cost (eq. 43/47): roughness ``R sum (u[k] - u[k-1])^2``; river/creek flow ``2 sum qw`` (times
the receiving water's weight, 1 for Astlingen's two); WWTP
``-1 sum beta_T1 V_T1[k+1]``; stored water ``store_weight |wwtp_flow| / dt sum_i V_i[k+1]``
(not the paper's: 0 in the formulation "paper"; :class:`MPCSettings` says why); accumulated
overflow volume ``sum_k W' V^w[k]`` with
``V^w[k] = sum_{i<=k} dt qw[i]`` (so qw[i] is weighted ``W dt (N - i)``); slacks ``10`` per
m3 of c and of the passive s, ``10`` per m3/s of the control-limit slack.

``overflow_cost`` (:class:`MPCSettings`): ``"accumulated"`` is the paper's eq. 45 above (the
formulation "paper"); ``"volume"`` weights qw[i] ``W dt N`` at every step, so an overflow late
in the horizon costs what an early one does; ``"priority"`` weights it ``W dt ((N - i) +
late_weight N)``: still cheaper late than early, but never by the factor of up to N that lets
eq. 45 prefer a late overflow of a high-priority tank to an early one of a low-priority tank (a
priority inversion), plus, with ``terminal_weight`` > 0, a terminal cost
``terminal_weight W (1 + late_weight) N`` per m3 left in each tank after step N.

``tail_steps`` > 0 adds a coarse tail of held inputs after step N (:mod:`solver.qp.tail`); its
blocks follow all of the above in z, and N in the overflow weights becomes the number of fine
steps the horizon spans, N + tail_steps tail_every.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from solver.model import (
    LinearModel,
    model_error_std,
    model_error_variance,
    tank_variance_maps,
    truncated_quantile,
)
from solver.qp.backends import Backend, make_backend
from solver.qp.data import Plan, QPData
from solver.qp.layout import Layout
from solver.qp.lp import BoxMaker, Certificate, certified, l1_rows, quadratic_cost
from solver.qp.settings import LP_SOLVERS, MPCSettings
from solver.qp.tail import Tail


@dataclass
class _Rows:
    """The inequality rows G z <= h as they are added, and how h changes per solve."""

    rows: list[int]
    cols: list[int]
    vals: list[float]
    h_const: list[float]
    h_sigma: list[tuple[int, int, float]]  # (row, stacked sigma index, factor)
    h_x0: list[tuple[int, int, float]]  # (row, tank, factor on x~0)

    def add(self, entries: list[tuple[int, float]], const: float) -> int:
        r = len(self.h_const)
        for c_, v_ in entries:
            self.rows.append(r)
            self.cols.append(c_)
            self.vals.append(v_)
        self.h_const.append(const)
        return r


#: added to the right-hand side of a pinned outlet's outflow-bound rows so that they never bind
#: (scaled flows are O(0.01..10); a finite number keeps every back end's input finite)
FREE_ROW = 1e6


def _split(rows: list[tuple[int, int, float]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    a = np.array(rows, dtype=float).reshape(-1, 3)
    return a[:, 0].astype(int), a[:, 1].astype(int), a[:, 2]


class MPCProblem:
    """The QP of one controller, built once; ``solve`` updates vectors and re-solves.

    ``backend`` replaces the solver ``settings.solver`` names (e.g. with other solver settings);
    ``retry_backend`` likewise for the retry solve (``settings.retry``)."""

    def __init__(
        self,
        model: LinearModel,
        settings: MPCSettings | None = None,
        *,
        backend: Backend | None = None,
        retry_backend: Backend | None = None,
    ) -> None:
        s = MPCSettings() if settings is None else settings
        self.settings = s
        self.model = model
        self.N = s.horizon
        self.Nf = s.window  # fine steps spanned, with the coarse tail
        self.chance = s.chance
        self.gamma = s.gamma
        self.Q = truncated_quantile(s.gamma, lower=s.lower_z) if s.chance else 0.0
        self.solver_name = s.solver
        self.eps = s.eps
        self.outflow_limit = s.outflow_limit
        self.outflow_tol = s.outflow_tol
        self.overflow_cost = s.overflow_cost
        self.l1 = s.l1  # the roughness as an L1 term with difference variables: an LP
        # each tank's weight per m3 of its slacks c and s (CC-MPC only; set by _cost, read by
        # the tail)
        self.slack_c = self.slack_s = np.zeros(0)
        self._sizes()
        self._equalities()
        self._inequalities()
        self._bounds()
        self._cost()
        self.var_e: np.ndarray | None = None  # the model error's variance (CC-MPC only)
        if self.chance:  # MPC needs no sigma (and at a whole event's N, Sw would not fit)
            self._variances()
        self.tail = Tail(self) if s.tail_steps else None
        if self.tail is not None:
            self._add_tail(self.tail)
        self._P_scaled = sp.csc_matrix(self.P / self.cost_scale)
        self.backend = make_backend(s.solver, s.eps) if backend is None else backend
        self.retry_settings = s.retry
        self.retry_solver = None if self.retry_settings is None else self.retry_settings.solver
        self._retry_backend = retry_backend
        self._retry: MPCProblem | None = None  # built on first use
        self._box: BoxMaker | None = None

    # ------------------------------------------------------------------ build
    def _sizes(self) -> None:
        """Sizes, state scaling, the tank limits and the layout of z and of the rows."""
        m = self.model
        dt = m.dt
        nt, nx, nu, nw = m.nt, m.nx, m.nu, m.nw
        self.nt, self.nx, self.nu, self.nw = nt, nx, nu, nw
        # Scaling of the state: tank volumes / dt; delay cells (flows) as they are.
        d = np.ones(nx)
        d[:nt] = 1.0 / dt
        self.d = d
        self.At = (d[:, None] * m.A) / d[None, :]
        self.Bwt = d[:, None] * m.Bw
        self.But = d[:, None] * m.Bu
        self.Bot = d[:, None] * m.Bo

        tanks = m.network.tanks
        ctrl = [j for j, t in enumerate(tanks) if t.controlled]
        self.ctrl_tanks = ctrl
        self.vmax = np.array([t.max_volume for t in tanks]) / dt
        self.umax = np.array([tanks[j].max_flow for j in ctrl])
        self.beta_ctrl = np.array([tanks[j].beta for j in ctrl])
        jj_of = {tanks[j].name: jj for jj, j in enumerate(ctrl)}
        #: the flow limits of the description: (controlled outlets whose path crosses the
        #: limited link, max_flow)
        self.flow_limits = [
            ([jj_of[name] for name in lim.tanks], lim.max_flow) for lim in m.network.limits
        ]
        self.segments: list[tuple[tuple[float, float], ...]]
        if self.outflow_limit == "linear":  # the paper's q_u <= beta V (19)
            self.segments = [((0.0, float(b)),) for b in self.beta_ctrl]
        else:  # piecewise-linear orifice curve (see Tank.outflow_segments)
            self.segments = [tanks[j].outflow_segments(self.outflow_tol) for j in ctrl]
        lines = [len(sg) for sg in self.segments]
        self.layout = Layout.of(self.settings, m, lines, len(self.flow_limits))
        self.off, self.nz = self.layout.off, self.layout.nz  # each block's (start, stop), len(z)

    def _equalities(self) -> None:
        """x~[k+1] - At x~[k] - But u[k] - Bot qw[k] = Bwt w[k] (+ At x~0 for k = 0)."""
        N, nx, L = self.N, self.nx, self.layout
        Ix = sp.identity(nx, format="csr")
        blocks_rows, blocks_cols, blocks_vals = [], [], []

        def add(rows0: int, cols0: int, M: sp.spmatrix | np.ndarray) -> None:
            M = sp.coo_matrix(M)
            blocks_rows.append(M.row + rows0)
            blocks_cols.append(M.col + cols0)
            blocks_vals.append(M.data)

        for k in range(N):
            r = k * nx
            add(r, L.at("x", k), Ix)
            if k > 0:
                add(r, L.at("x", k - 1), -self.At)
            add(r, L.at("u", k), -self.But)
            add(r, L.at("qw", k), -self.Bot)
        self.Aeq = sp.csc_matrix(
            (
                np.concatenate(blocks_vals),
                (np.concatenate(blocks_rows), np.concatenate(blocks_cols)),
            ),
            shape=(N * nx, self.nz),
        )
        if self.l1:  # u[k] - u[k-1] - dp[k] + dm[k] = 0 (u[-1] = u_prev on the right)
            rows = l1_rows(N, self.nu, L.at("u", 0), L.at("dp", 0), self.nz)
            self.Aeq = sp.csc_matrix(sp.vstack([self.Aeq, rows]))
        self.Aeq.eliminate_zeros()

    def _inequalities(self) -> None:
        """G z <= h: the upper tank limits with their slacks and the outflow bounds.

        The rows come in the order of :class:`~solver.qp.layout.Layout`, which names them; how
        each one's h depends on sigma and on x~0 is recorded so that :meth:`data` fills h per
        solve."""
        N, nt, dt, L = self.N, self.nt, self.model.dt, self.layout
        tanks, at, vmax = self.model.network.tanks, L.at, self.vmax
        g = _Rows([], [], [], [], [], [])
        for k in range(N):
            for i, t in enumerate(tanks):
                vi = at("x", k, i)
                qi = at("qw", k, i)
                if self.chance:
                    ci = at("c", k, i)
                    si = at("s", k, i)
                    # (11)/(26): v~[k+1] + qw[k] - c~[k] <= vmax - sigma~ Q
                    rr = g.add([(vi, 1.0), (qi, 1.0), (ci, -1.0)], vmax[i])
                    g.h_sigma.append((rr, k * nt + i, -self.Q / dt))
                    if not t.controlled:
                        # (10): -v~[k+1] - s~[k] <= -sigma~ Q
                        rr = g.add([(vi, -1.0), (si, -1.0)], 0.0)
                        g.h_sigma.append((rr, k * nt + i, -self.Q / dt))
            for jj, j in enumerate(self.ctrl_tanks):
                ui = at("u", k, jj)
                # (19)/(29) per line of the outflow bound: u <= a + b (E V[k] - sigma Q + s)
                for a_l, b_l in self.segments[jj]:
                    b_dt = b_l * dt
                    entries = [(ui, 1.0)]
                    if self.chance:
                        entries.append((at("s", k, j), -b_dt))
                    if k == 0:
                        rr = g.add(entries, a_l)
                        g.h_x0.append((rr, j, b_dt))
                    else:
                        entries.append((at("x", k - 1, j), -b_dt))
                        rr = g.add(entries, a_l)
                        if self.chance:  # - b sigma(V[k]) Q
                            g.h_sigma.append((rr, (k - 1) * nt + j, -b_l * self.Q))
            for tanks_l, max_flow in self.flow_limits:  # a downstream capacity: sum u <= max
                g.add([(at("u", k, jj), 1.0) for jj in tanks_l], max_flow)
        if len(g.h_const) != L.ineq_fine.stop:  # the rows that lp.py and data() read by kind
            raise RuntimeError("the inequality rows are not in the order of the layout")
        self.G = sp.csc_matrix((g.vals, (g.rows, g.cols)), shape=(len(g.h_const), self.nz))
        self._h_const_arr = np.array(g.h_const)
        self._hs_rows, self._hs_idx, self._hs_fac = _split(g.h_sigma)
        self._hx_rows, self._hx_tank, self._hx_fac = _split(g.h_x0)

    def _bounds(self) -> None:
        """0 <= V <= Vmax, 0 <= u <= umax, qw, c, s >= 0; the bound on s is set per solve."""
        nt, blocks = self.nt, self.layout.blocks
        lb = np.full(self.nz, -np.inf)
        ub = np.full(self.nz, np.inf)
        for k in range(self.N):
            x, u = blocks["x"].at(k), blocks["u"].step(k)
            lb[x : x + nt], ub[x : x + nt] = 0.0, self.vmax
            lb[u], ub[u] = 0.0, self.umax
        lb[blocks["qw"].span] = 0.0
        if self.l1:
            lb[blocks["dp"].start : blocks["dm"].stop] = 0.0
        if self.chance:
            lb[blocks["c"].span] = lb[blocks["s"].span] = 0.0
            ub[blocks["s"].span] = 0.0  # filled per solve from sigma
        self.lb0, self.ub0 = lb, ub

    def _cost(self) -> None:
        """P and the constant part q0 of q (eq. 43/47), and the cost scale the solvers see."""
        m, N, nx, nu, nt, n = self.model, self.N, self.nx, self.nu, self.nt, self.nz
        dt, d, at, blocks = m.dt, self.d, self.layout.at, self.layout.blocks
        counted = self.settings.steps_counted
        tanks = m.network.tanks
        w = m.network.weights
        R = w.roughness
        q = np.zeros(n)
        # roughness: R sum_k |u[k] - u[k-1]|^2 -> P on u, and -2 R u_prev on u[0]
        Dm = sp.identity(N) - sp.eye(N, k=-1)
        Pu = 2.0 * R * sp.kron(Dm.T @ Dm, sp.identity(nu))
        P = sp.block_diag(
            [sp.csc_matrix((N * nx, N * nx)), Pu, sp.csc_matrix((n - N * nx - N * nu,) * 2)],
            format="csc",
        )
        self.P = sp.csc_matrix((n, n)) if self.l1 else sp.csc_matrix(P)
        W = np.array([t.overflow_weight for t in tanks])
        rw = [m.network.receiving_waters.get(t.receiving, 1.0) for t in tanks]
        # the cost of each scaled state after a step: the WWTP flow wwtp_x @ x[k+1] and the water
        # held in the tanks (store_weight |wwtp_flow| / dt per m3); the tail sums it exactly
        # over the fine states of its steps
        x_cost = w.wwtp_flow * m.wwtp_x / d
        x_cost[:nt] += self.settings.store_weight * abs(w.wwtp_flow) / dt / d[:nt]
        self.x_cost = x_cost
        cols = np.flatnonzero(x_cost).tolist()
        for k in range(N):
            for i in range(nt):
                steps_counted = counted(k)
                q[at("qw", k, i)] = w.river_creek_flow * rw[i] + W[i] * dt * steps_counted
            # the state after the step (+ wwtp_u @ u for a controlled WWTP tank)
            for col in cols:
                q[at("x", k, col)] += x_cost[col]
            for jj in np.flatnonzero(m.wwtp_u).tolist():
                q[at("u", k, jj)] += w.wwtp_flow * m.wwtp_u[jj]
        if self.overflow_cost == "priority":  # the terminal cost of stored water (V[N], m3)
            tw, M = self.settings.terminal_weight, self.settings.tail_steps
            for i in range(nt):
                q[self.layout.state_after(M, i)] += tw * W[i] * counted(0) * dt
        if self.chance:
            # 10 per m3 (the paper's), or the tank's own (MPCSettings.slack_weights)
            self.slack_c = m.network.slack_weights(self.settings.slack_weights == "tank")
            # s is a volume (m3) for every tank; for a controlled tank the paper's flow slack of
            # (29) is beta * s, so weighing s by 10 beta keeps its cost of 10 per m3/s
            beta = np.array([t.beta if t.controlled else 1.0 for t in tanks])
            self.slack_s = self.slack_c * beta
            q[blocks["c"].span] = np.tile(self.slack_c * dt, N)
            q[blocks["s"].span] = np.tile(self.slack_s * dt, N)
        if self.l1:
            q[blocks["dp"].start : blocks["dm"].stop] = self.settings.l1_weight
        # Weight scaling: the cost spans 1e-2 (roughness) to ~1e8 (early overflow); the solvers
        # see it divided by ``cost_scale`` (objective values are reported unscaled). The default,
        # 1/100 of the largest overflow weight, was the most accurate for PIQP among 1e0..1e4
        # (bench/solvers.py); larger divisors push the WWTP and roughness terms below its
        # tolerances in dry weather.
        self.cost_scale = float(self.settings.cost_scale or W.max() / 100.0)
        self.q0 = q
        self.R = R  # the roughness weight (eq. 43)

    def _add_tail(self, tail: Tail) -> None:
        """The coarse tail's rows after the fine ones (the tail set its columns' bounds and costs
        in place), and the default cost scale grown with its largest overflow weight (HiGHS
        fails on 12 x 6 tails of storm states at the fine problem's scale)."""
        self.Aeq = sp.csc_matrix(sp.vstack([self.Aeq, tail.Aeq]))
        self.Aeq.eliminate_zeros()
        self.G = sp.csc_matrix(sp.vstack([self.G, tail.G]))
        self._h_const_arr = np.concatenate([self._h_const_arr, tail.h_const])
        if not self.settings.cost_scale:
            self.cost_scale *= max(tail.counted) / self.N

    def _variances(self) -> None:
        """The stacked squared sensitivities of the tank volumes (for sigma, eq. 50)."""
        N = self.N
        self._Sx2, self._Sw2 = tank_variance_maps(self.model, N)
        # the identified model error (solver/studies/calibration.py), on the upper limits only
        e = model_error_std(self.model.network)
        use = self.chance and self.settings.model_error != "none" and bool(e.any())
        self.var_e = model_error_variance(self.model, N, e) if use else None

    # ------------------------------------------------------------------ data
    def tank_std(self, var_x0: np.ndarray, var_w: np.ndarray) -> np.ndarray:
        """sigma of V[k+1] for k = 0..N-1, stacked (N*nt,), m3 (exact, eq. 50)."""
        var = self._Sx2 @ var_x0 + self._Sw2 @ var_w.reshape(-1)
        return np.sqrt(np.maximum(var, 0.0))

    def data(
        self,
        x0: np.ndarray,
        w_mean: np.ndarray,
        w_std: np.ndarray | None = None,
        var_x0: np.ndarray | None = None,
        u_prev: np.ndarray | None = None,
        fixed: Mapping[int, float] | None = None,
        fixed_at_most: bool = False,
    ) -> tuple[QPData, np.ndarray]:
        """The QP for one state and forecast window; returns it and sigma of tank volumes.
        The window (``w_mean``, ``w_std``) has ``Nf`` = N + tail_steps tail_every rows.

        ``fixed`` pins controlled outlets (index in the controlled tanks -> flow, m3/s) over the
        whole horizon: their flow bounds become ``flow <= u <= flow`` (``fixed_at_most``:
        ``0 <= u <= flow``, for a tank that would run dry) and their volume-dependent outflow
        bound is lifted (the flow is the real orifice's at a fixed setting, not the model's
        line). The other outlets are optimized around them."""
        N, nx, nt = self.N, self.nx, self.nt
        w_all = np.asarray(w_mean, dtype=float)
        if w_all.shape != (self.Nf, self.nw):
            raise ValueError(
                f"forecast window must have shape ({self.Nf}, {self.nw}), got {w_all.shape}"
            )
        w_std_all = None if w_std is None else np.asarray(w_std, dtype=float)
        w_mean, w_std = w_all[:N], None if w_std_all is None else w_std_all[:N]
        xt0 = self.d * np.asarray(x0, dtype=float)
        beq = w_mean @ self.Bwt.T
        beq[0] += self.At @ xt0
        if self.settings.passive_anchor:  # the first step's passive outflows: the orifice's
            offset = self.model.passive_offset(np.asarray(x0, dtype=float)[:nt])
            beq[0] += self.d * (self.model.passive_out @ offset)
        beq = beq.reshape(-1)
        if self.l1:
            tail = np.zeros(N * self.nu)
            if u_prev is not None:
                tail[: self.nu] = np.asarray(u_prev, dtype=float)
            beq = np.concatenate([beq, tail])
        h = self._h_const_arr.copy()
        h[self._hx_rows] += self._hx_fac * xt0[self._hx_tank]  # beta dt * V0/dt
        ub = self.ub0.copy()
        if self.chance:
            var_w = np.zeros_like(w_mean) if w_std is None else np.asarray(w_std, float) ** 2
            vx0 = np.zeros(nx) if var_x0 is None else np.asarray(var_x0, dtype=float)
            std = self.tank_std(vx0, var_w)
            h[self._hs_rows] += self._hs_fac * std[self._hs_idx]
            sig = std.reshape(N, nt)
            prev = np.vstack([np.zeros((1, nt)), sig[:-1]])  # sigma(V[k]); V[0] is measured
            # (13): passive s <= sigma(V[k+1]) Q ; (30): controlled s <= sigma(V[k]) Q
            bounds = np.where(self.layout.passive_mask[None, :], sig, prev) * self.Q / self.model.dt
            ub[self.layout.blocks["s"].span] = np.maximum(bounds.reshape(-1), 0.0)
            paper = std  # the forecast noise's sigma (the tail's lower and slack rows read it)
            if self.var_e is not None:  # (11)/(26) with sigma of forecast and model error
                wide = np.sqrt(std**2 + self.var_e)
                h[self.layout.upper_rows] -= self.Q / self.model.dt * (wide - std)
                std = wide
        else:
            std = paper = np.zeros(N * nt)
        lb = self.lb0
        if fixed:
            lb = lb.copy()
            for jj, flow in fixed.items():
                cols = self.layout.blocks["u"].series(jj)
                lb[cols] = 0.0 if fixed_at_most else float(flow)
                ub[cols] = float(flow)
                h[self.layout.outflow_rows[jj]] += FREE_ROW
        if self.tail is not None:
            beq = np.concatenate([beq, self.tail.beq(self, w_all)])
            lb = self.tail.fill(self, h, lb, ub, paper, w_std_all, var_x0, fixed, fixed_at_most)
        q = self.q0.copy()
        const = 0.0
        if u_prev is not None and not self.l1:
            up = np.asarray(u_prev, dtype=float)
            q[self.layout.blocks["u"].step(0)] += -2.0 * self.R * up
            const = float(self.R * up @ up)
        return (
            QPData(self.P, q, self.Aeq, beq, self.G, h, lb, ub, const),
            std.reshape(N, nt),
        )

    def scaled(self, qp: QPData) -> QPData:
        """The same QP with the cost divided by ``cost_scale`` (what the solvers see)."""
        f = 1.0 / self.cost_scale
        return QPData(
            self._P_scaled, qp.q * f, qp.Aeq, qp.beq, qp.G, qp.h, qp.lb, qp.ub, qp.const * f
        )

    # ------------------------------------------------------------------ solve
    def solve(
        self,
        x0: np.ndarray,
        w_mean: np.ndarray,
        w_std: np.ndarray | None = None,
        var_x0: np.ndarray | None = None,
        u_prev: np.ndarray | None = None,
        fixed: Mapping[int, float] | None = None,
        fixed_at_most: bool = False,
    ) -> Plan:
        """Solve for one state and forecast; a failed solve goes once to the retry solver.
        ``fixed``, ``fixed_at_most``: pinned outlets (:meth:`data`).

        An LP back end's solve (one that returns row duals) is accepted only with a
        certificate (:func:`solver.qp.lp.certify`, its time counted in ``solve_time``);
        without one, or when the LP is infeasible, the retry is the QP path
        (``MPCSettings.retry``) and the status says ``"highs <why> -> piqp: <its status>"``."""
        qp, std = self.data(x0, w_mean, w_std, var_x0, u_prev, fixed, fixed_at_most)
        t0 = time.perf_counter()
        scaled = self.scaled(qp)
        sol = self.backend.solve(scaled)
        status, ok, z, cert = sol.status, sol.ok, sol.z, None
        if sol.y is not None:
            status, ok, z, cert, sol = certified(self, qp, scaled, sol, u_prev)
        elapsed = time.perf_counter() - t0
        plan = self._plan(qp, z, std, status, ok, sol.iterations, elapsed, u_prev, cert)
        if plan.ok:
            return plan
        retry = self.retry_problem()
        if retry is None:
            return plan
        again = retry.solve(x0, w_mean, w_std, var_x0, u_prev, fixed, fixed_at_most)
        if self.solver_name in LP_SOLVERS:  # the fall-back to the QP path
            again.status = (
                f"{self.solver_name} {plan.status} -> {self.retry_solver}: {again.status}"
            )
        else:
            again.status = f"{plan.status}; retried with {self.retry_solver}: {again.status}"
        again.solve_time += plan.solve_time
        again.iterations += plan.iterations
        again.retried = True
        return again

    @property
    def box_maker(self) -> BoxMaker:
        """The finite box of the certificate (:mod:`solver.qp.lp`), built on first use."""
        if self._box is None:
            self._box = BoxMaker(self)
        return self._box

    def retry_problem(self) -> MPCProblem | None:
        """The problem of the retry solver (built on first use), or None without one."""
        if self.retry_settings is None:
            return None
        if self._retry is None:
            self._retry = MPCProblem(self.model, self.retry_settings, backend=self._retry_backend)
        return self._retry

    def _plan(
        self,
        qp: QPData,
        z: np.ndarray | None,
        std: np.ndarray,
        status: str,
        ok: bool,
        iters: int,
        elapsed: float,
        u_prev: np.ndarray | None = None,
        cert: Certificate | None = None,
    ) -> Plan:
        N, nx, nt, nu = self.N, self.nx, self.nt, self.nu
        if z is None or not np.all(np.isfinite(z)):
            u, qw, x = (np.full(shape, np.nan) for shape in ((N, nu), (N, nt), (N, nx)))
            return Plan(status, False, math.nan, elapsed, iters, u, qw, x, std)
        blocks = self.layout.blocks
        x = blocks["x"].of(z) / self.d
        u = blocks["u"].of(z)
        qw = blocks["qw"].of(z)
        c = s = None
        if self.chance:
            c = blocks["c"].of(z) * self.model.dt
            s = blocks["s"].of(z) * self.model.dt
        f = quadratic_cost(self, z, u_prev) if self.l1 else qp.objective(z)
        plan = Plan(status, ok, f, elapsed, iters, u, qw, x, std, c, s, z)
        if cert is not None:
            plan.bound, plan.gap = cert.bound, cert.gap
        return plan
