"""The ``ccmpc`` command: closed-loop simulations, the paper's sweeps, the shipped events.

Bad input (unknown event or controller, gamma outside (0, 1], negative bound, horizon < 1,
unknown family) ends with one ``Error:`` line naming the option, exit code 2, and nothing
written. The rules live in :meth:`solver.simulation.RunParams.validate`; this module only maps
the field it names to the option.
"""

from __future__ import annotations

import contextlib
import json
import re
import sys
import tempfile
from collections.abc import Iterator
from dataclasses import fields
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any

import typer
from tqdm import tqdm

from solver.network import Network, NetworkError, load_network
from solver.report import Report, Scenario, build_report, controller_label
from solver.simulation import RunParams, SimulationResult, run
from solver.sweep import Executor, FamilyResult, distinct, executor_for, families, run_families

DEFAULTS = RunParams()
FIELDS = tuple(f.name for f in fields(RunParams))

app = typer.Typer(
    name="ccmpc",
    help="Chance-constrained MPC for the Astlingen benchmark, closed loop in SWMM.",
    add_completion=False,
    no_args_is_help=True,
    rich_markup_mode=None,  # plain click errors: one "Error:" line, no wrapped panel
    pretty_exceptions_enable=False,
)


class FamilyName(StrEnum):
    """The choices of ``sweep --family``: :data:`solver.sweep.ALL_FAMILIES`."""

    gamma = "gamma"
    bound = "bound"
    scale = "scale"
    offset = "offset"
    paper = "paper"


# --- validation ---------------------------------------------------------------------------------


def _field_of(message: str) -> str | None:
    """The RunParams field a validation message starts with (``"gamma must be ..."``)."""
    m = re.match(r"\s*([a-z_]+)", message)
    return m.group(1) if m and m.group(1) in FIELDS else None


def _option(name: str) -> str:
    return "--" + name.replace("_", "-")


def validated(ctx: typer.Context, params: RunParams) -> Network:
    """Load the network and validate ``params``; a usage error (exit 2) naming the option."""
    try:
        network = load_network(params.network)
    except NetworkError as exc:
        raise typer.BadParameter(str(exc), ctx=ctx, param_hint=f"'{_option('network')}'") from None
    try:
        params.validate(network)
    except ValueError as exc:
        msg = str(exc)
        name = _field_of(msg)
        if name is not None:
            msg = re.sub(rf"^\s*{name}:\s*", "", msg)  # the hint already names it
        hint = f"'{_option(name)}'" if name is not None else None
        raise typer.BadParameter(msg, ctx=ctx, param_hint=hint) from None
    return network


@contextlib.contextmanager
def _workdir(path: Path | None) -> Iterator[Path]:
    """``path`` (created), or a temporary directory removed afterwards."""
    if path is not None:
        path.mkdir(parents=True, exist_ok=True)
        yield path
        return
    with tempfile.TemporaryDirectory(prefix="ccmpc-") as tmp:
        yield Path(tmp)


def _executor(ctx: typer.Context, spec: str | None, workers: int | None) -> Executor:
    try:
        return executor_for(spec, workers)
    except ValueError as exc:
        raise typer.BadParameter(str(exc), ctx=ctx, param_hint="'--executor'") from None


def _fail(message: str, code: int = 1) -> typer.Exit:
    typer.echo(f"Error: {message}", err=True)
    return typer.Exit(code)


def _format_timings(t: dict[str, float]) -> str:
    nan = float("nan")
    return (
        f"wall {t.get('wall_s', nan):.2f} s, solver {t.get('solver_s', nan):.2f} s, "
        f"SWMM {t.get('swmm_s', nan):.2f} s, {int(t.get('steps', 0))} steps, "
        f"{int(t.get('solves', 0))} solves"
    )


def _describe(p: RunParams) -> str:
    text = f"{p.network} / {p.event} / {p.controller}"
    if p.controller in ("mpc", "ccmpc"):
        text += f", horizon {p.horizon}, scale {p.scale:g}, offset {p.offset:g}"
    if p.controller == "ccmpc":
        text += f", gamma {p.gamma:g}, bound {p.bound:g}"
        if p.seed is not None:
            text += f", seed {p.seed}"
    return text


# --- commands -----------------------------------------------------------------------------------

