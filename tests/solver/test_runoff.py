"""Rain forecast -> inflow forecast through SWMM (solver/plant/runoff.py).

Short horizons keep this module at a few seconds: the oct2005 check runs its first two days
(576 steps, about 0.25 s of SWMM), the other checks its first day, which holds the onset of the
event's rain (from step 222, 18:30). Every run has its own work directory under tmp_path.
"""

from __future__ import annotations

import dataclasses
from datetime import UTC, date, datetime, timedelta
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from solver.forecast import InflowForecast
from solver.network import Network
from solver.plant import DEFAULT_START, RainForecast, perfect_forecast, rain_to_inflow
from solver.swmm import SimulationError, read_sections

EVENT = "oct2005"
GAUGES = ("RG1", "RG2", "RG3", "RG4")
TWO_DAYS = 576  # 300 s steps
ONE_DAY = 288


def _event_rain(network: Network, event: str) -> np.ndarray:
    """The event's own rain as (1, steps, gauges) mm/h on the 300 s grid from its start.

    Read from the model's time series and the gauges' format and interval (Astlingen: VOLUME,
    mm per 0:05), converted as SWMM converts VOLUME (mm / interval * 3600 s/h).
    """
    sec = read_sections(network.inp_path)
    ev = network.event(event)
    gauges = {row[0]: row for row in sec["RAINGAGES"]}
    steps = int(ev.duration_s // 300) + 1
    out = np.zeros((steps, len(GAUGES)))
    for j, g in enumerate(GAUGES):
        fmt, interval = gauges[g][1].upper(), gauges[g][2]
        assert fmt == "VOLUME"
        h, m = (int(x) for x in interval.split(":"))
        interval_s = 3600.0 * h + 60.0 * m
        assert interval_s == 300.0  # already on the 300 s grid: no resampling needed
        for row in sec["TIMESERIES"]:
            if row[0] != ev.series[g]:
                continue
            t = datetime.strptime(f"{row[1]} {row[2]}", "%m/%d/%Y %H:%M:%S")
            k, rest = divmod((t - ev.start).total_seconds(), 300.0)
            assert rest == 0.0
            out[int(k), j] = float(row[3]) / interval_s * 3600.0
    return out[None]


def _run(network: Network, workdir: Path, intensity: np.ndarray, **kw: Any) -> InflowForecast:
    rain = RainForecast(GAUGES, intensity, start=kw.pop("start", network.event(EVENT).start), **kw)
    fc = rain_to_inflow(network, rain, workdir)
    assert list(workdir.iterdir()) == []  # .inp, .rpt and .out removed
    return fc


@pytest.fixture(scope="module")
def rain(network: Network) -> np.ndarray:
    return _event_rain(network, EVENT)


@pytest.fixture(scope="module")
def wet(network: Network, rain: np.ndarray, tmp_path_factory) -> InflowForecast:
    """The first two days of oct2005 from the event's own rain."""
    return _run(network, tmp_path_factory.mktemp("wet"), rain[:, :TWO_DAYS])


@pytest.fixture(scope="module")
def dry(network: Network, tmp_path_factory) -> InflowForecast:
    """The same two days without rain: dry-weather flow only."""
    return _run(network, tmp_path_factory.mktemp("dry"), np.zeros((1, TWO_DAYS, 4)))


@pytest.fixture(scope="module")
def day(network: Network, rain: np.ndarray, tmp_path_factory) -> InflowForecast:
    """The first day of oct2005 (one member, no std)."""
    return _run(network, tmp_path_factory.mktemp("day"), rain[:, :ONE_DAY])


# --------------------------------------------------------------------------------------------
# Agreement with the perfect forecast


def test_event_rain_reproduces_the_perfect_forecast(
    network: Network, sim_workdir: Path, wet: InflowForecast
) -> None:
    perfect = perfect_forecast(network, EVENT, sim_workdir)
    assert wet.names == perfect.names and wet.dt == perfect.dt == 300.0 and wet.t0 == 0.0
    assert wet.steps == TWO_DAYS
    # Measured: identical to the last bit on all 576 rows, the last one included. The event copy
    # behind the perfect forecast has no warm-up (it starts at the first rain value, from the
    # .inp's initial state, as this copy does); INTENSITY mm/h written with repr() is the same
    # double SWMM derives from VOLUME mm per 5 min; SWMM is causal, so the later end changes no
    # earlier routing step. The tolerance leaves room only for other platforms' rounding.
    np.testing.assert_allclose(wet.mean, perfect.mean[:TWO_DAYS], rtol=1e-9, atol=1e-12)
    assert (wet.std == 0.0).all()
    assert wet.meta["source"] == "rain" and wet.meta["members"] == 1
    assert wet.meta["gauges"] == list(GAUGES) and wet.meta["std_method"] == "none"
    assert wet.meta["start"] == network.event(EVENT).start.isoformat()


def test_other_rain_steps_give_the_same_rain(
    network: Network, rain: np.ndarray, day: InflowForecast, tmp_path: Path
) -> None:
    """A 600 s forecast equals the 300 s forecast that repeats each of its values twice."""
    r600 = rain[:, :ONE_DAY].reshape(1, ONE_DAY // 2, 2, 4).mean(axis=2)
    coarse = _run(network, tmp_path, r600, dt=600.0)
    fine = _run(network, tmp_path, np.repeat(r600, 2, axis=1))
    assert coarse.steps == fine.steps == ONE_DAY and coarse.dt == 300.0
    np.testing.assert_allclose(coarse.mean, fine.mean, rtol=1e-9, atol=1e-12)
    # and the mean over 10 min keeps the volume: close to the 5 min original
    assert coarse.mean.sum() == pytest.approx(day.mean.sum(), rel=0.01)


# --------------------------------------------------------------------------------------------
# Dry weather


def test_zero_rain_gives_the_dry_weather_flow(
    network: Network, dry: InflowForecast, wet: InflowForecast
) -> None:
    assert (dry.mean > 0.0).all()  # every inflow point carries dry-weather flow from step 0
    assert (dry.std == 0.0).all()
    # never more than with rain; equal before the rain starts (18:30 on day one)
    assert (wet.mean >= dry.mean - 1e-9).all()
    np.testing.assert_allclose(wet.mean[:200], dry.mean[:200], rtol=1e-9, atol=1e-12)
    vol_dry, vol_wet = dry.mean.sum(axis=0) * 300.0, wet.mean.sum(axis=0) * 300.0
    assert (vol_wet > 2.0 * vol_dry).all()  # measured: 4.05 (w4) to 9.04 (w3)

    # the volume per day is the .inp's dry-weather inflow (baseline x hourly patterns): measured
    # 7592.5 m3 on day one (the pipes fill first) and 7598.1 m3 on day two, for 7596.3 m3
    sec = read_sections(network.inp_path)
    patterns: dict[str, list[float]] = {}
    for row in sec["PATTERNS"]:
        values = row[2:] if row[1].upper() == "HOURLY" else row[1:]
        patterns.setdefault(row[0], []).extend(float(x) for x in values)
    daily = 0.0
    for row in sec["DWF"]:
        factor = np.ones(24)
        for name in (p.strip('"') for p in row[3:]):
            if name:
                factor = factor * np.array(patterns[name])
        daily += float(row[2]) * 3600.0 * factor.sum()
    assert daily == pytest.approx(7596.288)
    for d in range(2):
        got = dry.mean[d * ONE_DAY : (d + 1) * ONE_DAY].sum() * 300.0
        assert got == pytest.approx(daily, rel=2e-3)


def test_default_start_and_time_of_day(
    network: Network, dry: InflowForecast, tmp_path: Path
) -> None:
    zero = np.zeros((1, 24, 4))
    default = _run(network, tmp_path, zero, start=None)
    assert default.meta["start"] == DEFAULT_START.isoformat() == "2000-01-01T00:00:00"
    # midnight as the event start, and the model's patterns have no weekday or month factor
    np.testing.assert_allclose(default.mean, dry.mean[:24], rtol=1e-9, atol=1e-12)
    noon = _run(network, tmp_path, zero, start=DEFAULT_START + timedelta(hours=12))
    assert noon.mean[-1].sum() > 2.0 * default.mean[-1].sum()  # pattern 1.8-2.0 vs 0.2-0.3


# --------------------------------------------------------------------------------------------
# Expectation and deviation


def test_doubling_rain_increases_the_inflow_volume(
    network: Network, rain: np.ndarray, day: InflowForecast, tmp_path: Path
) -> None:
    double = _run(network, tmp_path, 2.0 * rain[:, :ONE_DAY])
    v1, v2 = day.mean.sum(axis=0), double.mean.sum(axis=0)
    assert (v2 > 1.3 * v1).all()  # measured: 1.62 (w3) to 1.93 (w2)
    assert (double.mean >= day.mean - 1e-9).all()


def test_ensemble_of_identical_members(
    network: Network, rain: np.ndarray, day: InflowForecast, tmp_path: Path
) -> None:
    ens = _run(network, tmp_path, np.concatenate([rain[:, :ONE_DAY]] * 2))
    np.testing.assert_array_equal(ens.std, 0.0)
    np.testing.assert_allclose(ens.mean, day.mean, rtol=1e-12, atol=0.0)
    assert ens.meta["members"] == 2 and ens.meta["std_method"] == "ensemble"
    assert ens.meta["runs"] == 2


def test_ensemble_spread(
    network: Network, rain: np.ndarray, day: InflowForecast, tmp_path: Path
) -> None:
    r = rain[:, :ONE_DAY]
    double = _run(network, tmp_path, 2.0 * r)
    ens = _run(network, tmp_path, np.concatenate([r, 2.0 * r]))
    np.testing.assert_allclose(ens.mean, 0.5 * (day.mean + double.mean), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(ens.std, 0.5 * np.abs(double.mean - day.mean), rtol=1e-9, atol=1e-15)


def test_rain_std_propagates_to_inflow_std(
    network: Network, rain: np.ndarray, day: InflowForecast, dry: InflowForecast, tmp_path: Path
) -> None:
    r = rain[:, :ONE_DAY]
    fc = _run(network, tmp_path, r, std=0.3 * r[0])
    np.testing.assert_array_equal(fc.mean, day.mean)  # the mean is the run of the mean rain
    up = _run(network, tmp_path, 1.3 * r)
    np.testing.assert_allclose(fc.std, np.abs(up.mean - day.mean), rtol=1e-9, atol=1e-15)
    rainy = day.mean - dry.mean[:ONE_DAY] > 1e-3  # m3/s of run-off above dry weather
    assert rainy.sum(axis=0).min() >= 50  # measured: 65 steps for each inflow
    assert (fc.std[rainy] > 0.0).all()
    assert (fc.std[:200] == 0.0).all()  # no rain yet, no deviation
    assert fc.meta["std_method"] == "first-order" and fc.meta["runs"] == 2


def test_all_zero_std_is_no_std(network: Network, tmp_path: Path) -> None:
    fc = _run(network, tmp_path, np.zeros((1, 12, 4)), std=np.zeros((12, 4)))
    assert fc.meta["std_method"] == "none" and fc.meta["runs"] == 1
    assert (fc.std == 0.0).all()


# --------------------------------------------------------------------------------------------
# Validation and files

GOOD = np.ones((1, 4, 4))


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"intensity": np.ones((4, 4))}, "intensity"),
        ({"intensity": np.ones((0, 4, 4))}, "intensity"),
        ({"intensity": np.ones((1, 0, 4))}, "intensity"),
        ({"intensity": np.ones((1, 4, 3))}, "intensity"),
        ({"intensity": np.full((1, 4, 4), np.nan)}, "intensity"),
        ({"intensity": np.full((1, 4, 4), np.inf)}, "intensity"),
        ({"intensity": -GOOD}, "intensity"),
        ({"intensity": [[["a"] * 4] * 4]}, "intensity"),
        ({"std": np.ones((4, 3))}, "std"),
        ({"std": np.ones((1, 4, 4))}, "std"),
        ({"std": -np.ones((4, 4))}, "std"),
        ({"std": np.full((4, 4), np.nan)}, "std"),
        ({"intensity": np.ones((2, 4, 4)), "std": np.ones((4, 4))}, "std"),
        ({"dt": 0.0}, "dt"),
        ({"dt": -300.0}, "dt"),
        ({"dt": 150.5}, "dt"),
        ({"dt": float("nan")}, "dt"),
        ({"dt": True}, "dt"),
        ({"dt": "300"}, "dt"),
        ({"gauges": ("RG1", "RG1", "RG3", "RG4")}, "gauges"),
        ({"gauges": ()}, "gauges"),
        ({"gauges": "RG1"}, "gauges"),
        ({"gauges": ("RG1", "RG2", "RG3", 4)}, "gauges"),
        ({"start": datetime(2005, 10, 19, tzinfo=UTC)}, "start"),
        ({"start": date(2005, 10, 19)}, "start"),
        ({"start": datetime(2005, 10, 19, 0, 0, 0, 500)}, "start"),
        ({"start": "2005-10-19"}, "start"),
    ],
)
def test_bad_input_names_the_field(kwargs: dict[str, Any], field: str) -> None:
    args: dict[str, Any] = {"gauges": GAUGES, "intensity": GOOD, **kwargs}
    with pytest.raises(ValueError, match=rf"^{field}\b"):
        RainForecast(**args)


