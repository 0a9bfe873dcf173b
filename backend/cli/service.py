"""The service commands: ``serve`` (the REST API and its job runner), ``token`` (bearer tokens
for machines), ``user`` (people's accounts) and ``ingest`` (one ingestion pass); they open the
service's database and print its path on stderr. ``token`` and ``user`` commands never create a
database unless ``--create`` is given (a token or account made in a new database of another
folder would be unknown to the service)."""

from __future__ import annotations

import contextlib
import errno
import os
import signal
import socket
import tempfile
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any

import typer

from solver.studies import ExecutorOpt, dir_problem, fail, file_problem

DbOpt = Annotated[
    str | None,
    typer.Option(
        "--db",
        help="SQLite database file, or a database URL (postgresql+psycopg://user@host/name) "
        "[default: ccmpc.db in the current folder; env CCMPC_DATABASE].",
    ),
]
ConfigOpt = Annotated[
    Path | None,
    typer.Option(help="TOML settings file (see docs/settings.md) [env: CCMPC_CONFIG]."),
]
CreateOpt = Annotated[
    bool,
    typer.Option(
        "--create", help="Create the database if it does not exist (otherwise: an error)."
    ),
]
#: The option of a setting, where it is not ``--<name>``.
_OPTION_OF = {"database": "--db"}


def _settings(config: Path | None, **overrides: Any) -> Any:
    from pydantic import ValidationError

    from backend.config import load_settings

    if config is None and os.environ.get("CCMPC_CONFIG"):
        config = Path(os.environ["CCMPC_CONFIG"])
    try:
        return load_settings(config, **overrides)
    except ValidationError as exc:
        raise fail(_settings_error(exc, config, overrides), 2) from None
    except ValueError as exc:  # the config file cannot be read or parsed
        raise fail(f"settings: {exc}", 2) from None


def _settings_error(exc: Any, config: Path | None, overrides: dict[str, Any]) -> str:
    """One line for a pydantic error: the option (or setting) at fault, what is allowed."""
    errors = exc.errors()
    first = errors[0]
    name = str(first["loc"][0]) if first["loc"] else "settings"
    if overrides.get(name) is not None:
        where = f"'{_OPTION_OF.get(name, '--' + name.replace('_', '-'))}'"
    else:
        where = f"setting {name!r} (from {config or 'the CCMPC_* environment'})"
    more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
    return f"Invalid value for {where}: {first['msg']}, got {first['input']!r}{more}"


def _shown_url(url: str) -> str:
    from sqlalchemy.engine import make_url

    return make_url(url).render_as_string(hide_password=True)


def _database(settings: Any, create: bool = True, announce: bool = True) -> Path | None:
    """The database file of ``settings``, printed on stderr (with ``announce``); an error
    (exit 2) if it cannot be written, or if it does not exist and ``create`` is false. A
    database server's URL: printed without its password, None."""
    if not settings.database_is_file:
        if announce:
            typer.echo(f"Database: {_shown_url(settings.database_url)}", err=True)
        return None
    path = Path(settings.database).absolute()
    if not create and not path.exists():
        raise fail(
            f"no database at {path}; give --db with the service's database, or add --create "
            "to create a new one there",
            2,
        )
    problem = file_problem(path)
    if problem is not None:
        raise fail(f"Invalid value for '--db': {problem}", 2)
    if announce:
        typer.echo(f"Database: {path}", err=True)
    return path


def _sessions(settings: Any, create: bool = True) -> Any:
    from storage.db import make_engine, session_factory, upgrade

    path = _database(settings, create)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
    engine = make_engine(settings.database_url)
    upgrade(engine)
    return session_factory(engine)


def _listen(host: str, port: int) -> socket.socket:
    """A socket bound to ``host:port`` (uvicorn listens on it); an error (exit 2) naming the
    option if the address cannot be had, before anything says the service started."""
    try:
        family, kind, proto, _, addr = socket.getaddrinfo(
            host, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE
        )[0]
    except socket.gaierror as exc:
        raise fail(
            f"Invalid value for '--host': cannot resolve {host!r}: {exc.strerror}", 2
        ) from None
    sock = socket.socket(family, kind, proto)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as uvicorn does
    try:
        sock.bind(addr)
    except OSError as exc:
        sock.close()
        option = "--port" if exc.errno in (errno.EADDRINUSE, errno.EACCES) else "--host"
        raise fail(
            f"Invalid value for '{option}': cannot listen on {host}:{port}: {exc.strerror}", 2
        ) from None
    return sock


class _Stopped(Exception):
    """The service was stopped by a signal after it shut down cleanly."""


