"""MPC / CC-MPC behind the common controller interface (the QP is :mod:`solver.qp`)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace
from typing import TYPE_CHECKING, Any

import numpy as np

from solver.controllers.base import Action, Prediction, SolverInfo
from solver.controllers.rollout import OpenBound, OpenRollout
from solver.model import build_model, tank_variance_maps
from solver.network import Network
from solver.qp import MPCProblem, MPCSettings, Plan

if TYPE_CHECKING:
    from solver.forecast import ForecastWindow


class MPCController:
    """MPC / CC-MPC behind the common controller interface.

    The measured state is the tank volumes. The delay cells (water on its way between tanks)
    are not measured; the controller carries them forward with its own model, from the
    volumes it measured, the flows it commanded and the forecast it was given a step earlier.

    ``settings`` configure it (default :class:`MPCSettings()`); keyword ``overrides`` change
    single fields of them (``MPCController(net, horizon=12)``). ``u_prev``, the flows applied
    at the previous step (m3/s, one per controlled tank), enters the roughness cost of the next
    solve; :meth:`reset` sets it (zero by default) and every step updates it.
    """

    def __init__(
        self, network: Network, settings: MPCSettings | None = None, **overrides: Any
    ) -> None:
        s = MPCSettings() if settings is None else settings
        s = replace(s, **overrides) if overrides else s
        self.settings = s
        self.network = network
        self.skip_fill = s.skip_fill  # 0 disables skipping
        self.deadline = s.deadline
        self.name = s.controller
        # the forecast rows a step reads (what closed_loop hands it): the N fine steps and those
        # of a coarse tail (MPCSettings.tail_steps); ``steps`` is N, the fine steps alone
        self.horizon = s.window
        self.steps = s.horizon
        self.model = build_model(network, identified=s.model == "identified")
        self.problem = MPCProblem(self.model, s)
        self.ctrl = [network.tank_index[t.name] for t in network.controlled]
        self._seg_a, self._seg_b = self._segment_arrays()
        self._segments = self.problem.segments
        self._umax = [float(u) for u in self.problem.umax]
        self._cell_rows = self._cell_matrices()
        self._var_map = self._margin_map() if s.chance else np.zeros((0, 0))
        # the open-outlet rollout and the cheap test before it (where the test says clear, so
        # does the rollout), on the same network, window and limits
        open_args = (
            self.model,
            self.ctrl,
            self._seg_a,
            self._seg_b,
            self.problem.umax,
            self.steps,
            self.skip_fill * self.problem.vmax * self.model.dt,
        )
        # the passive outflows' anchor offsets enter the first step, as in the QP
        first = self.model.passive_out if s.passive_anchor else None
        # the description's flow limits: open, the outlets crossing one may send at most
        # skip_fill of its max_flow at every step (the fill rule's room, above the 5 % the
        # model's outflow bound may lie below the orifice's curve)
        limits = [(tanks, self.skip_fill * most) for tanks, most in self.problem.flow_limits]
        self._open_limits = limits  # what _open_within_limits checks now, by the orifices
        self._rollout = OpenRollout(*open_args, first=first, flow_limits=limits)
        self._bound: OpenBound | None = OpenBound(
            *open_args,
            first=first,
            var_map=self._var_map if s.chance else None,
            q=self.problem.Q if s.chance else 0.0,
            flow_limits=limits,
        )
        # the network's safe rule (solver.network.safe_rule): what a step without a usable
        # solve applies
        self.fallback = dict(network.safe_rule.settings)
        self.reset()

    def reset(self, u_prev: np.ndarray | None = None) -> None:
        """Forget the past: no water in the delay cells, ``u_prev`` (default 0) applied last."""
        m = self.model
        self._cells = np.zeros(m.nx - m.nt)
        self._var_cells = np.zeros(m.nx - m.nt)
        self.u_prev = np.zeros(m.nu) if u_prev is None else np.asarray(u_prev, dtype=float)
        # the last step's volumes, flows, first forecast row (mean, variance), passive offsets
        self._last: (
            tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray | None] | None
        ) = None
        self.last_plan: Plan | None = None

    def carried(self) -> dict[str, Any]:
        """What this controller carries into its next :meth:`act` (what :meth:`reset` forgets),
        as JSON (lists of floats, exact through JSON): the delay cells and their variance, the
        flows applied last, and the last step's volumes, flows, first forecast row (mean,
        variance) and passive offsets. :meth:`resume` sets it again: a controller resumed
        from it acts as this one would."""

        def floats(a: np.ndarray | None) -> list[float] | None:
            return None if a is None else [float(v) for v in np.ravel(a)]

        return {
            "cells": floats(self._cells),
            "var_cells": floats(self._var_cells),
            "u_prev": floats(self.u_prev),
            "last": None if self._last is None else [floats(a) for a in self._last],
        }

    def resume(self, carried: Mapping[str, Any]) -> None:
        """Carry on from :meth:`carried` (of a controller of the same network and settings)."""

        def array(v: Any) -> np.ndarray:
            return np.asarray(v, dtype=float)

        self.reset(array(carried["u_prev"]))
        self._cells = array(carried["cells"])
        self._var_cells = array(carried["var_cells"])
        last = carried.get("last")
        if last is not None:
            v, u, w0, var_w0, offset = last
            self._last = (
                array(v),
                array(u),
                array(w0),
                array(var_w0),
                None if offset is None else array(offset),
            )

    def take_over(self, other: MPCController) -> None:
        """Go on from where ``other`` stopped: its delay cells (and their variance), the flows
        it applied last and its last step, so the next :meth:`act` continues ``other``'s
        closed loop (e.g. the same formulation with and without its coarse tail). ``other``
        must have the same internal model; the tail does not change it."""
        if other is self:
            return
        mine, theirs = self.model, other.model
        if not (
            mine.A.shape == theirs.A.shape
            and np.array_equal(mine.A, theirs.A)
            and np.array_equal(mine.Bu, theirs.Bu)
            and np.array_equal(mine.Bw, theirs.Bw)
        ):
            raise ValueError("take_over: the two controllers' internal models differ")
        self._cells = other._cells.copy()
        self._var_cells = other._var_cells.copy()
        self.u_prev = np.array(other.u_prev, dtype=float)
        self._last = other._last
        self.last_plan = None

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

    def _cell_matrices(self) -> tuple[np.ndarray, ...]:
        """The delay cells' rows of the step (A by tanks and cells, Bu, Bw) and of its variance
        recursion (A**2 on the cells, Bw**2), contiguous: what :meth:`_advance_cells` needs."""
        m, nt = self.model, self.model.nt
        rows = (m.A[nt:, :nt], m.A[nt:, nt:], m.Bu[nt:], m.Bw[nt:], (m.A**2)[nt:, nt:])
        return tuple(np.ascontiguousarray(a) for a in (*rows, (m.Bw**2)[nt:]))

    def _margin_map(self) -> np.ndarray:
        """``[Sx o Sx | Sw o Sw]`` on the tank rows: the stacked variance of V[1..N] from
        ``[var x0, var w]`` (paper eq. 50; the skip rule's chance margin), dense."""
        sx2, sw2 = tank_variance_maps(self.model, self.steps)
        return np.hstack([sx2, sw2.toarray()])

    def _limit_now(self, jj: int, volume: float) -> float:
        """The model's outflow bound of controlled tank ``jj`` at ``volume`` (m3/s)."""
        bound = self._umax[jj]
        for a, b in self._segments[jj]:
            line = a + b * volume
            if line < bound:
                bound = line
        return bound

    def _advance_cells(self, volumes: np.ndarray) -> None:
        if self._last is None:
            return
        v_prev, u_prev, w0, var_w0, offset = self._last
        # the cell rows of x' = A x + Bu u + Bw w and of the variance recursion (tanks measured)
        a_v, a_c, bu, bw, a2_c, bw2 = self._cell_rows
        self._cells = a_v @ v_prev + a_c @ self._cells + bu @ u_prev + bw @ w0
        if offset is not None:  # the passive outflow the plan was anchored to
            self._cells += self.model.passive_out[self.model.nt :] @ offset
        self._var_cells = a2_c @ self._var_cells + bw2 @ var_w0

    def clear_ahead(
        self,
        x0: np.ndarray,
        mean: np.ndarray,
        std: np.ndarray,
        var_x0: np.ndarray,
        offset: np.ndarray | None = None,
    ) -> bool:
        """True when, with every outlet as open as the model allows, no tank gets near a limit.

        Rolls the internal model forward over the horizon with the outflows at their bound (the
        tightened bound for CC-MPC) and the inflow at its gamma-quantile. If every tank stays
        below ``skip_fill`` of its maximum volume and the outlets crossing each flow limit of
        the description send at most ``skip_fill`` of its max_flow, no overflow, slack, upper
        limit or flow limit can bind and the plan is "open fully" (what the QP returns then, up
        to the tiny roughness term), so the solve is skipped (:meth:`act` also checks the
        orifices' own flows at the present depths against the flow limits).
        tests/solver/test_simulation.py checks that results do not change (Astlingen; theta
        and the test networks with a limit: tests/solver/test_limit_skip.py); the rollout is
        one matrix product (:class:`OpenRollout`, tests/solver/test_rollout.py).
        Before it, a cheaper upper bound of the same rollout (:class:`OpenBound`) answers where
        it is below the limits (most dry-weather steps): its True is the rollout's.
        ``offset``: the passive offsets at ``x0`` where the caller has them (computed if needed).
        """
        p = self.problem
        mean, std = mean[: self.steps], std[: self.steps]  # the fine steps (not the tail)
        if self.settings.passive_anchor and offset is None:
            offset = self.model.passive_offset(x0[: self.model.nt])
        bound = self._bound
        if p.chance:  # the gamma-quantile of each volume must stay below the limit
            q, var_w = mean + p.Q * std, std**2
            if bound is not None and bound.clear(x0, q, offset, var_x0, var_w):
                return True
            var = self._var_map @ np.concatenate([var_x0, var_w.reshape(-1)])
            margin = np.sqrt(np.maximum(var, 0.0)).reshape(self.steps, -1) * p.Q
            return self._rollout.clear(x0, q, margin, offset)
        if bound is not None and bound.clear(x0, mean, offset):
            return True
        return self._rollout.clear(x0, mean, None, offset)

    def pinned_flows(self, volumes: np.ndarray, fixed: Mapping[str, float]) -> dict[int, float]:
        """The flow each fixed outlet passes at its setting and the present depth, by index in
        the controlled tanks (what :meth:`MPCProblem.solve` pins)."""
        names = {t.orifice.name: jj for jj, t in enumerate(self.network.controlled)}
        unknown = sorted(set(fixed) - set(names))
        if unknown:
            raise ValueError(f"fixed: unknown controlled outlet(s) {unknown}; known: {list(names)}")
        out: dict[int, float] = {}
        for name, s in fixed.items():
            if not 0.0 <= float(s) <= 1.0:
                raise ValueError(f"fixed.{name}: a setting must be in [0, 1], got {s}")
            jj = names[name]
            tk = self.network.controlled[jj]
            out[jj] = float(tk.orifice.flow(float(s), tk.depth(volumes[self.ctrl[jj]])))
        return out

    def act(
        self,
        volumes: np.ndarray,
        t: float,
        forecast: ForecastWindow,
        fixed: Mapping[str, float] | None = None,
    ) -> Action:
        """One step. ``fixed`` (outlet -> setting) holds outlets at a setting, e.g. a manual
        override: the QP keeps their flow at what that setting passes now over the horizon
        (at most that, if the tank would run dry) and optimizes the others around them."""
        volumes = np.asarray(volumes, dtype=float)
        held = {k: float(v) for k, v in (fixed or {}).items()}
        pins = self.pinned_flows(volumes, held) if held else {}
        self._advance_cells(volumes)
        m = self.model
        # the passive offsets at these volumes, once a step (skip rule, next step's cells)
        offset = m.passive_offset(volumes) if self.settings.passive_anchor else None
        x0 = np.concatenate([volumes, self._cells])
        var_x0 = np.concatenate([np.zeros(m.nt), self._var_cells])
        mean, std = forecast.mean[: self.horizon], forecast.std[: self.horizon]
        skip = self.skip_fill > 0 and not pins
        if (
            skip
            and self.clear_ahead(x0, mean, std, var_x0, offset)
            and self._open_within_limits(volumes)
        ):
            settings, planned, applied = self._open_fully(volumes)
            self._remember(volumes, applied, mean, std, offset)
            self.last_plan = None
            return Action(
                settings,
                planned,
                status="ok: clear ahead, open fully",
                prediction=Prediction(overflow=np.zeros(m.nt)),
            )
        plan = self.problem.solve(x0, mean, std, var_x0, self.u_prev, pins or None)
        at_most = False
        if pins and not plan.ok:  # a pinned flow would run its tank dry: at most that flow
            plan = self.problem.solve(x0, mean, std, var_x0, self.u_prev, pins, True)
            at_most = True
        self.last_plan = plan
        late = self.deadline is not None and plan.solve_time > self.deadline
        if plan.ok and not late:
            settings, planned, applied = self._follow(plan, volumes)
            status = "ok (retried)" if plan.retried else "ok"
            for jj, flow in pins.items():  # a fixed outlet keeps its setting exactly
                tk = self.network.controlled[jj]
                name = tk.orifice.name
                settings[name] = held[name]
                planned[name] = float(plan.u[0, jj]) if at_most else flow
                applied[jj] = tk.orifice.flow(settings[name], tk.depth(volumes[self.ctrl[jj]]))
            if at_most:
                status += " (fixed outlets at most their flow: a tank would run dry)"
        else:
            settings, planned, applied = self._fall_back(volumes, held)
            if late:
                status = (
                    f"fallback: the solve took {plan.solve_time:.3f} s, over the deadline of "
                    f"{self.deadline:g} s"
                )
            else:
                status = f"fallback: solver status {plan.status}"
        self._remember(volumes, applied, mean, std, offset)
        return Action(
            settings=settings,
            planned_flow=planned or None,
            solve_time=plan.solve_time,
            solved=True,
            status=status,
            prediction=self._prediction(plan) if plan.ok else None,
            solver=SolverInfo(
                plan.status,
                plan.retried,
                plan.objective if plan.ok else None,
                plan.iterations if plan.ok else None,
            ),
        )

    def _remember(
        self,
        volumes: np.ndarray,
        applied: np.ndarray,
        mean: np.ndarray,
        std: np.ndarray,
        offset: np.ndarray | None = None,
    ) -> None:
        """What the next step needs: this step's state, flows, first forecast row and, with
        the passive outflows anchored, their offsets (computed here if not given)."""
        if offset is None and self.settings.passive_anchor:
            offset = self.model.passive_offset(volumes)
        self._last = (volumes, applied, mean[0].copy(), std[0].copy() ** 2, offset)
        self.u_prev = applied

    def _open_within_limits(self, volumes: np.ndarray) -> bool:
        """Every outlet fully open passes at most ``skip_fill`` of each flow limit's max_flow
        now, by the orifices' own curves at the present depths (what the step would send; the
        rollout checked the model's bounds over the horizon)."""
        for tanks, most in self._open_limits:
            flow = 0.0
            for jj in tanks:
                tk = self.network.controlled[jj]
                flow += tk.orifice.flow(1.0, tk.depth(volumes[self.ctrl[jj]]))
            if flow > most:
                return False
        return True

    def _open_fully(
        self, volumes: np.ndarray
    ) -> tuple[dict[str, float], dict[str, float], np.ndarray]:
        """Every outlet open (the skip rule): settings, the model's planned flows, the flows."""
        tanks = self.network.tanks
        settings: dict[str, float] = {}
        planned: dict[str, float] = {}
        applied = np.zeros(self.model.nu)
        for jj, i in enumerate(self.ctrl):
            tk = tanks[i]
            settings[tk.orifice.name] = 1.0
            planned[tk.orifice.name] = self._limit_now(jj, volumes[i])
            applied[jj] = tk.orifice.flow(1.0, tk.depth(volumes[i]))
        return settings, planned, applied

    def _follow(
        self, plan: Plan, volumes: np.ndarray
    ) -> tuple[dict[str, float], dict[str, float], np.ndarray]:
        """The plan's first flows as orifice settings at the present heads."""
        tanks = self.network.tanks
        settings: dict[str, float] = {}
        planned: dict[str, float] = {}
        applied = np.zeros(self.model.nu)
        flows = np.maximum(plan.u[0], 0.0)
        at_bound = [
            float(flows[jj]) >= self._limit_now(jj, volumes[i]) * (1.0 - 1e-4)
            for jj, i in enumerate(self.ctrl)
        ]
        caps = self._limit_caps(flows, at_bound)
        for jj, i in enumerate(self.ctrl):
            tk = tanks[i]
            depth = tk.depth(volumes[i])
            q = float(flows[jj])
            if at_bound[jj]:
                # the plan asks for all the outlet can pass: open fully (the model's bound
                # lies up to 5 % below the real orifice curve), but not past what a flow
                # limit downstream leaves it (pumptank: 103 m3 over the plant's limit)
                full = tk.orifice.flow(1.0, depth)
                s = 1.0 if full <= caps[jj] else tk.orifice.setting_for_flow(caps[jj], depth)
            else:
                s = tk.orifice.setting_for_flow(q, depth)
            settings[tk.orifice.name] = s
            planned[tk.orifice.name] = q
            applied[jj] = tk.orifice.flow(s, depth)
        return settings, planned, applied

    def _limit_caps(self, flows: np.ndarray, at_bound: list[bool]) -> np.ndarray:
        """The most each outlet may pass now under the flow limits its path crosses: its
        planned flow plus its share of what each limit leaves (shared equally among the
        outlets the plan has at their bound); infinite under none."""
        caps = np.full(len(self.ctrl), np.inf)
        index = {t.name: jj for jj, t in enumerate(self.network.controlled)}
        for lim in self.network.limits:
            members = [index[n] for n in lim.tanks if n in index]
            room = max(lim.max_flow - float(sum(flows[jj] for jj in members)), 0.0)
            takers = [jj for jj in members if at_bound[jj]]
            for jj in members:
                share = room / len(takers) if takers and jj in takers else 0.0
                caps[jj] = min(caps[jj], float(flows[jj]) + share)
        return caps

    def _fall_back(
        self, volumes: np.ndarray, fixed: Mapping[str, float] | None = None
    ) -> tuple[dict[str, float], dict[str, float], np.ndarray]:
        """The safe rule's settings (no usable plan; fixed outlets keep their setting) and the
        flows they pass."""
        tanks = self.network.tanks
        settings = dict(self.fallback) | {k: float(v) for k, v in (fixed or {}).items()}
        applied = np.zeros(self.model.nu)
        for jj, i in enumerate(self.ctrl):
            tk = tanks[i]
            applied[jj] = tk.orifice.flow(settings[tk.orifice.name], tk.depth(volumes[i]))
        return settings, {}, applied

    def _prediction(self, plan: Plan) -> Prediction:
        """The one-step-ahead prediction the chance constraints were set on."""
        nt = self.model.nt
        expected = plan.x[0, :nt].copy()
        upper = (
            plan.x[0, :nt] + self.problem.Q * plan.std[0]
            if self.problem.chance
            else plan.x[0, :nt].copy()
        )
        return Prediction(overflow=plan.qw[0].copy(), expected_volume=expected, upper_volume=upper)