EventOpt = Annotated[str, typer.Option(help="Rain event (see `ccmpc events`).")]
HorizonOpt = Annotated[int, typer.Option(help="MPC prediction horizon, steps of 300 s.")]
NetworkOpt = Annotated[str, typer.Option(help="Network description (shipped name or .toml).")]
WorkersOpt = Annotated[
    int | None, typer.Option(min=1, help="Local worker processes [default: CPU count].")
]
ExecutorOpt = Annotated[
    str | None,
    typer.Option(
        help="'local' worker processes, or a dask.distributed scheduler (tcp://host:8786) "
        "[default: local; env CCMPC_EXECUTOR].",
        envvar="CCMPC_EXECUTOR",
    ),
]
WorkdirOpt = Annotated[
    Path | None,
    typer.Option(help="Directory for SWMM copies and caches [default: a temporary directory]."),
]


@app.command()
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
    )
    validated(ctx, params)
    typer.echo(f"Simulating {_describe(params)}", err=True)
    with (
        _workdir(workdir) as wd,
        tqdm(total=100, unit="%", desc=params.event, disable=not sys.stderr.isatty()) as bar,
    ):

        def progress(done: float, total: float) -> None:
            bar.n = round(100.0 * done / total) if total > 0 else 100
            bar.refresh()

        try:
            result = run(params, wd, progress)
        except Exception as exc:
            raise _fail(f"simulation failed: {type(exc).__name__}: {exc}") from None
    report = build_report(
        [
            Scenario(
                controller_label(params.controller),
                params.controller,
                result.kpis,
                params.to_dict(),
                dict(result.timings),
            )
        ]
    )
    typer.echo(report.to_markdown())
    typer.echo(f"Timings: {_format_timings(result.timings)}")
    for w in result.warnings:
        typer.echo(f"SWMM warning: {w}", err=True)
    if json_path is not None:
        try:
            _write_json(json_path, _simulation_json(result))
        except OSError as exc:
            raise _fail(f"cannot write {json_path}: {exc}") from None
        typer.echo(f"Wrote {json_path}", err=True)


def _simulation_json(result: SimulationResult) -> dict[str, Any]:
    """``params``, ``kpis``, ``timings`` (wall_s, solver_s, swmm_s, ...) and SWMM's warnings."""
    return result.to_dict(traces=False)


def _write_json(path: Path, data: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=2, allow_nan=False) + "\n", encoding="utf-8")


@app.command()
def sweep(
    ctx: typer.Context,
    family: Annotated[FamilyName, typer.Option(help="Experiment family of the paper.")],
    event: EventOpt = DEFAULTS.event,
    workers: WorkersOpt = None,
    horizon: HorizonOpt = DEFAULTS.horizon,
    network: NetworkOpt = DEFAULTS.network,
    out: Annotated[Path, typer.Option(help="Directory for <family>.md/.csv/.json.")] = Path(
        "results"
    ),
    outflow_limit: Annotated[
        str, typer.Option(help="MPC outflow bound: linear (the paper's beta V) or orifice.")
    ] = DEFAULTS.outflow_limit,
    workdir: WorkdirOpt = None,
    executor: ExecutorOpt = None,
) -> None:
    """Run an experiment family (or all four: paper) and write its paper-style tables."""
    base = RunParams(event=event, horizon=horizon, network=network, outflow_limit=outflow_limit)
    validated(ctx, base)
    execute = _executor(ctx, executor, workers)
    fams = families(family.value, base)
    runs = distinct([p for f in fams for p in f.params])
    typer.echo(f"Sweep {family.value} on {event}: {len(runs)} runs, horizon {horizon}", err=True)
    with (
        _workdir(workdir) as wd,
        tqdm(total=len(runs), unit="run", desc=f"sweep {family.value}") as bar,
    ):

        def progress(done: int, total: int) -> None:
            bar.update(done - bar.n)

        results = run_families(fams, wd, workers=workers, progress=progress, executor=execute)
    written = write_family_results(results, out, combined=family.value if len(fams) > 1 else None)
    for fr in results:
        typer.echo(fr.report().to_markdown())
    for path in written:
        typer.echo(f"Wrote {path}", err=True)
    failed = {r.params: r.error for fr in results for _, r in fr.failed}
    if failed:
        for p, err in failed.items():
            typer.echo(f"Error: run failed ({_describe(p)}): {err}", err=True)
        raise typer.Exit(1)


