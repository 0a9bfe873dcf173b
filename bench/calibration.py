"""Chance-constraint calibration: the paper's sigma against the identified model error.

Side by side in one run, CC-MPC with ``MPCSettings.model_error`` "none" (the paper's eq. 50) and
"identified" (solver/studies/calibration.py):

* the Monte Carlo over forecast noise of ``ccmpc montecarlo`` (``--runs`` seeds from
  ``--seed`` on each ``--mc-event``): near-limit violation frequency per tank, and over the
  near-limit plans that needed no slack;
* the closed-loop total CSO and WWTP volume on ``--events`` (the paper's forecast without a
  draw, as ``ccmpc simulate``).

    python bench/calibration.py --runs 20 --mc-event oct2005 --solver highs
"""

from __future__ import annotations

import argparse
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from solver.controllers import MPCController
from solver.plant import RunParams, closed_loop, forecast_for, perfect_forecast, shared_network
from solver.qp import MODEL_ERRORS, MPCSettings
from solver.studies import TankViolations, violations
from solver.swmm import write_event_copy

Task = tuple[str, str, int | None, str, str, str]  # model_error, event, seed, solver, cost, wd


def one(task: Task) -> tuple[Task, float, float, dict[str, TankViolations]]:
    model_error, event, seed, solver, cost, workdir = task
    network = shared_network("astlingen")
    wd = Path(workdir)
    actual = perfect_forecast(network, event, wd)
    forecast = forecast_for(RunParams(event=event, seed=seed), actual)
    settings = MPCSettings(chance=True, solver=solver, model_error=model_error, overflow_cost=cost)
    controller = MPCController(network, settings)
    inp = write_event_copy(
        network.inp_path, wd / f"{event}-{model_error}-{seed}.inp", network.event(event)
    )
    res = closed_loop(network, controller, inp, forecast, actual=actual)
    return task, float(res.kpis.total), float(res.kpis.wwtp), violations(res, network)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--mc-event", nargs="*", default=["oct2005"])
    ap.add_argument("--events", nargs="*", default=["aug2000", "oct2000", "oct2005", "aug2008"])
    ap.add_argument("--solver", default="highs")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--overflow-cost", default="accumulated", help="accumulated (paper), priority")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="calibration-") as tmp:
        tasks: list[Task] = [
            (me, ev, s, args.solver, args.overflow_cost, tmp)
            for me in MODEL_ERRORS
            for ev in args.mc_event
            for s in range(args.seed, args.seed + args.runs)
        ] + [
            (me, ev, None, args.solver, args.overflow_cost, tmp)
            for me in MODEL_ERRORS
            for ev in args.events
        ]
        for ev in {t[1] for t in tasks}:  # the perfect-forecast cache, once per event
            perfect_forecast(shared_network("astlingen"), ev, Path(tmp))
        with ProcessPoolExecutor(args.workers) as pool:
            results = list(pool.map(one, tasks))
    for ev in args.mc_event:
        print(f"\n### Monte Carlo {ev}: {args.runs} runs from seed {args.seed} ({args.solver})")
        print("| tank | " + " | ".join(f"{me}: near | met" for me in MODEL_ERRORS) + " |")
        print("| --- |" + " ---: | ---: |" * len(MODEL_ERRORS))
        agg: dict[str, dict[str, TankViolations]] = {me: {} for me in MODEL_ERRORS}
        for (me, e, s, _, _, _), _, _, v in results:
            if e == ev and s is not None:
                for name, tv in v.items():
                    agg[me].setdefault(name, TankViolations()).add(tv)
        for name in agg[MODEL_ERRORS[0]]:
            cells = []
            for me in MODEL_ERRORS:
                tv = agg[me][name]
                cells.append(f"{tv.near_frequency or 0:.3f} ({tv.near_violated}/{tv.near_steps})")
                cells.append(f"{tv.met_frequency or 0:.3f} ({tv.met_violated}/{tv.met_steps})")
            print(f"| {name} | " + " | ".join(cells) + " |")
    print(f"\n### Closed loop ({args.solver}, {args.overflow_cost}, no draw): CSO and WWTP, m3")
    print("| event | CSO none | CSO identified | change | WWTP none | WWTP identified |")
    print("| --- | ---: | ---: | ---: | ---: | ---: |")
    kpi = {(t[0], t[1]): (cso, w) for t, cso, w, _ in results if t[2] is None}
    for ev in args.events:
        (c0, w0), (c1, w1) = kpi[("none", ev)], kpi[("identified", ev)]
        print(
            f"| {ev} | {c0:,.0f} | {c1:,.0f} | {100 * (c1 / c0 - 1):+.2f} % | {w0:,.0f} | "
            f"{w1:,.0f} |"
        )


if __name__ == "__main__":
    main()
