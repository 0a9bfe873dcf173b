"""The default CC-MPC's chance constraints against the weight of their slacks.

The slacks c and s of (11)/(13)/(26)/(29) cost ``[weights] slack`` (10 per m3, the paper's; a
tank's own ``slack_weight`` where the description gives one) while an overflow costs the tank's
priority weight, thousands of times more: a plan rather buys a slack than holds water elsewhere,
so on many near-limit steps it accepts a quantile above the maximum.
This bench runs the Monte Carlo of ``ccmpc montecarlo`` (the default controller, ``--runs`` seeds
on every ``--events`` event) for each slack weight in ``--slacks``, and with T5's orifice line
instead of its identified beta (``--t5-line``), and prints per event the median total CSO and,
per tank, the near-limit violation frequency, the plans' own expected one and the "met" one.

    python bench/chance_slack.py --runs 20 --slacks 10,1e4,1e6 --t5-line
    python bench/chance_slack.py --runs 20 --slacks "" --tank-slacks T6:1e4,T6:1e5
"""

from __future__ import annotations

import argparse
import tempfile
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np

from solver.controllers import make_controller
from solver.model import truncated_quantile
from solver.network import Network, load_network
from solver.plant import RunParams, closed_loop, forecast_for, perfect_forecast
from solver.studies import TankViolations, violations
from solver.swmm import write_event_copy

Task = tuple[str, str, int, str]  # variant, event, seed, workdir


def variant_network(variant: str) -> Network:
    """``slack=<w>``: the network's slack weight w (every tank without its own
    ``slack_weight``; the description gives T6 one); ``<tank>:slack=<w>``: that tank's own;
    ``t5line``: T5 drains by its orifice's line."""
    net = load_network("astlingen")
    if variant == "t5line":
        tanks = tuple(replace(t, model_beta=None) if t.name == "T5" else t for t in net.tanks)
        return replace(net, tanks=tanks)
    name, _, spec = variant.rpartition(":")
    weight = float(spec.removeprefix("slack="))
    if name:
        net.tank(name)  # an unknown tank raises here
        tanks = tuple(replace(t, slack_weight=weight) if t.name == name else t for t in net.tanks)
        return replace(net, tanks=tanks)
    return replace(net, weights=replace(net.weights, slack=weight))


def one(task: Task) -> tuple[Task, float, dict[str, TankViolations]]:
    variant, event, seed, workdir = task
    net = variant_network(variant)
    wd = Path(workdir)
    actual = perfect_forecast(net, event, wd)
    forecast = forecast_for(RunParams(event=event, controller="ccmpc", seed=seed), actual)
    controller = make_controller("ccmpc", net)
    inp = write_event_copy(net.inp_path, wd / f"{event}-{variant}-{seed}.inp", net.event(event))
    res = closed_loop(net, controller, inp, forecast, actual=actual)
    return task, float(res.kpis.total), violations(res, net, truncated_quantile(0.9))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--events", default="aug2000,oct2000,oct2005,aug2008")
    ap.add_argument("--slacks", default="10,1e4,1e6", help="slack weights per m3, comma-separated")
    ap.add_argument("--tank-slacks", default="", help="one tank's weights, e.g. T6:1e4,T6:1e5")
    ap.add_argument("--t5-line", action="store_true", help="also T5 on its orifice's line")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    variants = [f"slack={w}" for w in filter(None, args.slacks.split(","))]
    for item in filter(None, args.tank_slacks.split(",")):
        tank, _, w = item.partition(":")
        variants.append(f"{tank}:slack={w}")
    variants += ["t5line"] if args.t5_line else []
    events = args.events.split(",")
    with tempfile.TemporaryDirectory(prefix="chance-slack-") as tmp:
        tasks = [(v, e, s, tmp) for v in variants for e in events for s in range(args.runs)]
        with ProcessPoolExecutor(args.workers) as ex:
            done = list(ex.map(one, tasks))
    print(f"{args.runs} draws per event; per tank: near-limit frequency / expected / met")
    for v in variants:
        for e in events:
            rows = [(total, viol) for (tv, te, _, _), total, viol in done if (tv, te) == (v, e)]
            agg: dict[str, TankViolations] = {}
            for _, viol in rows:
                for name, tv in viol.items():
                    agg.setdefault(name, TankViolations()).add(tv)
            cells = " | ".join(
                f"{n} {_f(a.near_frequency)}/{_f(a.near_expected_frequency)}/{_f(a.met_frequency)}"
                for n, a in agg.items()
            )
            median = float(np.median([t for t, _ in rows]))
            print(f"{v:14s} {e:8s} CSO {median:8,.0f} | {cells}", flush=True)


def _f(x: float | None) -> str:
    return "-" if x is None else f"{x:.3f}"


if __name__ == "__main__":
    main()
