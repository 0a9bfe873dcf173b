"""What is wrong with an upload: :class:`Problem`, :class:`UploadError` and the collector."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

MAX_PROBLEMS = 20  # problems collected before giving up


@dataclass(frozen=True)
class Problem:
    """One thing wrong with an upload, and where."""

    msg: str
    row: int | None = None  # 1-based line number in the CSV file (header is line 1)
    column: str | None = None  # CSV column name
    field: str | None = None  # JSON path like "inflows.w3.mean[5]" or "reference_time"

    def to_dict(self) -> dict[str, Any]:
        return {"msg": self.msg, "row": self.row, "column": self.column, "field": self.field}

    def __str__(self) -> str:
        where = []
        if self.row is not None:
            where.append(f"line {self.row}")
        if self.column is not None:
            where.append(f"column {self.column!r}")
        if self.field is not None:
            where.append(f"field {self.field!r}")
        return f"{', '.join(where)}: {self.msg}" if where else self.msg


class UploadError(ValueError):
    """The upload was rejected; ``problems`` (at least one) say why."""

    problems: list[Problem]
    truncated: bool  # more problems than MAX_PROBLEMS: the rest were not collected

    def __init__(self, problems: Sequence[Problem], truncated: bool = False) -> None:
        if not problems:
            raise ValueError("an UploadError needs at least one problem")
        self.problems = list(problems)
        self.truncated = truncated
        super().__init__(self._summary())

    def __reduce__(self) -> tuple[Any, ...]:
        return (type(self), (self.problems, self.truncated))

    def _summary(self, shown: int = 3) -> str:
        n = len(self.problems)
        count = f"{n}{'+' if self.truncated else ''} problem{'' if n == 1 else 's'}"
        text = "; ".join(str(p) for p in self.problems[:shown])
        if n > shown:
            text += f"; and {n - shown}{'+' if self.truncated else ''} more"
        return f"upload rejected ({count}): {text}"


class Full(Exception):
    """Raised when more than MAX_PROBLEMS problems were found: stop looking."""


class Problems:
    """The problems found so far; :meth:`add` raises :class:`Full` past MAX_PROBLEMS."""

    def __init__(self) -> None:
        self.items: list[Problem] = []
        self.truncated = False

    def add(
        self,
        msg: str,
        *,
        row: int | None = None,
        column: str | None = None,
        field: str | None = None,
    ) -> None:
        if len(self.items) >= MAX_PROBLEMS:
            self.truncated = True
            raise Full
        self.items.append(Problem(msg, row=row, column=column, field=field))

    def __bool__(self) -> bool:
        return bool(self.items)

    def error(self) -> UploadError:
        if not self.items:  # cannot happen: every early exit records a problem first
            self.items.append(Problem("the upload could not be parsed"))
        return UploadError(self.items, self.truncated)


def short(value: object, limit: int = 40) -> str:
    """``repr(value)``, cut to ``limit`` characters for a message."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."
