"""Forecast uploads: parse and validate inflow and rain forecasts sent as CSV or JSON.

Pure parsing and validation (no web framework, no database). :func:`parse_inflow` and
:func:`parse_rain` turn the bytes of an upload into numpy arrays, or raise :class:`UploadError`,
whose ``problems`` say exactly what is wrong and where. Nothing is ever returned half-parsed.
:func:`detect_format` picks ``"csv"`` or ``"json"`` from the media type, the file name or the
content.

Upload formats
==============

Common rules

* Times are ISO 8601 date-times: ``2026-12-13T06:00:00Z``, ``2026-12-13 06:00``,
  ``2026-12-13T07:00:00+01:00``. A time without an offset is UTC. The time of the first data
  row (JSON: ``reference_time``) is the reference time.
* The step is 300 s (5 min), the only one accepted. Times must be strictly increasing, lie on
  the 300 s grid from the reference time and leave no step out.
* Inflows are in m3/s, rain intensities in mm/h; every value is a finite number >= 0.
* Every inflow point (rain gauge) of the network must be present; unknown ones are rejected.
  Names match case-insensitively.

CSV: UTF-8 (a BOM is fine); ``,``, ``;`` or tab as delimiter (whichever the header line uses);
``.`` as the decimal separator; blank lines are ignored; column names are case-insensitive and
trimmed; line 1 is the header. The layout is read from the header: a column ``inflow`` (rain:
``gauge``) means the long layout, otherwise the wide layout.

* Inflow, long layout: one row per time and inflow point. ``std`` is optional (zeros); any
  other column is an error. Every time needs a row for every inflow point::

      time,inflow,mean,std
      2026-12-13T06:00:00Z,w1,0.120,0.010
      2026-12-13T06:00:00Z,w2,0.400,0.050

* Inflow, wide layout: one row per time. ``<point>_mean`` (or just ``<point>``) per inflow
  point; ``<point>_std`` is optional, point by point (zeros)::

      time,w1_mean,w1_std,w2_mean,w2_std,...
      2026-12-13T06:00:00Z,0.120,0.010,0.400,0.050,...

* Rain, long layout: one row per time and gauge (and member)::

      time,gauge,intensity[,std][,member]

  ``member`` (an integer >= 0) makes an ensemble; every member needs every time and gauge, and
  members are ordered by number. ``std`` and ``member`` exclude each other.

* Rain, wide layout: one row per time; ``<gauge>`` (or ``<gauge>_intensity``) per gauge,
  ``<gauge>_std`` optional (the others then get zeros). No members::

      time,RG1,RG2,RG3,RG4[,RG1_std,...]

JSON: UTF-8, one object. ``dt`` may be left out; if given it must be 300. Element ``i`` of every
list is the value at ``reference_time + i * 300 s``; all lists have the same length. Numbers must
be JSON numbers (not strings); unknown fields are errors; ``std`` is optional::

    {"reference_time": "2026-12-13T06:00:00Z", "dt": 300,
     "inflows": {"w1": {"mean": [0.12, ...], "std": [0.01, ...]}, "w2": {...}, ...}}

    {"reference_time": "...", "dt": 300,
     "gauges": {"RG1": {"intensity": [1.5, ...], "std": [0.3, ...]}, "RG2": {...}, ...}}

    {"reference_time": "...", "dt": 300,
     "members": [{"RG1": [1.5, ...], "RG2": [...], ...}, {"RG1": [...], ...}, ...]}

``gauges`` and ``members`` (an ensemble, without std) exclude each other.

Problems: at most :data:`MAX_PROBLEMS` are collected (``UploadError.truncated`` says whether
more were cut off). Each has ``msg`` and, where it applies, ``row`` (1-based CSV line, header =
line 1; for malformed JSON the line of the syntax error), ``column`` (the CSV column name as
written in the header) and ``field`` (a JSON path such as ``inflows.w3.mean[5]``).
"""

from __future__ import annotations

import codecs
import csv
import io
import json
import math
import re
from collections import Counter
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from typing import Any, TypeVar

import numpy as np
from pydantic import BaseModel, ConfigDict, ValidationError

DT = 300.0  # the only accepted step, seconds
MAX_PROBLEMS = 20  # problems collected before giving up
MAX_JSON_DEPTH = 16  # the formats need 4 levels of nesting

_STEP = timedelta(seconds=DT)
_CSV_MEDIA_TYPES = frozenset({"text/csv", "text/plain", "application/vnd.ms-excel"})
_DELIMITERS = (",", ";", "\t")
_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")
_NOT_FINITE = frozenset({"nan", "inf", "infinity"})
_DECIMAL_COMMA = re.compile(r"[+-]?\d*,\d+")
_TIME_PREFIX = re.compile(r"\d{4}-\d{2}-\d{2}[Tt ]\d{2}:\d{2}")
_MEMBER = re.compile(r"\d{1,9}")
# a string (an unterminated one runs to the end: every match attempt at a quote succeeds, so the
# scan stays linear; with only terminated strings matching, each quote of a long unterminated
# string restarted a scan to the end, quadratic in the upload's size) or a bracket
_JSON_TOKEN = re.compile(r'"[^"\\]*(?:\\.[^"\\]*)*(?:"|\\?\Z)|[\[\]{}]', re.S)
_T = TypeVar("_T")


