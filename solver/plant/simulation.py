"""Closed-loop simulation: any :class:`~solver.controllers.Controller` against SWMM.

- :func:`closed_loop` is the generic loop (one .inp, one controller, optional forecast);
- :func:`run` does one experiment from :class:`~solver.plant.params.RunParams` (event copy,
  forecast, controller, loop, KPIs);
- :class:`SimulationResult` is what both return, :func:`json_safe` its JSON form.

The SWMM toolkit lives in :mod:`solver.swmm`, the trace names in :mod:`solver.evaluation.traces`,
the parameters in :mod:`solver.plant.params`, the perfect forecast in :mod:`solver.plant.perfect`.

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
from solver.controllers import Controller, make_controller
from solver.evaluation import (
    PREDICTING,
    KPIs,
    Report,
    Scenario,
    TraceNames,
    build_report,
    compute_kpis,
    controller_label,
)
from solver.forecast import ForecastWindow, InflowForecast
from solver.network import Network, load_network
from solver.plant.params import RunParams, forecast_for
from solver.plant.perfect import perfect_forecast
from solver.plant.record import PlantIndex, Record, applier, continuity_of, series_of
from solver.swmm import read_report, write_event_copy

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

    def report(self, params: RunParams) -> Report:
        """The CSO and WWTP tables of this one run of ``params`` (what ``simulate`` and
        ``twin`` print), in the units the network's description displays (``display_units``:
        ``us`` shows ft3 and cfs; the KPIs stay SI)."""
        scenario = Scenario(
            controller_label(params.controller),
            params.controller,
            self.kpis,
            params.to_dict(),
            dict(self.timings),
        )
        return build_report([scenario]).in_units(shared_network(params.network).display_units)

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
        plant = PlantIndex.of(sim, network)
        observe = sim.reader(plant.tanks, plant.orifices, plant.ctrl_tanks, plant.structures)
        apply = applier(sim, plant, network, controller.name)
        rec = Record.empty(network, n, forecast is not None)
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
        nodes = [node for node, _, _ in network.structures()]
        flooding = sim.flooding(nodes)
        outfalls = sim.outfalls(nodes)
        wwtp = sim.total_inflow(plant.wwtp)
    report = read_report(inp_path.with_suffix(".rpt"))
    if report.errors:
        errors = "; ".join(report.errors)
        raise swmm.SimulationError(f"SWMM reported errors for {inp_path}: {errors}")
    if progress is not None:
        progress(duration, duration)

    m = steps
    series = series_of(network, plant, obs[: m + 1], rec, m, duration, actual)
    traces = TraceNames(network).assemble(series, controller.name in PREDICTING)
    kpis = compute_kpis(network, flooding, wwtp, continuity_of(report), outfalls)
    kpis = kpis.with_spills(traces, dt)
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
    if params.uncertainty == "learned" and steer_by is not None:
        from solver.uncertainty import LearnedController

        # the closed loop knows what came: the actual inflow of each step once it has passed
        names = tuple(w.name for w in network.inflows)
        controller = LearnedController(controller, names, network.dt, realized=actual)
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
