"""Reading a SWMM .inp file and writing modified copies of it (never editing the original).

Only what the project needs: sections as token rows, the rain events carried as time series,
and a copy with the rain gauges pointed at one event and the simulation dates set to it.
"""

from __future__ import annotations

import re
from collections import defaultdict
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

_SECTION = re.compile(r"^\s*\[([^\]]+)\]")


class InpError(ValueError):
    """A .inp file that does not contain what the network description needs."""


def read_sections(path: str | Path) -> dict[str, list[list[str]]]:
    """Return ``{SECTION: [tokens, ...]}`` with comments and blank lines removed."""
    sections: dict[str, list[list[str]]] = defaultdict(list)
    current: str | None = None
    text = Path(path).read_text(encoding="utf-8", errors="replace")
    for raw in text.splitlines():
        m = _SECTION.match(raw)
        if m:
            current = m.group(1).strip().upper()
            sections.setdefault(current, [])
            continue
        line = raw.split(";", 1)[0].strip()
        if not line or current is None:
            continue
        sections[current].append(line.split())
    return dict(sections)


@dataclass(frozen=True)
class Event:
    """A rain event stored in the .inp: one time series per rain gauge."""

    name: str
    start: datetime
    end: datetime  # time of the last rain value; the simulation ends there (as the shipped .inp)
    series: dict[str, str]  # gauge -> time series name

    @property
    def duration_s(self) -> float:
        return (self.end - self.start).total_seconds()


def _parse_dt(date: str, time: str) -> datetime:
    return datetime.strptime(f"{date} {time}", "%m/%d/%Y %H:%M:%S")


def find_events(
    sections: dict[str, list[list[str]]], gauges: list[str], pattern: str
) -> dict[str, Event]:
    """Events whose series are named ``pattern.format(event=..., index=...)``.

    ``pattern`` like ``"{event}raingage{index}"``; gauge ``RG<index>`` reads series ``index``.
    """
    regex = re.compile(
        "^"
        + re.escape(pattern)
        .replace(r"\{event\}", "(?P<event>.+?)")
        .replace(r"\{index\}", r"(?P<index>\d+)")
        + "$"
    )
    # SWMM requires the rows of a time series in time order: its first and last rows span it.
    first_last: dict[str, dict[str, list[list[str]]]] = defaultdict(dict)
    for row in sections.get("TIMESERIES", []):
        if len(row) < 4:
            continue
        m = regex.match(row[0])
        if not m:
            continue
        span = first_last[m.group("event")].setdefault(row[0], [row, row])
        span[1] = row
    spans = {
        event: {name: [_parse_dt(a[1], a[2]), _parse_dt(b[1], b[2])] for name, (a, b) in d.items()}
        for event, d in first_last.items()
    }
    events: dict[str, Event] = {}
    for name, by_series in spans.items():
        series: dict[str, str] = {}
        for gauge in gauges:
            idx = re.sub(r"\D", "", gauge)
            sname = pattern.format(event=name, index=idx)
            if sname not in by_series:
                break
            series[gauge] = sname
        else:
            start = min(s[0] for s in by_series.values())
            end = max(s[1] for s in by_series.values())
            events[name] = Event(name=name, start=start, end=end, series=series)
    return events


def _fmt_date(t: datetime) -> str:
    return t.strftime("%m/%d/%Y")


def _fmt_time(t: datetime) -> str:
    return t.strftime("%H:%M:%S")


def write_event_copy(
    src: str | Path, dst: str | Path, event: Event, *, end: datetime | None = None
) -> Path:
    """Write a copy of ``src`` whose rain gauges read ``event`` and whose dates span it.

    Rewrites the gauge rows of [RAINGAGES] (source series) and the START/REPORT_START/END
    entries of [OPTIONS]; every other line is copied byte for byte.
    """
    end = end or event.end
    options = {
        "START_DATE": _fmt_date(event.start),
        "START_TIME": _fmt_time(event.start),
        "REPORT_START_DATE": _fmt_date(event.start),
        "REPORT_START_TIME": _fmt_time(event.start),
        "END_DATE": _fmt_date(end),
        "END_TIME": _fmt_time(end),
    }
    out: list[str] = []
    current = None
    seen_gauges: set[str] = set()
    for raw in Path(src).read_text(encoding="utf-8", errors="replace").splitlines():
        m = _SECTION.match(raw)
        if m:
            current = m.group(1).strip().upper()
            out.append(raw)
            continue
        body = raw.split(";", 1)[0]
        tokens = body.split()
        if current == "OPTIONS" and tokens and tokens[0].upper() in options:
            out.append(f"{tokens[0]:<20} {options[tokens[0].upper()]}")
            continue
        if current == "RAINGAGES" and tokens and tokens[0] in event.series:
            if len(tokens) < 6 or tokens[4].upper() != "TIMESERIES":
                raise InpError(f"rain gauge {tokens[0]} does not read a TIMESERIES")
            tokens[5] = event.series[tokens[0]]
            seen_gauges.add(tokens[0])
            out.append("  ".join(tokens))
            continue
        out.append(raw)
    missing = set(event.series) - seen_gauges
    if missing:
        raise InpError(f"rain gauges {sorted(missing)} not found in [RAINGAGES] of {src}")
    dst = Path(dst)
    dst.parent.mkdir(parents=True, exist_ok=True)
    dst.write_text("\n".join(out) + "\n", encoding="utf-8")
    return dst
