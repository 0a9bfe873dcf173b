"""``ccmpc forecast export``: an event's synthetic inflow forecast as an upload file, written by
the service's exports (:mod:`backend.services.exports`), so a service command.

It checks its parameters and the paths it will write (``--out``, ``--workdir``) before it writes
anything, as the research commands do (:func:`solver.studies.cli.options.check_output`).
"""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer

from solver.plant import RunParams
from solver.studies import (
    DEFAULTS,
    EventOpt,
    NetworkOpt,
    WorkdirOpt,
    check_output,
    open_workdir,
    validated,
)

forecast_app = typer.Typer(help="Forecast files.", no_args_is_help=True)


class FileFormat(StrEnum):
    csv = "csv"
    json = "json"
    pixml = "pi-xml"  # Delft-FEWS PI-XML
    netcdf = "netcdf"  # NetCDF-CF station file


@forecast_app.command("export")
def forecast_export(
    ctx: typer.Context,
    out: Annotated[Path, typer.Option(help="File to write.")],
    event: EventOpt = DEFAULTS.event,
    network: NetworkOpt = DEFAULTS.network,
    bound: Annotated[float, typer.Option(help="Uncertainty bound p.")] = DEFAULTS.bound,
    scale: Annotated[float, typer.Option(help="Scaled bias a.")] = DEFAULTS.scale,
    offset: Annotated[float, typer.Option(help="Offset bias b, m3/s.")] = DEFAULTS.offset,
    seed: Annotated[int | None, typer.Option(help="Draw the expectation (seeded).")] = None,
    format: Annotated[
        FileFormat, typer.Option(help="csv (wide), json, pi-xml or netcdf.")
    ] = FileFormat.csv,
    workdir: WorkdirOpt = None,
) -> None:
    """Write an event's synthetic inflow forecast (the paper's model) as an upload file."""
    from backend.services.exports import event_forecast_file

    asked = RunParams(
        event=event, network=network, bound=bound, scale=scale, offset=offset, seed=seed
    )
    net = validated(ctx, asked)
    event = asked.event_on(net)
    check_output(ctx, out, "--out", "file")
    check_output(ctx, workdir, "--workdir")
    with open_workdir(workdir) as wd:
        data = event_forecast_file(
            net, event, wd, format.value, scale=scale, offset=offset, bound=bound, seed=seed
        )
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp")
    tmp.write_bytes(data)
    tmp.replace(out)
    typer.echo(f"wrote {out} ({len(data):,} bytes)")
