"""Closed-loop simulation: any :class:`~solver.controllers.Controller` against SWMM via pyswmm.

- :func:`closed_loop` is the generic loop (one .inp, one controller, optional forecast);
- :func:`perfect_forecast` records the disturbances w of an uncontrolled run (cached on disk);
- :func:`run` does one experiment from :class:`RunParams` (event copy, forecast, controller,
  loop, KPIs); :func:`run_isolated` does the same in a fresh child process.

Timing of the loop (control step k, t = k dt seconds after the start): the tank volumes are read,
the controller acts on them and on the forecast window starting at row k, its settings are applied,
and SWMM advances dt. Traces are indexed by k; state traces (``V_*``) hold the values the
controller saw at the start of the step, flow traces the values over or at the end of the step.

Per-step reads and writes go through ``swmm.toolkit.solver`` (what pyswmm's Node/Link objects
call) with object indices looked up once: pyswmm's properties look the index up by name on every
access, which costs about 2 us per value, and the mean CSO rates need the node statistics, which
pyswmm only offers as a dictionary built on each call.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import math
import multiprocessing as mp
import os
import pickle
import queue
import time
import traceback
import uuid
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from solver.controllers import CONTROLLERS, Controller, StaticController, make_controller
from solver.forecast import ForecastWindow, InflowForecast, synthetic
from solver.inp import write_event_copy
from solver.kpi import KPIs, compute_kpis, read_report
from solver.network import Network, load_network

OUTFLOW_LIMITS = ("linear", "orifice")

Progress = Callable[[float, float], None]  # (simulated seconds done, simulated seconds total)

#: Bump when the way the perfect forecast is computed changes (invalidates the cache).
FORECAST_VERSION = 1
#: Number of progress calls over a closed-loop run (besides the final one).
PROGRESS_CALLS = 100


class SimulationError(RuntimeError):
    """SWMM could not run a model; the message carries SWMM's own error text."""


# --------------------------------------------------------------------------------------------
# Parameters and results


@dataclass(frozen=True)
class RunParams:
    """One closed-loop experiment (defaults: the paper's baseline CC-MPC on oct2005)."""

    event: str = "oct2005"
    controller: str = "ccmpc"
    gamma: float = 0.9  # confidence level of the chance constraints
    bound: float = 0.5  # uncertainty bound p: sigma = p * actual / 3
    scale: float = 1.0  # scaled bias a: E = a * actual
    offset: float = 0.0  # offset bias b (m3/s): E = actual + b
    horizon: int = 24  # MPC prediction horizon, steps
    seed: int | None = None  # CC-MPC only: draw the expectation from the truncated normal
    network: str = "astlingen"
    # MPC outflow bound: "orifice" (piecewise-linear orifice curve) or "linear" (the paper's
    # beta V, eq. 19); see solver/mpc.py
    outflow_limit: str = "linear"

    def validate(self, network: Network) -> None:
        """Raise ValueError naming the first field whose value cannot be run on ``network``."""
        if self.event not in network.events:
            known = ", ".join(sorted(network.events))
            raise ValueError(f"event: unknown event {self.event!r}; known: {known}")
        if self.controller not in CONTROLLERS:
            raise ValueError(
                f"controller: unknown controller {self.controller!r}; known: "
                + ", ".join(CONTROLLERS)
            )
        if not (isinstance(self.gamma, int | float) and 0.0 < self.gamma <= 1.0):
            raise ValueError(f"gamma must be in (0, 1], got {self.gamma!r}")
        for name in ("bound", "scale"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        if not (isinstance(self.offset, int | float) and math.isfinite(self.offset)):
            raise ValueError(f"offset must be a finite number, got {self.offset!r}")
        if isinstance(self.horizon, bool) or not isinstance(self.horizon, int) or self.horizon < 1:
            raise ValueError(f"horizon must be an integer >= 1, got {self.horizon!r}")
        if self.seed is not None and (
            isinstance(self.seed, bool) or not isinstance(self.seed, int)
        ):
            raise ValueError(f"seed must be an integer or None, got {self.seed!r}")
        if self.outflow_limit not in OUTFLOW_LIMITS:
            raise ValueError(
                f"outflow_limit must be one of {', '.join(OUTFLOW_LIMITS)}, "
                f"got {self.outflow_limit!r}"
            )

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> RunParams:
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in known})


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
# SWMM access


