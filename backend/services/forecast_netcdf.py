"""A NetCDF-CF upload parsed for :func:`backend.services.forecasts.store_upload`."""

from __future__ import annotations

from datetime import datetime
from typing import Any, NamedTuple

import numpy as np

from solver.formats import DEFAULT_ISOLATION, DEFAULT_LIMITS, Isolation, Limits
from solver.formats import read_netcdf_isolated as read_netcdf
from solver.network import Network, read_catchments
from storage.models import ForecastKind


class NcParsed(NamedTuple):
    names: tuple[str, ...]
    mean: np.ndarray  # (steps, n)
    std: np.ndarray  # (steps, n)
    reference_time: datetime
    members: np.ndarray | None  # (members, steps, n) for an ensemble
    meta: dict[str, Any]


def parse_netcdf_upload(
    network: Network,
    data: bytes,
    kind: str,
    min_steps: int,
    limits: Limits = DEFAULT_LIMITS,
    isolation: Isolation = DEFAULT_ISOLATION,
) -> NcParsed:
    """Read in a child process bounded by ``isolation``, what the file declares within
    ``limits``. Raises :class:`solver.formats.UploadError` with the file's problems."""
    if kind == ForecastKind.INFLOW:
        names = tuple(w.name for w in network.inflows)
        fc = read_netcdf(
            data,
            kind="inflow",
            names=names,
            dt=network.dt,
            min_steps=min_steps,
            limits=limits,
            isolation=isolation,
        )
        std = fc.std if fc.std is not None else np.zeros_like(fc.value[0])
        return NcParsed(names, fc.value[0], std, fc.reference_time, None, fc.meta)
    fc = read_netcdf(
        data,
        kind="rain",
        names=network.gauges,
        dt=network.dt,
        min_steps=min_steps,
        catchments=read_catchments(network.inp_path),
        limits=limits,
        isolation=isolation,
    )
    mean = fc.value.mean(axis=0)
    std = fc.std if fc.std is not None else np.zeros_like(mean)
    members = fc.value if fc.value.shape[0] > 1 else None
    return NcParsed(
        tuple(network.gauges),
        mean,
        std,
        fc.reference_time,
        members,
        dict(fc.meta, unit="mm/h", source_unit=fc.meta.get("unit")),
    )
