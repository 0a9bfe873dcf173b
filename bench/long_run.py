"""A long continuous closed-loop run: wall time and peak memory for static, mpc and ccmpc.

Builds a seeded continuous rain series of ``--days`` days from the shipped events with dry
periods between them (``solver.studies.series``), records its perfect forecast once (an uncontrolled
SWMM run, timed on its own), then runs each controller in a fresh process and reports its wall
time, its peak resident memory (``ru_maxrss`` of that process), the steps and solves, and the
total CSO and WWTP volume. Then it stores the ccmpc run in a temporary database and times the
trace requests of the dashboard through the API. "x static" is the wall time against the
static run's; "floor x static" the static run's wall time plus the time inside HiGHS's
``run()`` alone (the lowest a controller of these solves could take with this solver, no Python
around it), against the static run's.

    python bench/long_run.py [--days 365] [--seed 0] [--controllers static,mpc,ccmpc]
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import resource
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _child(task: tuple[str, str, str, str], q: Any) -> None:
    toml, event, controller, workdir = task
    from _common import highs_run_timer

    from solver.plant import RunParams, run

    in_run = highs_run_timer()  # the time inside HiGHS's run(), in this process only
    t0 = time.perf_counter()
    r = run(RunParams(network=toml, event=event, controller=controller), Path(workdir))
    wall = time.perf_counter() - t0
    peak_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    q.put(
        {
            "controller": controller,
            "wall_s": wall,
            "peak_mib": peak_mib,
            "steps": int(r.timings["steps"]),
            "solves": int(r.timings["solves"]),
            "solver_s": r.timings["solver_s"],
            "highs_s": in_run[0],
            "swmm_s": r.timings["swmm_s"],
            "total": r.kpis.total,
            "wwtp": r.kpis.wwtp,
            "traces": {k: v for k, v in r.traces.items()} if controller == "ccmpc" else None,
        }
    )


def _perfect(task: tuple[str, str, str], q: Any) -> None:
    toml, event, workdir = task
    from solver.network import load_network
    from solver.plant import perfect_forecast

    t0 = time.perf_counter()
    fc = perfect_forecast(load_network(toml), event, Path(workdir))
    q.put(
        {
            "wall_s": time.perf_counter() - t0,
            "steps": fc.steps,
            "peak_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        }
    )


def _in_child(target: Any, task: Any) -> dict[str, Any]:
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    p = ctx.Process(target=target, args=(task, q))
    p.start()
    out = q.get()
    p.join()
    return out


def _api(traces: dict[str, Any], steps: int, tmp: Path) -> list[tuple[str, float, int]]:
    import numpy as np
    from fastapi.testclient import TestClient

    from backend.app import create_app
    from backend.config import Settings
    from backend.services.tokens import create_token
    from storage import repository as repo

    app = create_app(Settings(database=tmp / "long.db", workdir=tmp / "w"), start_jobs=False)
    out = []
    with TestClient(app) as client:
        with app.state.sessions.begin() as s:
            _, token = create_token(s, "bench", "read")
            run = repo.create_run(s, kind="run", controller="ccmpc", params={}, event=None)
            run.status = "running"
            t0 = time.perf_counter()
            repo.save_result(
                s,
                run,
                kpis={},
                timings={"steps": steps},
                traces={k: np.asarray(v, float) for k, v in traces.items()},
            )
            store_s = time.perf_counter() - t0
            rid = run.id
        out.append((f"store {len(traces)} series", store_s, 0))
        h = {"Authorization": f"Bearer {token}"}
        for label, params in (
            ("T2,T3,T4,T6 volumes, 2,000 points", {"names": "V_T2,V_T3,V_T4,V_T6"}),
            ("all series, 2,000 points", {}),
            ("V_T2, one day, full", {"names": "V_T2", "start": 100 * 86400, "end": 101 * 86400}),
        ):
            t0 = time.perf_counter()
            r = client.get(f"/api/v1/runs/{rid}/traces", params=params, headers=h)
            assert r.status_code == 200, r.text
            out.append((label, time.perf_counter() - t0, len(r.content)))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--days", type=float, default=365.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--controllers", default="static,mpc,ccmpc")
    args = ap.parse_args()
    from solver.network import load_network
    from solver.studies import build_series

    with tempfile.TemporaryDirectory(prefix="ccmpc-long-") as tmp:
        tmpd = Path(tmp)
        series = build_series(load_network("astlingen"), args.days, args.seed, tmpd / "series")
        print(
            f"series {series.name}: {series.days:g} days, {len(series.placements)} events "
            f"({', '.join(p.event for p in series.placements[:8])}"
            f"{', ...' if len(series.placements) > 8 else ''})\n"
        )
        pf = _in_child(_perfect, (str(series.toml), series.name, str(tmpd / "work")))
        print(
            f"perfect forecast (uncontrolled SWMM run, recorded): {pf['wall_s']:.1f} s, "
            f"{pf['steps']:,} steps, peak {pf['peak_mib']:.0f} MiB\n"
        )
        print(
            "| controller | wall s | x static | peak MiB | steps | solves | solver s | "
            "HiGHS run s | floor x static | SWMM s | total CSO m3 | WWTP m3 |"
        )
        print("| --- " + "| ---: " * 11 + "|")
        traces = None
        static_s: float | None = None
        for c in args.controllers.split(","):
            r = _in_child(_child, (str(series.toml), series.name, c, str(tmpd / "work")))
            traces = r.pop("traces") or traces
            if c == "static":
                static_s = r["wall_s"]
            # the floor: the static run's wall time (SWMM and the loop) plus HiGHS's run()s
            # alone, as if no Python went around the solver and the skip rule cost nothing
            ratio, floor = (
                (f"{r['wall_s'] / static_s:.2f}", f"{(static_s + r['highs_s']) / static_s:.2f}")
                if static_s
                else ("-", "-")
            )
            print(
                f"| {c} | {r['wall_s']:.1f} | {ratio} | {r['peak_mib']:.0f} | {r['steps']:,} | "
                f"{r['solves']:,} | {r['solver_s']:.1f} | {r['highs_s']:.1f} | {floor} | "
                f"{r['swmm_s']:.1f} | {r['total']:,.0f} | {r['wwtp']:,.0f} |",
                flush=True,
            )
        if traces is not None:
            print("\n| API (ccmpc run) | s | response KiB |\n| --- | ---: | ---: |")
            for label, secs, size in _api(traces, r["steps"], tmpd):
                print(f"| {label} | {secs:.3f} | {size / 1024:,.0f} |")


if __name__ == "__main__":
    main()