class _SwmmFailure(Exception):
    """Internal: a pyswmm/SWMM call failed (kept apart from errors raised by controllers)."""


def _tk() -> Any:
    from swmm.toolkit import solver

    return solver


@contextlib.contextmanager
def _simulation(inp: Path) -> Iterator[Any]:
    """An open pyswmm Simulation of ``inp`` (report and binary output next to it).

    Failures of SWMM itself leave as :class:`SimulationError` with SWMM's message and the errors
    it wrote to the report; the binary output file is removed in any case.
    """
    from pyswmm import Simulation

    inp = Path(inp)
    rpt, out = inp.with_suffix(".rpt"), inp.with_suffix(".out")
    if not inp.is_file():
        raise SimulationError(f"SWMM input file not found: {inp}")
    try:
        try:
            sim = Simulation(str(inp), str(rpt), str(out))
        except Exception as exc:  # pyswmm raises a bare Exception carrying SWMM's error text
            raise _SwmmFailure(exc) from exc
        with sim:
            try:
                sim.start()
            except Exception as exc:
                raise _SwmmFailure(exc) from exc
            yield sim
    except _SwmmFailure as failure:
        raise _swmm_error(inp, rpt, failure.__cause__) from failure.__cause__
    finally:
        out.unlink(missing_ok=True)


def _swmm_error(inp: Path, rpt: Path, exc: BaseException | None) -> SimulationError:
    msg = " ".join(str(exc).split()) if exc is not None else "unknown error"
    details: list[str] = []
    if rpt.is_file():
        text = rpt.read_text(encoding="utf-8", errors="replace")
        details = [ln.strip() for ln in text.splitlines() if ln.strip().startswith("ERROR")]
    more = "".join(f"\n  {d}" for d in details if d not in msg)
    return SimulationError(f"SWMM failed on {inp}: {msg}{more}")


def _advance(sim: Any) -> bool:
    """Advance the simulation; False once SWMM has reached the end."""
    try:
        next(sim)
    except StopIteration:
        return False
    except Exception as exc:
        raise _SwmmFailure(exc) from exc
    return True


def _routing_step() -> float | None:
    """One SWMM routing step (toolkit call); the elapsed time (s) after it, None at the end.

    pyswmm's own iteration does not expose the elapsed time with sub-second precision.
    """
    try:
        days = _tk().swmm_step()
    except Exception as exc:
        raise _SwmmFailure(exc) from exc
    return None if days <= 0.0 else float(days) * 86400.0


def _index(kind: str, name: str) -> int:
    from pyswmm.toolkitapi import ObjectType

    try:
        return int(_tk().project_get_index(ObjectType[kind].value, name))
    except Exception as exc:
        raise SimulationError(f"{kind.lower()} {name!r} not found in the SWMM model") from exc


def _all_nodes() -> list[str]:
    from pyswmm.toolkitapi import ObjectType

    tk, kind = _tk(), ObjectType.NODE.value
    return [tk.project_get_id(kind, i) for i in range(tk.project_get_count(kind))]


def _single_outlet(link: int, node: int) -> bool:
    """True when ``link`` is the only link that leaves ``node``."""
    from pyswmm.toolkitapi import ObjectType

    tk = _tk()
    count = tk.project_get_count(ObjectType.LINK.value)
    leaving = [i for i in range(count) if tk.link_get_connections(i)[0] == node]
    return leaving == [link]


def _duration(sim: Any) -> float:
    return float((sim.end_time - sim.start_time).total_seconds())


# --------------------------------------------------------------------------------------------
# Perfect forecast


