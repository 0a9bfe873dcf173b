"""NetCDF-CF forecast files as :mod:`.netcdf` reads them: NetCDF-3 classic (64-bit offset),
written with xarray's scipy engine, or NetCDF-4 (HDF5) through h5netcdf."""

from __future__ import annotations

import tempfile
from collections.abc import Mapping, Sequence
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import xarray as xr

EPOCH = "seconds since 1970-01-01 00:00:00"


def _seconds(t: datetime) -> float:
    t = t.replace(tzinfo=UTC) if t.tzinfo is None else t.astimezone(UTC)
    return t.timestamp()


def _time(reference_time: datetime, dt: float, steps: int) -> xr.Variable:
    t0 = _seconds(reference_time)
    return xr.Variable(
        "time",
        np.array([t0 + k * dt for k in range(steps)]),
        {"standard_name": "time", "units": EPOCH, "calendar": "standard", "axis": "T"},
    )


def station_file(
    kind: str,
    reference_time: datetime,
    dt: float,
    names: Sequence[str],
    value: np.ndarray,
    std: np.ndarray | None = None,
    *,
    attrs: Mapping[str, str] | None = None,
    forecast_reference_time: datetime | None = None,
) -> bytes:
    """A station file: ``value`` (members, steps, n) or (steps, n), rain mm/h or inflow m3/s;
    a member dimension ``realization`` when members > 1."""
    v = np.asarray(value, dtype=float)
    v = v[None] if v.ndim == 2 else v
    station = "station" if kind == "rain" else "inflow_point"
    var = "rain" if kind == "rain" else "inflow"
    vattrs = (
        {"standard_name": "lwe_precipitation_rate", "units": "mm h-1", "long_name": "rain"}
        if kind == "rain"
        else {"units": "m3 s-1", "long_name": "inflow", "cell_methods": "time: mean"}
    )
    coords = {"time": _time(reference_time, dt, v.shape[1])}
    data: dict[str, xr.Variable] = {
        f"{station}_name": xr.Variable(
            station, np.array(list(names), dtype=object), {"cf_role": "timeseries_id"}
        ),
    }
    if v.shape[0] > 1:
        coords["realization"] = xr.Variable(
            "realization", np.arange(v.shape[0]), {"standard_name": "realization"}
        )
        data[var] = xr.Variable(("realization", "time", station), v, vattrs)
    else:
        data[var] = xr.Variable(("time", station), v[0], vattrs)
    if std is not None:
        sn = f"{vattrs.get('standard_name', var)} standard_error"
        data[f"{var}_std"] = xr.Variable(
            ("time", station),
            np.asarray(std, dtype=float),
            {"standard_name": sn, "units": vattrs["units"]},
        )
        data[var].attrs["ancillary_variables"] = f"{var}_std"
    if forecast_reference_time is not None:
        data["forecast_reference_time"] = xr.Variable(
            (),
            _seconds(forecast_reference_time),
            {"standard_name": "forecast_reference_time", "units": EPOCH},
        )
    ds = xr.Dataset(
        data,
        coords=coords,
        attrs={"Conventions": "CF-1.8", "featureType": "timeSeries", **(attrs or {})},
    )
    return to_bytes(ds)


def grid_file(
    reference_time: datetime,
    dt: float,
    x: np.ndarray,
    y: np.ndarray,
    rain: np.ndarray,
    *,
    units: str = "mm h-1",
    attrs: Mapping[str, str] | None = None,
) -> bytes:
    """A rain grid: ``rain`` (steps, ny, nx) at cell centres ``x``, ``y`` (model coordinates)."""
    r = np.asarray(rain, dtype=float)
    ds = xr.Dataset(
        {
            "rain": (
                ("time", "y", "x"),
                r,
                {
                    "standard_name": "precipitation_flux"
                    if units == "kg m-2 s-1"
                    else "lwe_precipitation_rate",
                    "units": units,
                },
            )
        },
        coords={
            "time": _time(reference_time, dt, r.shape[0]),
            "x": xr.Variable(
                "x",
                np.asarray(x, float),
                {"standard_name": "projection_x_coordinate", "axis": "X", "units": "m"},
            ),
            "y": xr.Variable(
                "y",
                np.asarray(y, float),
                {"standard_name": "projection_y_coordinate", "axis": "Y", "units": "m"},
            ),
        },
        attrs={"Conventions": "CF-1.8", **(attrs or {})},
    )
    return to_bytes(ds)


def to_bytes(ds: xr.Dataset, netcdf4: bool = False) -> bytes:
    """The file's bytes: NetCDF-3 64-bit offset (classic, read everywhere), or NetCDF-4 (HDF5,
    through h5netcdf)."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "forecast.nc"
        if netcdf4:
            ds.to_netcdf(path, engine="h5netcdf", format="NETCDF4")
        else:
            ds.to_netcdf(path, engine="scipy", format="NETCDF3_64BIT")
        return path.read_bytes()
