"""Observation batches: measured tank depths and volumes, link flows and rain intensities sent
as JSON or CSV, parsed, converted to SI and checked against the network's sensors.

Pure parsing and validation (no web framework, no database), like the forecast uploads:
:func:`parse_observations` returns every row of a valid batch, or raises
:class:`~solver.formats.problems.UploadError` with every problem (up to ``MAX_PROBLEMS``), each
naming its row (the CSV line, or the 1-based position in the JSON ``observations`` array) and
its column or field. The format is specified in ``FORMATS.md`` ("Observations").
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from datetime import datetime
from typing import Any

from solver.formats.csvfile import Csv, number, read_csv
from solver.formats.json_docs import _json_type, _load_json
from solver.formats.problems import Full, Problems, UploadError, short
from solver.formats.timeaxis import fmt_time, parse_time, time_problem
from solver.swmm import OBSERVATION_UNITS, accepted

#: a depth (volume) may exceed the tank's full depth (maximum volume) by this fraction of it: a
#: level sensor reads a little above the crest while the tank overflows
TOLERANCE = 0.05
#: the units each quantity accepts (their names and factors: the one table of solver.swmm.units)
_ACCEPTED = OBSERVATION_UNITS
#: per quantity: its SI unit (the unit stored, and the default when none is sent) and the units
#: accepted, with their factor to the SI unit (matched case-insensitively)
UNITS: dict[str, tuple[str, dict[str, float]]] = {
    q: (names[0], {u: accepted(dim)[u] for u in names}) for q, (dim, names) in _ACCEPTED.items()
}
CSV_COLUMNS = ("time", "sensor", "quantity", "value", "unit")
_REQUIRED = ("time", "sensor", "quantity", "value")
_EXAMPLE = "time,sensor,quantity,value,unit"
_JSON_KEYS = frozenset({"source", "observations"})
_ROW_KEYS = frozenset(CSV_COLUMNS)
MAX_SOURCE = 255


@dataclass(frozen=True)
class TankLimits:
    full_depth: float  # m
    max_volume: float  # m3


@dataclass(frozen=True)
class Sensors:
    """What a batch may name, per quantity: tanks (depth, volume), links (flow), gauges (rain)."""

    tanks: Mapping[str, TankLimits]
    links: tuple[str, ...] = ()
    gauges: tuple[str, ...] = ()

    def names(self, quantity: str) -> tuple[str, ...]:
        if quantity in ("depth", "volume"):
            return tuple(self.tanks)
        return self.links if quantity == "flow" else self.gauges


@dataclass(frozen=True)
class TimeBounds:
    """The measuring times a batch may hold: not before ``earliest``, not after ``latest`` (None:
    no bound); ``too_early`` and ``too_late`` say the rule in a problem's message ("is <rule>")."""

    earliest: datetime | None = None
    latest: datetime | None = None
    too_early: str = "too early"
    too_late: str = "too late"


NO_BOUNDS = TimeBounds()


@dataclass(frozen=True)
class ObservationRow:
    """One valid observation: ``value`` in the SI unit of its quantity (``unit``), beside the
    value and unit it was sent in (``sent_value``, ``sent_unit``; no unit sent: the SI unit)."""

    time: datetime  # tz-aware UTC
    sensor: str  # the network's spelling
    quantity: str
    value: float  # SI
    sent_value: float
    sent_unit: str  # the accepted spelling (UNITS), e.g. "cm", "l"
    row: int  # CSV line, or 1-based position in the JSON array

    @property
    def unit(self) -> str:
        """The SI unit of ``value``."""
        return UNITS[self.quantity][0]


@dataclass(frozen=True)
class ParsedBatch:
    rows: tuple[ObservationRow, ...]  # one per (sensor, quantity, time): repeats dropped
    source: str | None  # the JSON document's "source", if any
    layout: str  # "csv" | "json"


def parse_observations(
    data: bytes, *, sensors: Sensors, fmt: str, bounds: TimeBounds = NO_BOUNDS
) -> ParsedBatch:
    """The observations of a JSON or CSV batch; raises UploadError with every problem (a time
    outside ``bounds`` is one, on its row's ``time``)."""
    if fmt not in ("csv", "json"):
        raise ValueError(f"fmt must be 'csv' or 'json', got {fmt!r}")
    problems = Problems()
    checker = _Checker(sensors, problems, bounds)
    source: str | None = None
    try:
        if fmt == "csv":
            _read_csv(data, checker, problems)
        else:
            source = _read_json(data, checker, problems)
        if not problems and not checker.rows:
            problems.add("the batch holds no observations")
    except Full:
        pass
    if problems:
        raise problems.error()
    return ParsedBatch(tuple(checker.rows), source, fmt)


# --- one row, whatever the format ----------------------------------------------------------------