def _forecast_key(network: Network, event: str) -> str:
    ev = network.event(event)
    h = hashlib.sha256()
    h.update(Path(network.inp_path).read_bytes())
    h.update(
        repr(
            (
                FORECAST_VERSION,
                ev.start.isoformat(),
                ev.end.isoformat(),
                sorted(ev.series.items()),
                network.dt,
                [(w.name, w.links) for w in network.inflows],
                sorted(t.orifice.name for t in network.controlled),
            )
        ).encode()
    )
    return h.hexdigest()[:16]


def perfect_forecast(network: Network, event: str, workdir: Path) -> InflowForecast:
    """The inflows w of ``event`` as an uncontrolled SWMM run records them (all orifices open).

    Row k is the mean flow of step k, [k dt, (k+1) dt), of every ``network.inflows`` entry (sum
    of its links). The link flows are sampled at every SWMM routing step (variable, at most the
    ROUTING_STEP), integrated with the trapezoid rule, and the cumulative volume is evaluated at
    the step boundaries; the mean is that volume over the step length (the last step may be
    shorter). Cached as ``workdir/cache/perfect-<network>-<event>-<key>.npz``, the key covering
    the .inp contents, the event and the inflow definitions.
    """
    workdir = Path(workdir)
    key = _forecast_key(network, event)
    cache = workdir / "cache" / f"perfect-{network.name}-{event}-{key}.npz"
    names = tuple(w.name for w in network.inflows)
    meta = {"event": event, "kind": "perfect", "network": network.name}
    if cache.is_file():
        try:
            with np.load(cache) as data:
                mean = np.array(data["mean"], dtype=float)
                dt = float(data["dt"])
            if mean.shape[1] == len(names) and dt == network.dt:
                return InflowForecast(names, mean, np.zeros_like(mean), dt, 0.0, meta)
        except (OSError, KeyError, ValueError, IndexError):
            pass  # unreadable or stale: recompute and replace
    mean = _record_perfect(network, event, workdir)
    cache.parent.mkdir(parents=True, exist_ok=True)
    tmp = cache.with_name(f"{cache.stem}.{os.getpid()}-{uuid.uuid4().hex[:8]}.tmp.npz")
    try:
        np.savez(tmp, mean=mean, dt=np.float64(network.dt))
        os.replace(tmp, cache)
    finally:
        tmp.unlink(missing_ok=True)
    return InflowForecast(names, mean, np.zeros_like(mean), network.dt, 0.0, meta)


def _record_perfect(network: Network, event: str, workdir: Path) -> np.ndarray:
    tag = f"{os.getpid()}-{uuid.uuid4().hex[:8]}"
    inp = write_event_copy(
        network.inp_path, workdir / f"{event}-perfect-{tag}.inp", network.event(event)
    )
    try:
        return record_uncontrolled(network, inp)
    finally:
        inp.unlink(missing_ok=True)
        inp.with_suffix(".rpt").unlink(missing_ok=True)


