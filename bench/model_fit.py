"""The internal model against SWMM: prediction errors and closed-loop KPIs of the
default model and of the model re-identified by :mod:`solver.studies.identify`, side by side.

1. SWMM runs of the four events all open and with the settings today's MPC (HiGHS) applied
   are recorded on the model's grid (:func:`solver.studies.identify.record_plant`).
2. The passive tanks' betas (least squares, ``outflow = beta V``) and the delays are
   identified on the IDENTIFY events only; every table marks which rows are held out.
3. Per event and model: the open-loop totals (tank overflow and plant volume; all-open runs
   with the model's own fully open flows ``beta V``, MPC runs with SWMM's controlled flows)
   and the RMSE (bias) of T1's and T5's volume 1, 12 and 24 steps ahead from SWMM's state.
4. Closed loop (``--closed-loop``): mpc and ccmpc with HiGHS, default and identified model,
   on the four events and (``--series``) the paper-like series; total CSO and WWTP volume.

Run from the repository root::

    python bench/model_fit.py [--closed-loop] [--series] [--workdir DIR]
"""

from __future__ import annotations

import argparse
import uuid
from pathlib import Path
from typing import Literal

import numpy as np
from _common import markdown_table, work_directory

from solver.controllers import make_controller
from solver.forecast import synthetic
from solver.model import build_model
from solver.network import Network, load_network
from solver.plant import RunParams, closed_loop, perfect_forecast, run
from solver.studies import PAPER_LIKE, build_recipe
from solver.studies import identify as ident
from solver.swmm import write_event_copy

EVENTS = ("aug2000", "oct2000", "oct2005", "aug2008")
IDENTIFY = ("aug2000", "oct2000")
KS = (1, 12, 24)


def records(net: Network, wd: Path) -> dict[tuple[str, str], ident.PlantRecord]:
    out = {}
    for ev in EVENTS:
        out[(ev, "open")] = ident.record_plant(net, ev, wd)
        res = run(RunParams(event=ev, controller="mpc", solver="highs"), wd / "runs")
        names = [f"setting_{t.orifice.name}" for t in net.controlled]
        settings = np.stack([res.traces[n] for n in names], axis=1)
        out[(ev, "mpc")] = ident.record_plant(net, ev, wd, settings)
    return out


def prediction_rows(
    models: dict[str, Network], recs: dict[tuple[str, str], ident.PlantRecord]
) -> list[list[str]]:
    """Per run: SWMM's totals, then each model's (the last row: the default model with the
    passive tanks' real orifice curve, a replay only: no LP model)."""
    rows = []
    Passive = Literal["model", "orifice"]
    variants: list[tuple[str, Network, Passive]] = [(nm, n, "model") for nm, n in models.items()]
    variants.append(("orifice curve (replay)", models["default"], "orifice"))
    for (ev, run_kind), rec in recs.items():
        held = "" if ev in IDENTIFY else " (held out)"
        dt = rec.dt
        swmm = f"{rec.overflow.sum() * dt:,.0f} / {rec.wwtp.sum() * dt:,.0f}"
        rows.append([f"{ev} {run_kind}{held}", "SWMM", swmm] + [""] * len(KS))
        ctrl: Literal["model", "measured"] = "model" if run_kind == "open" else "measured"
        for name, net, passive in variants:
            m = build_model(net)
            ol = ident.replay(m, rec, 10**9, ctrl=ctrl, passive=passive)
            cells = []
            for k in KS:
                e = ident.tank_errors(rec, ident.replay(m, rec, k, passive=passive))
                cells.append(" ".join(f"{e['rmse'][i]:.0f} ({e['bias'][i]:+.0f})" for i in (0, 4)))
            total = f"{ol.overflow.sum():,.0f} / {ol.wwtp.sum():,.0f}"
            rows.append(["", name, total, *cells])
    return rows


def decomposition_rows(
    net: Network, recs: dict[tuple[str, str], ident.PlantRecord]
) -> list[list[str]]:
    """Open loop over each all-open run: the model as it is, then with SWMM's outflows of the
    controlled tanks, then of every tank (what is left: the routing of the inflows)."""
    m = build_model(net)
    rows = []
    for ev in EVENTS:
        rec = recs[(ev, "open")]
        runs = [
            ident.replay(m, rec, 10**9, ctrl="model"),
            ident.replay(m, rec, 10**9, ctrl="measured"),
            ident.replay(ident.all_driven(m), rec, 10**9, ctrl="measured"),
        ]
        swmm = (rec.overflow.sum() * rec.dt, rec.wwtp.sum() * rec.dt)
        row = [ev, f"{swmm[0]:,.0f} / {swmm[1]:,.0f}"]
        row += [
            f"{r.overflow.sum() - swmm[0]:+,.0f} / {r.wwtp.sum() - swmm[1]:+,.0f}" for r in runs
        ]
        rows.append(row)
    return rows


