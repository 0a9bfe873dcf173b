"""Delft-FEWS PI-XML: the samples in data/, round trips, mapping, units, missing
values, time zones; resampling of other steps (PI-XML, CSV, JSON)."""

from __future__ import annotations

import json
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np
import pytest

from solver.formats import (
    NameMap,
    OutSeries,
    Problems,
    StepError,
    UploadError,
    detect_format,
    inflow_pixml,
    parse_inflow,
    parse_pixml_observations,
    parse_rain,
    rain_pixml,
    read_series,
    resample,
    sensors_of,
    series_xml,
)

DATA = Path(__file__).parent / "data"
INFLOWS = ("w1", "w2", "w3", "w4", "w5", "w6")
GAUGES = ("RG1", "RG2", "RG3", "RG4")
REF = datetime(2005, 10, 19, tzinfo=UTC)
FEWS = NameMap(
    locations={f"FEWS_LOC_{i}": f"w{i}" for i in range(1, 7)}
    | {f"RAIN_{i}": f"RG{i}" for i in range(1, 5)}
    | {"FEWS_T1": "T1"},
    parameters={
        "Q.fcst": "inflow",
        "Q.fcst.std": "inflow_std",
        "P.fcst": "rain",
        "H.obs": "depth",
        "Q.obs": "flow",
    },
)


def _fill(m: NameMap) -> NameMap:
    return NameMap(m.locations, m.parameters, "linear")


def _msgs(exc: pytest.ExceptionInfo[UploadError]) -> list[tuple[str, str | None]]:
    return [(p.msg, p.field) for p in exc.value.problems]


# --- the samples -----------------------------------------------------------------------------


def test_the_deterministic_sample_is_mapped_converted_and_resampled() -> None:
    data = (DATA / "pi_inflow_fews.xml").read_bytes()
    assert detect_format(data, "", "") == "pi-xml"  # by its content
    got = parse_inflow(data, inflows=INFLOWS, fmt="pi-xml", mapping=_fill(FEWS), min_steps=24)
    # timeZone 1.0: forecastDate 01:00 local is 00:00 UTC, the reference time
    assert got.reference_time == REF and got.steps == 24 and got.layout == "pi-xml"
    # 15 min period means in l/s -> three 300 s rows each, m3/s
    assert got.mean[0:3, 0] == pytest.approx([0.2] * 3)
    assert got.mean[3:6, 0] == pytest.approx([0.223971] * 3)
    assert got.std[:, 5] == pytest.approx([0.07] * 24)
    # the missing value of FEWS_LOC_3 (event 3) is filled between its neighbours
    e2, e4 = 0.4 + 0.05 * np.sin(1.0), 0.4 + 0.05 * np.sin(2.0)
    assert got.mean[9, 2] == pytest.approx(round(e2 * 1000, 3) / 2000 + round(e4 * 1000, 3) / 2000)
    assert got.meta["resampling"] == {
        "from_s": 900.0,
        "to_s": 300.0,
        "type": "mean",
        "methods": ["repeat"],
    }
    assert got.meta["filled"] == 1 and got.meta["issue_time"] == "2005-10-19T00:00:00Z"


def test_a_missing_value_without_a_fill_rule_is_a_problem() -> None:
    data = (DATA / "pi_inflow_fews.xml").read_bytes()
    with pytest.raises(UploadError) as info:
        parse_inflow(data, inflows=INFLOWS, fmt="pi-xml", mapping=FEWS)
    [(msg, field)] = _msgs(info)
    assert field == "series[4].event[3]"
    assert msg.startswith("location 'FEWS_LOC_3', parameter 'Q.fcst': missing value (event 3")


def test_without_the_mapping_the_locations_are_unknown() -> None:
    data = (DATA / "pi_inflow_fews.xml").read_bytes()
    with pytest.raises(UploadError) as info:
        parse_inflow(data, inflows=INFLOWS, fmt="pi-xml")
    first = info.value.problems[0]
    assert first.field == "series[0].header.locationId"
    assert first.msg.startswith("unknown inflow point 'FEWS_LOC_1'")


def test_the_ensemble_sample_in_mm_per_hour_step() -> None:
    data = (DATA / "pi_rain_ensemble.xml").read_bytes()
    got = parse_rain(data, gauges=GAUGES, fmt="pi-xml", mapping=FEWS)
    assert got.intensity.shape == (3, 36, 4) and got.reference_time == REF
    # accumulative 1 mm in the first hour (member 0, RAIN_1) is 1 mm/h for twelve 300 s rows
    assert got.intensity[0, :12, 0] == pytest.approx([1.0] * 12)
    assert got.intensity[2, 24:, 3] == pytest.approx([2.0 + 0.75 + 2] * 12)
    # the total of each member and gauge is kept: mm = sum(mm/h * 300 s / 3600)
    for m in range(3):
        sent = sum(1.0 + 0.5 * m + 0.25 * 0 + k for k in range(3))
        assert got.intensity[m, :, 0].sum() * 300 / 3600 == pytest.approx(sent)
    assert got.meta["resampling"]["type"] == "accumulative"


