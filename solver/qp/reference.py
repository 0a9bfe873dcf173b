"""A plain CVXPY formulation of the same MPC / CC-MPC problem, written tank by tank from the
paper's equations and the network description (not from the fast path's matrices).

It is the reference the fast path (:mod:`solver.qp`) is tested and benchmarked against: slow
(the problem is rebuilt for every call) but easy to read against eqs. (2)-(50). It is solved
with PIQP (interior point) at tight tolerances. Clarabel through CVXPY was tried first and
reported "optimal" for dry-weather states at plans whose objective was 5-25 % above a point
that is feasible in this very formulation (checked by assigning the fast path's solution to the
CVXPY variables); the cost spans ten orders of magnitude and its termination test is relative
to the largest cost coefficient.

Standard deviations of the tank volumes come from an exact covariance recursion
``Sigma[k+1] = A Sigma[k] A' + Bw diag(var w[k]) Bw'``, an algorithm independent of the fast
path's stacked form.
"""

from __future__ import annotations

from dataclasses import dataclass

import cvxpy as cp
import numpy as np

from solver.model import LinearModel, truncated_quantile


@dataclass
class ReferenceSolution:
    status: str
    objective: float
    u: np.ndarray  # (N, nu)
    qw: np.ndarray  # (N, nt)
    volumes: np.ndarray  # (N, nt) V[1..N]
    std: np.ndarray  # (N, nt)


def covariance_std(model: LinearModel, var_x0: np.ndarray, var_w: np.ndarray) -> np.ndarray:
    """sigma of the tank volumes V[1..N] by the exact covariance recursion."""
    cov = np.diag(var_x0)
    out = []
    for k in range(var_w.shape[0]):
        cov = model.A @ cov @ model.A.T + model.Bw @ np.diag(var_w[k]) @ model.Bw.T
        out.append(np.sqrt(np.maximum(np.diag(cov)[: model.nt], 0.0)))
    return np.array(out)


