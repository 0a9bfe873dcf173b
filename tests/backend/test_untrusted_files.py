"""Untrusted files are parsed within bounds (issue 31): what a file declares is checked against
the ``[limits]`` settings before any array is read or made, and the NetCDF reader runs in a child
process with a memory limit and a timeout, so that a small file declaring a huge array costs a
422 in seconds, never the service's memory.

The bombs are NetCDF-4 (HDF5) files of a few kilobytes written with h5netcdf in ``tmp_path``:
a member dimension of 1.4 million, or a time axis of 10 million, in gzip chunks never written
(read back as HDF5's fill value). On the base code the first took 90 s and 6.3 GB of peak memory
before its answer, the second 53 s and 1.7 GB."""

from __future__ import annotations

import math
import time
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import h5netcdf
import h5py
import numpy as np
import psutil
import pytest
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from backend.app import create_app
from solver.formats import (
    Isolation,
    Limits,
    UploadError,
    inflow_csv,
    inflow_pixml,
    parse_inflow,
    parse_rain,
    read_netcdf,
    station_file,
)
from solver.formats.isolated import run_isolated
from tests.backend.conftest import INFLOWS, REF, Api, _tokens, make_settings

V1 = "/api/v1"
NC = "application/x-netcdf"
EPOCH = "seconds since 2005-10-19 00:00:00"
MiB = 2**20


def bomb(
    path: Path,
    *,
    members: int | None = None,
    steps: int = 48,
    stations: int = len(INFLOWS),
    names: tuple[str, ...] = INFLOWS,
    write_time: bool = True,
) -> bytes:
    """A NetCDF-4 inflow file (``inflow``: members x time x station, float32) whose data was
    never written: its size is that of the metadata, whatever it declares."""
    with h5netcdf.File(path, "w") as f:
        dims = {"time": steps, "station": stations}
        if members is not None:
            dims = {"realization": members, **dims}
        f.dimensions = dims
        t = f.create_variable(
            "time", ("time",), "f8", chunks=(min(steps, 1_000_000),), compression="gzip"
        )
        if write_time:
            t[:] = np.arange(steps) * 300.0
        t.attrs.update({"standard_name": "time", "units": EPOCH, "axis": "T"})
        s = f.create_variable("station", ("station",), h5py.string_dtype())
        s[:] = np.array([names[i % len(names)] for i in range(stations)], dtype=object)
        s.attrs["cf_role"] = "timeseries_id"
        vdims: tuple[str, ...] = ("time", "station")
        chunks: tuple[int, ...] = (min(steps, 100_000), stations)
        if members is not None:
            r = f.create_variable(
                "realization", ("realization",), "i4", chunks=(min(members, 10**6),)
            )
            r.attrs["standard_name"] = "realization"
            vdims, chunks = ("realization", *vdims), (min(members, 10_000), *chunks)
        v = f.create_variable(
            "inflow",
            vdims,
            "f4",
            chunks=chunks,
            compression="gzip",
        )  # read back as HDF5's fill value, 0
        v.attrs["units"] = "m3 s-1"
    return path.read_bytes()


def _api(tmp_path: Path, **limits: Any) -> TestClient:
    settings = make_settings(tmp_path, limits=limits) if limits else make_settings(tmp_path)
    return TestClient(create_app(settings, start_jobs=False))


def _upload(api: Api, data: bytes, kind: str = "inflow") -> tuple[int, dict[str, Any], float]:
    t0 = time.monotonic()
    r = api.post(
        f"{V1}/forecasts",
        files={"file": ("f.nc", data, NC)},
        params={"kind": kind, "min_steps": 1},
    )
    return r.status_code, r.json(), time.monotonic() - t0


def _rss() -> int:
    return int(psutil.Process().memory_info().rss)


@pytest.mark.parametrize(
    ("declared", "said"),
    [
        (
            {"members": 1_400_000},
            "dimension 'realization' of 'inflow' declares 1,400,000 members; the limit is 1,000",
        ),
        (
            {"steps": 10_000_000, "write_time": False},
            "the time axis 'time' declares 10,000,000 steps; the limit is 10,000 steps",
        ),
    ],
)
def test_a_small_netcdf_declaring_a_huge_array_gets_a_422_in_seconds(
    tmp_path: Path, declared: dict[str, Any], said: str
) -> None:
    data = bomb(tmp_path / "bomb.nc", **declared)
    assert len(data) < 16_000
    with _api(tmp_path) as client:
        api = Api(client, *_tokens(client.app))
        _upload(api, bomb(tmp_path / "ok.nc", steps=30))  # the child's fork server is warm
        before = _rss()
        status, body, took = _upload(api, data)
        grew = _rss() - before
        assert api.get(f"{V1}/forecasts").json()["total"] == 1  # only the good one
    assert status == 422, body
    assert any(said in p["msg"] for p in body["detail"]), body
    assert took < 10, f"{took:.1f} s"
    assert grew < 50 * MiB, f"the service grew by {grew / MiB:.0f} MiB"