def test_valid_input_is_stored_as_float_copies() -> None:
    data = [[[1, 2, 3, 4]]]
    rf = RainForecast(list(GAUGES), data, std=[[0, 0, 0, 1]], dt=600)  # type: ignore[arg-type]
    assert rf.gauges == GAUGES and rf.dt == 600.0 and rf.members == 1 and rf.steps == 1
    assert rf.intensity.dtype == float and rf.std is not None and rf.std.dtype == float
    assert rf.start is None and rf.duration_s == 600.0


@pytest.mark.parametrize(
    ("gauges", "named"),
    [(("RG1", "RG2", "RG3", "RG9"), "unknown.*RG9"), (("RG1", "RG2", "RG3"), "missing.*RG4")],
)
def test_gauges_must_match_the_model(
    network: Network, tmp_path: Path, gauges: tuple[str, ...], named: str
) -> None:
    rain = RainForecast(gauges, np.ones((1, 4, len(gauges))))
    with pytest.raises(ValueError, match=rf"^gauges\b.*{named}"):
        rain_to_inflow(network, rain, tmp_path / "work")
    assert not (tmp_path / "work").exists()


def test_no_files_left_when_swmm_fails(network: Network, tmp_path: Path) -> None:
    text = Path(network.inp_path).read_text(encoding="utf-8")
    assert text.count("C14              J19") == 1
    broken = tmp_path / "broken.inp"
    broken.write_text(text.replace("C14              J19", "C14              JXX"))
    work = tmp_path / "work"
    rain = RainForecast(GAUGES, GOOD)
    with pytest.raises(SimulationError, match="JXX"):
        rain_to_inflow(dataclasses.replace(network, inp_path=broken), rain, work)
    assert list(work.iterdir()) == []
    # the next simulation in this process still runs
    assert rain_to_inflow(network, rain, work).steps == 4
    assert list(work.iterdir()) == []


def test_no_files_left_when_recording_fails(
    network: Network, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    seen: list[Path] = []

    def fail(net: Network, inp: Path) -> np.ndarray:
        assert inp.is_file() and inp.parent == tmp_path
        assert "rainforecast_RG1" in inp.read_text(encoding="utf-8")
        for suffix in (".rpt", ".out"):
            inp.with_suffix(suffix).write_text("partial")
        seen.append(inp)
        raise RuntimeError("recording failed")

    monkeypatch.setattr("solver.plant.runoff.record_uncontrolled", fail)
    with pytest.raises(RuntimeError, match="recording failed"):
        rain_to_inflow(network, RainForecast(GAUGES, GOOD, std=np.ones((4, 4))), tmp_path)
    assert len(seen) == 1 and list(tmp_path.iterdir()) == []
