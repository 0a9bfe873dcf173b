"""Closed-loop run time of the controllers against a bare, uncontrolled SWMM run of the event.

In one process run, sequentially (pyswmm allows one open simulation per process):

- ``swmm``: the bare uncontrolled SWMM run of the event copy: open the .inp, step with
  ``step_advance(300)``, close (repeated ``--swmm-repeat`` times, default 5);
- ``static`` (every orifice open; a sanity row: the closed-loop machinery without a solver),
  ``mpc`` and ``ccmpc`` through :func:`solver.plant.simulation.closed_loop` with the forecasts that
  :func:`solver.plant.simulation.run` gives them (default RunParams), each ``--repeat`` times
  (default 3).

Runs go round-robin (one of each per round), so the machine's noise spreads over all of them;
the table shows medians over the repeats, and the ratio of each median wall time to the median
bare SWMM run. Controllers are built before the timed run (MPCProblem setup is reported apart).
Run from the repository root::

    python bench/closed_loop.py [--event oct2005] [--horizon 24] [--repeat 3] [--out FILE]
    python bench/closed_loop.py --solvers piqp,highs   # the QP path and the LP path side by side
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import solver  # noqa: F401  # first: its CCMPC_BLAS_THREADS (OpenBLAS's threads) before numpy

# isort: split
import numpy as np
from _common import (
    EventData,
    event_data,
    fmt,
    machine_info,
    markdown_table,
    median,
    p95,
    work_directory,
)

from solver.controllers import controllers_where, make_controller
from solver.plant import closed_loop
from solver.qp import MPCSettings
from solver.swmm import write_event_copy

RUNS = ("static", "mpc", "ccmpc")


def bare_swmm(inp: Path, dt: int) -> tuple[float, int]:
    """Wall time (s) of an uncontrolled SWMM run of ``inp`` and the number of steps taken."""
    from pyswmm import Simulation

    rpt, out = inp.with_suffix(".rpt"), inp.with_suffix(".out")
    t0 = time.perf_counter()
    steps = 0
    with Simulation(str(inp), str(rpt), str(out)) as sim:
        sim.step_advance(dt)
        for _ in sim:
            steps += 1
    out.unlink(missing_ok=True)
    return time.perf_counter() - t0, steps


@dataclass
class Stats:
    name: str
    wall: list[float] = field(default_factory=list)
    controller: list[float] = field(default_factory=list)
    solver: list[float] = field(default_factory=list)
    swmm: list[float] = field(default_factory=list)
    build: list[float] = field(default_factory=list)
    skip_check: list[float] = field(default_factory=list)  # in MPCController.clear_ahead, s
    assembly: list[float] = field(default_factory=list)  # problem.solve() minus solver time, s
    highs_run: list[float] = field(default_factory=list)  # inside HiGHS' run() (the LP path), s
    non_solver: list[float] = field(default_factory=list)  # (controller - solver) / steps, s
    fallbacks: list[float] = field(default_factory=list)  # steps on fallback settings (no plan)
    retried: list[float] = field(default_factory=list)  # solves finished by the retry solver
    steps: list[float] = field(default_factory=list)
    solves: list[float] = field(default_factory=list)
    solve_med: list[float] = field(default_factory=list)  # per run, over solved steps
    solve_p95: list[float] = field(default_factory=list)
    cso: list[float] = field(default_factory=list)  # total CSO volume, m3 (sanity)


def timed(fn: Callable[..., Any], acc: list[float]) -> Callable[..., Any]:
    """``fn`` with its wall time added to ``acc[0]`` on every call."""

    def wrapper(*args: Any, **kwargs: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            acc[0] += time.perf_counter() - t0

    return wrapper


def time_highs_runs(problem: Any, acc: list[float]) -> None:
    """Add the wall time of every ``Highs.run()`` of ``problem``'s LP back end to ``acc[0]``
    (the instance is made on the first solve: its ``run`` is wrapped then)."""
    backend: Any = getattr(problem, "backend", None)
    setup = getattr(backend, "_setup", None)
    if setup is None:
        return

    def wrapped(qp: Any) -> None:
        setup(qp)
        backend._h.run = timed(backend._h.run, acc)

    backend._setup = wrapped


def run_controller(
    data: EventData, name: str, horizon: int, inp: Path, stats: Stats, options: dict[str, Any]
) -> None:
    """One closed loop of controller ``name`` (made with ``options``) into ``stats``."""
    net = data.network
    t0 = time.perf_counter()
    ctl = make_controller(name, net, horizon=horizon, **options)
    stats.build.append(time.perf_counter() - t0)
    # instance-level timing wrappers (the classes are left alone)
    skip_s, solve_s, run_s = [0.0], [0.0], [0.0]
    if hasattr(ctl, "clear_ahead"):
        ctl.clear_ahead = timed(ctl.clear_ahead, skip_s)
    problem = getattr(ctl, "problem", None)
    if problem is not None:
        problem.solve = timed(problem.solve, solve_s)
        time_highs_runs(problem, run_s)
    fallbacks, retried = [0], [0]
    act = ctl.act

    def counting_act(*args: Any, **kwargs: Any) -> Any:
        action = act(*args, **kwargs)
        fallbacks[0] += action.status.startswith("fallback")
        retried[0] += action.solver is not None and action.solver.retried
        return action

    ctl.act = counting_act  # type: ignore[method-assign]
    forecast = data.forecasts.get(name)
    res = closed_loop(net, ctl, inp, forecast, actual=data.actual)
    inp.with_suffix(".rpt").unlink(missing_ok=True)
    tm = res.timings
    stats.wall.append(tm["wall_s"])
    stats.controller.append(tm["controller_s"])
    stats.solver.append(tm["solver_s"])
    stats.skip_check.append(skip_s[0])
    stats.non_solver.append((tm["controller_s"] - tm["solver_s"]) / max(tm["steps"], 1.0))
    stats.fallbacks.append(fallbacks[0])
    stats.retried.append(retried[0])
    stats.assembly.append(solve_s[0] - tm["solver_s"] if problem is not None else 0.0)
    stats.highs_run.append(run_s[0])
    stats.swmm.append(tm["swmm_s"])
    stats.steps.append(tm["steps"])
    stats.solves.append(tm["solves"])
    solved = res.traces["solved"] > 0
    st = res.traces["solve_time"][solved]
    stats.solve_med.append(median(st))
    stats.solve_p95.append(p95(st))
    stats.cso.append(res.kpis.total)


def table(bare: list[float], bare_steps: int, rows: list[Stats]) -> str:
    ref = median(bare)
    headers = [
        "run",
        "wall s",
        "x bare SWMM",
        "controller s",
        "solver s",
        "assembly s",
        "HiGHS run s",
        "skip check s",
        "non-solver ms/step",
        "SWMM step s",
        "solves / steps",
        "retried",
        "fallbacks",
        "solve med ms",
        "solve p95 ms",
        "build ms",
        "CSO m3",
    ]
    body = [
        [
            "swmm (bare, uncontrolled)",
            fmt(ref, 3),
            "1.00",
            "-",
            "-",
            "-",
            "-",
            "-",
            "-",
            "-",
            f"- / {bare_steps}",
            "-",
            "-",
            "-",
            "-",
            "-",
            "-",
        ]
    ]
    for s in rows:
        body.append(
            [
                s.name,
                fmt(median(s.wall), 3),
                fmt(median(s.wall) / ref, 2),
                fmt(median(s.controller), 3),
                fmt(median(s.solver), 3),
                fmt(median(s.assembly), 3),
                fmt(median(s.highs_run), 3),
                fmt(median(s.skip_check), 3),
                fmt(median(s.non_solver) * 1e3, 3),
                fmt(median(s.swmm), 3),
                f"{median(s.solves):.0f} / {median(s.steps):.0f}",
                f"{median(s.retried):.0f}",
                f"{median(s.fallbacks):.0f}",
                fmt(median(s.solve_med) * 1e3, 2),
                fmt(median(s.solve_p95) * 1e3, 2),
                fmt(median(s.build) * 1e3, 1),
                fmt(median(s.cso), 0),
            ]
        )
    return markdown_table(headers, body)


def aims(bare: list[float], stats: dict[str, Stats], horizon: int) -> list[str]:
    """The aims: MPC and CC-MPC runs within 3x of bare SWMM, a solve median <= 1 ms at
    N=24, at most 0.3 ms per step of non-solver work; and the floor of the LP path (the loop
    with its SWMM steps and HiGHS runs alone, no Python around them)."""
    lines = []
    optimizers = set(controllers_where(optimizer=True))
    for name, s in stats.items():
        if name.split(" ")[0] not in optimizers or not s.wall:
            continue
        ratio = median(s.wall) / median(bare)
        med = median(s.solve_med) * 1e3
        rest = median(s.non_solver) * 1e3
        lines.append(
            f"- {name}: closed loop {ratio:.1f}x the bare SWMM run (aim: <= 3x); "
            f"solve median {med:.2f} ms at N={horizon} (aim at N=24: <= 1 ms); "
            f"non-solver work {rest:.3f} ms per step (aim: <= 0.3 ms)"
        )
        if median(s.highs_run) > 0:
            # what the loop would take with no Python at all: SWMM's steps and HiGHS's run()
            floor = (median(s.swmm) + median(s.highs_run)) / median(bare)
            lines.append(
                f"  - its floor with this solver and these solves: SWMM step s + HiGHS run s "
                f"= {floor:.2f}x the bare SWMM run ({median(s.solves):.0f} solves, "
                f"{median(s.highs_run) / max(median(s.solves), 1.0) * 1e3:.2f} ms a run())"
            )
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--event", default="oct2005")
    ap.add_argument("--horizon", type=int, default=24)
    ap.add_argument("--repeat", type=int, default=3, help="runs of each controller")
    ap.add_argument("--swmm-repeat", type=int, default=5, help="bare SWMM runs")
    ap.add_argument("--runs", default=",".join(RUNS), help="controllers to time")
    ap.add_argument(
        "--outflow-limit",
        choices=("linear", "orifice"),
        default=None,
        help="MPC outflow bound (default: the project's)",
    )
    ap.add_argument(
        "--solvers",
        default="",
        help="comma-separated solvers: each optimizing controller once per solver, side by side "
        "(default: the project's solver only)",
    )
    ap.add_argument("--workdir", default=None, help="kept if given; default a temporary one")
    ap.add_argument("--out", default=None, help="also write the table as Markdown to FILE")
    args = ap.parse_args(argv)

    t_start = time.perf_counter()
    names = [n for n in args.runs.split(",") if n]
    options: dict[str, Any] = {}
    if args.outflow_limit:
        options["outflow_limit"] = args.outflow_limit
    limit = args.outflow_limit or MPCSettings().outflow_limit
    solvers = [x for x in args.solvers.split(",") if x]
    optimizers = set(controllers_where(optimizer=True))
    runs: list[tuple[str, str, dict[str, Any]]] = []  # label, controller, its options
    for n in names:
        if n in optimizers and solvers:
            runs += [(f"{n} ({x})", n, {**options, "solver": x}) for x in solvers]
        else:
            runs.append((n, n, options))
    with work_directory(args.workdir) as wd:
        data = event_data(args.event, wd)  # the perfect forecast (one SWMM run, cached)
        net = data.network
        inp = write_event_copy(net.inp_path, wd / f"{args.event}-bench.inp", net.event(args.event))
        bare: list[float] = []
        bare_steps = 0
        stats = {label: Stats(label) for label, _, _ in runs}
        for r in range(max(args.repeat, args.swmm_repeat)):
            if r < args.swmm_repeat:
                wall, bare_steps = bare_swmm(inp, int(net.dt))
                bare.append(wall)
                print(f"round {r + 1}: swmm {wall:.3f} s", end="", flush=True)
            if r < args.repeat:
                for label, n, opts in runs:
                    run_controller(data, n, args.horizon, inp, stats[label], opts)
                    print(f", {label} {stats[label].wall[-1]:.3f} s", end="", flush=True)
            print(flush=True)
    cmd = " ".join(["python bench/closed_loop.py", *(sys.argv[1:] if argv is None else argv)])
    out = [
        "## Closed-loop run time",
        "",
        *[f"- {ln}" for ln in machine_info()],
        f"- command: `{cmd}`",
        f"- event: {args.event}; horizon {args.horizon}; outflow bound {limit}; "
        f"medians of {args.repeat} runs per "
        f"controller and {args.swmm_repeat} bare SWMM runs, round-robin in one process; "
        f"solver {', '.join(solvers) or MPCSettings().solver + ' (the default)'}",
        "",
        table(bare, bare_steps, list(stats.values())),
        "",
        "wall s: closed_loop() from opening SWMM to the KPIs (the bare run: open, step, close); "
        "controller s: time in act() (forecast handling, skip rule, vector assembly, solver, "
        "settings); solver s: sum of Action.solve_time; assembly s: the rest of "
        "MPCProblem.solve (QP vectors, plan); HiGHS run s: inside HiGHS' run(), the part of "
        "solver s in the simplex itself (the rest: the changed bounds passed, the solution "
        "read, the certificate); skip check s: MPCController.clear_ahead (the "
        "open-outlet rollout that decides whether to solve); non-solver ms/step: controller s less "
        "solver s, per control step (everything act() does besides the solver itself); SWMM "
        "step s: time in SWMM's steps; "
        "retried: solves the first solver did not finish and MPCProblem's retry solver did; "
        "fallbacks: steps where the solver failed and the controller used its fallback settings; "
        "solve med / p95: per-step Action.solve_time over the steps with a solve; build ms: "
        "constructing the controller (not in wall s).",
        "",
        *aims(bare, stats, args.horizon),
        "",
        "Wall times of every run (s):",
        "",
        "- swmm: " + ", ".join(f"{x:.3f}" for x in bare),
        *[f"- {n}: " + ", ".join(f"{x:.3f}" for x in s.wall) for n, s in stats.items()],
        "",
        f"Total run time: {time.perf_counter() - t_start:.0f} s",
    ]
    text = "\n".join(out) + "\n"
    print()
    print(text)
    if args.out:
        Path(args.out).write_text(text, encoding="utf-8")
    return 0 if np.isfinite(median(bare)) else 1


if __name__ == "__main__":
    raise SystemExit(main())
