"""Forecast uploads: round trips, detect_format, types and arguments, a fuzz loop. The problems
of each format are tested in test_uploads_csv.py, test_uploads_json.py and test_uploads_rain.py."""

from __future__ import annotations

import json
import pickle
from collections.abc import Callable
from datetime import UTC, datetime, timedelta
from typing import Any

import numpy as np
import pytest

from solver.formats import (
    DEFAULT_DT,
    ParsedInflow,
    ParsedRain,
    Problem,
    UploadError,
    detect_format,
    parse_inflow,
    parse_rain,
    writers,
)
from tests.backend.upload_helpers import (
    GAUGES,
    NAMES,
    T0,
    base_long,
    checked,
    ensemble_doc,
    ensemble_lines,
    inflow_doc,
    long_lines,
    rain_long,
    stamp,
    to_bytes,
    values,
    wide_lines,
)

# --- round trips -------------------------------------------------------------------------------


def test_long_round_trip_reorders_points() -> None:
    mean, std = values(10, 5, 6), values(11, 5, 6)
    data = to_bytes(long_lines(mean, std, order=NAMES[::-1]))
    got = parse_inflow(data, inflows=NAMES, fmt="csv")
    assert isinstance(got, ParsedInflow)
    assert got.layout == "long" and got.dt == DEFAULT_DT and got.names == NAMES
    assert got.reference_time == T0 and got.reference_time.utcoffset() == timedelta(0)
    assert got.mean.shape == got.std.shape == (5, 6)
    np.testing.assert_array_equal(got.mean, mean)
    np.testing.assert_array_equal(got.std, std)


def test_long_without_std_gives_zeros_and_follows_the_inflows_argument() -> None:
    mean = values(12, 3, 6)
    data = to_bytes(long_lines(mean))
    order = ("w6", "w1", "w5", "w2", "w4", "w3")
    got = parse_inflow(data, inflows=order, fmt="csv")
    assert got.names == order
    np.testing.assert_array_equal(got.mean, mean[:, [NAMES.index(n) for n in order]])
    np.testing.assert_array_equal(got.std, np.zeros((3, 6)))


def test_long_rows_may_be_point_major() -> None:
    mean = values(13, 4, 6)
    lines = long_lines(mean)
    rows = sorted(lines[1:], key=lambda line: (line.split(",")[1], line.split(",")[0]))
    got = parse_inflow(to_bytes([lines[0], *rows]), inflows=NAMES, fmt="csv")
    np.testing.assert_array_equal(got.mean, mean)


def test_wide_round_trip_with_bare_names_and_partial_std() -> None:
    mean, std = values(14, 4, 6), values(15, 4, 6)
    # columns out of order, "w2" meaning w2_mean, std only for w1 and w4
    header = "time,w6_mean,w2,w1_mean,w3_mean,w1_std,w5_mean,w4_mean,w4_std"
    cols = [("w6", 0), ("w2", 0), ("w1", 0), ("w3", 0), ("w1", 1), ("w5", 0), ("w4", 0), ("w4", 1)]
    lines = [header]
    for k in range(4):
        cells = [stamp(k)]
        for name, is_std in cols:
            cells.append(repr(float((std if is_std else mean)[k, NAMES.index(name)])))
        lines.append(",".join(cells))
    got = parse_inflow(to_bytes(lines), inflows=NAMES, fmt="csv")
    assert got.layout == "wide" and got.reference_time == T0
    np.testing.assert_array_equal(got.mean, mean)
    expected_std = np.zeros((4, 6))
    expected_std[:, [0, 3]] = std[:, [0, 3]]
    np.testing.assert_array_equal(got.std, expected_std)


def test_json_round_trip() -> None:
    doc = inflow_doc(steps=6)
    del doc["inflows"]["w3"]["std"]
    doc["inflows"] = dict(reversed(list(doc["inflows"].items())))
    got = parse_inflow(json.dumps(doc).encode(), inflows=NAMES, fmt="json")
    assert got.layout == "json" and got.names == NAMES and got.reference_time == T0
    for p, n in enumerate(NAMES):
        assert got.mean[:, p].tolist() == doc["inflows"][n]["mean"]
        assert got.std[:, p].tolist() == doc["inflows"][n].get("std", [0.0] * 6)


