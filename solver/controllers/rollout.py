"""The skip rule's open-outlet rollout (:meth:`MPCController.clear_ahead`), in one matrix product.

Every controlled outlet passes the model's outflow bound ``u = clip(min_s(a_s + b_s v), 0, umax)``
with ``v`` its tank's volume minus the chance margin. While each tank stays on one line ``s``
of its bound (inside ``[0, umax]``), the rollout is linear::

    x[k+1] = M x[k] + c[k],   M = A + Bu diag(b_s) E,   c[k] = Bu (a_s - b_s lower[k]) + Bw w[k]

so the whole horizon is one product with a matrix of stacked powers of M instead of a Python
loop of N steps; the same product checks that every outlet stayed on its line. If some step
leaves the line assumed (a tank runs dry under the chance margin, the outlet reaches ``umax``,
another line binds) before a limit is crossed, the step loop (:meth:`OpenRollout.clear_loop`,
the definition) decides instead. On oct2005 (linear bound) the product decides about 95 % of
the calls; the others end on a tank near its limit, where the loop stops early. A network
whose lifted map would pass :data:`LIFT_MAX_ENTRIES` (bench/scale.py's 96 tanks) rolls out by
the loop alone, which costs it less than the product.

:class:`OpenBound` answers first where it can: an upper bound on every volume (and margin) of
the same rollout, a few products with N * nt rows instead of the lifted map's; where the bound
stays below the limit the rollout's answer is certainly "clear" (in dry weather, almost every
step), elsewhere the rollout decides.

Flow limits (``flow_limits``: the controlled outlets whose path crosses a limited link and the
flow their sum may reach, e.g. 0.9 of a plant's capacity): the rollout is clear only where, at
every step, the open outlets' flows stay within each limit too; the bound checks the same with
each outflow at its bound ``ubar``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from solver.model import LinearModel

#: the largest lifted map (rows x columns) :meth:`OpenRollout.clear` builds; a larger network
#: rolls out step by step. Measured (one product against the loop, per call): Astlingen 73,440
#: entries 0.02 against 0.33 ms, bench/scale.py's K = 24 1.4 million 0.18-0.36 against 0.39-0.47
#: ms, K = 96 22 million 5.5-10.9 against 0.36-0.51 ms and 180 MB a map, 0.4-1.7 s to build
LIFT_MAX_ENTRIES = 2_000_000


@dataclass(frozen=True)
class _Lift:
    """The stacked linear rollout for one choice of bound line per controlled tank, as one map
    ``y = S z + s0`` of ``z = [x0, first (ne), q (N*nw), margin (N*nt)]`` whose rows must lie in
    ``[lo, hi]``: first ``V[k+1] + margin[k] <= limit`` (N*nt rows, step-major), then per step
    the line's flow in ``[0, umax]`` and every other line of the tank at least as high, last
    each flow limit's sum of the lines' flows at most its cap (N*nl rows, step-major)."""

    S: np.ndarray
    S_dry: np.ndarray  # S without the margin's columns (no margin: MPC)
    s0: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    n_volume: int  # rows of the volume block
    n_limit: int  # rows of the flow-limit block (at the end)


class OpenRollout:
    """Whether the open-outlet rollout keeps every tank below ``limit`` over the horizon.

    ``seg_a``, ``seg_b``: the bound lines, (nu, lines), padded with lines that never bind
    (``a = inf``); ``umax`` (nu,); ``ctrl`` the controlled tanks' indices among the tanks;
    ``limit`` (nt,) the volume no tank may pass; ``first`` (nx, ne), optional: inputs of the
    first step alone, ``x[1] += first @ f`` for the ``f`` given to :meth:`clear` (the passive
    outflows' anchor offsets, ``MPCSettings.passive_anchor``); ``flow_limits``: per flow limit
    the controlled outlets (indices in ``ctrl``'s order) whose flows it sums and the most that
    sum may be at any step (:func:`limit_rows`).
    """

    def __init__(
        self,
        model: LinearModel,
        ctrl: list[int],
        seg_a: np.ndarray,
        seg_b: np.ndarray,
        umax: np.ndarray,
        horizon: int,
        limit: np.ndarray,
        first: np.ndarray | None = None,
        flow_limits: Sequence[tuple[Sequence[int], float]] = (),
    ) -> None:
        self.model = model
        self.first = np.zeros((model.nx, 0)) if first is None else np.asarray(first, dtype=float)
        self.ctrl = np.asarray(ctrl, dtype=int)
        self.seg_a, self.seg_b, self.umax = seg_a, seg_b, np.asarray(umax, dtype=float)
        self.horizon = horizon
        self.limit = np.asarray(limit, dtype=float)
        self.L, self.cap = limit_rows(flow_limits, len(self.ctrl))
        self._one_line = seg_a.shape[1] == 1
        m, n = model, horizon
        rows = n * (m.nt + len(self.ctrl) * seg_a.shape[1] + self.cap.size)
        cols = m.nx + self.first.shape[1] + n * (m.nw + m.nt)
        self.lifted = rows * cols <= LIFT_MAX_ENTRIES  # False: clear() is the step loop
        self._lifts: dict[tuple[int, ...], _Lift] = {}

    def clear(
        self,
        x0: np.ndarray,
        q: np.ndarray,
        margin: np.ndarray | None = None,
        first: np.ndarray | None = None,
    ) -> bool:
        """The rollout's answer: True when no tank's ``V[k+1] + margin[k]`` exceeds the limit.

        ``q`` (N, nw) is the inflow rolled forward (its gamma-quantile for CC-MPC), ``margin``
        (N, nt) the margin on each volume (None: 0); each controlled volume less the previous
        step's margin (the chance tightening, 0 at the first step) sets its outlet's bound.
        ``first`` (ne,): the first step's inputs of ``self.first`` (None: 0)."""
        ne = self.first.shape[1]
        f = np.zeros(ne) if first is None else np.asarray(first, dtype=float)
        if not self.lifted:
            return self.clear_loop(x0, q, margin, f)
        if self._one_line:
            key: tuple[int, ...] = (0,) * len(self.ctrl)
        else:  # the line that binds now (the first step has no margin)
            lines0 = self.seg_a + self.seg_b * x0[self.ctrl][:, None]
            key = tuple(int(s) for s in lines0.argmin(axis=1))
        lift = self._lifts.get(key)
        if lift is None:
            lift = self._lifts[key] = self._lift(key)
        if margin is None:
            y = lift.S_dry @ np.concatenate([x0, f, q.reshape(-1)]) + lift.s0
        else:
            y = lift.S @ np.concatenate([x0, f, q.reshape(-1), margin.reshape(-1)]) + lift.s0
        ok = (y >= lift.lo) & (y <= lift.hi)
        if ok.all():
            return True
        n, nv, end = self.horizon, lift.n_volume, y.size - lift.n_limit
        over = ~ok[:nv].reshape(n, -1).all(axis=1)
        if lift.n_limit:  # a limit's sum at step k: flows on their lines up to k
            over |= ~ok[end:].reshape(n, -1).all(axis=1)
        held = ok[nv:end].reshape(n, -1).all(axis=1)
        k_held = n if held.all() else int(np.argmin(held))  # the first step off the line
        k_over = n if not over.any() else int(np.argmax(over))  # the first step over a limit
        if k_over < k_held:
            return False  # exact: every step up to k_over followed the line
        return self.clear_loop(x0, q, margin, f)

    def clear_loop(
        self,
        x0: np.ndarray,
        q: np.ndarray,
        margin: np.ndarray | None = None,
        first: np.ndarray | None = None,
    ) -> bool:
        """The same answer, step by step (the definition; the fallback of :meth:`clear`)."""
        m = self.model
        nt, ctrl = m.nt, self.ctrl
        if margin is None:
            margin = np.zeros((self.horizon, nt))
        A, Bu = m.A, m.Bu
        inflow = q @ m.Bw.T  # (N, nx): what the inflows add at each step
        if first is not None:
            inflow = inflow.copy()
            inflow[0] += self.first @ first
        lower = np.vstack([np.zeros((1, nt)), margin[:-1]])[:, ctrl]
        seg_a, seg_b, umax, limit = self.seg_a, self.seg_b, self.umax, self.limit
        x = x0
        for k in range(self.horizon):
            v = x[ctrl] - lower[k]
            u = np.maximum(np.minimum(umax, (seg_a + seg_b * v[:, None]).min(axis=1)), 0.0)
            if self.cap.size and (self.L @ u > self.cap).any():
                return False
            x = A @ x + Bu @ u + inflow[k]
            if (x[:nt] + margin[k] > limit).any():
                return False
        return True

    def _lift(self, key: tuple[int, ...]) -> _Lift:
        m, n = self.model, self.horizon
        nt, nx, nw, nu = m.nt, m.nx, m.nw, len(key)
        rows = np.arange(nu)
        a = self.seg_a[rows, list(key)].astype(float)
        b = self.seg_b[rows, list(key)].astype(float)
        select = np.zeros((nu, nx))
        select[rows, self.ctrl] = 1.0
        M = m.A + m.Bu @ (b[:, None] * select)
        powers = [np.eye(nx)]
        for _ in range(n):
            powers.append(M @ powers[-1])
        ne = self.first.shape[1]
        b0 = nx + ne  # the columns of x0 and of the first step's inputs
        nz = b0 + n * nw + n * nt
        # the full states x[1..N] = X z + x_const; z = [x0, q, margin]
        X = np.zeros((n * nx, nz))
        x_const = np.zeros(n * nx)
        bub = m.Bu * b[None, :]  # Bu diag(b)
        for k in range(n):
            blk = slice(k * nx, (k + 1) * nx)
            X[blk, :nx] = powers[k + 1]
            X[blk, nx:b0] = powers[k] @ self.first  # entered at the first step
            for j in range(k + 1):  # c[j] = Bw q[j] + Bu a - Bu diag(b) lower[j]
                P = powers[k - j]
                X[blk, b0 + j * nw : b0 + (j + 1) * nw] = P @ m.Bw
                x_const[blk] += P @ (m.Bu @ a)
                if j > 0:  # lower[j] = margin[j-1][ctrl]
                    cols = b0 + n * nw + (j - 1) * nt + self.ctrl
                    X[blk, cols] -= P @ bub
        # volumes: V[k+1] + margin[k] <= limit
        tank_rows = (np.arange(n)[:, None] * nx + np.arange(nt)[None, :]).reshape(-1)
        S_v = X[tank_rows].copy()
        S_v[:, b0 + n * nw :] += np.eye(n * nt)
        s_v = x_const[tank_rows]
        # per step k: v = x[k][ctrl] - lower[k]; the line's flow a + b v in [0, umax], every
        # other real line of the tank at least as high: (a_s - a) + (b_s - b) v >= 0
        S_h, s_h, lo_h, hi_h = [], [], [], []
        S_l, s_l = [], []  # per step, each flow limit's sum of the lines' flows
        for k in range(n):
            if k == 0:
                V = np.zeros((nu, nz))
                V[rows, self.ctrl] = 1.0
                v0 = np.zeros(nu)
            else:
                V = X[(k - 1) * nx + self.ctrl].copy()
                V[rows, b0 + n * nw + (k - 1) * nt + self.ctrl] -= 1.0
                v0 = x_const[(k - 1) * nx + self.ctrl]
            S_h.append(b[:, None] * V)
            s_h.append(a + b * v0)
            lo_h.append(np.zeros(nu))
            hi_h.append(self.umax)
            if self.cap.size:
                S_l.append(self.L @ (b[:, None] * V))
                s_l.append(self.L @ (a + b * v0))
            for jj in range(nu):
                for s_, (a_s, b_s) in enumerate(zip(self.seg_a[jj], self.seg_b[jj], strict=True)):
                    if s_ == key[jj] or not np.isfinite(a_s):
                        continue
                    S_h.append((b_s - b[jj]) * V[jj][None, :])
                    s_h.append(np.array([a_s - a[jj] + (b_s - b[jj]) * v0[jj]]))
                    lo_h.append(np.zeros(1))
                    hi_h.append(np.full(1, np.inf))
        nl = self.cap.size
        S = np.vstack([S_v, *S_h, *S_l])
        return _Lift(
            S=S,
            S_dry=np.ascontiguousarray(S[:, : b0 + n * nw]),
            s0=np.concatenate([s_v, *s_h, *s_l]),
            lo=np.concatenate([np.full(n * nt, -np.inf), *lo_h, np.full(n * nl, -np.inf)]),
            hi=np.concatenate([np.tile(self.limit, n), *hi_h, np.tile(self.cap, n)]),
            n_volume=n * nt,
            n_limit=n * nl,
        )


@dataclass(frozen=True)
class _BoundLimits:
    """The flow limits of :class:`OpenBound`: ``L u <= room`` with each outflow at its bound,
    ``ubar = u0 + u_of_z z+`` from ``top`` on, its line at the first step's volume before."""

    L: np.ndarray
    room: np.ndarray
    u_of_z: np.ndarray  # the first nx + 2 ne + nw columns of z+
    u0: np.ndarray
    line_a: np.ndarray
    line_b: np.ndarray
    ctrl: np.ndarray
    umax: np.ndarray

    def within(self, x0: np.ndarray, zp: np.ndarray) -> bool:
        ubar = self.u0 + self.u_of_z @ zp[: self.u_of_z.shape[1]]
        first_step = self.line_a + self.line_b * np.maximum(x0[self.ctrl], 0.0)
        flows = np.minimum(self.umax, np.maximum(ubar, first_step))
        return bool((self.L @ flows <= self.room).all())


class OpenBound:
    """A sufficient test for :meth:`OpenRollout.clear`: True only where the rollout is clear.

    The rollout's outflows are clipped, ``0 <= u[k] <= umax``. Take each controlled outflow as
    0 in its own tank and as a bound ``ubar >= u[k]`` where it arrives, and the inflows at
    their largest of the window, ``qbar >= q[k]``: with ``A >= 0`` and ``Bw >= 0`` the step
    is monotone, so by induction over k ::

        xbar[k] = A^k x0 + A^(k-1) (P f+ + N f-) + sum_(l<k) A^l (Bw qbar + max(Bu, 0) ubar)

    bounds the rollout's state at every step (``first = P - N``, ``f = f+ - f-``, all four
    nonnegative). A controlled tank's ``ubar`` is one of its bound lines, ``a + b top`` with
    ``a, b >= 0``, at ``top``, the largest of its ``xbar`` over the window bounded column by
    column (every coefficient is nonnegative): the line rises with the volume, and the chance
    margin only lowers the volume it sees. ``top`` depends on the ``ubar`` upstream alone (the
    tanks form a tree), so ``ubar`` and with it ``xbar`` are one linear map of
    ``z+ = max([x0, f, -f, qbar], 0)``, precomputed. The margin is bounded likewise, the
    variances of the inflows at their largest of the window (the variance map is nonnegative).
    One product a step: :meth:`clear` is True where every bound volume plus bound margin stays
    below the limit by a relative ``1e-9`` (far above the rounding of either computation), so
    the rollout answers "clear" there too; ``False`` says nothing (the rollout decides).

    With ``flow_limits``, each outflow is at most ``min(umax, max(ubar, a + b x0))`` at every
    step (the line at the first step's volume, then at ``top``), and :meth:`clear` is True only
    where each limit's sum of those stays below its cap by the same ``1e-9``.

    ``usable`` is False (and :meth:`clear` always False) for a model the argument does not
    cover: a negative entry in ``A`` or ``Bw``, a controlled tank without a rising line of
    nonnegative intercept, outflows that reach back upstream, a negative quantile.
    """

    #: the relative room below the limit the bound must leave (rounding of either computation)
    TOL = 1e-9

    def __init__(
        self,
        model: LinearModel,
        ctrl: list[int],
        seg_a: np.ndarray,
        seg_b: np.ndarray,
        umax: np.ndarray,
        horizon: int,
        limit: np.ndarray,
        first: np.ndarray | None = None,
        var_map: np.ndarray | None = None,
        q: float = 0.0,
        flow_limits: Sequence[tuple[Sequence[int], float]] = (),
    ) -> None:
        m, n = model, horizon
        nt, nx, nw = m.nt, m.nx, m.nw
        first = np.zeros((nx, 0)) if first is None else np.asarray(first, dtype=float)
        ne = first.shape[1]
        ctrl_idx = np.asarray(ctrl, dtype=int)
        nu = len(ctrl_idx)
        self.horizon, self.nt, self.ne = n, nt, ne
        self.chance = var_map is not None
        limit = np.asarray(limit, dtype=float)
        self.room = np.tile(limit - self.TOL * np.maximum(np.abs(limit), 1.0), n)
        # one line per controlled tank, a + b v with a, b >= 0: the lowest at a tenth of the
        # limit (dry weather's volumes, where the bound is meant to decide)
        seg_a, seg_b = np.asarray(seg_a, dtype=float), np.asarray(seg_b, dtype=float)
        line_a, line_b = np.zeros(nu), np.zeros(nu)
        lines_ok = True
        for jj in range(nu):
            ok = np.isfinite(seg_a[jj]) & (seg_a[jj] >= 0) & (seg_b[jj] >= 0)
            if not ok.any():
                lines_ok = False
                continue
            low = np.where(ok, seg_a[jj] + seg_b[jj] * 0.1 * limit[ctrl_idx[jj]], np.inf)
            s = int(np.argmin(low))
            line_a[jj], line_b[jj] = seg_a[jj, s], seg_b[jj, s]
        self.usable = bool(
            nu > 0 and lines_ok and (m.A >= 0).all() and (m.Bw >= 0).all() and q >= 0
        )
        # the tank rows of xbar[1..N] per column of z = [x0, f+, f-, qbar] and of ubar
        f_pos, f_neg = np.maximum(first, 0.0), np.maximum(-first, 0.0)
        bu_in = np.maximum(m.Bu, 0.0)
        power, total = np.eye(nx), np.zeros((nx, nx))
        rows_z, rows_u = [], []
        for _ in range(n):
            entered = power  # A^(k-1): the first step's inputs, k = 1..N
            total = total + power
            power = m.A @ power
            rows_z.append(np.hstack([power, entered @ f_pos, entered @ f_neg, total @ m.Bw])[:nt])
            rows_u.append((total @ bu_in)[:nt])
        xz, xu = np.vstack(rows_z), np.vstack(rows_u)  # (N nt, nz), (N nt, nu)
        # top = max over the window, column by column, of the controlled tanks' rows
        top_z = xz.reshape(n, nt, -1)[:, ctrl_idx].max(axis=0)
        top_u = xu.reshape(n, nt, nu)[:, ctrl_idx].max(axis=0)
        # ubar = a + b (top_z z + top_u ubar): a tree, so I - diag(b) top_u inverts exactly
        feed = line_b[:, None] * top_u
        if nu and np.any(np.linalg.matrix_power((feed != 0).astype(float), nu)):
            self.usable = False  # outflows reach back upstream: not a tree
        solve = np.linalg.inv(np.eye(nu) - feed) if nu else np.zeros((0, 0))
        solve = np.maximum(solve, 0.0)  # exact zeros and positives (a Neumann series)
        u_of_z = solve @ (line_b[:, None] * top_z)  # ubar = u0 + u_of_z z+
        u0 = solve @ line_a
        # the flow limits: each outflow's bound, from z+ (its first nx + 2 ne + nw columns)
        L, cap = limit_rows(flow_limits, nu)
        room = cap - self.TOL * np.maximum(np.abs(cap), 1.0)
        self._limits = (
            _BoundLimits(
                L,
                room,
                np.ascontiguousarray(u_of_z),
                u0,
                line_a,
                line_b,
                ctrl_idx,
                np.asarray(umax, dtype=float),
            )  # fmt: skip
            if cap.size
            else None
        )
        fixed = xz + xu @ u_of_z
        self._offset = xu @ u0  # zero for lines through the origin
        self._any_offset = bool(np.any(self._offset))
        if self.chance:
            vm = np.asarray(var_map, dtype=float)
            vx, vw = vm[:, :nx], vm[:, nx:].reshape(n * nt, n, nw).sum(axis=1)
            self.usable = self.usable and bool((vm >= 0).all())
            # margin**2 = q**2 var: the quantile folded into the rows
            fixed = np.block(
                [
                    [fixed, np.zeros((n * nt, nx + nw))],
                    [np.zeros((n * nt, fixed.shape[1])), q * q * vx, q * q * vw],
                ]
            )
        self._map = np.ascontiguousarray(fixed)
        self._split = n * nt

    def clear(
        self,
        x0: np.ndarray,
        q: np.ndarray,
        first: np.ndarray | None = None,
        var_x0: np.ndarray | None = None,
        var_w: np.ndarray | None = None,
    ) -> bool:
        """True where the rollout of :meth:`OpenRollout.clear` with these ``x0``, ``q`` (N, nw)
        and ``first`` is certainly clear; for CC-MPC ``var_x0`` (nx,) and ``var_w`` (N, nw),
        the variances its margin is the ``q``-multiple of the square root of (``var_map``)."""
        if not self.usable:
            return False
        f = np.zeros(self.ne) if first is None else first
        if self.chance:
            if var_x0 is None or var_w is None:
                raise ValueError("OpenBound.clear: the chance margin needs var_x0 and var_w")
            z = np.concatenate([x0, f, -f, q.max(axis=0), var_x0, var_w.max(axis=0)])
        else:
            z = np.concatenate([x0, f, -f, q.max(axis=0)])
        zp = np.maximum(z, 0.0)
        if self._limits is not None and not self._limits.within(x0, zp):
            return False
        y = self._map @ zp
        split = self._split
        xbar = y[:split]
        if self._any_offset:
            xbar = xbar + self._offset
        if self.chance:
            return bool((xbar + np.sqrt(y[split:]) <= self.room).all())
        return bool((xbar <= self.room).all())


def limit_rows(
    flow_limits: Sequence[tuple[Sequence[int], float]], nu: int
) -> tuple[np.ndarray, np.ndarray]:
    """The flow limits as ``L u <= cap``: ``L`` (nl, nu) with a 1 for each outlet a limit sums,
    ``cap`` (nl,) the most each sum may be."""
    L = np.zeros((len(flow_limits), nu))
    cap = np.zeros(len(flow_limits))
    for i, (outlets, most) in enumerate(flow_limits):
        L[i, list(outlets)] = 1.0
        cap[i] = float(most)
    return L, cap
