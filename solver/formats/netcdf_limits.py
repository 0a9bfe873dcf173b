"""The declared sizes of a NetCDF file checked against :class:`~solver.formats.limits.Limits`
before any of its arrays is read: the time axis, the members, stations and grid cells of the
forecast variable, and the decoded bytes of every variable the reader reads (and of the chunks
it must decompress to read them: a chunk is decompressed whole, and one may be larger than its
variable along an unlimited dimension).

Only metadata is touched here (dimensions, dtypes, attributes, chunk shapes): the dataset is
opened lazily, without indexes (``create_default_indexes=False``), so nothing was read yet.
Before that, :func:`outside_the_file` refuses a NetCDF-4 file whose values would be read from
other files of the server.
"""

from __future__ import annotations

import io
import math
from collections.abc import Mapping

import numpy as np
import xarray as xr

from solver.formats.limits import VALUE_BYTES, Limits, decoded, over, shape_text
from solver.formats.netcdf_cf import member_dimension, station_variable
from solver.formats.problems import Problems, short


def check_declared(
    ds: xr.Dataset,
    tname: str,
    var: str | None,
    grid: tuple[str, str] | None,
    limits: Limits,
    problems: Problems,
) -> bool:
    """True if what the reader will read from ``ds`` is within ``limits`` (else the problems,
    each naming its dimension or variable, the declared size and the limit). ``var`` is the
    forecast variable (None: not found; only the time is checked), ``grid`` its (y, x)
    dimensions when it is a rain grid."""
    before = len(problems.items)
    t = ds[tname]
    over(problems, f"the time axis {tname!r}", int(t.size), limits.steps, "steps", tname)
    _whole(ds, tname, limits, problems)
    bounds = str(t.attrs.get("bounds", ""))
    if bounds in ds.variables and ds[bounds].ndim == 2:
        _whole(ds, bounds, limits, problems)
    if var is None:
        return len(problems.items) == before
    sizes = ds[var].sizes
    member = member_dimension(ds, var)
    if member is not None:
        what = f"dimension {member!r} of {var!r}"
        over(problems, what, int(sizes[member]), limits.members, "members", member)
    names = station_variable(ds, var)
    if names is not None:
        station = str(ds.variables[names].dims[0])
        what = f"dimension {station!r} of {var!r}"
        over(problems, what, int(sizes[station]), limits.stations, "stations", station)
        _whole(ds, names, limits, problems)
    if grid is not None:
        yd, xd = grid
        cells = int(sizes[yd]) * int(sizes[xd])
        if cells > limits.cells:
            problems.add(
                f"the grid of {var!r} declares {yd}={sizes[yd]:,} x {xd}={sizes[xd]:,} = "
                f"{cells:,} cells; the limit is {limits.cells:,} cells",
                field=var,
            )
        for d in (yd, xd):
            if d in ds.variables:
                _whole(ds, d, limits, problems)
    if len(problems.items) == before:  # either layout reads the variable whole
        _whole(ds, var, limits, problems)
    for sv in str(ds[var].attrs.get("ancillary_variables", "")).split():
        if sv in ds.variables and "standard_error" in str(ds[sv].attrs.get("standard_name", "")):
            _whole(ds, sv, limits, problems)
    return len(problems.items) == before


def read_cost(
    ds: xr.Dataset, name: str, select: Mapping[str, slice], limits: Limits, problems: Problems
) -> bool:
    """True if reading ``select`` (dimension -> slice; the other dimensions whole) of variable
    ``name`` decodes and decompresses at most ``limits.decoded_bytes`` (else a problem)."""
    v = ds[name]
    spans = [_span(select.get(str(d)), int(n)) for d, n in zip(v.dims, v.shape, strict=True)]
    shape = [b - a for a, b in spans]
    dims = [str(d) for d in v.dims]
    item = max(_item_bytes(v), VALUE_BYTES)
    if decoded(problems, limits, f"variable {name!r}", shape, name, names=dims, item_bytes=item):
        return False
    chunks = v.encoding.get("chunksizes")
    if not chunks:
        return True
    touched = [
        (-(-b // int(c)) - a // int(c)) * int(c) for (a, b), c in zip(spans, chunks, strict=True)
    ]
    size = math.prod(touched) * _item_bytes(v)
    if size <= limits.decoded_bytes:
        return True
    problems.add(
        f"variable {name!r} is stored in chunks of {shape_text(chunks, dims)} values, each "
        f"decompressed whole: reading it decompresses {size:,} bytes; the limit is "
        f"{limits.decoded_bytes:,} bytes",
        field=name,
    )
    return False


def _whole(ds: xr.Dataset, name: str, limits: Limits, problems: Problems) -> bool:
    return read_cost(ds, name, {}, limits, problems)


def _span(sel: slice | None, n: int) -> tuple[int, int]:
    if sel is None:
        return 0, n
    start, stop, _ = sel.indices(n)
    return start, max(start, stop)


def _item_bytes(v: xr.DataArray) -> int:
    """The bytes of one stored value (a string counts as its pointer: its text is in the file)."""
    dtype = np.dtype(v.encoding.get("dtype", v.dtype))
    return 8 if dtype.kind == "O" else max(int(dtype.itemsize), 1)


def outside_the_file(data: bytes, problems: Problems) -> bool:
    """True if a NetCDF-4 (HDF5) file's values are all inside it (else a problem per
    reference out of it). HDF5 lets a dataset keep its values in other files (external
    storage, a virtual dataset) and a group link to objects of other files (external links):
    read on the server, they would load the server's own files into a forecast that anybody
    with a read token can download. The NetCDF-4 data model has none of them (nor soft links),
    so each is refused, before xarray opens the file."""
    import h5py  # type: ignore[import-untyped]

    before = len(problems.items)

    def refuse(name: str, how: str) -> None:
        problems.add(
            f"the NetCDF-4 file {how} ({short(name)}): refused; its values must be in the file",
            field=name,
        )

    def visit(name: str, link: object) -> None:
        if isinstance(link, h5py.ExternalLink):
            refuse(name, "links to an object of another file")
        elif isinstance(link, h5py.SoftLink):
            refuse(name, "has a soft link")
        elif isinstance(link, h5py.HardLink):
            obj = f.get(name)
            if isinstance(obj, h5py.Dataset):
                if obj.external:
                    refuse(name, "keeps a variable's values in another file (external storage)")
                elif obj.is_virtual:
                    refuse(name, "maps a variable onto other files (a virtual dataset)")

    try:
        with h5py.File(io.BytesIO(bytes(data)), "r") as f:
            f.visititems_links(visit)
    except Exception:  # a broken file (xarray's open names it), or too many problems
        pass
    return len(problems.items) == before
