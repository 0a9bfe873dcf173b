"""NetCDF-CF forecasts: round trips (station rain, an ensemble, inflow), a radar grid reduced to
the gauges by known area weights, and bad files with clear problems."""

from __future__ import annotations

import io
from collections.abc import Callable
from datetime import UTC, datetime, timedelta

import numpy as np
import pytest
import xarray as xr

from solver.formats import (
    NcForecast,
    UploadError,
    detect_format,
    grid_file,
    read_netcdf,
    station_file,
    to_bytes,
)
from solver.network import (
    Catchments,
    Subcatchment,
    clip_to_box,
    load_network,
    polygon_area,
    read_catchments,
)

T0 = datetime(2026, 5, 1, 6, 0, tzinfo=UTC)
GAUGES = ("RG1", "RG2", "RG3", "RG4")
ATTRS = {"title": "test nowcast", "institution": "ccmpc tests", "source": "seeded numbers"}


def rng(seed: int) -> np.random.Generator:
    return np.random.default_rng(seed)


def test_station_rain_round_trip_in_another_order() -> None:
    v = rng(1).uniform(0, 8, (1, 12, 4))
    data = station_file("rain", T0, 300, GAUGES, v, attrs=ATTRS, forecast_reference_time=T0)
    assert data.startswith(b"CDF") and detect_format(data, None, None) == "netcdf"
    fc = read_netcdf(data, kind="rain", names=("RG4", "RG3", "RG2", "RG1"), dt=300)
    assert fc.reference_time == T0 and fc.names == ("RG4", "RG3", "RG2", "RG1")
    assert np.array_equal(fc.value, v[:, :, ::-1]) and fc.std is None
    assert fc.meta["forecast_reference_time"] == T0.isoformat()
    assert {k: fc.meta["attributes"][k] for k in ATTRS} == ATTRS
    assert fc.meta["layout"] == "netcdf-station" and fc.meta["members"] == 1


def test_a_netcdf4_file_reads_like_a_classic_one() -> None:
    v = rng(11).uniform(0, 8, (1, 12, 4))
    classic = station_file("rain", T0, 300, GAUGES, v, attrs=ATTRS)
    ds = xr.open_dataset(_bytes_io(classic), engine="scipy", decode_times=False)
    data = to_bytes(ds, netcdf4=True)
    assert data.startswith(b"\x89HDF") and detect_format(data, None, None) == "netcdf"
    fc = read_netcdf(data, kind="rain", names=GAUGES, dt=300)
    assert fc.reference_time == T0 and np.array_equal(fc.value, v)
    assert {k: fc.meta["attributes"][k] for k in ATTRS} == ATTRS


def test_rain_ensemble_round_trip() -> None:
    v = rng(2).uniform(0, 3, (5, 24, 4))
    fc = read_netcdf(station_file("rain", T0, 300, GAUGES, v), kind="rain", names=GAUGES, dt=300)
    assert np.array_equal(fc.value, v) and fc.meta["members"] == 5
    assert fc.meta["dims"] == {"station": "station", "member": "realization"}


def test_inflow_round_trip_with_std() -> None:
    mean, std = rng(3).uniform(0, 2, (10, 6)), rng(4).uniform(0, 0.2, (10, 6))
    names = tuple(f"w{i}" for i in range(1, 7))
    data = station_file("inflow", T0, 300, names, mean, std, attrs=ATTRS)
    fc = read_netcdf(data, kind="inflow", names=names, dt=300)
    assert np.array_equal(fc.value[0], mean) and fc.std is not None
    assert np.array_equal(fc.std, std) and fc.reference_time == T0


def test_units_kg_per_m2_s_and_mm_per_step() -> None:
    v = rng(5).uniform(0, 1e-3, (6, 4))
    ds = xr.open_dataset(_bytes_io(station_file("rain", T0, 300, GAUGES, v)), engine="scipy")
    ds["rain"].attrs.update(units="kg m-2 s-1", standard_name="precipitation_flux")
    fc = read_netcdf(to_bytes(ds.load()), kind="rain", names=GAUGES, dt=300)
    assert np.allclose(fc.value[0], v * 3600.0)
    ds["rain"].attrs.update(units="mm", standard_name="precipitation_amount")
    fc = read_netcdf(to_bytes(ds.load()), kind="rain", names=GAUGES, dt=300)
    assert np.allclose(fc.value[0], v * 12.0)  # mm per 300 s step -> mm/h