# --- public types ------------------------------------------------------------------------------


@dataclass(frozen=True)
class Problem:
    """One thing wrong with an upload, and where."""

    msg: str
    row: int | None = None  # 1-based line number in the CSV file (header is line 1)
    column: str | None = None  # CSV column name
    field: str | None = None  # JSON path like "inflows.w3.mean[5]" or "reference_time"

    def to_dict(self) -> dict[str, Any]:
        return {"msg": self.msg, "row": self.row, "column": self.column, "field": self.field}

    def __str__(self) -> str:
        where = []
        if self.row is not None:
            where.append(f"line {self.row}")
        if self.column is not None:
            where.append(f"column {self.column!r}")
        if self.field is not None:
            where.append(f"field {self.field!r}")
        return f"{', '.join(where)}: {self.msg}" if where else self.msg


class UploadError(ValueError):
    """The upload was rejected; ``problems`` (at least one) say why."""

    problems: list[Problem]
    truncated: bool  # more problems than MAX_PROBLEMS: the rest were not collected

    def __init__(self, problems: Sequence[Problem], truncated: bool = False) -> None:
        if not problems:
            raise ValueError("an UploadError needs at least one problem")
        self.problems = list(problems)
        self.truncated = truncated
        super().__init__(self._summary())

    def __reduce__(self) -> tuple[Any, ...]:
        return (type(self), (self.problems, self.truncated))

    def _summary(self, shown: int = 3) -> str:
        n = len(self.problems)
        count = f"{n}{'+' if self.truncated else ''} problem{'' if n == 1 else 's'}"
        text = "; ".join(str(p) for p in self.problems[:shown])
        if n > shown:
            text += f"; and {n - shown}{'+' if self.truncated else ''} more"
        return f"upload rejected ({count}): {text}"


@dataclass(frozen=True, eq=False)  # eq=False: arrays have no single truth value
class ParsedInflow:
    reference_time: datetime  # tz-aware UTC; time of row 0
    dt: float  # 300.0
    names: tuple[str, ...]  # inflow point names in the order given by the `inflows` argument
    mean: np.ndarray  # (steps, n) m3/s, float
    std: np.ndarray  # (steps, n) m3/s, float (zeros if the file gives none)
    layout: str  # "long" | "wide" | "json"

    @property
    def steps(self) -> int:
        return int(self.mean.shape[0])


@dataclass(frozen=True, eq=False)
class ParsedRain:
    reference_time: datetime
    dt: float
    gauges: tuple[str, ...]  # in the order of the `gauges` argument
    intensity: np.ndarray  # (members, steps, g) mm/h, members >= 1
    std: np.ndarray | None  # (steps, g) mm/h or None
    layout: str

    @property
    def steps(self) -> int:
        return int(self.intensity.shape[1])


def detect_format(data: bytes, media_type: str | None, filename: str | None) -> str:
    """``"json"`` or ``"csv"``: from the media type, else the file name, else the content."""
    media = (media_type or "").split(";", 1)[0].strip().lower()
    name = (filename or "").strip().lower()
    if "json" in media or name.endswith(".json"):
        return "json"
    if media in _CSV_MEDIA_TYPES or name.endswith((".csv", ".txt")):
        return "csv"
    head = bytes(data[:4096])
    if head.startswith(codecs.BOM_UTF8):
        head = head[len(codecs.BOM_UTF8) :]
    head = head.lstrip()
    return "json" if head[:1] in (b"{", b"[") else "csv"


def parse_inflow(
    data: bytes, *, inflows: Sequence[str], fmt: str, min_steps: int = 1
) -> ParsedInflow:
    """Parse an inflow forecast (CSV long/wide or JSON); see the module docstring."""
    names = _check_names(inflows, "inflows")
    fmt = _check_fmt(fmt)
    need = _check_min_steps(min_steps)
    problems = _Problems()
    table: _Table | None = None
    try:
        if fmt == "csv":
            table = _csv_table(data, _INFLOW, names, need, problems)
        else:
            table = _inflow_json(data, names, need, problems)
    except _Full:
        table = None
    if table is None or problems:
        raise problems.error()
    std = table.std if table.std is not None else np.zeros_like(table.value[0])
    return ParsedInflow(table.t0, DT, names, table.value[0], std, table.layout)


def parse_rain(data: bytes, *, gauges: Sequence[str], fmt: str, min_steps: int = 1) -> ParsedRain:
    """Parse a rain forecast (CSV long/wide, JSON per gauge or JSON ensemble)."""
    names = _check_names(gauges, "gauges")
    fmt = _check_fmt(fmt)
    need = _check_min_steps(min_steps)
    problems = _Problems()
    table: _Table | None = None
    try:
        if fmt == "csv":
            table = _csv_table(data, _RAIN, names, need, problems)
        else:
            table = _rain_json(data, names, need, problems)
    except _Full:
        table = None
    if table is None or problems:
        raise problems.error()
    return ParsedRain(table.t0, DT, names, table.value, table.std, table.layout)


# --- arguments (programming errors, not upload errors) ------------------------------------------