def test_json_dt_is_optional() -> None:
    doc = inflow_doc(steps=2)
    del doc["dt"]
    assert parse_inflow(json.dumps(doc).encode(), inflows=NAMES, fmt="json").dt == DEFAULT_DT


def test_names_are_not_hard_coded() -> None:
    data = b"time,inflow,mean\n2026-01-01 00:00,North,1\n2026-01-01 00:00,south,2\n"
    got = parse_inflow(data, inflows=("south", "north"), fmt="csv")
    assert got.names == ("south", "north")
    np.testing.assert_array_equal(got.mean, [[2.0, 1.0]])


@pytest.mark.parametrize(
    ("first", "expected"),
    [
        ("2026-12-13T06:00:00Z", T0),
        ("2026-12-13 06:00", T0),
        ("2026-12-13T06:00:00", T0),
        ("2026-12-13T07:00:00+01:00", T0),
        ("2026-12-13T01:30-04:30", T0),
        ("2026-12-13T06:00:00.000+00:00", T0),
    ],
)
def test_time_formats(first: str, expected: datetime) -> None:
    lines = wide_lines(values(16, 3, 6))
    lines[1] = first + lines[1][len(stamp(0)) :]
    lines[2] = "2026-12-13T07:05:00+01:00" + lines[2][len(stamp(1)) :]  # same instant as step 1
    got = parse_inflow(to_bytes(lines), inflows=NAMES, fmt="csv")
    assert got.reference_time == expected and got.reference_time.tzinfo is UTC


def test_semicolon_bom_crlf_blank_lines_and_header_spelling() -> None:
    mean, std = values(17, 3, 6), values(18, 3, 6)
    lines = long_lines(mean, std, sep=";")
    lines[0] = " Time ; INFLOW ;Mean; Std "
    lines.insert(4, "")
    lines.insert(8, "   ")
    data = b"\xef\xbb\xbf" + to_bytes(lines, newline="\r\n") + b"\r\n\r\n"
    got = parse_inflow(data, inflows=NAMES, fmt="csv")
    np.testing.assert_array_equal(got.mean, mean)
    np.testing.assert_array_equal(got.std, std)


def test_tab_delimiter_quotes_and_trailing_delimiters() -> None:
    mean = values(19, 2, 6)
    lines = ['"time"\t' + "\t".join(f'"{n}_mean"' for n in NAMES) + "\t"]
    for k in range(2):
        lines.append(stamp(k) + "\t" + "\t".join(repr(float(x)) for x in mean[k]) + "\t\t")
    got = parse_inflow(to_bytes(lines), inflows=NAMES, fmt="csv")
    np.testing.assert_array_equal(got.mean, mean)


def test_json_with_bom_and_case_insensitive_keys() -> None:
    doc = inflow_doc(steps=2)
    doc["inflows"]["W1"] = doc["inflows"].pop("w1")
    got = parse_inflow(b"\xef\xbb\xbf" + json.dumps(doc).encode(), inflows=NAMES, fmt="json")
    assert got.mean[:, 0].tolist() == doc["inflows"]["W1"]["mean"]


# --- detect_format, types, arguments ------------------------------------------------------------


@pytest.mark.parametrize(
    ("data", "media_type", "filename", "expected"),
    [
        (b"time,w1", "application/json", None, "json"),
        (b"time,w1", "application/json; charset=utf-8", "x.csv", "json"),
        (b"time,w1", "application/vnd.api+json", None, "json"),
        (b"{}", None, "forecast.JSON", "json"),
        (b"{}", "text/csv", None, "csv"),
        (b"{}", "text/plain; charset=utf-8", None, "csv"),
        (b"{}", "application/vnd.ms-excel", None, "csv"),
        (b"{}", None, "forecast.csv", "csv"),
        (b"{}", "application/octet-stream", "forecast.txt", "csv"),
        (b'  \n {"a": 1}', "application/octet-stream", "upload.bin", "json"),
        (b"\xef\xbb\xbf[1]", None, None, "json"),
        (b"time,inflow,mean", None, None, "csv"),
        (b"", None, None, "csv"),
    ],
)
def test_detect_format(
    data: bytes, media_type: str | None, filename: str | None, expected: str
) -> None:
    assert detect_format(data, media_type, filename) == expected


