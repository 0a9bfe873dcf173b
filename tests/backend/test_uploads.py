"""Forecast uploads: CSV long/wide and JSON round trips, every validation problem, a fuzz loop."""

from __future__ import annotations

import json
import pickle
from collections.abc import Callable
from datetime import UTC, datetime, timedelta
from typing import Any

import numpy as np
import pytest

from backend.uploads import (
    DT,
    MAX_PROBLEMS,
    ParsedInflow,
    ParsedRain,
    Problem,
    UploadError,
    detect_format,
    parse_inflow,
    parse_rain,
)

NAMES = ("w1", "w2", "w3", "w4", "w5", "w6")
GAUGES = ("RG1", "RG2", "RG3", "RG4")
T0 = datetime(2026, 12, 13, 6, 0, tzinfo=UTC)
ANY: Any = object()


def stamp(k: int) -> str:
    return (T0 + timedelta(seconds=DT * k)).strftime("%Y-%m-%dT%H:%M:%SZ")


def values(seed: int, *shape: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(0.0, 3.0, shape)


def to_bytes(lines: list[str], newline: str = "\n") -> bytes:
    return (newline.join(lines) + newline).encode()


def long_lines(
    mean: np.ndarray,
    std: np.ndarray | None = None,
    *,
    order: tuple[str, ...] = NAMES,
    sep: str = ",",
    key: str = "inflow",
    value: str = "mean",
) -> list[str]:
    """One line per (time, point); points in `order`, values written exactly (repr)."""
    header = ["time", key, value] + (["std"] if std is not None else [])
    lines = [sep.join(header)]
    for k in range(mean.shape[0]):
        for name in order:
            p = NAMES.index(name) if key == "inflow" else GAUGES.index(name)
            cells = [stamp(k), name, repr(float(mean[k, p]))]
            if std is not None:
                cells.append(repr(float(std[k, p])))
            lines.append(sep.join(cells))
    return lines


def wide_lines(mean: np.ndarray, std: np.ndarray | None = None, sep: str = ",") -> list[str]:
    header = ["time"] + [f"{n}_mean" for n in NAMES]
    if std is not None:
        header += [f"{n}_std" for n in NAMES]
    lines = [sep.join(header)]
    for k in range(mean.shape[0]):
        row = [stamp(k)] + [repr(float(x)) for x in mean[k]]
        if std is not None:
            row += [repr(float(x)) for x in std[k]]
        lines.append(sep.join(row))
    return lines


def base_long(steps: int = 3) -> list[str]:
    """A valid long inflow file: line 2 + 6 k + p holds step k of point NAMES[p]."""
    return long_lines(values(1, steps, 6), values(2, steps, 6))


def line_of(k: int, p: int) -> int:
    return 2 + 6 * k + p


def replace_value(lines: list[str], k: int, p: int, column: int, cell: str) -> list[str]:
    out = list(lines)
    cells = out[line_of(k, p) - 1].split(",")
    cells[column] = cell
    out[line_of(k, p) - 1] = ",".join(cells)
    return out


def inflow_doc(steps: int = 4, **changes: Any) -> dict[str, Any]:
    mean, std = values(3, steps, 6), values(4, steps, 6)
    doc: dict[str, Any] = {
        "reference_time": stamp(0),
        "dt": 300,
        "inflows": {
            n: {"mean": mean[:, p].tolist(), "std": std[:, p].tolist()} for p, n in enumerate(NAMES)
        },
    }
    doc.update(changes)
    return doc


def inflow_errors(data: bytes, fmt: str = "csv", **kwargs: Any) -> list[Problem]:
    with pytest.raises(UploadError) as info:
        parse_inflow(data, inflows=NAMES, fmt=fmt, **kwargs)
    return checked(info.value)


def rain_errors(data: bytes, fmt: str = "csv", **kwargs: Any) -> list[Problem]:
    with pytest.raises(UploadError) as info:
        parse_rain(data, gauges=GAUGES, fmt=fmt, **kwargs)
    return checked(info.value)


def checked(err: UploadError) -> list[Problem]:
    assert type(err) is UploadError
    assert 1 <= len(err.problems) <= MAX_PROBLEMS
    assert all(isinstance(p, Problem) for p in err.problems)
    assert str(err).startswith("upload rejected")
    return err.problems


def find(
    problems: list[Problem],
    contains: str = "",
    *,
    row: Any = ANY,
    column: Any = ANY,
    field: Any = ANY,
) -> Problem:
    """The problem at exactly (row, column, field) whose message contains `contains`."""
    for p in problems:
        if (
            (row is ANY or p.row == row)
            and (column is ANY or p.column == column)
            and (field is ANY or p.field == field)
            and contains.lower() in p.msg.lower()
        ):
            return p
    raise AssertionError(
        f"no problem {contains!r} at row={row} column={column} field={field} in "
        f"{[p.to_dict() for p in problems]}"
    )


# --- round trips -------------------------------------------------------------------------------


def test_long_round_trip_reorders_points() -> None:
    mean, std = values(10, 5, 6), values(11, 5, 6)
    data = to_bytes(long_lines(mean, std, order=NAMES[::-1]))
    got = parse_inflow(data, inflows=NAMES, fmt="csv")
    assert isinstance(got, ParsedInflow)
    assert got.layout == "long" and got.dt == DT and got.names == NAMES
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
    assert parse_inflow(json.dumps(doc).encode(), inflows=NAMES, fmt="json").dt == DT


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


# --- CSV problems ------------------------------------------------------------------------------

Case = tuple[str, Callable[[], bytes], dict[str, Any], dict[str, Any]]


def _drop_point(lines: list[str], name: str) -> list[str]:
    return [line for line in lines if f",{name}," not in line]


def _not_utf8() -> bytes:
    data = bytearray(to_bytes(base_long()))
    start = sum(len(line) + 1 for line in base_long()[:3])  # line 4
    data[start + 25] = 0xFF
    return bytes(data)


def _earlier_new_time() -> bytes:
    lines = base_long()
    lines[line_of(2, 5) - 1] = lines[line_of(2, 5) - 1].replace(stamp(2), stamp(-1))
    return to_bytes(lines)


def _gap() -> bytes:
    lines = base_long(4)
    return to_bytes(lines[:1] + lines[1:13] + lines[19:])  # steps 0, 1, 3


def _missing_combination() -> bytes:
    lines = base_long()
    del lines[line_of(1, 4) - 1]
    return to_bytes(lines)


def _extra_column() -> bytes:
    lines = base_long()
    return to_bytes([lines[0] + ",Comment"] + [line + ",x" for line in lines[1:]])


def _duplicate_long() -> bytes:
    lines = base_long()
    return to_bytes(lines + [lines[2]])


def _ragged() -> bytes:
    lines = base_long()
    lines[4] += ",7"
    return to_bytes(lines)


def _decimal_comma() -> bytes:
    lines = long_lines(values(1, 2, 6), sep=";")
    lines[3] = f"{stamp(0)};w3;0,5"
    return to_bytes(lines)


def _wide(change: Callable[[list[str]], list[str]]) -> Callable[[], bytes]:
    return lambda: to_bytes(change(wide_lines(values(5, 4, 6), values(6, 4, 6))))


def _wide_cell(lines: list[str], k: int, column: int, cell: str) -> list[str]:
    cells = lines[1 + k].split(",")
    cells[column] = cell
    return lines[: 1 + k] + [",".join(cells)] + lines[2 + k :]


def _wide_header(lines: list[str], old: str, new: str) -> list[str]:
    return [lines[0].replace(old, new)] + lines[1:]


def _wide_drop_point(lines: list[str], name: str) -> list[str]:
    header = lines[0].split(",")
    keep = [i for i, c in enumerate(header) if not c.startswith(f"{name}_")]
    return [",".join(line.split(",")[i] for i in keep) for line in lines]


CSV_CASES: list[Case] = [
    ("not utf-8", _not_utf8, {}, {"row": 4, "contains": "UTF-8"}),
    ("empty", lambda: b"", {}, {"row": None, "contains": "empty"}),
    ("only blank lines", lambda: b"\n  \r\n\t\n", {}, {"row": None, "contains": "empty"}),
    ("only a bom", lambda: b"\xef\xbb\xbf", {}, {"row": None, "contains": "empty"}),
    ("no header", lambda: to_bytes(base_long()[1:]), {}, {"row": 1, "contains": "no header"}),
    (
        "missing time column",
        lambda: to_bytes(["when,inflow,mean,std"] + base_long()[1:]),
        {},
        {"row": 1, "column": "time", "contains": "missing column 'time'"},
    ),
    (
        "missing mean column",
        lambda: to_bytes(["time,inflow,std"] + [x.rsplit(",", 2)[0] for x in base_long()[1:]]),
        {},
        {"row": 1, "column": "mean", "contains": "missing column 'mean'"},
    ),
    (
        "header without data",
        lambda: b"time,inflow,mean\n\n",
        {},
        {"row": None, "contains": "no data rows"},
    ),
    (
        "duplicate header column",
        lambda: to_bytes(["time,inflow,mean,Mean"] + base_long()[1:]),
        {},
        {"row": 1, "column": "Mean", "contains": "duplicate column"},
    ),
    (
        "unparseable number",
        lambda: to_bytes(replace_value(base_long(), 1, 2, 2, "abc")),
        {},
        {"row": 10, "column": "mean", "contains": "unparseable number 'abc'"},
    ),
    (
        "missing value",
        lambda: to_bytes(replace_value(base_long(), 1, 2, 3, "")),
        {},
        {"row": 10, "column": "std", "contains": "missing std value"},
    ),
    (
        "decimal comma",
        _decimal_comma,
        {},
        {"row": 4, "column": "mean", "contains": "decimal separator"},
    ),
    (
        "nan",
        lambda: to_bytes(replace_value(base_long(), 2, 0, 3, "NaN")),
        {},
        {"row": 14, "column": "std", "contains": "NaN or infinite"},
    ),
    (
        "inf",
        lambda: to_bytes(replace_value(base_long(), 0, 5, 2, "-inf")),
        {},
        {"row": 7, "column": "mean", "contains": "NaN or infinite"},
    ),
    (
        "overflow",
        lambda: to_bytes(replace_value(base_long(), 0, 1, 2, "1e999")),
        {},
        {"row": 3, "column": "mean", "contains": "too large"},
    ),
    (
        "negative mean",
        lambda: to_bytes(replace_value(base_long(), 1, 0, 2, "-0.5")),
        {},
        {"row": 8, "column": "mean", "contains": "negative mean"},
    ),
    (
        "negative std",
        lambda: to_bytes(replace_value(base_long(), 1, 1, 3, "-1e-3")),
        {},
        {"row": 9, "column": "std", "contains": "negative std"},
    ),
    (
        "unparseable time",
        lambda: to_bytes(replace_value(base_long(), 1, 3, 0, "2026-13-45T06:05")),
        {},
        {"row": 11, "column": "time", "contains": "unparseable time"},
    ),
    (
        "date without time of day",
        lambda: to_bytes(replace_value(base_long(), 0, 0, 0, "2026-12-13")),
        {},
        {"row": 2, "column": "time", "contains": "unparseable time"},
    ),
    (
        "time going back (long)",
        _earlier_new_time,
        {},
        {"row": line_of(2, 5), "column": "time", "contains": "strictly increasing"},
    ),
    (
        "off grid",
        lambda: to_bytes(replace_value(base_long(), 2, 0, 0, "2026-12-13T06:12:00Z")),
        {},
        {"row": 14, "column": "time", "contains": "not on the 300 s grid"},
    ),
    (
        "gap",
        _gap,
        {},
        {"row": line_of(2, 0), "column": "time", "contains": "missing time step (2026-12-13T06:10"},
    ),
    (
        "missing combination",
        _missing_combination,
        {},
        {
            "row": None,
            "column": "inflow",
            "contains": f"no row for time {stamp(1)} and inflow point w5",
        },
    ),
    (
        "unknown point value",
        lambda: to_bytes(replace_value(base_long(), 0, 2, 1, "w7")),
        {},
        {
            "row": 4,
            "column": "inflow",
            "contains": "unknown inflow point 'w7'; known inflow points: w1, w2, w3, w4, w5, w6",
        },
    ),
    (
        "missing point (long)",
        lambda: to_bytes(_drop_point(base_long(), "w6")),
        {},
        {"row": None, "column": "inflow", "contains": "missing inflow point w6"},
    ),
    (
        "extra column",
        _extra_column,
        {},
        {"row": 1, "column": "Comment", "contains": "unexpected column 'Comment'"},
    ),
    (
        "duplicate row (long)",
        _duplicate_long,
        {},
        {"row": 20, "column": None, "contains": "first on line 3"},
    ),
    ("ragged row", _ragged, {}, {"row": 5, "contains": "expected 4 fields"}),
    (
        "too short",
        lambda: to_bytes(base_long(3)),
        {"min_steps": 12},
        {"row": None, "contains": "3 time steps of 300 s given, at least 12 needed"},
    ),
    (
        "wide unknown column",
        _wide(lambda x: _wide_header(x, "w6_mean", "w7_mean")),
        {},
        {
            "row": 1,
            "column": "w7_mean",
            "contains": "unknown inflow point 'w7' in column 'w7_mean'; known inflow points: w1",
        },
    ),
    (
        "wide missing point",
        _wide(lambda x: _wide_drop_point(x, "w6")),
        {},
        {"row": 1, "column": "w6_mean", "contains": "missing inflow point w6"},
    ),
    (
        "wide mean and bare name",
        _wide(lambda x: _wide_header(x, "w6_std", "w1")),
        {},
        {"row": 1, "column": "w1", "contains": "repeats column 'w1_mean'"},
    ),
    (
        "wide long-layout column without key",
        _wide(lambda x: _wide_header(x, "w6_std", "std")),
        {},
        {"row": 1, "column": "std", "contains": "needs a column 'inflow'"},
    ),
    (
        "wide unparseable number",
        _wide(lambda x: _wide_cell(x, 2, 3, "1.2.3")),
        {},
        {"row": 4, "column": "w3_mean", "contains": "unparseable number"},
    ),
    (
        "wide negative std",
        _wide(lambda x: _wide_cell(x, 1, 8, "-2")),
        {},
        {"row": 3, "column": "w2_std", "contains": "negative std"},
    ),
    (
        "wide duplicate time",
        _wide(lambda x: x[:3] + [x[2]] + x[3:]),
        {},
        {"row": 4, "column": "time", "contains": "already on line 3"},
    ),
    (
        "wide not increasing",
        _wide(lambda x: [x[0], x[1], x[3], x[2], x[4]]),
        {},
        {"row": 4, "column": "time", "contains": "strictly increasing"},
    ),
    (
        "wide gap",
        _wide(lambda x: x[:3] + x[4:]),
        {},
        {"row": 4, "column": "time", "contains": "1 missing time step"},
    ),
    (
        "wide off grid",
        _wide(lambda x: _wide_cell(x, 3, 0, "2026-12-13T06:15:30Z")),
        {},
        {"row": 5, "column": "time", "contains": "930 s after the first time"},
    ),
    (
        "wide ragged",
        _wide(lambda x: _wide_cell(x, 0, 1, "1,2")),
        {},
        {"row": 2, "column": None, "contains": "expected 13 fields"},
    ),
]


@pytest.mark.parametrize(
    ("make", "kwargs", "expected"),
    [case[1:] for case in CSV_CASES],
    ids=[case[0] for case in CSV_CASES],
)
def test_csv_problem(
    make: Callable[[], bytes], kwargs: dict[str, Any], expected: dict[str, Any]
) -> None:
    problems = inflow_errors(make(), **kwargs)
    find(problems, **expected, field=None)


def test_problems_are_collected_not_just_the_first() -> None:
    lines = replace_value(base_long(), 0, 1, 2, "x")
    lines = replace_value(lines, 1, 2, 0, "noon")
    lines = replace_value(lines, 2, 3, 3, "-1")
    problems = inflow_errors(to_bytes(lines))
    assert [(p.row, p.column) for p in problems] == [(3, "mean"), (10, "time"), (17, "std")]


def test_problems_stop_at_the_limit() -> None:
    lines = base_long(10)
    for k in range(10):
        for p in range(6):
            lines = replace_value(lines, k, p, 2, "?")
    with pytest.raises(UploadError) as info:
        parse_inflow(to_bytes(lines), inflows=NAMES, fmt="csv")
    err = info.value
    assert len(err.problems) == MAX_PROBLEMS and err.truncated
    assert [p.row for p in err.problems] == list(range(2, 2 + MAX_PROBLEMS))
    assert f"({MAX_PROBLEMS}+ problems)" in str(err)
    assert "line 2, column 'mean': unparseable number '?'" in str(err)


@pytest.mark.parametrize(
    ("layout", "line", "change"),
    [
        ("wide", 3, lambda line: "later" + line[len(stamp(1)) :]),
        ("wide", 3, lambda line: line + ",1"),
        ("wide", 5, lambda line: line + ",1"),  # the last step
        ("long", 9, lambda line: "later" + line[len(stamp(1)) :]),
        ("long", 9, lambda line: line.replace(",", ";")),
        ("long", 25, lambda line: line + ",1"),  # the last row
    ],
)
def test_a_dropped_row_reports_no_follow_on_problems(
    layout: str, line: int, change: Callable[[str], str]
) -> None:
    """No gap, missing point/combination or short horizon because one row was unreadable."""
    mean = values(7, 4, 6)
    lines = wide_lines(mean) if layout == "wide" else long_lines(mean)
    lines[line - 1] = change(lines[line - 1])
    problems = inflow_errors(to_bytes(lines), min_steps=4)
    assert [p.row for p in problems] == [line]


# --- JSON problems -----------------------------------------------------------------------------


def _doc_bytes(change: Callable[[dict[str, Any]], object]) -> Callable[[], bytes]:
    def make() -> bytes:
        doc = inflow_doc()
        change(doc)
        return json.dumps(doc).encode()

    return make


def _set(path: list[str | int], value: object) -> Callable[[dict[str, Any]], object]:
    def change(doc: dict[str, Any]) -> None:
        node: Any = doc
        for part in path[:-1]:
            node = node[part]
        node[path[-1]] = value

    return change


def _delete(path: list[str]) -> Callable[[dict[str, Any]], object]:
    def change(doc: dict[str, Any]) -> None:
        node: Any = doc
        for part in path[:-1]:
            node = node[part]
        del node[path[-1]]

    return change


JSON_CASES: list[Case] = [
    (
        "malformed",
        lambda: b'{\n  "reference_time": "2026-12-13T06:00Z",\n  "dt": 300,,\n}',
        {},
        {"row": 3, "field": None, "contains": "malformed JSON: Expecting property name"},
    ),
    ("truncated", lambda: json.dumps(inflow_doc()).encode()[:-5], {}, {"row": 1}),
    (
        "too deep",
        lambda: b'{"inflows": ' + b"[" * 40 + b"]" * 40 + b"}",
        {},
        {"row": 1, "contains": "nested too deeply"},
    ),
    ("top-level array", lambda: b"[1, 2]", {}, {"field": None, "contains": "must be an object"}),
    ("top-level string", lambda: b'"x"', {}, {"field": None, "contains": "not a string"}),
    ("empty", lambda: b"  \n", {}, {"contains": "empty"}),
    ("not utf-8", lambda: b'{"reference_time": "\xe9"}', {}, {"row": 1, "contains": "UTF-8"}),
    (
        "string number",
        _doc_bytes(_set(["inflows", "w3", "mean", 2], "1.5")),
        {},
        {"field": "inflows.w3.mean[2]", "contains": "valid number"},
    ),
    (
        "boolean",
        _doc_bytes(_set(["inflows", "w2", "std", 0], True)),
        {},
        {"field": "inflows.w2.std[0]", "contains": "valid number"},
    ),
    (
        "number too large",
        _doc_bytes(_set(["inflows", "w2", "std", 1], 10**400)),
        {},
        {"field": "inflows.w2.std[1]", "contains": "too large"},
    ),
    (
        "missing mean",
        _doc_bytes(_delete(["inflows", "w2", "mean"])),
        {},
        {"field": "inflows.w2.mean", "contains": "required"},
    ),
    (
        "extra field",
        _doc_bytes(_set(["inflows", "w1", "p90"], [1.0])),
        {},
        {"field": "inflows.w1.p90", "contains": "unexpected field"},
    ),
    ("extra top field", _doc_bytes(_set(["source"], "x")), {}, {"field": "source"}),
    (
        "inflows not an object",
        _doc_bytes(_set(["inflows"], [1, 2])),
        {},
        {"field": "inflows", "contains": "valid dictionary"},
    ),
    (
        "missing reference time",
        _doc_bytes(_delete(["reference_time"])),
        {},
        {"field": "reference_time", "contains": "required"},
    ),
    (
        "bad reference time",
        _doc_bytes(_set(["reference_time"], "yesterday")),
        {},
        {"field": "reference_time", "contains": "unparseable time 'yesterday'"},
    ),
    ("dt", _doc_bytes(_set(["dt"], 600)), {}, {"field": "dt", "contains": "got 600"}),
    (
        "nan literal",
        lambda: json.dumps(inflow_doc()).replace("]", ", NaN]", 1).encode(),
        {},
        {"field": "inflows.w1.mean[4]", "contains": "NaN or infinite"},
    ),
    (
        "infinity",
        _doc_bytes(_set(["inflows", "w5", "std", 3], float("inf"))),
        {},
        {"field": "inflows.w5.std[3]", "contains": "NaN or infinite"},
    ),
    (
        "negative",
        _doc_bytes(_set(["inflows", "w6", "mean", 1], -0.25)),
        {},
        {"field": "inflows.w6.mean[1]", "contains": "negative mean -0.25"},
    ),
    (
        "mean lengths differ",
        _doc_bytes(_set(["inflows", "w4", "mean"], [1.0, 2.0])),
        {},
        {"field": "inflows.w4.mean", "contains": "2 values, but inflows.w1.mean has 4"},
    ),
    (
        "std length differs",
        _doc_bytes(_set(["inflows", "w1", "std"], [1.0] * 5)),
        {},
        {"field": "inflows.w1.std", "contains": "5 values"},
    ),
    (
        "unknown point",
        _doc_bytes(_set(["inflows", "w7"], {"mean": [1.0] * 4})),
        {},
        {"field": "inflows.w7", "contains": "known inflow points: w1, w2, w3, w4, w5, w6"},
    ),
    (
        "missing point",
        _doc_bytes(_delete(["inflows", "w6"])),
        {},
        {"field": "inflows.w6", "contains": "missing inflow point w6"},
    ),
    (
        "same point twice",
        _doc_bytes(_set(["inflows", "W1"], {"mean": [1.0] * 4})),
        {},
        {"field": "inflows.W1", "contains": "given twice"},
    ),
    (
        "duplicate key",
        lambda: json.dumps(inflow_doc()).replace('"w2":', '"w1":').encode(),
        {},
        {"field": "inflows.w1", "contains": "duplicate key 'w1'"},
    ),
    (
        "too short",
        _doc_bytes(lambda d: None),
        {"min_steps": 5},
        {"field": None, "contains": "4 time steps of 300 s given, at least 5 needed"},
    ),
    (
        "empty lists",
        lambda: json.dumps(
            {"reference_time": stamp(0), "inflows": {n: {"mean": []} for n in NAMES}}
        ).encode(),
        {},
        {"contains": "0 time steps"},
    ),
]


@pytest.mark.parametrize(
    ("make", "kwargs", "expected"),
    [case[1:] for case in JSON_CASES],
    ids=[case[0] for case in JSON_CASES],
)
def test_json_problem(
    make: Callable[[], bytes], kwargs: dict[str, Any], expected: dict[str, Any]
) -> None:
    problems = inflow_errors(make(), fmt="json", **kwargs)
    find(problems, **expected, column=None)


def test_json_problems_are_collected() -> None:
    doc = inflow_doc()
    doc["dt"] = 60
    doc["reference_time"] = "soon"
    doc["inflows"]["w2"]["mean"][3] = -1.0
    del doc["inflows"]["w5"]
    problems = inflow_errors(json.dumps(doc).encode(), fmt="json")
    assert [p.field for p in problems] == [
        "reference_time",
        "dt",
        "inflows.w5",
        "inflows.w2.mean[3]",
    ]


# --- rain ----------------------------------------------------------------------------------------


def rain_long(intensity: np.ndarray, std: np.ndarray | None = None) -> list[str]:
    return long_lines(intensity, std, order=GAUGES, key="gauge", value="intensity")


def test_rain_long_round_trip() -> None:
    intensity, std = values(20, 6, 4), values(21, 6, 4)
    got = parse_rain(to_bytes(rain_long(intensity, std)), gauges=GAUGES, fmt="csv")
    assert isinstance(got, ParsedRain)
    assert got.layout == "long" and got.gauges == GAUGES and got.reference_time == T0
    assert got.intensity.shape == (1, 6, 4)
    np.testing.assert_array_equal(got.intensity[0], intensity)
    assert got.std is not None
    np.testing.assert_array_equal(got.std, std)


def test_rain_long_without_std_has_none() -> None:
    got = parse_rain(to_bytes(rain_long(values(22, 2, 4))), gauges=GAUGES, fmt="csv")
    assert got.std is None


def ensemble_lines(members: np.ndarray) -> list[str]:
    lines = ["time,gauge,intensity,member"]
    for j in range(members.shape[0]):
        for k in range(members.shape[1]):
            for name in GAUGES[::-1]:
                x = float(members[j, k, GAUGES.index(name)])
                lines.append(f"{stamp(k)},{name},{x!r},{j + 1}")
    return lines


def test_rain_long_ensemble() -> None:
    members = values(23, 3, 5, 4)
    lines = ensemble_lines(members)
    lines = [lines[0]] + sorted(lines[1:])  # time-major, member numbers 1..3
    got = parse_rain(to_bytes(lines), gauges=GAUGES, fmt="csv")
    assert got.intensity.shape == (3, 5, 4) and got.std is None
    np.testing.assert_array_equal(got.intensity, members)


def test_rain_wide_round_trip() -> None:
    intensity, std = values(24, 4, 4), values(25, 4, 4)
    lines = ["time,RG4,rg2,RG3_intensity,RG1,RG2_std"]
    for k in range(4):
        cells = [stamp(k)] + [repr(float(intensity[k, g])) for g in (3, 1, 2, 0)]
        lines.append(",".join(cells + [repr(float(std[k, 1]))]))
    got = parse_rain(to_bytes(lines), gauges=GAUGES, fmt="csv")
    assert got.layout == "wide" and got.intensity.shape == (1, 4, 4)
    np.testing.assert_array_equal(got.intensity[0], intensity)
    assert got.std is not None
    np.testing.assert_array_equal(got.std[:, 1], std[:, 1])
    np.testing.assert_array_equal(got.std[:, [0, 2, 3]], np.zeros((4, 3)))


def test_rain_wide_without_std_has_none() -> None:
    lines = ["time," + ",".join(GAUGES), f"{stamp(0)},0,1,2,3"]
    got = parse_rain(to_bytes(lines), gauges=GAUGES, fmt="csv")
    assert got.std is None
    np.testing.assert_array_equal(got.intensity, [[[0.0, 1.0, 2.0, 3.0]]])


def test_rain_json_gauges() -> None:
    intensity, std = values(26, 3, 4), values(27, 3, 4)
    doc = {
        "reference_time": "2026-12-13T07:00:00+01:00",
        "dt": 300.0,
        "gauges": {
            g: {"intensity": intensity[:, i].tolist(), "std": std[:, i].tolist()}
            for i, g in reversed(list(enumerate(GAUGES)))
        },
    }
    got = parse_rain(json.dumps(doc).encode(), gauges=GAUGES, fmt="json")
    assert got.layout == "json" and got.reference_time == T0
    np.testing.assert_array_equal(got.intensity[0], intensity)
    assert got.std is not None
    np.testing.assert_array_equal(got.std, std)


def test_rain_json_ensemble() -> None:
    members = values(28, 4, 3, 4)
    doc = {
        "reference_time": stamp(0),
        "members": [{g: m[:, i].tolist() for i, g in enumerate(GAUGES)} for m in members],
    }
    got = parse_rain(json.dumps(doc).encode(), gauges=GAUGES, fmt="json")
    assert got.intensity.shape == (4, 3, 4) and got.std is None
    np.testing.assert_array_equal(got.intensity, members)


def _ensemble_doc(change: Callable[[dict[str, Any]], object]) -> Callable[[], bytes]:
    def make() -> bytes:
        members = values(29, 3, 3, 4)
        doc = {
            "reference_time": stamp(0),
            "dt": 300,
            "members": [{g: m[:, i].tolist() for i, g in enumerate(GAUGES)} for m in members],
        }
        change(doc)
        return json.dumps(doc).encode()

    return make


def _rain_csv(change: Callable[[list[str]], list[str]], std: bool = True) -> Callable[[], bytes]:
    return lambda: to_bytes(change(rain_long(values(30, 3, 4), values(31, 3, 4) if std else None)))


def _ensemble_csv(change: Callable[[list[str]], list[str]]) -> Callable[[], bytes]:
    return lambda: to_bytes(change(ensemble_lines(values(32, 2, 3, 4))))


RAIN_CASES: list[Case] = [
    (
        "std and member columns",
        _rain_csv(lambda x: [x[0] + ",member"] + [line + ",0" for line in x[1:]]),
        {},
        {"row": 1, "column": "member", "contains": "exclude each other"},
    ),
    (
        "bad member",
        _ensemble_csv(lambda x: x[:5] + [x[5].replace(",1", ",first")] + x[6:]),
        {},
        {"row": 6, "column": "member", "contains": "integer >= 0"},
    ),
    (
        "missing member combination",
        _ensemble_csv(lambda x: x[:-1]),
        {},
        {"row": None, "column": "gauge", "contains": f"time {stamp(2)} and gauge RG1, member 2"},
    ),
    (
        "duplicate member row",
        _ensemble_csv(lambda x: x + [x[14]]),
        {},
        {"row": 26, "contains": "member 2 (first on line 15)"},
    ),
    (
        "unknown gauge",
        _rain_csv(lambda x: x[:3] + [x[3].replace("RG3", "RG9")] + x[4:]),
        {},
        {
            "row": 4,
            "column": "gauge",
            "contains": "unknown gauge 'RG9'; known gauges: RG1, RG2, RG3, RG4",
        },
    ),
    (
        "negative intensity",
        _rain_csv(lambda x: x[:2] + [x[2].split(",")[0] + ",RG2,-3"] + x[3:], std=False),
        {},
        {"row": 3, "column": "intensity", "contains": "negative intensity"},
    ),
    (
        "wide member column",
        lambda: to_bytes(["time,RG1,RG2,RG3,RG4,member", f"{stamp(0)},1,2,3,4,0"]),
        {},
        {"row": 1, "column": "member", "contains": "need the long layout"},
    ),
    (
        "wide missing gauge",
        lambda: to_bytes(["time,RG1,RG2,RG3", f"{stamp(0)},1,2,3"]),
        {},
        {"row": 1, "column": "RG4", "contains": "missing gauge RG4"},
    ),
]


@pytest.mark.parametrize(
    ("make", "kwargs", "expected"),
    [case[1:] for case in RAIN_CASES],
    ids=[case[0] for case in RAIN_CASES],
)
def test_rain_csv_problem(
    make: Callable[[], bytes], kwargs: dict[str, Any], expected: dict[str, Any]
) -> None:
    find(rain_errors(make(), **kwargs), **expected, field=None)


RAIN_JSON_CASES: list[Case] = [
    (
        "gauges and members",
        _ensemble_doc(_set(["gauges"], {g: {"intensity": [1.0] * 3} for g in GAUGES})),
        {},
        {"field": "members", "contains": "exclude each other"},
    ),
    (
        "neither",
        _ensemble_doc(_delete(["members"])),
        {},
        {"field": "gauges", "contains": "required"},
    ),
    ("no members", _ensemble_doc(_set(["members"], [])), {}, {"field": "members"}),
    (
        "member without a gauge",
        _ensemble_doc(lambda d: d["members"][1].pop("RG4")),
        {},
        {"field": "members[1].RG4", "contains": "missing gauge RG4"},
    ),
    (
        "member length",
        _ensemble_doc(_set(["members", 2, "RG1"], [1.0])),
        {},
        {"field": "members[2].RG1", "contains": "1 values, but members[0].RG1 has 3"},
    ),
    (
        "member value",
        _ensemble_doc(_set(["members", 0, "RG2", 1], None)),
        {},
        {"field": "members[0].RG2[1]", "contains": "valid number"},
    ),
    (
        "member unknown gauge",
        _ensemble_doc(_set(["members", 0, "RG5"], [1.0] * 3)),
        {},
        {"field": "members[0].RG5", "contains": "known gauges"},
    ),
    (
        "member negative",
        _ensemble_doc(_set(["members", 1, "RG3", 2], -1)),
        {},
        {"field": "members[1].RG3[2]", "contains": "negative intensity"},
    ),
    (
        "too short",
        _ensemble_doc(lambda d: None),
        {"min_steps": 4},
        {"field": None, "contains": "3 time steps of 300 s given, at least 4 needed"},
    ),
]


@pytest.mark.parametrize(
    ("make", "kwargs", "expected"),
    [case[1:] for case in RAIN_JSON_CASES],
    ids=[case[0] for case in RAIN_JSON_CASES],
)
def test_rain_json_problem(
    make: Callable[[], bytes], kwargs: dict[str, Any], expected: dict[str, Any]
) -> None:
    find(rain_errors(make(), fmt="json", **kwargs), **expected, column=None, row=None)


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
    ],
)
def test_bad_arguments_are_programming_errors(
    kwargs: dict[str, Any], exception: type[Exception]
) -> None:
    with pytest.raises(exception) as info:
        parse_inflow(b"time,w1\n2026-01-01 00:00,1\n", **kwargs)
    assert not isinstance(info.value, UploadError)


# --- fuzz ----------------------------------------------------------------------------------------

ALPHABET = b"0123456789,;.:-+eE \n\r\t\"'TZwRG_{}[]nafix\x00\xff\xef\xbb\xbf"


def _seeds() -> list[bytes]:
    doc = inflow_doc(steps=3)
    ensemble = _ensemble_doc(lambda d: None)()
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
    assert result.reference_time.tzinfo is UTC and result.dt == DT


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