def _check_names(names: Sequence[str], arg: str) -> tuple[str, ...]:
    if isinstance(names, str):
        raise TypeError(f"{arg} must be a sequence of names, not a string")
    out = tuple(names)
    if not out or not all(isinstance(n, str) and n.strip() for n in out):
        raise ValueError(f"{arg} must be non-empty names, got {out!r}")
    folded = [n.strip().casefold() for n in out]
    if len(set(folded)) != len(folded):
        raise ValueError(f"{arg} must be unique (case-insensitively), got {out!r}")
    return out


def _check_fmt(fmt: str) -> str:
    f = str(fmt).strip().lower()
    if f not in ("csv", "json"):
        raise ValueError(f"fmt must be 'csv' or 'json', got {fmt!r}")
    return f


def _check_min_steps(min_steps: int) -> int:
    if isinstance(min_steps, bool) or not isinstance(min_steps, int) or min_steps < 1:
        raise ValueError(f"min_steps must be an integer >= 1, got {min_steps!r}")
    return min_steps


# --- problem collection ------------------------------------------------------------------------


class _Full(Exception):
    """Raised when more than MAX_PROBLEMS problems were found: stop looking."""


class _Problems:
    def __init__(self) -> None:
        self.items: list[Problem] = []
        self.truncated = False

    def add(
        self,
        msg: str,
        *,
        row: int | None = None,
        column: str | None = None,
        field: str | None = None,
    ) -> None:
        if len(self.items) >= MAX_PROBLEMS:
            self.truncated = True
            raise _Full
        self.items.append(Problem(msg, row=row, column=column, field=field))

    def __bool__(self) -> bool:
        return bool(self.items)

    def error(self) -> UploadError:
        if not self.items:  # cannot happen: every early exit records a problem first
            self.items.append(Problem("the upload could not be parsed"))
        return UploadError(self.items, self.truncated)


# --- shared helpers ----------------------------------------------------------------------------


@dataclass(frozen=True)
class _Kind:
    """What a file describes: inflow points or rain gauges."""

    what: str  # "inflow point" | "gauge"
    plural: str
    key: str  # long layout: the column naming the point
    value: str  # "mean" | "intensity"
    value_suffix: str  # wide layout: "<point><value_suffix>" is the value column
    value_column: str  # wide layout: the value column named in messages ("{}_mean" | "{}")
    members: bool  # rain: ensembles allowed (long CSV, JSON)
    std_none: bool  # no std given: None (rain) instead of zeros (inflow)

    def long_header(self) -> str:
        optional = "[,std | ,member]" if self.members else "[,std]"
        return f"time,{self.key},{self.value}{optional}"

    def wide_header(self, names: tuple[str, ...]) -> str:
        cols = [self.value_column.format(n) for n in names[:2]]
        cols.insert(1, f"{names[0]}_std")
        return "time," + ",".join(cols) + ",..."


_INFLOW = _Kind(
    what="inflow point",
    plural="inflow points",
    key="inflow",
    value="mean",
    value_suffix="_mean",
    value_column="{}_mean",
    members=False,
    std_none=False,
)
_RAIN = _Kind(
    what="gauge",
    plural="gauges",
    key="gauge",
    value="intensity",
    value_suffix="_intensity",
    value_column="{}",
    members=True,
    std_none=True,
)


@dataclass
class _Table:
    t0: datetime
    value: np.ndarray  # (members, steps, n)
    std: np.ndarray | None  # (steps, n)
    layout: str


def _lookup(names: tuple[str, ...]) -> dict[str, int]:
    return {n.strip().casefold(): i for i, n in enumerate(names)}


def _fmt_time(t: datetime) -> str:
    return t.isoformat().replace("+00:00", "Z")


def _short(value: object, limit: int = 40) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _parse_time(text: str) -> datetime | None:
    """An ISO 8601 date-time as tz-aware UTC (naive means UTC), or None."""
    s = text.strip()
    if not _TIME_PREFIX.match(s):
        return None
    try:
        t = datetime.fromisoformat(s)
        return t.replace(tzinfo=UTC) if t.tzinfo is None else t.astimezone(UTC)
    except (ValueError, OverflowError):
        return None


def _time_problem(text: str) -> str:
    return (
        f"unparseable time {_short(text)}; use an ISO 8601 date-time such as "
        "2026-12-13T06:00:00Z or 2026-12-13 06:00"
    )


def _decode(data: bytes, problems: _Problems) -> str | None:
    raw = bytes(data)
    bom = len(codecs.BOM_UTF8) if raw.startswith(codecs.BOM_UTF8) else 0
    body = raw[bom:]
    try:
        text = body.decode("utf-8")
    except UnicodeDecodeError as e:
        line = body.count(b"\n", 0, e.start) + 1
        problems.add(
            f"the file is not UTF-8 text: byte 0x{body[e.start]:02x} at offset {e.start + bom} "
            "cannot be decoded; save the file as UTF-8",
            row=line,
        )
        return None
    if not text.strip():
        problems.add("the file is empty")
        return None
    return text


def _check_horizon(steps: int, need: int, problems: _Problems) -> None:
    if steps < need:
        problems.add(
            f"forecast horizon too short: {steps} time step{'' if steps == 1 else 's'} of "
            f"{DT:g} s given, at least {need} needed"
        )


def _missing_point(kind: _Kind, names: tuple[str, ...], name: str, how: str) -> str:
    return f"missing {kind.what} {name} ({how}); all of {', '.join(names)} are required"


