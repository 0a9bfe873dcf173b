"""What an upload may declare: :class:`Limits` on the members, time steps, stations, grid cells,
PI-XML series and decoded bytes of a forecast file, checked before the arrays they size are read
or made (FORMATS.md, "Limits").

A file's bytes are bounded by the service's ``max_upload_bytes``; what it *declares* is not: a
few kilobytes of NetCDF-4 can declare a gigabyte array in chunks that were never written (read
back as fill values), a CSV file two rows a century apart on a coarse step resamples to millions
of rows, a PI-XML ``endDate`` spans any number of events. Each limit refuses such a file with a
problem naming the dimension or variable, its declared size and the limit.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields

from solver.formats.problems import Problems

#: every value is decoded to a float64 array
VALUE_BYTES = 8


@dataclass(frozen=True)
class Limits:
    """The most a forecast file may declare; defaults fit the largest real forecasts with room."""

    members: int = 1_000  # ensemble members
    steps: int = 10_000  # time steps: the file's own time axis, and on the network's step
    stations: int = 1_000  # stations (inflow points, gauges) along a dimension or in a file
    cells: int = 1_000_000  # grid cells (y x x) of a rain grid
    series: int = 10_000  # <series> of a PI-XML document
    decoded_bytes: int = 100_000_000  # any one array read or made, decoded (8 bytes a value)

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"Limits.{f.name} must be an integer >= 1, got {v!r}")


DEFAULT_LIMITS = Limits()


def over(
    problems: Problems, what: str, size: int, limit: int, unit: str, field: str | None
) -> bool:
    """A problem if ``size`` is over ``limit``: ``"<what> declares <size> <unit>; the limit is
    <limit> <unit>"``; True if it was."""
    if size <= limit:
        return False
    problems.add(f"{what} declares {size:,} {unit}; the limit is {limit:,} {unit}", field=field)
    return True


def shape_text(shape: Sequence[int], names: Sequence[str] | None = None) -> str:
    """``1,400,000 x 48 x 6`` (with names: ``realization=1,400,000 x time=48 x ...``)."""
    if names is None:
        return " x ".join(f"{n:,}" for n in shape) or "1"
    return " x ".join(f"{d}={n:,}" for d, n in zip(names, shape, strict=True)) or "1"


def decoded(
    problems: Problems,
    limits: Limits,
    what: str,
    shape: Sequence[int],
    field: str | None,
    *,
    names: Sequence[str] | None = None,
    item_bytes: int = VALUE_BYTES,
) -> bool:
    """A problem if an array of ``shape`` (``item_bytes`` a value once decoded) is larger than
    ``limits.decoded_bytes``; True if it was."""
    size = math.prod(int(n) for n in shape) * max(int(item_bytes), 1)
    if size <= limits.decoded_bytes:
        return False
    problems.add(
        f"{what} declares {shape_text(shape, names)} values, {size:,} bytes decoded "
        f"({item_bytes} a value); the limit is {limits.decoded_bytes:,} bytes",
        field=field,
    )
    return True


def check_table(
    problems: Problems,
    limits: Limits,
    *,
    members: int,
    src_steps: int,
    steps: int,
    points: int,
    field: str | None = None,
    column: str | None = None,
) -> bool:
    """A forecast's shape before it is made: ``members``, ``src_steps`` (its own time axis),
    ``steps`` (on the network's step, after resampling), ``points``; True if all are within
    the limits (else problems were recorded)."""
    before = len(problems.items)

    def add(msg: str) -> None:
        problems.add(msg, field=field, column=column)

    if members > limits.members:
        add(f"the file declares {members:,} ensemble members; the limit is {limits.members:,}")
    if src_steps > limits.steps:
        add(f"the time axis declares {src_steps:,} steps; the limit is {limits.steps:,} steps")
    elif steps > limits.steps:
        add(
            f"the time axis declares {steps:,} steps on the network's step (after resampling "
            f"{src_steps:,} steps of the file's own); the limit is {limits.steps:,} steps"
        )
    if points > limits.stations:
        add(f"the file declares {points:,} stations; the limit is {limits.stations:,}")
    if len(problems.items) == before:
        size = members * steps * points * VALUE_BYTES
        if size > limits.decoded_bytes:
            add(
                f"the forecast declares {members:,} members x {steps:,} steps x {points:,} "
                f"points = {size:,} bytes decoded; the limit is {limits.decoded_bytes:,} bytes"
            )
    return len(problems.items) == before
