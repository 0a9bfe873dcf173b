"""Reading SWMM's report file (``.rpt``): the continuity blocks and the node and link summaries.

SWMM's report prints volumes in 10^6 litres (SI models) or 10^6 US gallons (US models), read
into m3 by the factors of :mod:`solver.swmm.units`; it converts them from its internal
cubic feet with a slightly different factor than the toolkit getters do; the two differ by
about 0.011 %, far below anything reported here.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

from solver.swmm.units import UNITS

#: the report's volume units (the second volume column of SWMM's continuity tables)
_VOLUME_UNITS = ("10^6 ltr", "10^6 gal")

_RULE = re.compile(r"^\s*\*{5,}")  # banner rows (continuity banners also carry units)
_DOTS = re.compile(r"^\s*(?P<label>[A-Za-z][A-Za-z ()%]*?)\s*\.{2,}\s*(?P<values>.*)$")


class ReportError(ValueError):
    """A SWMM report that lacks a summary the code needs."""


@dataclass
class Report:
    """What the code reads from a SWMM .rpt: continuity, flooding and outfall volumes in m3."""

    continuity: dict[str, float]  # snake_case label -> m3; continuity_error_pct in %
    runoff_continuity_error_pct: float | None
    flooding: dict[str, float]  # node -> m3 (Node Flooding Summary)
    outfalls: dict[str, float]  # outfall -> m3 (Outfall Loading Summary, Total Volume)
    errors: list[str]
    warnings: list[str]


def _key(label: str) -> str:
    label = label.replace("(%)", "pct")
    return re.sub(r"[^a-z0-9]+", "_", label.lower()).strip("_")


def _block(lines: list[str], title: str) -> tuple[str, list[str]]:
    """The line that starts with ``title`` and the lines after it, up to the next banner."""
    for i, line in enumerate(lines):
        if line.strip().startswith(title):
            out: list[str] = []
            start = i + 1
            if start < len(lines) and _RULE.match(lines[start]):
                start += 1  # the banner row under the title
            for nxt in lines[start:]:
                if _RULE.match(nxt):
                    break
                out.append(nxt)
            return line, out
    raise ReportError(f"report has no {title!r} section")


def _unit(text: str) -> float:
    for unit in _VOLUME_UNITS:
        if unit in text:
            return UNITS[unit][1]
    raise ReportError(f"unknown volume units in {text.strip()[:80]!r}")


def _continuity(
    lines: list[str], title: str, volumes: bool = True
) -> tuple[dict[str, float], float | None]:
    """A continuity table: volumes (second column, converted to m3) and the error in %.

    The title row carries the column units, e.g. ``Flow Routing Continuity  hectare-m  10^6 ltr``.
    With ``volumes=False`` only the continuity error is read.
    """
    header, block = _block(lines, title)
    values: dict[str, float] = {}
    error = None
    factor: float | None = None
    for line in block:
        m = _DOTS.match(line)
        if not m:
            continue
        key = _key(m.group("label"))
        nums = [float(x) for x in m.group("values").split()]
        if not nums:
            continue
        if key.startswith("continuity_error"):
            error = nums[0] if error is None else error
        elif volumes and len(nums) >= 2:
            factor = factor if factor is not None else _unit(header)
            values[key] = nums[1] * factor
    return values, error


def _table(lines: list[str], title: str) -> tuple[float, list[list[str]]]:
    """Volume unit (m3 per report unit) and rows of a summary table; (1, []) when absent."""
    try:
        _, block = _block(lines, title)
    except ReportError:
        return 1.0, []
    rows: list[list[str]] = []
    header: list[str] = []
    dashes = 0
    for line in block:
        if line.strip().startswith("---"):
            dashes += 1
        elif dashes == 1:
            header.append(line)
        elif dashes >= 2 and line.strip():
            rows.append(line.split())
    if not rows:
        return 1.0, []
    return _unit("\n".join(header)), rows


def parse_report(text: str) -> Report:
    """Parse the text of a SWMM .rpt (only the summaries this project uses)."""
    lines = text.splitlines()
    errors = [ln.strip() for ln in lines if ln.strip().startswith("ERROR")]
    warnings = [ln.strip() for ln in lines if ln.strip().startswith("WARNING")]
    if errors:
        return Report({}, None, {}, {}, errors, warnings)
    continuity, err = _continuity(lines, "Flow Routing Continuity")
    continuity["continuity_error_pct"] = err if err is not None else math.nan
    try:
        _, runoff_err = _continuity(lines, "Runoff Quantity Continuity", volumes=False)
    except ReportError:
        runoff_err = None
    # Node Flooding Summary: node, hours, max rate, days, hr:min, total volume, max ponded depth
    f_flood, rows = _table(lines, "Node Flooding Summary")
    flooding = {r[0]: float(r[5]) * f_flood for r in rows if len(r) >= 6}
    # Outfall Loading Summary: outfall, flow freq, avg flow, max flow, total volume, loads...
    f_out, rows = _table(lines, "Outfall Loading Summary")
    outfalls = {r[0]: float(r[4]) * f_out for r in rows if len(r) >= 5 and r[0] != "System"}
    return Report(continuity, runoff_err, flooding, outfalls, errors, warnings)


def read_report(path: str | Path) -> Report:
    """Parse a SWMM .rpt file (any flow units: its volumes in m3)."""
    return parse_report(Path(path).read_text(encoding="utf-8", errors="replace"))
