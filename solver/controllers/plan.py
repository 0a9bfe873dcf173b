"""Operational planning: one MPC or CC-MPC solve from the present state of the network.

A plan answers "what should the four throttles be set to now, given the measured tank volumes
and this forecast?" and shows why: the planned tank volumes over the horizon (expectation and,
for CC-MPC, the standard deviation the chance constraints were tightened with), the planned
outflows and the expected overflow per tank.

The solve is the one the closed loop of ``ccmpc simulate`` makes (the default formulation with
its coarse tail, :class:`solver.controllers.mpc.MPCController`) whenever the forecast reaches the
end of the tail (:class:`PlanControllers`); a shorter forecast is planned by the same formulation
without the tail, which reads only the ``horizon`` fine steps (no forecast value is invented for
the tail), and the plan says so (``planned_with``, a warning). Two differences from the closed
loop: a plan always solves (no skip rule, so there is always a trajectory to show), and the
water on its way between tanks (the delay cells) is not measured, so it starts at zero unless the
caller carries it. When the optimizer fails, the network's safe rule's settings are returned and
``fallback`` says so with the solver's reason.
"""

from __future__ import annotations

import threading
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from solver.controllers.base import Action
from solver.controllers.mpc import MPCController
from solver.controllers.registry import CONTROLLERS, controllers_where, make_controller
from solver.forecast import ForecastWindow
from solver.model import check_gamma
from solver.network import Network
from solver.qp import DEFAULT_FORMULATION, MPCSettings, Plan, formulation_settings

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
    # which controller made the plan and why (PlanChoice.to_dict): the default formulation with
    # its coarse tail, or without it when the forecast was too short
    planned_with: dict[str, Any] | None = None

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
            "planned_with": None if self.planned_with is None else dict(self.planned_with),
        }


def _hours(h: float) -> str:
    """Hours as short text: 6, 7.92, 8."""
    return f"{h:.2f}".rstrip("0").rstrip(".")


@dataclass(frozen=True)
class PlanChoice:
    """Which controller of :class:`PlanControllers` planned a step, and why."""

    tail: bool  # the default formulation with its coarse tail: the controller of ccmpc simulate
    formulation: str  # the formulation's name (solver.qp.settings.FORMULATIONS) or "custom"
    tail_steps: int  # the coarse steps of the controller used (0: none)
    tail_every: int  # fine steps per coarse step
    rows: int  # forecast rows the controller read: the fine horizon and the tail's fine steps
    covered_h: float  # hours of forecast values from the step's start (no repeated rows)
    needed_h: float  # hours the fine horizon and the tail span
    reason: str

    @property
    def warning(self) -> str | None:
        """The step's warning when the tail was left out for a short forecast (None: the
        controller of ccmpc simulate)."""
        return None if self.tail or self.needed_h == 0 else self.reason

    def to_dict(self) -> dict[str, Any]:
        return {
            "tail": self.tail,
            "formulation": self.formulation,
            "tail_steps": self.tail_steps,
            "tail_every": self.tail_every,
            "rows": self.rows,
            "covered_h": self.covered_h,
            "needed_h": self.needed_h,
            "reason": self.reason,
        }


class PlanControllers:
    """The controller of ``ccmpc simulate`` (the default formulation with its coarse tail), and
    the same formulation without the tail for forecasts that do not reach the tail's end.

    One carried state for both: before a step, the controller chosen takes over the delay
    cells, their variance, the flows applied last and the last step from the one that acted
    before (:meth:`MPCController.take_over`), so switching between them keeps the closed loop
    of one controller. Both always solve (no skip rule: a plan always has a trajectory)."""

    def __init__(
        self,
        network: Network,
        controller: str,
        gamma: float,
        horizon: int,
        outflow_limit: str = "linear",
    ) -> None:
        self.network = network
        self.full = plan_controller(network, controller, gamma, horizon, outflow_limit, tail=True)
        self.short = (
            self.full
            if self.full.settings.tail_steps == 0
            else MPCController(network, replace(self.full.settings, tail_steps=0))
        )
        self.used = self.full  # the one that acted last (whose state is the carried one)

    @property
    def rows(self) -> int:
        """The forecast rows the controller with the tail reads (N + tail_steps tail_every)."""
        return int(self.full.horizon)

    @property
    def last_plan(self) -> Plan | None:
        return self.used.last_plan

    def carried(self) -> dict[str, Any]:
        """The carried state the next :meth:`act` goes on from (that of the controller that
        acted last; :meth:`MPCController.carried`)."""
        return self.used.carried()

    def resume(self, carried: Mapping[str, Any]) -> None:
        """Go on from :meth:`carried` (of controllers of the same network and settings)."""
        self.full.resume(carried)
        self.used = self.full

    def reset(self, u_prev: np.ndarray | None = None) -> None:
        """Forget the past (:meth:`MPCController.reset`) in both."""
        self.full.reset(u_prev=u_prev)
        if self.short is not self.full:
            self.short.reset(u_prev=u_prev)
        self.used = self.full

    def choose(self, covered: int) -> tuple[MPCController, PlanChoice]:
        """The controller for a forecast with ``covered`` rows of values from the step: the
        one with the tail when they reach its end, else the one without."""
        s = self.full.settings
        dt = float(self.network.dt)
        covered_h = round(covered * dt / 3600.0, 4)
        needed_h = round(self.rows * dt / 3600.0, 4)
        name = s.formulation
        if s.tail_steps == 0:
            why = f"the {name} formulation has no coarse tail: the controller of ccmpc simulate"
            return self.full, PlanChoice(
                False, name, 0, s.tail_every, self.rows, covered_h, 0.0, why
            )
        if covered >= self.rows:
            why = (
                f"the forecast covers {_hours(covered_h)} h, the horizon and the tail need "
                f"{_hours(needed_h)} h: the {name} formulation with its coarse tail "
                f"({s.tail_steps} x {_hours(s.tail_every * dt / 3600.0)} h), as ccmpc simulate"
            )
            return self.full, PlanChoice(
                True, name, s.tail_steps, s.tail_every, self.rows, covered_h, needed_h, why
            )
        why = (
            f"the forecast covers {_hours(covered_h)} h, the tail needs {_hours(needed_h)} h: "
            "planned without the coarse tail"
        )
        return self.short, PlanChoice(
            False, name, 0, s.tail_every, int(self.short.horizon), covered_h, needed_h, why
        )

    def act(
        self,
        volumes: np.ndarray,
        window: ForecastWindow,
        *,
        covered: int | None = None,
        fixed: Mapping[str, float] | None = None,
    ) -> tuple[MPCController, Action, PlanChoice]:
        """One step from ``volumes`` with ``window`` (at least the fine horizon's rows).
        ``covered``: the rows of forecast values from the step (default: the window's; rows
        beyond them repeat the last one and never feed the tail; it may exceed the window,
        which then needs only the rows read). Returns the controller that acted, its action
        and the choice (for :func:`plan_of`)."""
        n = window.horizon if covered is None else int(covered)
        if window.horizon < self.rows:
            n = min(n, window.horizon)
        ctrl, choice = self.choose(n)
        ctrl.take_over(self.used)
        self.used = ctrl
        rows = int(ctrl.horizon)
        view = ForecastWindow(window.mean[:rows], window.std[:rows])
        return ctrl, ctrl.act(volumes, 0.0, view, fixed=fixed), choice