def test_problem_to_dict_and_error_summary() -> None:
    problem = Problem("bad", row=3, column="mean")
    assert problem.to_dict() == {"msg": "bad", "row": 3, "column": "mean", "field": None}
    err = UploadError([problem, Problem("worse", field="dt")])
    assert isinstance(err, ValueError)
    assert str(err) == "upload rejected (2 problems): line 3, column 'mean': bad; field 'dt': worse"
    again = pickle.loads(pickle.dumps(err))
    assert again.problems == err.problems and str(again) == str(err)
    with pytest.raises(ValueError, match="at least one"):
        UploadError([])


@pytest.mark.parametrize(
    ("kwargs", "exception"),
    [
        ({"inflows": NAMES, "fmt": "xml"}, ValueError),
        ({"inflows": NAMES, "fmt": "csv", "min_steps": 0}, ValueError),
        ({"inflows": "w1", "fmt": "csv"}, TypeError),
        ({"inflows": (), "fmt": "csv"}, ValueError),
        ({"inflows": ("w1", "W1"), "fmt": "csv"}, ValueError),
        ({"inflows": NAMES, "fmt": "csv", "dt": 0}, ValueError),
        ({"inflows": NAMES, "fmt": "csv", "dt": float("nan")}, ValueError),
        ({"inflows": NAMES, "fmt": "csv", "dt": True}, ValueError),
    ],
)
def test_bad_arguments_are_programming_errors(
    kwargs: dict[str, Any], exception: type[Exception]
) -> None:
    with pytest.raises(exception) as info:
        parse_inflow(b"time,w1\n2026-01-01 00:00,1\n", **kwargs)
    assert not isinstance(info.value, UploadError)


# --- the step (the network's dt) -----------------------------------------------------------------


def test_the_step_is_passed_in() -> None:
    lines = ["time,w1", "2026-12-13T06:00:00Z,1", "2026-12-13T06:10:00Z,2"]
    got = parse_inflow(to_bytes(lines), inflows=("w1",), fmt="csv", dt=600)
    assert got.dt == 600.0 and got.steps == 2
    doc = {"reference_time": stamp(0), "dt": 600, "gauges": {"RG1": {"intensity": [1.0, 2.0]}}}
    rain = parse_rain(json.dumps(doc).encode(), gauges=("RG1",), fmt="json", dt=600.0)
    assert rain.dt == 600.0 and rain.steps == 2


def test_a_file_on_another_step_is_resampled_or_refused() -> None:
    """Adapted: other steps are resampled onto the network's; a step that does not
    divide it (nor is a multiple of it) is refused."""
    lines = ["time,w1", "2026-12-13T06:00:00Z,1", "2026-12-13T06:05:00Z,2"]
    got = parse_inflow(to_bytes(lines), inflows=("w1",), fmt="csv", dt=600)
    assert got.steps == 1 and got.mean[0, 0] == 1.5
    assert got.meta["resampling"]["methods"] == ["block-mean"]
    lines = ["time,w1", "2026-12-13T06:00:00Z,1", "2026-12-13T06:07:00Z,2"]
    with pytest.raises(UploadError) as info:
        parse_inflow(to_bytes(lines), inflows=("w1",), fmt="csv", dt=600, min_steps=3)
    assert [(p.msg, p.column) for p in info.value.problems] == [
        (
            "the time step of 420 s does not divide the network's step of 600 s and is not a "
            "multiple of it; send steps such as 600 s, its divisors or its multiples",
            "time",
        ),
    ]
    doc = inflow_doc(steps=2)
    with pytest.raises(UploadError) as info:
        parse_inflow(json.dumps(doc).encode(), inflows=NAMES, fmt="json", dt=600, min_steps=3)
    assert [(p.msg, p.field) for p in info.value.problems] == [
        ("forecast horizon too short: 2 time steps of 300 s given, at least 6 needed", None),
    ]


# --- writers -------------------------------------------------------------------------------------


