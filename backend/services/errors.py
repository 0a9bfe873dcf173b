"""Domain errors of the services. ``backend.app`` maps them to HTTP answers once:
:class:`NotFound` 404, :class:`Conflict` 409, :class:`Invalid` 422 (FastAPI's validation shape,
each problem naming its field, row or column)."""

from __future__ import annotations

from typing import Any


class ServiceError(Exception):
    """Base of the errors a service raises; ``message`` is what the caller is told."""

    def __init__(self, message: str) -> None:
        super().__init__(message)
        self.message = message


class NotFound(ServiceError):
    """A row the request names does not exist."""


class Conflict(ServiceError):
    """The request does not fit the row's present state (a finished job cannot be cancelled)."""


class Invalid(ServiceError):
    """The request (or a file in it) cannot be used; ``problems`` say where and why.

    ``Invalid(field, message)`` is one problem with a field; :meth:`of` takes many (an upload's
    rows and columns). ``where`` is the first element of each problem's ``loc``.
    """

    def __init__(self, field: str | None, message: str) -> None:
        super().__init__(message)
        self.field = field
        self.where = "body"
        self.problems: list[dict[str, Any]] = [{"msg": message, "field": field}]

    @classmethod
    def of(cls, problems: list[dict[str, Any]], where: str, message: str) -> Invalid:
        """Several problems (dicts with ``msg`` and optional ``row``, ``column``, ``field``)."""
        err = cls(None, message)
        err.problems = list(problems)
        err.where = where
        return err

    def detail(self) -> list[dict[str, Any]]:
        """The problems in FastAPI's shape (``loc``, ``msg``, ``type``) plus row, column, field."""
        out = []
        for p in self.problems:
            loc: list[str | int] = [self.where]
            if p.get("row") is not None:
                loc += ["row", int(p["row"])]
            if p.get("column") is not None:
                loc += ["column", str(p["column"])]
            if p.get("field"):
                loc += [str(p["field"])]
            out.append(
                {
                    "loc": loc,
                    "msg": p["msg"],
                    "type": "value_error",
                    "row": p.get("row"),
                    "column": p.get("column"),
                    "field": p.get("field"),
                }
            )
        return out
