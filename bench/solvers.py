"""QP solver benchmark on realistic MPC / CC-MPC inputs recorded in a closed loop.

1. Record: a closed loop of the event (default oct2005) with the default controller (horizon 24)
   whose ``problem.solve`` is wrapped to record what the controller passes it at every solve:
   x0 (tank volumes and the controller's delay cells), var_x0, u_prev and the step index.
   Forecast windows for any horizon N are the rows k..k+N-1 of the same forecast table
   (``InflowForecast.window``), exactly what a horizon-N controller in that state is given; the
   recorded 24-row window is checked against it.
2. Sample: a seeded subset of the recorded states per horizon, all wet ones first (see
   :func:`wet_states`), topped up with dry ones.
3. Solve each sampled state, in time order, with every solver configuration and with the tight
   reference (``MPCSettings(solver="clarabel", cost_scale=1.0, eps=1e-10)``); for N = 24 also with
   the CVXPY formulation (:func:`solver.reference.solve_reference`) on a smaller subset.

Prints Markdown tables (``--out FILE`` writes them too). Run from the repository root::

    python bench/solvers.py            # default sizes, 4-8 minutes on 2 cores
    python bench/solvers.py --quick    # a minute or so
"""

from __future__ import annotations

import argparse
import math
import sys
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from _common import (
    EventData,
    event_data,
    fmt,
    fmt_sci,
    machine_info,
    markdown_table,
    median,
    p95,
    work_directory,
)

from solver.controllers import CONTROLLERS, MPCController, controllers_where
from solver.inp import write_event_copy
from solver.qp import Backend, MPCProblem, MPCSettings, OsqpBackend, Plan
from solver.reference import solve_reference
from solver.simulation import closed_loop

TOL = 1e-4  # the relative objective error a solver must stay below
OSQP_MAX_ITER = 4000
WET_INFLOW_FACTOR = 1.5  # inflow above 1.5x the dry-weather daily peak
WET_TANK_FILL = 0.10  # tank more than 10 % of its volume above its dry-weather fill
OPTIMIZERS = controllers_where(optimizer=True)  # the controllers with a QP: mpc, ccmpc
DEFAULT_STATES = "300,150,75"  # per controller, for N = 24, 48, 96
DEFAULT_OSQP_STATES = "60,30,15"  # OSQP hits its iteration cap: few states show it
DEFAULT_CVXPY_STATES = 20  # per controller; CVXPY rebuilds the problem (seconds per call)
GAMMA = 0.9  # RunParams default
#: MPCSettings fields shared by the recording controller, every configuration, the reference and
#: the CVXPY formulation (set from the command line; empty = the project's defaults)
OPTIONS: dict[str, Any] = {}


def settings(controller: str, **fields: Any) -> MPCSettings:
    """The benchmark's settings for ``controller`` (mpc or ccmpc) with ``fields`` changed."""
    chance = CONTROLLERS[controller].chance_constrained
    return MPCSettings(chance=chance, **{**OPTIONS, **fields})


# ------------------------------------------------------------------------------ configurations
OSQP_DEFAULT_ITER = OsqpBackend().max_iter


def capped_osqp(max_iter: int) -> Callable[[MPCSettings], Backend]:
    """OSQP with the project's settings, its iteration limit lowered to keep the run bounded."""

    def make(s: MPCSettings) -> Backend:
        return OsqpBackend(eps_abs=s.eps, eps_rel=s.eps, max_iter=min(OSQP_DEFAULT_ITER, max_iter))

    return make


@dataclass(frozen=True)
class Config:
    key: str
    fields: dict[str, Any]  # MPCSettings fields that differ from the benchmark's
    backend: Callable[[MPCSettings], Backend] | None = None  # None: the solver's defaults
    limited: bool = False  # run on the smaller --osqp-states subset only

    def build(self, model: Any, horizon: int, controller: str) -> MPCProblem:
        s = settings(controller, horizon=horizon, gamma=GAMMA, **self.fields)
        return MPCProblem(model, s, backend=None if self.backend is None else self.backend(s))

    @staticmethod
    def label(p: MPCProblem) -> str:
        s = p.settings
        text = f"{s.solver} eps={s.eps:g} scale={p.cost_scale:g}"
        if isinstance(p.backend, OsqpBackend) and p.backend.max_iter < OSQP_DEFAULT_ITER:
            text += f" iter<={p.backend.max_iter}"
        return text + (f" +{p.retry_solver} retry" if p.retry_solver else "")


