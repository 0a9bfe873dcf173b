"""The service commands: ``serve`` (the REST API and its job runner), ``token`` (bearer tokens)
and ``ingest`` (one ingestion pass); they open the service's database."""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any

import typer

from backend.cli.options import ExecutorOpt, WorkdirOpt, fail
from solver.network import load_network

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
        raise fail(f"settings: {exc}", 2) from None


def _sessions(settings: Any) -> Any:
    from storage.db import make_engine, session_factory, upgrade

    Path(settings.database).parent.mkdir(parents=True, exist_ok=True)
    engine = make_engine(settings.database_url)
    upgrade(engine)
    return session_factory(engine)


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
        raise fail(f"--name: {exc}", 2) from None
    typer.echo(secret)
    typer.echo(f"token {token_id} ({scope.value}) for {name!r}; it is not shown again", err=True)


@token_app.command("list")
def token_list(db: DbOpt = None, config: ConfigOpt = None) -> None:
    """List tokens (never their secrets)."""
    from storage import repository as repo

    sessions = _sessions(_settings(config, database=db))
    with sessions() as s:
        typer.echo(f"{'id':>4} {'scope':<6} {'revoked':<8} {'created':<20} name")
        for t in repo.list_tokens(s):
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
            raise fail(f"no token with id {token_id}", 2)
    typer.echo(f"token {token_id} revoked")


class Kind(StrEnum):
    inflow = "inflow"
    rain = "rain"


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
            raise fail(f"--once: {exc}", 2) from None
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