def record_uncontrolled(network: Network, inp: Path) -> np.ndarray:
    """Per-step mean inflows (steps, len(network.inflows)) of an uncontrolled run of ``inp``.

    All controlled orifices fully open (the static controller); the recording is the one
    :func:`perfect_forecast` documents. The .out is removed, the .rpt is left next to ``inp``.
    """
    from pyswmm.toolkitapi import LinkResults

    links = sorted({link for w in network.inflows for link in w.links})
    with _simulation(inp) as sim:
        tk = _tk()
        get, flow = tk.link_get_result, LinkResults.newFlow.value
        idx = [_index("LINK", name) for name in links]
        for name, s in StaticController(network).settings.items():
            tk.link_set_target_setting(_index("LINK", name), float(s))
        duration = _duration(sim)
        # one sample per routing step (about 10^6 for a year at 30 s): kept in a numpy buffer
        # that doubles when full, 8 bytes a value instead of a Python float in a list
        buf = np.empty((4096, len(idx) + 1))
        buf[0, 0] = 0.0
        buf[0, 1:] = [get(i, flow) for i in idx]
        n = 1
        while (elapsed := _routing_step()) is not None:
            if n == buf.shape[0]:
                buf = np.concatenate([buf, np.empty_like(buf)])
            buf[n, 0] = elapsed
            buf[n, 1:] = [get(i, flow) for i in idx]
            n += 1
        # the last step (the one that reached the end) reports 0 instead of its time
        row = [get(i, flow) for i in idx]
        if duration > buf[n - 1, 0] + 1e-6:
            if n == buf.shape[0]:
                buf = np.concatenate([buf, np.empty((1, buf.shape[1]))])
            buf[n, 0] = duration
            buf[n, 1:] = row
            n += 1
    t = buf[:n, 0].copy()
    if (np.diff(t) <= 0).any():
        raise SimulationError("SWMM's elapsed time did not increase while recording the forecast")
    q = buf[:n, 1:]  # (samples, links)
    seg = 0.5 * (q[1:] + q[:-1]) * np.diff(t)[:, None]  # trapezoid volume per routing step
    cum = np.concatenate([np.zeros((1, q.shape[1])), np.cumsum(seg, axis=0)])
    steps = int(math.ceil(duration / network.dt - 1e-9))
    edges = np.minimum(np.arange(steps + 1) * network.dt, duration)
    vol = np.stack([np.interp(edges, t, cum[:, j]) for j in range(q.shape[1])], axis=1)
    per_link = np.diff(vol, axis=0) / np.diff(edges)[:, None]  # mean flow per step and link
    col = {name: j for j, name in enumerate(links)}
    return np.stack(
        [per_link[:, [col[link] for link in w.links]].sum(axis=1) for w in network.inflows], axis=1
    )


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
    from pyswmm.toolkitapi import LinkResults, NodeResults

    wall0 = time.perf_counter()
    inp_path = Path(inp_path)
    w_names = [w.name for w in network.inflows]
    for fc, what in ((forecast, "forecast"), (actual, "actual")):
        if fc is not None and (list(fc.names) != w_names or fc.dt != network.dt or fc.t0 != 0.0):
            raise ValueError(
                f"{what} must cover inflows {w_names} on the network's grid "
                f"(dt={network.dt}, t0=0); got {list(fc.names)}, dt={fc.dt}, t0={fc.t0}"
            )
    dt = float(network.dt)
    tanks = network.tanks
    ctrl = network.controlled
    onames = [t.orifice.name for t in ctrl]
    n_t, n_c, n_w = len(tanks), len(ctrl), len(w_names)
    structures = network.structures()
    horizon = int(getattr(controller, "horizon", 1))
    zero = ForecastWindow(np.zeros((horizon, n_w)), np.zeros((horizon, n_w)))

    controller.reset()
    rpt = inp_path.with_suffix(".rpt")
    with _simulation(inp_path) as sim:
        tk = _tk()
        sim.step_advance(int(dt))
        duration = _duration(sim)
        n = max(1, int(math.ceil(duration / dt - 1e-9)))
        tank_idx = [_index("NODE", t.name) for t in tanks]
        ctrl_tank_idx = [tank_idx[network.tank_index[t.name]] for t in ctrl]
        orifice_idx = [_index("LINK", o) for o in onames]
        cso_idx = [_index("NODE", node) for node, _, _ in structures]
        wwtp_idx = _index("NODE", network.wwtp_outfall)
        # the tank balance gives the mean outflow only where the orifice is the only outlet
        balance_ok = np.array(
            [_single_outlet(li, ni) for li, ni in zip(orifice_idx, ctrl_tank_idx, strict=True)]
        )

        get_node, get_link = tk.node_get_result, tk.link_get_result
        node_stats, total_inflow = tk.node_get_stats, tk.node_get_total_inflow
        set_setting = tk.link_set_target_setting
        VOL, FLOW = NodeResults.newVolume.value, LinkResults.newFlow.value

        # Observations, one row per time k dt (row 0: the initial state), filled with one numpy
        # row assignment per step: tank volumes | orifice flows | cumulative inflow volume of
        # the controlled tanks | cumulative flooding volume of every overflow structure.
        n_s = len(structures)
        c_vol, c_flow, c_in, c_fl = 0, n_t, n_t + n_c, n_t + 2 * n_c
        obs = np.full((n + 1, c_fl + n_s), np.nan)
        probes = [(get_node, i, VOL) for i in tank_idx] + [(get_link, i, FLOW) for i in orifice_idx]

        def observe() -> list[float]:
            row = [f(i, what) for f, i, what in probes]
            row += [total_inflow(i) for i in ctrl_tank_idx]
            row += [node_stats(i).volFlooded for i in cso_idx]
            return row

        # per-step controller outputs, preallocated
        setting = np.full((n, n_c), np.nan)
        planned = np.full((n, n_c), np.nan)
        # the controller's one-step-ahead prediction per tank (MPC only; NaN when none)
        pred = {key: np.full((n, n_t), np.nan) for key in ("expected_V", "upper_V", "overflow")}
        fallback = np.zeros(n)
        fallbacks: list[str] = []
        w_mean = np.full((n, n_w), np.nan) if forecast is not None else np.zeros((n, n_w))
        w_std = np.full((n, n_w), np.nan) if forecast is not None else np.zeros((n, n_w))
        solve_time = [0.0] * n
        solved = [False] * n

        # InflowForecast.window() builds index arrays and copies (about 13 us a step); inside
        # the table plain slices of read-only copies give the same rows for about 1 us
        fast_until = 0
        if forecast is not None and type(forecast) is InflowForecast:
            f_mean, f_std = forecast.mean.copy(), forecast.std.copy()
            f_mean.flags.writeable = f_std.flags.writeable = False
            fast_until = forecast.steps - horizon + 1

        obs[0] = observe()
        ctrl_rng = range(n_c)
        last = [1.0] * n_c
        every = max(1, n // PROGRESS_CALLS)
        swmm_s = act_s = 0.0
        perf = time.perf_counter
        loop0 = perf()
        steps = 0
        running = True
        for k in range(n):
            t = k * dt
            if k < fast_until:  # rows k..k+H-1 as read-only views: same rows as window()
                win = ForecastWindow(f_mean[k : k + horizon], f_std[k : k + horizon])
            elif forecast is not None:
                win = forecast.window(k, horizon)  # past the end: persistence of the last row
            else:
                win = zero
            a0 = perf()
            action = controller.act(obs[k, :n_t].copy(), t, win)
            act_s += perf() - a0
            settings = action.settings
            for j in ctrl_rng:
                s = settings.get(onames[j], last[j])
                if not 0.0 <= s <= 1.0:
                    if s != s:
                        raise ValueError(
                            f"{controller.name}: setting of {onames[j]} is NaN at t={t}"
                        )
                    s = 1.0 if s > 1.0 else 0.0
                set_setting(orifice_idx[j], s)
                last[j] = s
            setting[k] = last
            plan = action.planned_flow
            if plan is not None:
                planned[k] = [plan.get(o, math.nan) for o in onames]
            solve_time[k] = action.solve_time
            solved[k] = action.solved
            if action.info:
                for key, arr in pred.items():
                    if key in action.info:
                        arr[k] = action.info[key]
            if action.status.startswith("fallback"):
                fallback[k] = 1.0
                fallbacks.append(f"fallback at step {k} (t = {t:.0f} s): {action.status}")
            if forecast is not None:
                w_mean[k] = win.mean[0]
                w_std[k] = win.std[0]

            s0 = perf()
            running = _advance(sim)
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
            running = _advance(sim)
            drained += 1

        flooding = {name: node_stats(i).volFlooded for i, name in enumerate(_all_nodes())}
        wwtp = total_inflow(wwtp_idx)
    report = read_report(rpt)
    if report.errors:
        raise SimulationError(f"SWMM reported errors for {inp_path}: " + "; ".join(report.errors))
    if progress is not None:
        progress(duration, duration)

    # --- traces
    m = steps
    obs = obs[: m + 1]
    step_len = np.minimum(dt, duration - np.arange(m) * dt)[:, None]
    vol = obs[:, c_vol : c_vol + n_t]
    cum_flood = obs[:, c_fl : c_fl + n_s]
    struct_pos = {node: c for c, (node, _, _) in enumerate(structures)}
    ctrl_pos = [network.tank_index[t.name] for t in ctrl]
    # mean orifice flow over the step from the tank balance: inflow - flooding - storage change
    mean_out = (
        np.diff(obs[:, c_in : c_in + n_c], axis=0)
        - np.diff(cum_flood[:, [struct_pos[t.name] for t in ctrl]], axis=0)
        - np.diff(vol[:, ctrl_pos], axis=0)
    ) / step_len
    mean_out[:, ~balance_ok] = np.nan
    cso_rate = np.diff(cum_flood, axis=0) / step_len  # mean flooding rate over the step
    traces: dict[str, np.ndarray] = {"time": np.arange(m) * dt}
    for i, tank in enumerate(tanks):
        traces[f"V_{tank.name}"] = vol[:m, i].copy()
    for j, o in enumerate(onames):
        traces[f"setting_{o}"] = setting[:m, j].copy()
        traces[f"planned_{o}"] = planned[:m, j].copy()
        traces[f"realized_{o}"] = obs[1:, c_flow + j].copy()
        traces[f"realized_mean_{o}"] = mean_out[:, j].copy()
    for c, (_, label, _) in enumerate(structures):
        traces[f"cso_{label}"] = cso_rate[:, c].copy()
    actual_rows = (
        actual.mean[np.clip(np.arange(m), 0, actual.steps - 1)]
        if actual is not None
        else np.full((m, n_w), np.nan)
    )
    for j, w in enumerate(w_names):
        traces[f"w_mean_{w}"] = w_mean[:m, j].copy()
        traces[f"w_std_{w}"] = w_std[:m, j].copy()
        traces[f"w_actual_{w}"] = actual_rows[:, j].copy()
    traces["solve_time"] = np.array(solve_time[:m], dtype=float)
    traces["solved"] = np.array(solved[:m], dtype=float)
    traces["fallback"] = fallback[:m].copy()
    if controller.name in ("mpc", "ccmpc"):
        for i, tank in enumerate(tanks):
            traces[f"pred_V_{tank.name}"] = pred["expected_V"][:m, i].copy()
            traces[f"pred_upper_{tank.name}"] = pred["upper_V"][:m, i].copy()
            traces[f"pred_cso_{tank.name}"] = pred["overflow"][:m, i].copy()

    continuity = dict(report.continuity)
    if report.runoff_continuity_error_pct is not None:
        continuity["runoff_continuity_error_pct"] = report.runoff_continuity_error_pct
    kpis = compute_kpis(network, flooding, wwtp, continuity)
    solver_s = float(traces["solve_time"].sum())
    wall_s = time.perf_counter() - wall0
    timings = {
        "wall_s": wall_s,
        "solver_s": solver_s,
        "swmm_s": swmm_s,
        "steps": float(m),
        "solves": float(traces["solved"].sum()),
        "controller_s": act_s,
        "loop_s": loop_s,
        "overhead_us_per_step": (loop_s - swmm_s - act_s) / max(m, 1) * 1e6,
        "fallbacks": float(len(fallbacks)),
    }
    warnings = list(report.warnings) + fallbacks
    if drained:
        warnings.append(f"simulation ran {drained} steps past the control horizon of {n} steps")
    params = {"network": network.name, "controller": controller.name, "inp": str(inp_path)}
    return SimulationResult(params, kpis, traces, timings, warnings)


# --------------------------------------------------------------------------------------------
# Experiments


@functools.lru_cache(maxsize=8)
def _network(name: str) -> Network:
    """Networks are immutable; parsing the .inp takes a few tenths of a second, so load once."""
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
    network = _network(params.network)
    params.validate(network)
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    actual = perfect_forecast(network, params.event, workdir)
    if forecast is not None and params.controller in ("mpc", "ccmpc"):
        pass
    elif params.controller == "mpc" and params.seed is not None:
        # the same seeded draw of the expectation as CC-MPC, without the deviation
        drawn = synthetic(
            actual, scale=params.scale, offset=params.offset, bound=params.bound, seed=params.seed
        )
        forecast = InflowForecast(
            drawn.names, drawn.mean, np.zeros_like(drawn.std), drawn.dt, drawn.t0, drawn.meta
        )
    elif params.controller == "mpc":
        forecast = synthetic(
            actual, scale=params.scale, offset=params.offset, bound=0.0
        )
    elif params.controller == "ccmpc":
        forecast = synthetic(
            actual,
            scale=params.scale,
            offset=params.offset,
            bound=params.bound,
            seed=params.seed,
        )
    else:
        forecast = None
    controller = make_controller(
        params.controller,
        network,
        horizon=params.horizon,
        gamma=params.gamma,
        outflow_limit=params.outflow_limit,
    )
    tag = f"{params.controller}-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    inp = write_event_copy(
        network.inp_path, workdir / f"{params.event}-{tag}.inp", network.event(params.event)
    )
    setup_s = time.perf_counter() - wall0
    try:
        result = closed_loop(network, controller, inp, forecast, actual=actual, progress=progress)
    finally:
        if not keep_files:
            inp.unlink(missing_ok=True)
            inp.with_suffix(".rpt").unlink(missing_ok=True)
    result.params = params.to_dict()
    result.timings["setup_s"] = setup_s
    result.timings["wall_s"] = time.perf_counter() - wall0
    return result


