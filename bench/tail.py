"""Solve times of the coarse horizon tail against the fine horizons, in one run.

On the 16 recorded oct2005 states of tests/solver/data/qp_states.json (8 MPC, 8 CC-MPC; their
windows extended by the last row, as past an event's end), each configuration is built once and
the states solved in turn ``--repeat`` times; prints the median solve time (ms) per controller
and its ratio to the first config. Run from the repository root::

    python bench/tail.py [--solver highs] [--repeat 5] [--configs 24,24+6x6,24+12x6,48,96]

A config is ``N`` or ``N+MxE``: N fine steps and M tail steps of E fine steps each.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from _common import machine_info, markdown_table

from solver.model import build_model
from solver.network import load_network
from solver.qp import MPCProblem, MPCSettings

DATA = Path(__file__).resolve().parent.parent / "tests" / "solver" / "data" / "qp_states.json"


def config(spec: str) -> tuple[int, int, int]:
    """(N, M, E) of ``N`` or ``N+MxE``."""
    n, _, tail = spec.partition("+")
    if not tail:
        return int(n), 0, 6
    m, _, e = tail.partition("x")
    return int(n), int(m), int(e)


def pad(a: np.ndarray, rows: int) -> np.ndarray:
    """The first ``rows`` rows of ``a`` extended by its last row."""
    return np.vstack([a, np.repeat(a[-1:], max(rows - len(a), 0), axis=0)])[:rows]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--solver", default="highs")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--configs", default="24,24+6x6,24+12x6,48,96")
    args = ap.parse_args(argv)
    model = build_model(load_network("astlingen"))
    data = json.loads(DATA.read_text())
    specs = args.configs.split(",")
    med: dict[tuple[str, str], float] = {}
    for ctrl in ("mpc", "ccmpc"):
        cases = [
            tuple(
                np.array(s[k], dtype=float) for k in ("x0", "w_mean", "w_std", "var_x0", "u_prev")
            )
            for s in data[ctrl]
        ]
        for spec in specs:
            n, m, e = config(spec)
            s = MPCSettings(
                horizon=n, chance=ctrl == "ccmpc", solver=args.solver, tail_steps=m, tail_every=e
            )
            p = MPCProblem(model, s)
            times = []
            windows = [(c[0], pad(c[1], p.Nf), pad(c[2], p.Nf), c[3], c[4]) for c in cases]
            for _ in range(args.repeat):  # the states in turn: no solve repeats the one before
                for x0, W, S, vx, up in windows:
                    times.append(p.solve(x0, W, S, vx, up).solve_time)
            med[(ctrl, spec)] = float(np.median(times)) * 1e3
    print("\n".join(f"- {ln}" for ln in machine_info()))
    print(f"- solver {args.solver}, {args.repeat} solves of each of 8 states per controller\n")
    rows = []
    for spec in specs:
        n, m, e = config(spec)
        row = [spec, str(n + m * e)]
        for ctrl in ("mpc", "ccmpc"):
            t = med[(ctrl, spec)]
            row += [f"{t:.1f}", f"{t / med[(ctrl, specs[0])]:.2f}"]
        rows.append(row)
    headers = ["config", "fine steps spanned", "mpc ms", "ratio", "ccmpc ms", "ratio"]
    print(markdown_table(headers, rows, right=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
