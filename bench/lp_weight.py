"""The L1 roughness weight and the HiGHS tolerances of the LP back end, measured on recorded
closed-loop states against the audited optimum (solver/qp/audit.py).

For each weight of the L1 term (``MPCSettings.l1_weight``) and each HiGHS feasibility
tolerance: the share of states whose plan's eq.-43 cost (quadratic roughness) is within 1e-4 of
the audited optimum, the largest error, the certificate failures and the solve time. The weight
0 drops the roughness: the LP's optimal controls are then not unique and the vertex HiGHS picks
can pay a roughness the QP would not. ``--dump FILE`` also writes a few recorded states (full
tanks first) for tests/solver/data/qp_states.json. Run from the repository root::

    python bench/lp_weight.py --states 120
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
from _common import event_data, fmt, fmt_sci, markdown_table, median, p95, work_directory
from qp_states import GAMMA, Recording, dump, record, sample, settings, state_of, wet_states

from solver.model import build_model
from solver.qp import Audit, Auditor, HighsBackend, MPCProblem

TOL = 1e-4
WEIGHTS = (0.0, 1e-7, 1e-6, 1e-5, 1e-4, 1e-3)
# HiGHS refuses feasibility tolerances below 1e-10 (HighsBackend raises on a refused option)
TOLERANCES = (1e-8, 1e-9, 1e-10)
FULL = 0.999  # a tank at this fill or more counts as full


def audit_error(f: float, a: Audit) -> float:
    return max(f - a.lower, a.upper - f) / max(1.0, abs(a.upper))


def full_tanks(rec: Recording, i: int) -> bool:
    return bool((rec.fills[rec.records[i].k] >= FULL).any())


def run(rec: Recording, data: Any, picks: np.ndarray, horizon: int) -> list[list[str]]:
    model = build_model(data.network)
    fc = data.forecasts[rec.controller]
    base = settings(rec.controller, horizon=horizon, gamma=GAMMA, retry_solver=None)
    auditor = Auditor(model, base)
    cases = [(w, 1e-10) for w in WEIGHTS] + [(1e-5, t) for t in TOLERANCES if t != 1e-10]
    problems = [
        MPCProblem(
            model,
            settings(
                rec.controller,
                horizon=horizon,
                gamma=GAMMA,
                solver="highs",
                retry_solver=None,
                l1_weight=w,
            ),
            backend=HighsBackend(t, t),
        )
        for w, t in cases
    ]
    errors: list[list[float]] = [[] for _ in cases]
    times: list[list[float]] = [[] for _ in cases]
    uncertified = [0] * len(cases)
    widths = []
    for i in picks:
        r = rec.records[i]
        win = fc.window(r.k, horizon)
        a = auditor.audit(r.x0, win.mean, win.std, r.var_x0, r.u_prev)
        widths.append(a.width)
        for j, p in enumerate(problems):
            plan = p.solve(r.x0, win.mean, win.std, r.var_x0, r.u_prev)
            errors[j].append(audit_error(plan.objective, a))
            times[j].append(plan.solve_time)
            uncertified[j] += int(not plan.ok)
    rows = []
    for (w, t), err, ts, unc in zip(cases, errors, times, uncertified, strict=True):
        e = np.asarray(err)
        within = np.isfinite(e) & (e <= TOL)
        rows.append(
            [
                rec.controller,
                f"{w:g}",
                f"{t:g}",
                f"{len(e)}",
                f"{100 * within.mean():.1f} %",
                fmt_sci(float(np.nanmax(e)) if np.isfinite(e).any() else math.nan),
                str(unc),
                fmt(median(ts) * 1e3),
                fmt(p95(ts) * 1e3),
            ]
        )
    print(
        f"  {rec.controller}: audit bracket width median {median(widths):.1e}, "
        f"max {max(widths):.1e}",
        flush=True,
    )
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--event", default="oct2005")
    ap.add_argument("--states", type=int, default=120, help="sampled states per controller")
    ap.add_argument("--horizon", type=int, default=24)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--dump", default=None, help="write test states (JSON) to FILE")
    ap.add_argument("--dump-count", type=int, default=8, help="states per controller to dump")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    rows: list[list[str]] = []
    dumped: dict[str, list[dict[str, Any]]] = {}
    with work_directory(None) as wd:
        data = event_data(args.event, wd)
        for ctrl in ("mpc", "ccmpc"):
            rec = record(data, ctrl, wd, False)
            wet = wet_states(data, rec, args.horizon)
            picks = sample(wet, args.states, np.random.default_rng(args.seed))
            print(f"{ctrl}: {len(rec.records)} solves recorded, {picks.size} sampled", flush=True)
            rows += run(rec, data, picks, args.horizon)
            if args.dump:
                full = [int(i) for i in range(len(rec.records)) if full_tanks(rec, i)]
                rng = np.random.default_rng(args.seed)
                n_full = min(len(full), args.dump_count // 2)
                chosen = list(rng.choice(full, n_full, replace=False)) if n_full else []
                rest = [int(i) for i in picks if int(i) not in chosen]
                chosen += list(rng.choice(rest, args.dump_count - n_full, replace=False))
                fc = data.forecasts[ctrl]
                dumped[ctrl] = [
                    state_of(
                        rec.records[i],
                        fc.window(rec.records[i].k, args.horizon).mean,
                        fc.window(rec.records[i].k, args.horizon).std,
                        full=full_tanks(rec, i),
                    )
                    for i in sorted(int(c) for c in chosen)
                ]
    headers = [
        "ctrl",
        "L1 weight",
        "HiGHS tol",
        "states",
        f"within {TOL:g}",
        "err max",
        "uncertified",
        "solve med ms",
        "solve p95 ms",
    ]
    print()
    print(markdown_table(headers, rows, right=3))
    print(f"\nevent {args.event}, N = {args.horizon}; total {time.perf_counter() - t0:.0f} s")
    if args.dump:
        dump(Path(args.dump), dumped)
        print(f"wrote {args.dump}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