@dataclass
class _Checker:
    sensors: Sensors
    problems: Problems
    bounds: TimeBounds = NO_BOUNDS
    rows: list[ObservationRow] = field(default_factory=list)
    first: dict[tuple[str, str, datetime], ObservationRow] = field(default_factory=dict)
    lookup: dict[str, dict[str, str]] = field(init=False)  # quantity -> casefolded -> name

    def __post_init__(self) -> None:
        self.lookup = {q: {n.strip().casefold(): n for n in self.sensors.names(q)} for q in UNITS}

    def where(self, csv: bool, row: int, name: str) -> dict[str, Any]:
        return {"row": row, "column": name} if csv else {"row": row, "field": name}

    def check(
        self,
        row: int,
        csv: bool,
        cells: Mapping[str, str],
        value: float | None,
        reported: frozenset[str] = frozenset(),
    ) -> None:
        """Check one row's cells (``value`` already read as a number >= 0, or None); the fields
        in ``reported`` had a problem already (a JSON value of the wrong type)."""

        def at(name: str) -> dict[str, Any]:
            return self.where(csv, row, name)

        t = None if "time" in reported else self._time(cells.get("time", ""), at("time"))
        quantity = (
            None
            if "quantity" in reported
            else self._quantity(cells.get("quantity", ""), at("quantity"))
        )
        sensor = None
        if "sensor" not in reported:
            sensor = self._sensor(cells.get("sensor", ""), quantity, at("sensor"))
        factor, unit = None, ""
        if quantity is not None and "unit" not in reported:
            factor, unit = self._unit(quantity, cells.get("unit", ""), at("unit"))
        if t is None or quantity is None or sensor is None or factor is None or value is None:
            return
        si = value * factor + 0.0
        if self._physical(sensor, quantity, si, at("value")):
            obs = ObservationRow(t, sensor, quantity, si, value, unit, row)
            self._add(obs, at("value"))

    def _quantity(self, given: str, at: dict[str, Any]) -> str | None:
        quantity = given.strip().casefold()
        if not quantity:
            self.problems.add("missing quantity", **at)
            return None
        if quantity not in UNITS:
            msg = f"unknown quantity {short(given)}; known: {', '.join(UNITS)}"
            self.problems.add(msg, **at)
            return None
        return quantity

    def _time(self, text: str, at: dict[str, Any]) -> datetime | None:
        text = text.strip()
        t = parse_time(text) if text else None
        if t is None:
            self.problems.add(time_problem(text) if text else "missing time", **at)
            return None
        b = self.bounds
        if b.earliest is not None and t < b.earliest:
            self.problems.add(f"time {fmt_time(t)} is {b.too_early}", **at)
            return None
        if b.latest is not None and t > b.latest:
            self.problems.add(f"time {fmt_time(t)} is {b.too_late}", **at)
            return None
        return t

    def _sensor(self, given: str, quantity: str | None, at: dict[str, Any]) -> str | None:
        given = given.strip()
        if not given:
            self.problems.add("missing sensor", **at)
            return None
        if quantity is None:
            return None  # the quantity's problem says it
        name = self.lookup[quantity].get(given.casefold())
        if name is None:
            known = self.sensors.names(quantity)
            what = {"depth": "tank", "volume": "tank", "flow": "link", "rain": "rain gauge"}
            listed = ", ".join(known) if known else "none"
            self.problems.add(
                f"unknown {what[quantity]} {short(given)} for quantity {quantity!r}; "
                f"known: {listed}",
                **at,
            )
        return name

    def _unit(self, quantity: str, given: str, at: dict[str, Any]) -> tuple[float | None, str]:
        si, accepted = UNITS[quantity]
        given = given.strip()
        if not given:
            return 1.0, si
        for unit, factor in accepted.items():
            if unit.casefold() == given.casefold():
                return factor, unit
        self.problems.add(
            f"unknown unit {short(given)} for {quantity}; use one of {', '.join(accepted)}",
            **at,
        )
        return None, ""

    def _physical(self, sensor: str, quantity: str, si: float, at: dict[str, Any]) -> bool:
        tank = self.sensors.tanks.get(sensor) if quantity in ("depth", "volume") else None
        if tank is None:
            return True
        full, what = (
            (tank.full_depth, "full depth")
            if quantity == "depth"
            else (tank.max_volume, "maximum volume")
        )
        si_unit = UNITS[quantity][0]
        if si > full * (1.0 + TOLERANCE):
            self.problems.add(
                f"{quantity} {si:g} {si_unit} is above tank {sensor}'s {what} {full:g} {si_unit} "
                f"by more than the tolerance of {TOLERANCE:.0%}",
                **at,
            )
            return False
        return True

    def _add(self, obs: ObservationRow, at: dict[str, Any]) -> None:
        key = (obs.sensor, obs.quantity, obs.time)
        seen = self.first.get(key)
        if seen is None:
            self.first[key] = obs
            self.rows.append(obs)
        elif seen.value != obs.value:
            self.problems.add(
                f"{obs.quantity} of {obs.sensor} at {fmt_time(obs.time)} is given twice with "
                f"different values ({seen.value:g} on row {seen.row}, {obs.value:g} here)",
                **at,
            )


