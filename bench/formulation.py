"""The MPC formulations side by side: the paper's accumulated overflow cost against the
alternatives, closed loop on every event, for mpc and ccmpc, in one process run.

Per event: the floor (:func:`solver.studies.limit.event_floor`), the all-open run (static) and each
controller with each variant. A variant is ``NAME`` or ``NAME:FIELD=VALUE[;FIELD=VALUE]`` with
:class:`MPCSettings` fields, e.g. ``paper`` (overflow_cost accumulated, eq. 45), ``volume``
(overflow_cost volume), ``priority`` (volume plus the terminal cost of stored water),
``priority:terminal_weight=0.05``, ``priority:tail_steps=12`` (a coarse tail of 12 x 30 min,
:mod:`solver.qp.tail`). Columns: total CSO, its distance to the floor, WWTP volume,
the overflow-priority measure (:func:`solver.evaluation.kpi.overflow_priority`, sum W_tank CSO_tank)
and its change against the all-open run (negative: better than all-open) and the median solve time
of the steps that solved. Run from the repository
root::

    python bench/formulation.py [--events aug2000,oct2000,oct2005,aug2008]
        [--variants paper,priority] [--controllers mpc,ccmpc] [--solver piqp] [--horizon 24]
        [--network NAME_OR_TOML]   # e.g. the paper-like series of ``ccmpc series --paper``
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import numpy as np
from _common import event_data, machine_info, markdown_table, work_directory

from solver.controllers import StaticController, make_controller
from solver.evaluation import KPIs
from solver.plant import closed_loop
from solver.qp import FORMULATIONS, MPCSettings
from solver.studies import event_floor
from solver.swmm import write_event_copy

NAMED: dict[str, dict[str, Any]] = {
    **{k: dict(v) for k, v in FORMULATIONS.items()},
    "volume": {"overflow_cost": "volume"},
}


def variant(spec: str) -> dict[str, Any]:
    """The MPCSettings overrides of ``NAME[:FIELD=VALUE;...]``."""
    name, _, rest = spec.partition(":")
    if name not in NAMED:
        raise SystemExit(f"unknown variant {name!r}; choose one of {', '.join(NAMED)}")
    out: dict[str, Any] = dict(NAMED[name])
    fields = MPCSettings.__dataclass_fields__
    for item in filter(None, rest.split(";")):
        key, _, value = item.partition("=")
        if key not in fields:
            raise SystemExit(f"variant {spec!r}: unknown MPCSettings field {key!r}")
        kind = type(getattr(MPCSettings(), key))
        if kind is bool:  # bool("False") would be True
            if value.lower() not in ("true", "false", "1", "0"):
                raise SystemExit(f"variant {spec!r}: {key} must be true or false, not {value!r}")
            out[key] = value.lower() in ("true", "1")
        else:
            out[key] = kind(value)
    return out


def kpi_row(
    event: str, run: str, k: KPIs, floor: float, static: KPIs | None, ms: str = ""
) -> list[str]:
    d_pri = (
        ""
        if static is None
        else f"{100 * (k.overflow_priority / static.overflow_priority - 1):+.2f} %"
    )
    d_cso = "" if static is None else f"{100 * (k.total / static.total - 1):+.2f} %"
    return [
        event,
        run,
        f"{k.total:,.0f}",
        d_cso,
        f"{k.total - floor:+,.0f}",
        f"{k.wwtp:,.0f}",
        f"{k.overflow_priority / 1e6:.2f}",
        d_pri,
        ms,
    ]


def side_by_side(
    runs: dict[tuple[str, str, str], KPIs],
    statics: dict[str, tuple[KPIs, float]],
    ref: str,
    other: str,
    controllers: list[str],
) -> str:
    """Variant ``other`` against ``ref`` per event and controller, one row each."""
    rows = []
    for event, (st, floor) in statics.items():
        rows.append(
            [event, "static", f"{st.total:,.0f}", "", "", f"{st.total - floor:+,.0f}", ""]
            + [f"{st.overflow_priority / 1e6:.2f}e6"]
        )
        for c in controllers:
            a, b = runs[(event, c, ref)], runs[(event, c, other)]
            pa, pb = (100 * (k.overflow_priority / st.overflow_priority - 1) for k in (a, b))
            rows.append(
                [
                    event,
                    c,
                    f"{a.total:,.0f}",
                    f"{b.total:,.0f}",
                    f"{100 * (b.total / a.total - 1):+.2f} %",
                    f"{a.total - floor:+,.0f} / {b.total - floor:+,.0f}",
                    f"{a.wwtp:,.0f} / {b.wwtp:,.0f}",
                    f"{pa:+.2f} % / {pb:+.2f} %",
                ]
            )
    headers = [
        "event",
        "ctrl",
        f"CSO {ref}",
        f"CSO {other}",
        "change",
        "to floor",
        "WWTP m3",
        "priority vs all-open",
    ]
    return markdown_table(headers, rows, right=2)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--events", default="aug2000,oct2000,oct2005,aug2008")
    ap.add_argument("--controllers", default="mpc,ccmpc")
    ap.add_argument("--variants", default="paper,volume,priority")
    ap.add_argument("--solver", default="piqp")
    ap.add_argument("--horizon", type=int, default=24)
    ap.add_argument("--network", default="astlingen", help="a shipped name or a .toml path")
    args = ap.parse_args(argv)
    variants = {v: variant(v) for v in args.variants.split(",")}
    t0 = time.perf_counter()
    rows = []
    runs: dict[tuple[str, str, str], KPIs] = {}
    statics: dict[str, tuple[KPIs, float]] = {}
    with work_directory(None) as wd:
        for event in args.events.split(","):
            data = event_data(event, wd, args.network)
            net = data.network
            floor = event_floor(net, event, wd).floor
            inp = write_event_copy(net.inp_path, wd / f"{event}-form.inp", net.event(event))
            static = closed_loop(net, StaticController(net), inp, None).kpis
            statics[event] = (static, floor)
            rows.append(kpi_row(event, "static", static, floor, None))
            rows[-1][4] = f"{static.total - floor:+,.0f} (floor {floor:,.0f})"
            for ctrl in args.controllers.split(","):
                for name, over in variants.items():
                    opts = {"horizon": args.horizon, "solver": args.solver} | over
                    c = make_controller(ctrl, net, **opts)
                    res = closed_loop(net, c, inp, data.forecasts[ctrl], actual=data.actual)
                    Path(inp).with_suffix(".rpt").unlink(missing_ok=True)
                    solved = res.traces["solved"] > 0
                    ms = float(np.median(res.traces["solve_time"][solved])) * 1e3
                    rows.append(
                        kpi_row(event, f"{ctrl} {name}", res.kpis, floor, static, f"{ms:.1f}")
                    )
                    runs[(event, ctrl, name)] = res.kpis
                    print(
                        f"{event} {ctrl} {name}: {res.kpis.total:,.0f} m3 "
                        f"({time.perf_counter() - t0:.0f} s)",
                        flush=True,
                    )
    headers = [
        "event",
        "run",
        "CSO m3",
        "vs all-open",
        "to floor m3",
        "WWTP m3",
        "priority 1e6",
        "priority vs all-open",
        "solve ms (median)",
    ]
    print()
    print("\n".join(f"- {ln}" for ln in machine_info()))
    print(f"- solver {args.solver}, horizon {args.horizon}")
    print(markdown_table(headers, rows, right=2))
    names = list(variants)
    for other in names[1:]:
        print(f"\n{other} against {names[0]} (to floor: {names[0]} / {other}, m3):\n")
        print(side_by_side(runs, statics, names[0], other, args.controllers.split(",")))
    print(f"\ntotal {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