@pytest.mark.parametrize(
    ("declared", "child", "said"),
    [
        (
            {"members": 1_400_000},
            {"parse_memory_bytes": 300_000_000, "parse_timeout_s": 60},
            "reading the NetCDF file needs more memory than the limit of 300,000,000 bytes; "
            "it was stopped",
        ),
        (
            {"steps": 10_000_000, "write_time": False},
            {"parse_timeout_s": 2},
            "reading the NetCDF file took longer than the limit of 2 s; it was stopped",
        ),
    ],
)
def test_the_reader_child_is_bounded_in_memory_and_time(
    tmp_path: Path, declared: dict[str, Any], child: dict[str, Any], said: str
) -> None:
    """With the declared-size checks off, the child process is the wall: out of its memory
    limit or its time, a 422 naming which; the service's own memory does not move."""
    off = {"members": 10**9, "steps": 10**9, "decoded_bytes": 10**15}
    with _api(tmp_path, **off, **child) as client:
        api = Api(client, *_tokens(client.app))
        _upload(api, bomb(tmp_path / "ok.nc", steps=30))
        before = _rss()
        status, body, took = _upload(api, bomb(tmp_path / "bomb.nc", **declared))
        grew = _rss() - before
    assert status == 422, body
    assert [p["msg"] for p in body["detail"]] == [said]
    assert took < 20, f"{took:.1f} s"
    assert grew < 50 * MiB, f"the service grew by {grew / MiB:.0f} MiB"


def test_the_childs_peak_memory_is_measured_and_stays_under_its_limit(tmp_path: Path) -> None:
    data = bomb(tmp_path / "m.nc", members=1_400_000)
    kw = {"kind": "inflow", "names": INFLOWS, "dt": 300.0}
    iso = Isolation(memory_bytes=300_000_000, timeout_s=20)
    checked = run_isolated(read_netcdf, (data,), kw, iso, what="the NetCDF file")
    off = Limits(members=10**9, decoded_bytes=10**15)
    unchecked = run_isolated(read_netcdf, (data,), kw | {"limits": off}, iso)
    for out in (checked, unchecked):
        assert out.problems and out.peak_rss_bytes is not None
        assert out.peak_rss_bytes < 600 * MiB  # the fork server's share and the 300 MB limit
    assert "declares 1,400,000 members" in checked.problems[0].msg
    assert "needs more memory than the limit" in unchecked.problems[0].msg


def test_limits_are_settings(tmp_path: Path) -> None:
    v = np.full((6, 24, 4), 1.0)
    data = station_file("rain", REF, 300, ("RG1", "RG2", "RG3", "RG4"), v)
    with _api(tmp_path, members=5) as client:
        api = Api(client, *_tokens(client.app))
        status, body, _ = _upload(api, data, kind="rain")
    assert status == 422
    assert body["detail"][0]["msg"] == (
        "dimension 'realization' of 'rain' declares 6 members; the limit is 5 members"
    )
    assert body["detail"][0]["field"] == "realization"
    with _api(tmp_path / "default") as client:
        api = Api(client, *_tokens(client.app))
        status, body, _ = _upload(api, data, kind="rain")
    assert status == 202, body


# --- declared shapes, fuzzed ------------------------------------------------------------------

SMALL = Limits(members=40, steps=300, stations=30, cells=400, series=50, decoded_bytes=400_000)
_SIZES = st.sampled_from([1, 2, 3, 7, 29, 31, 41, 299, 301, 5_000, 100_000, 3_000_000])


