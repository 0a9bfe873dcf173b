"""Times of an upload: ISO 8601 parsing and the time axis of a CSV file (on the network's step)."""

from __future__ import annotations

import re
from datetime import UTC, datetime, timedelta

from solver.formats.problems import Problems, short

DEFAULT_DT = 300.0  # s: the step of the shipped network; callers pass their network.dt

_TIME_PREFIX = re.compile(r"\d{4}-\d{2}-\d{2}[Tt ]\d{2}:\d{2}")


def parse_time(text: str) -> datetime | None:
    """An ISO 8601 date-time as tz-aware UTC (naive means UTC), or None."""
    s = text.strip()
    if not _TIME_PREFIX.match(s):
        return None
    try:
        t = datetime.fromisoformat(s)
        return t.replace(tzinfo=UTC) if t.tzinfo is None else t.astimezone(UTC)
    except (ValueError, OverflowError):
        return None


def fmt_time(t: datetime) -> str:
    return t.isoformat().replace("+00:00", "Z")


def time_problem(text: str) -> str:
    return (
        f"unparseable time {short(text)}; use an ISO 8601 date-time such as "
        "2026-12-13T06:00:00Z or 2026-12-13 06:00"
    )


def check_horizon(steps: int, need: int, dt: float, problems: Problems) -> None:
    """A problem if fewer than ``need`` steps were given."""
    if steps < need:
        problems.add(
            f"forecast horizon too short: {steps} time step{'' if steps == 1 else 's'} of "
            f"{dt:g} s given, at least {need} needed"
        )


class Axis:
    """The time column: reference time, ``dt`` grid, strictly increasing, no gaps."""

    def __init__(self, problems: Problems, column: str, *, unique: bool, dt: float) -> None:
        self.problems = problems
        self.column = column
        self.unique = unique  # wide layout: every row is a new time
        self.dt = dt
        self.step = timedelta(seconds=dt)
        self.t0: datetime | None = None
        self.seen: dict[datetime, tuple[int, int]] = {}  # time -> (step, first line)
        self.last: tuple[datetime, int, int] | None = None  # latest new time, step, line
        self.bad = 0  # rows with an unreadable time since the latest new time
        self.dropped = 0  # rows not placed on the time axis

    @property
    def steps(self) -> int:
        return 0 if self.last is None else self.last[1] + 1

    def time(self, k: int) -> datetime:
        assert self.t0 is not None
        return self.t0 + k * self.step

    def skip(self) -> None:
        """A row whose time could not be read at all (wrong number of fields)."""
        self.bad += 1
        self.dropped += 1

    def place(self, cell: str, row: int) -> int | None:
        """The step index of a row's time, or None (a problem was recorded)."""
        k = self._place(cell, row)
        if k is None:
            self.dropped += 1
        return k

    def check_horizon(self, need: int) -> None:
        """A problem if fewer than ``need`` steps were given; not after a dropped row (it may
        have been a step)."""
        if self.t0 is not None and not self.dropped:
            check_horizon(self.steps, need, self.dt, self.problems)

    def _place(self, cell: str, row: int) -> int | None:
        t = parse_time(cell) if cell else None
        if t is None:
            msg = time_problem(cell) if cell else "missing time"
            self.problems.add(msg, row=row, column=self.column)
            self.bad += 1
            return None
        if self.t0 is None or self.last is None:
            self.t0, self.last, self.bad = t, (t, 0, row), 0
            self.seen[t] = (0, row)
            return 0
        known = self.seen.get(t)
        if known is not None:
            if not self.unique:
                return known[0]
            self._add(f"duplicate row: time {fmt_time(t)} is already on line {known[1]}", row)
            return None
        last_t, last_k, last_row = self.last
        if t < last_t:
            self._add(
                f"time {fmt_time(t)} is before {fmt_time(last_t)} (line {last_row}); "
                "times must be strictly increasing",
                row,
            )
            return None
        offset = t - self.t0
        if offset % self.step:
            self._add(
                f"time {fmt_time(t)} is not on the {self.dt:g} s grid: it is "
                f"{offset.total_seconds():g} s after the first time {fmt_time(self.t0)}",
                row,
            )
            return None
        k = offset // self.step
        self._check_gap(last_t, t, k - last_k - 1, row)
        self.seen[t] = (k, row)
        self.last, self.bad = (t, k, row), 0
        return k

    def _check_gap(self, last_t: datetime, t: datetime, missing: int, row: int) -> None:
        if missing > self.bad:  # a row with a bad time may be the missing step
            gap = fmt_time(last_t + self.step)
            if missing > 1:
                gap += f" to {fmt_time(t - self.step)}"
            self._add(
                f"{missing} missing time step{'' if missing == 1 else 's'} ({gap}) between "
                f"{fmt_time(last_t)} and {fmt_time(t)}",
                row,
            )

    def _add(self, msg: str, row: int) -> None:
        self.problems.add(msg, row=row, column=self.column)
