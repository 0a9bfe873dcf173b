"""Gridded rain (a radar nowcast on an x/y or lon/lat grid) reduced to the model's rain gauges
by the area weights of each gauge's subcatchments
(:func:`solver.network.catchments.gauge_weights`)."""

from __future__ import annotations

from typing import Any

import numpy as np
import xarray as xr

from solver.formats.netcdf_cf import member_dimension
from solver.formats.problems import Problems
from solver.network import Catchments, gauge_weights

_X = ("projection_x_coordinate", "longitude", "grid_longitude")
_Y = ("projection_y_coordinate", "latitude", "grid_latitude")


def grid_axes(ds: xr.Dataset, var: str) -> tuple[str | None, str | None]:
    """The variable's x and y dimensions (by axis, standard name, or the names x/y, lon/lat)."""
    x = y = None
    for d in ds[var].dims:
        c = ds.variables.get(d)
        attrs = c.attrs if c is not None else {}
        name = str(d).lower()
        if attrs.get("axis") == "X" or attrs.get("standard_name") in _X or name in ("x", "lon"):
            x = str(d)
        if attrs.get("axis") == "Y" or attrs.get("standard_name") in _Y or name in ("y", "lat"):
            y = str(d)
    return x, y


def grid_rain(
    ds: xr.Dataset,
    var: str,
    tname: str,
    gauges: tuple[str, ...],
    catchments: Catchments | None,
    problems: Problems,
) -> tuple[np.ndarray, None, dict[str, Any]] | None:
    """(members, steps, gauges) rain, no std, and the weights for the meta."""
    xd, yd = grid_axes(ds, var)
    member = member_dimension(ds, var)
    if xd is None or yd is None:
        problems.add(
            f"variable {var!r} has neither a station dimension (a variable with cf_role "
            "'timeseries_id') nor an x/y (lon/lat) grid",
            field=var,
        )
        return None
    other = [d for d in ds[var].dims if d not in (tname, xd, yd, member)]
    if other:
        problems.add(
            f"variable {var!r} has dimensions {other} besides time, member and the grid", field=var
        )
        return None
    if catchments is None:
        problems.add(
            "a rain grid needs the model's subcatchments to be reduced to the gauges", field=var
        )
        return None
    x = np.asarray(ds[xd].values, dtype=float)
    y = np.asarray(ds[yd].values, dtype=float)
    if x.size < 2 or y.size < 2:
        problems.add(f"the grid needs at least 2 cells along {xd!r} and {yd!r}", field=var)
        return None
    try:
        gw = gauge_weights(catchments, gauges, x, y)
    except ValueError as exc:
        problems.add(str(exc), field=var)
        return None
    dims = ([member] if member else []) + [tname, yd, xd]
    a = np.asarray(ds[var].transpose(*dims).values, dtype=float)
    a = a if member else a[None]
    out = np.empty((a.shape[0], a.shape[1], len(gauges)))
    for i, g in enumerate(gauges):
        w = gw.weights[g]
        cells = w > 0
        sub = a[:, :, cells]  # (members, steps, cells used)
        bad = np.argwhere(~np.isfinite(sub) | (sub < 0))
        for m, k, c in bad[:5]:
            jj, ii = np.argwhere(cells)[c]
            problems.add(
                f"missing or negative value in {var!r} at time index {k}, member {m}, cell "
                f"{yd}={jj}, {xd}={ii} (used by gauge {g})",
                field=f"{var}[member={m},time={k},{yd}={jj},{xd}={ii}]",
            )
        out[:, :, i] = np.einsum("mkc,c->mk", np.nan_to_num(sub), w[cells])
    meta: dict[str, Any] = {
        "layout": "netcdf-grid",
        "dims": {"x": xd, "y": yd, **({"member": member} if member else {})},
        "grid_shape": [int(y.size), int(x.size)],
        "reduction": "area weights: each gauge's subcatchments ([SUBCATCHMENTS] area) over the "
        "grid cells their [POLYGONS] outline covers; grid in the model's map coordinates",
        "weights": {
            g: [[int(j), int(i), float(gw.weights[g][j, i])] for j, i in np.argwhere(gw.weights[g])]
            for g in gauges
        },
        "coverage": {g: float(c) for g, c in gw.coverage.items()},
        "notes": gw.notes,
    }
    return out, None, meta
