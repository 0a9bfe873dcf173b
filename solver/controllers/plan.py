"""Operational planning: one MPC or CC-MPC solve from the present state of the network.

A plan answers "what should the four throttles be set to now, given the measured tank volumes
and this forecast?" and shows why: the planned tank volumes over the horizon (expectation and,
for CC-MPC, the standard deviation the chance constraints were tightened with), the planned
outflows and the expected overflow per tank.

The solve is the one the closed loop makes (:class:`solver.controllers.mpc.MPCController`), with two
differences: it always solves (no skip rule, so there is always a trajectory to show), and the
water on its way between tanks (the delay cells) is not measured, so it starts at zero unless the
caller passes it. When the optimizer fails, the network's safe rule's settings are returned and
``fallback`` says so with the solver's reason.
"""

from __future__ import annotations

import threading
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from solver.controllers.base import Action
from solver.controllers.mpc import MPCController
from solver.controllers.registry import CONTROLLERS, controllers_where
from solver.forecast import ForecastWindow
from solver.model import check_gamma
from solver.network import Network
from solver.qp import MPCSettings, Plan

#: the controllers that can make a plan: those that optimize
PLAN_CONTROLLERS = controllers_where(optimizer=True)
DEFAULT_HORIZON = MPCSettings().horizon


@dataclass
class OperationalPlan:
    controller: str
    gamma: float
    horizon: int
    dt: float
    settings: dict[str, float]  # orifice -> setting in [0, 1], to apply now
    planned_flow: dict[str, float]  # orifice -> planned outflow now, m3/s
    tanks: list[str]
    max_volume: dict[str, float]  # tank -> m3
    volumes: np.ndarray  # (N+1, nt) expected tank volumes, row 0 = the measured state, m3
    volume_std: np.ndarray  # (N+1, nt) standard deviation of the volumes, m3
    quantile: float  # Q(gamma) the volumes were tightened with (0 for the deterministic MPC)
    flows: dict[str, np.ndarray]  # orifice -> (N,) planned outflow, m3/s
    overflow: dict[str, np.ndarray]  # tank -> (N,) planned overflow, m3/s
    expected_cso: dict[str, float]  # tank -> planned overflow volume over the horizon, m3
    status: str
    fallback: bool
    solve_time: float
    objective: float | None
    warnings: list[str] = field(default_factory=list)

    @property
    def total_expected_cso(self) -> float:
        return float(sum(self.expected_cso.values()))

    def to_dict(self) -> dict[str, Any]:
        def clean(a: np.ndarray) -> list[Any]:
            return [None if not np.isfinite(v) else float(v) for v in np.ravel(a)]

        return {
            "controller": self.controller,
            "gamma": self.gamma,
            "horizon": self.horizon,
            "dt": self.dt,
            "settings": dict(self.settings),
            "planned_flow": dict(self.planned_flow),
            "tanks": list(self.tanks),
            "max_volume": dict(self.max_volume),
            "volumes": {t: clean(self.volumes[:, i]) for i, t in enumerate(self.tanks)},
            "volume_std": {t: clean(self.volume_std[:, i]) for i, t in enumerate(self.tanks)},
            "quantile": self.quantile,
            # the gamma-quantile of each planned volume: what the chance constraints bound
            "volume_upper": {
                t: clean(self.volumes[:, i] + self.quantile * self.volume_std[:, i])
                for i, t in enumerate(self.tanks)
            },
            "flows": {k: clean(v) for k, v in self.flows.items()},
            "overflow": {k: clean(v) for k, v in self.overflow.items()},
            "expected_cso": dict(self.expected_cso),
            "total_expected_cso": self.total_expected_cso,
            "status": self.status,
            "fallback": self.fallback,
            "solve_time": self.solve_time,
            "objective": self.objective,
            "warnings": list(self.warnings),
        }


_CACHE: dict[tuple[Any, ...], MPCController] = {}
_CACHE_SIZE = 16
_LOCK = threading.Lock()


