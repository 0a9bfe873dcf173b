"""Delft-FEWS PI-XML time series (``pi_timeseries.xsd``): the series of a file, read with
defusedxml (no entities, no external references).

:func:`read_series` gives every ``<series>`` as a :class:`PiSeries`: its header (type, location,
parameter, ensemble member, time step, start/end/forecast dates, missing value, units) and its
events as UTC times and values (NaN where missing: the header's ``missVal`` or ``NaN``). Times
are read in the file's ``<timeZone>`` (hours east of GMT, default 0). Problems name the series
(``series[j]``, 0-based), its location and parameter, and the event index (``event[k]``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta
from xml.etree.ElementTree import Element, ParseError

import defusedxml.ElementTree as DET  # type: ignore[import-untyped]
from defusedxml import DefusedXmlException

from solver.formats.problems import Problems, short

PI_NS = "http://www.wldelft.nl/fews/PI"
_UNIT_S = {"second": 1.0, "minute": 60.0, "hour": 3600.0, "day": 86400.0, "week": 604800.0}


@dataclass
class PiSeries:
    index: int  # position in the file
    type: str  # "instantaneous" | "accumulative" | "mean" (casefolded)
    location: str
    parameter: str
    member: int | None  # ensembleMemberIndex
    step_s: float | None  # None: nonequidistant
    start: datetime | None
    end: datetime | None
    forecast: datetime | None  # forecastDate: the issue time
    miss: float | None
    units: str
    times: list[datetime] = field(default_factory=list)
    values: list[float] = field(default_factory=list)  # NaN: missing
    flags: list[str] = field(default_factory=list)

    def where(self) -> str:
        return f"location {self.location!r}, parameter {self.parameter!r}"

    @property
    def path(self) -> str:
        return f"series[{self.index}]"


def _local(tag: str) -> str:
    return tag.rsplit("}", 1)[-1]


def _child(el: Element, name: str) -> Element | None:
    for c in el:
        if _local(c.tag) == name:
            return c
    return None


def _text(el: Element, name: str) -> str:
    c = _child(el, name)
    return (c.text or "").strip() if c is not None else ""


def looks_like_pixml(data: bytes) -> bool:
    head = bytes(data[:2048]).lstrip(b"\xef\xbb\xbf").lstrip()
    return head.startswith(b"<") and (b"TimeSeries" in head or b"fews/PI" in head)


def parse_root(data: bytes, problems: Problems) -> Element | None:
    try:
        root = DET.fromstring(bytes(data))
    except ParseError as e:
        line = getattr(e, "position", (None, None))[0]
        problems.add(f"the file is not well-formed XML: {e}", row=line)
        return None
    except DefusedXmlException as e:
        problems.add(f"the XML uses forbidden constructs (entities, DTDs): {type(e).__name__}")
        return None
    if _local(root.tag) != "TimeSeries":
        problems.add(
            f"the root element is <{_local(root.tag)}>; a PI-XML time series file has "
            "<TimeSeries> (pi_timeseries.xsd)",
            field="TimeSeries",
        )
        return None
    return root


def read_series(data: bytes, problems: Problems) -> list[PiSeries]:
    """Every series of a PI-XML file (problems recorded for whatever cannot be read)."""
    root = parse_root(data, problems)
    if root is None:
        return []
    offset = 0.0
    tz = _text(root, "timeZone")
    if tz:
        try:
            offset = float(tz)
            if not math.isfinite(offset) or abs(offset) > 14:
                raise ValueError
        except ValueError:
            problems.add(f"timeZone must be hours east of GMT, got {short(tz)}", field="timeZone")
    out: list[PiSeries] = []
    for el in root:
        if _local(el.tag) == "series":
            out.append(_series(el, len(out), offset, problems))
    if not out:
        problems.add("the file holds no <series>", field="TimeSeries")
    return out


def _date(el: Element | None, offset: float) -> datetime | None:
    """A PI date element (attributes date, time) as UTC, or None."""
    if el is None:
        return None
    d, t = el.get("date", "").strip(), el.get("time", "00:00:00").strip()
    try:
        local = datetime.fromisoformat(f"{d}T{t}")
    except ValueError:
        return None
    if local.tzinfo is not None:
        return local.astimezone(UTC)
    return (local - timedelta(hours=offset)).replace(tzinfo=UTC)


def _series(el: Element, j: int, offset: float, problems: Problems) -> PiSeries:
    header = _child(el, "header")
    path = f"series[{j}]"
    if header is None:
        problems.add("a series without <header>", field=path)
        header = Element("header")
    s = PiSeries(
        index=j,
        type=_text(header, "type").casefold(),
        location=_text(header, "locationId"),
        parameter=_text(header, "parameterId"),
        member=None,
        step_s=None,
        start=_date(_child(header, "startDate"), offset),
        end=_date(_child(header, "endDate"), offset),
        forecast=_date(_child(header, "forecastDate"), offset),
        miss=None,
        units=_text(header, "units"),
    )
    _header_fields(header, s, problems)
    for k, ev in enumerate(c for c in el if _local(c.tag) == "event"):
        t = _date(ev, offset)
        if t is None:
            problems.add(
                f"{s.where()}: event {k} has no readable date/time "
                f"(date={short(ev.get('date'))}, time={short(ev.get('time'))})",
                field=f"{path}.event[{k}]",
            )
            continue
        s.times.append(t)
        s.values.append(_value(ev.get("value"), s, k, problems))
        s.flags.append(ev.get("flag", ""))
    return s


def _header_fields(header: Element, s: PiSeries, problems: Problems) -> None:
    path = f"{s.path}.header"
    if s.type not in ("instantaneous", "accumulative", "mean"):
        problems.add(
            f"{s.where()}: type {short(s.type)}; expected instantaneous, accumulative or mean",
            field=f"{path}.type",
        )
    if not s.location or not s.parameter:
        problems.add("locationId and parameterId are required", field=path)
    member = _text(header, "ensembleMemberIndex")
    if member:
        try:
            s.member = int(member)
        except ValueError:
            problems.add(
                f"{s.where()}: ensembleMemberIndex must be an integer, got {short(member)}",
                field=f"{path}.ensembleMemberIndex",
            )
    step = _child(header, "timeStep")
    unit = step.get("unit", "") if step is not None else ""
    if step is not None and unit in _UNIT_S:
        try:
            s.step_s = _UNIT_S[unit] * float(step.get("multiplier", "1"))
        except ValueError:
            problems.add(f"{s.where()}: timeStep multiplier", field=f"{path}.timeStep")
    elif unit != "nonequidistant":
        problems.add(
            f"{s.where()}: timeStep unit {short(unit)}; expected second, minute, hour, day",
            field=f"{path}.timeStep",
        )
    miss = _text(header, "missVal")
    if miss:
        try:
            s.miss = float(miss)
        except ValueError:
            problems.add(f"{s.where()}: missVal {short(miss)}", field=f"{path}.missVal")


def _value(text: str | None, s: PiSeries, k: int, problems: Problems) -> float:
    if text is None:
        return math.nan
    try:
        v = float(text)
    except ValueError:
        problems.add(
            f"{s.where()}: event {k}: value {short(text)} is not a number",
            field=f"{s.path}.event[{k}]",
        )
        return math.nan
    if s.miss is not None and (v == s.miss or (math.isnan(s.miss) and math.isnan(v))):
        return math.nan
    return v
