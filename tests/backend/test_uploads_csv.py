"""Forecast uploads: every problem of an inflow CSV file (long and wide layout)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest

from solver.formats import (
    MAX_PROBLEMS,
    UploadError,
    parse_inflow,
)
from tests.backend.upload_helpers import (
    NAMES,
    Case,
    base_long,
    find,
    inflow_errors,
    line_of,
    long_lines,
    replace_value,
    stamp,
    to_bytes,
    values,
    wide_lines,
)

# --- CSV problems ------------------------------------------------------------------------------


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
