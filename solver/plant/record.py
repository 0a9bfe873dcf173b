"""What one SWMM run of a network records, shared by the closed loop and the twin's plant: the
toolkit indices of the network's objects (:class:`PlantIndex`), the setter of the orifices
(:func:`applier`), the controller's side of each step (:class:`Record`), the trace arrays of a
run (:func:`series_of`) and SWMM's continuity (:func:`continuity_of`)."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from solver import swmm
from solver.controllers import Action
from solver.forecast import ForecastWindow, InflowForecast
from solver.network import Network
from solver.swmm import Report


def continuity_of(report: Report) -> dict[str, float]:
    """SWMM's flow-routing continuity, with the run-off continuity error when reported."""
    continuity = dict(report.continuity)
    if report.runoff_continuity_error_pct is not None:
        continuity["runoff_continuity_error_pct"] = report.runoff_continuity_error_pct
    return continuity


@dataclass(frozen=True)
class PlantIndex:
    """The toolkit indices of the network's objects in one open SWMM run.

    The observation row the loop reads is: tank volumes | orifice flows | cumulative inflow
    volume of the controlled tanks | cumulative flooding volume of every overflow structure.
    """

    tanks: list[int]  # network.tanks order
    orifices: list[int]  # network.controlled order
    ctrl_tanks: list[int]  # the controlled tanks, network.controlled order
    structures: list[int]  # network.structures() order
    wwtp: int
    balance_ok: np.ndarray  # per orifice: the only outlet of its tank (the balance gives its flow)

    @property
    def columns(self) -> int:
        return len(self.tanks) + 2 * len(self.orifices) + len(self.structures)

    @classmethod
    def of(cls, sim: swmm.Swmm, network: Network) -> PlantIndex:
        tanks = [sim.index("NODE", t.name) for t in network.tanks]
        ctrl_tanks = [tanks[network.tank_index[t.name]] for t in network.controlled]
        orifices = [sim.index("LINK", t.orifice.name) for t in network.controlled]
        structures = [sim.index("NODE", node) for node, _, _ in network.structures()]
        balance_ok = np.array(  # bool also when no tank is controlled (an empty array)
            [sim.single_outlet(li, ni) for li, ni in zip(orifices, ctrl_tanks, strict=True)],
            dtype=bool,
        )
        wwtp = sim.index("NODE", network.wwtp_outfall)
        return cls(tanks, orifices, ctrl_tanks, structures, wwtp, balance_ok)


def applier(
    sim: swmm.Swmm, plant: PlantIndex, network: Network, name: str
) -> Callable[[dict[str, float], float], list[float]]:
    """``apply(settings, t)`` sets the orifices and returns the settings applied: clipped to
    [0, 1], the previous one (at first: fully open) where the controller gave none; NaN is an
    error of controller ``name``."""
    names = [t.orifice.name for t in network.controlled]
    orifices = list(enumerate(zip(names, plant.orifices, strict=True)))
    set_setting = sim.setter()
    last = [1.0] * len(orifices)

    def apply(settings: dict[str, float], t: float) -> list[float]:
        for j, (oname, idx) in orifices:
            s = settings.get(oname, last[j])
            if not 0.0 <= s <= 1.0:
                if s != s:
                    raise ValueError(f"{name}: setting of {oname} is NaN at t={t}")
                s = 1.0 if s > 1.0 else 0.0
            set_setting(idx, s)
            last[j] = s
        return last

    return apply


#: Action.info keys of the one-step-ahead prediction -> the trace family they fill
PREDICTION = {"expected_V": "pred_volume", "upper_V": "pred_upper", "overflow": "pred_cso"}