def solve_reference(
    model: LinearModel,
    x0: np.ndarray,
    w_mean: np.ndarray,
    w_std: np.ndarray | None = None,
    var_x0: np.ndarray | None = None,
    u_prev: np.ndarray | None = None,
    *,
    chance: bool = False,
    gamma: float = 0.9,
    solver: str = "PIQP",
    tol: float = 1e-9,
    outflow_limit: str = "linear",
    tank_slack: bool = True,
    store_weight: float = 0.0,
) -> ReferenceSolution:
    """The MPC (``chance=False``) or CC-MPC problem of one state, stated in CVXPY as the paper
    writes it, solved to ``tol``: the audit the fast path (solver/qp) is tested against.

    ``store_weight`` > 0 adds the one term that is not the paper's, the cost of stored water
    (:attr:`MPCSettings.store_weight`): every m3 in a tank after a step costs ``store_weight``
    times what a m3 sent to the WWTP earns, ``|wwtp_flow| / dt``.

    One long function on purpose: it reads top to bottom like eqs. 43-50 (dynamics, bounds,
    chance constraints, cost), which is what makes it a reference; splitting it would scatter
    the equations the fast path is compared with.
    """
    net = model.network
    dt = model.dt
    tanks = net.tanks
    N, nt, nu = w_mean.shape[0], len(tanks), model.nu
    tix = net.tank_index
    ctrl = [t.name for t in tanks if t.controlled]
    uix = {name: j for j, name in enumerate(ctrl)}
    cells = list(model.delay_cells)
    cix = {c: j for j, c in enumerate(cells)}
    w = net.weights
    Q = truncated_quantile(gamma) if chance else 0.0
    var_w = np.zeros_like(w_mean) if w_std is None else np.asarray(w_std) ** 2
    vx0 = np.zeros(model.nx) if var_x0 is None else np.asarray(var_x0)
    std = covariance_std(model, vx0, var_w) if chance else np.zeros((N, nt))
    std_prev = np.vstack([np.sqrt(vx0[:nt])[None, :], std[:-1]])  # sigma(V[k])

    # Units: volumes as "m3/s for one step" (V = dt * Vs) and every volume constraint divided
    # by dt, like the fast path. Written in m3, the WWTP term's coefficient (beta ~ 4e-4 per m3)
    # falls below the solvers' dual tolerance once the overflow weights (~1e7) are in the
    # problem, and they stop at dry-weather plans 5-25 % off the optimum reporting "optimal".
    Vs = cp.Variable((N + 1, nt))
    V = dt * Vs
    E = cp.Variable((N + 1, max(len(cells), 1)))
    u = cp.Variable((N, nu))
    qw = cp.Variable((N, nt))
    cons = [Vs[0] == x0[:nt] / dt, qw >= 0, u >= 0]
    if cells:
        cons.append(E[0] == x0[nt:])

    def outflow(name: str, k: int):
        t = tanks[tix[name]]
        return u[k, uix[name]] if t.controlled else t.beta * V[k, tix[name]]

    for k in range(N):
        # delay cells (eqs. 37-38): each moves one cell towards its tank; sources enter at
        # the cell of their delay
        for (target, j), ci in cix.items():
            nxt = E[k, cix[(target, j + 1)]] if (target, j + 1) in cix else 0.0
            srcs = [outflow(t.name, k) for t in tanks if t.downstream == target and t.delay == j]
            srcs += [
                w_mean[k, jw]
                for jw, f in enumerate(net.inflows)
                if f.tank == target and f.delay == j
            ]
            cons.append(E[k + 1, ci] == nxt + sum(srcs))
        for i, t in enumerate(tanks):
            inflow = 0.0
            if (t.name, 1) in cix:
                inflow = inflow + E[k, cix[(t.name, 1)]]
            for up in tanks:
                if up.downstream == t.name and up.delay == 0:
                    inflow = inflow + outflow(up.name, k)
            for jw, f in enumerate(net.inflows):
                if f.tank == t.name and f.delay == 0:
                    inflow = inflow + w_mean[k, jw]
            # (2), (15) divided by dt: the volume before the overflow, less the overflow
            pre = Vs[k, i] + inflow - outflow(t.name, k)
            cons.append(Vs[k + 1, i] == pre - qw[k, i])
            cons.append(Vs[k + 1, i] <= t.max_volume / dt)  # (12), (27)
            if t.controlled or not chance:
                cons.append(Vs[k + 1, i] >= 0)  # (4), (17), (25)
    cost = 0
    slack_c = slack_s = None
    if chance:
        cs = cp.Variable((N, nt), nonneg=True)  # c / dt
        ss = cp.Variable((N, nt), nonneg=True)  # s / dt
        slack_c, slack_s = dt * cs, dt * ss  # m3
    for k in range(N):
        for i, t in enumerate(tanks):
            if chance:
                pre = Vs[k + 1, i] + qw[k, i]
                # (11), (26): the gamma-quantile of the pre-overflow volume below Vmax + c
                cons.append(pre <= (t.max_volume - std[k, i] * Q) / dt + cs[k, i])
                if not t.controlled:
                    cons.append(Vs[k + 1, i] >= std[k, i] * Q / dt - ss[k, i])  # (10)
                    cons.append(ss[k, i] <= max(std[k, i] * Q, 0.0) / dt)  # (13)
            if t.controlled:
                j = uix[t.name]
                cons.append(u[k, j] <= t.max_flow)  # (18), (28)
                lines = t.outflow_segments() if outflow_limit == "orifice" else ((0.0, t.beta),)
                if chance:
                    sig = std_prev[k, i]
                    for a, b in lines:  # (29) with the outflow bound f = min_j (a_j + b_j V)
                        cons.append(u[k, j] <= a + b * dt * (Vs[k, i] + ss[k, i]) - b * sig * Q)
                    cons.append(ss[k, i] <= max(sig * Q, 0.0) / dt)  # (30)
                else:
                    for a, b in lines:
                        cons.append(u[k, j] <= a + b * dt * Vs[k, i])  # (19)
        # cost (43)/(47)
        prev = (np.zeros(nu) if u_prev is None else u_prev) if k == 0 else u[k - 1]
        cost += w.roughness * cp.sum_squares(u[k] - prev)
        cost += w.river_creek_flow * cp.sum(qw[k])
        wt = tanks[tix[net.wwtp_tank]]
        cost += w.wwtp_flow * (
            wt.beta * V[k + 1, tix[wt.name]] if not wt.controlled else u[k, uix[wt.name]]
        )
        # the water held after the step, m3 (not the paper's; 0 there)
        cost += store_weight * abs(w.wwtp_flow) / dt * cp.sum(V[k + 1])
        acc = dt * cp.sum(qw[: k + 1], axis=0)  # V^w_k, eq. (45)
        cost += np.array([t.overflow_weight for t in tanks]) @ acc
        if slack_c is not None and slack_s is not None:  # the chance-constrained problem
            # slacks: 10 per m3 of c and of the passive s; for a controlled tank s is a volume
            # here and beta * s the paper's flow slack of (29), weighted 10 per m3/s
            sw = net.slack_weights(tank_slack)
            s_w = np.array([sw[i] * (t.beta if t.controlled else 1.0) for i, t in enumerate(tanks)])
            cost += sw @ slack_c[k] + s_w @ slack_s[k]
    # Same weight scaling as the fast path: divide by the largest overflow weight.
    scale = max(t.overflow_weight for t in tanks)
    prob = cp.Problem(cp.Minimize(cost / scale), cons)
    # Tightest tolerance first; PIQP occasionally stalls at 1e-9 on these problems, then the
    # next looser one is used (the status says whether any reached "optimal").
    for tol_k in (tol, tol * 10, tol * 100):
        opts: dict[str, float | int] = {}
        if solver == "PIQP":
            opts = dict(eps_abs=tol_k, eps_rel=tol_k * 0.1, max_iter=2000)
        elif solver == "CLARABEL":
            opts = dict(tol_gap_abs=tol_k, tol_gap_rel=tol_k, tol_feas=tol_k, max_iter=500)
        prob.solve(solver=solver, **opts)
        if prob.status == "optimal":
            break
    return ReferenceSolution(
        status=str(prob.status),
        objective=float(prob.value) * scale if prob.value is not None else float("nan"),
        u=np.asarray(u.value),
        qw=np.asarray(qw.value),
        volumes=dt * np.asarray(Vs.value)[1:],
        std=std,
    )
