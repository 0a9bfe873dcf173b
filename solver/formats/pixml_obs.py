"""PI-XML observation series as an observation batch (:mod:`.observations`).

Each event becomes one observation: ``locationId`` -> sensor and ``parameterId`` -> quantity
through the mapping (unmapped ids are taken as they are), ``units`` -> unit. A missing value
(``missVal`` or NaN) is no observation: it is skipped and counted. The batch is then checked as a
JSON batch is; its problems name the series, location, parameter and event index.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace

from solver.formats.mapping import NameMap
from solver.formats.observations import (
    NO_BOUNDS,
    ParsedBatch,
    Sensors,
    TimeBounds,
    parse_observations,
)
from solver.formats.pixml import read_series
from solver.formats.problems import Problem, Problems, UploadError
from solver.formats.timeaxis import fmt_time


def parse_pixml_observations(
    data: bytes, *, sensors: Sensors, mapping: NameMap, bounds: TimeBounds = NO_BOUNDS
) -> tuple[ParsedBatch, int]:
    """The observations of a PI-XML file and the number of missing values skipped; raises
    UploadError with every problem (a time outside ``bounds`` is one)."""
    problems = Problems()
    series = read_series(data, problems)
    if problems:
        raise problems.error()
    rows: list[dict[str, object]] = []
    where: list[tuple[str, str]] = []  # per row: (path, "location ..., parameter ...")
    skipped = 0
    for s in series:
        quantity = mapping.parameter(s.parameter) or s.parameter
        sensor = mapping.location(s.location)
        for k, (t, v) in enumerate(zip(s.times, s.values, strict=True)):
            if math.isnan(v):
                skipped += 1
                continue
            row: dict[str, object] = {
                "time": fmt_time(t),
                "sensor": sensor,
                "quantity": quantity,
                "value": v,
            }
            if s.units:
                row["unit"] = s.units
            rows.append(row)
            where.append((f"{s.path}.event[{k}]", s.where()))
    doc = json.dumps({"observations": rows}).encode()
    try:
        batch = parse_observations(doc, sensors=sensors, fmt="json", bounds=bounds)
    except UploadError as exc:
        raise UploadError([_placed(p, where) for p in exc.problems], exc.truncated) from exc
    return replace(batch, layout="pi-xml"), skipped


def _placed(p: Problem, where: list[tuple[str, str]]) -> Problem:
    if p.row is None or not 1 <= p.row <= len(where):
        return p
    path, what = where[p.row - 1]
    sub = f" ({p.field})" if p.field else ""
    return Problem(f"{what}{sub}: {p.msg}", field=path)