def _bytes_io(data: bytes) -> io.BytesIO:
    return io.BytesIO(data)


# --- the grid -----------------------------------------------------------------------------------


def test_polygon_clipping() -> None:
    tri = [(0.0, 0.0), (2.0, 0.0), (0.0, 2.0)]
    assert polygon_area(tri) == pytest.approx(2.0)
    assert polygon_area(clip_to_box(tri, 0, 1, 0, 1)) == pytest.approx(1.0)
    assert polygon_area(clip_to_box(tri, 1, 2, 0, 1)) == pytest.approx(0.5)


def _two_gauges() -> Catchments:
    square = ((0.0, 0.0), (2.0, 0.0), (2.0, 2.0), (0.0, 2.0))  # 4 cells of the grid
    strip = ((2.0, 0.0), (4.0, 0.0), (4.0, 1.0), (2.0, 1.0))  # 2 cells
    tri = ((0.0, 2.0), (2.0, 4.0), (0.0, 4.0))  # area 2 over three cells (see the test)
    return Catchments(
        (
            Subcatchment("A", "G1", 4.0, square),
            Subcatchment("B", "G1", 2.0, strip),
            Subcatchment("C", "G2", 1.0, tri),
            Subcatchment("D", "G2", 3.0),  # no outline: the cell nearest the gauge
        ),
        {"G1": (0.5, 0.5), "G2": (3.4, 3.6)},
    )


def test_a_grid_is_reduced_by_known_area_weights() -> None:
    x = y = np.array([0.5, 1.5, 2.5, 3.5])  # 1 x 1 cells over [0, 4] x [0, 4]
    r = rng(6).uniform(0, 10, (3, 4, 4))  # (time, y, x)
    data = grid_file(T0, 300, x, y, r, attrs=ATTRS)
    fc = read_netcdf(data, kind="rain", names=("G1", "G2"), dt=300, catchments=_two_gauges())
    # G1: A (4 ha) the mean of the 2 x 2 lower-left cells, B (2 ha) of the cells x 2..4, y 0..1
    a = r[:, 0:2, 0:2].mean(axis=(1, 2))
    b = r[:, 0, 2:4].mean(axis=1)
    assert np.allclose(fc.value[0, :, 0], (4 * a + 2 * b) / 6)
    # G2: C (1 ha, triangle of area 2: 1/4 in cell (y2, x0), 1/4 in (y3, x1), 1/2 in (y3, x0));
    # D (3 ha) has no outline: the cell nearest the gauge at (3.4, 3.6) is (y3, x3)
    c = 0.25 * r[:, 2, 0] + 0.25 * r[:, 3, 1] + 0.5 * r[:, 3, 0]
    assert np.allclose(fc.value[0, :, 1], (1 * c + 3 * r[:, 3, 3]) / 4)
    w = {(j, i): v for j, i, v in fc.meta["weights"]["G2"]}
    assert w == pytest.approx({(2, 0): 0.0625, (3, 1): 0.0625, (3, 0): 0.125, (3, 3): 0.75})
    assert fc.meta["layout"] == "netcdf-grid" and fc.meta["coverage"] == {"G1": 1.0, "G2": 1.0}
    assert any("subcatchment D has no outline" in n for n in fc.meta["notes"])


def test_a_uniform_grid_over_astlingen_gives_every_gauge_that_rain() -> None:
    net = load_network("astlingen")
    catch = read_catchments(net.inp_path)
    assert all(len(s.outline) >= 3 for s in catch.subcatchments)
    x, y = np.linspace(-500, 10500, 23), np.linspace(-500, 10500, 23)
    r = np.full((4, 23, 23), 2.5)
    fc = read_netcdf(
        grid_file(T0, 300, x, y, r), kind="rain", names=GAUGES, dt=300, catchments=catch
    )
    assert np.allclose(fc.value, 2.5)
    for g in GAUGES:
        assert sum(v for _, _, v in fc.meta["weights"][g]) == pytest.approx(1.0)


# --- bad files ----------------------------------------------------------------------------------


def _problems(make: Callable[[], bytes], **kw: object) -> list[str]:
    args: dict[str, object] = {"kind": "rain", "names": GAUGES, "dt": 300.0} | kw
    with pytest.raises(UploadError) as exc:
        read_netcdf(make(), **args)  # type: ignore[arg-type]
    return [f"{p.field}: {p.msg}" for p in exc.value.problems]


