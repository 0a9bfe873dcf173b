"""What the commands share: option types, the check of run parameters that names the option at
fault, the executor option, and the one-line ``Error:`` exit."""

from __future__ import annotations

import re
from dataclasses import fields
from pathlib import Path
from typing import Annotated

import typer

from solver.experiments.execute import Executor, executor_for
from solver.network import Network, NetworkError, load_network
from solver.params import RunParams

DEFAULTS = RunParams()
FIELDS = tuple(f.name for f in fields(RunParams))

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


def executor(ctx: typer.Context, spec: str | None, workers: int | None) -> Executor:
    """The executor of ``--executor`` (and ``--workers``); a usage error naming the option."""
    try:
        return executor_for(spec, workers)
    except ValueError as exc:
        raise typer.BadParameter(str(exc), ctx=ctx, param_hint="'--executor'") from None


def fail(message: str, code: int = 1) -> typer.Exit:
    """Print ``Error: message`` on stderr; raise the returned exit (code 1, or 2 for input)."""
    typer.echo(f"Error: {message}", err=True)
    return typer.Exit(code)
