"""The report's parts: a column (:class:`Scenario`: a label, the controller, its KPIs), a row and
a table of the paper-style report, each with its dict form (``to_dict``, ``from_dict``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

from solver.evaluation.kpi import KPIs

#: ``volume`` (m3), ``percent`` (change against the reference column: empty there), ``pct``
#: (a plain percentage, every column), ``count`` (whole numbers), ``hours``.
RowKind = Literal["volume", "percent", "pct", "count", "hours"]


@dataclass(frozen=True)
class Scenario:
    """One column: a label, the controller and its KPIs (``None`` when the run failed)."""

    label: str
    controller: str
    kpis: KPIs | None
    params: dict[str, Any] = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)
    error: str | None = None

    @property
    def ok(self) -> bool:
        return self.kpis is not None

    def to_dict(self) -> dict[str, Any]:
        return {
            "label": self.label,
            "controller": self.controller,
            "params": dict(self.params),
            "kpis": self.kpis.to_dict() if self.kpis is not None else None,
            "timings": dict(self.timings),
            "error": self.error,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Scenario:
        kpis = d.get("kpis")
        return cls(
            label=d["label"],
            controller=d["controller"],
            kpis=KPIs.from_dict(kpis) if kpis is not None else None,
            params=dict(d.get("params") or {}),
            timings=dict(d.get("timings") or {}),
            error=d.get("error"),
        )


ScenarioLike = Scenario | tuple[str, str, KPIs | None]


@dataclass(frozen=True)
class Row:
    label: str
    kind: RowKind
    values: tuple[float | None, ...]

    def to_dict(self) -> dict[str, Any]:
        return {"label": self.label, "kind": self.kind, "values": list(self.values)}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Row:
        values = tuple(None if v is None else float(v) for v in d["values"])
        return cls(d["label"], d["kind"], values)


@dataclass(frozen=True)
class Table:
    name: str  # "cso" | "wwtp"
    title: str
    corner: str  # text of the header's first cell
    columns: tuple[str, ...]
    rows: tuple[Row, ...]

    def row(self, label: str) -> Row:
        for r in self.rows:
            if r.label == label:
                return r
        raise KeyError(f"no row {label!r} in table {self.name!r}")

    def value(self, row: str, column: str | int) -> float | None:
        j = column if isinstance(column, int) else self.columns.index(column)
        return self.row(row).values[j]

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "title": self.title,
            "corner": self.corner,
            "columns": list(self.columns),
            "rows": [r.to_dict() for r in self.rows],
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Table:
        return cls(
            name=d["name"],
            title=d["title"],
            corner=d.get("corner", ""),
            columns=tuple(d["columns"]),
            rows=tuple(Row.from_dict(r) for r in d["rows"]),
        )
