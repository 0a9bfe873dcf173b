"""The internal model of the paper (section 2): linear reservoirs and delay cascades.

State ``x = [V_1..V_n (tank volumes, m3), eta (delay cells, m3/s)]``; per step k::

    x[k+1] = A x[k] + Bu u[k] + Bo qw[k] + Bw w[k]

with ``u`` the control flows of the controlled tanks (m3/s), ``qw`` the overflow of every tank
(m3/s) and ``w`` the disturbances (m3/s). A passive tank drains ``beta V`` (eqs. 2-3), a
controlled one ``u`` (eqs. 15-16). A delay of d steps is a cascade of d one-step cells
(eqs. 37-38); sources that reach the same tank share its cascade, entering at the cell of their
delay, which is how Table 1 of the paper builds eta_1:5, eta_1:10, eta_1:15 and eta_3:*.

Table 1 lists T2's outflow twice (in eta_1:5 and eta_1:10). Following the SWMM topology
(V3 -> J14 -> C3 -> J3 -> C11 -> J15 -> T1) the second entry is T3's outflow; the delays used are
those of ``solver/network/shipped/astlingen.toml``, the downstream tanks are read from the .inp.

Expectation and variance are propagated through the *stacked* predictions
``X = Sx x0 + Su U + So Qw + Sw W``. With independent initial states and inflows (in space and
time) and deterministic controls and overflows, ``Var X = (Sx o Sx) var(x0) + (Sw o Sw) var(W)``
exactly (paper eq. 50, o = elementwise product). The step recursion (8), (23), (41) gives the same
for every tank whose inflow is independent of its own past, and drops a covariance for T1 (its
inflow from T5 is correlated with its volume); the stacked form is the exact one.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from solver.network import Network


@dataclass(frozen=True)
class LinearModel:
    network: Network
    dt: float
    A: np.ndarray  # (nx, nx)
    Bu: np.ndarray  # (nx, nu)
    Bo: np.ndarray  # (nx, nt)
    Bw: np.ndarray  # (nx, nw)
    wwtp_x: np.ndarray  # (nx,) WWTP flow = wwtp_x @ x + wwtp_u @ u (all tanks draining to it)
    wwtp_u: np.ndarray  # (nu,)
    outflow_x: np.ndarray  # (nt, nx) outflow of each tank: outflow_x @ x + outflow_u @ u
    outflow_u: np.ndarray  # (nt, nu)
    delay_cells: tuple[tuple[str, int], ...]  # (target tank, steps remaining) per cell
    # the state change of one m3/s leaving each passive tank for one step (its own row -dt, its
    # outflow's row +dt or +1); zero columns for the controlled tanks (theirs is Bu's)
    passive_out: np.ndarray  # (nx, nt)

    @property
    def nt(self) -> int:
        return len(self.network.tanks)

    @property
    def nx(self) -> int:
        return self.A.shape[0]

    @property
    def nu(self) -> int:
        return self.Bu.shape[1]

    @property
    def nw(self) -> int:
        return self.Bw.shape[1]

    def step(self, x: np.ndarray, u: np.ndarray, qw: np.ndarray, w: np.ndarray) -> np.ndarray:
        return self.A @ x + self.Bu @ u + self.Bo @ qw + self.Bw @ w

    def passive_offset(self, volumes: np.ndarray) -> np.ndarray:
        """Per tank, the fully open orifice's flow at ``volumes`` (at most the volume over one
        step) minus the model's ``beta V`` (m3/s; 0 for the controlled tanks): what the passive
        outflow line misses at the present state (``MPCSettings.passive_anchor``). A volume
        measured below zero passes nothing: the offset cancels the line's negative flow."""
        out = np.zeros(self.nt)
        for i, t in enumerate(self.network.tanks):
            if not t.controlled:
                v = float(volumes[i])
                held = max(v, 0.0)
                flow = min(t.orifice.flow(1.0, t.depth(held)), held / self.dt)
                out[i] = flow - t.beta * v
        return out

    def step_variance(self, var_x: np.ndarray, var_w: np.ndarray) -> np.ndarray:
        """The paper's step recursion of variances (eqs. 8, 23, 41), covariances dropped."""
        return (self.A**2) @ var_x + (self.Bw**2) @ var_w


