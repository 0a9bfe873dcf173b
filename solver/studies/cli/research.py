"""The research commands: ``simulate``, ``sweep``, ``events``, ``reproduce`` and ``montecarlo``;
closed-loop runs and the paper's experiments, no service or database.

Every command checks its parameters and every path it will write (``--out``, ``--json``,
``--workdir``) before it runs or writes anything (:func:`solver.studies.cli.options.check_output`).
"""

from __future__ import annotations

import contextlib
import json
import sys
from collections.abc import Iterator
from dataclasses import replace
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any

import typer

from solver.controllers import CONTROLLERS, controllers_where
from solver.network import NetworkError, load_network
from solver.plant import Progress, RunParams, SimulationResult, run
from solver.studies.cli import options
from solver.studies.cli.options import (
    DEFAULTS,
    EventOpt,
    ExecutorOpt,
    FormulationOpt,
    HorizonOpt,
    NetworkOpt,
    SolverOpt,
    UncertaintyOpt,
    WorkdirOpt,
    WorkersOpt,
    bounds,
    check_output,
    fail,
    open_workdir,
    validated,
)


class FamilyName(StrEnum):
    """The choices of ``sweep --family``: :data:`solver.studies.experiments.ALL_FAMILIES`."""

    gamma = "gamma"
    bound = "bound"
    scale = "scale"
    offset = "offset"
    paper = "paper"


@contextlib.contextmanager
def _percent_bar(desc: str | None) -> Iterator[Progress | None]:
    """A progress bar (percent of the simulated time) on stderr when it is a terminal; else
    none (``None``: the run reports no progress), without importing tqdm."""
    if not sys.stderr.isatty():
        yield None
        return
    from tqdm import tqdm

    with tqdm(total=100, unit="%", desc=desc) as bar:

        def progress(done: float, total: float) -> None:
            bar.n = round(100.0 * done / total) if total > 0 else 100
            bar.refresh()

        yield progress


def _format_timings(t: dict[str, float]) -> str:
    nan = float("nan")
    return (
        f"wall {t.get('wall_s', nan):.2f} s, solver {t.get('solver_s', nan):.2f} s, "
        f"SWMM {t.get('swmm_s', nan):.2f} s, {int(t.get('steps', 0))} steps, "
        f"{int(t.get('solves', 0))} solves"
    )


def _describe(p: RunParams) -> str:
    text = f"{p.network} / {p.event} / {p.controller}"
    spec = CONTROLLERS[p.controller]
    if spec.uses_forecast:
        text += f", horizon {p.horizon}, scale {p.scale:g}, offset {p.offset:g}"
    if spec.chance_constrained:
        text += f", gamma {p.gamma:g}, bound {p.bound:g}"
        if p.seed is not None:
            text += f", seed {p.seed}"
    if spec.uses_forecast and p.uncertainty != "paper":
        text += f", uncertainty {p.uncertainty}"
    return text


