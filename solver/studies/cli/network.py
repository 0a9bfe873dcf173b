"""The ``network`` commands: ``network init`` drafts a description from a SWMM model,
``network check`` validates one against its model.

Both end with exit code 2 on bad input (an unreadable or broken .inp, an invalid description),
printing what is wrong and where; nothing is written then.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated

import typer

from solver.network import check, draft_network, errors
from solver.swmm import InpParseError

network_app = typer.Typer(
    help="Bring your own network: draft a description from a SWMM model, and check it.",
    no_args_is_help=True,
    rich_markup_mode=None,
)


def _model(spec: str) -> tuple[Path, str | None]:
    """The .inp of ``spec`` (a path or ``pystorms:<name>``) and how the description names it
    (None: relative to the description, decided once the output folder is known)."""
    if spec.startswith("pystorms:"):
        from solver.network import resolve_inp

        try:
            return resolve_inp(spec, Path.cwd()), spec
        except (ValueError, ImportError) as exc:
            raise _fail(f"{spec}: {exc}") from None
    return Path(spec), None


def _fail(message: str) -> typer.Exit:
    typer.echo(f"Error: {message}", err=True)
    return typer.Exit(2)


@network_app.command("init")
def init(
    model: Annotated[str, typer.Argument(help="The SWMM 5 model: a .inp path or pystorms:<name>.")],
    out: Annotated[Path, typer.Option("--out", help="Where to write the description (.toml).")],
    force: Annotated[bool, typer.Option("--force", help="Overwrite an existing --out.")] = False,
    name: Annotated[
        str | None, typer.Option(help="The network's name [default: the model's file name].")
    ] = None,
    dt: Annotated[
        float, typer.Option(min=1.0, help="Sampling time of the internal model, s.")
    ] = 300.0,
) -> None:
    """Draft a network description from a SWMM model; print a summary to check it by (the
    numbers `network check` uses). A model it cannot draft so that check accepts it: exit 2,
    every reason naming the model's element, nothing written."""
    inp, spec = _model(model)
    if out.suffix != ".toml":
        raise _fail(f"--out {out}: a description is a .toml file")
    if out.exists() and not force:
        raise _fail(f"{out} exists; pass --force to overwrite it")
    if spec is None:  # the path as seen from the description's folder, so that it moves along
        spec = Path(os.path.relpath(inp.resolve(), out.resolve().parent)).as_posix()
    try:
        draft = draft_network(inp, inp_spec=spec, name=name, dt=dt)
        done = draft.finish()
    except InpParseError as exc:
        raise _fail(str(exc)) from None
    if done.network is None:
        for reason in done.refusals:
            typer.echo(f"Error: {inp.name}: {reason}", err=True)
        raise _fail(f"{inp.name}: cannot draft a description of this model; nothing written")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(done.text, encoding="utf-8")
    except OSError as exc:
        raise _fail(f"cannot write {out}: {exc.strerror}") from None
    typer.echo(draft.summary(done.network))
    todo = done.text.count("TODO")
    typer.echo(
        f"Wrote {out}: fill in the {todo} TODO(s), then run `ccmpc network check {out}`.",
        err=True,
    )


def description_path(spec: str) -> Path:
    """A description file, or the shipped description of that name (``astlingen``)."""
    path = Path(spec)
    if path.suffix == ".toml" or path.exists():
        return path
    from importlib import resources

    return Path(str(resources.files("solver.network.shipped") / f"{spec}.toml"))


@network_app.command("check")
def check_cmd(
    description: Annotated[
        str, typer.Argument(help="A network description (.toml) or a shipped network's name.")
    ],
) -> None:
    """Validate a description against its model: every problem with key, line and what is
    allowed on stdout (exit 2 if any is an error), or "ok" and the network's summary with its
    safe rule; a limit that the outlets break fully open with every tank full, or that the safe
    rule breaks, is a warning."""
    path = description_path(description)
    if not path.is_file():
        raise _fail(f"no such description: {description}")
    problems = check(path)
    for p in problems:
        typer.echo(f"{path}: {p}")
    if errors(problems):
        n = len(errors(problems))
        raise _fail(f"{path}: {n} problem(s); nothing runs on an invalid network")
    from solver.network import NetworkError, key_lines, load_network, safe_rule_problems

    try:
        net = load_network(str(path))
    except NetworkError as exc:  # check and load are one: this is a bug of check
        typer.echo(f"{path}: error: {exc}")
        raise _fail(f"{path}: the network does not load") from None
    lines = key_lines(path.read_text(encoding="utf-8"))
    for p in safe_rule_problems(net.safe_rule, net.limits, lines):  # the built outlets' flows
        typer.echo(f"{path}: {p}")
    typer.echo(f"ok: {path}")
    typer.echo(net.summary())