@dataclass
class Record:
    """The controller's side of each step, preallocated for n steps (NaN: nothing recorded)."""

    onames: list[str]
    setting: np.ndarray  # (n, orifices)
    planned: np.ndarray  # (n, orifices)
    prediction: dict[str, np.ndarray]  # Action.info key -> (n, tanks); MPC only
    w_mean: np.ndarray  # (n, inflows): row 0 of the window; zeros without a forecast
    w_std: np.ndarray
    solve_time: np.ndarray  # (n,)
    solved: np.ndarray  # (n,) 0/1
    fallback: np.ndarray  # (n,) 0/1
    with_forecast: bool
    notes: list[str] = field(default_factory=list)  # one warning per fallback

    @classmethod
    def empty(cls, network: Network, n: int, with_forecast: bool) -> Record:
        n_t, n_c, n_w = len(network.tanks), len(network.controlled), len(network.inflows)
        w = (lambda: np.full((n, n_w), np.nan)) if with_forecast else (lambda: np.zeros((n, n_w)))
        return cls(
            onames=[t.orifice.name for t in network.controlled],
            setting=np.full((n, n_c), np.nan),
            planned=np.full((n, n_c), np.nan),
            prediction={key: np.full((n, n_t), np.nan) for key in PREDICTION},
            w_mean=w(),
            w_std=w(),
            solve_time=np.zeros(n),
            solved=np.zeros(n),
            fallback=np.zeros(n),
            with_forecast=with_forecast,
        )

    def add(
        self, k: int, t: float, action: Action, win: ForecastWindow, applied: list[float]
    ) -> None:
        self.setting[k] = applied
        plan = action.planned_flow
        if plan is not None:
            self.planned[k] = [plan.get(o, math.nan) for o in self.onames]
        self.solve_time[k] = action.solve_time
        self.solved[k] = action.solved
        info = action.info  # a property that builds its dict: once per step, not per key
        for key, arr in self.prediction.items():
            if key in info:
                arr[k] = info[key]
        if action.status.startswith("fallback"):
            self.fallback[k] = 1.0
            self.notes.append(f"fallback at step {k} (t = {t:.0f} s): {action.status}")
        if self.with_forecast:
            self.w_mean[k] = win.mean[0]
            self.w_std[k] = win.std[0]


def series_of(
    network: Network,
    plant: PlantIndex,
    obs: np.ndarray,
    rec: Record,
    m: int,
    duration: float,
    actual: InflowForecast | None,
) -> dict[str, np.ndarray]:
    """The per-family arrays of :meth:`TraceNames.assemble` from the ``m + 1`` observation rows
    and the controller's record of a run of ``m`` steps."""
    dt = float(network.dt)
    n_t, n_c = len(network.tanks), len(network.controlled)
    step_len = np.minimum(dt, duration - np.arange(m) * dt)[:, None]
    vol = obs[:, :n_t]
    cum_flood = obs[:, n_t + 2 * n_c :]
    struct_pos = {node: c for c, (node, _, _) in enumerate(network.structures())}
    ctrl = network.controlled
    ctrl_pos = [network.tank_index[t.name] for t in ctrl]
    # mean orifice flow over the step from the tank balance: inflow - flooding - storage change
    mean_out = (
        np.diff(obs[:, n_t + n_c : n_t + 2 * n_c], axis=0)
        - np.diff(cum_flood[:, [struct_pos[t.name] for t in ctrl]], axis=0)
        - np.diff(vol[:, ctrl_pos], axis=0)
    ) / step_len
    mean_out[:, ~plant.balance_ok] = np.nan
    if actual is not None:
        w_actual = actual.mean[np.clip(np.arange(m), 0, actual.steps - 1)]
    else:
        w_actual = np.full((m, len(network.inflows)), np.nan)
    series = {
        "time": np.arange(m) * dt,
        "volume": vol[:m],
        "setting": rec.setting[:m],
        "planned": rec.planned[:m],
        "realized": obs[1:, n_t : n_t + n_c],
        "realized_mean": mean_out,
        "cso": np.diff(cum_flood, axis=0) / step_len,  # mean flooding rate over the step
        "w_mean": rec.w_mean[:m],
        "w_std": rec.w_std[:m],
        "w_actual": w_actual,
        "solve_time": rec.solve_time[:m],
        "solved": rec.solved[:m],
        "fallback": rec.fallback[:m],
    }
    series |= {fam: rec.prediction[key][:m] for key, fam in PREDICTION.items()}
    return series
