"""NetCDF-CF forecasts: rain by gauge (deterministic or an ensemble), inflow by inflow point,
and gridded rain (radar nowcasts) reduced to the gauges by area weights; see FORMATS.md.

:func:`read_netcdf` returns a :class:`NcForecast` or raises :class:`UploadError` with every
problem found (the variable, dimension and index in ``field``, e.g. ``rain[time=3,station=1]``).
What the file declares (members, steps, stations, grid cells, the decoded bytes of each array
read) is checked against :class:`~solver.formats.limits.Limits` before any array is read
(:mod:`.netcdf_limits`); :mod:`.isolated` runs the reader in a child process with a memory
limit and a timeout.
:mod:`.netcdf_grid` does the grid, :mod:`.netcdf_write` writes the files read here.
"""

from __future__ import annotations

import io
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta
from typing import Any

import numpy as np
import xarray as xr

from solver.formats.limits import DEFAULT_LIMITS, Limits
from solver.formats.netcdf_cf import member_dimension, station_dimension
from solver.formats.netcdf_grid import grid_axes, grid_rain
from solver.formats.netcdf_limits import check_declared, outside_the_file
from solver.formats.problems import Full, Problems, UploadError, short
from solver.network import Catchments
from solver.swmm import RAIN_AMOUNTS, factor

MEDIA_TYPES = frozenset({"application/x-netcdf", "application/netcdf", "application/x-hdf5"})
SIGNATURES = (b"CDF\x01", b"CDF\x02", b"CDF\x05", b"\x89HDF\r\n\x1a\n")
RAIN_NAMES = (
    "precipitation_flux",
    "lwe_precipitation_rate",
    "precipitation_amount",
    "lwe_thickness_of_precipitation_amount",
)
_UNIT_SECONDS = {
    "second": 1.0,
    "sec": 1.0,
    "s": 1.0,
    "minute": 60.0,
    "min": 60.0,
    "hour": 3600.0,
    "hr": 3600.0,
    "h": 3600.0,
    "day": 86400.0,
    "d": 86400.0,
}
_CALENDARS = ("standard", "gregorian", "proleptic_gregorian", "")
_SPACE = re.compile(r"\s+")


@dataclass(eq=False)
class NcForecast:
    reference_time: datetime  # tz-aware UTC; the time of row 0
    names: tuple[str, ...]  # in the order of the ``names`` argument
    value: np.ndarray  # (members, steps, n): rain mm/h, inflow m3/s
    std: np.ndarray | None  # (steps, n) or None
    meta: dict[str, Any] = field(default_factory=dict)


def is_netcdf(data: bytes, media_type: str | None, filename: str | None) -> bool:
    """A NetCDF file: by media type, the extension .nc/.nc4 or the signature (CDF, HDF5)."""
    media = (media_type or "").split(";", 1)[0].strip().lower()
    name = (filename or "").strip().lower()
    return media in MEDIA_TYPES or name.endswith((".nc", ".nc4")) or data[:8].startswith(SIGNATURES)


def read_netcdf(
    data: bytes,
    *,
    kind: str,
    names: Sequence[str],
    dt: float,
    min_steps: int = 1,
    catchments: Catchments | None = None,
    limits: Limits = DEFAULT_LIMITS,
) -> NcForecast:
    """A rain (``kind`` "rain", names = gauges) or inflow forecast (names = inflow points) on the
    network's step ``dt``. ``catchments``: the model's, to reduce a rain grid to the gauges;
    ``limits``: the most the file may declare (checked before anything is read)."""
    problems = Problems()
    out: NcForecast | None = None
    try:
        ds = _open(data, problems)
        if ds is not None:
            with ds:
                if _declared_ok(ds, kind, limits, problems):
                    out = _read(ds, kind, tuple(names), float(dt), min_steps, catchments, problems)
    except Full:
        out = None
    if out is None or problems:
        raise problems.error()
    return out


def _open(data: bytes, problems: Problems) -> xr.Dataset | None:
    head = bytes(data[:8])
    engine = "scipy" if head.startswith(b"CDF") else "h5netcdf"
    if not head.startswith(SIGNATURES):
        problems.add("not a NetCDF file: it starts with neither 'CDF' (classic) nor HDF5")
        return None
    if engine == "h5netcdf" and not outside_the_file(data, problems):
        return None
    try:
        return xr.open_dataset(  # lazily: no index either (it would read the coordinates)
            io.BytesIO(bytes(data)),
            engine=engine,
            decode_times=False,
            create_default_indexes=False,
        )
    except Exception as exc:  # a broken file: whatever the library says is the reason
        problems.add(f"the NetCDF file cannot be read: {type(exc).__name__}: {exc}")
        return None


