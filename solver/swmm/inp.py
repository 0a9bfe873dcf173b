"""Reading a SWMM .inp file and writing modified copies of it (never editing the original).

Only what the project needs: sections as token rows, the rain events carried as time series,
and a copy with the rain gauges pointed at one event and the simulation dates set to it.
"""

from __future__ import annotations

import re
import threading
from collections import OrderedDict, defaultdict
from collections.abc import Collection, Sequence
from dataclasses import dataclass, field, replace
from datetime import datetime
from pathlib import Path

_SECTION = re.compile(r"^\s*\[([^\]]+)\]")


class InpError(ValueError):
    """A .inp file that does not contain what the network description needs."""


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
    event_of: dict[str, str | None] = {}  # series name -> its event (None: not an event's)
    first: dict[str, list[str]] = {}
    last: dict[str, list[str]] = {}
    for row in sections.get("TIMESERIES", []):
        if len(row) < 4:
            continue
        name = row[0]
        if name not in event_of:
            m = regex.match(name)
            event_of[name] = m.group("event") if m else None
            if m:
                first[name] = row
        if event_of[name] is not None:
            last[name] = row
    first_last: dict[str, dict[str, list[list[str]]]] = defaultdict(dict)
    for name, row in first.items():
        first_last[str(event_of[name])][name] = [row, last[name]]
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


@dataclass(frozen=True)
class InpText:
    """A .inp file read once: every section's data rows as ``(line, body)`` (the text before a
    ``;`` comment, stripped; blank rows left out), in file order. Tokens are split from the
    bodies when a section is asked for, so a reader pays only for the sections it uses."""

    path: Path
    key: tuple[str, int, int]  # resolved path, modification time (ns) and size when read
    sections: dict[str, tuple[tuple[int, str], ...]]
    orphan: int | None  # the line of the first data row before any [SECTION] header
    quoted: bool = False  # a double quote somewhere in the file
    _tokens: dict[str, list[list[str]]] = field(default_factory=dict, repr=False, compare=False)
    _runs: dict[str, list[tuple[str, int, int]]] = field(
        default_factory=dict, repr=False, compare=False
    )

    def bodies(self, section: str) -> tuple[tuple[int, str], ...]:
        return self.sections.get(section, ())

    def tokens(self, section: str) -> list[list[str]]:
        """The rows of ``section`` split at white space, split once (shared: do not modify)."""
        found = self._tokens.get(section)
        if found is None:
            found = self._tokens[section] = [body.split() for _, body in self.bodies(section)]
        return found

    def runs(self, section: str) -> list[tuple[str, int, int]]:
        """``(first token, start, stop)`` of each run of consecutive rows with the same first
        token (a time series' rows), found once without splitting every row (shared)."""
        found = self._runs.get(section)
        if found is None:
            found = self._runs[section] = self._find_runs(section)
        return found

    def _find_runs(self, section: str) -> list[tuple[str, int, int]]:
        out: list[tuple[str, int, int]] = []
        bodies = self.bodies(section)
        name, n, start = "", 0, 0
        for i, (_, body) in enumerate(bodies):
            if n and body.startswith(name) and (len(body) == n or body[n].isspace()):
                continue
            if n:
                out.append((name, start, i))
            name = body.split(None, 1)[0]
            n, start = len(name), i
        if n:
            out.append((name, start, len(bodies)))
        return out


_TEXTS: OrderedDict[tuple[str, int, int], InpText] = OrderedDict()
_EVENTS: dict[tuple[tuple[str, int, int], tuple[str, ...], str], dict[str, Event]] = {}
_CACHED = 8  # files kept per process
_LOCK = threading.Lock()  # networks may load in several threads at once


def _key(path: Path) -> tuple[str, int, int]:
    st = path.stat()
    return (str(path.resolve()), st.st_mtime_ns, st.st_size)


def _read_text(path: Path, key: tuple[str, int, int]) -> InpText:
    sections: dict[str, list[tuple[int, str]]] = {}
    rows: list[tuple[int, str]] | None = None
    orphan: int | None = None
    text = path.read_text(encoding="utf-8", errors="replace")
    for lineno, raw in enumerate(text.splitlines(), start=1):
        if "[" in raw and (m := _SECTION.match(raw)):
            rows = sections.setdefault(m.group(1).strip().upper(), [])
            continue
        body = raw.split(";", 1)[0].strip() if ";" in raw else raw.strip()
        if not body:
            continue
        if rows is None:
            orphan = orphan or lineno
            continue
        rows.append((lineno, body))
    rows_of = {k: tuple(v) for k, v in sections.items()}
    return InpText(path, key, rows_of, orphan, quoted='"' in text)


def inp_text(path: str | Path) -> InpText:
    """The text of the .inp at ``path``, read once per process while its modification time and
    size stay the same (a changed file is read again). Raises OSError as reading it does."""
    path = Path(path)
    key = _key(path)
    with _LOCK:
        found = _TEXTS.get(key)
        if found is not None:
            _TEXTS.move_to_end(key)
            return found
    found = _read_text(path, key)
    with _LOCK:
        _TEXTS[key] = found
        while len(_TEXTS) > _CACHED:
            old, _ = _TEXTS.popitem(last=False)
            for k in [k for k in _EVENTS if k[0] == old]:
                del _EVENTS[k]
    return found


def read_sections(path: str | Path, skip: Collection[str] = ()) -> dict[str, list[list[str]]]:
    """Return ``{SECTION: [tokens, ...]}`` with comments and blank lines removed, but for the
    sections in ``skip`` (not split: a reader that does not need the time series passes them).
    Every call gets its own lists; the file is read once (:func:`inp_text`)."""
    text = inp_text(path)
    return {s: [list(row) for row in text.tokens(s)] for s in text.sections if s not in skip}


def inp_events(path: str | Path, gauges: Sequence[str], pattern: str) -> dict[str, Event]:
    """:func:`find_events` of the .inp at ``path``, found once per file (see :func:`inp_text`)."""
    text = inp_text(path)  # a changed file is read again (and the old one's events dropped)
    key = (text.key, tuple(gauges), pattern)
    found = _EVENTS.get(key)
    if found is None:
        found = find_events(_spans(text), list(gauges), pattern)
        with _LOCK:
            if text.key in _TEXTS:  # not kept for a file already dropped from the cache
                _EVENTS[key] = found
    return {name: replace(ev, series=dict(ev.series)) for name, ev in found.items()}


def _spans(text: InpText) -> dict[str, list[list[str]]]:
    """The rows of [TIMESERIES] that :func:`find_events` reads: of each run of a series' rows
    the first and the last with a date and a time (4 tokens or more), in file order."""
    bodies, rows = text.bodies("TIMESERIES"), []
    for _, start, stop in text.runs("TIMESERIES"):
        ends = []
        for order in (range(start, stop), range(stop - 1, start - 1, -1)):
            for i in order:
                if len(row := bodies[i][1].split()) >= 4:
                    ends.append(row)
                    break
        rows += ends
    return {"TIMESERIES": rows}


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
        m = _SECTION.match(raw) if "[" in raw else None
        if m:
            current = m.group(1).strip().upper()
            out.append(raw)
            continue
        if current not in ("OPTIONS", "RAINGAGES"):  # copied as it is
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