def _child(params: dict[str, Any], workdir: str, q: Any, with_progress: bool) -> None:
    try:
        cb = (lambda done, total: q.put(("progress", done, total))) if with_progress else None
        result = run(RunParams.from_dict(params), Path(workdir), cb)
        q.put(("result", result))
    except BaseException as exc:  # report everything, including KeyboardInterrupt
        tb = traceback.format_exc()
        try:
            payload: Any = pickle.dumps(exc)
            pickle.loads(payload)
        except Exception:
            payload = None
        q.put(("error", payload, f"{type(exc).__name__}: {exc}", tb))


class ChildError(RuntimeError):
    """The child's exception could not be re-created in the parent."""


def run_isolated(
    params: RunParams, workdir: Path, progress: Progress | None = None
) -> SimulationResult:
    """:func:`run` in a fresh child process ('spawn'): SWMM's global state stays out of this one.

    Progress calls are forwarded from the child; an exception in the child is re-raised here
    (same type and message when it can be pickled, else :class:`ChildError`), with the child's
    traceback attached as its ``__cause__`` text.
    """
    wall0 = time.perf_counter()
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    proc = ctx.Process(
        target=_child, args=(params.to_dict(), str(workdir), q, progress is not None), daemon=True
    )
    proc.start()
    try:
        while True:
            try:
                msg = q.get(timeout=0.2)
            except queue.Empty:
                if not proc.is_alive():
                    try:
                        msg = q.get(timeout=1.0)
                    except queue.Empty:
                        raise SimulationError(
                            f"child process for {params} exited with code {proc.exitcode} "
                            "without a result"
                        ) from None
                else:
                    continue
            kind = msg[0]
            if kind == "progress":
                if progress is not None:
                    progress(msg[1], msg[2])
            elif kind == "result":
                result: SimulationResult = msg[1]
                result.timings["isolated_wall_s"] = time.perf_counter() - wall0
                return result
            else:
                _, payload, text, tb = msg
                exc = pickle.loads(payload) if payload is not None else ChildError(text)
                raise exc from ChildError(f"in the child process:\n{tb}")
    finally:
        proc.join(timeout=5.0)
        if proc.is_alive():
            proc.terminate()
            proc.join()
        q.close()
