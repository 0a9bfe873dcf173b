"""Why a small forecast offset lowers CSO (the paper's finding 4.4): the offset b added
to some inflows only.

The paper's Tables 9-10 find the small offsets 0.005 and 0.02 m3/s worse than none; here they
lower CSO. This bench runs the MPC (``--formulation``, default the paper's) on each event with
the perfect forecast times ``--scale`` plus ``--offset`` m3/s on no inflow, on every inflow, on
``w1`` alone (the inflow that enters T1's delay cascade directly) and on all the others, and
prints total CSO, WWTP volume and each tank's CSO::

    python bench/offset_inflows.py --events oct2000,aug2008 --offset 0.02
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
from _common import event_data

from solver.controllers import make_controller
from solver.forecast import InflowForecast
from solver.plant import closed_loop
from solver.swmm import write_event_copy


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--events", default="oct2000,aug2008")
    ap.add_argument("--offset", type=float, default=0.02)
    ap.add_argument("--scale", type=float, default=1.0, help="scaled bias a on the same inflows")
    ap.add_argument("--formulation", default="paper")
    ap.add_argument("--first", default="w1", help="the inflow offset alone (default w1)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="offset-") as tmp:
        wd = Path(tmp)
        for event in args.events.split(","):
            data = event_data(event, wd)
            net, base = data.network, data.forecasts["mpc"]  # the MPC's: the perfect forecast
            inp = write_event_copy(net.inp_path, wd / f"{event}.inp", net.event(event))
            names = list(base.names)
            others = [n for n in names if n != args.first]
            for label, cols in (
                ("none", []),
                ("every inflow", names),
                (f"{args.first} alone", [args.first]),
                ("the others", others),
            ):
                mean = np.array(base.mean, dtype=float)
                for c in cols:
                    j = names.index(c)
                    mean[:, j] = args.scale * mean[:, j] + args.offset
                fc = InflowForecast(base.names, mean, base.std, base.dt, base.t0, base.meta)
                ctl = make_controller("mpc", net, formulation=args.formulation)
                k = closed_loop(net, ctl, inp, fc, actual=data.actual).kpis
                tanks = ", ".join(f"{t.name} {k.cso[t.name]:,.0f}" for t in net.tanks)
                print(
                    f"{event} a {args.scale:g} b {args.offset:g} on {label}: CSO {k.total:,.0f}, "
                    f"WWTP {k.wwtp:,.0f} | {tanks}",
                    flush=True,
                )


if __name__ == "__main__":
    main()