def test_the_observation_sample() -> None:
    data = (DATA / "pi_observations.xml").read_bytes()
    tanks = [(f"T{i}", 5.0, 1000.0) for i in range(1, 7)]
    sensors = sensors_of(tanks, ["V1", "V2"], GAUGES)
    batch, skipped = parse_pixml_observations(data, sensors=sensors, mapping=FEWS)
    assert skipped == 1 and batch.layout == "pi-xml"
    rows = {(r.sensor, r.quantity, r.time): r.value for r in batch.rows}
    # timeZone 2.0: 02:00 local is 00:00 UTC; 120 cm -> 1.2 m; 35 l/s -> 0.035 m3/s
    assert rows[("T1", "depth", REF)] == pytest.approx(1.2)
    assert rows[("T1", "depth", REF + timedelta(minutes=17))] == pytest.approx(1.3125)
    assert rows[("V1", "flow", REF + timedelta(minutes=10))] == pytest.approx(0.0425)
    assert len(rows) == 6
    with pytest.raises(UploadError) as info:  # without the mapping: FEWS_T1 and H.obs unknown
        parse_pixml_observations(data, sensors=sensors, mapping=NameMap())
    p = info.value.problems[0]
    assert p.field == "series[0].event[0]" and "location 'FEWS_T1', parameter 'H.obs'" in p.msg


# --- round trips -----------------------------------------------------------------------------


@pytest.mark.parametrize("tz", [0.0, 1.0, -5.5])
def test_inflow_round_trip(tz: float) -> None:
    rng = np.random.default_rng(3)
    mean, std = rng.random((30, 6)), 0.1 * rng.random((30, 6))
    data = inflow_pixml(REF, 300.0, INFLOWS, mean, std, time_zone=tz)
    got = parse_inflow(data, inflows=INFLOWS, fmt=detect_format(data, "", "f.xml"))
    assert got.reference_time == REF and got.dt == 300.0
    assert np.array_equal(got.mean, mean) and np.array_equal(got.std, std)
    assert got.meta["issue_time"] == "2005-10-19T00:00:00Z"
    assert got.meta["resampling"]["methods"] == ["none"]


def test_rain_ensemble_round_trip_keeps_members_times_and_metadata() -> None:
    rng = np.random.default_rng(4)
    intensity = 5 * rng.random((4, 20, 4))
    data = rain_pixml(REF, 300.0, GAUGES, intensity, time_zone=2.0)
    series = read_series(data, Problems())
    assert [s.member for s in series[:5]] == [0, 0, 0, 0, 1]
    assert series[0].forecast == REF and series[0].units == "mm/h" and series[0].type == "mean"
    got = parse_rain(data, gauges=GAUGES, fmt="pi-xml")
    assert np.array_equal(got.intensity, intensity) and got.reference_time == REF


def test_series_round_trip_with_missing_values_and_flags() -> None:
    times = [REF + timedelta(minutes=m) for m in (0, 3, 11)]
    out = OutSeries("T1", "depth", "m", times, [1.0, float("nan"), 2.5], flags=["0", "9", "0"])
    [s] = read_series(series_xml([out], time_zone=-3.0), Problems())
    assert s.times == times and s.step_s is None and s.flags == ["0", "9", "0"]
    assert s.values[0] == 1.0 and np.isnan(s.values[1]) and s.values[2] == 2.5


# --- problems --------------------------------------------------------------------------------


def _one(series: OutSeries, fmt_kind: str = "inflow") -> list[tuple[str, str | None]]:
    data = series_xml([series])
    with pytest.raises(UploadError) as info:
        if fmt_kind == "inflow":
            parse_inflow(data, inflows=("w1",), fmt="pi-xml")
        else:
            parse_rain(data, gauges=("RG1",), fmt="pi-xml")
    return _msgs(info)


def test_a_unit_that_cannot_be_converted() -> None:
    ends = [REF + timedelta(seconds=300 * (k + 1)) for k in range(3)]
    [(msg, field)] = _one(OutSeries("w1", "inflow", "ft3/s", ends, [1, 2, 3], "mean", 300))
    assert field == "series[0].header.units"
    assert msg == (
        "location 'w1', parameter 'inflow': unit 'ft3/s' cannot be converted; known "
        "units: m3/s, m^3/s, l/s, m3/h, cfs, gpm, mgd"
    )


def test_a_step_that_does_not_divide_the_network_step() -> None:
    ends = [REF + timedelta(seconds=420 * (k + 1)) for k in range(3)]
    [(msg, field)] = _one(OutSeries("RG1", "rain", "mm/h", ends, [1, 2, 3], "mean", 420), "rain")
    assert field == "series[0].header.timeStep" and "420 s does not divide" in msg


