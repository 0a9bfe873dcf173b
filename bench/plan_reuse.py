"""Fewer solves in an event: what reusing the last plan would save, and what it would cost.

A lever measured and not adopted (docs/benchmarks.md, "Issue 30, session 3"). The controller
solves its LP at every step that the skip rule does not clear. Here, instead, a step may follow
the next step of the last plan (its flows, predictions and spreads one step on) without a
solve, under one of these rules (``--rules``):

- ``none``: the project's controller, a solve at every uncleared step (the reference);
- ``alternate``: every second uncleared step reuses the plan of the step before;
- ``tol:F:A``: reuse while every tank's volume is within ``F`` times its maximum volume of
  what the plan predicted for this step, at most ``A`` steps in a row.

The plan's horizon is shortened by a step per reuse; no plan is reused with pinned outlets.
Each rule runs the closed loop of ``--controllers`` on ``--event`` in one process (wrapping
:meth:`MPCProblem.solve` of the controller's instance; the classes are left alone), round-robin
``--repeat`` times with the bare SWMM run (bench/closed_loop.py's), and prints per rule: the
solves and the reused steps, the wall time against the bare SWMM run (medians), the KPIs
(total CSO, WWTP) and their difference from ``none``.

    python bench/plan_reuse.py [--event oct2005] [--controllers mpc,ccmpc] [--repeat 3]
    python bench/plan_reuse.py --rules none,alternate,tol:0.01:3,tol:0.03:3
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from typing import Any

import solver  # noqa: F401  # first: its CCMPC_BLAS_THREADS (OpenBLAS's threads) before numpy

# isort: split
import numpy as np
from _common import event_data, fmt, machine_info, markdown_table, median, work_directory
from closed_loop import bare_swmm

from solver.controllers import make_controller
from solver.plant import closed_loop
from solver.swmm import write_event_copy

RULES = ("none", "alternate", "tol:0.01:3", "tol:0.03:3")


def parse_rule(rule: str) -> tuple[str, float, int]:
    """(kind, fraction, most in a row) of a ``--rules`` entry."""
    if rule in ("none", "alternate"):
        return rule, 0.0, 1
    kind, _, rest = rule.partition(":")
    frac, _, most = rest.partition(":")
    try:
        if kind != "tol":
            raise ValueError
        return kind, float(frac), int(most or "3")
    except ValueError:
        raise SystemExit(f"unknown rule {rule!r}: none, alternate or tol:FRACTION:MOST") from None


def reuse(ctl: Any, rule: str) -> dict[str, int]:
    """Wrap ``ctl.problem.solve`` with ``rule``; returns the counters it fills."""
    kind, frac, most = parse_rule(rule)
    count = {"solves": 0, "reused": 0}
    if kind == "none":
        solve0 = ctl.problem.solve

        def counting(*args: Any, **kwargs: Any) -> Any:
            count["solves"] += 1
            return solve0(*args, **kwargs)

        ctl.problem.solve = counting
        return count
    problem = ctl.problem
    solve = problem.solve
    nt = problem.nt
    vmax = np.array([t.max_volume for t in ctl.network.tanks], dtype=float)
    last: dict[str, Any] = {"plan": None, "age": 0}

    def wrapped(x0: np.ndarray, *args: Any) -> Any:
        plan, age = last["plan"], last["age"]
        pins = args[4] if len(args) > 4 else None
        if plan is not None and plan.ok and not pins and age < most and plan.u.shape[0] > 2:
            if kind == "alternate":
                ok = True
            else:
                err = np.abs(np.asarray(x0)[:nt] - plan.x[0, :nt])
                ok = bool(np.all(err <= frac * vmax))
            if ok:
                count["reused"] += 1
                last["age"] = age + 1
                last["plan"] = dataclasses.replace(
                    plan,
                    u=plan.u[1:],
                    qw=plan.qw[1:],
                    x=plan.x[1:],
                    std=plan.std[1:],
                    c=None if plan.c is None else plan.c[1:],
                    s=None if plan.s is None else plan.s[1:],
                    solve_time=0.0,
                    iterations=0,
                )
                return last["plan"]
        count["solves"] += 1
        plan = solve(x0, *args)
        last["plan"], last["age"] = plan, 0
        return plan

    problem.solve = wrapped
    return count


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--event", default="oct2005")
    ap.add_argument("--controllers", default="mpc,ccmpc")
    ap.add_argument("--rules", default=",".join(RULES))
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--workdir", default=None)
    args = ap.parse_args(argv)
    rules = [r for r in args.rules.split(",") if r]
    for r in rules:
        parse_rule(r)
    names = [c for c in args.controllers.split(",") if c]
    t_start = time.perf_counter()
    rows: dict[tuple[str, str], dict[str, list[float]]] = {}
    bare: list[float] = []
    with work_directory(args.workdir) as wd:
        data = event_data(args.event, wd)
        net = data.network
        inp = write_event_copy(net.inp_path, wd / f"{args.event}-reuse.inp", net.event(args.event))
        for r in range(args.repeat):
            bare.append(bare_swmm(inp, int(net.dt))[0])
            for name in names:
                for rule in rules:
                    ctl = make_controller(name, net)
                    count = reuse(ctl, rule)
                    res = closed_loop(net, ctl, inp, data.forecasts[name], actual=data.actual)
                    inp.with_suffix(".rpt").unlink(missing_ok=True)
                    row = rows.setdefault((name, rule), {})
                    for key, value in (
                        ("wall", res.timings["wall_s"]),
                        ("solves", count["solves"]),
                        ("reused", count["reused"]),
                        ("cso", res.kpis.total),
                        ("wwtp", res.kpis.wwtp),
                    ):
                        row.setdefault(key, []).append(float(value))
            print(f"round {r + 1} done ({time.perf_counter() - t_start:.0f} s)", flush=True)
    ref_bare = median(bare)
    body = []
    for (name, rule), row in rows.items():
        base = rows.get((name, "none"), row)
        body.append(
            [
                name,
                rule,
                f"{median(row['solves']):.0f}",
                f"{median(row['reused']):.0f}",
                fmt(median(row["wall"]), 3),
                fmt(median(row["wall"]) / ref_bare, 2),
                fmt(median(row["cso"]), 0),
                f"{median(row['cso']) - median(base['cso']):+.0f}",
                fmt(median(row["wwtp"]), 0),
                f"{median(row['wwtp']) - median(base['wwtp']):+.0f}",
            ]
        )
    headers = [
        "controller",
        "rule",
        "solves",
        "reused",
        "wall s",
        "x bare SWMM",
        "CSO m3",
        "CSO vs none",
        "WWTP m3",
        "WWTP vs none",
    ]
    cmd = " ".join(["python bench/plan_reuse.py", *(sys.argv[1:] if argv is None else argv)])
    print()
    print("## Plan reuse in an event")
    print()
    for line in machine_info():
        print(f"- {line}")
    print(f"- command: `{cmd}`")
    print(
        f"- event {args.event}; medians of {args.repeat} rounds; bare SWMM "
        f"{fmt(ref_bare, 3)} s ({', '.join(f'{b:.3f}' for b in bare)})"
    )
    print()
    print(markdown_table(headers, body, right=2))
    print()
    print(f"Total run time: {time.perf_counter() - t_start:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