def _stopped(signum: int, frame: Any) -> None:
    raise _Stopped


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
    workdir: Annotated[
        Path | None,
        typer.Option(
            help="Directory for the jobs' SWMM copies and the perfect-forecast cache [default: "
            "a temporary directory, removed when the service stops; env CCMPC_WORKDIR]."
        ),
    ] = None,
    config: ConfigOpt = None,
    executor: ExecutorOpt = None,
) -> None:
    """Run the REST service (OpenAPI docs at /docs); creates and migrates the database.

    The database is ccmpc.db in the current folder unless --db (or CCMPC_DATABASE, or the
    config file) names another; nothing else is written outside --workdir."""
    import uvicorn

    from backend.app import create_app
    from backend.services.networks import Networks, NetworksError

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
    try:  # loaded once, here: a bad one is an Error line, not a traceback; the app takes them
        networks = Networks.load(settings.networks)
    except NetworksError as exc:
        raise fail(f"Invalid value for 'networks': {exc}", 2) from None
    # in the line below, once listening (a server's URL without its password)
    database = _database(settings, announce=False) or _shown_url(settings.database_url)
    if settings.workdir is not None and (problem := dir_problem(settings.workdir)) is not None:
        raise fail(f"Invalid value for '--workdir': {problem}", 2)
    sock = _listen(settings.host, settings.port)
    # uvicorn re-raises the SIGINT or SIGTERM it handled once it has stopped: leave through
    # Python then (exit code 0, a clean stop), so the temporary work folder below is removed
    signal.signal(signal.SIGTERM, _stopped)
    with contextlib.ExitStack() as stack:
        stack.enter_context(sock)
        if settings.workdir is None:
            tmp = stack.enter_context(tempfile.TemporaryDirectory(prefix="ccmpc-serve-"))
            settings = settings.model_copy(update={"workdir": Path(tmp)})
        bound_port = sock.getsockname()[1]
        typer.echo(
            f"ccmpc service on http://{settings.host}:{bound_port} (database {database}, "
            f"work folder {settings.workdir}, {settings.workers} workers)",
            err=True,
        )
        # no X-Forwarded-For trust: the failed-auth limiter keys on the real client address
        app = create_app(settings, networks=networks)
        config_ = uvicorn.Config(app, log_level="info", proxy_headers=False)
        server = uvicorn.Server(config_)
        # open event streams (GET /operations/events) end when the server is asked to stop,
        # else uvicorn would wait for them before it stops
        app.state.stopping = lambda: server.should_exit
        with contextlib.suppress(KeyboardInterrupt, _Stopped):
            server.run(sockets=[sock])


token_app = typer.Typer(help="Bearer tokens for the service.", no_args_is_help=True)


class Scope(StrEnum):
    read = "read"
    write = "write"
    observe = "observe"
    operate = "operate"
    forecast = "forecast"


@token_app.command("create")
def token_create(
    name: Annotated[str, typer.Option(help="Who or what uses the token.")],
    scope: Annotated[
        Scope,
        typer.Option(
            help="read; observe (post observations only, for a SCADA gateway); operate "
            "(read, acknowledge alarms, post applied settings and overrides); forecast (upload "
            "forecasts only, for a forecasting system); write (all)."
        ),
    ],
    db: DbOpt = None,
    config: ConfigOpt = None,
    create: CreateOpt = False,
) -> None:
    """Create a token and print it once (only its hash is stored)."""
    from backend.services.tokens import create_token

    sessions = _sessions(_settings(config, database=db), create)
    try:
        with sessions.begin() as s:
            row, secret = create_token(s, name, scope.value)
            token_id = row.id
    except ValueError as exc:
        raise fail(f"--name: {exc}", 2) from None
    typer.echo(secret)
    typer.echo(f"token {token_id} ({scope.value}) for {name!r}; it is not shown again", err=True)


@token_app.command("list")
def token_list(db: DbOpt = None, config: ConfigOpt = None, create: CreateOpt = False) -> None:
    """List tokens (never their secrets)."""
    from storage import repository as repo

    sessions = _sessions(_settings(config, database=db), create)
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
    create: CreateOpt = False,
) -> None:
    """Revoke a token: requests with it get 401 from then on."""
    from backend.services.tokens import revoke

    sessions = _sessions(_settings(config, database=db), create)
    with sessions.begin() as s:
        if not revoke(s, token_id):
            raise fail(f"no token with id {token_id}", 2)
    typer.echo(f"token {token_id} revoked")


user_app = typer.Typer(help="People's accounts for the dashboard.", no_args_is_help=True)


