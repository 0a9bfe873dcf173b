"""Ingestion outcomes as they are stored and shown (``GET /api/v1/ingestions``, ``ccmpc ingest``).

An ingested file is somebody else's text: an outcome never repeats more of it than a problem's
row, column and field and a short, escaped excerpt. Every row goes through :func:`record` when
it is stored and through :func:`shown` when it is read (rows stored before these bounds too):

- ``location``: a URL without its user info and query values (``***``); a path with its
  control characters escaped;
- ``problems``: at most :data:`KEPT_PROBLEMS`, each only ``msg``, ``row``, ``column`` and
  ``field``; every quoted text in a message cut to :data:`EXCERPT_CHARS`, the message to
  :data:`MESSAGE_CHARS`, the column and field to excerpts;
- ``detail``: the same for its quoted text, at most :data:`DETAIL_CHARS`.

Escaped: control and format characters (newlines, terminal escapes, bidirectional overrides)
as Python writes them (``\\n``, ``\\x1b``, ``\\u202e``).
"""

from __future__ import annotations

import re
from typing import Any

from sqlalchemy.orm import Session

from backend.config.transport import redact_url
from storage import repository as repo
from storage.models import Ingestion

EXCERPT_CHARS = 32  # of one quoted text of the file, or of a column name
FIELD_CHARS = 64  # a JSON or XML path
MESSAGE_CHARS = 240  # one problem's message
DETAIL_CHARS = 1000  # an outcome's detail
KEPT_PROBLEMS = 20  # the parsers stop at 20 (solver.formats.MAX_PROBLEMS)

# a quoted text as repr() writes it, not an apostrophe inside a word
_QUOTED = re.compile(r"""(?<!\w)(?:'(?:[^'\\]|\\.)*'|"(?:[^"\\]|\\.)*")(?!\w)""")


def escape(text: str) -> str:
    """``text`` with every character that is not printable escaped (``\\n``, ``\\x1b``)."""
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() else c.encode("unicode_escape").decode() for c in text)


def cut(text: str, limit: int) -> str:
    return text if len(text) <= limit else text[: max(limit - 3, 0)] + "..."


def excerpt(value: object, limit: int = EXCERPT_CHARS) -> str:
    """A short, escaped excerpt of the file's text ``value``."""
    return cut(escape(str(value)), limit)


def bound_message(text: object, limit: int = MESSAGE_CHARS) -> str:
    """A message with each quoted text cut to an excerpt, escaped, at most ``limit`` long."""

    def short(m: re.Match[str]) -> str:
        quoted = m.group(0)
        inner = quoted[1:-1]
        return (
            quoted
            if len(inner) <= EXCERPT_CHARS
            else f"{quoted[0]}{cut(inner, EXCERPT_CHARS)}{quoted[0]}"
        )

    return cut(escape(_QUOTED.sub(short, str(text))), limit)


def bound_problems(problems: list[Any] | None) -> list[dict[str, Any]]:
    """At most :data:`KEPT_PROBLEMS` problems, each its row, column, field and a bounded message."""
    items = list(problems or [])
    out = []
    for p in items[:KEPT_PROBLEMS]:
        p = p if isinstance(p, dict) else {"msg": p}
        row = p.get("row")
        out.append(
            {
                "msg": bound_message(p.get("msg", "")),
                "row": row if isinstance(row, int) and not isinstance(row, bool) else None,
                "column": None if p.get("column") is None else excerpt(p["column"]),
                "field": None if p.get("field") is None else excerpt(p["field"], FIELD_CHARS),
            }
        )
    if len(items) > KEPT_PROBLEMS:
        out.append(
            {
                "msg": f"and {len(items) - KEPT_PROBLEMS} more problems (not kept)",
                "row": None,
                "column": None,
                "field": None,
            }
        )
    return out


def shown_location(location: str) -> str:
    """A URL redacted (no user info, no query values), a path escaped."""
    return escape(redact_url(location))


def record(
    session: Session,
    *,
    source: str,
    location: str,
    status: str,
    detail: str,
    problems: list[Any] | None = None,
    forecast_id: int | None = None,
    plan_id: int | None = None,
) -> Ingestion:
    """Store one outcome, bounded and redacted (the caller commits)."""
    return repo.add_ingestion(
        session,
        source=source,
        location=shown_location(location),
        status=status,
        detail=bound_message(detail, DETAIL_CHARS),
        problems=bound_problems(problems),
        forecast_id=forecast_id,
        plan_id=plan_id,
    )


def shown(row: Ingestion) -> dict[str, Any]:
    """The outcome as an API answer shows it (the bounds again: rows stored before them)."""
    return {
        "id": row.id,
        "created_at": row.created_at,
        "source": row.source,
        "location": shown_location(row.location),
        "status": row.status,
        "detail": bound_message(row.detail, DETAIL_CHARS),
        "problems": bound_problems(row.problems),
        "forecast_id": row.forecast_id,
        "plan_id": row.plan_id,
    }
