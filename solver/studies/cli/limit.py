"""``ccmpc limit``: an event's floor, its whole-event optimum, and each controller against them.

The floor and the optimum are :mod:`solver.studies.limit`; the controllers are ordinary closed-loop
runs (:func:`solver.plant.simulation.run`) with the default parameters. The tables are the paper's
CSO and WWTP tables with the volume balance, the spill counts (12/24 rule) and each column's
distance to the floor (:mod:`solver.evaluation.extra`).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import typer

from solver.evaluation import Scenario, build_report, controller_label, write_atomic
from solver.plant import RunParams, json_safe, run
from solver.studies.cli.options import (
    DEFAULTS,
    EventOpt,
    NetworkOpt,
    WorkdirOpt,
    check_output,
    fail,
    open_workdir,
    validated,
)
from solver.studies.limit import ASSUMPTIONS, Floor, distance, event_floor, event_optimum


def _floor_text(f: Floor) -> str:
    lines = [
        f"**Floor of {f.event} ({f.network})**",
        "",
        "| | m3 |",
        "| :--- | ---: |",
        f"| total CSO, all outlets open | {f.all_open:,.0f} |",
        f"| of it upstream of control (structures that are not tanks) | {f.upstream:,.0f} |",
        f"| of it from the tanks | {f.tanks_all_open:,.0f} |",
        f"| the tanks as one bucket of {f.storage:,.0f} m3: its least spill | {f.bucket:,.0f} |",
        f"| floor (upstream + bucket) | {f.floor:,.0f} ({f.floor_pct:+.2f} %) |",
        f"| avoidable at most (all-open - floor) | {f.avoidable:,.0f} |",
        "",
        f"Plant capacity {f.capacity:.4f} m3/s ({f.capacity_source}). Not a floor, for "
        f"comparison: the all-open run spills {f.below_capacity:,.0f} m3 while the plant runs "
        f"under {100 * (1 - f.tolerance):g} % of it ({f.steps_below} of {f.steps} steps). "
        "Assumptions:",
        "",
    ]
    lines += [f"- {a}" for a in ASSUMPTIONS]
    return "\n".join(lines) + "\n"


def limit(
    ctx: typer.Context,
    event: EventOpt = DEFAULTS.event,
    network: NetworkOpt = DEFAULTS.network,
    capacity: Annotated[
        float | None,
        typer.Option(help="Plant capacity, m3/s (default: the all-open run's peak inflow)."),
    ] = None,
    tolerance: Annotated[
        float, typer.Option(help="Plant flow within this fraction of capacity = at capacity.")
    ] = 0.01,
    controllers: Annotated[
        str, typer.Option(help="Comma-separated controllers to compare with the floor.")
    ] = "static,mpc,ccmpc",
    optimum: Annotated[
        bool, typer.Option(help="Also the whole-event optimum of the internal model.")
    ] = True,
    every: Annotated[
        int, typer.Option(help="Re-solve the optimum every this many steps (0: once).")
    ] = 0,
    workdir: WorkdirOpt = None,
    json_path: Annotated[
        Path | None, typer.Option("--json", help="Write the floor, optimum and KPIs here.")
    ] = None,
) -> None:
    """The floor of an event's total CSO, its whole-event optimum, and the controllers' distance
    to the floor."""
    names = [c.strip() for c in controllers.split(",") if c.strip()]
    base = RunParams(event=event, network=network)
    net = validated(ctx, base)
    base = base.for_network(net)  # theta's default event is "model"
    ev = str(base.event)
    for c in names:
        validated(ctx, RunParams(event=base.event, network=network, controller=c))
    if capacity is not None and capacity <= 0.0:
        raise typer.BadParameter("must be > 0", ctx=ctx, param_hint="'--capacity'")
    if not 0.0 <= tolerance < 1.0:
        raise typer.BadParameter("must be in [0, 1)", ctx=ctx, param_hint="'--tolerance'")
    if every < 0:
        raise typer.BadParameter("must be >= 0", ctx=ctx, param_hint="'--every'")
    check_output(ctx, json_path, "--json", "file")
    check_output(ctx, workdir, "--workdir")
    scenarios: list[Scenario] = []
    data: dict[str, Any] = {"network": net.name, "event": base.event}
    with open_workdir(workdir) as wd:
        try:
            f = event_floor(net, ev, wd, capacity, tolerance)
            for c in names:
                p = RunParams(event=base.event, network=network, controller=c)
                r = run(p, wd)
                scenarios.append(
                    Scenario(controller_label(c), c, r.kpis, p.to_dict(), dict(r.timings))
                )
            if optimum:
                o = event_optimum(net, ev, wd, every)
                label = "Optimum" if every == 0 else f"Optimum /{every}"
                scenarios.append(
                    Scenario(
                        label,
                        "optimum",
                        o.result.kpis,
                        dict(o.result.params),
                        dict(o.result.timings),
                    )
                )
                data["optimum"] = o.to_dict()
        except Exception as exc:
            raise fail(f"limit failed: {type(exc).__name__}: {exc}") from None
    typer.echo(_floor_text(f))
    report = (
        build_report(scenarios, title=f"{base.event}: controllers against the floor", floor=f.floor)
        if scenarios
        else None
    )
    if report is not None:
        typer.echo(report.to_markdown())
    data["floor"] = f.to_dict()
    data["runs"] = [
        {
            "label": s.label,
            "controller": s.controller,
            "kpis": s.kpis.to_dict() if s.kpis else None,
            **(distance(s.kpis.total, f) if s.kpis else {}),
        }
        for s in scenarios
    ]
    if report is not None:
        data["report"] = report.to_dict()
    if json_path is not None:
        try:
            json_path.parent.mkdir(parents=True, exist_ok=True)
            write_atomic(json_path, json.dumps(json_safe(data), indent=2, allow_nan=False) + "\n")
        except (OSError, ValueError) as exc:
            raise fail(f"cannot write {json_path}: {exc}") from None
        typer.echo(f"Wrote {json_path}", err=True)