def _declared_ok(ds: xr.Dataset, kind: str, limits: Limits, problems: Problems) -> bool:
    """What :func:`_read` will read is within ``limits`` (else problems); only metadata is
    looked at. A file without a time coordinate or forecast variable passes: :func:`_read`
    names what is missing (and reads nothing sized by them)."""
    scratch = Problems()
    tname = time_coordinate(ds, scratch)
    if tname is None:
        return True
    var = data_variable(ds, kind, tname, scratch)
    grid: tuple[str, str] | None = None
    if var is not None and station_dimension(ds, var) is None:
        xd, yd = grid_axes(ds, var)
        if xd is not None and yd is not None:
            grid = (yd, xd)
    return check_declared(ds, tname, var, grid, limits, problems)


def _read(
    ds: xr.Dataset,
    kind: str,
    names: tuple[str, ...],
    dt: float,
    min_steps: int,
    catchments: Catchments | None,
    problems: Problems,
) -> NcForecast | None:
    tname = time_coordinate(ds, problems)
    if tname is None:
        return None
    times = decode_times(ds[tname], problems)
    bounds = str(ds[tname].attrs.get("bounds", ""))
    if times is not None and bounds in ds.variables and ds[bounds].ndim == 2:
        # CF cell bounds: a row covers [lower, upper); the lower bound is its time
        lower = ds[bounds].isel({ds[bounds].dims[1]: 0}).assign_attrs(ds[tname].attrs)
        times = decode_times(lower.rename(tname), problems)
    var = data_variable(ds, kind, tname, problems)
    if times is None or var is None:
        return None
    _check_grid(tname, times, dt, min_steps, problems)
    frt = reference_time(ds, problems)
    meta: dict[str, Any] = {
        "format": "netcdf-cf",
        "variable": var,
        "unit": str(ds[var].attrs.get("units", "")),
        "attributes": {k: _plain(v) for k, v in ds.attrs.items() if k != "forecast_reference_time"},
    }
    if frt is not None:
        meta["forecast_reference_time"] = frt.isoformat()
    scale = to_unit(ds[var], kind, dt, problems)
    if scale is None:
        return None
    got: tuple[np.ndarray, np.ndarray | None, dict[str, Any]] | None
    station = station_dimension(ds, var)
    if station is None and kind == "rain":
        got = grid_rain(ds, var, tname, names, catchments, problems)
    elif station is None:
        problems.add(
            f"variable {var!r} has no station dimension: an inflow forecast needs a variable "
            "with cf_role 'timeseries_id' naming the inflow points",
            field=var,
        )
        return None
    else:
        got = station_values(ds, var, tname, station, kind, names, problems)
    if got is None:
        return None
    value, std, extra = got
    meta.update(extra)
    _check_values(var, value, problems)
    if problems:
        return None
    value, std = value * scale, (std * scale if std is not None else None)
    meta["members"] = int(value.shape[0])
    meta["has_std"] = std is not None
    return NcForecast(times[0], names, value, std, meta)


# --- CF pieces ---------------------------------------------------------------------------------


def time_coordinate(ds: xr.Dataset, problems: Problems) -> str | None:
    for name, v in ds.variables.items():
        if v.ndim == 1 and (v.attrs.get("standard_name") == "time" or v.attrs.get("axis") == "T"):
            return str(name)
    if "time" in ds.variables:
        return "time"
    problems.add(
        "no time coordinate (a variable with standard_name 'time' or axis 'T')", field="time"
    )
    return None


def parse_since(units: str, where: str, problems: Problems) -> tuple[float, datetime] | None:
    """``"<unit> since <date>"`` as (seconds per unit, the epoch, tz-aware UTC)."""
    m = re.fullmatch(r"\s*(\w+?)s?\s+since\s+(.+?)\s*", units or "")
    per = _UNIT_SECONDS.get(m.group(1).lower()) if m else None
    epoch = _iso(m.group(2)) if m else None
    if m is None or per is None or epoch is None:
        problems.add(
            f"time units {short(units)} are not '<seconds|minutes|hours|days> since <ISO date>'",
            field=where,
        )
        return None
    return per, epoch