def closed(net: Network, event: str, ctrl: str, wd: Path) -> tuple[float, float]:
    actual = perfect_forecast(net, event, wd / "cache")
    forecast = synthetic(actual, bound=0.0 if ctrl == "mpc" else 0.5)
    controller = make_controller(ctrl, net, horizon=24, solver="highs")
    inp = write_event_copy(
        net.inp_path, wd / f"{event}-{ctrl}-{uuid.uuid4().hex[:8]}.inp", net.event(event)
    )
    try:
        res = closed_loop(net, controller, inp, forecast, actual=actual)
    finally:
        inp.unlink(missing_ok=True)
        inp.with_suffix(".rpt").unlink(missing_ok=True)
    return res.kpis.total, res.kpis.wwtp


def closed_rows(cases: list[tuple[str, dict[str, Network]]], wd: Path) -> list[list[str]]:
    """cases: (event, model name -> network); the first model is the reference."""
    rows = []
    for ev, nets in cases:
        for ctrl in ("mpc", "ccmpc"):
            kpis = [closed(n, ev, ctrl, wd) for n in nets.values()]
            c0 = kpis[0][0]
            row = [ev, ctrl, f"{c0:,.0f}"]
            row += [f"{c:,.0f} ({(c - c0) / c0 * 100:+.2f} %)" for c, _ in kpis[1:]]
            row += [" / ".join(f"{w:,.0f}" for _, w in kpis)]
            rows.append(row)
            print(" | ".join(row), flush=True)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--closed-loop", action="store_true")
    ap.add_argument("--series", action="store_true", help="also the paper-like series")
    ap.add_argument("--workdir", default=None)
    args = ap.parse_args()
    with work_directory(args.workdir) as wd:
        net = load_network("astlingen")
        recs = records(net, wd)
        fit = [recs[(ev, kind)] for ev in IDENTIFY for kind in ("open", "mpc")]
        betas = {t.name: ident.fit_beta(fit, net, t.name) for t in net.passive}
        delays = ident.fit_delays(fit, net)
        print(
            "identified betas (1/s):",
            {k: f"{v:.3e}" for k, v in betas.items()},
            "orifice:",
            {t.name: f"{t.beta:.3e}" for t in net.passive},
        )
        print("identified delays (steps):", delays)
        models = {
            "default": net,
            "beta (LS)": ident.variant(net, betas),
            "T5 beta (LS)": ident.variant(net, {"T5": betas["T5"]}),
            "delays": ident.variant(net, None, delays),
            "beta + delays": ident.variant(net, betas, delays),
        }
        heads = ["run", "model", "tank overflow / plant, m3"]
        heads += [f"k={k}: T1, T5 RMSE (bias) m3" for k in KS]
        print(markdown_table(heads, prediction_rows(models, recs)))
        heads = [
            "all-open run",
            "SWMM overflow / plant",
            "model - SWMM",
            "+ SWMM's controlled outflows",
            "+ SWMM's passive outflows",
        ]
        print(markdown_table(heads, decomposition_rows(net, recs)))
        if not args.closed_loop:
            return

        def closed_models(n: Network) -> dict[str, Network]:
            return {
                "default": n,
                "beta (LS)": ident.variant(n, betas),
                "T5 beta (LS)": ident.variant(n, {"T5": betas["T5"]}),
            }

        cases = [(ev, closed_models(net)) for ev in EVENTS]
        if args.series:
            s = build_recipe(net, PAPER_LIKE, wd / "series")
            cases.append((s.name, closed_models(load_network(str(s.toml)))))
        names = list(closed_models(net))
        heads = ["event", "ctrl", f"CSO {names[0]}", *(f"CSO {n}" for n in names[1:])]
        heads += ["WWTP " + " / ".join(names)]
        print(markdown_table(heads, closed_rows(cases, wd)))


if __name__ == "__main__":
    main()
