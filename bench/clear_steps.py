"""The controller's own cost per step, the skip rule's cheap bound on and off, in one process.

Builds the seeded rain series of ``--days`` days (``solver.studies.series``, as
``bench/long_run.py``), runs each controller's closed loop once to record the volumes it
measured, then replays those volumes through a fresh controller, ``--repeat`` times with the
cheap bound before the rollout (``OpenBound``) and as many without it, alternating. Each
``act()`` is timed in thread CPU time (what another process on the machine does not add to),
split into the clear steps (skipped: the outlets open) and the solve steps; the replayed
settings must equal the recorded ones step by step (``mismatches``), and the bound's answers
are counted. Medians over the repeats.

    python bench/clear_steps.py [--days 60] [--seed 0] [--controllers mpc,ccmpc] [--repeat 3]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def replay(params: Any, net: Any, forecast: Any, traces: dict[str, Any], bound: bool) -> dict:
    """One pass of the recorded volumes through a fresh controller: CPU seconds per kind."""
    from solver.controllers import make_controller
    from solver.plant.simulation import _windows

    ctl = make_controller(
        params.controller,
        net,
        horizon=params.horizon,
        gamma=params.gamma,
        outflow_limit=params.outflow_limit,
    )
    said = [0, 0]
    if not bound:
        ctl._bound = None
    elif ctl._bound is not None:
        clear = ctl._bound.clear

        def counted(*args: Any) -> bool:
            answer = clear(*args)
            said[answer] += 1
            return answer

        ctl._bound.clear = counted  # type: ignore[method-assign]
    window_at = _windows(forecast, int(ctl.horizon), len(net.inflows))
    ctl.reset()
    vol = np.column_stack([traces[f"V_{t.name}"] for t in net.tanks])
    onames = [t.orifice.name for t in net.controlled]
    recorded = np.column_stack([traces[f"setting_{o}"] for o in onames])
    cpu = time.thread_time
    clear_s = solve_s = 0.0
    n_clear = mismatches = 0
    for k in range(len(vol)):
        win = window_at(k)
        c0 = cpu()
        action = ctl.act(vol[k].copy(), k * float(net.dt), win)
        spent = cpu() - c0
        if action.solved:
            solve_s += spent
        else:
            clear_s += spent
            n_clear += 1
        got = [min(max(action.settings.get(o, 1.0), 0.0), 1.0) for o in onames]
        mismatches += got != list(recorded[k])
    return {
        "clear_s": clear_s,
        "n_clear": n_clear,
        "solve_s": solve_s,
        "n_solve": len(vol) - n_clear,
        "mismatches": mismatches,
        "bound_true": said[1],
        "bound_false": said[0],
    }


def _median(runs: list[dict], key: str, per: str, scale: float) -> float:
    return statistics.median(r[key] / max(r[per], 1) * scale for r in runs)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--days", type=float, default=60.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--controllers", default="mpc,ccmpc")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    from solver.network import load_network
    from solver.plant import RunParams, run
    from solver.plant.params import forecast_for
    from solver.plant.perfect import perfect_forecast
    from solver.plant.simulation import shared_network
    from solver.studies import build_series

    with tempfile.TemporaryDirectory(prefix="ccmpc-clear-") as tmp:
        tmpd = Path(tmp)
        series = build_series(load_network("astlingen"), args.days, args.seed, tmpd / "series")
        print(f"series {series.name}: {series.days:g} days, {len(series.placements)} events\n")
        print(
            "| controller | steps | clear | bound decides | clear us/step (bound / none) "
            "| ratio | solve-step ms CPU (bound / none) | mismatches |"
        )
        print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
        for c in args.controllers.split(","):
            params = RunParams(network=str(series.toml), event=series.name, controller=c)
            result = run(params, tmpd / "work")
            net = shared_network(params.network)
            params = params.for_network(net)
            actual = perfect_forecast(net, params.event, tmpd / "work")
            forecast = forecast_for(params, actual, None)
            runs: dict[bool, list[dict]] = {True: [], False: []}
            for _ in range(args.repeat):
                for bound in (True, False):
                    runs[bound].append(replay(params, net, forecast, result.traces, bound))

            on_us, off_us = (_median(runs[b], "clear_s", "n_clear", 1e6) for b in (True, False))
            on_ms, off_ms = (_median(runs[b], "solve_s", "n_solve", 1e3) for b in (True, False))
            first = runs[True][0]
            bad = sum(r["mismatches"] for rs in runs.values() for r in rs)
            print(
                f"| {c} | {first['n_clear'] + first['n_solve']:,} | {first['n_clear']:,} | "
                f"{first['bound_true']:,} | {on_us:.1f} / {off_us:.1f} | {on_us / off_us:.2f} | "
                f"{on_ms:.2f} / {off_ms:.2f} | {bad} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