def decode_times(v: xr.DataArray, problems: Problems) -> list[datetime] | None:
    where = f"{v.name}.units"
    cal = str(v.attrs.get("calendar", "")).lower()
    if cal not in _CALENDARS:
        problems.add(
            f"calendar {cal!r} is not supported (standard, gregorian, proleptic_gregorian)",
            field=f"{v.name}.calendar",
        )
        return None
    since = parse_since(str(v.attrs.get("units", "")), where, problems)
    if since is None:
        return None
    per, epoch = since
    values = np.asarray(v.values, dtype=float)
    if not np.isfinite(values).all():
        problems.add("the time coordinate has missing values", field=str(v.name))
        return None
    return [epoch + timedelta(seconds=round(float(x) * per, 3)) for x in values]


def reference_time(ds: xr.Dataset, problems: Problems) -> datetime | None:
    """The CF ``forecast_reference_time`` (a scalar variable or a global ISO attribute)."""
    if "forecast_reference_time" in ds.variables:
        v = ds["forecast_reference_time"]
        since = parse_since(
            str(v.attrs.get("units", "")), "forecast_reference_time.units", problems
        )
        if since is None or v.size != 1:
            return None
        return since[1] + timedelta(seconds=float(np.asarray(v.values).ravel()[0]) * since[0])
    text = ds.attrs.get("forecast_reference_time")
    if text is None:
        return None
    t = _iso(str(text))
    if t is None:
        problems.add(
            f"forecast_reference_time {short(text)} is not an ISO 8601 time",
            field="forecast_reference_time",
        )
    return t


def data_variable(ds: xr.Dataset, kind: str, tname: str, problems: Problems) -> str | None:
    """The forecast variable: by standard name, else by its units."""
    cands = [str(n) for n, v in ds.data_vars.items() if tname in v.dims]
    ancillary = {a for n in cands for a in str(ds[n].attrs.get("ancillary_variables", "")).split()}
    cands = [n for n in cands if n not in ancillary]
    by_name = [
        n for n in cands if kind == "rain" and ds[n].attrs.get("standard_name") in RAIN_NAMES
    ]
    by_unit = [n for n in cands if _unit_factor(ds[n], kind, 300.0) is not None]
    found = by_name or by_unit
    what = (
        "rain (precipitation_flux, lwe_precipitation_rate; mm/h, kg m-2 s-1, mm)"
        if kind == "rain"
        else "inflow (m3 s-1, l s-1)"
    )
    if len(found) != 1:
        msg = "no" if not found else f"{len(found)} ({', '.join(found)})"
        problems.add(
            f"{msg} variables of {what} over {tname!r}; exactly one is needed", field="variables"
        )
        return None
    return found[0]


def to_unit(v: xr.DataArray, kind: str, dt: float, problems: Problems) -> float | None:
    """The factor to mm/h (rain) or m3/s (inflow)."""
    f = _unit_factor(v, kind, dt)
    if f is None:
        problems.add(
            f"units {short(v.attrs.get('units'))} of {v.name!r} cannot be converted to "
            f"{'mm/h' if kind == 'rain' else 'm3/s'}",
            field=f"{v.name}.units",
        )
    return f


def _unit_factor(v: xr.DataArray, kind: str, dt: float) -> float | None:
    u = _SPACE.sub(" ", str(v.attrs.get("units", "")).strip().lower()).replace("**", "^")
    u = u.replace("^", "").replace(".", " ")
    if kind == "rain":
        if u in RAIN_AMOUNTS:  # an amount per step: mm per dt
            return RAIN_AMOUNTS[u] * 3600.0 / dt
        return factor(u, "rain")
    return factor(u, "flow")


def station_names(ds: xr.Dataset, dim: str) -> list[str]:
    v = next(
        v
        for v in ds.variables.values()
        if v.attrs.get("cf_role") == "timeseries_id" and v.dims and v.dims[0] == dim
    )
    a = np.asarray(v.values)
    if a.ndim == 2:  # char array (station, strlen)
        return [b"".join(r).decode().strip("\x00 ") for r in a.astype("S1")]
    return [x.decode() if isinstance(x, bytes) else str(x) for x in a]