# --- CSV -----------------------------------------------------------------------------------------


def _read_csv(data: bytes, checker: _Checker, problems: Problems) -> None:
    table = read_csv(data, _EXAMPLE, problems)
    if table is None:
        return
    if not _csv_header(table, problems):
        return
    if not table.records:
        problems.add("the file has a header but no data rows")
        return
    idx = table.index
    for row, cells in table.rows(problems):
        if cells is None:
            continue
        named = {key: cells[i] for key, i in idx.items()}
        column = table.columns[idx["value"]]
        value = number(named["value"], "value", row, column, problems)
        checker.check(row, True, named, value)


def _csv_header(table: Csv, problems: Problems) -> bool:
    ok = True
    for key, i in table.index.items():
        if key not in CSV_COLUMNS:
            problems.add(
                f"unexpected column {table.columns[i]!r}; the columns are {_EXAMPLE} "
                "(unit optional)",
                row=table.header_row,
                column=table.columns[i],
            )
    for key in _REQUIRED:
        if key not in table.index:
            problems.add(
                f"missing column {key!r}; the header is {_EXAMPLE} (unit optional)",
                row=table.header_row,
                column=key,
            )
            ok = False
    return ok


# --- JSON ----------------------------------------------------------------------------------------


def _read_json(data: bytes, checker: _Checker, problems: Problems) -> str | None:
    doc = _load_json(data, problems)
    if doc is None:
        return None
    for key in doc:
        if key not in _JSON_KEYS:
            problems.add(
                "unexpected field; the document has 'source' and 'observations'", field=key
            )
    source = _json_source(doc.get("source"), problems)
    items = doc.get("observations")
    if items is None:
        problems.add("required field is missing", field="observations")
        return source
    if not isinstance(items, list):
        problems.add(f"must be an array, got {_json_type(items)}", field="observations")
        return source
    for i, item in enumerate(items):
        _json_row(i + 1, item, checker, problems)
    return source


def _json_source(given: object, problems: Problems) -> str | None:
    if given is None:
        return None
    if not isinstance(given, str) or not given.strip() or len(given) > MAX_SOURCE:
        problems.add(
            f"must be a non-empty string of at most {MAX_SOURCE} characters, got "
            f"{_json_type(given)} {short(given)}",
            field="source",
        )
        return None
    return given.strip()


def _json_row(row: int, item: object, checker: _Checker, problems: Problems) -> None:
    if not isinstance(item, dict):
        problems.add(
            f"an observation must be an object, got {_json_type(item)}",
            row=row,
            field="observations",
        )
        return
    cells: dict[str, str] = {}
    reported: set[str] = set()
    for key, given in item.items():
        if key not in _ROW_KEYS:
            problems.add(
                f"unexpected field; an observation has {', '.join(CSV_COLUMNS)}", row=row, field=key
            )
        elif key == "value":
            continue
        elif isinstance(given, str):
            cells[key] = given
        elif given is not None:
            problems.add(
                f"must be a string, got {_json_type(given)} {short(given)}", row=row, field=key
            )
            reported.add(key)
    value = _json_value(item.get("value"), row, problems)
    checker.check(row, False, cells, value, frozenset(reported))


def _json_value(given: object, row: int, problems: Problems) -> float | None:
    if given is None:
        problems.add("missing value", row=row, field="value")
        return None
    if isinstance(given, bool) or not isinstance(given, int | float):
        problems.add(
            f"value must be a number, got {_json_type(given)} {short(given)}",
            row=row,
            field="value",
        )
        return None
    try:
        x = float(given)
    except OverflowError:  # an integer of hundreds of digits
        x = math.inf
    if not math.isfinite(x):
        problems.add(
            "value must be finite: NaN or infinite values are not allowed", row=row, field="value"
        )
        return None
    if x < 0:
        problems.add(f"negative value {x:g}; it must be >= 0", row=row, field="value")
        return None
    return x + 0.0


def sensors_of(
    tanks: Iterable[tuple[str, float, float]], links: Iterable[str], gauges: Iterable[str]
) -> Sensors:
    """A :class:`Sensors` from (tank, full depth m, max volume m3) triples, links and gauges."""
    limits = {name: TankLimits(depth, volume) for name, depth, volume in tanks}
    return Sensors(limits, tuple(dict.fromkeys(links)), tuple(gauges))


__all__ = [
    "TOLERANCE",
    "UNITS",
    "NO_BOUNDS",
    "ObservationRow",
    "ParsedBatch",
    "Sensors",
    "TankLimits",
    "TimeBounds",
    "UploadError",
    "parse_observations",
    "sensors_of",
]