class Role(StrEnum):
    read = "read"
    operate = "operate"
    admin = "admin"


UserArg = Annotated[str, typer.Argument(help="The person's sign-in name.", show_default=False)]
PasswordStdinOpt = Annotated[
    bool,
    typer.Option(
        "--password-stdin", help="Read the password from the first line of stdin (no prompt)."
    ),
]


def _changer() -> str:
    """Who makes a change from the command line: ``cli:<login>`` in the audit."""
    import getpass

    try:
        return f"cli:{getpass.getuser()}"
    except Exception:
        return "cli:unknown"


def _password(from_stdin: bool) -> str:
    import sys

    if from_stdin:
        line = sys.stdin.readline()
        return line.rstrip("\r\n")
    return str(typer.prompt("Password", hide_input=True, confirmation_prompt=True))


@user_app.command("add")
def user_add(
    name: UserArg,
    role: Annotated[
        Role,
        typer.Option(
            help="read (every read); operate (reads, acknowledging alarms, applied settings, "
            "overrides); admin (everything, as a write token)."
        ),
    ],
    password_stdin: PasswordStdinOpt = False,
    db: DbOpt = None,
    config: ConfigOpt = None,
    create: CreateOpt = False,
) -> None:
    """Add an account; the password is asked twice (or read from stdin), only its hash is
    stored."""
    from backend.services import users

    sessions = _sessions(_settings(config, database=db), create)
    try:
        users.check_name(name)
        password = _password(password_stdin)
        with sessions.begin() as s:
            users.add_user(s, name, role.value, password, _changer())
    except users.AccountError as exc:
        raise fail(str(exc), 2) from None
    typer.echo(f"user {name!r} ({role.value}) added")


@user_app.command("list")
def user_list(db: DbOpt = None, config: ConfigOpt = None, create: CreateOpt = False) -> None:
    """List accounts (never their passwords)."""
    from backend.services.users import now
    from storage import repository as repo

    sessions = _sessions(_settings(config, database=db), create)
    with sessions() as s:
        typer.echo(f"{'role':<8} {'state':<9} {'changed':<20} {'by':<16} name")
        for u in repo.list_users(s):
            locked = u.locked_until is not None and u.locked_until > now()
            state = "disabled" if u.disabled else "locked" if locked else "active"
            typer.echo(
                f"{u.role:<8} {state:<9} {u.changed_at:%Y-%m-%d %H:%M:%S}  {u.changed_by:<16} "
                f"{u.name}"
            )


@user_app.command("disable")
def user_disable(
    name: UserArg, db: DbOpt = None, config: ConfigOpt = None, create: CreateOpt = False
) -> None:
    """Disable an account: it can no longer sign in, and its sessions end at once."""
    from backend.services import users

    sessions = _sessions(_settings(config, database=db), create)
    try:
        with sessions.begin() as s:
            users.disable(s, name, _changer())
    except users.AccountError as exc:
        raise fail(str(exc), 2) from None
    typer.echo(f"user {name!r} disabled")


@user_app.command("passwd")
def user_passwd(
    name: UserArg,
    role: Annotated[
        Role | None, typer.Option(help="A new role as well [default: unchanged].")
    ] = None,
    password_stdin: PasswordStdinOpt = False,
    db: DbOpt = None,
    config: ConfigOpt = None,
    create: CreateOpt = False,
) -> None:
    """Set a new password (and a role with --role); ends the account's sessions, lifts a lock
    and enables a disabled account."""
    from backend.services import users
    from storage import repository as repo

    sessions = _sessions(_settings(config, database=db), create)
    try:
        with sessions() as s:  # before the prompt: no password for a name that is not there
            if repo.user_by_name(s, name) is None:
                raise users.AccountError(f"no user {name!r}")
        password = _password(password_stdin)
        with sessions.begin() as s:
            users.set_password(s, name, password, _changer())
            if role is not None:
                users.set_role(s, name, role.value, _changer())
    except users.AccountError as exc:
        raise fail(str(exc), 2) from None
    typer.echo(f"user {name!r}: password set" + (f", role {role.value}" if role else ""))


class Kind(StrEnum):
    inflow = "inflow"
    rain = "rain"
    observations = "observations"  # observation batches (solver/formats/FORMATS.md)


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
    from backend.services.networks import Networks, NetworksError

    try:  # the served networks: a configured source may name any of them
        networks = Networks.load(settings.networks)
        ingestor = Ingestor(
            settings,
            sessions,
            networks.default,
            load_as=networks.source(networks.default),
            networks=networks,
        )
    except (NetworksError, ValueError) as exc:
        raise fail(str(exc), 2) from None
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