def _unknown_point(kind: _Kind, names: tuple[str, ...], given: str, where: str = "") -> str:
    return f"unknown {kind.what} {_short(given)}{where}; known {kind.plural}: {', '.join(names)}"


# --- CSV ---------------------------------------------------------------------------------------


@dataclass
class _Csv:
    delimiter: str
    header_row: int
    columns: list[str]  # as written (trimmed)
    index: dict[str, int]  # usable column name (casefolded) -> its position
    records: list[tuple[int, list[str]]]  # (line, trimmed cells) of the data rows

    def rows(self, problems: _Problems) -> Iterator[tuple[int, list[str] | None]]:
        """The data rows; None (and a problem) for a row whose field count is not the header's."""
        n = len(self.columns)
        for row, cells in self.records:
            if len(cells) > n and not any(cells[n:]):
                cells = cells[:n]  # trailing delimiters
            if len(cells) != n:
                problems.add(
                    f"expected {n} fields as in the header, got {len(cells)} "
                    f"(fields are separated by {self.delimiter!r})",
                    row=row,
                )
                yield row, None
                continue
            yield row, cells


def _delimiter(text: str) -> str:
    first = next((line for line in text.splitlines() if line.strip()), "")
    counts = [first.count(d) for d in _DELIMITERS]
    best = max(range(len(_DELIMITERS)), key=lambda i: (counts[i], -i))
    return _DELIMITERS[best] if counts[best] else ","


def _read_csv(data: bytes, example: str, problems: _Problems) -> _Csv | None:
    """Decode, split into trimmed cells and check the header line."""
    text = _decode(data, problems)
    if text is None:
        return None
    delimiter = _delimiter(text)
    reader = csv.reader(io.StringIO(text, newline=""), delimiter=delimiter)
    header: tuple[int, list[str]] | None = None
    records: list[tuple[int, list[str]]] = []
    line = 0
    try:
        for fields in reader:
            start, line = line + 1, reader.line_num
            cells = [c.strip() for c in fields]
            if not any(cells):
                continue  # empty line
            if header is None:
                header = (start, cells)
            else:
                records.append((start, cells))
    except csv.Error as e:
        problems.add(f"unreadable CSV: {e}", row=reader.line_num)
        return None
    if header is None:
        problems.add("the file is empty")
        return None
    header_row, columns = header
    while columns and not columns[-1]:
        columns.pop()  # trailing delimiters
    if _parse_time(columns[0]) is not None or _NUMBER.fullmatch(columns[0]):
        problems.add(
            f"no header: line {header_row} holds data; the first line must name the columns, "
            f"e.g. {example}",
            row=header_row,
        )
        return None
    index: dict[str, int] = {}
    for i, name in enumerate(columns):
        key = name.casefold()
        if not key:
            problems.add(f"column {i + 1} of the header has no name", row=header_row)
        elif key in index:
            problems.add(
                f"duplicate column {name!r} (columns {index[key] + 1} and {i + 1})",
                row=header_row,
                column=name,
            )
        else:
            index[key] = i
    return _Csv(delimiter, header_row, columns, index, records)


def _number(cell: str, label: str, row: int, column: str, problems: _Problems) -> float | None:
    """A finite number >= 0 from a CSV cell, or None (and a problem)."""
    if not cell:
        problems.add(f"missing {label} value", row=row, column=column)
        return None
    if not _NUMBER.fullmatch(cell):
        if cell.lower().lstrip("+-") in _NOT_FINITE:
            problems.add(
                f"{label} is {cell!r}: NaN or infinite values are not allowed",
                row=row,
                column=column,
            )
        elif _DECIMAL_COMMA.fullmatch(cell):
            problems.add(
                f"unparseable number {cell!r}: use '.' as the decimal separator",
                row=row,
                column=column,
            )
        else:
            problems.add(f"unparseable number {_short(cell)}", row=row, column=column)
        return None
    x = float(cell)
    if not math.isfinite(x):
        problems.add(f"{label} {_short(cell)} is too large (infinite)", row=row, column=column)
        return None
    if x < 0:
        problems.add(f"negative {label} {cell}; it must be >= 0", row=row, column=column)
        return None
    return x + 0.0  # no -0.0