@pytest.mark.parametrize("fmt", ["csv", "json"])
def test_the_writers_write_what_the_reader_reads(fmt: str) -> None:
    mean, std = values(50, 5, 6), values(51, 5, 6)
    write = writers.inflow_csv if fmt == "csv" else writers.inflow_json
    data = write(T0, DEFAULT_DT, NAMES, mean, std)
    got = parse_inflow(data, inflows=NAMES, fmt=detect_format(data, None, None))
    assert got.reference_time == T0 and got.layout == ("wide" if fmt == "csv" else "json")
    np.testing.assert_array_equal(got.mean, mean)
    np.testing.assert_array_equal(got.std, std)


# --- fuzz ----------------------------------------------------------------------------------------

ALPHABET = b"0123456789,;.:-+eE \n\r\t\"'TZwRG_{}[]nafix\x00\xff\xef\xbb\xbf"


def _seeds() -> list[bytes]:
    doc = inflow_doc(steps=3)
    ensemble = ensemble_doc(lambda d: None)()
    return [
        to_bytes(base_long(3)),
        to_bytes(wide_lines(values(40, 3, 6), values(41, 3, 6))),
        json.dumps(doc, indent=1).encode(),
        to_bytes(rain_long(values(42, 3, 4), values(43, 3, 4))),
        to_bytes(ensemble_lines(values(44, 2, 2, 4))),
        ensemble,
    ]


def _mutate(rng: np.random.Generator, data: bytes) -> bytes:
    out = bytearray(data)
    for _ in range(int(rng.integers(0, 4))):
        op = int(rng.integers(0, 6))
        at = int(rng.integers(0, len(out) + 1))
        if op == 0 and out:  # replace a byte
            at = min(at, len(out) - 1)
            out[at] = ALPHABET[int(rng.integers(0, len(ALPHABET)))]
        elif op == 1:  # delete a slice
            del out[at : at + int(rng.integers(1, 40))]
        elif op == 2:  # insert random characters
            chunk = bytes(ALPHABET[int(i)] for i in rng.integers(0, len(ALPHABET), 8))
            out[at:at] = chunk
        elif op == 3:  # duplicate or drop a line
            lines = bytes(out).split(b"\n")
            i = int(rng.integers(0, len(lines)))
            lines[i:i] = [lines[i]] if rng.random() < 0.5 else []
            if len(lines) > 1 and rng.random() < 0.5:
                del lines[i]
            out = bytearray(b"\n".join(lines))
        elif op == 4:  # swap two lines
            lines = bytes(out).split(b"\n")
            i, j = (int(x) for x in rng.integers(0, len(lines), 2))
            lines[i], lines[j] = lines[j], lines[i]
            out = bytearray(b"\n".join(lines))
        else:  # truncate
            del out[at:]
    return bytes(out)


def _check_parsed(result: ParsedInflow | ParsedRain) -> None:
    arrays = (
        [result.mean, result.std]
        if isinstance(result, ParsedInflow)
        else [result.intensity] + ([] if result.std is None else [result.std])
    )
    for arr in arrays:
        assert arr.dtype == np.float64 and arr.size > 0
        assert np.all(np.isfinite(arr)) and np.all(arr >= 0)
    assert result.reference_time.tzinfo is UTC and result.dt == DEFAULT_DT


def test_fuzz_parses_or_raises_upload_error() -> None:
    rng = np.random.default_rng(0)
    seeds = _seeds()
    parsers: list[Callable[[bytes], ParsedInflow | ParsedRain]] = [
        lambda d: parse_inflow(d, inflows=NAMES, fmt="csv"),
        lambda d: parse_inflow(d, inflows=NAMES, fmt="json"),
        lambda d: parse_rain(d, gauges=GAUGES, fmt="csv"),
        lambda d: parse_rain(d, gauges=GAUGES, fmt="json"),
    ]
    outcomes = {"parsed": 0, "rejected": 0}
    for i in range(300):
        if i % 4 == 0:
            data = rng.bytes(int(rng.integers(0, 300)))
        else:
            data = _mutate(rng, seeds[int(rng.integers(0, len(seeds)))])
        for parse in parsers:
            try:
                result = parse(data)
            except UploadError as err:
                checked(err)
                outcomes["rejected"] += 1
            else:
                _check_parsed(result)
                outcomes["parsed"] += 1
    assert outcomes["parsed"] > 20 and outcomes["rejected"] > 300
