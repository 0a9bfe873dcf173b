"""The long CSV layout: one row per time and point (and member): ``time,inflow,mean[,std]``,
``time,gauge,intensity[,std | ,member]``."""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from solver.formats.common import Kind, Table, lookup, missing_point, unknown_point
from solver.formats.csvfile import Csv, number
from solver.formats.problems import Problems, short
from solver.formats.timeaxis import Axis, fmt_time

_MEMBER = re.compile(r"\d{1,9}")
_Cell = tuple[int, int, int]  # (member, step, point)


def long_table(
    table: Csv, kind: Kind, names: tuple[str, ...], need: int, dt: float, problems: Problems
) -> Table | None:
    columns = _check_long_header(table, kind, problems)
    if columns is None:
        return None
    rows = _LongRows(table, kind, names, columns, problems, dt)
    rows.collect()
    if not table.records:
        problems.add("the file has a header but no data rows")
        return None
    rows.check_complete()
    rows.axis.check_horizon(need)
    if problems or rows.axis.t0 is None:
        return None
    return rows.result()


@dataclass(frozen=True)
class _Columns:
    """The long layout's columns: their names as written, and which optional ones it has."""

    name: dict[str, str]  # casefolded -> as written
    has_std: bool
    has_member: bool


def _check_long_header(table: Csv, kind: Kind, problems: Problems) -> _Columns | None:
    """The columns, or None if the rows cannot be read (problems were recorded)."""
    idx = table.index
    hrow = table.header_row
    allowed = ["time", kind.key, kind.value, "std"] + (["member"] if kind.members else [])
    for key, i in idx.items():
        if key not in allowed:
            problems.add(
                f"unexpected column {table.columns[i]!r}; the long layout has the columns "
                f"{', '.join(allowed)}",
                row=hrow,
                column=table.columns[i],
            )
    if kind.value not in idx:
        problems.add(
            f"missing column {kind.value!r}; the long layout is {kind.long_header()}",
            row=hrow,
            column=kind.value,
        )
        return None
    has_std, has_member = "std" in idx, "member" in idx and kind.members
    if has_std and has_member:
        problems.add(
            "columns 'std' and 'member' exclude each other: an ensemble carries its spread "
            "in its members",
            row=hrow,
            column=table.columns[idx["member"]],
        )
        return None
    name = {key: table.columns[i] for key, i in idx.items()}
    return _Columns(name, has_std, has_member)


@dataclass
class _LongRows:
    """The data rows of a long-layout file, collected cell by cell."""

    table: Csv
    kind: Kind
    names: tuple[str, ...]
    cols: _Columns
    problems: Problems
    dt: float
    axis: Axis = field(init=False)
    points: dict[str, int] = field(init=False)  # casefolded name -> point
    first: dict[_Cell, int] = field(default_factory=dict)  # cell -> line
    values: dict[_Cell, float] = field(default_factory=dict)
    stds: dict[_Cell, float] = field(default_factory=dict)
    seen: set[int] = field(default_factory=set)  # points named by some row
    unplaced: int = 0  # rows not put into a cell
    ragged: bool = False  # some row has the wrong number of fields

    def __post_init__(self) -> None:
        self.axis = Axis(self.problems, self.cols.name["time"], unique=False, dt=self.dt)
        self.points = lookup(self.names)

    def collect(self) -> None:
        for row, cells in self.table.rows(self.problems):
            if cells is None:
                self.axis.skip()
                self.unplaced, self.ragged = self.unplaced + 1, True
                continue
            self._add(row, cells)

    def _add(self, row: int, cells: list[str]) -> None:
        idx, col, kind, problems = self.table.index, self.cols.name, self.kind, self.problems
        k = self.axis.place(cells[idx["time"]], row)
        p = self._point(cells[idx[kind.key]], row)
        m: int | None = 0
        if self.cols.has_member:
            m = _member(cells[idx["member"]], row, col["member"], problems)
        v = number(cells[idx[kind.value]], kind.value, row, col[kind.value], problems)
        s = (
            number(cells[idx["std"]], "std", row, col["std"], problems)
            if self.cols.has_std
            else 0.0
        )
        if k is None or p is None or m is None:
            self.unplaced += 1
            return
        cell = (m, k, p)
        if cell in self.first:
            problems.add(
                f"duplicate row for {self._what(cell)} (first on line {self.first[cell]})", row=row
            )
            return
        self.first[cell] = row
        if v is not None and s is not None:
            self.values[cell] = v
            self.stds[cell] = s

    def _point(self, given: str, row: int) -> int | None:
        p = self.points.get(given.casefold())
        if p is not None:
            self.seen.add(p)
        else:
            kind = self.kind
            msg = unknown_point(kind, self.names, given) if given else f"missing {kind.what}"
            self.problems.add(msg, row=row, column=self.cols.name[kind.key])
        return p

    def _what(self, cell: _Cell) -> str:
        m, k, p = cell
        what = f"time {fmt_time(self.axis.time(k))} and {self.kind.what} {self.names[p]}"
        if self.cols.has_member:
            what += f", member {m}"
        return what

    def check_complete(self) -> None:
        """Every point has rows; once every row is placed, every (member, time, point) too."""
        column = self.cols.name[self.kind.key]
        for p, name in enumerate(self.names):
            if p not in self.seen and self.table.records and not self.ragged:
                msg = missing_point(self.kind, self.names, name, "no rows for it")
                self.problems.add(msg, column=column)
        if self.unplaced or self.axis.t0 is None:
            return  # (a row that was not placed may be the missing one)
        members = sorted({m for (m, _, _) in self.first})
        steps = sorted(k for k, _ in self.axis.seen.values())
        for m in members:
            for k in steps:
                for p in sorted(self.seen):
                    if (m, k, p) not in self.first:
                        self.problems.add(f"no row for {self._what((m, k, p))}", column=column)

    def result(self) -> Table | None:
        assert self.axis.t0 is not None
        steps, n = self.axis.steps, len(self.names)
        member_ids = sorted({m for (m, _, _) in self.first})
        pos = {m: j for j, m in enumerate(member_ids)}
        value = np.zeros((len(member_ids), steps, n))
        std = np.zeros((steps, n))
        for (m, k, p), v in self.values.items():
            value[pos[m], k, p] = v
            std[k, p] = self.stds[(m, k, p)]
        if len(self.values) != value.size:  # cannot happen after the checks above
            self.problems.add("incomplete data: some time, point or member has no value")
            return None
        out_std = None if self.kind.std_none and not self.cols.has_std else std
        return Table(self.axis.t0, value, out_std, "long")


def _member(cell: str, row: int, column: str, problems: Problems) -> int | None:
    if not _MEMBER.fullmatch(cell):
        problems.add(
            f"member must be an integer >= 0, got {short(cell)}" if cell else "missing member",
            row=row,
            column=column,
        )
        return None
    return int(cell)