def _controller(
    network: Network, controller: str, gamma: float, horizon: int, outflow_limit: str
) -> MPCController:
    """Building the QP takes tens of milliseconds; plans with the same parameters share it.

    Callers hold :data:`_LOCK` while they use the controller (it carries solver state)."""
    key = (network.name, str(network.inp_path), controller, gamma, horizon, outflow_limit)
    ctrl = _CACHE.get(key)
    if ctrl is None:
        if len(_CACHE) >= _CACHE_SIZE:
            _CACHE.pop(next(iter(_CACHE)))
        ctrl = _CACHE[key] = plan_controller(network, controller, gamma, horizon, outflow_limit)
    return ctrl


def volumes_from_depths(network: Network, depths: Mapping[str, float]) -> dict[str, float]:
    """Tank depths (m) to volumes (m3) with each tank's storage curve."""
    return {name: network.tank(name).volume(float(d)) for name, d in depths.items()}


def state_vector(network: Network, volumes: Mapping[str, float]) -> np.ndarray:
    """The tank volumes in the network's order; every tank must be given, none unknown."""
    known = [t.name for t in network.tanks]
    unknown = sorted(set(volumes) - set(known))
    if unknown:
        raise ValueError(f"volumes: unknown tank(s) {unknown}; known: {known}")
    missing = [t for t in known if t not in volumes]
    if missing:
        raise ValueError(f"volumes: missing tank(s) {missing}; every tank needs a volume")
    x = np.array([float(volumes[t]) for t in known])
    for t, v in zip(network.tanks, x, strict=True):
        if not np.isfinite(v) or v < 0:
            raise ValueError(f"volumes.{t.name}: must be a finite number >= 0, got {v}")
        if v > t.max_volume * (1 + 1e-6):
            raise ValueError(
                f"volumes.{t.name}: {v:.1f} m3 is above the tank's maximum {t.max_volume:.1f} m3"
            )
    return x


def make_plan(
    network: Network,
    volumes: Mapping[str, float],
    window: ForecastWindow,
    *,
    controller: str = "ccmpc",
    gamma: float = 0.9,
    horizon: int = DEFAULT_HORIZON,
    previous_settings: Mapping[str, float] | None = None,
    outflow_limit: str = "linear",
    fixed: Mapping[str, float] | None = None,
) -> OperationalPlan:
    """One solve from ``volumes`` (m3 per tank) with the forecast ``window`` (>= horizon rows).
    ``fixed``: outlets held at a setting (a manual override), see
    :meth:`MPCController.act`."""
    if controller not in PLAN_CONTROLLERS:
        raise ValueError(f"controller: must be one of {', '.join(PLAN_CONTROLLERS)} for a plan")
    check_gamma(gamma)
    if isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 1:
        raise ValueError(f"horizon must be an integer >= 1, got {horizon!r}")
    if window.horizon < horizon:
        raise ValueError(f"forecast window has {window.horizon} steps, the horizon needs {horizon}")
    x = state_vector(network, volumes)
    u_prev = previous_flows(network, x, previous_settings)
    with _LOCK:
        ctrl = _controller(network, controller, float(gamma), int(horizon), outflow_limit)
        ctrl.reset(u_prev=u_prev)
        action = ctrl.act(x, 0.0, window, fixed=fixed)
        return plan_of(ctrl, x, action)


def plan_controller(
    network: Network, controller: str, gamma: float, horizon: int, outflow_limit: str = "linear"
) -> MPCController:
    """A controller that always solves (no skip rule), as plans need: the one
    :func:`make_plan` caches, or the one an operations loop keeps from step to step. Its
    horizon is ``horizon`` fine steps and no coarse tail (``MPCSettings.tail_steps``): a plan
    reads exactly the ``horizon`` steps of the forecast it is given, which need not reach the
    tail's 6 h beyond them; the rest of the default formulation holds."""
    settings = MPCSettings(
        horizon=horizon,
        chance=CONTROLLERS[controller].chance_constrained,
        gamma=gamma,
        outflow_limit=outflow_limit,
        skip_fill=0.0,  # always solve: there is always a trajectory to show
        tail_steps=0,
    )
    return MPCController(network, settings)