def test_malformed_xml_and_forbidden_entities() -> None:
    with pytest.raises(UploadError) as info:
        parse_inflow(b"<TimeSeries><series>", inflows=("w1",), fmt="pi-xml")
    assert "not well-formed XML" in info.value.problems[0].msg
    bomb = b'<?xml version="1.0"?><!DOCTYPE x [<!ENTITY a "aaaa">]><TimeSeries>&a;</TimeSeries>'
    with pytest.raises(UploadError) as info:
        parse_inflow(bomb, inflows=("w1",), fmt="pi-xml")
    assert "forbidden" in info.value.problems[0].msg


# --- resampling --------------------------------------------------------------------------------


def test_60_s_and_3600_s_means_onto_300_s_keep_their_totals() -> None:
    rng = np.random.default_rng(5)
    fine = rng.random((60, 2))  # 60 min of 60 s means
    out, method = resample(fine, 60.0, 300.0, "mean")
    assert method == "block-mean" and out.shape == (12, 2)
    assert out.sum(axis=0) * 300 == pytest.approx(fine.sum(axis=0) * 60)
    coarse = rng.random((3, 2))
    out, method = resample(coarse, 3600.0, 300.0, "mean")
    assert method == "repeat" and out.shape == (36, 2)
    assert out.sum(axis=0) * 300 == pytest.approx(coarse.sum(axis=0) * 3600)
    with pytest.raises(StepError):
        resample(coarse, 420.0, 300.0, "mean")


def test_an_instantaneous_series_is_interpolated_not_summed() -> None:
    points = np.array([[0.0], [12.0]])  # 0 at t0, 12 an hour later
    out, method = resample(points, 3600.0, 300.0, "instantaneous")
    assert method == "linear-mean" and out.shape == (12, 1)
    assert out[:, 0] == pytest.approx([0.5 + k for k in range(12)])  # means of the line
    minute = np.arange(11.0)[:, None]  # 0..10 at one-minute points
    out, _ = resample(minute, 60.0, 300.0, "instantaneous")
    assert out[:, 0] == pytest.approx([2.5, 7.5])


def test_csv_and_json_on_other_steps_are_resampled() -> None:
    lines = ["time,RG1"] + [f"2005-10-19T00:{m:02d}:00Z,{m % 7}" for m in range(60)]
    got = parse_rain("\n".join(lines).encode(), gauges=("RG1",), fmt="csv", min_steps=12)
    assert got.steps == 12 and got.meta["resampling"]["from_s"] == 60.0
    assert got.intensity.sum() * 300 == pytest.approx(sum(m % 7 for m in range(60)) * 60)
    doc = {
        "reference_time": "2005-10-19T00:00:00Z",
        "dt": 900,
        "inflows": {"w1": {"mean": [1.0, 2.0]}},
    }
    flow = parse_inflow(json.dumps(doc).encode(), inflows=("w1",), fmt="json", min_steps=6)
    assert flow.mean[:, 0].tolist() == [1.0, 1.0, 1.0, 2.0, 2.0, 2.0]
    assert flow.meta["resampling"]["methods"] == ["repeat"]


# --- ccmpc forecast export --format pi-xml --------------------------------------------------


def test_cli_forecast_export_writes_pi_xml_the_reader_reads(
    tmp_path: Path, sim_workdir: Path
) -> None:
    from typer.testing import CliRunner

    import backend.cli as cli

    out = tmp_path / "oct2005.xml"
    args = [
        "forecast",
        "export",
        "--event",
        "oct2005",
        "--out",
        str(out),
        "--format",
        "pi-xml",
        "--workdir",
        str(sim_workdir),
    ]
    result = CliRunner().invoke(cli.app, args)
    assert result.exit_code == 0, result.output
    data = out.read_bytes()
    got = parse_inflow(data, inflows=INFLOWS, fmt=detect_format(data, "", out.name))
    assert got.reference_time == REF and got.steps > 24 and float(got.mean.max()) > 0
    assert got.meta["issue_time"] == "2005-10-19T00:00:00Z"


def test_a_15_minute_rain_forecast_onto_300_s_keeps_its_total() -> None:
    ends = [REF + timedelta(minutes=15 * (k + 1)) for k in range(8)]
    mm = [0.0, 1.5, 4.0, 2.25, 0.5, 0.0, 3.0, 1.0]  # mm per 15 minutes
    data = series_xml(
        [OutSeries("RG1", "rain", "mm", ends, mm, "accumulative", 900.0, forecast=REF)]
    )
    got = parse_rain(data, gauges=("RG1",), fmt="pi-xml")
    assert got.steps == 24 and got.reference_time == REF
    assert got.intensity[0, :, 0].sum() * 300 / 3600 == pytest.approx(sum(mm))
    assert got.intensity[0, 3:6, 0] == pytest.approx([6.0] * 3)  # 1.5 mm in 15 min = 6 mm/h
