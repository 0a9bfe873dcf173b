"""QP solver benchmark on realistic MPC / CC-MPC inputs recorded in a closed loop.

1. Record (bench/qp_states.py): a closed loop of the event (default oct2005) with the default
   controller (horizon 24) whose ``problem.solve`` records what the controller passes it:
   x0 (tank volumes and the controller's delay cells), var_x0, u_prev and the step index.
   Forecast windows for any horizon N are the rows k..k+N-1 of the same forecast table
   (``InflowForecast.window``), exactly what a horizon-N controller in that state is given; the
   recorded 24-row window is checked against it.
2. Sample: a seeded subset of the recorded states per horizon, all wet ones first (see
   :func:`wet_states`), topped up with dry ones.
3. Audit each sampled state (:class:`solver.qp.audit.Auditor`: the best point with violation
   <= 1e-12 and a rigorous lower bound from LP duals), then solve it, in time order, with every
   solver configuration (one problem per configuration for the whole sweep, so HiGHS keeps its
   basis from state to state as in the closed loop); for N = 24 also with the CVXPY formulation
   (:func:`solver.qp.reference.solve_reference`) on a smaller subset.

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
from importlib import metadata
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
from qp_states import (
    GAMMA,
    OPTIONS,
    WET_INFLOW_FACTOR,
    WET_TANK_FILL,
    Record,
    Recording,
    record,
    sample,
    settings,
    wet_states,
)

from solver.controllers import CONTROLLERS, controllers_where
from solver.qp import (
    Audit,
    Auditor,
    Backend,
    HighsBackend,
    MPCProblem,
    MPCSettings,
    OsqpBackend,
    Plan,
    solve_reference,
)
from solver.qp.audit import HIGHS_TOL

TOL = 1e-4  # the relative objective error a solver must stay below
OSQP_MAX_ITER = 4000
OPTIMIZERS = controllers_where(optimizer=True)  # the controllers with a QP: mpc, ccmpc
DEFAULT_STATES = "300,150,75"  # per controller, for N = 24, 48, 96
DEFAULT_OSQP_STATES = "60,30,15"  # OSQP hits its iteration cap: few states show it
DEFAULT_CVXPY_STATES = 20  # per controller; CVXPY rebuilds the problem (seconds per call)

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
        if isinstance(p.backend, HighsBackend):
            text = f"highs tol={p.backend.primal_tol:g} L1 {s.l1_weight:g}"
            text += "" if p.backend.warm else " cold"
            return text + (f" ->{p.retry_solver} fall-back" if p.retry_solver else "")
        return text + (f" +{p.retry_solver} retry" if p.retry_solver else "")


NO_RETRY: dict[str, Any] = {"retry_solver": None}


def cold_highs(s: MPCSettings) -> Backend:
    """HiGHS with the project's tolerances, its basis forgotten before every solve."""
    return HighsBackend(primal_tol=s.eps * 1e-3, dual_tol=s.eps * 1e-3, warm=False)


def configs(osqp_max_iter: int) -> list[Config]:
    """The project default (with its retry), each solver on its own, OSQP capped; HiGHS with
    its fall-back, alone, at a looser tolerance, and cold-started."""
    capped = capped_osqp(osqp_max_iter)
    return [
        Config("highs", dict(solver="highs")),
        Config("highs-alone", dict(solver="highs", **NO_RETRY)),
        Config("highs-1e-9", dict(solver="highs", eps=1e-6, **NO_RETRY)),
        Config("highs-cold", dict(solver="highs", **NO_RETRY), cold_highs, limited=True),
        Config("piqp", dict(solver="piqp")),
        Config("piqp-alone", dict(solver="piqp", **NO_RETRY)),
        Config("clarabel", dict(solver="clarabel", **NO_RETRY)),
        Config("clarabel-tight", dict(solver="clarabel", cost_scale=1.0, eps=1e-9, **NO_RETRY)),
        Config("osqp", dict(solver="osqp", **NO_RETRY), capped, limited=True),
        Config("osqp-1e-3", dict(solver="osqp", eps=1e-3, **NO_RETRY), capped, limited=True),
    ]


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
    error: list[float] = field(default_factory=list)  # vs the audited bracket
    violation: list[float] = field(default_factory=list)
    failures: int = 0
    retried: int = 0  # solved by MPCProblem's retry solver (or fall-back) after the first failed
    below: int = 0  # f below the audited lower bound (bought with infeasibility)
    statuses: dict[str, int] = field(default_factory=dict)  # status of each failure
    states: int = 0
    wet: int = 0
    audits: dict[int, Audit] = field(default_factory=dict)  # the audit row only


def audit_error(f: float, a: Audit) -> float:
    """The largest |f - f*| / max(1, |upper|) that the bracket [lower, upper] of f* allows."""
    if not (math.isfinite(f) and math.isfinite(a.lower) and math.isfinite(a.upper)):
        return math.nan
    return max(f - a.lower, a.upper - f) / max(1.0, abs(a.upper))