class _Axis:
    """The time column: reference time, 300 s grid, strictly increasing, no gaps."""

    def __init__(self, problems: _Problems, column: str, *, unique: bool) -> None:
        self.problems = problems
        self.column = column
        self.unique = unique  # wide layout: every row is a new time
        self.t0: datetime | None = None
        self.seen: dict[datetime, tuple[int, int]] = {}  # time -> (step, first line)
        self.last: tuple[datetime, int, int] | None = None  # latest new time, step, line
        self.bad = 0  # rows with an unreadable time since the latest new time
        self.dropped = 0  # rows not placed on the time axis

    @property
    def steps(self) -> int:
        return 0 if self.last is None else self.last[1] + 1

    def time(self, k: int) -> datetime:
        assert self.t0 is not None
        return self.t0 + k * _STEP

    def skip(self) -> None:
        """A row whose time could not be read at all (wrong number of fields)."""
        self.bad += 1
        self.dropped += 1

    def place(self, cell: str, row: int) -> int | None:
        """The step index of a row's time, or None (a problem was recorded)."""
        k = self._place(cell, row)
        if k is None:
            self.dropped += 1
        return k

    def _place(self, cell: str, row: int) -> int | None:
        add = self.problems.add
        t = _parse_time(cell) if cell else None
        if t is None:
            add(_time_problem(cell) if cell else "missing time", row=row, column=self.column)
            self.bad += 1
            return None
        if self.t0 is None or self.last is None:
            self.t0, self.last, self.bad = t, (t, 0, row), 0
            self.seen[t] = (0, row)
            return 0
        known = self.seen.get(t)
        if known is not None:
            if not self.unique:
                return known[0]
            add(
                f"duplicate row: time {_fmt_time(t)} is already on line {known[1]}",
                row=row,
                column=self.column,
            )
            return None
        last_t, last_k, last_row = self.last
        if t < last_t:
            add(
                f"time {_fmt_time(t)} is before {_fmt_time(last_t)} (line {last_row}); "
                "times must be strictly increasing",
                row=row,
                column=self.column,
            )
            return None
        offset = t - self.t0
        if offset % _STEP:
            add(
                f"time {_fmt_time(t)} is not on the {DT:g} s grid: it is "
                f"{offset.total_seconds():g} s after the first time {_fmt_time(self.t0)}",
                row=row,
                column=self.column,
            )
            return None
        k = offset // _STEP
        missing = k - last_k - 1
        if missing > self.bad:  # a row with a bad time may be the missing step
            gap = _fmt_time(last_t + _STEP)
            if missing > 1:
                gap += f" to {_fmt_time(t - _STEP)}"
            add(
                f"{missing} missing time step{'' if missing == 1 else 's'} ({gap}) between "
                f"{_fmt_time(last_t)} and {_fmt_time(t)}",
                row=row,
                column=self.column,
            )
        self.seen[t] = (k, row)
        self.last, self.bad = (t, k, row), 0
        return k


def _csv_table(
    data: bytes, kind: _Kind, names: tuple[str, ...], need: int, problems: _Problems
) -> _Table | None:
    example = f"{kind.long_header()} (long layout) or {kind.wide_header(names)} (wide layout)"
    table = _read_csv(data, example, problems)
    if table is None:
        return None
    if "time" not in table.index:
        problems.add(
            f"missing column 'time'; expected a header such as {example}",
            row=table.header_row,
            column="time",
        )
        return None
    if kind.key in table.index:
        return _long_table(table, kind, names, need, problems)
    return _wide_table(table, kind, names, need, problems)


def _long_table(
    table: _Csv, kind: _Kind, names: tuple[str, ...], need: int, problems: _Problems
) -> _Table | None:
    idx = table.index
    hrow = table.header_row
    allowed = ["time", kind.key, kind.value, "std"] + (["member"] if kind.members else [])
    for key, i in idx.items():
        if key not in allowed:
            problems.add(
                f"unexpected column {table.columns[i]!r}; the long layout has the columns "
                f"{', '.join(allowed)}",
                row=hrow,
                column=table.columns[i],
            )
    if kind.value not in idx:
        problems.add(
            f"missing column {kind.value!r}; the long layout is {kind.long_header()}",
            row=hrow,
            column=kind.value,
        )
        return None
    has_std, has_member = "std" in idx, "member" in idx and kind.members
    if has_std and has_member:
        problems.add(
            "columns 'std' and 'member' exclude each other: an ensemble carries its spread "
            "in its members",
            row=hrow,
            column=table.columns[idx["member"]],
        )
        return None

    lookup = _lookup(names)
    col = {key: table.columns[i] for key, i in idx.items()}
    axis = _Axis(problems, col["time"], unique=False)
    first: dict[tuple[int, int, int], int] = {}  # (member, step, point) -> line
    values: dict[tuple[int, int, int], float] = {}
    stds: dict[tuple[int, int, int], float] = {}
    seen: set[int] = set()  # points named by some row
    unplaced = 0
    ragged = False
    for row, cells in table.rows(problems):
        if cells is None:
            axis.skip()
            unplaced, ragged = unplaced + 1, True
            continue
        k = axis.place(cells[idx["time"]], row)
        given = cells[idx[kind.key]]
        p = lookup.get(given.casefold())
        if p is not None:
            seen.add(p)
        else:
            msg = _unknown_point(kind, names, given) if given else f"missing {kind.what}"
            problems.add(msg, row=row, column=col[kind.key])
        m: int | None = 0
        if has_member:
            m = _member(cells[idx["member"]], row, col["member"], problems)
        v = _number(cells[idx[kind.value]], kind.value, row, col[kind.value], problems)
        s = _number(cells[idx["std"]], "std", row, col["std"], problems) if has_std else 0.0
        if k is None or p is None or m is None:
            unplaced += 1
            continue
        key3 = (m, k, p)
        if key3 in first:
            what = f"time {_fmt_time(axis.time(k))} and {kind.what} {names[p]}"
            if has_member:
                what += f", member {m}"
            problems.add(f"duplicate row for {what} (first on line {first[key3]})", row=row)
            continue
        first[key3] = row
        if v is not None and s is not None:
            values[key3] = v
            stds[key3] = s

    if not table.records:
        problems.add("the file has a header but no data rows")
        return None
    for p, name in enumerate(names):
        if p not in seen and table.records and not ragged:
            problems.add(_missing_point(kind, names, name, "no rows for it"), column=col[kind.key])
    if not unplaced and axis.t0 is not None:  # every row placed: each cell must be filled
        members = sorted({m for (m, _, _) in first})
        steps = sorted(k for k, _ in axis.seen.values())
        for m in members:
            for k in steps:
                for p in sorted(seen):
                    if (m, k, p) not in first:
                        what = f"time {_fmt_time(axis.time(k))} and {kind.what} {names[p]}"
                        if has_member:
                            what += f", member {m}"
                        problems.add(f"no row for {what}", column=col[kind.key])
    if axis.t0 is not None and not axis.dropped:  # (a dropped row may be a step)
        _check_horizon(axis.steps, need, problems)
    if problems or axis.t0 is None:
        return None

    member_ids = sorted({m for (m, _, _) in first})
    pos = {m: j for j, m in enumerate(member_ids)}
    value = np.zeros((len(member_ids), axis.steps, len(names)))
    std = np.zeros((axis.steps, len(names)))
    for (m, k, p), v in values.items():
        value[pos[m], k, p] = v
        std[k, p] = stds[(m, k, p)]
    if len(values) != value.size:  # cannot happen after the checks above
        problems.add("incomplete data: some time, point or member has no value")
        return None
    out_std = None if kind.std_none and not has_std else std
    return _Table(axis.t0, value, out_std, "long")