def plan_of(ctrl: MPCController, x: np.ndarray, action: Action) -> OperationalPlan:
    """The :class:`OperationalPlan` of the step ``ctrl`` just made from volumes ``x``
    (``action`` and ``ctrl.last_plan``): the settings, the trajectory, the expected CSO."""
    network = ctrl.network
    plan: Plan | None = ctrl.last_plan
    quantile = float(ctrl.problem.Q) if ctrl.problem.chance else 0.0
    nt = len(network.tanks)
    onames = [t.orifice.name for t in network.controlled]
    N = int(ctrl.steps)  # the fine steps the plan's arrays have (a tail is not shown)
    warnings: list[str] = []
    fallback = action.status.startswith("fallback")
    if plan is not None and plan.ok:
        vols = np.vstack([x, plan.x[:, :nt]])
        std = np.vstack([np.zeros(nt), plan.std.reshape(N, nt)])
        flows = {o: plan.u[:, jj].copy() for jj, o in enumerate(onames)}
        overflow = {t.name: plan.qw[:, i].copy() for i, t in enumerate(network.tanks)}
        objective: float | None = float(plan.objective)
    else:
        vols = np.full((N + 1, nt), np.nan)
        vols[0] = x
        std = np.full((N + 1, nt), np.nan)
        flows = {o: np.full(N, np.nan) for o in onames}
        overflow = {t.name: np.full(N, np.nan) for t in network.tanks}
        objective = None
    if fallback:
        rule = network.safe_rule.title
        warnings.append(f"the solve failed ({action.status}); the safe rule's settings ({rule})")
    expected = {
        k: float(np.nansum(v) * network.dt) if np.isfinite(v).any() else 0.0
        for k, v in overflow.items()
    }
    if sum(expected.values()) > 1.0:
        worst = max(expected, key=lambda k: expected[k])
        warnings.append(
            f"CSO expected within the horizon: {sum(expected.values()):,.0f} m3 "
            f"(most at {worst}: {expected[worst]:,.0f} m3)"
        )
    return OperationalPlan(
        controller=ctrl.name,
        gamma=float(ctrl.settings.gamma),
        horizon=N,
        dt=float(network.dt),
        settings={k: float(v) for k, v in action.settings.items()},
        planned_flow={k: float(v) for k, v in (action.planned_flow or {}).items()},
        tanks=[t.name for t in network.tanks],
        max_volume={t.name: float(t.max_volume) for t in network.tanks},
        volumes=vols,
        volume_std=std,
        quantile=quantile,
        flows=flows,
        overflow=overflow,
        expected_cso=expected,
        status=action.status,
        fallback=fallback,
        solve_time=float(action.solve_time),
        objective=objective,
        warnings=warnings,
    )


def previous_flows(
    network: Network, x: np.ndarray, previous_settings: Mapping[str, float] | None
) -> np.ndarray | None:
    """The flows (m3/s) the previous orifice settings pass at the tank volumes ``x``; an orifice
    not given counts as fully open. None without previous settings."""
    if not previous_settings:
        return None
    onames = [t.orifice.name for t in network.controlled]
    unknown = sorted(set(previous_settings) - set(onames))
    if unknown:
        raise ValueError(f"previous_settings: unknown orifice(s) {unknown}; known: {onames}")
    u_prev = np.zeros(len(onames))
    for jj, tk in enumerate(network.controlled):
        s = float(previous_settings.get(tk.orifice.name, 1.0))
        if not 0.0 <= s <= 1.0:
            raise ValueError(f"previous_settings.{tk.orifice.name}: must be in [0, 1]")
        i = network.tank_index[tk.name]
        u_prev[jj] = tk.orifice.flow(s, tk.depth(x[i]))
    return u_prev
