"""CF conventions shared by the NetCDF readers: which dimension of a variable holds the members
of an ensemble, and which its stations (the dimension of a ``cf_role = "timeseries_id"``
variable)."""

from __future__ import annotations

import xarray as xr

MEMBER_DIMS = ("realization", "member", "ensemble", "ensemble_member", "number")


def member_dimension(ds: xr.Dataset, var: str) -> str | None:
    for d in ds[var].dims:
        c = ds.variables.get(d)
        sn = c.attrs.get("standard_name") if c is not None else None
        if str(d).lower() in MEMBER_DIMS or sn == "realization":
            return str(d)
    return None


def station_dimension(ds: xr.Dataset, var: str) -> str | None:
    """The dimension of ``var`` that a ``cf_role = "timeseries_id"`` variable names."""
    name = station_variable(ds, var)
    return None if name is None else str(ds.variables[name].dims[0])


def station_variable(ds: xr.Dataset, var: str) -> str | None:
    """The ``cf_role = "timeseries_id"`` variable along one of ``var``'s dimensions."""
    for name, v in ds.variables.items():
        if v.attrs.get("cf_role") == "timeseries_id" and v.dims and v.dims[0] in ds[var].dims:
            return str(name)
    return None
