"""Closed-loop KPIs and run times of MPC and CC-MPC with each solver on every event, side by
side in one process run: the check before the HiGHS LP path may become the default (total CSO
and WWTP volume within 0.2 % of the QP path's on every event).

Per event: the bare SWMM run of the event copy (once), then mpc and ccmpc with each solver
(default: piqp, the QP path with its Clarabel retry, and highs, the LP path with its fall-back),
with the forecasts :func:`solver.plant.simulation.run` gives them. Run from the repository root::

    python bench/lp_kpis.py [--events aug2000,oct2000,oct2005,aug2008] [--solvers piqp,highs]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from _common import event_data, fmt, machine_info, markdown_table, median, p95, work_directory
from closed_loop import bare_swmm

from solver.controllers import make_controller
from solver.plant import closed_loop
from solver.swmm import write_event_copy


def one_run(data: Any, ctrl: str, solver: str, inp: Path) -> dict[str, float]:
    net = data.network
    c = make_controller(ctrl, net, horizon=24, solver=solver)
    fell, retried = [0], [0]
    act = c.act

    def counting(*args: Any, **kwargs: Any) -> Any:
        a = act(*args, **kwargs)
        fell[0] += a.status.startswith("fallback")
        retried[0] += a.solver is not None and a.solver.retried
        return a

    c.act = counting  # type: ignore[method-assign]
    res = closed_loop(net, c, inp, data.forecasts[ctrl], actual=data.actual)
    inp.with_suffix(".rpt").unlink(missing_ok=True)
    solved = res.traces["solved"] > 0
    st = res.traces["solve_time"][solved]
    return {
        "cso": res.kpis.total,
        "wwtp": res.kpis.wwtp,
        "wall": res.timings["wall_s"],
        "solves": res.timings["solves"],
        "med": median(st),
        "p95": p95(st),
        "fallback": fell[0],
        "retried": retried[0],
    }


def pct(a: float, b: float) -> str:
    return f"{100 * (a - b) / b:+.3f} %" if b else "-"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--events", default="aug2000,oct2000,oct2005,aug2008")
    ap.add_argument("--controllers", default="mpc,ccmpc")
    ap.add_argument("--solvers", default="piqp,highs", help="the first is the reference")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    solvers = args.solvers.split(",")
    rows = []
    with work_directory(None) as wd:
        for event in args.events.split(","):
            data = event_data(event, wd)
            net = data.network
            inp = write_event_copy(net.inp_path, wd / f"{event}-kpis.inp", net.event(event))
            swmm_s, _ = bare_swmm(inp, int(net.dt))
            for ctrl in args.controllers.split(","):
                res = {s: one_run(data, ctrl, s, inp) for s in solvers}
                ref = res[solvers[0]]
                for s in solvers:
                    r = res[s]
                    rows.append(
                        [
                            event,
                            ctrl,
                            s,
                            f"{r['cso']:,.0f}",
                            pct(r["cso"], ref["cso"]),
                            f"{r['wwtp']:,.0f}",
                            pct(r["wwtp"], ref["wwtp"]),
                            fmt(r["wall"]),
                            fmt(r["wall"] / swmm_s, 1),
                            f"{int(r['solves'])}",
                            fmt(r["med"] * 1e3),
                            fmt(r["p95"] * 1e3),
                            f"{int(r['retried'])}",
                            f"{int(r['fallback'])}",
                        ]
                    )
                print(f"{event} {ctrl}: done ({time.perf_counter() - t0:.0f} s)", flush=True)
    headers = [
        "event",
        "ctrl",
        "solver",
        "CSO m3",
        "vs ref",
        "WWTP m3",
        "vs ref",
        "wall s",
        "x bare SWMM",
        "solves",
        "solve med ms",
        "solve p95 ms",
        "retried / fall-back",
        "base-case steps",
    ]
    print()
    print("\n".join(f"- {ln}" for ln in machine_info()))
    print(markdown_table(headers, rows, right=3))
    print(f"\nreference: {solvers[0]}; total {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
