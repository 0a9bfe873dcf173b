"""How the prediction horizon N changes closed-loop results and cost of MPC and CC-MPC.

    python bench/horizon.py [--event oct2005] [--horizons 12 24 48] [--workers 2]
                            [--outflow-limit linear|orifice] [--out FILE]

Runs MPC (perfect forecast) and the baseline CC-MPC for each horizon, in worker processes, and
prints total CSO, river/creek, WWTP volume, the weighted cost, solves and solver seconds.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from solver.plant import RunParams
from solver.studies import grid, run_members


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--event", default="oct2005")
    ap.add_argument("--horizons", type=int, nargs="+", default=[12, 24, 48])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--outflow-limit", default="linear", choices=["linear", "orifice"])
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    members = grid(RunParams(event=args.event), controller=["mpc", "ccmpc"], horizon=args.horizons)
    with tempfile.TemporaryDirectory() as wd:
        results = run_members(members, wd, workers=args.workers)
    lines = [
        f"Horizon study, event {args.event}, outflow limit {args.outflow_limit}",
        "",
        "| controller | N | total CSO m3 | river | creek | WWTP m3 | weighted cost | solves "
        "| solver s | wall s |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for res in results:
        p = res.params
        if not res.ok or res.result is None:
            lines.append(f"| {p.controller} | {p.horizon} | failed: {res.error} |")
            continue
        k, t = res.result.kpis, res.result.timings
        lines.append(
            f"| {p.controller} | {p.horizon} | {k.total:,.0f} | {k.river:,.0f} | {k.creek:,.0f} "
            f"| {k.wwtp:,.0f} | {k.weighted_cost:,.0f} | {t['solves']:.0f} "
            f"| {t['solver_s']:.1f} | {t['wall_s']:.1f} |"
        )
    text = "\n".join(lines)
    print(text)
    if args.out:
        args.out.write_text(text + "\n")


if __name__ == "__main__":
    main()