def simulate(
    ctx: typer.Context,
    event: EventOpt = DEFAULTS.event,
    controller: Annotated[
        str, typer.Option(help="static, bc, efd, mpc or ccmpc.")
    ] = DEFAULTS.controller,
    gamma: Annotated[float, typer.Option(help="CC-MPC confidence level, (0, 1].")] = DEFAULTS.gamma,
    bound: Annotated[
        float, typer.Option(help="Uncertainty bound p, >= 0 (sigma = p actual / 3).")
    ] = (DEFAULTS.bound),
    scale: Annotated[float, typer.Option(help="Scaled forecast bias a (E = a actual).")] = (
        DEFAULTS.scale
    ),
    offset: Annotated[float, typer.Option(help="Offset forecast bias b, m3/s.")] = DEFAULTS.offset,
    horizon: HorizonOpt = DEFAULTS.horizon,
    seed: Annotated[
        int | None, typer.Option(help="Draw the CC-MPC expectation with this seed.")
    ] = DEFAULTS.seed,
    network: NetworkOpt = DEFAULTS.network,
    outflow_limit: Annotated[
        str,
        typer.Option(
            help="MPC outflow bound: linear (the paper's beta V) or orifice "
            "(piecewise-linear orifice curve)."
        ),
    ] = DEFAULTS.outflow_limit,
    solver: SolverOpt = None,
    formulation: FormulationOpt = None,
    uncertainty: UncertaintyOpt = DEFAULTS.uncertainty,
    workdir: WorkdirOpt = None,
    json_path: Annotated[
        Path | None, typer.Option("--json", help="Write KPIs, parameters and timings here.")
    ] = None,
) -> None:
    """Run one closed-loop simulation and print its CSO and WWTP tables."""

    params = RunParams(
        event=event,
        controller=controller,
        gamma=gamma,
        bound=bound,
        scale=scale,
        offset=offset,
        horizon=horizon,
        seed=seed,
        network=network,
        outflow_limit=outflow_limit,
        solver=solver,
        formulation=formulation,
        uncertainty=uncertainty,
    )
    params = params.for_network(validated(ctx, params))  # theta's default event is "model"
    check_output(ctx, json_path, "--json", "file")
    check_output(ctx, workdir, "--workdir")
    typer.echo(f"Simulating {_describe(params)}", err=True)
    with open_workdir(workdir) as wd, _percent_bar(params.event) as progress:
        try:
            result = run(params, wd, progress)
        except Exception as exc:
            raise fail(f"simulation failed: {type(exc).__name__}: {exc}") from None
    typer.echo(result.report(params).to_markdown())
    typer.echo(f"Timings: {_format_timings(result.timings)}")
    for w in result.warnings:
        typer.echo(f"SWMM warning: {w}", err=True)
    if json_path is not None:
        try:
            _write_json(json_path, _simulation_json(result))
        except OSError as exc:
            raise fail(f"cannot write {json_path}: {exc}") from None
        typer.echo(f"Wrote {json_path}", err=True)


def _simulation_json(result: SimulationResult) -> dict[str, Any]:
    """``params``, ``kpis``, ``timings`` (wall_s, solver_s, swmm_s, ...) and SWMM's warnings."""
    return result.to_dict(traces=False)


def _write_json(path: Path, data: Any) -> None:
    from solver.evaluation import write_atomic

    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, json.dumps(data, indent=2, allow_nan=False) + "\n")


def sweep(
    ctx: typer.Context,
    family: Annotated[FamilyName, typer.Option(help="Experiment family of the paper.")],
    event: EventOpt = DEFAULTS.event,
    workers: WorkersOpt = None,
    horizon: HorizonOpt = DEFAULTS.horizon,
    network: NetworkOpt = DEFAULTS.network,
    out: Annotated[
        Path,
        typer.Option(
            help="Directory for <family>.md/.csv/.json, and members/ with each finished run."
        ),
    ] = Path("results"),
    outflow_limit: Annotated[
        str, typer.Option(help="MPC outflow bound: linear (the paper's beta V) or orifice.")
    ] = DEFAULTS.outflow_limit,
    uncertainty: UncertaintyOpt = DEFAULTS.uncertainty,
    workdir: WorkdirOpt = None,
    executor: ExecutorOpt = None,
    resume: Annotated[
        bool,
        typer.Option(
            "--resume",
            help="Run only the members not already in --out/members (from an interrupted or "
            "failed sweep with the same parameters).",
        ),
    ] = False,
) -> None:
    """Run an experiment family (or all four: paper) and write its paper-style tables.

    Each run is kept in --out/members/ as it finishes, so an interrupted sweep keeps what it
    finished and --resume picks up from there."""
    from tqdm import tqdm

    from solver.evaluation import write_family_results
    from solver.studies.experiments import distinct, families
    from solver.studies.members import MemberStore, StoreError, run_families

    base = RunParams(
        event=event,
        horizon=horizon,
        network=network,
        outflow_limit=outflow_limit,
        uncertainty=uncertainty,
    )
    base = base.for_network(validated(ctx, base))
    event = base.event
    check_output(ctx, out, "--out")
    check_output(ctx, out / "members", "--out")
    check_output(ctx, workdir, "--workdir")
    execute = options.executor(ctx, executor, workers)
    fams = families(family.value, base)
    runs = distinct([p for f in fams for p in f.params])
    store = MemberStore(out / "members")
    typer.echo(f"Sweep {family.value} on {event}: {len(runs)} runs, horizon {horizon}", err=True)
    if resume:
        kept = sum(store.load(p) is not None for p in runs)
        typer.echo(f"Resuming: {kept} of {len(runs)} runs already in {store.root}", err=True)
    store.root.mkdir(parents=True, exist_ok=True)
    try:
        with (
            open_workdir(workdir) as wd,
            tqdm(total=len(runs), unit="run", desc=f"sweep {family.value}") as bar,
        ):

            def progress(done: int, total: int) -> None:
                bar.update(done - bar.n)

            results = run_families(
                fams,
                wd,
                workers=workers,
                progress=progress,
                executor=execute,
                store=store,
                resume=resume,
            )
    except KeyboardInterrupt:  # (the progress bar has ended its line)
        kept = sum(store.path(p).exists() for p in runs)
        typer.echo(
            f"Interrupted: {kept} of {len(runs)} runs kept in {store.root}; "
            "the same command with --resume runs the rest",
            err=True,
        )
        raise typer.Exit(130) from None
    except StoreError as exc:
        raise fail(str(exc)) from None
    written = write_family_results(
        {fr.family.name: fr.report() for fr in results},
        out,
        combined=family.value if len(fams) > 1 else None,
    )
    for fr in results:
        typer.echo(fr.report().to_markdown())
    for path in written:
        typer.echo(f"Wrote {path}", err=True)
    failed = {r.params: r.error for fr in results for _, r in fr.failed}
    if failed:
        for p, err in failed.items():
            typer.echo(f"Error: run failed ({_describe(p)}): {err}", err=True)
        raise typer.Exit(1)