def _member(cell: str, row: int, column: str, problems: _Problems) -> int | None:
    if not _MEMBER.fullmatch(cell):
        problems.add(
            f"member must be an integer >= 0, got {_short(cell)}" if cell else "missing member",
            row=row,
            column=column,
        )
        return None
    return int(cell)


def _wide_column(key: str, kind: _Kind, lookup: dict[str, int]) -> tuple[str, int] | None:
    """("value" | "std", point) for a wide-layout column name (casefolded), or None."""
    if key in lookup:
        return "value", lookup[key]
    for suffix, what in ((kind.value_suffix, "value"), ("_std", "std")):
        if key.endswith(suffix) and key[: -len(suffix)].strip() in lookup:
            return what, lookup[key[: -len(suffix)].strip()]
    return None


def _wide_table(
    table: _Csv, kind: _Kind, names: tuple[str, ...], need: int, problems: _Problems
) -> _Table | None:
    hrow = table.header_row
    lookup = _lookup(names)
    value_col: dict[int, int] = {}  # point -> column position
    std_col: dict[int, int] = {}
    for key, i in table.index.items():
        name = table.columns[i]
        if key == "time":
            continue
        parsed = _wide_column(key, kind, lookup)
        if parsed is None:
            if key == "member" and kind.members:
                msg = f"ensemble members need the long layout ({kind.long_header()})"
                msg = f"unexpected column {name!r} in the wide layout: {msg}"
            elif key in (kind.value, "std", "member"):
                msg = (
                    f"unexpected column {name!r} in the wide layout: a long-layout file needs "
                    f"a column {kind.key!r} ({kind.long_header()})"
                )
            else:
                stem = name
                for suffix in (kind.value_suffix, "_std"):
                    if key.endswith(suffix):
                        stem = name[: -len(suffix)].strip()
                        break
                msg = _unknown_point(kind, names, stem, f" in column {name!r}")
            problems.add(msg, row=hrow, column=name)
            continue
        what, p = parsed
        target = value_col if what == "value" else std_col
        if p in target:
            problems.add(
                f"column {name!r} repeats column {table.columns[target[p]]!r} (both give the "
                f"{kind.value if what == 'value' else 'std'} of {names[p]})",
                row=hrow,
                column=name,
            )
            continue
        target[p] = i
    for p, name in enumerate(names):
        if p not in value_col:
            expected = kind.value_column.format(name)
            problems.add(
                _missing_point(kind, names, name, f"no column {expected}"),
                row=hrow,
                column=expected,
            )

    axis = _Axis(problems, table.columns[table.index["time"]], unique=True)
    label = {"value": kind.value, "std": "std"}
    cols = [(i, "value", p) for p, i in value_col.items()]
    cols += [(i, "std", p) for p, i in std_col.items()]
    cols.sort()
    n = len(names)
    rows_v: dict[int, np.ndarray] = {}
    rows_s: dict[int, np.ndarray] = {}
    for row, cells in table.rows(problems):
        if cells is None:
            axis.skip()
            continue
        k = axis.place(cells[table.index["time"]], row)
        v = np.zeros(n)
        s = np.zeros(n)
        ok = True
        for i, what, p in cols:
            x = _number(cells[i], label[what], row, table.columns[i], problems)
            if x is None:
                ok = False
            elif what == "value":
                v[p] = x
            else:
                s[p] = x
        if k is not None and ok:
            rows_v[k], rows_s[k] = v, s
    if not table.records:
        problems.add("the file has a header but no data rows")
        return None
    if axis.t0 is not None and not axis.dropped:  # (a dropped row may be a step)
        _check_horizon(axis.steps, need, problems)
    if problems or axis.t0 is None:
        return None
    if len(rows_v) != axis.steps:  # cannot happen after the checks above
        problems.add("incomplete data: some time step has no values")
        return None
    value = np.stack([rows_v[k] for k in range(axis.steps)])[None]
    std = np.stack([rows_s[k] for k in range(axis.steps)])
    out_std = None if kind.std_none and not std_col else std
    return _Table(axis.t0, value, out_std, "wide")


