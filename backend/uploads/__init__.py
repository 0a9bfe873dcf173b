"""Forecast uploads: parse and validate inflow and rain forecasts sent as CSV or JSON.

Pure parsing and validation (no web framework, no database). :func:`parse_inflow` and
:func:`parse_rain` turn the bytes of an upload into numpy arrays, or raise :class:`UploadError`,
whose ``problems`` say exactly what is wrong and where. Nothing is ever returned half-parsed.
:func:`detect_format` picks ``"csv"`` or ``"json"`` from the media type, the file name or the
content. :mod:`.writers` writes the files the readers accept.

The formats are specified in ``FORMATS.md`` next to this file. The modules: :mod:`.problems`
(what is wrong, and the collector), :mod:`.timeaxis` (times, the step grid), :mod:`.csvfile`
(CSV header and cells), :mod:`.csv_long` and :mod:`.csv_wide` (the two CSV layouts),
:mod:`.json_docs` (the JSON documents), :mod:`.common` (what they share).
"""

from __future__ import annotations

import codecs
import math
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime

import numpy as np

from backend.uploads.common import INFLOW, RAIN, Kind, Table
from backend.uploads.csv_long import long_table
from backend.uploads.csv_wide import wide_table
from backend.uploads.csvfile import read_csv
from backend.uploads.json_docs import MAX_JSON_DEPTH, read_inflow_json, read_rain_json
from backend.uploads.netcdf import is_netcdf
from backend.uploads.problems import MAX_PROBLEMS, Full, Problem, Problems, UploadError
from backend.uploads.timeaxis import DEFAULT_DT

__all__ = [
    "DEFAULT_DT",
    "MAX_JSON_DEPTH",
    "MAX_PROBLEMS",
    "ParsedInflow",
    "ParsedRain",
    "Problem",
    "UploadError",
    "detect_format",
    "parse_inflow",
    "parse_rain",
]


_CSV_MEDIA_TYPES = frozenset({"text/csv", "text/plain", "application/vnd.ms-excel"})


@dataclass(frozen=True, eq=False)  # eq=False: arrays have no single truth value
class ParsedInflow:
    reference_time: datetime  # tz-aware UTC; time of row 0
    dt: float  # the step, s (the network's)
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
    if is_netcdf(data, media_type, filename):  # "netcdf": read by backend.uploads.netcdf
        return "netcdf"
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
    data: bytes,
    *,
    inflows: Sequence[str],
    fmt: str,
    min_steps: int = 1,
    dt: float = DEFAULT_DT,
) -> ParsedInflow:
    """Parse an inflow forecast (CSV long/wide or JSON) on the step ``dt`` (the network's);
    see FORMATS.md."""
    names, step, table = _parse(INFLOW, data, inflows, fmt, min_steps, dt)
    std = table.std if table.std is not None else np.zeros_like(table.value[0])
    return ParsedInflow(table.t0, step, names, table.value[0], std, table.layout)


def parse_rain(
    data: bytes,
    *,
    gauges: Sequence[str],
    fmt: str,
    min_steps: int = 1,
    dt: float = DEFAULT_DT,
) -> ParsedRain:
    """Parse a rain forecast (CSV long/wide, JSON per gauge or JSON ensemble) on the step
    ``dt`` (the network's); see FORMATS.md."""
    names, step, table = _parse(RAIN, data, gauges, fmt, min_steps, dt)
    return ParsedRain(table.t0, step, names, table.value, table.std, table.layout)


def _parse(
    kind: Kind, data: bytes, points: Sequence[str], fmt: str, min_steps: int, dt: float
) -> tuple[tuple[str, ...], float, Table]:
    """The checked names and step, and the table of an upload; raises UploadError."""
    names = _check_names(points, kind.arg)
    fmt = _check_fmt(fmt)
    need = _check_min_steps(min_steps)
    step = _check_dt(dt)
    problems = Problems()
    table: Table | None = None
    try:
        if fmt == "csv":
            table = _csv_table(data, kind, names, need, step, problems)
        elif kind is INFLOW:
            table = read_inflow_json(data, names, need, step, problems)
        else:
            table = read_rain_json(data, names, need, step, problems)
    except Full:
        table = None
    if table is None or problems:
        raise problems.error()
    return names, step, table


def _csv_table(
    data: bytes, kind: Kind, names: tuple[str, ...], need: int, dt: float, problems: Problems
) -> Table | None:
    """Read the header, then the layout it names (a column ``inflow``/``gauge``: long)."""
    example = f"{kind.long_header()} (long layout) or {kind.wide_header(names)} (wide layout)"
    table = read_csv(data, example, problems)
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
        return long_table(table, kind, names, need, dt, problems)
    return wide_table(table, kind, names, need, dt, problems)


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


def _check_dt(dt: float) -> float:
    ok = isinstance(dt, int | float) and not isinstance(dt, bool)
    if not ok or not math.isfinite(dt) or dt <= 0:
        raise ValueError(f"dt must be a number of seconds > 0, got {dt!r}")
    return float(dt)
