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
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import datetime
from typing import Any

import numpy as np

from solver.formats.common import INFLOW, RAIN, Kind, Table
from solver.formats.csv_long import long_table
from solver.formats.csv_wide import wide_table
from solver.formats.csvfile import read_csv
from solver.formats.isolated import DEFAULT_ISOLATION, Isolation, read_netcdf_isolated
from solver.formats.json_docs import MAX_JSON_DEPTH, read_inflow_json, read_rain_json
from solver.formats.limits import DEFAULT_LIMITS, Limits, check_table
from solver.formats.mapping import NO_MAP, NameMap
from solver.formats.netcdf import NcForecast, is_netcdf, read_netcdf
from solver.formats.netcdf_write import grid_file, station_file, to_bytes
from solver.formats.observations import (
    MAX_SOURCE,
    NO_BOUNDS,
    TOLERANCE,
    Sensors,
    TimeBounds,
    parse_observations,
    sensors_of,
)
from solver.formats.pixml import looks_like_pixml, read_series
from solver.formats.pixml_forecast import forecast_table
from solver.formats.pixml_obs import parse_pixml_observations
from solver.formats.pixml_write import OutSeries, inflow_pixml, rain_pixml, series_xml
from solver.formats.problems import MAX_PROBLEMS, Full, Problem, Problems, UploadError
from solver.formats.resampling import MEAN, StepError, check_step, resample
from solver.formats.timeaxis import DEFAULT_DT, check_horizon, parse_time
from solver.formats.writers import inflow_csv, inflow_json

__all__ = [
    "DEFAULT_DT",
    "DEFAULT_ISOLATION",
    "DEFAULT_LIMITS",
    "MAX_JSON_DEPTH",
    "MAX_PROBLEMS",
    "MAX_SOURCE",
    "NO_BOUNDS",
    "TOLERANCE",
    "Isolation",
    "Limits",
    "NameMap",
    "NcForecast",
    "OutSeries",
    "ParsedInflow",
    "ParsedRain",
    "Problem",
    "Problems",
    "Sensors",
    "StepError",
    "TimeBounds",
    "UploadError",
    "detect_format",
    "grid_file",
    "inflow_csv",
    "inflow_json",
    "inflow_pixml",
    "parse_inflow",
    "parse_observations",
    "parse_pixml_observations",
    "parse_rain",
    "rain_pixml",
    "read_netcdf",
    "read_netcdf_isolated",
    "read_series",
    "resample",
    "sensors_of",
    "series_xml",
    "station_file",
    "to_bytes",
]


_CSV_MEDIA_TYPES = frozenset({"text/csv", "text/plain", "application/vnd.ms-excel"})


@dataclass(frozen=True, eq=False)  # eq=False: arrays have no single truth value
class ParsedInflow:
    reference_time: datetime  # tz-aware UTC; time of row 0
    dt: float  # the step, s (the network's)
    names: tuple[str, ...]  # inflow point names in the order given by the `inflows` argument
    mean: np.ndarray  # (steps, n) m3/s, float
    std: np.ndarray  # (steps, n) m3/s, float (zeros if the file gives none)
    layout: str  # "long" | "wide" | "json" | "pi-xml"
    meta: dict[str, Any] = field(default_factory=dict)  # format, resampling, issue time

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
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def steps(self) -> int:
        return int(self.intensity.shape[1])


def detect_format(data: bytes, media_type: str | None, filename: str | None) -> str:
    """``"netcdf"``, ``"pi-xml"``, ``"json"`` or ``"csv"``: from the media type, else the file
    name, else the content."""
    if is_netcdf(data, media_type, filename):  # "netcdf": read by solver.formats.netcdf
        return "netcdf"
    media = (media_type or "").split(";", 1)[0].strip().lower()
    name = (filename or "").strip().lower()
    if "xml" in media or name.endswith(".xml") or looks_like_pixml(data):
        return "pi-xml"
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
    mapping: NameMap = NO_MAP,
    limits: Limits = DEFAULT_LIMITS,
) -> ParsedInflow:
    """Parse an inflow forecast (CSV long/wide, JSON or PI-XML) onto the step ``dt`` (the
    network's; other steps are resampled); see FORMATS.md. ``limits``: the most it may declare
    (members, steps, points, PI-XML series, decoded bytes), checked before its arrays are made."""
    names, step, table, meta = _parse(INFLOW, data, inflows, fmt, min_steps, dt, mapping, limits)
    std = table.std if table.std is not None else np.zeros_like(table.value[0])
    return ParsedInflow(table.t0, step, names, table.value[0], std, table.layout, meta)