def write_family_results(
    results: list[FamilyResult], out: Path, combined: str | None = None
) -> list[Path]:
    """``<family>.md/.csv/.json`` per family, and ``<combined>.md/.json`` over all of them."""
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    reports: dict[str, Report] = {}
    for fr in results:
        name = fr.family.name
        report = reports[name] = fr.report()
        for suffix, text in (
            (".md", report.to_markdown()),
            (".csv", report.to_csv()),
            (".json", json.dumps({"family": name, **report.to_dict()}, indent=2) + "\n"),
        ):
            path = out / f"{name}{suffix}"
            path.write_text(text, encoding="utf-8")
            written.append(path)
    if combined is not None:
        md = out / f"{combined}.md"
        md.write_text("\n".join(r.to_markdown() for r in reports.values()), encoding="utf-8")
        js = out / f"{combined}.json"
        data = {"family": combined, "families": {n: r.to_dict() for n, r in reports.items()}}
        js.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
        written += [md, js]
    return written


@app.command()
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


# --- the service --------------------------------------------------------------------------------

DbOpt = Annotated[
    Path | None, typer.Option("--db", help="SQLite database file [default: ccmpc.db].")
]
ConfigOpt = Annotated[
    Path | None,
    typer.Option(help="TOML settings file (see backend/config.py) [env: CCMPC_CONFIG]."),
]


def _settings(config: Path | None, **overrides: Any) -> Any:
    import os

    from backend.config import load_settings

    if config is None and os.environ.get("CCMPC_CONFIG"):
        config = Path(os.environ["CCMPC_CONFIG"])
    try:
        return load_settings(config, **overrides)
    except Exception as exc:  # pydantic's ValidationError or a config file problem
        raise _fail(f"settings: {exc}", 2) from None


def _sessions(settings: Any) -> Any:
    from storage.db import make_engine, session_factory, upgrade

    Path(settings.database).parent.mkdir(parents=True, exist_ok=True)
    engine = make_engine(settings.database_url)
    upgrade(engine)
    return session_factory(engine)


@app.command()
def serve(
    db: DbOpt = None,
    host: Annotated[str | None, typer.Option(help="Address [default: 127.0.0.1].")] = None,
    port: Annotated[int | None, typer.Option(help="Port [default: 8000].")] = None,
    workers: Annotated[
        int | None, typer.Option(help="Job worker processes [default: 2].", min=0)
    ] = None,
    reads_open: Annotated[
        bool | None, typer.Option("--reads-open", help="Allow reads without a token.")
    ] = None,
    workdir: WorkdirOpt = None,
    config: ConfigOpt = None,
    executor: ExecutorOpt = None,
) -> None:
    """Run the REST service (OpenAPI docs at /docs); creates and migrates the database."""
    import uvicorn

    from backend.main import create_app

    settings = _settings(
        config,
        database=db,
        host=host,
        port=port,
        workers=workers,
        reads_open=reads_open,
        workdir=workdir,
        executor=executor,
    )
    typer.echo(
        f"ccmpc service on http://{settings.host}:{settings.port} "
        f"(database {settings.database}, {settings.workers} workers)"
    )
    # no X-Forwarded-For trust: the failed-auth limiter keys on the real client address
    uvicorn.run(
        create_app(settings),
        host=settings.host,
        port=settings.port,
        log_level="info",
        proxy_headers=False,
    )


token_app = typer.Typer(help="Bearer tokens for the service.", no_args_is_help=True)
app.add_typer(token_app, name="token")


class Scope(StrEnum):
    read = "read"
    write = "write"


@token_app.command("create")
def token_create(
    name: Annotated[str, typer.Option(help="Who or what uses the token.")],
    scope: Annotated[Scope, typer.Option(help="read, or write (write can also read).")],
    db: DbOpt = None,
    config: ConfigOpt = None,
) -> None:
    """Create a token and print it once (only its hash is stored)."""
    from backend.auth import create_token

    sessions = _sessions(_settings(config, database=db))
    try:
        with sessions.begin() as s:
            row, secret = create_token(s, name, scope.value)
            token_id = row.id
    except ValueError as exc:
        raise _fail(f"--name: {exc}", 2) from None
    typer.echo(secret)
    typer.echo(f"token {token_id} ({scope.value}) for {name!r}; it is not shown again", err=True)