NO_RETRY: dict[str, Any] = {"retry_solver": None}


def configs(osqp_max_iter: int) -> list[Config]:
    """The project default (with its retry), each solver on its own, OSQP capped."""
    capped = capped_osqp(osqp_max_iter)
    return [
        Config("piqp", dict(solver="piqp")),
        Config("piqp-alone", dict(solver="piqp", **NO_RETRY)),
        Config("clarabel", dict(solver="clarabel", **NO_RETRY)),
        Config("clarabel-tight", dict(solver="clarabel", cost_scale=1.0, eps=1e-9, **NO_RETRY)),
        Config("osqp", dict(solver="osqp", **NO_RETRY), capped, limited=True),
        Config("osqp-1e-3", dict(solver="osqp", eps=1e-3, **NO_RETRY), capped, limited=True),
    ]


REFERENCE = Config("reference", dict(solver="clarabel", cost_scale=1.0, eps=1e-10, **NO_RETRY))


# ------------------------------------------------------------------------------ recording
@dataclass
class Record:
    k: int  # control step
    x0: np.ndarray
    var_x0: np.ndarray
    u_prev: np.ndarray
    w_mean: np.ndarray  # the window the controller passed (its own horizon)
    w_std: np.ndarray


@dataclass
class Recording:
    controller: str
    steps: int
    records: list[Record]
    fills: np.ndarray  # (steps, nt) tank fill (volume / max volume) at every step
    wall_s: float
    skip: str  # how the controller's skip rule was set


class RecordingController(MPCController):
    """The project's MPCController; its problem's ``solve`` records its inputs first."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.records: list[Record] = []
        self._k = 0
        inner = self.problem.solve

        def recording_solve(
            x0: np.ndarray,
            w_mean: np.ndarray,
            w_std: np.ndarray | None = None,
            var_x0: np.ndarray | None = None,
            u_prev: np.ndarray | None = None,
        ) -> Plan:
            nx, nu = self.model.nx, self.model.nu
            self.records.append(
                Record(
                    self._k,
                    np.array(x0, dtype=float),
                    np.zeros(nx) if var_x0 is None else np.array(var_x0, dtype=float),
                    np.zeros(nu) if u_prev is None else np.array(u_prev, dtype=float),
                    np.array(w_mean, dtype=float),
                    np.zeros_like(w_mean) if w_std is None else np.array(w_std, dtype=float),
                )
            )
            return inner(x0, w_mean, w_std, var_x0, u_prev)

        self.problem.solve = recording_solve  # type: ignore[method-assign]

    def act(self, volumes: np.ndarray, t: float, forecast: Any) -> Any:
        self._k = int(round(t / self.model.dt))
        return super().act(volumes, t, forecast)


def record(data: EventData, controller: str, workdir: Path, every_step: bool) -> Recording:
    net = data.network
    if every_step:
        s = settings(controller, skip_fill=0.0)
        skip = "skip rule off (skip_fill=0): every step solved"
    else:
        s = settings(controller)
        skip = "controller default (skip rule on)"
    ctl = RecordingController(net, s)
    inp = write_event_copy(
        net.inp_path, workdir / f"{data.event}-record-{controller}.inp", net.event(data.event)
    )
    try:
        res = closed_loop(net, ctl, inp, data.forecasts[controller], actual=data.actual)
    finally:
        inp.unlink(missing_ok=True)
        inp.with_suffix(".rpt").unlink(missing_ok=True)
    vmax = np.array([t.max_volume for t in net.tanks])
    fills = np.column_stack([res.traces[f"V_{t.name}"] for t in net.tanks]) / vmax
    fc = data.forecasts[controller]
    for r in ctl.records:  # the windows a horizon-N controller gets are rows k..k+N-1
        w = fc.window(r.k, r.w_mean.shape[0])
        if not (np.array_equal(w.mean, r.w_mean) and np.array_equal(w.std, r.w_std)):
            raise RuntimeError(f"recorded window at step {r.k} differs from forecast.window")
    return Recording(controller, fills.shape[0], ctl.records, fills, res.timings["wall_s"], skip)


# ------------------------------------------------------------------------------ sampling
def daily_min(x: np.ndarray, steps_per_day: int, skip_first_day: bool) -> np.ndarray:
    """Per time of day (row k mod steps_per_day), the lowest value over the event's days."""
    out = np.full((steps_per_day, x.shape[1]), np.inf)
    first = steps_per_day if skip_first_day and x.shape[0] >= 2 * steps_per_day else 0
    for k in range(first, x.shape[0]):
        out[k % steps_per_day] = np.minimum(out[k % steps_per_day], x[k])
    return np.where(np.isfinite(out), out, 0.0)


