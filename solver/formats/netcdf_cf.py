"""CF conventions shared by the NetCDF readers: which dimension of a variable holds the members
of an ensemble."""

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