@settings(
    max_examples=30,
    derandomize=True,
    database=None,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(
    members=st.none() | _SIZES,
    steps=_SIZES.filter(lambda n: n > 1),
    stations=st.sampled_from([1, 6, 31, 5_000]),
)
def test_declared_shapes_fuzzed(
    tmp_path: Path, members: int | None, steps: int, stations: int
) -> None:
    """Any declared (members, steps, stations): a forecast within the limits, or an
    UploadError that names the limit when a declared size is over it; fast, whatever it says."""
    path = tmp_path / f"f-{members}-{steps}-{stations}.nc"
    names = tuple(f"p{i}" for i in range(stations)) if stations != len(INFLOWS) else INFLOWS
    w = steps <= 10_000  # a longer axis stays unwritten (read back as zeros)
    data = bomb(path, members=members, steps=steps, stations=stations, names=names, write_time=w)
    path.unlink()
    declared = (members or 1) * steps * stations * 8
    over = (
        (members or 1) > SMALL.members
        or steps > SMALL.steps
        or stations > SMALL.stations
        or declared > SMALL.decoded_bytes
    )
    t0 = time.monotonic()
    try:
        fc = read_netcdf(data, kind="inflow", names=names, dt=300.0, limits=SMALL)
    except UploadError as exc:
        msgs = [p.msg for p in exc.problems]
        assert (any("the limit is" in m for m in msgs)) == over, msgs
    else:
        assert not over and fc.value.shape[1:] == (steps, stations)
    assert time.monotonic() - t0 < 5


@settings(max_examples=15, derandomize=True, database=None, deadline=None)
@given(
    members=st.sampled_from([1, 3, 41, 100_000]),
    steps=st.sampled_from([2, 299, 301, 1_000_000]),
    ny=st.sampled_from([2, 19, 21, 3_000]),
    nx=st.sampled_from([2, 21, 3_000]),
)
def test_declared_grid_shapes_fuzzed(members: int, steps: int, ny: int, nx: int) -> None:
    """A rain grid declaring any (members, steps, y, x): refused naming a limit when one is
    over it, before anything is read (the grid's reduction needs the model; not given here)."""
    import io

    buf = io.BytesIO()
    with h5netcdf.File(buf, "w") as f:
        f.dimensions = {"realization": members, "time": steps, "y": ny, "x": nx}
        t = f.create_variable("time", ("time",), "f8", chunks=(min(steps, 100_000),))
        t.attrs.update({"standard_name": "time", "units": EPOCH, "axis": "T"})
        for d in ("y", "x"):
            f.create_variable(d, (d,), "f8", chunks=(min(f.dimensions[d].size, 1000),))
        f.create_variable("realization", ("realization",), "i4").attrs["standard_name"] = (
            "realization"
        )
        v = f.create_variable(
            "rain",
            ("realization", "time", "y", "x"),
            "f4",
            chunks=(1, min(steps, 100), min(ny, 50), min(nx, 50)),
            compression="gzip",
        )
        v.attrs.update({"standard_name": "lwe_precipitation_rate", "units": "mm h-1"})
    over = (
        members > SMALL.members
        or steps > SMALL.steps
        or ny * nx > SMALL.cells
        or members * steps * ny * nx * 8 > SMALL.decoded_bytes
    )
    t0 = time.monotonic()
    with pytest.raises(UploadError) as err:
        read_netcdf(buf.getvalue(), kind="rain", names=("RG1",), dt=300.0, limits=SMALL)
    msgs = [p.msg for p in err.value.problems]
    assert any("the limit is" in m for m in msgs) == over, msgs
    if not over:
        assert any("needs the model's subcatchments" in m for m in msgs), msgs
    assert time.monotonic() - t0 < 5


# --- the same bounds for PI-XML, CSV and JSON -------------------------------------------------

T0 = datetime(2005, 10, 19, tzinfo=UTC)
CENTURY = 100 * 365 * 86400  # a multiple of 300 s


def _pixml(steps: int = 4, **edit: str) -> bytes:
    text = inflow_pixml(T0, 300.0, INFLOWS, np.ones((steps, len(INFLOWS)))).decode()
    for old, new in edit.items():
        text = text.replace(old, new)
    return text.encode()


def test_a_pixml_end_date_a_century_away_is_refused_before_the_array_is_made() -> None:
    end = f'<endDate date="{T0.year + 100}-10-19" time="00:05:00" />'
    data = _pixml(**{'<endDate date="2005-10-19" time="00:20:00" />': end})
    t0 = time.monotonic()
    with pytest.raises(UploadError) as err:
        parse_inflow(data, inflows=INFLOWS, fmt="pi-xml")
    assert time.monotonic() - t0 < 5
    msg = err.value.problems[0].msg
    assert "from 2005-10-19T00:05:00Z to 2105-" in msg
    assert "steps; the limit is 10,000 steps" in msg


def test_pixml_series_over_the_limit_are_refused() -> None:
    data = _pixml()
    with pytest.raises(UploadError) as err:
        parse_inflow(data, inflows=INFLOWS, fmt="pi-xml", limits=Limits(series=5))
    assert [p.msg for p in err.value.problems] == [
        "the document declares 6 series; the limit is 5 series"
    ]
    assert parse_inflow(data, inflows=INFLOWS, fmt="pi-xml").steps == 4


def test_a_csv_on_a_century_step_is_refused_before_it_is_resampled() -> None:
    """Two rows a century apart: on the network's 300 s step, 21 million rows (1 GB)."""
    data = inflow_csv(T0, float(CENTURY), INFLOWS, np.ones((2, 6)), np.zeros((2, 6)))
    t0 = time.monotonic()
    with pytest.raises(UploadError) as err:
        parse_inflow(data, inflows=INFLOWS, fmt="csv")
    assert time.monotonic() - t0 < 5
    assert [p.msg for p in err.value.problems] == [
        "the time axis declares 21,024,000 steps on the network's step (after resampling 2 "
        "steps of the file's own); the limit is 10,000 steps"
    ]


def test_csv_and_json_members_and_rows_over_the_limits_are_refused() -> None:
    gauges = ("RG1", "RG2")
    rows = ["time,gauge,intensity,member"]
    for m in range(4):
        for k in range(3):
            t = (T0 + timedelta(minutes=5 * k)).strftime("%Y-%m-%dT%H:%M:%SZ")
            rows += [f"{t},{g},1.0,{m}" for g in gauges]
    csv = ("\n".join(rows) + "\n").encode()
    doc = (
        '{"reference_time": "2005-10-19T00:00:00Z", "dt": 300, "members": ['
        + ",".join('{"RG1": [1, 1, 1], "RG2": [1, 1, 1]}' for _ in range(4))
        + "]}"
    ).encode()
    for data, fmt in ((csv, "csv"), (doc, "json")):
        assert parse_rain(data, gauges=gauges, fmt=fmt).intensity.shape == (4, 3, 2)
        with pytest.raises(UploadError) as err:
            parse_rain(data, gauges=gauges, fmt=fmt, limits=Limits(members=3))
        assert [p.msg for p in err.value.problems] == [
            "the file declares 4 ensemble members; the limit is 3"
        ], fmt
        with pytest.raises(UploadError) as err:
            parse_rain(data, gauges=gauges, fmt=fmt, limits=Limits(steps=2))
        assert "the time axis declares 3 steps; the limit is 2 steps" in str(err.value), fmt
        with pytest.raises(UploadError) as err:
            parse_rain(data, gauges=gauges, fmt=fmt, limits=Limits(decoded_bytes=100))
        assert "= 192 bytes decoded; the limit is 100 bytes" in str(err.value), fmt
    assert math.isclose(CENTURY / 300, 10_512_000)


# --- values from outside the file -------------------------------------------------------------


def _pointing_out(path: Path, how: str, target: Path) -> bytes:
    """A valid NetCDF-4 inflow file whose ``inflow`` (uint8, 2 x 6) is read from ``target``:
    HDF5 external storage, a virtual dataset, or an external link."""
    with h5netcdf.File(path, "w") as f:
        f.dimensions = {"time": 2, "station": 6}
        t = f.create_variable("time", ("time",), "f8")
        t[:] = [0.0, 300.0]
        t.attrs.update({"standard_name": "time", "units": EPOCH, "axis": "T"})
        s = f.create_variable("station", ("station",), h5py.string_dtype())
        s[:] = np.array(INFLOWS, dtype=object)
        s.attrs["cf_role"] = "timeseries_id"
        f.create_variable("inflow", ("time", "station"), "u1").attrs["units"] = "m3 s-1"
    with h5py.File(path, "a") as h:
        del h["inflow"]
        if how == "external":
            d = h.create_dataset("inflow", (2, 6), "u1", external=[(str(target), 0, 12)])
        elif how == "virtual":
            layout = h5py.VirtualLayout(shape=(2, 6), dtype="u1")
            layout[:] = h5py.VirtualSource(str(target), "data", shape=(2, 6))
            d = h.create_virtual_dataset("inflow", layout)
        else:
            h["inflow"] = h5py.ExternalLink(str(target), "data")
        if how != "link":
            d.attrs["units"] = "m3 s-1"
            d.dims[0].attach_scale(h["time"])
            d.dims[1].attach_scale(h["station"])
    return path.read_bytes()


@pytest.mark.parametrize(
    ("how", "said"),
    [
        ("external", "keeps a variable's values in another file (external storage)"),
        ("virtual", "maps a variable onto other files (a virtual dataset)"),
        ("link", "links to an object of another file"),
    ],
)
def test_values_from_other_files_of_the_server_are_refused(
    tmp_path: Path, how: str, said: str
) -> None:
    """On the base code an external-storage file was accepted with the server's file as its
    values (b"SECRETSECRET" read back from the forecast)."""
    secret = tmp_path / "secret.bin"
    secret.write_bytes(b"SECRETSECRETSECRET")
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as o:
        o["data"] = np.frombuffer(b"OTHERFILEDAT", dtype="u1").reshape(2, 6)
    target = secret if how == "external" else other
    data = _pointing_out(tmp_path / f"{how}.nc", how, target)
    with pytest.raises(UploadError) as err:
        read_netcdf(data, kind="inflow", names=INFLOWS, dt=300.0)
    assert [p.msg for p in err.value.problems] == [
        f"the NetCDF-4 file {said} ('inflow'): refused; its values must be in the file"
    ]
