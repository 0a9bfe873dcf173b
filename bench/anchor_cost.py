"""What anchoring the passive outflows costs per step (``MPCSettings.passive_anchor``).

The default controller with and without the anchor, alternated in one process on one event
(the perfect forecast), ``--repeat`` times each; prints the median work per step outside the
solver (controller time less solver time), the solves and the total CSO::

    python bench/anchor_cost.py --repeat 5 --event oct2005
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
from _common import event_data

from solver.controllers import make_controller
from solver.plant import closed_loop
from solver.swmm import write_event_copy


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--event", default="oct2005")
    args = ap.parse_args()
    runs: dict[tuple[str, bool], list[float]] = {}
    info: dict[tuple[str, bool], tuple[int, float]] = {}
    with tempfile.TemporaryDirectory(prefix="anchor-") as tmp:
        wd = Path(tmp)
        data = event_data(args.event, wd)
        net = data.network
        inp = write_event_copy(net.inp_path, wd / f"{args.event}.inp", net.event(args.event))
        for _ in range(args.repeat):
            for name in ("mpc", "ccmpc"):
                for anchor in (True, False):
                    ctl = make_controller(name, net, passive_anchor=anchor)
                    res = closed_loop(net, ctl, inp, data.forecasts[name], actual=data.actual)
                    t = res.timings
                    ms = (t["controller_s"] - t["solver_s"]) / t["steps"] * 1e3
                    runs.setdefault((name, anchor), []).append(ms)
                    info[(name, anchor)] = (int(t["solves"]), float(res.kpis.total))
    print(f"{args.event}, medians of {args.repeat}: non-solver ms per step, solves, CSO m3")
    for (name, anchor), values in runs.items():
        solves, cso = info[(name, anchor)]
        label = "anchored" if anchor else "beta V"
        print(f"{name:6s} {label:9s} {np.median(values):.3f} ms  {solves:4d}  {cso:,.0f}")


if __name__ == "__main__":
    main()