# --- JSON --------------------------------------------------------------------------------------


class _Strict(BaseModel):
    model_config = ConfigDict(strict=True, extra="forbid")


class _InflowSeries(_Strict):
    mean: list[float]
    std: list[float] | None = None


class _InflowDoc(_Strict):
    reference_time: str
    dt: float | None = None
    inflows: dict[str, _InflowSeries]


class _GaugeSeries(_Strict):
    intensity: list[float]
    std: list[float] | None = None


class _RainDoc(_Strict):
    reference_time: str
    dt: float | None = None
    gauges: dict[str, _GaugeSeries] | None = None
    members: list[dict[str, list[float]]] | None = None


class _JsonObject(dict[str, Any]):
    """A JSON object that remembers the keys it saw more than once."""

    duplicates: tuple[str, ...] = ()


def _pairs(pairs: list[tuple[str, Any]]) -> _JsonObject:
    obj = _JsonObject()
    dups = []
    for key, value in pairs:
        if key in obj:
            dups.append(key)
        obj[key] = value
    if dups:
        obj.duplicates = tuple(dups)
    return obj


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def _loc_path(loc: Sequence[int | str]) -> str:
    path = ""
    for part in loc:
        path = f"{path}[{part}]" if isinstance(part, int) else _join(path, str(part))
    return path


def _json_type(value: object) -> str:
    names = {dict: "an object", list: "an array", str: "a string", bool: "a boolean"}
    for t, name in names.items():
        if isinstance(value, t):
            return name
    return "null" if value is None else "a number"


def _json_depth_exceeded(text: str) -> int | None:
    """The line where nesting first goes deeper than MAX_JSON_DEPTH, or None."""
    depth = 0
    for m in _JSON_TOKEN.finditer(text):
        token = m.group()
        if token in ("[", "{"):
            depth += 1
            if depth > MAX_JSON_DEPTH:
                return text.count("\n", 0, m.start()) + 1
        elif token in ("]", "}"):
            depth -= 1
    return None


def _find_duplicates(node: object, path: str, problems: _Problems) -> None:
    if isinstance(node, dict):
        for key in getattr(node, "duplicates", ()):
            problems.add(
                f"duplicate key {_short(key)}: a JSON object must not repeat a key",
                field=_join(path, key),
            )
        for key, value in node.items():
            if isinstance(value, dict | list):
                _find_duplicates(value, _join(path, key), problems)
    elif isinstance(node, list):
        for i, value in enumerate(node):
            if isinstance(value, dict | list):
                _find_duplicates(value, f"{path}[{i}]", problems)


def _load_json(data: bytes, problems: _Problems) -> dict[str, Any] | None:
    text = _decode(data, problems)
    if text is None:
        return None
    line = _json_depth_exceeded(text)
    if line is not None:
        problems.add(
            f"JSON nested too deeply (more than {MAX_JSON_DEPTH} levels, from line {line})",
            row=line,
        )
        return None
    try:
        obj = json.loads(text, object_pairs_hook=_pairs)
    except json.JSONDecodeError as e:
        problems.add(f"malformed JSON: {e.msg} (line {e.lineno}, column {e.colno})", row=e.lineno)
        return None
    except (ValueError, RecursionError) as e:  # e.g. an integer with too many digits
        problems.add(f"malformed JSON: {str(e).split(';')[0][:120]}")
        return None
    if not isinstance(obj, dict):
        problems.add(f"the JSON document must be an object {{...}}, not {_json_type(obj)}")
        return None
    _find_duplicates(obj, "", problems)
    return obj


_M = TypeVar("_M", bound=BaseModel)


def _validate(model: type[_M], obj: dict[str, Any], problems: _Problems) -> _M | None:
    try:
        return model.model_validate(obj)
    except ValidationError as e:
        for err in e.errors(include_url=False):
            kind, msg, given = err["type"], err["msg"], err.get("input")
            if kind == "missing":
                msg = "required field is missing"
            elif kind == "extra_forbidden":
                msg = "unexpected field"
            elif kind == "float_type" and isinstance(given, int) and not isinstance(given, bool):
                msg = "number too large"
            else:
                msg = f"{msg}, got {_json_type(given)} {_short(given)}"
            problems.add(msg, field=_loc_path(err["loc"]))
        return None


def _json_header(reference_time: str, dt: float | None, problems: _Problems) -> datetime | None:
    t0 = _parse_time(reference_time)
    if t0 is None:
        problems.add(_time_problem(reference_time), field="reference_time")
    if dt is not None and dt != DT:
        problems.add(f"dt must be {DT:g} s (the only accepted step), got {dt:g}", field="dt")
    return t0


def _match_keys(
    mapping: dict[str, _T],
    kind: _Kind,
    names: tuple[str, ...],
    prefix: str,
    problems: _Problems,
) -> dict[int, tuple[str, _T]]:
    """point -> (key as given, value) for the keys of a JSON object naming points."""
    lookup = _lookup(names)
    found: dict[int, tuple[str, _T]] = {}
    for key, value in mapping.items():
        p = lookup.get(key.strip().casefold())
        if p is None:
            problems.add(_unknown_point(kind, names, key), field=_join(prefix, key))
        elif p in found:
            problems.add(
                f"{kind.what} {names[p]} given twice (as {found[p][0]!r} and {key!r})",
                field=_join(prefix, key),
            )
        else:
            found[p] = (key, value)
    for p, name in enumerate(names):
        if p not in found:
            problems.add(_missing_point(kind, names, name, "not given"), field=_join(prefix, name))
    return found