_CACHE: dict[tuple[Any, ...], PlanControllers] = {}
_CACHE_SIZE = 16
_LOCK = threading.Lock()


def _controller(
    network: Network, controller: str, gamma: float, horizon: int, outflow_limit: str
) -> PlanControllers:
    """Building the QPs takes tens of milliseconds; plans with the same parameters share them.

    Callers hold :data:`_LOCK` while they use the controllers (they carry solver state)."""
    key = (network.name, str(network.inp_path), controller, gamma, horizon, outflow_limit)
    ctrl = _CACHE.get(key)
    if ctrl is None:
        if len(_CACHE) >= _CACHE_SIZE:
            _CACHE.pop(next(iter(_CACHE)))
        ctrl = _CACHE[key] = PlanControllers(network, controller, gamma, horizon, outflow_limit)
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
    covered: int | None = None,
) -> OperationalPlan:
    """One solve from ``volumes`` (m3 per tank) with the forecast ``window`` (>= horizon rows).
    With as many rows as the horizon and the coarse tail span (:attr:`PlanControllers.rows`),
    of which the first ``covered`` (default: all) are forecast values and not a repeated last
    row, the plan is the one of ``ccmpc simulate``'s controller; otherwise the same formulation
    without the tail (``planned_with`` and a warning say so). ``fixed``: outlets held at a
    setting (a manual override), see :meth:`MPCController.act`."""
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
        pair = _controller(network, controller, float(gamma), int(horizon), outflow_limit)
        pair.reset(u_prev=u_prev)
        ctrl, action, choice = pair.act(x, window, covered=covered, fixed=fixed)
        return plan_of(ctrl, x, action, choice)


def plan_rows(horizon: int, controller: str = "ccmpc") -> int:
    """The forecast rows (from the step) a plan needs for the controller of ``ccmpc
    simulate``: the fine ``horizon`` and the default formulation's coarse tail (24 + 12 x 6)."""
    chance = CONTROLLERS[controller].chance_constrained
    base = formulation_settings(DEFAULT_FORMULATION, MPCSettings(chance=chance))
    return int(replace(base, horizon=horizon).window)


def plan_controller(
    network: Network,
    controller: str,
    gamma: float,
    horizon: int,
    outflow_limit: str = "linear",
    *,
    tail: bool = False,
) -> MPCController:
    """A controller that always solves (no skip rule), as plans need: the default formulation
    as ``ccmpc simulate`` builds it (``make_controller``), with its coarse tail (``tail``: it
    reads :func:`plan_rows` forecast rows) or without it (``tail_steps=0``: it reads exactly
    ``horizon`` rows). :class:`PlanControllers` keeps one of each."""
    if controller not in PLAN_CONTROLLERS:
        raise ValueError(f"controller: must be one of {', '.join(PLAN_CONTROLLERS)} for a plan")
    options: dict[str, Any] = {
        "horizon": horizon,
        "gamma": gamma,
        "outflow_limit": outflow_limit,
        "skip_fill": 0.0,  # always solve: there is always a trajectory to show
    }
    if not tail:
        options["tail_steps"] = 0
    ctrl = make_controller(controller, network, **options)
    assert isinstance(ctrl, MPCController)
    return ctrl


def plan_of(
    ctrl: MPCController, x: np.ndarray, action: Action, choice: PlanChoice | None = None
) -> OperationalPlan:
    """The :class:`OperationalPlan` of the step ``ctrl`` just made from volumes ``x``
    (``action`` and ``ctrl.last_plan``): the settings, the trajectory, the expected CSO;
    ``choice`` (:meth:`PlanControllers.act`): which controller and why, with its warning."""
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
    if choice is not None and choice.warning is not None:
        warnings.append(choice.warning)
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
        planned_with=None if choice is None else choice.to_dict(),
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
