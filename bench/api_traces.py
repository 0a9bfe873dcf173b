"""How fast a long run's traces come through the API.

Stores a run with the traces of a 13-day event (aug2000: 3,743 steps; the 53 series a
closed-loop CC-MPC run records, random values) in a temporary database and times
``GET /api/v1/runs/{id}/traces`` through the ASGI app: all series in full, all series at the
dashboard's 2,000 points, the four tank volumes of a one-day window, and one series in full.
Prints medians over repeated requests (the machine is noisy).

    python bench/api_traces.py [--repeat 15]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
from fastapi.testclient import TestClient

from backend.app import create_app
from backend.config import Settings
from backend.services.tokens import create_token
from storage import repository as repo

STEPS = 3743  # aug2000 at 300 s
NAMES = (
    [f"V_{t}" for t in ("T1", "T2", "T3", "T4", "T5", "T6")]
    + [
        f"{k}_{o}"
        for k in ("setting", "planned", "realized", "realized_mean")
        for o in ("V2", "V3", "V4", "V6")
    ]
    + [f"cso_{s}" for s in ("T1", "T2", "T3", "T4", "T5", "T6", "CSO7", "CSO8", "CSO9", "CSO10")]
    + [
        f"w_{k}_{w}"
        for k in ("mean", "std", "actual")
        for w in ("w1", "w2", "w3", "w4", "w5", "w6")
    ]
    + ["solve_time", "solved", "wwtp", "fallback"]
)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=15)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        settings = Settings(database=Path(tmp) / "b.db", workdir=Path(tmp) / "w")
        app = create_app(settings, start_jobs=False)
        with TestClient(app) as client:
            rng = np.random.default_rng(0)
            with app.state.sessions.begin() as s:
                _, token = create_token(s, "bench", "read")
                run = repo.create_run(s, kind="run", controller="ccmpc", params={}, event="aug2000")
                run.status = "running"
                traces = {n: rng.random(STEPS) for n in NAMES}
                repo.save_result(s, run, kpis={}, timings={}, traces=traces)
                run_id = run.id
            h = {"Authorization": f"Bearer {token}"}
            cases = {
                f"all {len(NAMES)} series, full ({STEPS} steps)": {"max_points": 100000},
                f"all {len(NAMES)} series, 2,000 points": {"max_points": 2000},
                "V_T2,V_T3,V_T4,V_T6, day 10-11": {
                    "names": "V_T2,V_T3,V_T4,V_T6",
                    "start": 9 * 86400,
                    "end": 10 * 86400,
                },
                "V_T1, full": {"names": "V_T1", "max_points": 100000},
            }
            print(f"GET /api/v1/runs/{{id}}/traces, 13-day run, median of {args.repeat}\n")
            print("| request | median ms | max ms | response KiB |")
            print("| --- | ---: | ---: | ---: |")
            for label, params in cases.items():
                times, size = [], 0
                for _ in range(args.repeat):
                    t0 = time.perf_counter()
                    r = client.get(f"/api/v1/runs/{run_id}/traces", params=params, headers=h)
                    times.append(time.perf_counter() - t0)
                    assert r.status_code == 200, r.text
                    size = len(r.content)
                print(
                    f"| {label} | {1e3 * statistics.median(times):.1f} | "
                    f"{1e3 * max(times):.1f} | {size / 1024:,.0f} |"
                )


if __name__ == "__main__":
    main()