@token_app.command("list")
def token_list(db: DbOpt = None, config: ConfigOpt = None) -> None:
    """List tokens (never their secrets)."""
    from sqlalchemy import select

    from storage.models import Token

    sessions = _sessions(_settings(config, database=db))
    with sessions() as s:
        typer.echo(f"{'id':>4} {'scope':<6} {'revoked':<8} {'created':<20} name")
        for t in s.scalars(select(Token).order_by(Token.id)):
            typer.echo(
                f"{t.id:>4} {t.scope:<6} {str(t.revoked):<8} {t.created_at:%Y-%m-%d %H:%M:%S}"
                f"  {t.name}"
            )


@token_app.command("revoke")
def token_revoke(
    token_id: Annotated[int, typer.Argument(help="The id from `ccmpc token list`.")],
    db: DbOpt = None,
    config: ConfigOpt = None,
) -> None:
    from backend.auth import revoke

    sessions = _sessions(_settings(config, database=db))
    with sessions.begin() as s:
        if not revoke(s, token_id):
            raise _fail(f"no token with id {token_id}", 2)
    typer.echo(f"token {token_id} revoked")


class Kind(StrEnum):
    inflow = "inflow"
    rain = "rain"


@app.command()
def ingest(
    once: Annotated[
        str,
        typer.Option(
            "--once",
            help="A configured source name, a folder, a file glob or an http(s) URL.",
        ),
    ],
    kind: Annotated[Kind, typer.Option(help="What the files hold.")] = Kind.inflow,
    db: DbOpt = None,
    config: ConfigOpt = None,
) -> None:
    """One ingestion pass from the command line; prints each file's outcome.

    Exits with 1 if any file was rejected or could not be read."""
    from backend.ingest import Ingestor, source_from_location

    settings = _settings(config, database=db)
    sessions = _sessions(settings)
    network = load_network("astlingen")
    ingestor = Ingestor(settings, sessions, network)
    if once in ingestor.sources:
        name = once
    else:
        try:
            src = source_from_location(once, kind.value)
        except Exception as exc:
            raise _fail(f"--once: {exc}", 2) from None
        ingestor.sources[src.name] = src
        name = src.name
    outcomes = ingestor.run_source(name)
    for o in outcomes:
        fc = f" forecast {o.forecast_id}" if o.forecast_id else ""
        if o.problems:
            typer.echo(f"{o.status:<9} {o.location}: {len(o.problems)} problem(s)")
            for p in o.problems:
                where = ", ".join(
                    f"{k} {p[k]}" for k in ("row", "column", "field") if p.get(k) is not None
                )
                typer.echo(f"    {where}: {p['msg']}" if where else f"    {p['msg']}")
        else:
            typer.echo(f"{o.status:<9} {o.location}{fc}: {o.detail}")
    if not outcomes:
        typer.echo("nothing new")
    if any(o.status in ("rejected", "error") for o in outcomes):
        raise typer.Exit(1)


forecast_app = typer.Typer(help="Forecast files.", no_args_is_help=True)
app.add_typer(forecast_app, name="forecast")


class FileFormat(StrEnum):
    csv = "csv"
    json = "json"


@forecast_app.command("export")
def forecast_export(
    ctx: typer.Context,
    out: Annotated[Path, typer.Option(help="File to write.")],
    event: EventOpt = DEFAULTS.event,
    bound: Annotated[float, typer.Option(help="Uncertainty bound p.")] = DEFAULTS.bound,
    scale: Annotated[float, typer.Option(help="Scaled bias a.")] = DEFAULTS.scale,
    offset: Annotated[float, typer.Option(help="Offset bias b, m3/s.")] = DEFAULTS.offset,
    seed: Annotated[int | None, typer.Option(help="Draw the expectation (seeded).")] = None,
    format: Annotated[FileFormat, typer.Option(help="csv (wide) or json.")] = FileFormat.csv,
    workdir: WorkdirOpt = None,
) -> None:
    """Write an event's synthetic inflow forecast (the paper's model) as an upload file."""
    from backend.exports import event_forecast_file

    network = validated(
        ctx, RunParams(event=event, bound=bound, scale=scale, offset=offset, seed=seed)
    )
    with _workdir(workdir) as wd:
        data = event_forecast_file(
            network, event, wd, format.value, scale=scale, offset=offset, bound=bound, seed=seed
        )
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_bytes(data)
    typer.echo(f"wrote {out} ({len(data):,} bytes)")


