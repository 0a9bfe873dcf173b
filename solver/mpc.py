"""MPC (paper eqs. 43-46) and CC-MPC with slacks (eqs. 47-50) as one sparse QP, built once.

Decision vector, stacked by step k = 0..N-1 (the predicted states are variables, so the
constraint matrices keep a fixed banded sparsity pattern)::

    z = [ x~[1..N] | u[0..N-1] | qw[0..N-1] | c~[0..N-1] | s~[0..N-1] ]   (c, s only for CC-MPC)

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
tank (T3 a quarter full on oct2005). :class:`MPCController` therefore opens an orifice fully
whenever the plan asks for all the bound allows; with that rule the two bounds gave the same
closed-loop KPIs within 0.6 % on three events (README, "Modelling choices"), and the line needs
a quarter of the constraint rows, so it is the default. The slack s is a volume here for every
tank; for a controlled tank it is weighted 10 beta per m3, i.e. 10 per m3/s of the paper's flow
slack.

Cost (eq. 43/47): roughness ``R sum (u[k] - u[k-1])^2``; river/creek flow ``2 sum qw``; WWTP
``-1 sum beta_T1 V_T1[k+1]``; accumulated overflow volume ``sum_k W' V^w[k]`` with
``V^w[k] = sum_{i<=k} dt qw[i]`` (so qw[i] is weighted ``W dt (N - i)``); slacks ``10`` per
m3 of c and of the passive s, ``10`` per m3/s of the control-limit slack.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from solver.chance import check_gamma, truncated_quantile
from solver.controllers import BC_SETTINGS, Action
from solver.forecast import ForecastWindow
from solver.model import LinearModel, build_model, stacked
from solver.network import Network

SOLVERS = ("piqp", "clarabel", "osqp")
DEFAULT_HORIZON = 24
DEFAULT_SOLVER = "piqp"
DEFAULT_SKIP_FILL = 0.9  # skip the solve while no tank can pass 90 % of its volume (clear_ahead)


@dataclass
class QPData:
    """min 1/2 z'Pz + q'z  s.t.  Aeq z = beq,  G z <= h,  lb <= z <= ub."""

    P: sp.csc_matrix
    q: np.ndarray
    Aeq: sp.csc_matrix
    beq: np.ndarray
    G: sp.csc_matrix
    h: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    const: float = 0.0  # constant part of the cost (u_prev' R u_prev)

    def objective(self, z: np.ndarray) -> float:
        return float(0.5 * z @ (self.P @ z) + self.q @ z + self.const)

    def violation(self, z: np.ndarray) -> float:
        """Largest constraint violation (in the scaled units of z)."""
        parts = [
            np.abs(self.Aeq @ z - self.beq).max(initial=0.0),
            np.maximum(self.G @ z - self.h, 0.0).max(initial=0.0),
            np.maximum(self.lb - z, 0.0).max(initial=0.0),
            np.maximum(z - self.ub, 0.0).max(initial=0.0),
        ]
        return float(max(parts))


@dataclass
class Plan:
    """One solve: the plan over the horizon in physical units."""

    status: str
    ok: bool
    objective: float
    solve_time: float
    iterations: int
    u: np.ndarray  # (N, nu) control flows, m3/s
    qw: np.ndarray  # (N, nt) overflows, m3/s
    x: np.ndarray  # (N, nx) predicted states x[1..N] (volumes m3, cells m3/s)
    std: np.ndarray  # (N, nt) standard deviation of predicted tank volumes, m3
    c: np.ndarray | None = None  # (N, nt) m3
    s: np.ndarray | None = None  # (N, nt)
    z: np.ndarray | None = field(default=None, repr=False)
    retried: bool = False  # solved by the retry solver after the first one failed


class MPCProblem:
    """The QP of one controller, built once; ``solve`` updates vectors and re-solves."""

    def __init__(
        self,
        model: LinearModel,
        horizon: int = DEFAULT_HORIZON,
        *,
        chance: bool = False,
        gamma: float = 0.9,
        solver: str = DEFAULT_SOLVER,
        lower_z: float = -math.inf,
        eps: float = 1e-7,
        cost_scale: float | None = None,
        outflow_limit: str = "linear",
        overflow_cost: str = "accumulated",
        outflow_tol: float = 0.05,
        retry_solver: str | None = "clarabel",
    ) -> None:
        if horizon < 1:
            raise ValueError(f"horizon must be >= 1, got {horizon}")
        if solver not in SOLVERS:
            raise ValueError(f"unknown solver {solver!r}; choose one of {', '.join(SOLVERS)}")
        self.model = model
        self.N = int(horizon)
        self.chance = bool(chance)
        self.gamma = check_gamma(gamma)
        self.Q = truncated_quantile(self.gamma, lower=lower_z) if chance else 0.0
        self.solver_name = solver
        self.eps = eps
        if outflow_limit not in ("orifice", "linear"):
            raise ValueError(f"outflow_limit must be 'orifice' or 'linear', not {outflow_limit!r}")
        self.outflow_limit = outflow_limit
        self.outflow_tol = float(outflow_tol)  # relative gap of the piecewise-linear bound
        if overflow_cost not in ("accumulated", "volume"):
            raise ValueError(
                f"overflow_cost must be 'accumulated' or 'volume', not {overflow_cost!r}"
            )
        self.overflow_cost = overflow_cost
        self._cost_scale_opt = cost_scale
        self._build()
        self._solver = None
        # A second solver for the rare states the first one cannot finish (PIQP stalls at its
        # iteration limit on some states with every tank full); built on first use.
        if retry_solver is not None and retry_solver not in SOLVERS:
            raise ValueError(f"unknown retry solver {retry_solver!r}")
        self.retry_solver = retry_solver if retry_solver != solver else None
        self._retry: MPCProblem | None = None
        self._options = dict(
            chance=chance,
            gamma=gamma,
            lower_z=lower_z,
            outflow_limit=outflow_limit,
            overflow_cost=overflow_cost,
            outflow_tol=outflow_tol,
        )

    # ------------------------------------------------------------------ layout
    def _build(self) -> None:
        m, N = self.model, self.N
        net = m.network
        dt = m.dt
        nt, nx, nu, nw = m.nt, m.nx, m.nu, m.nw
        self.nt, self.nx, self.nu, self.nw = nt, nx, nu, nw
        # Scaling of the state: tank volumes / dt; delay cells (flows) as they are.
        d = np.ones(nx)
        d[:nt] = 1.0 / dt
        self.d = d
        self.At = (d[:, None] * m.A) / d[None, :]
        self.Bwt = d[:, None] * m.Bw
        But = d[:, None] * m.Bu
        Bot = d[:, None] * m.Bo

        off = {}
        n = 0
        for name, size in (("x", N * nx), ("u", N * nu), ("qw", N * nt)) + (
            (("c", N * nt), ("s", N * nt)) if self.chance else ()
        ):
            off[name] = (n, n + size)
            n += size
        self.off, self.nz = off, n

        def idx(name: str, k: int, i: int, width: int) -> int:
            return off[name][0] + k * width + i

        self._idx = idx
        tanks = net.tanks
        ctrl = [j for j, t in enumerate(tanks) if t.controlled]
        self.ctrl_tanks = ctrl
        vmax = np.array([t.max_volume for t in tanks]) / dt
        umax = np.array([tanks[j].max_flow for j in ctrl])
        beta = np.array([tanks[j].beta for j in ctrl])
        self.vmax, self.umax, self.beta_ctrl = vmax, umax, beta
        if self.outflow_limit == "linear":  # the paper's q_u <= beta V (19)
            self.segments = [((0.0, float(b)),) for b in beta]
        else:  # piecewise-linear orifice curve (see Tank.outflow_segments)
            self.segments = [tanks[j].outflow_segments(self.outflow_tol) for j in ctrl]

        # ---- equalities: x~[k+1] - At x~[k] - But u[k] - Bot qw[k] = Bwt w[k] (+ At x~0)
        Ix = sp.identity(nx, format="csr")
        blocks_rows, blocks_cols, blocks_vals = [], [], []

        def add(rows0: int, cols0: int, M: sp.spmatrix | np.ndarray) -> None:
            M = sp.coo_matrix(M)
            blocks_rows.append(M.row + rows0)
            blocks_cols.append(M.col + cols0)
            blocks_vals.append(M.data)

        for k in range(N):
            r = k * nx
            add(r, off["x"][0] + k * nx, Ix)
            if k > 0:
                add(r, off["x"][0] + (k - 1) * nx, -self.At)
            add(r, off["u"][0] + k * nu, -But)
            add(r, off["qw"][0] + k * nt, -Bot)
        self.Aeq = sp.csc_matrix(
            (
                np.concatenate(blocks_vals),
                (np.concatenate(blocks_rows), np.concatenate(blocks_cols)),
            ),
            shape=(N * nx, n),
        )
        self.Aeq.eliminate_zeros()

        # ---- inequalities G z <= h. Row kinds recorded to fill h per solve.
        rows, cols, vals = [], [], []
        h_const: list[float] = []
        h_sigma: list[tuple[int, int, float]] = []  # (row, stacked sigma index, factor)
        h_x0: list[tuple[int, int, float]] = []  # (row, tank, factor on x~0)
        r = 0

        def row(entries: list[tuple[int, float]], const: float) -> int:
            nonlocal r
            for c_, v_ in entries:
                rows.append(r)
                cols.append(c_)
                vals.append(v_)
            h_const.append(const)
            r += 1
            return r - 1

        for k in range(N):
            for i, t in enumerate(tanks):
                vi = idx("x", k, i, nx)
                qi = idx("qw", k, i, nt)
                if self.chance:
                    ci = idx("c", k, i, nt)
                    si = idx("s", k, i, nt)
                    # (11)/(26): v~[k+1] + qw[k] - c~[k] <= vmax - sigma~ Q
                    rr = row([(vi, 1.0), (qi, 1.0), (ci, -1.0)], vmax[i])
                    h_sigma.append((rr, k * nt + i, -self.Q / dt))
                    if not t.controlled:
                        # (10): -v~[k+1] - s~[k] <= -sigma~ Q
                        rr = row([(vi, -1.0), (si, -1.0)], 0.0)
                        h_sigma.append((rr, k * nt + i, -self.Q / dt))
            for jj, j in enumerate(ctrl):
                ui = idx("u", k, jj, nu)
                # (19)/(29) per line of the outflow bound: u <= a + b (E V[k] - sigma Q + s)
                for a_l, b_l in self.segments[jj]:
                    b_dt = b_l * dt
                    entries = [(ui, 1.0)]
                    if self.chance:
                        entries.append((idx("s", k, j, nt), -b_dt))
                    if k == 0:
                        rr = row(entries, a_l)
                        h_x0.append((rr, j, b_dt))
                    else:
                        entries.append((idx("x", k - 1, j, nx), -b_dt))
                        rr = row(entries, a_l)
                        if self.chance:  # - b sigma(V[k]) Q
                            h_sigma.append((rr, (k - 1) * nt + j, -b_l * self.Q))
        self.G = sp.csc_matrix((vals, (rows, cols)), shape=(r, n))
        self._h_const_arr = np.array(h_const)
        hs = np.array(h_sigma, dtype=float).reshape(-1, 3)
        self._hs_rows, self._hs_idx, self._hs_fac = (
            hs[:, 0].astype(int),
            hs[:, 1].astype(int),
            hs[:, 2],
        )
        hx = np.array(h_x0, dtype=float).reshape(-1, 3)
        self._hx_rows, self._hx_tank, self._hx_fac = (
            hx[:, 0].astype(int),
            hx[:, 1].astype(int),
            hx[:, 2],
        )

        # ---- bounds
        lb = np.full(n, -np.inf)
        ub = np.full(n, np.inf)
        for k in range(N):
            for i in range(nt):
                lb[idx("x", k, i, nx)] = 0.0
                ub[idx("x", k, i, nx)] = vmax[i]
            for jj in range(nu):
                lb[idx("u", k, jj, nu)] = 0.0
                ub[idx("u", k, jj, nu)] = umax[jj]
        a, b = off["qw"]
        lb[a:b] = 0.0
        if self.chance:
            for name in ("c", "s"):
                a, b = off[name]
                lb[a:b] = 0.0
            a, b = off["s"]
            ub[a:b] = 0.0  # filled per solve from sigma
            self._s_passive = np.array([not t.controlled for t in tanks])
        self.lb0, self.ub0 = lb, ub

        # ---- cost
        w = net.weights
        R = w.roughness
        q = np.zeros(n)
        # roughness: R sum_k |u[k] - u[k-1]|^2 -> P on u, and -2 R u_prev on u[0]
        Dm = sp.identity(N) - sp.eye(N, k=-1)
        Pu = 2.0 * R * sp.kron(Dm.T @ Dm, sp.identity(nu))
        P = sp.block_diag(
            [sp.csc_matrix((N * nx, N * nx)), Pu, sp.csc_matrix((n - N * nx - N * nu,) * 2)],
            format="csc",
        )
        self.P = sp.csc_matrix(P)
        self._P_scaled: sp.csc_matrix  # set once the cost scale is known
        W = np.array([t.overflow_weight for t in tanks])
        for k in range(N):
            for i in range(nt):
                steps_counted = (N - k) if self.overflow_cost == "accumulated" else N
                q[idx("qw", k, i, nt)] = w.river_creek_flow + W[i] * dt * steps_counted
            # WWTP flow after the step: wwtp_x @ x[k+1] (+ wwtp_u @ u for a controlled WWTP tank)
            for col in np.flatnonzero(m.wwtp_x):
                q[idx("x", k, col, nx)] += w.wwtp_flow * m.wwtp_x[col] / d[col]
            for jj in np.flatnonzero(m.wwtp_u):
                q[idx("u", k, jj, nu)] += w.wwtp_flow * m.wwtp_u[jj]
        if self.chance:
            a, b = off["c"]
            q[a:b] = w.slack * dt
            a, b = off["s"]
            # s is a volume (m3) for every tank; for a controlled tank the paper's flow slack of
            # (29) is beta * s, so weighing s by 10 beta keeps its cost of 10 per m3/s
            s_w = np.array([w.slack * dt * (t.beta if t.controlled else 1.0) for t in tanks])
            q[a:b] = np.tile(s_w, N)
        # Weight scaling: the cost spans 1e-2 (roughness) to ~1e8 (early overflow); the solvers
        # see it divided by ``cost_scale`` (objective values are reported unscaled). The default,
        # 1/100 of the largest overflow weight, was the most accurate for PIQP among 1e0..1e4
        # (bench/solvers.py); larger divisors push the WWTP and roughness terms below its
        # tolerances in dry weather.
        self.cost_scale = float(self._cost_scale_opt or W.max() / 100.0)
        self.q0 = q
        self._R = R
        self._P_scaled = sp.csc_matrix(self.P / self.cost_scale)

        pred = stacked(m, N)
        tank_rows = np.concatenate([np.arange(k * nx, k * nx + nt) for k in range(N)])
        self._Sx2 = pred.Sx2[tank_rows]
        self._Sw2 = sp.csr_matrix(pred.Sw2[tank_rows])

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
    ) -> tuple[QPData, np.ndarray]:
        """The QP for one state and forecast window; returns it and sigma of tank volumes."""
        N, nx, nt = self.N, self.nx, self.nt
        w_mean = np.asarray(w_mean, dtype=float)
        if w_mean.shape != (N, self.nw):
            raise ValueError(
                f"forecast window must have shape ({N}, {self.nw}), got {w_mean.shape}"
            )
        xt0 = self.d * np.asarray(x0, dtype=float)
        beq = w_mean @ self.Bwt.T
        beq[0] += self.At @ xt0
        beq = beq.reshape(-1)
        h = self._h_const_arr.copy()
        h[self._hx_rows] += self._hx_fac * xt0[self._hx_tank]  # beta dt * V0/dt
        ub = self.ub0.copy()
        if self.chance:
            var_w = np.zeros_like(w_mean) if w_std is None else np.asarray(w_std, float) ** 2
            vx0 = np.zeros(nx) if var_x0 is None else np.asarray(var_x0, dtype=float)
            std = self.tank_std(vx0, var_w)
            h[self._hs_rows] += self._hs_fac * std[self._hs_idx]
            a, _ = self.off["s"]
            sig = std.reshape(N, nt)
            prev = np.vstack([np.zeros((1, nt)), sig[:-1]])  # sigma(V[k]); V[0] is measured
            # (13): passive s <= sigma(V[k+1]) Q ; (30): controlled s <= sigma(V[k]) Q
            bounds = np.where(self._s_passive[None, :], sig, prev) * self.Q / self.model.dt
            ub[a : a + N * nt] = np.maximum(bounds.reshape(-1), 0.0)
        else:
            std = np.zeros(N * nt)
        q = self.q0.copy()
        const = 0.0
        if u_prev is not None:
            up = np.asarray(u_prev, dtype=float)
            a, _ = self.off["u"]
            q[a : a + self.nu] += -2.0 * self._R * up
            const = float(self._R * up @ up)
        return (
            QPData(self.P, q, self.Aeq, beq, self.G, h, self.lb0, ub, const),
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
    ) -> Plan:
        qp, std = self.data(x0, w_mean, w_std, var_x0, u_prev)
        t0 = time.perf_counter()
        z, status, ok, iters = self._backend_solve(self.scaled(qp))
        elapsed = time.perf_counter() - t0
        plan = self._plan(qp, z, std, status, ok, iters, elapsed)
        if plan.ok or self.retry_solver is None:
            return plan
        if self._retry is None:  # unscaled cost, tight tolerance: slower, but robust here
            self._retry = MPCProblem(
                self.model,
                self.N,
                solver=self.retry_solver,
                eps=1e-9,
                cost_scale=1.0,
                retry_solver=None,
                **self._options,
            )
        again = self._retry.solve(x0, w_mean, w_std, var_x0, u_prev)
        again.status = f"{plan.status}; retried with {self.retry_solver}: {again.status}"
        again.solve_time += plan.solve_time
        again.iterations += plan.iterations
        again.retried = True
        return again

    def _plan(
        self,
        qp: QPData,
        z: np.ndarray | None,
        std: np.ndarray,
        status: str,
        ok: bool,
        iters: int,
        elapsed: float,
    ) -> Plan:
        N, nx, nt, nu = self.N, self.nx, self.nt, self.nu
        if z is None or not np.all(np.isfinite(z)):

            def nan(shape: tuple[int, int]) -> np.ndarray:
                return np.full(shape, np.nan)

            return Plan(
                status,
                False,
                math.nan,
                elapsed,
                iters,
                nan((N, nu)),
                nan((N, nt)),
                nan((N, nx)),
                std,
            )
        o = self.off
        x = z[o["x"][0] : o["x"][1]].reshape(N, nx) / self.d
        u = z[o["u"][0] : o["u"][1]].reshape(N, nu)
        qw = z[o["qw"][0] : o["qw"][1]].reshape(N, nt)
        c = s = None
        if self.chance:
            c = z[o["c"][0] : o["c"][1]].reshape(N, nt) * self.model.dt
            s = z[o["s"][0] : o["s"][1]].reshape(N, nt) * self.model.dt
        return Plan(status, ok, qp.objective(z), elapsed, iters, u, qw, x, std, c, s, z)

    def _backend_solve(self, qp: QPData) -> tuple[np.ndarray | None, str, bool, int]:
        if self.solver_name == "piqp":
            return self._solve_piqp(qp)
        if self.solver_name == "clarabel":
            return self._solve_clarabel(qp)
        return self._solve_osqp(qp)

    def _solve_piqp(self, qp: QPData) -> tuple[np.ndarray | None, str, bool, int]:
        import piqp

        xl, xu = qp.lb, qp.ub
        if self._solver is None:
            s = piqp.SparseSolver()
            s.settings.eps_abs = self.eps
            s.settings.eps_rel = self.eps * 1e-1
            s.settings.verbose = False
            s.settings.max_iter = 100  # typical solves take 15-60; the rest go to the retry
            s.setup(qp.P, qp.q, qp.Aeq, qp.beq, qp.G, None, qp.h, xl, xu)
            self._solver = s
        else:
            self._solver.update(c=qp.q, b=qp.beq, h_u=qp.h, x_l=xl, x_u=xu)
        st = self._solver.solve()
        ok = st == piqp.PIQP_SOLVED
        return (
            np.array(self._solver.result.x),
            str(st).split(".")[-1],
            ok,
            int(self._solver.result.info.iter),
        )

    def _clarabel_matrices(self, qp: QPData) -> tuple[sp.csc_matrix, np.ndarray]:
        lbf, ubf = np.isfinite(qp.lb), np.isfinite(qp.ub)
        n = self.nz
        eye = sp.identity(n, format="csr")
        A = sp.vstack([qp.Aeq, qp.G, -eye[lbf], eye[ubf]], format="csc")
        b = np.concatenate([qp.beq, qp.h, -qp.lb[lbf], qp.ub[ubf]])
        return A, b

    def _solve_clarabel(self, qp: QPData) -> tuple[np.ndarray | None, str, bool, int]:
        import clarabel

        A, b = self._clarabel_matrices(qp)
        if self._solver is None:
            st = clarabel.DefaultSettings()
            st.verbose = False
            st.tol_gap_abs = st.tol_gap_rel = st.tol_feas = self.eps
            st.presolve_enable = False  # keep the constraint layout fixed for updates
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
        ok = status in ("Solved", "AlmostSolved")
        return np.array(sol.x), status, ok, int(sol.iterations)

    def _solve_osqp(self, qp: QPData) -> tuple[np.ndarray | None, str, bool, int]:
        import osqp

        n = self.nz
        eye = sp.identity(n, format="csc")
        A = sp.vstack([qp.Aeq, qp.G, eye], format="csc")
        lo = np.concatenate([qp.beq, np.full(qp.G.shape[0], -np.inf), qp.lb])
        hi = np.concatenate([qp.beq, qp.h, qp.ub])
        if self._solver is None:
            s = osqp.OSQP()
            s.setup(
                sp.triu(qp.P, format="csc"),
                qp.q,
                A,
                lo,
                hi,
                verbose=False,
                eps_abs=self.eps,
                eps_rel=self.eps,
                max_iter=200000,
                polishing=True,
                warm_starting=True,
            )
            self._solver = s
        else:
            self._solver.update(q=qp.q, l=lo, u=hi)
        res = self._solver.solve()
        status = str(res.info.status)
        ok = status.lower().startswith("solved")
        return np.array(res.x), status, ok, int(res.info.iter)


class MPCController:
    """MPC / CC-MPC behind the common controller interface.

    The measured state is the tank volumes. The delay cells (water on its way between tanks)
    are not measured; the controller carries them forward with its own model, from the
    volumes it measured, the flows it commanded and the forecast it was given a step earlier.
    """

    def __init__(
        self,
        network: Network,
        *,
        chance: bool = False,
        horizon: int = DEFAULT_HORIZON,
        gamma: float = 0.9,
        solver: str = DEFAULT_SOLVER,
        skip_fill: float = DEFAULT_SKIP_FILL,
        deadline: float | None = None,
        **problem_options,
    ) -> None:
        self.network = network
        self.skip_fill = float(skip_fill)  # 0 disables skipping
        # a solve slower than this (s) is treated as failed: its plan arrives too late to apply
        self.deadline = None if deadline is None else float(deadline)
        self.name = "ccmpc" if chance else "mpc"
        self.horizon = int(horizon)
        self.model = build_model(network)
        self.problem = MPCProblem(
            self.model, self.horizon, chance=chance, gamma=gamma, solver=solver, **problem_options
        )
        self.ctrl = [network.tank_index[t.name] for t in network.controlled]
        self._seg_a, self._seg_b = self._segment_arrays()
        self.fallback = {
            t.orifice.name: BC_SETTINGS.get(t.orifice.name, 1.0) for t in network.controlled
        }
        self.reset()

    def reset(self) -> None:
        m = self.model
        self._cells = np.zeros(m.nx - m.nt)
        self._var_cells = np.zeros(m.nx - m.nt)
        self._u_prev = np.zeros(m.nu)
        self._last: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
        self.last_plan: Plan | None = None

    def _segment_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """The outflow-bound lines as (nu, lines) arrays, padded with lines that never bind."""
        segs = self.problem.segments
        width = max(len(sg) for sg in segs)
        a = np.full((len(segs), width), np.inf)
        b = np.zeros((len(segs), width))
        for jj, sg in enumerate(segs):
            for j, (aj, bj) in enumerate(sg):
                a[jj, j], b[jj, j] = aj, bj
        return a, b

    def _limit_now(self, jj: int, volume: float) -> float:
        """The model's outflow bound of controlled tank ``jj`` at ``volume`` (m3/s)."""
        bound = min(a + b * volume for a, b in self.problem.segments[jj])
        return min(bound, float(self.problem.umax[jj]))

    def _advance_cells(self, volumes: np.ndarray) -> None:
        if self._last is None:
            return
        m = self.model
        v_prev, u_prev, w0, var_w0 = self._last
        x_prev = np.concatenate([v_prev, self._cells])
        var_prev = np.concatenate([np.zeros(m.nt), self._var_cells])
        self._cells = (m.A @ x_prev + m.Bu @ u_prev + m.Bw @ w0)[m.nt :]
        self._var_cells = m.step_variance(var_prev, var_w0)[m.nt :]

    def clear_ahead(
        self, x0: np.ndarray, mean: np.ndarray, std: np.ndarray, var_x0: np.ndarray
    ) -> bool:
        """True when, with every outlet as open as the model allows, no tank gets near a limit.

        Rolls the internal model forward over the horizon with the outflows at their bound (the
        tightened bound for CC-MPC) and the inflow at its gamma-quantile. If every tank stays
        below ``skip_fill`` of its maximum volume, no overflow, slack or upper limit can bind and
        the plan is "open fully" (what the QP returns then, up to the tiny roughness term), so
        the solve is skipped. tests/solver/test_simulation.py checks that results do not change.
        """
        m, p = self.model, self.problem
        nt, ctrl = m.nt, self.ctrl
        q_up = mean + p.Q * std if p.chance else mean
        inflow = q_up @ m.Bw.T  # (N, nx): what the inflows add at each step
        limit = self.skip_fill * p.vmax * m.dt
        if p.chance:  # the gamma-quantile of each volume must stay below the limit
            margin = p.tank_std(var_x0, std**2).reshape(-1, nt) * p.Q
            lower = np.vstack([np.zeros((1, nt)), margin[:-1]])[:, ctrl]  # sigma(V[k]) Q
        else:
            margin = np.zeros((self.horizon, nt))
            lower = margin[:, ctrl]
        A, Bu = m.A, m.Bu
        seg_a, seg_b, umax = self._seg_a, self._seg_b, p.umax
        x = x0
        for k in range(self.horizon):
            v = x[ctrl] - lower[k]
            u = np.maximum(np.minimum(umax, (seg_a + seg_b * v[:, None]).min(axis=1)), 0.0)
            x = A @ x + Bu @ u + inflow[k]
            if (x[:nt] + margin[k] > limit).any():
                return False
        return True

    def act(self, volumes: np.ndarray, t: float, forecast: ForecastWindow) -> Action:
        volumes = np.asarray(volumes, dtype=float)
        self._advance_cells(volumes)
        m = self.model
        x0 = np.concatenate([volumes, self._cells])
        var_x0 = np.concatenate([np.zeros(m.nt), self._var_cells])
        mean, std = forecast.mean[: self.horizon], forecast.std[: self.horizon]
        tanks = self.network.tanks
        settings: dict[str, float] = {}
        planned: dict[str, float] = {}
        applied = np.zeros(m.nu)
        if self.skip_fill > 0 and self.clear_ahead(x0, mean, std, var_x0):
            for jj, i in enumerate(self.ctrl):
                tk = tanks[i]
                settings[tk.orifice.name] = 1.0
                planned[tk.orifice.name] = self._limit_now(jj, volumes[i])
                applied[jj] = tk.orifice.flow(1.0, volumes[i] / tk.area)
            self._last = (volumes, applied, mean[0].copy(), std[0].copy() ** 2)
            self._u_prev = applied
            self.last_plan = None
            return Action(
                settings,
                planned,
                status="ok: clear ahead, open fully",
                info={"overflow": np.zeros(m.nt)},
            )
        plan = self.problem.solve(x0, mean, std, var_x0, self._u_prev)
        self.last_plan = plan
        late = self.deadline is not None and plan.solve_time > self.deadline
        if plan.ok and not late:
            for jj, i in enumerate(self.ctrl):
                tk = tanks[i]
                depth = volumes[i] / tk.area
                q = float(max(plan.u[0, jj], 0.0))
                if q >= self._limit_now(jj, volumes[i]) * (1.0 - 1e-4):
                    # the plan asks for all the outlet can pass: open fully (the model's bound
                    # lies up to 5 % below the real orifice curve)
                    s = 1.0
                else:
                    s = tk.orifice.setting_for_flow(q, depth)
                settings[tk.orifice.name] = s
                planned[tk.orifice.name] = q
                applied[jj] = tk.orifice.flow(s, depth)
            status = "ok (retried)" if plan.retried else "ok"
        else:
            settings = dict(self.fallback)
            for jj, i in enumerate(self.ctrl):
                tk = tanks[i]
                applied[jj] = tk.orifice.flow(settings[tk.orifice.name], volumes[i] / tk.area)
            if late:
                status = (
                    f"fallback: the solve took {plan.solve_time:.3f} s, over the deadline of "
                    f"{self.deadline:g} s"
                )
            else:
                status = f"fallback: solver status {plan.status}"
        self._last = (volumes, applied, mean[0].copy(), std[0].copy() ** 2)
        self._u_prev = applied
        return Action(
            settings=settings,
            planned_flow=planned or None,
            solve_time=plan.solve_time,
            solved=True,
            status=status,
            info={
                "objective": plan.objective,
                "iterations": plan.iterations,
                "retried": plan.retried,
                "solver_status": plan.status,
                # the one-step-ahead prediction the chance constraints were set on
                "expected_V": plan.x[0, : m.nt].copy(),
                "upper_V": plan.x[0, : m.nt] + self.problem.Q * plan.std[0]
                if self.problem.chance
                else plan.x[0, : m.nt].copy(),
                "overflow": plan.qw[0].copy(),
            }
            if plan.ok
            else {"solver_status": plan.status, "retried": plan.retried},
        )
