"""A plain CVXPY formulation of the same MPC / CC-MPC problem, written tank by tank from the
paper's equations and the network description (not from the fast path's matrices).

It is the reference the fast path (:mod:`solver.mpc`) is tested and benchmarked against: slow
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

from solver.chance import truncated_quantile
from solver.model import LinearModel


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
    tol: float = 1e-11,
) -> ReferenceSolution:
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

    # Units: volumes as "m3/s for one step" (V = dt * Vs), like the fast path. With volumes in
    # m3 the WWTP term's coefficient (beta ~ 4e-4 per m3) falls below the solver's dual
    # tolerance once the overflow weights (~1e7) are in the problem, and Clarabel stops at a
    # plan 25 % off the optimum in dry weather while reporting "optimal".
    Vs = cp.Variable((N + 1, nt))
    V = dt * Vs
    E = cp.Variable((N + 1, max(len(cells), 1)))
    u = cp.Variable((N, nu))
    qw = cp.Variable((N, nt))
    cons = [V[0] == x0[:nt], qw >= 0, u >= 0]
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
            pre = V[k, i] + dt * (inflow - outflow(t.name, k))  # volume before the overflow
            cons.append(V[k + 1, i] == pre - dt * qw[k, i])
            cons.append(V[k + 1, i] <= t.max_volume)  # (12), (27)
            if not t.controlled and not chance:
                cons.append(V[k + 1, i] >= 0)  # (4)
            if t.controlled:
                cons.append(V[k + 1, i] >= 0)  # (17), (25)
    cost = 0
    slack_c = slack_s = None
    if chance:
        slack_c = dt * cp.Variable((N, nt), nonneg=True)  # m3
        slack_s = cp.Variable((N, nt), nonneg=True)
        dt_s = np.array([1.0 if t.controlled else dt for t in tanks])  # passive s is a volume
        slack_s = cp.multiply(np.tile(dt_s, (N, 1)), slack_s)
    for k in range(N):
        for i, t in enumerate(tanks):
            if chance:
                pre = V[k + 1, i] + dt * qw[k, i]
                # (11), (26): the gamma-quantile of the pre-overflow volume below Vmax + c
                cons.append(pre <= t.max_volume - std[k, i] * Q + slack_c[k, i])
                if not t.controlled:
                    cons.append(V[k + 1, i] >= std[k, i] * Q - slack_s[k, i])  # (10)
                    cons.append(slack_s[k, i] <= max(std[k, i] * Q, 0.0))  # (13)
            if t.controlled:
                j = uix[t.name]
                cons.append(u[k, j] <= t.max_flow)  # (18), (28)
                if chance:
                    sig = std_prev[k, i]
                    cons.append(
                        u[k, j] <= t.beta * V[k, i] - t.beta * sig * Q + slack_s[k, i]
                    )  # (29)
                    cons.append(slack_s[k, i] <= max(t.beta * sig * Q, 0.0))  # (30)
                else:
                    cons.append(u[k, j] <= t.beta * V[k, i])  # (19)
        # cost (43)/(47)
        prev = (np.zeros(nu) if u_prev is None else u_prev) if k == 0 else u[k - 1]
        cost += w.roughness * cp.sum_squares(u[k] - prev)
        cost += w.river_creek_flow * cp.sum(qw[k])
        wt = tanks[tix[net.wwtp_tank]]
        cost += w.wwtp_flow * (
            wt.beta * V[k + 1, tix[wt.name]] if not wt.controlled else u[k, uix[wt.name]]
        )
        acc = dt * cp.sum(qw[: k + 1], axis=0)  # V^w_k, eq. (45)
        cost += np.array([t.overflow_weight for t in tanks]) @ acc
        if chance:
            # slacks: c and the passive-tank s are volumes (m3), the control-limit s a flow
            # (m3/s); the paper weighs each unit by 10
            cost += w.slack * (cp.sum(slack_c[k]) + cp.sum(slack_s[k]))
    # Same weight scaling as the fast path: divide by the largest overflow weight.
    scale = max(t.overflow_weight for t in tanks)
    prob = cp.Problem(cp.Minimize(cost / scale), cons)
    opts: dict = {}
    if solver == "PIQP":
        opts = dict(eps_abs=tol, eps_rel=tol * 0.1, max_iter=500)
    elif solver == "CLARABEL":
        opts = dict(tol_gap_abs=tol, tol_gap_rel=tol, tol_feas=tol, max_iter=500)
    prob.solve(solver=solver, **opts)
    return ReferenceSolution(
        status=str(prob.status),
        objective=float(prob.value) * scale if prob.value is not None else float("nan"),
        u=np.asarray(u.value),
        qw=np.asarray(qw.value),
        volumes=dt * np.asarray(Vs.value)[1:],
        std=std,
    )