def wet_states(data: EventData, rec: Recording, window: int) -> np.ndarray:
    """Per record: True when the state is "wet".

    Wet: any forecast inflow in the next ``window`` steps above 1.5 times its dry-weather daily
    peak, or any tank more than 10 % of its volume above its dry-weather fill at that time of day.
    Dry weather per time of day is the lowest value over the event's days (for the tanks without
    the first day, when they start empty).
    """
    per_day = int(round(86400 / data.network.dt))
    dwf_peak = daily_min(data.actual.mean, per_day, False).max(axis=0)
    dry_fill = daily_min(rec.fills, per_day, True)
    fc = data.forecasts[rec.controller]
    wet = np.zeros(len(rec.records), dtype=bool)
    for i, r in enumerate(rec.records):
        rain = (fc.window(r.k, window).mean > WET_INFLOW_FACTOR * dwf_peak).any()
        full = (rec.fills[r.k] > dry_fill[r.k % per_day] + WET_TANK_FILL).any()
        wet[i] = rain or full
    return wet


def sample(wet: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """Indices (sorted, i.e. in time order) of ``n`` states: all wet ones if they fit, the rest
    dry; with more wet states than that, a random 80 % wet and 20 % dry (as many as there are)."""
    wet_i, dry_i = np.flatnonzero(wet), np.flatnonzero(~wet)
    n_dry = max(n - wet_i.size, min(dry_i.size, n // 5))
    n_dry = min(n_dry, dry_i.size)
    n_wet = min(n - n_dry, wet_i.size)
    picks = [rng.choice(wet_i, n_wet, replace=False), rng.choice(dry_i, n_dry, replace=False)]
    return np.sort(np.concatenate(picks))


# ------------------------------------------------------------------------------ measuring
@dataclass
class Row:
    horizon: int
    controller: str
    label: str
    key: str
    solve: list[float] = field(default_factory=list)  # Plan.solve_time, s
    wall: list[float] = field(default_factory=list)  # solve() incl. vector assembly, s
    iters: list[float] = field(default_factory=list)
    objective: dict[int, float] = field(default_factory=dict)  # record index -> f
    error: list[float] = field(default_factory=list)  # vs the tight reference
    violation: list[float] = field(default_factory=list)
    failures: int = 0
    retried: int = 0  # solved by MPCProblem's retry solver after the first one failed
    statuses: dict[str, int] = field(default_factory=dict)  # status of each failure
    states: int = 0
    wet: int = 0


def rel_error(f: float, ref: float) -> float:
    if not (math.isfinite(f) and math.isfinite(ref)):
        return math.nan
    return abs(f - ref) / max(1.0, abs(ref))


def timed_solve(p: MPCProblem, r: Record, mean: np.ndarray, std: np.ndarray) -> tuple[Plan, float]:
    t0 = time.perf_counter()
    plan = p.solve(r.x0, mean, std, r.var_x0, r.u_prev)
    return plan, time.perf_counter() - t0


def bench_horizon(
    data: EventData,
    rec: Recording,
    picks: np.ndarray,
    wet: np.ndarray,
    horizon: int,
    cfgs: list[Config],
    limited: np.ndarray,
) -> list[Row]:
    """Every configuration on ``picks`` (the ``limited`` ones on the subset ``limited``)."""
    from solver.model import build_model

    model = build_model(data.network)
    fc = data.forecasts[rec.controller]
    ref_p = REFERENCE.build(model, horizon, rec.controller)
    problems = [c.build(model, horizon, rec.controller) for c in cfgs]
    rows = [
        Row(horizon, rec.controller, Config.label(p), c.key)
        for c, p in zip(cfgs, problems, strict=True)
    ]
    ref_row = Row(horizon, rec.controller, "reference: " + Config.label(ref_p), "reference")
    small = {int(i) for i in limited}
    for i in picks:
        r = rec.records[i]
        w = fc.window(r.k, horizon)
        ref, ref_wall = timed_solve(ref_p, r, w.mean, w.std)
        f_ref = ref.objective if ref.ok else math.nan
        qp, _ = ref_p.data(r.x0, w.mean, w.std, r.var_x0, r.u_prev)
        runs = [(ref_row, ref, ref_wall)] + [
            (row, *timed_solve(p, r, w.mean, w.std))
            for row, p, c in zip(rows, problems, cfgs, strict=True)
            if not c.limited or int(i) in small
        ]
        for row, plan, wall in runs:
            row.states += 1
            row.wet += int(wet[i])
            row.solve.append(plan.solve_time)
            row.wall.append(wall)
            row.iters.append(plan.iterations)
            row.objective[int(i)] = plan.objective
            row.retried += int(plan.retried)
            if not plan.ok:
                row.failures += 1
                row.statuses[plan.status] = row.statuses.get(plan.status, 0) + 1
            row.error.append(rel_error(plan.objective, f_ref) if row is not ref_row else 0.0)
            if plan.z is not None:
                row.violation.append(qp.violation(plan.z))
    return [ref_row] + rows


@dataclass
class CvxpyRow:
    controller: str
    label: str
    errors: list[float] = field(default_factory=list)
    below: int = 0  # states where the objective is below CVXPY's by more than 1e-6 (relative)


def bench_cvxpy(
    data: EventData,
    rec: Recording,
    rows: list[Row],
    subset: np.ndarray,
) -> tuple[list[CvxpyRow], list[float], list[str]]:
    """CVXPY reference (rebuilt and solved per call, PIQP through CVXPY) at N = 24."""
    from solver.model import build_model

    model = build_model(data.network)
    chance = CONTROLLERS[rec.controller].chance_constrained
    fc = data.forecasts[rec.controller]
    limit = settings(rec.controller).outflow_limit  # the same bound
    out = [CvxpyRow(rec.controller, row.label) for row in rows]
    times: list[float] = []
    statuses: list[str] = []
    for i in subset:
        r = rec.records[i]
        w = fc.window(r.k, 24)
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ref = solve_reference(
                model,
                r.x0,
                w.mean,
                w.std,
                r.var_x0,
                r.u_prev,
                chance=chance,
                gamma=GAMMA,
                outflow_limit=limit,
            )
        times.append(time.perf_counter() - t0)
        statuses.append(ref.status)
        f_ref = ref.objective if ref.status == "optimal" else math.nan
        for c, row in zip(out, rows, strict=True):
            if int(i) in row.objective:
                f = row.objective[int(i)]
                c.errors.append(rel_error(f, f_ref))
                c.below += int(f < f_ref - 1e-6 * max(1.0, abs(f_ref)))
    return out, times, statuses


# ------------------------------------------------------------------------------ report
def count_above(x: list[float], tol: float) -> int:
    a = np.asarray(x, dtype=float)
    return int((~np.isfinite(a) | (a > tol)).sum())


def main_table(rows: list[Row]) -> str:
    headers = [
        "N",
        "ctrl",
        "solver",
        "states (wet)",
        "solve med ms",
        "solve p95 ms",
        "solve() med ms",
        "solve() p95 ms",
        "iters med",
        "us/iter",
        "rel err med",
        "rel err max",
        f"> {TOL:g}",
        "max viol",
        "fail",
        "retried",
    ]
    body = []
    for r in rows:
        ref = r.key == "reference"
        per_iter = np.asarray(r.solve) / np.maximum(np.asarray(r.iters), 1)
        body.append(
            [
                str(r.horizon),
                r.controller,
                r.label,
                f"{r.states} ({r.wet})",
                fmt(median(r.solve) * 1e3),
                fmt(p95(r.solve) * 1e3),
                fmt(median(r.wall) * 1e3),
                fmt(p95(r.wall) * 1e3),
                fmt(median(r.iters), 0),
                fmt(median(per_iter) * 1e6, 0),
                "-" if ref else fmt_sci(median(r.error)),
                "-" if ref else fmt_sci(float(np.nanmax(r.error)) if r.error else math.nan),
                "-" if ref else str(count_above(r.error, TOL)),
                fmt_sci(max(r.violation, default=math.nan)),
                str(r.failures),
                str(r.retried),
            ]
        )
    return markdown_table(headers, body, right=3)


def verdicts(rows: list[Row]) -> list[str]:
    """Per N and controller: the fastest configuration with no failure and every error below
    TOL, and the fastest with no failure and at least 99 % of its errors below TOL."""
    lines = []
    groups: dict[tuple[int, str], list[Row]] = {}
    for r in rows:
        if r.key != "reference":
            groups.setdefault((r.horizon, r.controller), []).append(r)

    def fastest(rs: list[Row]) -> str:
        if not rs:
            return "none"
        best = min(rs, key=lambda r: median(r.solve))
        return f"**{best.label}** ({median(best.solve) * 1e3:.2f} ms median)"

    for (n, ctrl), rs in groups.items():
        ok = [r for r in rs if r.failures == 0]
        every = [r for r in ok if count_above(r.error, TOL) == 0]
        most = [r for r in ok if count_above(r.error, TOL) <= 0.01 * len(r.error)]
        lines.append(
            f"- N={n} {ctrl}: fastest overall {fastest(rs)}; with no failure and every error "
            f"< {TOL:g}: {fastest(every)}; with no failure and 99 % of errors < {TOL:g}: "
            f"{fastest(most)}"
        )
    return lines


def outflow_limit() -> str:
    """The outflow bound the benchmarked problems use."""
    return MPCSettings(**OPTIONS).outflow_limit


def qp_size(data: EventData, controller: str, horizon: int) -> list[str]:
    """Variables, equalities, inequalities (rows of G), finite bounds and nonzeros of the QP."""
    from solver.model import build_model

    p = MPCProblem(build_model(data.network), settings(controller, horizon=horizon))
    bounds = int(np.isfinite(p.lb0).sum() + np.isfinite(p.ub0).sum())
    nnz = p.P.nnz + p.Aeq.nnz + p.G.nnz
    return [
        str(horizon),
        controller,
        str(p.nz),
        str(p.Aeq.shape[0]),
        str(p.G.shape[0]),
        str(bounds),
        str(nnz),
    ]


def failure_notes(rows: list[Row]) -> list[str]:
    notes = []
    for r in rows:
        if r.statuses:
            what = ", ".join(f"{n}x {st}" for st, n in sorted(r.statuses.items()))
            notes.append(f"- failures, N={r.horizon} {r.controller} {r.label}: {what}")
    return notes


def parse_ints(text: str) -> list[int]:
    return [int(x) for x in text.split(",") if x.strip()]


def per_horizon(text: str, horizons: list[int]) -> list[int]:
    """One count per horizon from "a" or "a,b,c" (the last one repeated if short)."""
    counts = parse_ints(text)
    return (counts + [counts[-1]] * len(horizons))[: len(horizons)]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--event", default="oct2005")
    ap.add_argument("--horizons", default="24,48,96", help="comma-separated N")
    ap.add_argument(
        "--states",
        default=DEFAULT_STATES,
        help="sampled states per controller and horizon (one number, or one per horizon)",
    )
    ap.add_argument(
        "--osqp-states",
        default=DEFAULT_OSQP_STATES,
        help="OSQP runs on this many of them (one number, or one per horizon)",
    )
    ap.add_argument(
        "--cvxpy-states",
        type=int,
        default=DEFAULT_CVXPY_STATES,
        help="states per controller for the CVXPY reference at N=24",
    )
    ap.add_argument("--controllers", default=",".join(OPTIMIZERS))
    ap.add_argument("--osqp-max-iter", type=int, default=OSQP_MAX_ITER)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--outflow-limit",
        choices=("linear", "orifice"),
        default=None,
        help="MPC outflow bound (default: the project's)",
    )
    ap.add_argument(
        "--every-step", action="store_true", help="record with the skip rule off (skip_fill=0)"
    )
    ap.add_argument(
        "--quick", action="store_true", help="few states: 40,20,10 (OSQP 10,5,3; CVXPY 5)"
    )
    ap.add_argument("--workdir", default=None, help="kept if given; default a temporary one")
    ap.add_argument("--out", default=None, help="also write the tables as Markdown to FILE")
    args = ap.parse_args(argv)

    t_start = time.perf_counter()
    horizons = parse_ints(args.horizons)
    if args.quick:
        args.states, args.osqp_states, args.cvxpy_states = "40,20,10", "10,5,3", 5
    counts = per_horizon(args.states, horizons)
    osqp_counts = per_horizon(args.osqp_states, horizons)
    cvx_n = args.cvxpy_states
    controllers = [c for c in args.controllers.split(",") if c]
    if args.outflow_limit:
        OPTIONS["outflow_limit"] = args.outflow_limit
    cfgs = configs(args.osqp_max_iter)
    out: list[str] = ["## Solver benchmark", "", *[f"- {ln}" for ln in machine_info()]]
    cmd = " ".join(["python bench/solvers.py", *(sys.argv[1:] if argv is None else argv)])
    out.append(f"- command: `{cmd}`")
    rows: list[Row] = []
    cvx_rows: list[CvxpyRow] = []
    cvx_time: dict[str, tuple[list[float], list[str]]] = {}
    sample_rows: list[list[str]] = []
    size_rows: list[list[str]] = []
    with work_directory(args.workdir) as wd:
        data = event_data(args.event, wd)
        for ctrl in controllers:
            rec = record(data, ctrl, wd, args.every_step)
            wet = wet_states(data, rec, max(horizons))
            print(
                f"{ctrl}: recorded {len(rec.records)} solves in {rec.steps} steps "
                f"({rec.skip}); {int(wet.sum())} wet, {int((~wet).sum())} dry; "
                f"closed loop {rec.wall_s:.1f} s",
                flush=True,
            )
            rng = np.random.default_rng(args.seed)
            picks_24: np.ndarray | None = None
            per_n = []
            limited_24 = np.zeros(0, dtype=int)
            rows_24: list[Row] = []
            for n, count, n_osqp in zip(horizons, counts, osqp_counts, strict=True):
                picks = sample(wet, count, rng)
                limited = np.sort(rng.choice(picks, min(n_osqp, picks.size), replace=False))
                t0 = time.perf_counter()
                hrows = bench_horizon(data, rec, picks, wet, n, cfgs, limited)
                rows += hrows
                size_rows.append(qp_size(data, ctrl, n))
                per_n.append(f"N={n}: {picks.size} ({int(wet[picks].sum())} wet)")
                print(f"  N={n}: {picks.size} states, {time.perf_counter() - t0:.0f} s", flush=True)
                if n == 24:
                    picks_24, limited_24, rows_24 = picks, limited, hrows
            if picks_24 is not None and cvx_n > 0:
                # from the OSQP subset first, so that every configuration has errors against it
                pool = limited_24 if limited_24.size >= cvx_n else picks_24
                sub = np.sort(rng.choice(pool, min(cvx_n, pool.size), replace=False))
                t0 = time.perf_counter()
                c_rows, times, statuses = bench_cvxpy(data, rec, rows_24, sub)
                cvx_rows += c_rows
                cvx_time[ctrl] = (times, statuses)
                print(f"  CVXPY: {sub.size} states, {time.perf_counter() - t0:.0f} s", flush=True)
            sample_rows.append(
                [
                    ctrl,
                    str(rec.steps),
                    str(len(rec.records)),
                    str(int(wet.sum())),
                    str(int((~wet).sum())),
                    "; ".join(per_n),
                    rec.skip,
                ]
            )
    out += [
        f"- event: {args.event}; states recorded in a closed loop of the default controller "
        f"(horizon 24, gamma {GAMMA}); outflow bound {outflow_limit()}; OSQP capped at "
        f"{args.osqp_max_iter} iterations",
        "",
        "### Recorded states",
        "",
        markdown_table(
            ["ctrl", "steps", "solves recorded", "wet", "dry", "sampled", "skip rule"],
            sample_rows,
        ),
        "",
        "Wet: a forecast inflow in the next "
        f"{max(horizons)} steps above {WET_INFLOW_FACTOR:g}x its dry-weather daily peak, or a "
        f"tank more than {WET_TANK_FILL:.0%} of its volume above its dry-weather fill at that "
        "time of day (dry weather: the lowest value at that time of day over the event's days).",
        "",
        "### QP sizes",
        "",
        markdown_table(
            ["N", "ctrl", "variables", "equalities", "inequalities", "bounds", "nonzeros"],
            size_rows,
            right=2,
        ),
        "",
        "### Solve time and accuracy against the tight reference",
        "",
        "`solve` = Plan.solve_time (the solver call only); `solve()` = wall time of "
        "MPCProblem.solve (vector assembly + solver + plan). rel err = |f - f_ref| / "
        "max(1, |f_ref|) against the tight reference; max viol = largest constraint violation "
        "of the returned point (scaled units, m3/s); fail = status not solved.",
        "",
        main_table(rows),
        "",
        *verdicts(rows),
        "",
        *failure_notes(rows),
    ]
    if cvx_rows:
        body = []
        for ctrl, (times, statuses) in cvx_time.items():
            n_opt = sum(s == "optimal" for s in statuses)
            body.append(
                [
                    ctrl,
                    "CVXPY solve_reference (PIQP via CVXPY, rebuilt per call)",
                    f"{len(times)} ({n_opt} optimal)",
                    fmt(median(times) * 1e3, 0),
                    fmt(p95(times) * 1e3, 0),
                    "-",
                    "-",
                    "-",
                    "-",
                ]
            )
            for c in cvx_rows:
                if c.controller == ctrl:
                    body.append(
                        [
                            ctrl,
                            c.label,
                            str(len(c.errors)),
                            "",
                            "",
                            fmt_sci(median(c.errors)),
                            fmt_sci(float(np.nanmax(c.errors)) if c.errors else math.nan),
                            str(count_above(c.errors, TOL)),
                            str(c.below),
                        ]
                    )
        out += [
            "",
            "### N = 24 against the CVXPY reference",
            "",
            markdown_table(
                [
                    "ctrl",
                    "solver",
                    "states",
                    "time med ms",
                    "time p95 ms",
                    "rel err med",
                    "rel err max",
                    f"> {TOL:g}",
                    "below CVXPY",
                ],
                body,
                right=2,
            ),
            "",
            "below CVXPY: states where the objective is lower than CVXPY's by more than 1e-6 "
            "(relative): either CVXPY stopped above the optimum or the point is less feasible "
            "(see max viol above).",
        ]
    out += ["", f"Total run time: {time.perf_counter() - t_start:.0f} s"]
    text = "\n".join(out) + "\n"
    print()
    print(text)
    if args.out:
        Path(args.out).write_text(text, encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