def _edited(edit: Callable[[xr.Dataset], xr.Dataset], kind: str = "rain") -> Callable[[], bytes]:
    def make() -> bytes:
        v = rng(7).uniform(0, 5, (6, 4))
        names = GAUGES if kind == "rain" else tuple(f"w{i}" for i in range(1, 5))
        raw = station_file(kind, T0, 300, names, v)
        ds = xr.open_dataset(_bytes_io(raw), engine="scipy", decode_times=False).load()
        return to_bytes(edit(ds))

    return make


def _set(ds: xr.Dataset, var: str, index: dict[str, int], value: float) -> xr.Dataset:
    ds[var][index] = value
    return ds


def _rename_station(ds: xr.Dataset) -> xr.Dataset:
    names = ds["station_name"].values.copy()
    names[2] = "RG9"
    ds["station_name"] = ("station", names, ds["station_name"].attrs)
    return ds


@pytest.mark.parametrize(
    ("make", "expected"),
    [
        (lambda: b"CDF\x01 nonsense", "cannot be read"),
        (lambda: b"time,RG1\n", "not a NetCDF file"),
        (lambda: b"\x89HDF\r\n\x1a\n" + b"\0" * 64, "cannot be read"),
        (
            _edited(lambda ds: _set(ds, "rain", {"time": 3, "station": 1}, float("nan"))),
            "rain[member=0,time=3,point=1]: missing value in 'rain' at time index 3",
        ),
        (_edited(lambda ds: _set(ds, "rain", {"time": 2, "station": 0}, -1.0)), "negative (-1)"),
        (_edited(_rename_station), "station[2]: unknown gauge 'RG9' at dimension 'station'"),
        (_edited(_rename_station), "station: missing gauge RG3"),
        (
            _edited(lambda ds: ds.assign(rain=ds["rain"].assign_attrs(units="furlong"))),
            "rain.units: units 'furlong' of 'rain' cannot be converted to mm/h",
        ),
        (
            _edited(
                lambda ds: ds.assign(rain=ds["rain"].assign_attrs(units="K", standard_name="t"))
            ),
            "variables: no variables of rain",
        ),
        (
            _edited(lambda ds: ds.assign_coords(time=ds["time"].assign_attrs(units="fortnights"))),
            "time.units: time units 'fortnights'",
        ),
        (
            _edited(lambda ds: ds.assign_coords(time=ds["time"].assign_attrs(calendar="360_day"))),
            "time.calendar: calendar '360_day' is not supported",
        ),
        (
            _edited(lambda ds: ds.assign_coords(time=ds["time"] * 2)),
            "time[1]: time step 600 s between index 0 and 1; the network's step is 300 s",
        ),
    ],
)
def test_bad_files_give_clear_problems(make: Callable[[], bytes], expected: str) -> None:
    problems = _problems(make)
    assert any(expected in p for p in problems), problems


def test_an_inflow_file_with_a_gauge_grid_or_too_few_steps() -> None:
    names = tuple(f"w{i}" for i in range(1, 5))
    short = _problems(
        _edited(lambda ds: ds, kind="inflow"), kind="inflow", names=names, min_steps=10
    )
    assert any("6 time steps; at least 10" in p for p in short)
    grid = _problems(lambda: grid_file(T0, 300, np.arange(3.0), np.arange(3.0), np.ones((2, 3, 3))))
    assert any("needs the model's subcatchments" in p for p in grid)


def test_result_type() -> None:
    fc = read_netcdf(
        station_file("rain", T0 + timedelta(minutes=5), 300, GAUGES, np.ones((2, 4))),
        kind="rain",
        names=GAUGES,
        dt=300,
    )
    assert isinstance(fc, NcForecast) and fc.reference_time == T0 + timedelta(minutes=5)


def test_time_bounds_give_the_start_of_each_row() -> None:
    """Period values stamped at the period's end, with CF bounds: row 0 starts at the bound."""
    v = rng(8).uniform(0, 4, (6, 4))
    ds = xr.open_dataset(
        _bytes_io(station_file("rain", T0, 300, GAUGES, v)), engine="scipy", decode_times=False
    ).load()
    t = ds["time"].values
    ds = ds.assign_coords(time=("time", t + 300.0, dict(ds["time"].attrs, bounds="time_bnds")))
    ds["time_bnds"] = (("time", "nv"), np.stack([t, t + 300.0], axis=1))
    fc = read_netcdf(to_bytes(ds), kind="rain", names=GAUGES, dt=300)
    assert fc.reference_time == T0 and np.array_equal(fc.value[0], v)
