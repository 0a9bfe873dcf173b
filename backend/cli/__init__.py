"""The ``ccmpc`` command: closed-loop simulations, the paper's sweeps, the shipped events.

Bad input (unknown event or controller, gamma outside (0, 1], negative bound, horizon < 1,
unknown family) ends with one ``Error:`` line naming the option, exit code 2, and nothing
written. The rules live in :meth:`solver.params.RunParams.validate`; this package only maps
the field it names to the option (:mod:`backend.cli.options`).

The commands: :mod:`backend.cli.research` (simulate, sweep, events, forecast export, reproduce,
montecarlo) and :mod:`backend.cli.service` (serve, token, ingest). They are registered here in the
order ``ccmpc --help`` lists them.
"""

from __future__ import annotations

import typer

from backend.cli import network, research, service
from backend.cli import twin as twin_cmd
from backend.cli.limit import limit as limit_cmd

app = typer.Typer(
    name="ccmpc",
    help="Chance-constrained MPC for the Astlingen benchmark, closed loop in SWMM.",
    add_completion=False,
    no_args_is_help=True,
    rich_markup_mode=None,  # plain click errors: one "Error:" line, no wrapped panel
    pretty_exceptions_enable=False,
)

app.command()(research.simulate)
app.command()(research.sweep)
app.command()(research.events)
app.command()(service.serve)
app.add_typer(service.token_app, name="token")
app.command()(service.ingest)
app.add_typer(research.forecast_app, name="forecast")
app.command()(research.reproduce)
app.command()(research.montecarlo)
app.add_typer(network.network_app, name="network")
app.command()(twin_cmd.twin)
app.command(name="limit")(limit_cmd)


def main() -> None:
    """Console entry point (``ccmpc``)."""
    app()
