"""The ``ccmpc`` command: closed-loop simulations, the paper's sweeps, the shipped events.

Bad input (unknown event or controller, gamma outside (0, 1], negative bound, horizon < 1,
unknown family) ends with one ``Error:`` line naming the option, exit code 2, and nothing
written. The rules live in :meth:`solver.plant.params.RunParams.validate`; the commands only map
the field it names to the option (:mod:`solver.studies.cli.options`).

The commands: those that drive only solver code from :mod:`solver.studies` (its command line,
:mod:`solver.studies.cli`: simulate, sweep, events, reproduce, montecarlo, limit, series,
network), and the service's here: :mod:`backend.cli.service` (serve, token, user, ingest),
:mod:`backend.cli.twin`, :mod:`backend.cli.forecast` (forecast export) and
:mod:`backend.cli.gateway`. They are listed in :data:`LAZY` in the order ``ccmpc --help`` lists
them and imported only when one of them runs (or shows its own help): ``ccmpc --help`` imports
typer and nothing else. A command registered the usual way (``app.command()(fn)``) works too,
listed after these.
"""

from __future__ import annotations

import gc
import importlib
from dataclasses import dataclass

import typer
from typer._click import Command, Context, HelpFormatter
from typer._click.utils import make_default_short_help
from typer.core import TyperGroup


@dataclass(frozen=True)
class Lazy:
    """A command imported when used: ``module.attribute``, a command function or a Typer
    group; ``summary`` is its help's first paragraph (what ``ccmpc --help`` shortens)."""

    module: str
    attribute: str
    summary: str
    group: bool = False


#: The commands, in the order of ``ccmpc --help`` (commands, then groups, as Typer lists them).
LAZY: dict[str, Lazy] = {
    "simulate": Lazy(
        "solver.studies",
        "simulate_cmd",
        "Run one closed-loop simulation and print its CSO and WWTP tables.",
    ),
    "sweep": Lazy(
        "solver.studies",
        "sweep_cmd",
        "Run an experiment family (or all four: paper) and write its paper-style tables.",
    ),
    "events": Lazy(
        "solver.studies", "events_cmd", "List the rain events of the network's SWMM model."
    ),
    "serve": Lazy(
        "backend.cli.service",
        "serve",
        "Run the REST service (OpenAPI docs at /docs); creates and migrates the database.",
    ),
    "ingest": Lazy(
        "backend.cli.service",
        "ingest",
        "One ingestion pass from the command line; prints each file's outcome.",
    ),
    "reproduce": Lazy(
        "solver.studies",
        "reproduce_cmd",
        "Run the paper's four families on the events; write tables, figures and results.md.",
    ),
    "montecarlo": Lazy(
        "solver.studies",
        "montecarlo_cmd",
        "K realizations of forecast noise: CSO and WWTP distribution, chance-constraint "
        "violation frequency per tank against 1 - gamma.",
    ),
    "twin": Lazy(
        "backend.cli.twin",
        "twin",
        "Play the network in SWMM against a running service: levels and forecasts in, the "
        "settings in force out; print and write the KPIs as `simulate` does.",
    ),
    "gateway": Lazy(
        "backend.cli.gateway",
        "gateway",
        "Connect the plant to the service: levels from OPC UA or MQTT in as observations, the "
        "settings in force out to the actuators each control step, the safe rule when the "
        "service cannot be reached.",
    ),
    "limit": Lazy(
        "solver.studies",
        "limit_cmd",
        "The floor of an event's total CSO, its whole-event optimum, and the controllers' "
        "distance to the floor.",
    ),
    "series": Lazy(
        "solver.studies",
        "series_cmd",
        "Write a long rain series of the shipped events as a network with one more event.",
    ),
    "token": Lazy("backend.cli.service", "token_app", "Bearer tokens for the service.", True),
    "user": Lazy("backend.cli.service", "user_app", "People's accounts for the dashboard.", True),
    "forecast": Lazy("backend.cli.forecast", "forecast_app", "Forecast files.", True),
    "network": Lazy(
        "solver.studies",
        "network_app",
        "Bring your own network: draft a description from a SWMM model, and check it.",
        True,
    ),
}

_SETTINGS = {"rich_markup_mode": None, "pretty_exceptions_enable": False}
#: set by :func:`main` (the console command, not an ``app`` invoked in a process that goes on)
_FREEZE_LOADED = False


class LazyGroup(TyperGroup):
    """A Typer group that imports a command of :data:`LAZY` when it is asked for."""

    def list_commands(self, ctx: Context) -> list[str]:
        return [*LAZY, *(name for name in self.commands if name not in LAZY)]

    def get_command(self, ctx: Context, cmd_name: str) -> Command | None:
        if cmd_name not in self.commands and cmd_name in LAZY:
            self.commands[cmd_name] = load(cmd_name)
            if _FREEZE_LOADED:  # the modules just imported live as long as the command
                gc.freeze()  # no collection traverses them again, nor the one at exit
        return self.commands.get(cmd_name)

    def format_commands(self, ctx: Context, formatter: HelpFormatter) -> None:
        """As Typer's, with the summaries of the commands not imported yet."""
        names = self.list_commands(ctx)
        limit = formatter.width - 6 - max(len(name) for name in names)
        rows = []
        for name in names:
            cmd = self.commands.get(name)
            if cmd is None and name in LAZY:
                rows.append((name, make_default_short_help(LAZY[name].summary, limit)))
            elif cmd is not None and not cmd.hidden:
                rows.append((name, cmd.get_short_help_str(limit)))
        if rows:
            with formatter.section("Commands"):
                formatter.write_dl(rows)


def load(name: str) -> Command:
    """Import the command ``name`` of :data:`LAZY` and build it as ``app`` would have."""
    spec = LAZY[name]
    target = getattr(importlib.import_module(spec.module), spec.attribute)
    holder = typer.Typer(**_SETTINGS)  # type: ignore[arg-type]
    if spec.group:
        holder.add_typer(target, name=name)
    else:
        holder.command(name)(target)
    holder.callback()(_root)  # a group, so that even a single command keeps its name
    command = typer.main.get_group(holder).commands[name]
    return command


def _root() -> None:
    """The group's callback (no options of its own)."""


app = typer.Typer(
    name="ccmpc",
    help="Chance-constrained MPC for the Astlingen benchmark, closed loop in SWMM.",
    add_completion=False,
    no_args_is_help=True,
    rich_markup_mode=None,  # plain click errors: one "Error:" line, no wrapped panel
    pretty_exceptions_enable=False,
    cls=LazyGroup,
)
app.callback()(_root)


def main() -> None:
    """Console entry point (``ccmpc``). Once the command is imported, the objects alive then
    (the imported modules: numpy, pydantic, the network's code, ...) are moved out of the
    cyclic garbage collector's reach (:func:`gc.freeze`), so that its collections during the
    run and the final one at exit do not traverse them again (0.05 s or more of a short
    ``simulate``; bench/startup.py)."""
    global _FREEZE_LOADED
    _FREEZE_LOADED = True
    app()
