"""Imported once by the fork server of :mod:`.isolated`: the NetCDF reader with both of its
xarray back ends (h5netcdf for NetCDF-4, scipy for classic files) and xarray's list of engines,
so that a child forked to read a file imports and discovers nothing."""

from __future__ import annotations

import h5netcdf  # type: ignore[import-untyped]  # noqa: F401
import scipy.io  # noqa: F401
import xarray as xr
import xarray.backends.h5netcdf_  # noqa: F401
import xarray.backends.scipy_  # noqa: F401

import solver.formats.netcdf  # noqa: F401

xr.backends.list_engines()