def station_values(
    ds: xr.Dataset,
    var: str,
    tname: str,
    station: str,
    kind: str,
    names: tuple[str, ...],
    problems: Problems,
) -> tuple[np.ndarray, np.ndarray | None, dict[str, Any]] | None:
    """(members, steps, n) values in the order of ``names``, the std, meta additions."""
    before = len(problems.items)
    given = station_names(ds, station)
    where = {n.strip().casefold(): i for i, n in enumerate(given)}
    what = "gauge" if kind == "rain" else "inflow point"
    for i, n in enumerate(given):
        if n.strip().casefold() not in {m.casefold() for m in names}:
            problems.add(
                f"unknown {what} {short(n)} at dimension {station!r} index {i}; known: "
                f"{', '.join(names)}",
                field=f"{station}[{i}]",
            )
    found = [where.get(n.casefold()) for n in names]
    for n, at in zip(names, found, strict=True):
        if at is None:
            problems.add(
                f"missing {what} {n}; all of {', '.join(names)} are required", field=station
            )
    member = member_dimension(ds, var)
    extra_dims = [d for d in ds[var].dims if d not in (tname, station, member)]
    if extra_dims:
        problems.add(
            f"variable {var!r} has dimensions {extra_dims} besides time, station and member",
            field=var,
        )
    if len(problems.items) > before:
        return None
    order = [i for i in found if i is not None]
    dims = ([member] if member else []) + [tname, station]
    a = np.asarray(ds[var].transpose(*dims).values, dtype=float)
    a = (a if member else a[None])[:, :, order]
    std = None
    for sv in str(ds[var].attrs.get("ancillary_variables", "")).split():
        if sv in ds.variables and "standard_error" in str(ds[sv].attrs.get("standard_name", "")):
            std = np.asarray(ds[sv].transpose(tname, station).values, dtype=float)[:, order]
            if not np.isfinite(std).all() or (std < 0).any():
                problems.add(
                    f"variable {sv!r} (the standard deviation) has missing or negative values",
                    field=sv,
                )
    extra: dict[str, Any] = {"layout": "netcdf-station", "dims": {"station": station}}
    if member:
        extra["dims"]["member"] = member
    if kind == "inflow" and a.shape[0] > 1:
        if std is not None:
            problems.add("an inflow ensemble with a standard deviation: send one", field=var)
        extra["std_from"] = f"the spread of {a.shape[0]} members (ddof 0)"
        a, std = a.mean(axis=0, keepdims=True), a.std(axis=0)
    return a, std, extra


def _check_grid(tname: str, times: list[datetime], dt: float, need: int, p: Problems) -> None:
    if len(times) < need:
        p.add(f"{len(times)} time steps; at least {need} are needed", field=tname)
    for k in range(1, len(times)):
        step = (times[k] - times[k - 1]).total_seconds()
        if abs(step - dt) > 1e-3:
            p.add(
                f"time step {step:g} s between index {k - 1} and {k}; the network's step is "
                f"{dt:g} s",
                field=f"{tname}[{k}]",
            )
            return
    if times and (times[0].timestamp() % dt) > 1e-3:
        p.add(
            f"time {times[0].isoformat()} is not on the network's {dt:g} s grid",
            field=f"{tname}[0]",
        )


def _check_values(var: str, value: np.ndarray, problems: Problems) -> None:
    bad = np.argwhere(~np.isfinite(value) | (value < 0))
    for m, k, i in bad[:5]:
        what = "missing" if not np.isfinite(value[m, k, i]) else f"negative ({value[m, k, i]:g})"
        problems.add(
            f"{what} value in {var!r} at time index {k}, point index {i}, member {m}",
            field=f"{var}[member={m},time={k},point={i}]",
        )


def _iso(text: str) -> datetime | None:
    s = text.strip().replace(" UTC", "").replace("Z", "+00:00")
    if re.fullmatch(r"\d{4}-\d{1,2}-\d{1,2}", s):
        s += "T00:00:00"
    s = re.sub(r"^(\S+) (\d)", r"\1T\2", s)
    try:
        t = datetime.fromisoformat(s)
    except ValueError:
        return None
    return t.replace(tzinfo=UTC) if t.tzinfo is None else t.astimezone(UTC)


def _plain(v: object) -> object:
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    return v


__all__ = ["NcForecast", "UploadError", "is_netcdf", "read_netcdf"]
