"""PI-XML series as an inflow or rain forecast (see FORMATS.md, "Delft-FEWS PI-XML").

Each series is mapped (location -> inflow point or gauge, parameter -> value or std), checked
for missing values, converted to the service's unit, moved to period starts (``mean`` and
``accumulative`` values are stamped at the end of their period, as FEWS does) and resampled
onto the network's step. All series must then start at the same time; with a ``forecastDate``
the forecast starts there (earlier rows are dropped).
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime, timedelta
from typing import Any

import numpy as np

from solver.formats.common import INFLOW, Kind, Table, lookup, missing_point, unknown_point
from solver.formats.limits import DEFAULT_LIMITS, Limits, check_table, over
from solver.formats.mapping import NameMap
from solver.formats.pixml import PiSeries, read_series
from solver.formats.problems import Problems
from solver.formats.resampling import (
    INFLOW_UNITS,
    INSTANTANEOUS,
    MEAN,
    RAIN_UNITS,
    StepError,
    convert,
    per_step,
    resample,
)
from solver.formats.timeaxis import check_horizon, fmt_time


@dataclass
class _OnGrid:
    series: PiSeries
    start: datetime  # the start of row 0 (network step)
    values: np.ndarray  # (steps,) on the network's step, service units
    method: str
    filled: int


def forecast_table(
    data: bytes,
    kind: Kind,
    names: tuple[str, ...],
    need: int,
    dt: float,
    mapping: NameMap,
    problems: Problems,
    limits: Limits = DEFAULT_LIMITS,
) -> tuple[Table, dict[str, Any]] | None:
    """The table of a PI-XML forecast and what its meta records, or None (problems). The
    series, each one's steps (from its events and ``endDate``, on its own step and on ``dt``)
    and the members are checked against ``limits`` before their arrays are made."""
    series = read_series(data, problems)
    if problems:
        return None
    if over(problems, "the document", len(series), limits.series, "series", "TimeSeries"):
        return None
    role = "inflow" if kind is INFLOW else "rain"
    look = lookup(names)
    grids: dict[tuple[int, str], dict[int, _OnGrid]] = {}
    for s in series:
        key = _place(s, role, look, names, kind, mapping, problems)
        if key is None:
            continue
        member, which, point = key
        units = INFLOW_UNITS if kind is INFLOW else RAIN_UNITS
        g = _on_grid(s, dt, mapping.fill, units, problems, limits)
        if g is None:
            continue
        slot = grids.setdefault((member, which), {})
        if point in slot:
            problems.add(
                f"{s.where()}: {kind.what} {names[point]} is already given by "
                f"{slot[point].series.path} (member {member})",
                field=s.path,
            )
            continue
        slot[point] = g
    if problems:
        return None
    return _assemble(grids, role, kind, names, need, dt, problems, limits)


def _place(
    s: PiSeries,
    role: str,
    look: dict[str, int],
    names: tuple[str, ...],
    kind: Kind,
    mapping: NameMap,
    problems: Problems,
) -> tuple[int, str, int] | None:
    """(member, "value"|"std", point index) of a series, or None (a problem)."""
    own = s.parameter.strip().casefold()  # a parameter named like a role is that role
    mapped = mapping.parameter(s.parameter) or (own if own in (role, f"{role}_std") else role)
    if mapped not in (role, f"{role}_std"):
        problems.add(
            f"{s.where()}: parameter {s.parameter!r} is mapped to {mapped!r}, which is not part "
            f"of a {role} forecast (expected {role!r} or {role + '_std'!r})",
            field=f"{s.path}.header.parameterId",
        )
        return None
    name = mapping.location(s.location)
    point = look.get(name.strip().casefold())
    if point is None:
        where = f" (location {s.location!r})" if name != s.location else ""
        problems.add(unknown_point(kind, names, name, where), field=f"{s.path}.header.locationId")
        return None
    return (s.member or 0, "std" if mapped.endswith("_std") else "value", point)


def _on_grid(
    s: PiSeries,
    dt: float,
    fill: str,
    units: dict[str, tuple[float, bool]],
    problems: Problems,
    limits: Limits = DEFAULT_LIMITS,
) -> _OnGrid | None:
    if s.step_s is None:
        problems.add(
            f"{s.where()}: a nonequidistant series cannot be a forecast; send an equidistant "
            "timeStep",
            field=f"{s.path}.header.timeStep",
        )
        return None
    raw = _events_on_steps(s, problems, limits)
    if raw is None:
        return None
    t_first, arr = raw
    filled = _fill(arr) if fill == "linear" else 0
    _missing(s, t_first, arr, problems)
    if np.any(arr < 0):
        k = int(np.flatnonzero(arr < 0)[0])
        problems.add(
            f"{s.where()}: event {k}: value {arr[k]:g} is negative", field=f"{s.path}.event[{k}]"
        )
    unit = s.units or next(iter(units))
    conv = convert(arr, unit, units, s.step_s)
    if conv is None:
        problems.add(
            f"{s.where()}: unit {unit!r} cannot be converted; known units: {', '.join(units)}",
            field=f"{s.path}.header.units",
        )
        return None
    instantaneous = s.type == INSTANTANEOUS
    if instantaneous and per_step(unit, units):
        problems.add(
            f"{s.where()}: unit {unit!r} is a total per step; an instantaneous series needs a rate",
            field=f"{s.path}.header.units",
        )
        return None
    start = t_first if instantaneous else t_first - timedelta(seconds=s.step_s)
    if s.step_s > dt and s.step_s % dt == 0:  # repeated onto the network's step
        on_dt = arr.size * int(s.step_s // dt)
        what = f"{s.where()}: its events on the network's {dt:g} s step"
        if over(problems, what, on_dt, limits.steps, "steps", s.path):
            return None
    try:
        values, method = resample(
            conv[:, None], s.step_s, dt, INSTANTANEOUS if instantaneous else MEAN
        )
    except StepError as exc:
        problems.add(f"{s.where()}: {exc}", field=f"{s.path}.header.timeStep")
        return None
    if problems:
        return None
    return _OnGrid(s, start, values[:, 0], method, filled)


def _events_on_steps(
    s: PiSeries, problems: Problems, limits: Limits = DEFAULT_LIMITS
) -> tuple[datetime, np.ndarray] | None:
    """The events on the series' step from its start (NaN: missing or absent); at most
    ``limits.steps`` of them, counted before the array is made."""
    assert s.step_s is not None
    if not s.times:
        problems.add(f"{s.where()}: the series has no events", field=s.path)
        return None
    first = min(s.times)
    if s.start is not None and s.start < first:
        first = s.start
    step = timedelta(seconds=s.step_s)
    idx = []
    for k, t in enumerate(s.times):
        off = t - first
        if off % step:
            problems.add(
                f"{s.where()}: event {k} at {fmt_time(t)} is not on the {s.step_s:g} s step "
                f"from {fmt_time(first)}",
                field=f"{s.path}.event[{k}]",
            )
            return None
        idx.append(off // step)
    last = max(idx)
    if s.end is not None and s.end > first + last * step and not (s.end - first) % step:
        last = (s.end - first) // step
    what = f"{s.where()}: from {fmt_time(first)} to {fmt_time(first + last * step)} it"
    if over(problems, what, last + 1, limits.steps, "steps", s.path):
        return None
    arr = np.full(last + 1, np.nan)
    for k, (i, v) in enumerate(zip(idx, s.values, strict=True)):
        if not np.isnan(arr[i]):
            problems.add(
                f"{s.where()}: event {k}: a second event at the same time",
                field=f"{s.path}.event[{k}]",
            )
        arr[i] = v
    return first, arr


def _fill(arr: np.ndarray) -> int:
    """Interior missing values linearly interpolated (in place); their count."""
    ok = ~np.isnan(arr)
    if ok.sum() < 2:
        return 0
    lo, hi = np.flatnonzero(ok)[[0, -1]]
    gap = np.flatnonzero(~ok[lo:hi]) + lo
    arr[gap] = np.interp(gap, np.flatnonzero(ok), arr[ok])
    return int(gap.size)


def _missing(s: PiSeries, first: datetime, arr: np.ndarray, problems: Problems) -> None:
    """One problem per run of missing values (event indexes on the series' step)."""
    assert s.step_s is not None
    miss = np.flatnonzero(np.isnan(arr))
    if miss.size == 0:
        return
    runs = np.split(miss, np.flatnonzero(np.diff(miss) > 1) + 1)
    for run in runs:
        a, b = int(run[0]), int(run[-1])
        t = fmt_time(first + timedelta(seconds=a * s.step_s))
        span = f"event {a}" if a == b else f"events {a} to {b}"
        problems.add(
            f"{s.where()}: missing value ({span}, from {t}) inside the horizon; send the "
            'value, or set mapping.fill = "linear" to fill interior gaps',
            field=f"{s.path}.event[{a}]",
        )


def _assemble(
    grids: dict[tuple[int, str], dict[int, _OnGrid]],
    role: str,
    kind: Kind,
    names: tuple[str, ...],
    need: int,
    dt: float,
    problems: Problems,
    limits: Limits = DEFAULT_LIMITS,
) -> tuple[Table, dict[str, Any]] | None:
    members = sorted({m for m, w in grids if w == "value"})
    if not members:
        problems.add(
            f"no series of a {role} forecast; " + missing_point(kind, names, names[0], "no series"),
            field="TimeSeries",
        )
        return None
    if len(members) > 1 and any(w == "std" for _, w in grids):
        problems.add("an ensemble and std series exclude each other", field="TimeSeries")
    if len(members) > 1 and not kind.members:
        problems.add(
            f"a {role} forecast has no ensemble members; got {len(members)}", field="TimeSeries"
        )
    every = [g for slot in grids.values() for g in slot.values()]
    for m in members:
        for i, n in enumerate(names):
            if i not in grids[(m, "value")]:
                problems.add(
                    missing_point(kind, names, n, f"member {m}: no series"), field="TimeSeries"
                )
    issue = next((g.series.forecast for g in every if g.series.forecast is not None), None)
    start = max(g.start for g in every)
    t0 = issue if issue is not None else start
    if issue is not None and start > issue:
        problems.add(
            f"the series start at {fmt_time(start)}, after the forecastDate "
            f"{fmt_time(issue)}; a forecast must cover its issue time",
            field="forecastDate",
        )
    skips = {id(g): (t0 - g.start) / timedelta(seconds=dt) for g in every}
    for g in every:
        if skips[id(g)] != int(skips[id(g)]):
            problems.add(
                f"{g.series.where()}: its rows start at {fmt_time(g.start)}, not on the "
                f"{dt:g} s grid of {fmt_time(t0)}",
                field=g.series.path,
            )
    if problems:
        return None
    cut = {id(g): g.values[int(skips[id(g)]) :] for g in every}
    steps = min(v.shape[0] for v in cut.values())
    check_horizon(steps, need, dt, problems)
    if problems:
        return None
    if not check_table(
        problems,
        limits,
        members=len(members),
        src_steps=steps,
        steps=steps,
        points=len(names),
        field="TimeSeries",
    ):
        return None
    value = np.zeros((len(members), steps, len(names)))
    for j, m in enumerate(members):
        for i, g in grids[(m, "value")].items():
            value[j, :, i] = cut[id(g)][:steps]
    std: np.ndarray | None = None
    if (0, "std") in grids:
        std = np.zeros((steps, len(names)))
        for i, g in grids[(0, "std")].items():
            std[:, i] = cut[id(g)][:steps]
    first = every[0]
    meta: dict[str, Any] = {
        "format": "pi-xml",
        "resampling": {
            "from_s": first.series.step_s,
            "to_s": dt,
            "type": first.series.type,
            "methods": sorted({g.method for g in every}),
        },
        "units": sorted({g.series.units for g in every if g.series.units}),
        "filled": sum(g.filled for g in every),
        "issue_time": fmt_time(issue) if issue is not None else None,
    }
    return Table(t0, value, std, "pi-xml"), meta
