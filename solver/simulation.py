"""Closed-loop simulation: any :class:`~solver.controllers.Controller` against SWMM.

- :func:`closed_loop` is the generic loop (one .inp, one controller, optional forecast);
- :func:`run` does one experiment from :class:`~solver.params.RunParams` (event copy, forecast,
  controller, loop, KPIs);
- :class:`SimulationResult` is what both return, :func:`json_safe` its JSON form.

The SWMM toolkit lives in :mod:`solver.swmm`, the trace names in :mod:`solver.traces`, the
parameters in :mod:`solver.params`, the perfect forecast in :mod:`solver.perfect`.

Timing of the loop (control step k, t = k dt seconds after the start): the tank volumes are read,
the controller acts on them and on the forecast window starting at row k, its settings are applied,
and SWMM advances dt. Traces are indexed by k; state traces (``V_*``) hold the values the
controller saw at the start of the step, flow traces the values over or at the end of the step.
"""

from __future__ import annotations

import functools
import math
import os
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from solver import swmm
from solver.controllers import Action, Controller, make_controller
from solver.forecast import ForecastWindow, InflowForecast
from solver.inp import write_event_copy
from solver.kpi import KPIs, Report, compute_kpis, read_report
from solver.network import Network, load_network
from solver.params import RunParams, forecast_for
from solver.perfect import perfect_forecast
from solver.traces import PREDICTING, TraceNames

Progress = Callable[[float, float], None]  # (simulated seconds done, simulated seconds total)

#: Number of progress calls over a closed-loop run (besides the final one).
PROGRESS_CALLS = 100


@dataclass
class SimulationResult:
    params: dict[str, Any]
    kpis: KPIs
    traces: dict[str, np.ndarray]  # equal-length float arrays, one value per control step
    timings: dict[str, float]  # wall_s, solver_s, swmm_s, steps, solves (+ details)
    warnings: list[str] = field(default_factory=list)  # SWMM's warnings from the .rpt

    def to_dict(self, traces: bool = False) -> dict[str, Any]:
        """JSON-safe (NaN becomes None); traces only when asked for."""
        d: dict[str, Any] = {
            "params": json_safe(self.params),
            "kpis": json_safe(self.kpis.to_dict()),
            "timings": json_safe(self.timings),
            "warnings": list(self.warnings),
        }
        if traces:
            d["traces"] = {k: json_safe(v.tolist()) for k, v in self.traces.items()}
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> SimulationResult:
        traces = {
            k: np.array([math.nan if x is None else x for x in v], dtype=float)
            for k, v in d.get("traces", {}).items()
        }
        return cls(
            params=dict(d["params"]),
            kpis=KPIs.from_dict(d["kpis"]),
            traces=traces,
            timings={k: (math.nan if v is None else v) for k, v in d["timings"].items()},
            warnings=list(d.get("warnings", [])),
        )