def build_model(network: Network, identified: bool = True) -> LinearModel:
    """The internal model of ``network``; ``identified=False`` ignores the description's
    ``model_beta`` (the passive tanks drain by the orifice's line, as in the paper)."""
    if not identified:
        network = network.with_orifice_betas()
    dt = network.dt
    tanks = network.tanks
    nt = len(tanks)
    t_idx = network.tank_index
    ctrl = [t.name for t in tanks if t.controlled]
    u_idx = {name: j for j, name in enumerate(ctrl)}

    # Delay cascades: per target tank, cells 1..L where L is the longest delay into it.
    length: dict[str, int] = {}
    for t in tanks:
        if t.downstream != "WWTP" and t.delay > 0:
            length[t.downstream] = max(length.get(t.downstream, 0), t.delay)
    for w in network.inflows:
        if w.delay > 0:
            length[w.tank] = max(length.get(w.tank, 0), w.delay)
    cells: list[tuple[str, int]] = []
    for t in tanks:  # network order, then steps remaining from 1 (next to the tank) upwards
        cells += [(t.name, j) for j in range(1, length.get(t.name, 0) + 1)]
    c_idx = {c: nt + i for i, c in enumerate(cells)}
    nx, nu, nw = nt + len(cells), len(ctrl), len(network.inflows)

    A = np.zeros((nx, nx))
    Bu = np.zeros((nx, nu))
    Bo = np.zeros((nx, nt))
    Bw = np.zeros((nx, nw))

    # Tank mass balances (eqs. 2, 15), volumes in m3, flows in m3/s.
    for i, t in enumerate(tanks):
        A[i, i] = 1.0 - (0.0 if t.controlled else dt * t.beta)
        Bo[i, i] = -dt
        if t.controlled:
            Bu[i, u_idx[t.name]] = -dt
        if (t.name, 1) in c_idx:  # the last delay cell empties into the tank
            A[i, c_idx[(t.name, 1)]] += dt
    # Delay cells move one cell per step towards their tank (eqs. 37-38).
    for (target, j), row in c_idx.items():
        if (target, j + 1) in c_idx:
            A[row, c_idx[(target, j + 1)]] = 1.0

    def route(target: str, delay: int) -> int:
        """State row receiving a flow bound for ``target`` after ``delay`` steps."""
        if delay == 0:
            return t_idx[target]
        return c_idx[(target, delay)]

    outflow_x = np.zeros((nt, nx))
    outflow_u = np.zeros((nt, nu))
    passive_out = np.zeros((nx, nt))
    for i, t in enumerate(tanks):
        if t.controlled:
            outflow_u[i, u_idx[t.name]] = 1.0
        else:
            outflow_x[i, i] = t.beta
            passive_out[i, i] = -dt
        if t.downstream == "WWTP":
            continue
        row = route(t.downstream, t.delay)
        scale = dt if t.delay == 0 else 1.0  # into a tank: volume; into a cell: flow
        A[row] += scale * outflow_x[i]
        Bu[row] += scale * outflow_u[i]
        if not t.controlled:
            passive_out[row, i] += scale
    for j, w in enumerate(network.inflows):
        row = route(w.tank, w.delay)
        Bw[row, j] += dt if w.delay == 0 else 1.0

    # the WWTP flow: the outflows of the tanks draining to it (Astlingen: T1's alone)
    wt = [t_idx[name] for name in network.wwtp_tanks]
    wwtp_x, wwtp_u = outflow_x[wt[0]].copy(), outflow_u[wt[0]].copy()
    for i in wt[1:]:
        wwtp_x += outflow_x[i]
        wwtp_u += outflow_u[i]
    return LinearModel(
        network=network,
        dt=dt,
        A=A,
        Bu=Bu,
        Bo=Bo,
        Bw=Bw,
        wwtp_x=wwtp_x,
        wwtp_u=wwtp_u,
        outflow_x=outflow_x,
        outflow_u=outflow_u,
        delay_cells=tuple(cells),
        passive_out=passive_out,
    )