def below(f: float, a: Audit) -> bool:
    """f below the rigorous lower bound by more than 1e-6 (relative; a violation of 1e-12 can
    buy about that at T1's overflow weight)."""
    return math.isfinite(f) and f < a.lower - 1e-6 * max(1.0, abs(a.lower))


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
    """Every configuration on ``picks`` (the ``limited`` ones on the subset ``limited``), each
    state audited first (:class:`solver.qp.audit.Auditor`)."""
    from solver.model import build_model

    model = build_model(data.network)
    fc = data.forecasts[rec.controller]
    auditor = Auditor(model, settings(rec.controller, horizon=horizon, gamma=GAMMA))
    problems = [c.build(model, horizon, rec.controller) for c in cfgs]
    rows = [
        Row(horizon, rec.controller, Config.label(p), c.key)
        for c, p in zip(cfgs, problems, strict=True)
    ]
    ref_row = Row(
        horizon, rec.controller, f"audit: Clarabel 1e-12 | HiGHS {HIGHS_TOL:g} + dual bounds", "ref"
    )
    small = {int(i) for i in limited}
    for i in picks:
        r = rec.records[i]
        w = fc.window(r.k, horizon)
        t0 = time.perf_counter()
        a = auditor.audit(r.x0, w.mean, w.std, r.var_x0, r.u_prev)
        ref_row.audits[int(i)] = a
        ref_row.states += 1
        ref_row.wet += int(wet[i])
        ref_row.wall.append(time.perf_counter() - t0)
        ref_row.objective[int(i)] = a.upper
        ref_row.error.append(a.width)
        ref_row.violation.append(a.violation)
        ref_row.failures += int(not math.isfinite(a.width))
        for row, p, c in zip(rows, problems, cfgs, strict=True):
            if c.limited and int(i) not in small:
                continue
            plan, wall = timed_solve(p, r, w.mean, w.std)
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
            row.error.append(audit_error(plan.objective, a))
            row.below += int(below(plan.objective, a))
            if plan.z is not None:
                own = (p.retry_problem() or p) if plan.retried else p
                qp, _ = own.data(r.x0, w.mean, w.std, r.var_x0, r.u_prev)
                if qp.n == plan.z.size:
                    row.violation.append(qp.violation(plan.z))
    ref_row.solve = list(ref_row.wall)
    return [ref_row] + rows


@dataclass
class CvxpyRow:
    controller: str
    label: str
    errors: list[float] = field(default_factory=list)
    below: int = 0  # states where the objective is below CVXPY's by more than 1e-6 (relative)
    audit: list[float] = field(default_factory=list)  # CVXPY's own error against the audit
    audit_below: int = 0  # CVXPY's objective below the audited lower bound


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
        a = rows[0].audits[int(i)]
        out[0].audit.append(audit_error(f_ref, a))
        out[0].audit_below += int(below(f_ref, a))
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
        "err med",
        "err max",
        f"> {TOL:g}",
        "below",
        "max viol",
        "fail",
        "retried",
    ]
    body = []
    for r in rows:
        ref = r.key == "ref"
        per_iter = (
            np.asarray(r.solve) / np.maximum(np.asarray(r.iters), 1) if r.iters else [math.nan]
        )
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
                fmt_sci(median(r.error)),
                fmt_sci(float(np.nanmax(r.error)) if r.error else math.nan),
                str(count_above(r.error, TOL)),
                "-" if ref else str(r.below),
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
        if r.key != "ref":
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
    out.append(f"- highspy {metadata.version('highspy')}")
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
        "### Solve time and accuracy against the audited optimum",
        "",
        "`solve` = Plan.solve_time (the solver call, and for HiGHS its certificate, and a "
        "fall-back's solve when there is one); `solve()` = wall time of "
        "MPCProblem.solve (vector assembly + solver + plan). err = max(f - lower, upper - f) / "
        "max(1, |upper|), the largest error the audited bracket [lower, upper] of the optimum "
        "allows (solver/qp/audit.py; f is the cost of eq. 43/47 at the plan, quadratic "
        "roughness, also for the L1 LP); the audit row's err is the bracket's own width; below = "
        "f under the rigorous lower bound (a point that buys cost with infeasibility); max viol "
        "= largest constraint violation of the returned point in its own problem (scaled "
        "units, m3/s); fail = status not solved (after the retry / fall-back).",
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
            own = next(c for c in cvx_rows if c.controller == ctrl)  # the audit row's
            body.append(
                [
                    ctrl,
                    "CVXPY solve_reference (PIQP via CVXPY, rebuilt per call) vs the audit",
                    f"{len(times)} ({n_opt} optimal)",
                    fmt(median(times) * 1e3, 0),
                    fmt(p95(times) * 1e3, 0),
                    fmt_sci(median(own.audit)),
                    fmt_sci(float(np.nanmax(own.audit)) if own.audit else math.nan),
                    str(count_above(own.audit, TOL)),
                    f"{own.audit_below} below the audit's lower bound",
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
            "### N = 24 against the CVXPY formulation",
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
