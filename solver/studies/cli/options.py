"""What the commands share (these and the service's, which take them from :mod:`solver.studies`):
option types, the check of run parameters that names the option at fault, the check of output
paths before any work, the work directory, the executor option, and the one-line ``Error:``
exit."""

from __future__ import annotations

import contextlib
import os
import re
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from solver.network import Network, NetworkError
from solver.plant import ParamError, RunParams, rules

if TYPE_CHECKING:  # the executors (multiprocessing, concurrent.futures): imported when used
    from solver.studies.execute import Executor

DEFAULTS = RunParams()
#: Local worker processes at most (as the service's ``workers`` setting).
MAX_WORKERS = 64


def bounds(name: str) -> str:
    """The bounds of a run parameter, in the words of :mod:`solver.plant.params` (for
    ``--help``)."""
    return rules()[name].requirement


EventOpt = Annotated[
    str | None,
    typer.Option(help="Rain event (see `ccmpc events`) [default: the network's own default]."),
]
HorizonOpt = Annotated[
    int,
    typer.Option(help=f"MPC prediction horizon, steps of 300 s: {bounds('horizon')}."),
]
NetworkOpt = Annotated[str, typer.Option(help="Network description (shipped name or .toml).")]
WorkersOpt = Annotated[
    int | None,
    typer.Option(min=1, max=MAX_WORKERS, help="Local worker processes [default: CPU count]."),
]
ExecutorOpt = Annotated[
    str | None,
    typer.Option(
        help="'local' worker processes, or a dask.distributed scheduler (tcp://host:8786) "
        "[default: local; env CCMPC_EXECUTOR].",
        envvar="CCMPC_EXECUTOR",
    ),
]
SolverOpt = Annotated[
    str | None,
    typer.Option(
        help="Optimization back end of mpc/ccmpc: piqp, clarabel, osqp or highs "
        "[default: highs, the LP path with PIQP as its fall-back]."
    ),
]
FormulationOpt = Annotated[
    str | None,
    typer.Option(
        help="The controller of mpc/ccmpc: priority (overflow priorities, a coarse "
        "6-hour tail, the model-error sigma, the anchored passive outflows) or paper "
        "(the paper's eqs. 43-50) [default: priority]."
    ),
]
UncertaintyOpt = Annotated[
    str,
    typer.Option(
        help="What mpc/ccmpc take the forecast's uncertainty from: paper (the forecast as "
        "given, sigma = p actual / 3) or learned (its bias and spread per lead time, learned "
        "online from the inflows that came; solver/uncertainty)."
    ),
]
WorkdirOpt = Annotated[
    Path | None,
    typer.Option(help="Directory for SWMM copies and caches [default: a temporary directory]."),
]


def _option(name: str) -> str:
    return "--" + name.replace("_", "-")


def validated(ctx: typer.Context, params: RunParams) -> Network:
    """Load the network and validate ``params``; a usage error (exit 2) naming the option."""
    from solver.plant import shared_network  # the run loads it again: parse it once

    try:
        network = shared_network(params.network)
    except NetworkError as exc:
        raise typer.BadParameter(str(exc), ctx=ctx, param_hint=f"'{_option('network')}'") from None
    try:
        params.validate(network)
    except ParamError as exc:
        msg = re.sub(rf"^\s*{exc.field}:\s*", "", exc.message)  # the hint already names it
        raise typer.BadParameter(msg, ctx=ctx, param_hint=f"'{_option(exc.field)}'") from None
    return network


def _nearest_existing(path: Path) -> Path:
    p = path.absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def dir_problem(path: Path) -> str | None:
    """Why a directory cannot be made or written at ``path`` (``None``: it can)."""
    if path.exists():
        if not path.is_dir():
            return f"{path} is a file, not a directory"
        if not os.access(path, os.W_OK | os.X_OK):
            return f"cannot write in {path}"
        return None
    above = _nearest_existing(path)
    if not above.is_dir():
        return f"cannot create {path}: {above} is a file, not a directory"
    if not os.access(above, os.W_OK | os.X_OK):
        return f"cannot create {path}: no permission to write in {above}"
    return None


def file_problem(path: Path) -> str | None:
    """Why a file cannot be written at ``path`` (``None``: it can)."""
    if path.is_dir():
        return f"{path} is a directory, not a file"
    if path.exists():
        return None if os.access(path, os.W_OK) else f"{path} is not writable"
    problem = dir_problem(path.parent)
    return f"cannot write {path}: {problem}" if problem is not None else None


def check_output(
    ctx: typer.Context, path: Path | None, option: str, kind: str = "directory"
) -> None:
    """A usage error naming ``option`` if nothing can be written at ``path`` (a file where a
    directory must be, a parent that is a file or not writable, ...). Checks only: creates
    nothing, so a command can check all its paths before it writes or runs anything."""
    if path is None:
        return
    problem = dir_problem(path) if kind == "directory" else file_problem(path)
    if problem is not None:
        raise typer.BadParameter(problem, ctx=ctx, param_hint=f"'{option}'")


@contextlib.contextmanager
def open_workdir(path: Path | None) -> Iterator[Path]:
    """``path`` (created), or a temporary directory removed afterwards (``--workdir``)."""
    if path is not None:
        path.mkdir(parents=True, exist_ok=True)
        yield path
        return
    with tempfile.TemporaryDirectory(prefix="ccmpc-") as tmp:
        yield Path(tmp)


def executor(ctx: typer.Context, spec: str | None, workers: int | None) -> Executor:
    """The executor of ``--executor`` (and ``--workers``); a usage error naming the option."""
    from solver.studies.execute import executor_for

    try:
        return executor_for(spec, workers)
    except ValueError as exc:
        raise typer.BadParameter(str(exc), ctx=ctx, param_hint="'--executor'") from None


def fail(message: str, code: int = 1) -> typer.Exit:
    """Print ``Error: message`` on stderr; raise the returned exit (code 1, or 2 for input)."""
    typer.echo(f"Error: {message}", err=True)
    return typer.Exit(code)