def _common_length(lists: list[tuple[str, str, list[float]]], problems: _Problems) -> int:
    """The length all lists share (the most common one); the others are problems."""
    if not lists:
        return 0
    lengths = Counter(len(values) for _, _, values in lists)
    n = lengths.most_common(1)[0][0]
    ref = next(path for path, _, values in lists if len(values) == n)
    for path, _, values in lists:
        if len(values) != n:
            problems.add(
                f"{len(values)} values, but {ref} has {n}: all lists must have the same length",
                field=path,
            )
    return n


def _json_values(path: str, label: str, values: list[float], problems: _Problems) -> np.ndarray:
    arr = np.asarray(values, dtype=float).reshape(-1)
    finite = np.isfinite(arr)
    for i in np.flatnonzero(~finite | (np.where(finite, arr, 0.0) < 0)):
        x = float(arr[i])
        if math.isfinite(x):
            problems.add(f"negative {label} {x:g}; it must be >= 0", field=f"{path}[{i}]")
        else:
            problems.add(
                f"{label} is {x}: NaN or infinite values are not allowed", field=f"{path}[{i}]"
            )
    return arr + 0.0


def _inflow_json(
    data: bytes, names: tuple[str, ...], need: int, problems: _Problems
) -> _Table | None:
    obj = _load_json(data, problems)
    doc = None if obj is None else _validate(_InflowDoc, obj, problems)
    if doc is None:
        return None
    t0 = _json_header(doc.reference_time, doc.dt, problems)
    found = _match_keys(doc.inflows, _INFLOW, names, "inflows", problems)
    lists: list[tuple[str, str, list[float]]] = []
    for _, (key, series) in sorted(found.items()):
        lists.append((f"inflows.{key}.mean", "mean", series.mean))
        if series.std is not None:
            lists.append((f"inflows.{key}.std", "std", series.std))
    steps = _common_length(lists, problems)
    arrays = {path: _json_values(path, label, vals, problems) for path, label, vals in lists}
    _check_horizon(steps, need, problems)
    if problems or t0 is None:
        return None
    mean = np.zeros((steps, len(names)))
    std = np.zeros((steps, len(names)))
    for p, (key, series) in found.items():
        mean[:, p] = arrays[f"inflows.{key}.mean"]
        if series.std is not None:
            std[:, p] = arrays[f"inflows.{key}.std"]
    return _Table(t0, mean[None], std, "json")


def _rain_json(
    data: bytes, names: tuple[str, ...], need: int, problems: _Problems
) -> _Table | None:
    obj = _load_json(data, problems)
    doc = None if obj is None else _validate(_RainDoc, obj, problems)
    if doc is None:
        return None
    t0 = _json_header(doc.reference_time, doc.dt, problems)
    if doc.gauges is not None and doc.members is not None:
        problems.add(
            "'gauges' and 'members' exclude each other: give per-gauge intensity (with an "
            "optional std) or an ensemble of members, not both",
            field="members",
        )
        return None
    lists: list[tuple[str, str, list[float]]] = []
    if doc.members is not None:
        if not doc.members:
            problems.add("an ensemble needs at least one member", field="members")
            return None
        found_m = [
            _match_keys(member, _RAIN, names, f"members[{j}]", problems)
            for j, member in enumerate(doc.members)
        ]
        for j, found in enumerate(found_m):
            for _, (key, values) in sorted(found.items()):
                lists.append((f"members[{j}].{key}", "intensity", values))
    elif doc.gauges is not None:
        found_g = _match_keys(doc.gauges, _RAIN, names, "gauges", problems)
        for _, (key, series) in sorted(found_g.items()):
            lists.append((f"gauges.{key}.intensity", "intensity", series.intensity))
            if series.std is not None:
                lists.append((f"gauges.{key}.std", "std", series.std))
    else:
        problems.add(
            "required field is missing: give 'gauges' (or 'members' for an ensemble)",
            field="gauges",
        )
        return None
    steps = _common_length(lists, problems)
    arrays = {path: _json_values(path, label, vals, problems) for path, label, vals in lists}
    _check_horizon(steps, need, problems)
    if problems or t0 is None:
        return None
    g = len(names)
    if doc.members is not None:
        value = np.zeros((len(doc.members), steps, g))
        for j, found in enumerate(found_m):
            for p, (key, _) in found.items():
                value[j, :, p] = arrays[f"members[{j}].{key}"]
        return _Table(t0, value, None, "json")
    value = np.zeros((1, steps, g))
    std = np.zeros((steps, g))
    for p, (key, series) in found_g.items():
        value[0, :, p] = arrays[f"gauges.{key}.intensity"]
        if series.std is not None:
            std[:, p] = arrays[f"gauges.{key}.std"]
    has_std = any(series.std is not None for _, series in found_g.values())
    return _Table(t0, value, std if has_std else None, "json")