@dataclass(frozen=True)
class Prediction:
    """Stacked predictions x[1..N] = Sx x0 + Su U + So Qw + Sw W (U, Qw, W stacked by step)."""

    Sx: np.ndarray  # (N*nx, nx)
    Su: np.ndarray  # (N*nx, N*nu)
    So: np.ndarray  # (N*nx, N*nt)
    Sw: np.ndarray  # (N*nx, N*nw)
    Sx2: np.ndarray  # Sx o Sx
    Sw2: sp.csr_matrix  # Sw o Sw (sparse: block lower triangular)


def stacked(model: LinearModel, horizon: int) -> Prediction:
    n, nx = horizon, model.nx
    powers = [np.eye(nx)]
    for _ in range(n):
        powers.append(model.A @ powers[-1])

    def block(B: np.ndarray) -> np.ndarray:
        m = B.shape[1]
        S = np.zeros((n * nx, n * m))
        for k in range(n):  # row block: x[k+1]
            for i in range(k + 1):  # input at step i reaches x[k+1] through A^(k-i)
                S[k * nx : (k + 1) * nx, i * m : (i + 1) * m] = powers[k - i] @ B
        return S

    Sx = np.vstack(powers[1:])
    Sw = block(model.Bw)
    return Prediction(
        Sx=Sx,
        Su=block(model.Bu),
        So=block(model.Bo),
        Sw=Sw,
        Sx2=Sx**2,
        Sw2=sp.csr_matrix(Sw**2),
    )


def tank_variance_maps(
    model: LinearModel, horizon: int, steps: Sequence[int] | None = None
) -> tuple[np.ndarray, sp.csr_matrix]:
    """``Sx o Sx`` and ``Sw o Sw`` of :func:`stacked` on the tank rows of ``x[k+1]`` for each
    ``k`` of ``steps`` (default: every step of the horizon, in order), without the dense
    stacked matrices: the same values (the same powers of A, the same products), in memory
    of the rows asked for and the nonzeros of ``Sw o Sw``. ``stacked`` holds four dense
    ``(horizon nx) x (horizon n)`` blocks, which a network of 96 tanks and a 96-step window
    takes gigabytes for (bench/scale.py)."""
    nt, nw = model.nt, model.nw
    ks = list(range(horizon)) if steps is None else [int(k) for k in steps]
    if any(k < 0 or k >= horizon for k in ks):
        raise ValueError(f"steps must lie in [0, {horizon}), got {ks}")
    top = max(ks, default=-1) + 1
    powers = [np.eye(model.nx)]
    for _ in range(top):
        powers.append(model.A @ powers[-1])
    reach = [(powers[j] @ model.Bw)[:nt] ** 2 for j in range(top)]  # (A^j Bw)^2, tank rows
    sx2 = np.vstack([powers[k + 1][:nt] ** 2 for k in ks]) if ks else np.zeros((0, model.nx))
    rows: list[np.ndarray] = []
    cols: list[np.ndarray] = []
    vals: list[np.ndarray] = []
    for r, k in enumerate(ks):  # row block r: x[k+1]; the input at step i through A^(k-i)
        for i in range(k + 1):
            blk = reach[k - i]
            a, b = np.nonzero(blk)
            rows.append(a + r * nt)
            cols.append(b + i * nw)
            vals.append(blk[a, b])
    shape = (len(ks) * nt, horizon * nw)
    if not vals:
        return sx2, sp.csr_matrix(shape)
    sw2 = sp.csr_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=shape
    )
    return sx2, sw2


def predict_std(pred: Prediction, var_x0: np.ndarray, var_w: np.ndarray) -> np.ndarray:
    """Standard deviation of x[1..N] (stacked) from the variances of x0 and of W (stacked)."""
    var = pred.Sx2 @ var_x0 + pred.Sw2 @ var_w
    return np.sqrt(np.maximum(var, 0.0))
