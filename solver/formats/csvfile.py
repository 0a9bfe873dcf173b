"""A CSV upload split into its header and trimmed cells; numbers from cells. Both layouts
(:mod:`csv_long`, :mod:`csv_wide`) start here."""

from __future__ import annotations

import csv
import io
import math
import re
from collections.abc import Iterator
from dataclasses import dataclass

from solver.formats.common import decode
from solver.formats.problems import Problems, short
from solver.formats.timeaxis import parse_time

_DELIMITERS = (",", ";", "\t")
_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")
_NOT_FINITE = frozenset({"nan", "inf", "infinity"})
_DECIMAL_COMMA = re.compile(r"[+-]?\d*,\d+")


@dataclass
class Csv:
    delimiter: str
    header_row: int
    columns: list[str]  # as written (trimmed)
    index: dict[str, int]  # usable column name (casefolded) -> its position
    records: list[tuple[int, list[str]]]  # (line, trimmed cells) of the data rows

    def rows(self, problems: Problems) -> Iterator[tuple[int, list[str] | None]]:
        """The data rows; None (and a problem) for a row whose field count is not the header's."""
        n = len(self.columns)
        for row, cells in self.records:
            if len(cells) > n and not any(cells[n:]):
                cells = cells[:n]  # trailing delimiters
            if len(cells) != n:
                problems.add(
                    f"expected {n} fields as in the header, got {len(cells)} "
                    f"(fields are separated by {self.delimiter!r})",
                    row=row,
                )
                yield row, None
                continue
            yield row, cells


def _delimiter(text: str) -> str:
    first = next((line for line in text.splitlines() if line.strip()), "")
    counts = [first.count(d) for d in _DELIMITERS]
    best = max(range(len(_DELIMITERS)), key=lambda i: (counts[i], -i))
    return _DELIMITERS[best] if counts[best] else ","


def read_csv(data: bytes, example: str, problems: Problems) -> Csv | None:
    """Decode, split into trimmed cells and check the header line."""
    text = decode(data, problems)
    if text is None:
        return None
    delimiter = _delimiter(text)
    split = _split(text, delimiter, problems)
    if split is None:
        return None
    (header_row, columns), records = split
    while columns and not columns[-1]:
        columns.pop()  # trailing delimiters
    if parse_time(columns[0]) is not None or _NUMBER.fullmatch(columns[0]):
        problems.add(
            f"no header: line {header_row} holds data; the first line must name the columns, "
            f"e.g. {example}",
            row=header_row,
        )
        return None
    index = _index(columns, header_row, problems)
    return Csv(delimiter, header_row, columns, index, records)


_Record = tuple[int, list[str]]


def _split(text: str, delimiter: str, problems: Problems) -> tuple[_Record, list[_Record]] | None:
    """(header, data rows), each as (first line, trimmed cells); empty lines left out."""
    reader = csv.reader(io.StringIO(text, newline=""), delimiter=delimiter)
    header: _Record | None = None
    records: list[_Record] = []
    line = 0
    try:
        for fields in reader:
            start, line = line + 1, reader.line_num
            cells = [c.strip() for c in fields]
            if not any(cells):
                continue  # empty line
            if header is None:
                header = (start, cells)
            else:
                records.append((start, cells))
    except csv.Error as e:
        problems.add(f"unreadable CSV: {e}", row=reader.line_num)
        return None
    if header is None:
        problems.add("the file is empty")
        return None
    return header, records


def _index(columns: list[str], header_row: int, problems: Problems) -> dict[str, int]:
    index: dict[str, int] = {}
    for i, name in enumerate(columns):
        key = name.casefold()
        if not key:
            problems.add(f"column {i + 1} of the header has no name", row=header_row)
        elif key in index:
            problems.add(
                f"duplicate column {name!r} (columns {index[key] + 1} and {i + 1})",
                row=header_row,
                column=name,
            )
        else:
            index[key] = i
    return index


def number(cell: str, label: str, row: int, column: str, problems: Problems) -> float | None:
    """A finite number >= 0 from a CSV cell, or None (and a problem)."""
    if not cell:
        problems.add(f"missing {label} value", row=row, column=column)
        return None
    if not _NUMBER.fullmatch(cell):
        problems.add(_not_a_number(cell, label), row=row, column=column)
        return None
    x = float(cell)
    if not math.isfinite(x):
        problems.add(f"{label} {short(cell)} is too large (infinite)", row=row, column=column)
        return None
    if x < 0:
        problems.add(f"negative {label} {cell}; it must be >= 0", row=row, column=column)
        return None
    return x + 0.0  # no -0.0


def _not_a_number(cell: str, label: str) -> str:
    if cell.lower().lstrip("+-") in _NOT_FINITE:
        return f"{label} is {cell!r}: NaN or infinite values are not allowed"
    if _DECIMAL_COMMA.fullmatch(cell):
        return f"unparseable number {cell!r}: use '.' as the decimal separator"
    return f"unparseable number {short(cell)}"
