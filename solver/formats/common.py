"""What the readers of every format share: the two kinds of file, the parsed table, decoding."""

from __future__ import annotations

import codecs
from dataclasses import dataclass
from datetime import datetime

import numpy as np

from solver.formats.problems import Problems, short


@dataclass(frozen=True)
class Kind:
    """What a file describes: inflow points or rain gauges."""

    what: str  # "inflow point" | "gauge"
    plural: str
    key: str  # long layout: the column naming the point
    value: str  # "mean" | "intensity"
    value_suffix: str  # wide layout: "<point><value_suffix>" is the value column
    value_column: str  # wide layout: the value column named in messages ("{}_mean" | "{}")
    members: bool  # rain: ensembles allowed (long CSV, JSON)
    std_none: bool  # no std given: None (rain) instead of zeros (inflow)
    arg: str  # the argument of the parse function naming the points

    def long_header(self) -> str:
        optional = "[,std | ,member]" if self.members else "[,std]"
        return f"time,{self.key},{self.value}{optional}"

    def wide_header(self, names: tuple[str, ...]) -> str:
        cols = [self.value_column.format(n) for n in names[:2]]
        cols.insert(1, f"{names[0]}_std")
        return "time," + ",".join(cols) + ",..."


INFLOW = Kind(
    what="inflow point",
    plural="inflow points",
    key="inflow",
    value="mean",
    value_suffix="_mean",
    value_column="{}_mean",
    members=False,
    std_none=False,
    arg="inflows",
)
RAIN = Kind(
    what="gauge",
    plural="gauges",
    key="gauge",
    value="intensity",
    value_suffix="_intensity",
    value_column="{}",
    members=True,
    std_none=True,
    arg="gauges",
)


@dataclass
class Table:
    """A parsed forecast, whatever its format."""

    t0: datetime
    value: np.ndarray  # (members, steps, n)
    std: np.ndarray | None  # (steps, n)
    layout: str


def lookup(names: tuple[str, ...]) -> dict[str, int]:
    """Position of each name, by its trimmed, casefolded form."""
    return {n.strip().casefold(): i for i, n in enumerate(names)}


def missing_point(kind: Kind, names: tuple[str, ...], name: str, how: str) -> str:
    return f"missing {kind.what} {name} ({how}); all of {', '.join(names)} are required"


def unknown_point(kind: Kind, names: tuple[str, ...], given: str, where: str = "") -> str:
    return f"unknown {kind.what} {short(given)}{where}; known {kind.plural}: {', '.join(names)}"


def decode(data: bytes, problems: Problems) -> str | None:
    """The upload as text (UTF-8, an optional BOM), or None (and a problem)."""
    raw = bytes(data)
    bom = len(codecs.BOM_UTF8) if raw.startswith(codecs.BOM_UTF8) else 0
    body = raw[bom:]
    try:
        text = body.decode("utf-8")
    except UnicodeDecodeError as e:
        line = body.count(b"\n", 0, e.start) + 1
        problems.add(
            f"the file is not UTF-8 text: byte 0x{body[e.start]:02x} at offset {e.start + bom} "
            "cannot be decoded; save the file as UTF-8",
            row=line,
        )
        return None
    if not text.strip():
        problems.add("the file is empty")
        return None
    return text