def events(network: NetworkOpt = DEFAULTS.network) -> None:
    """List the rain events of the network's SWMM model."""
    try:
        net = load_network(network)
    except NetworkError as exc:
        raise typer.BadParameter(str(exc), param_hint="'--network'") from None
    typer.echo(f"{'event':<10} {'start':<16} {'end':<16} duration")
    for ev in net.events.values():
        days = ev.duration_s / 86400.0
        typer.echo(
            f"{ev.name:<10} {ev.start:%Y-%m-%d %H:%M} {ev.end:%Y-%m-%d %H:%M} "
            f"{days:5.2f} d ({ev.duration_s / 3600.0:.0f} h)"
        )


def reproduce(
    ctx: typer.Context,
    out: Annotated[Path, typer.Option(help="Directory for the tables, figures and results.md.")],
    events: Annotated[
        list[str] | None,
        typer.Option("--events", help="Events to run (repeat or comma-separate) [default: all]."),
    ] = None,
    executor: ExecutorOpt = None,
    workers: WorkersOpt = None,
    horizon: HorizonOpt = DEFAULTS.horizon,
    workdir: WorkdirOpt = None,
    network_ref: Annotated[
        str,
        typer.Option(
            "--network",
            help="Network description (shipped name or .toml, e.g. a series from `ccmpc series`).",
        ),
    ] = DEFAULTS.network,
    uncertainty: UncertaintyOpt = DEFAULTS.uncertainty,
) -> None:
    """Run the paper's four families on the events; write tables, figures and results.md."""
    from tqdm import tqdm

    from solver.studies.paper import DEFAULT_EVENTS
    from solver.studies.paper import reproduce as run_reproduce

    chosen = [e for item in (events or DEFAULT_EVENTS) for e in item.split(",") if e]
    network = validated(
        ctx, RunParams(horizon=horizon, network=network_ref, uncertainty=uncertainty)
    )
    known = ", ".join(sorted(network.events))
    if not chosen:
        raise typer.BadParameter(
            f"no event given; known: {known}", ctx=ctx, param_hint="'--events'"
        )
    for e in chosen:
        if e not in network.events:
            raise typer.BadParameter(
                f"unknown event {e!r}; known: {known}", ctx=ctx, param_hint="'--events'"
            )
    check_output(ctx, out, "--out")
    check_output(ctx, workdir, "--workdir")
    execute = options.executor(ctx, executor, workers)
    bars: dict[str, tqdm] = {}

    def progress(event: str, done: int, total: int) -> None:
        bar = bars.get(event)
        if bar is None:
            bar = bars[event] = tqdm(total=total, unit="run", desc=event)
        bar.update(done - bar.n)
        if done == total:
            bar.close()

    commit = ""
    with contextlib.suppress(Exception):
        import subprocess

        commit = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
            cwd=Path(__file__).resolve().parents[3],  # the checkout, above solver/studies/cli
            check=False,
        ).stdout.strip()
    with open_workdir(workdir) as wd:
        found, wall = run_reproduce(
            network,
            chosen,
            out,
            wd,
            executor=execute,
            executor_name=executor or "local",
            horizon=horizon,
            progress=progress,
            commit=commit,
            network_ref=network_ref,
            uncertainty=uncertainty,
        )
    for f in found:
        typer.echo(f"{f.verdict:<24} {f.section}: {f.claim}")
    typer.echo(
        "wall: "
        + ", ".join(f"{e} {s:.0f} s" for e, s in wall.items())
        + f"; wrote {out / 'results.md'}",
        err=True,
    )


