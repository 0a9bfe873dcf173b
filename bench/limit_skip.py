"""The skip rule on networks with a flow limit: solves, time and KPIs with the rule and without.

A network with a flow limit of its description (``[[limits]]``: a plant's capacity, a pipe's)
is where a utility's network differs from Astlingen. For each network (``--networks``: shipped
names, description files, ``scale:K`` for bench/scale.py's tree of K tanks with its plant
limit, ``scale:K:H`` for its storm in a run of H hours) and controller (``--controllers``), on
the network's default event with the perfect forecast, it runs the closed loop twice in one
process: with the controller's default skip rule (``skip_fill`` 0.9) and with
``skip_fill = 0`` (a solve at every step), and prints each as "rule / every step": the solves,
the wall time, the total CSO and WWTP volume, all flooding, and the volume the controlled
outlets passed over the flow limits (``solver.evaluation.volume_over_limits``).

    python bench/limit_skip.py [--networks theta,tests/solver/data/pumptank.toml,scale:24]
    python bench/limit_skip.py --networks scale:24:48,scale:96:24 --controllers ccmpc
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import solver  # noqa: F401  # first: its CCMPC_BLAS_THREADS (OpenBLAS's threads) before numpy

# isort: split
from _common import bench_network, machine_info, markdown_table

from solver.controllers import make_controller
from solver.evaluation import volume_over_limits
from solver.plant import RunParams, closed_loop, perfect_forecast
from solver.plant.params import forecast_for
from solver.swmm import write_event_copy

NETWORKS = (
    "theta",
    "tests/solver/data/weirtank.toml",
    "tests/solver/data/pumptank.toml",
    "scale:24",
)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--networks", default=",".join(NETWORKS))
    ap.add_argument("--controllers", default="mpc,ccmpc")
    args = ap.parse_args(argv)
    t_start = time.perf_counter()
    body: list[list[str]] = []
    with tempfile.TemporaryDirectory(prefix="ccmpc-limits-") as tmp:
        wd = Path(tmp)
        for spec in [s for s in args.networks.split(",") if s]:
            net = bench_network(spec, wd)
            event = net.default_event
            actual = perfect_forecast(net, event, wd)
            for name in [c for c in args.controllers.split(",") if c]:
                steer_by = forecast_for(RunParams(event=event, controller=name), actual)
                got: dict[str, dict[str, float]] = {}
                for label, over in (("rule", {}), ("every step", {"skip_fill": 0.0})):
                    ctl = make_controller(name, net, **over)
                    inp = write_event_copy(net.inp_path, wd / f"{name}.inp", net.event(event))
                    r = closed_loop(net, ctl, inp, steer_by, actual=actual)
                    k = r.kpis
                    got[label] = {
                        "solves": r.timings["solves"],
                        "steps": r.timings["steps"],
                        "wall": r.timings["wall_s"],
                        "cso": k.total,
                        "wwtp": k.wwtp,
                        "flooding": k.flooding,
                        "over": volume_over_limits(net, r.traces),
                    }
                a, b = got["rule"], got["every step"]
                body.append(
                    [
                        spec,
                        name,
                        f"{a['solves']:.0f} / {b['solves']:.0f} of {a['steps']:.0f}",
                        f"{a['wall']:.2f} / {b['wall']:.2f}",
                        f"{a['cso']:,.1f} / {b['cso']:,.1f}",
                        f"{a['wwtp']:,.1f} / {b['wwtp']:,.1f}",
                        f"{a['flooding']:,.1f} / {b['flooding']:,.1f}",
                        f"{a['over']:,.2f} / {b['over']:,.2f}",
                    ]
                )
                print(" | ".join(body[-1]), flush=True)
    cmd = " ".join(["python bench/limit_skip.py", *(sys.argv[1:] if argv is None else argv)])
    print()
    print("## The skip rule on networks with a flow limit")
    print()
    for line in machine_info():
        print(f"- {line}")
    print(f"- command: `{cmd}`")
    print("- each cell: with the skip rule / a solve at every step")
    print()
    headers = [
        "network",
        "controller",
        "solves",
        "wall s",
        "CSO m3",
        "WWTP m3",
        "flooding m3",
        "over the limits m3",
    ]
    print(markdown_table(headers, body, right=2))
    print()
    print(f"Total run time: {time.perf_counter() - t_start:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