@app.command()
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
) -> None:
    """Run the paper's four families on the events; write tables, figures and results.md."""
    from backend.reproduce import DEFAULT_EVENTS
    from backend.reproduce import reproduce as run_reproduce

    chosen = [e for item in (events or DEFAULT_EVENTS) for e in item.split(",") if e]
    network = validated(ctx, RunParams(event=chosen[0] if chosen else "", horizon=horizon))
    for e in chosen:
        if e not in network.events:
            raise typer.BadParameter(
                f"unknown event {e!r}; known: {', '.join(sorted(network.events))}",
                ctx=ctx, param_hint="'--events'",
            )
    execute = _executor(ctx, executor, workers)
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
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, timeout=5,
            cwd=Path(__file__).resolve().parents[1], check=False,
        ).stdout.strip()
    with _workdir(workdir) as wd:
        found, wall = run_reproduce(
            network, chosen, out, wd, executor=execute, executor_name=executor or "local",
            horizon=horizon, progress=progress, commit=commit,
        )
    for f in found:
        typer.echo(f"{f.verdict:<24} {f.section}: {f.claim}")
    typer.echo(
        "wall: " + ", ".join(f"{e} {s:.0f} s" for e, s in wall.items())
        + f"; wrote {out / 'results.md'}",
        err=True,
    )


@app.command()
def montecarlo(
    ctx: typer.Context,
    runs: Annotated[int, typer.Option("--runs", min=1, help="Seeded realizations K.")] = 20,
    seed: Annotated[int, typer.Option(help="Seed of the first realization.")] = 0,
    event: EventOpt = DEFAULTS.event,
    controller: Annotated[str, typer.Option(help="mpc or ccmpc.")] = "ccmpc",
    gamma: Annotated[float, typer.Option(help="Confidence level.")] = DEFAULTS.gamma,
    bound: Annotated[float, typer.Option(help="Uncertainty bound p.")] = DEFAULTS.bound,
    scale: Annotated[float, typer.Option(help="Scaled bias a.")] = DEFAULTS.scale,
    offset: Annotated[float, typer.Option(help="Offset bias b, m3/s.")] = DEFAULTS.offset,
    horizon: HorizonOpt = DEFAULTS.horizon,
    executor: ExecutorOpt = None,
    workers: WorkersOpt = None,
    out: Annotated[
        Path | None, typer.Option(help="Write montecarlo.md and montecarlo.json here.")
    ] = None,
    workdir: WorkdirOpt = None,
) -> None:
    """K realizations of forecast noise: CSO and WWTP distribution, chance-constraint
    violation frequency per tank against 1 - gamma."""
    from solver.montecarlo import monte_carlo

    if controller not in ("mpc", "ccmpc"):
        raise typer.BadParameter("must be mpc or ccmpc", ctx=ctx, param_hint="'--controller'")
    base = RunParams(event=event, controller=controller, gamma=gamma, bound=bound, scale=scale,
                     offset=offset, horizon=horizon)
    network = validated(ctx, base)
    execute = _executor(ctx, executor, workers)
    with (
        _workdir(workdir) as wd,
        tqdm(total=runs, unit="run", desc="monte carlo") as bar,
    ):

        def progress(done: int, total: int) -> None:
            bar.update(done - bar.n)

        report = monte_carlo(base, runs, network, wd, seed=seed, executor=execute,
                             progress=progress)
    typer.echo(report.to_markdown())
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        (out / "montecarlo.md").write_text(report.to_markdown(), encoding="utf-8")
        _write_json(out / "montecarlo.json", report.to_dict())
        typer.echo(f"Wrote {out / 'montecarlo.md'} and montecarlo.json", err=True)
    if report.failed:
        raise typer.Exit(1)


def main() -> None:
    """Console entry point (``ccmpc``)."""
    app()


if __name__ == "__main__":
    main()