#: Realizations of one ``montecarlo`` at most (each keeps its traces until the report is made).
MAX_REALIZATIONS = 1000


def montecarlo(
    ctx: typer.Context,
    runs: Annotated[
        int,
        typer.Option("--runs", min=1, max=MAX_REALIZATIONS, help="Seeded realizations K."),
    ] = 20,
    seed: Annotated[
        int, typer.Option(help=f"Seed of the first realization: {bounds('seed')}.")
    ] = 0,
    event: EventOpt = DEFAULTS.event,
    controller: Annotated[str, typer.Option(help="mpc or ccmpc.")] = "ccmpc",
    gamma: Annotated[float, typer.Option(help="Confidence level.")] = DEFAULTS.gamma,
    bound: Annotated[float, typer.Option(help="Uncertainty bound p.")] = DEFAULTS.bound,
    scale: Annotated[float, typer.Option(help="Scaled bias a.")] = DEFAULTS.scale,
    offset: Annotated[float, typer.Option(help="Offset bias b, m3/s.")] = DEFAULTS.offset,
    horizon: HorizonOpt = DEFAULTS.horizon,
    solver: SolverOpt = None,
    formulation: FormulationOpt = None,
    uncertainty: UncertaintyOpt = DEFAULTS.uncertainty,
    network: NetworkOpt = DEFAULTS.network,
    executor: ExecutorOpt = None,
    workers: WorkersOpt = None,
    out: Annotated[
        Path | None, typer.Option(help="Write montecarlo.md and montecarlo.json here.")
    ] = None,
    workdir: WorkdirOpt = None,
) -> None:
    """K realizations of forecast noise: CSO and WWTP distribution, chance-constraint
    violation frequency per tank against 1 - gamma."""
    from tqdm import tqdm

    from solver.evaluation import write_atomic
    from solver.studies.montecarlo import monte_carlo

    if controller not in (forecast_users := controllers_where(uses_forecast=True)):
        raise typer.BadParameter(
            f"must be {' or '.join(forecast_users)}", ctx=ctx, param_hint="'--controller'"
        )
    base = RunParams(
        event=event,
        controller=controller,
        gamma=gamma,
        bound=bound,
        scale=scale,
        offset=offset,
        horizon=horizon,
        solver=solver,
        formulation=formulation,
        network=network,
        uncertainty=uncertainty,
    )
    net = validated(ctx, replace(base, seed=seed))  # the seeds are seed .. seed + runs - 1
    base = base.for_network(net)
    check_output(ctx, out, "--out")
    check_output(ctx, workdir, "--workdir")
    execute = options.executor(ctx, executor, workers)
    with (
        open_workdir(workdir) as wd,
        tqdm(total=runs, unit="run", desc="monte carlo") as bar,
    ):

        def progress(done: int, total: int) -> None:
            bar.update(done - bar.n)

        report = monte_carlo(base, runs, net, wd, seed=seed, executor=execute, progress=progress)
    typer.echo(report.to_markdown())
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        write_atomic(out / "montecarlo.md", report.to_markdown())
        _write_json(out / "montecarlo.json", report.to_dict())
        typer.echo(f"Wrote {out / 'montecarlo.md'} and montecarlo.json", err=True)
    if report.failed:
        raise typer.Exit(1)
