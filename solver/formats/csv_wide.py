"""The wide CSV layout: one row per time, columns per point: ``time,w1_mean,w1_std,...``,
``time,RG1,RG2,...[,RG1_std,...]``."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from solver.formats.common import Kind, Table, lookup, missing_point, unknown_point
from solver.formats.csvfile import Csv, number
from solver.formats.problems import Problems
from solver.formats.timeaxis import Axis


def wide_table(
    table: Csv, kind: Kind, names: tuple[str, ...], need: int, dt: float, problems: Problems
) -> Table | None:
    cols = _check_wide_header(table, kind, names, problems)
    axis = Axis(problems, table.columns[table.index["time"]], unique=True, dt=dt)
    rows = _collect_rows(table, kind, cols, axis, len(names), problems)
    if not table.records:
        problems.add("the file has a header but no data rows")
        return None
    axis.check_horizon(need)
    if problems or axis.t0 is None:
        return None
    return _check_complete(rows, axis, kind, cols, problems)


@dataclass(frozen=True)
class _Columns:
    """Where each point's value and std are: point -> column position."""

    value: dict[int, int]
    std: dict[int, int]

    def cells(self) -> list[tuple[int, str, int]]:
        """(column position, "value" | "std", point), in the order of the columns."""
        cols = [(i, "value", p) for p, i in self.value.items()]
        cols += [(i, "std", p) for p, i in self.std.items()]
        return sorted(cols)


def _wide_column(key: str, kind: Kind, points: dict[str, int]) -> tuple[str, int] | None:
    """("value" | "std", point) for a wide-layout column name (casefolded), or None."""
    if key in points:
        return "value", points[key]
    for suffix, what in ((kind.value_suffix, "value"), ("_std", "std")):
        if key.endswith(suffix) and key[: -len(suffix)].strip() in points:
            return what, points[key[: -len(suffix)].strip()]
    return None


def _check_wide_header(
    table: Csv, kind: Kind, names: tuple[str, ...], problems: Problems
) -> _Columns:
    hrow = table.header_row
    points = lookup(names)
    cols = _Columns({}, {})
    for key, i in table.index.items():
        name = table.columns[i]
        if key == "time":
            continue
        parsed = _wide_column(key, kind, points)
        if parsed is None:
            problems.add(_unexpected_column(key, name, kind, names), row=hrow, column=name)
            continue
        what, p = parsed
        target = cols.value if what == "value" else cols.std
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
        if p not in cols.value:
            expected = kind.value_column.format(name)
            problems.add(
                missing_point(kind, names, name, f"no column {expected}"),
                row=hrow,
                column=expected,
            )
    return cols


def _unexpected_column(key: str, name: str, kind: Kind, names: tuple[str, ...]) -> str:
    """The message for a wide-layout column naming no point's value or std."""
    if key == "member" and kind.members:
        msg = f"ensemble members need the long layout ({kind.long_header()})"
        return f"unexpected column {name!r} in the wide layout: {msg}"
    if key in (kind.value, "std", "member"):
        return (
            f"unexpected column {name!r} in the wide layout: a long-layout file needs "
            f"a column {kind.key!r} ({kind.long_header()})"
        )
    stem = name
    for suffix in (kind.value_suffix, "_std"):
        if key.endswith(suffix):
            stem = name[: -len(suffix)].strip()
            break
    return unknown_point(kind, names, stem, f" in column {name!r}")


_Rows = dict[int, tuple[np.ndarray, np.ndarray]]  # step -> (values, stds) of its points


def _collect_rows(
    table: Csv, kind: Kind, cols: _Columns, axis: Axis, n: int, problems: Problems
) -> _Rows:
    """The rows whose time and every cell could be read."""
    label = {"value": kind.value, "std": "std"}
    cells_at = cols.cells()
    out: _Rows = {}
    for row, cells in table.rows(problems):
        if cells is None:
            axis.skip()
            continue
        k = axis.place(cells[table.index["time"]], row)
        v = np.zeros(n)
        s = np.zeros(n)
        ok = True
        for i, what, p in cells_at:
            x = number(cells[i], label[what], row, table.columns[i], problems)
            if x is None:
                ok = False
            elif what == "value":
                v[p] = x
            else:
                s[p] = x
        if k is not None and ok:
            out[k] = (v, s)
    return out


def _check_complete(
    rows: _Rows, axis: Axis, kind: Kind, cols: _Columns, problems: Problems
) -> Table | None:
    """The table, once every step has its row."""
    assert axis.t0 is not None
    if len(rows) != axis.steps:  # cannot happen after the checks above
        problems.add("incomplete data: some time step has no values")
        return None
    value = np.stack([rows[k][0] for k in range(axis.steps)])[None]
    std = np.stack([rows[k][1] for k in range(axis.steps)])
    out_std = None if kind.std_none and not cols.std else std
    return Table(axis.t0, value, out_std, "wide")
