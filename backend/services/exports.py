"""Synthetic forecasts of an event, as files in the upload formats (the writers themselves are
in :mod:`solver.formats.writers`, next to the readers)."""

from __future__ import annotations

from pathlib import Path

from solver.forecast import InflowForecast, synthetic
from solver.formats import inflow_csv, inflow_json, inflow_pixml, station_file
from solver.network import Network


def event_forecast(
    network: Network,
    event: str,
    workdir: Path,
    *,
    scale: float = 1.0,
    offset: float = 0.0,
    bound: float = 0.5,
    seed: int | None = None,
) -> InflowForecast:
    """The paper's synthetic forecast of an event (from its perfect forecast: one uncontrolled
    SWMM run, so call this in a process that runs no other simulation)."""
    from solver.plant import perfect_forecast

    actual = perfect_forecast(network, event, workdir)
    return synthetic(actual, scale=scale, offset=offset, bound=bound, seed=seed)


def event_forecast_file(
    network: Network,
    event: str,
    workdir: Path,
    fmt: str = "csv",
    *,
    scale: float = 1.0,
    offset: float = 0.0,
    bound: float = 0.5,
    seed: int | None = None,
) -> bytes:
    """:func:`event_forecast` written as an upload file (``fmt`` csv, json, pi-xml or netcdf:
    a CF station file, ``inflow`` and ``inflow_std`` per inflow point, that the NetCDF import
    reads back)."""
    fc = event_forecast(network, event, workdir, scale=scale, offset=offset, bound=bound, seed=seed)
    start = network.event(event).start
    if fmt == "pi-xml":
        return inflow_pixml(start, fc.dt, fc.names, fc.mean, fc.std)
    if fmt == "netcdf":
        attrs = {
            "title": f"synthetic inflow forecast of {network.name} event {event}",
            "source": f"ccmpc forecast export (scale {scale:g}, offset {offset:g}, "
            f"bound {bound:g}, seed {seed})",
        }
        return station_file(
            "inflow",
            start,
            fc.dt,
            fc.names,
            fc.mean,
            fc.std,
            attrs=attrs,
            forecast_reference_time=start,
        )
    writer = inflow_csv if fmt == "csv" else inflow_json
    return writer(start, fc.dt, fc.names, fc.mean, fc.std)