def parse_rain(
    data: bytes,
    *,
    gauges: Sequence[str],
    fmt: str,
    min_steps: int = 1,
    dt: float = DEFAULT_DT,
    mapping: NameMap = NO_MAP,
    limits: Limits = DEFAULT_LIMITS,
) -> ParsedRain:
    """Parse a rain forecast (CSV long/wide, JSON per gauge or ensemble, PI-XML) onto the step
    ``dt`` (the network's; other steps are resampled); see FORMATS.md and :func:`parse_inflow`."""
    names, step, table, meta = _parse(RAIN, data, gauges, fmt, min_steps, dt, mapping, limits)
    return ParsedRain(table.t0, step, names, table.value, table.std, table.layout, meta)


def _parse(
    kind: Kind,
    data: bytes,
    points: Sequence[str],
    fmt: str,
    min_steps: int,
    dt: float,
    mapping: NameMap,
    limits: Limits = DEFAULT_LIMITS,
) -> tuple[tuple[str, ...], float, Table, dict[str, Any]]:
    """The checked names and step, the table of an upload (on ``dt``) and its meta; raises
    UploadError."""
    names = _check_names(points, kind.arg)
    fmt = _check_fmt(fmt)
    need = _check_min_steps(min_steps)
    step = _check_dt(dt)
    problems = Problems()
    table: Table | None = None
    meta: dict[str, Any] = {}
    try:
        if fmt == "pi-xml":
            got = forecast_table(data, kind, names, need, step, mapping, problems, limits)
            if got is not None:
                table, meta = got
        else:
            table, meta = _csv_json_table(kind, data, names, fmt, need, step, problems, limits)
    except Full:
        table = None
    if table is None or problems:
        raise problems.error()
    return names, step, table, meta


def _csv_json_table(
    kind: Kind,
    data: bytes,
    names: tuple[str, ...],
    fmt: str,
    need: int,
    dt: float,
    problems: Problems,
    limits: Limits = DEFAULT_LIMITS,
) -> tuple[Table | None, dict[str, Any]]:
    """A CSV or JSON table read on its own step, then resampled (as period means) onto ``dt``;
    its members, steps (its own and on ``dt``) and points within ``limits`` first."""
    src = _sent_step(data, fmt) or dt
    try:
        ratio = check_step(src, dt)
    except StepError as exc:
        if fmt == "csv":
            problems.add(str(exc), column="time")
            return None, {}
        src, ratio = dt, 1  # the JSON reader names dt, and goes on collecting problems
    need_src = need * ratio if src < dt else -(-need // ratio)
    if fmt == "csv":
        table = _csv_table(data, kind, names, need_src, src, problems)
    elif kind is INFLOW:
        table = read_inflow_json(data, names, need_src, src, problems)
    else:
        table = read_rain_json(data, names, need_src, src, problems)
    if table is None:
        return table, {}
    members, src_steps, points = (int(n) for n in table.value.shape)
    steps = src_steps * ratio if src > dt else src_steps // ratio
    if not check_table(
        problems, limits, members=members, src_steps=src_steps, steps=steps, points=points
    ):
        return None, {}
    if src == dt:
        return table, {}
    value, method = resample(table.value, src, dt, MEAN)
    std = None if table.std is None else resample(table.std, src, dt, MEAN)[0]
    check_horizon(value.shape[1], need, dt, problems)
    meta = {"resampling": {"from_s": src, "to_s": dt, "type": "mean", "methods": [method]}}
    return Table(table.t0, value, std, table.layout), meta


def _sent_step(data: bytes, fmt: str) -> float | None:
    """The step a CSV (its most common time difference) or JSON (``dt``) file is on, if any."""
    if fmt == "json":
        try:
            doc = json.loads(bytes(data).lstrip(codecs.BOM_UTF8))
        except (ValueError, RecursionError):
            return None
        given = doc.get("dt") if isinstance(doc, dict) else None
        if not isinstance(given, int | float) or isinstance(given, bool):
            return None
        return float(given) if math.isfinite(given) and given > 0 else None
    scratch = Problems()
    try:
        table = read_csv(data, "", scratch)
    except Full:
        return None
    if table is None or "time" not in table.index:
        return None
    col = table.index["time"]
    times = sorted({t for _, c in table.records if len(c) > col and (t := parse_time(c[col]))})
    diffs = [(b - a).total_seconds() for a, b in zip(times, times[1:], strict=False)]
    if not diffs:
        return None
    return max(sorted(set(diffs)), key=diffs.count)  # the most common; ties: the smallest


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
    if f not in ("csv", "json", "pi-xml"):
        raise ValueError(f"fmt must be 'csv', 'json' or 'pi-xml', got {fmt!r}")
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