def json_safe(x: Any) -> Any:
    """JSON-safe copy: numpy scalars to Python, NaN and infinities to None."""
    if isinstance(x, dict):
        return {str(k): json_safe(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [json_safe(v) for v in x]
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


# --------------------------------------------------------------------------------------------
# The closed loop


def closed_loop(
    network: Network,
    controller: Controller,
    inp_path: Path,
    forecast: InflowForecast | None,
    *,
    actual: InflowForecast | None = None,
    progress: Progress | None = None,
) -> SimulationResult:
    """Run ``controller`` against SWMM on ``inp_path`` and return KPIs, traces and timings.

    ``forecast`` supplies the window given to the controller at each step (``None``: a zero
    window, for rule-based controllers); ``actual`` (e.g. the perfect forecast) is only recorded
    in the traces. The .rpt is written next to ``inp_path`` and left there; the .out is removed.
    """
    wall0 = time.perf_counter()
    inp_path = Path(inp_path)
    _check_grid(network, forecast, actual)
    dt = float(network.dt)
    n_t = len(network.tanks)
    window_at = _windows(forecast, int(getattr(controller, "horizon", 1)), len(network.inflows))
    controller.reset()
    with swmm.open_swmm(inp_path) as sim:
        sim.set_step(dt)
        duration = sim.duration
        n = max(1, int(math.ceil(duration / dt - 1e-9)))
        plant = _Plant.of(sim, network)
        observe = sim.reader(plant.tanks, plant.orifices, plant.ctrl_tanks, plant.structures)
        apply = _applier(sim, plant, network, controller.name)
        rec = _Record.empty(network, n, forecast is not None)
        obs = np.full((n + 1, plant.columns), np.nan)  # one row per time k dt, row 0: the start
        obs[0] = observe()
        every = max(1, n // PROGRESS_CALLS)
        swmm_s = act_s = 0.0
        perf = time.perf_counter
        loop0 = perf()
        steps = 0
        running = True
        for k in range(n):
            t = k * dt
            win = window_at(k)
            a0 = perf()
            action = controller.act(obs[k, :n_t].copy(), t, win)
            act_s += perf() - a0
            rec.add(k, t, action, win, apply(action.settings, t))
            s0 = perf()
            running = swmm.advance(sim)
            swmm_s += perf() - s0
            steps = k + 1
            obs[steps] = observe()
            if progress is not None and steps % every == 0:
                progress(min(steps * dt, duration), duration)
            if not running:
                break
        loop_s = perf() - loop0
        drained = 0
        while running:  # SWMM's end lies beyond n steps (should not happen): finish uncontrolled
            running = swmm.advance(sim)
            drained += 1
        flooding = sim.flooding([node for node, _, _ in network.structures()])
        wwtp = sim.total_inflow(plant.wwtp)
    report = read_report(inp_path.with_suffix(".rpt"))
    if report.errors:
        errors = "; ".join(report.errors)
        raise swmm.SimulationError(f"SWMM reported errors for {inp_path}: {errors}")
    if progress is not None:
        progress(duration, duration)

    m = steps
    series = _series(network, plant, obs[: m + 1], rec, m, duration, actual)
    traces = TraceNames(network).assemble(series, controller.name in PREDICTING)
    kpis = compute_kpis(network, flooding, wwtp, _continuity(report)).with_spills(traces, dt)
    timings = {
        "wall_s": time.perf_counter() - wall0,
        "solver_s": float(traces["solve_time"].sum()),
        "swmm_s": swmm_s,
        "steps": float(m),
        "solves": float(traces["solved"].sum()),
        "controller_s": act_s,
        "loop_s": loop_s,
        "overhead_us_per_step": (loop_s - swmm_s - act_s) / max(m, 1) * 1e6,
        "fallbacks": float(len(rec.notes)),
    }
    warnings = list(report.warnings) + rec.notes
    if drained:
        warnings.append(f"simulation ran {drained} steps past the control horizon of {n} steps")
    params = {"network": network.name, "controller": controller.name, "inp": str(inp_path)}
    return SimulationResult(params, kpis, traces, timings, warnings)


def _continuity(report: Report) -> dict[str, float]:
    """SWMM's flow-routing continuity, with the run-off continuity error when reported."""
    continuity = dict(report.continuity)
    if report.runoff_continuity_error_pct is not None:
        continuity["runoff_continuity_error_pct"] = report.runoff_continuity_error_pct
    return continuity


def _check_grid(
    network: Network, forecast: InflowForecast | None, actual: InflowForecast | None
) -> None:
    w_names = [w.name for w in network.inflows]
    for fc, what in ((forecast, "forecast"), (actual, "actual")):
        if fc is not None and (list(fc.names) != w_names or fc.dt != network.dt or fc.t0 != 0.0):
            raise ValueError(
                f"{what} must cover inflows {w_names} on the network's grid "
                f"(dt={network.dt}, t0=0); got {list(fc.names)}, dt={fc.dt}, t0={fc.t0}"
            )


def _windows(
    forecast: InflowForecast | None, horizon: int, n_w: int
) -> Callable[[int], ForecastWindow]:
    """The forecast window of step k: rows k..k+H-1 of ``forecast`` (past its end the last row
    repeats, :meth:`InflowForecast.window`), or zeros without a forecast."""
    if forecast is None:
        zero = ForecastWindow(np.zeros((horizon, n_w)), np.zeros((horizon, n_w)))
        return lambda k: zero
    if type(forecast) is not InflowForecast:
        return lambda k: forecast.window(k, horizon)
    # InflowForecast.window() builds index arrays and copies (about 13 us a step); inside the
    # table plain slices of read-only copies give the same rows for about 1 us
    f_mean, f_std = forecast.mean.copy(), forecast.std.copy()
    f_mean.flags.writeable = f_std.flags.writeable = False
    fast_until = forecast.steps - horizon + 1

    def window_at(k: int) -> ForecastWindow:
        if k < fast_until:
            return ForecastWindow(f_mean[k : k + horizon], f_std[k : k + horizon])
        return forecast.window(k, horizon)

    return window_at


@dataclass(frozen=True)
class _Plant:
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
    def of(cls, sim: swmm.Swmm, network: Network) -> _Plant:
        tanks = [sim.index("NODE", t.name) for t in network.tanks]
        ctrl_tanks = [tanks[network.tank_index[t.name]] for t in network.controlled]
        orifices = [sim.index("LINK", t.orifice.name) for t in network.controlled]
        structures = [sim.index("NODE", node) for node, _, _ in network.structures()]
        balance_ok = np.array(
            [sim.single_outlet(li, ni) for li, ni in zip(orifices, ctrl_tanks, strict=True)]
        )
        wwtp = sim.index("NODE", network.wwtp_outfall)
        return cls(tanks, orifices, ctrl_tanks, structures, wwtp, balance_ok)


def _applier(
    sim: swmm.Swmm, plant: _Plant, network: Network, name: str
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
_PREDICTION = {"expected_V": "pred_volume", "upper_V": "pred_upper", "overflow": "pred_cso"}


@dataclass
class _Record:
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
    def empty(cls, network: Network, n: int, with_forecast: bool) -> _Record:
        n_t, n_c, n_w = len(network.tanks), len(network.controlled), len(network.inflows)
        w = (lambda: np.full((n, n_w), np.nan)) if with_forecast else (lambda: np.zeros((n, n_w)))
        return cls(
            onames=[t.orifice.name for t in network.controlled],
            setting=np.full((n, n_c), np.nan),
            planned=np.full((n, n_c), np.nan),
            prediction={key: np.full((n, n_t), np.nan) for key in _PREDICTION},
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


def _series(
    network: Network,
    plant: _Plant,
    obs: np.ndarray,
    rec: _Record,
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
    series |= {fam: rec.prediction[key][:m] for key, fam in _PREDICTION.items()}
    return series


# --------------------------------------------------------------------------------------------
# Experiments


@functools.lru_cache(maxsize=8)
def shared_network(name: str) -> Network:
    """The network ``name``, loaded once per process: networks are immutable, and parsing the
    .inp takes a few tenths of a second."""
    return load_network(name)


def run(
    params: RunParams,
    workdir: Path,
    progress: Progress | None = None,
    *,
    keep_files: bool = False,
    forecast: InflowForecast | None = None,
) -> SimulationResult:
    """One experiment in this process. Files go to ``workdir`` (the event's .inp copy and its
    .rpt, removed afterwards unless ``keep_files``; the perfect-forecast cache in ``cache/``).

    ``forecast`` replaces the synthetic forecast of the MPC controllers (e.g. an uploaded one,
    on the network's grid from the event's start); scale, offset, bound and seed then do not
    apply and are recorded as given."""
    wall0 = time.perf_counter()
    network = shared_network(params.network)
    params.validate(network)
    params = params.for_network(network)  # the network's own default event
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    actual = perfect_forecast(network, params.event, workdir)
    steer_by = forecast_for(params, actual, forecast)
    controller = make_controller(
        params.controller,
        network,
        horizon=params.horizon,
        gamma=params.gamma,
        outflow_limit=params.outflow_limit,
        **({"solver": params.solver} if params.solver is not None else {}),
        **({"formulation": params.formulation} if params.formulation is not None else {}),
    )
    tag = f"{params.controller}-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    inp = write_event_copy(
        network.inp_path, workdir / f"{params.event}-{tag}.inp", network.event(params.event)
    )
    setup_s = time.perf_counter() - wall0
    try:
        result = closed_loop(network, controller, inp, steer_by, actual=actual, progress=progress)
    finally:
        if not keep_files:
            inp.unlink(missing_ok=True)
            inp.with_suffix(".rpt").unlink(missing_ok=True)
    result.params = params.to_dict()
    result.timings["setup_s"] = setup_s
    result.timings["wall_s"] = time.perf_counter() - wall0
    return result
