"""Paper-style result tables (Svensen et al., Tables 3-10) from a list of scenarios.

A report has two tables over the same columns (one column per scenario, the first column is the
reference, normally the perfect-forecast MPC):

- the CSO table: volume (m3) per structure (T1..T6, P7..P10), one row per receiving water of the
  network (Astlingen: River, Creek), Total, then the change against the reference in percent for
  each receiving water and the total (``R. %``, ``C. %``, ``Tot. %``; another water ``Name %``);
  positive = less overflow than the reference, empty for the reference column;
- the WWTP table: the volume sent to the treatment plant (``WWTP Vol.``) and its change in percent
  (``Imp. %``); positive = more water to the WWTP than the reference.

Renderers: Markdown (thousands separators, volumes as whole m3, percents with 4 decimals as in the
paper), CSV (plain numbers at full precision, one file holding both tables), HTML (a standalone
page, formatted as the Markdown) and JSON (scenarios with their parameters and KPIs, plus the
table rows). No simulation; the only I/O is :func:`write_family_results`, which writes the
renderings of a sweep's families to a directory, each file atomically (:func:`write_atomic`).
"""

from __future__ import annotations

import contextlib
import csv
import html
import io
import json
import math
import os
import re
import uuid
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from solver.controllers import CONTROLLERS
from solver.evaluation.extra import extra_tables
from solver.evaluation.kpi import KPIs, cso_percent_change, wwtp_percent_change
from solver.evaluation.tables import Row, RowKind, Scenario, ScenarioLike, Table
from solver.swmm import display_unit, to_display

RIVER_PCT, CREEK_PCT, TOTAL_PCT = "R. %", "C. %", "Tot. %"
WWTP_VOL, WWTP_PCT = "WWTP Vol.", "Imp. %"
CSO_CORNER = "Tank & Pipes"


def controller_label(controller: str) -> str:
    """The column label of a controller (the registry's, as the paper writes it)."""
    spec = CONTROLLERS.get(controller)
    return spec.label if spec is not None else controller


def less_overflow_pct(reference: float, value: float) -> float | None:
    """Change of an overflow volume against the reference, % (positive = less overflow).

    :func:`solver.evaluation.kpi.cso_percent_change`, with ``None`` where it is undefined (a zero
    reference with a non-zero value).
    """
    return _defined(cso_percent_change(value, reference))


def more_treated_pct(reference: float, value: float) -> float | None:
    """Change of the WWTP volume against the reference, % (positive = more to the WWTP)."""
    return _defined(wwtp_percent_change(value, reference))


def _defined(x: float) -> float | None:
    return None if math.isnan(x) else float(x)


@dataclass(frozen=True)
class Report:
    title: str
    scenarios: tuple[Scenario, ...]
    cso: Table
    wwtp: Table
    # the accounting beside them (solver/evaluation/extra.py): the volume balance, the spill counts
    # and the distance to the floor, each only where the scenarios carry it
    extra: tuple[Table, ...] = ()

    @property
    def tables(self) -> tuple[Table, ...]:
        return (self.cso, self.wwtp, *self.extra)

    def table(self, name: str) -> Table:
        for t in self.tables:
            if t.name == name:
                return t
        raise KeyError(f"no table {name!r} in the report")

    @property
    def reference(self) -> Scenario:
        return self.scenarios[0]

    def to_markdown(self) -> str:
        return to_markdown(self)

    def in_units(self, system: str) -> Report:
        """This report as a display in ``system`` shows it (:func:`in_display_units`)."""
        return in_display_units(self, system)

    def to_csv(self) -> str:
        return to_csv(self)

    def to_html(self, title: str) -> str:
        return to_html(self, title)

    def to_dict(self) -> dict[str, Any]:
        return {
            "title": self.title,
            "reference": self.reference.label,
            "scenarios": [s.to_dict() for s in self.scenarios],
            "tables": {t.name: t.to_dict() for t in self.tables},
        }

    def to_json(self, indent: int | None = 2) -> str:
        return json.dumps(self.to_dict(), indent=indent, allow_nan=False)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Report:
        return cls(
            title=d.get("title", ""),
            scenarios=tuple(Scenario.from_dict(s) for s in d["scenarios"]),
            cso=Table.from_dict(d["tables"]["cso"]),
            wwtp=Table.from_dict(d["tables"]["wwtp"]),
            extra=tuple(
                Table.from_dict(t) for k, t in d["tables"].items() if k not in ("cso", "wwtp")
            ),
        )

    @classmethod
    def from_json(cls, text: str) -> Report:
        return cls.from_dict(json.loads(text))


def _as_scenario(s: ScenarioLike) -> Scenario:
    if isinstance(s, Scenario):
        return s
    label, controller, kpis = s
    return Scenario(label=label, controller=controller, kpis=kpis)


def _structure_labels(scenarios: Iterable[Scenario]) -> list[str]:
    """Structure rows in first-seen order (the network's order: tanks, then pipe CSOs)."""
    seen: dict[str, None] = {}
    for s in scenarios:
        if s.kpis is not None:
            for label in s.kpis.cso:
                seen.setdefault(label, None)
    return list(seen)


def _receiving_waters(scenarios: Iterable[Scenario]) -> list[str]:
    """The receiving waters in first-seen order (the network's order)."""
    seen: dict[str, None] = {}
    for s in scenarios:
        if s.kpis is not None:
            for water in _by_receiving(s.kpis):
                seen.setdefault(water, None)
    return list(seen)


def _by_receiving(k: KPIs) -> Mapping[str, float]:
    """Overflow per receiving water; KPIs made without it: Astlingen's river and creek."""
    return k.by_receiving or {"river": k.river, "creek": k.creek}


def water_label(water: str) -> str:
    """A receiving water's row label: ``river`` -> ``River``."""
    return water[:1].upper() + water[1:]


def water_pct_label(water: str) -> str:
    """A receiving water's percent-row label: Astlingen's ``R. %``, ``C. %``, else ``Name %``."""
    return {"river": RIVER_PCT, "creek": CREEK_PCT}.get(water, f"{water_label(water)} %")


def build_report(
    scenarios: Sequence[ScenarioLike], title: str = "", floor: float | None = None
) -> Report:
    """Build the CSO and WWTP tables; ``scenarios[0]`` is the reference column. Beside them
    (:func:`solver.evaluation.extra.extra_tables`): the volume balance and the spill counts where
    the KPIs carry them, and with a ``floor`` (m3 of total CSO) each column's distance to it."""

    items = tuple(_as_scenario(s) for s in scenarios)
    if not items:
        raise ValueError("a report needs at least one scenario (the reference)")
    labels = [s.label for s in items]
    if len(set(labels)) != len(labels):
        raise ValueError(f"column labels must be unique, got {labels}")
    ref = items[0].kpis

    def volumes(get: Any) -> tuple[float | None, ...]:
        return tuple(None if s.kpis is None else float(get(s.kpis)) for s in items)

    def percents(get: Any, pct: Any) -> tuple[float | None, ...]:
        out: list[float | None] = [None]
        for s in items[1:]:
            if ref is None or s.kpis is None:
                out.append(None)
            else:
                out.append(pct(float(get(ref)), float(get(s.kpis))))
        return tuple(out)

    cso_rows: list[Row] = []
    for name in _structure_labels(items):
        cso_rows.append(Row(name, "volume", volumes(lambda k, n=name: k.cso.get(n, 0.0))))
    waters = _receiving_waters(items)
    for w in waters:
        get = lambda k, w=w: _by_receiving(k).get(w, 0.0)  # noqa: E731
        cso_rows.append(Row(water_label(w), "volume", volumes(get)))
    cso_rows.append(Row("Total", "volume", volumes(lambda k: k.total)))
    for w in waters:
        get = lambda k, w=w: _by_receiving(k).get(w, 0.0)  # noqa: E731
        cso_rows.append(Row(water_pct_label(w), "percent", percents(get, less_overflow_pct)))
    cso_rows.append(Row(TOTAL_PCT, "percent", percents(lambda k: k.total, less_overflow_pct)))
    wwtp_rows = [
        Row(WWTP_VOL, "volume", volumes(lambda k: k.wwtp)),
        Row(WWTP_PCT, "percent", percents(lambda k: k.wwtp, more_treated_pct)),
    ]
    columns = tuple(labels)
    cso = Table("cso", "CSO volume (m3)", CSO_CORNER, columns, tuple(cso_rows))
    wwtp = Table("wwtp", "Volume to the WWTP (m3)", "", columns, tuple(wwtp_rows))
    extra = extra_tables(items, floor)
    return Report(title=title, scenarios=items, cso=cso, wwtp=wwtp, extra=extra)


def in_display_units(report: Report, system: str) -> Report:
    """``report`` for display in ``system`` (a network's ``display_units``): ``si`` as it is;
    ``us`` with every volume row in ft3 and the units in the titles (m3, m3/s) those of the
    display (ft3, cfs). Percentages, counts and hours have no unit. The KPIs stay SI."""
    if system == "si":
        return report
    vol, flow = display_unit("volume", system), display_unit("flow", system)

    def title(text: str) -> str:
        text = re.sub(
            r"([0-9.]+) m3/s",
            lambda m: f"{to_display(float(m.group(1)), 'flow', system):.3g} {flow}",
            text,
        )
        return text.replace("(m3)", f"({vol})")

    def table(t: Table) -> Table:
        rows = tuple(
            Row(
                r.label,
                r.kind,
                tuple(None if v is None else to_display(v, "volume", system) for v in r.values),
            )
            if r.kind == "volume"
            else r
            for r in t.rows
        )
        return Table(t.name, title(t.title), t.corner, t.columns, rows)

    return Report(
        title=report.title,
        scenarios=report.scenarios,
        cso=table(report.cso),
        wwtp=table(report.wwtp),
        extra=tuple(table(t) for t in report.extra),
    )


# --- rendering ---------------------------------------------------------------------------------


def format_volume(v: float | None) -> str:
    return "n/a" if v is None else f"{int(round(v)):,}"


def format_percent(v: float | None) -> str:
    return "n/a" if v is None else f"{v:.4f}"


def format_count(v: float | None) -> str:
    return "n/a" if v is None else f"{int(round(v)):,}"


def format_hours(v: float | None) -> str:
    return "n/a" if v is None else f"{v:,.1f}"


def format_pct(v: float | None) -> str:
    return "n/a" if v is None else f"{v:.3f}"


def formatter(kind: RowKind) -> Any:
    """The cell format of a row kind (Markdown and HTML)."""
    return {
        "volume": format_volume,
        "percent": format_percent,
        "pct": format_pct,
        "count": format_count,
        "hours": format_hours,
    }[kind]


def _md_escape(text: str) -> str:
    return text.replace("|", "\\|")


def _markdown_table(table: Table, scenarios: Sequence[Scenario]) -> list[str]:
    header = [table.corner] + list(table.columns)
    lines = [
        "| " + " | ".join(_md_escape(h) for h in header) + " |",
        "|" + "|".join([":---"] + ["---:"] * len(table.columns)) + "|",
    ]
    single = len(table.columns) == 1
    for row in table.rows:
        if row.kind == "percent" and single:
            continue  # a lone reference column has no changes to show
        cells = [_md_escape(row.label)]
        for j, v in enumerate(row.values):
            if row.kind == "percent":
                cells.append("" if j == 0 else format_percent(v))
            else:
                cells.append("failed" if not scenarios[j].ok else formatter(row.kind)(v))
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def to_markdown(report: Report, heading_level: int = 3) -> str:
    """Both tables as Markdown, with a note under them for every failed scenario."""
    h = "#" * heading_level
    out: list[str] = []
    if report.title:
        out += [f"{h} {report.title}", ""]
    for table in report.tables:
        out += [f"**{table.title}**", ""]
        out += _markdown_table(table, report.scenarios)
        out.append("")
    failed = [s for s in report.scenarios if not s.ok]
    if failed:
        out += [f"- {s.label}: failed ({s.error or 'no result'})" for s in failed]
        out.append("")
    if len(report.scenarios) > 1:
        out.append(
            f"Percentages against {report.reference.label}: positive = less overflow, "
            "more to the WWTP."
        )
        out.append("")
    return "\n".join(out)


def _csv_number(v: float | None) -> str:
    return "" if v is None else repr(float(v))


def to_csv(report: Report) -> str:
    """One CSV for both tables: ``table,row,<column labels...>``; empty cell = no value."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["table", "row", *report.cso.columns])
    for table in report.tables:
        for row in table.rows:
            w.writerow([table.name, row.label, *(_csv_number(v) for v in row.values)])
    return buf.getvalue()


def to_html(report: Report, title: str) -> str:
    """Both tables as a standalone HTML page (thousands separators, percents as the paper)."""
    parts = [
        "<!doctype html><html><head><meta charset='utf-8'>",
        f"<title>{html.escape(title)}</title>",
        "<style>body{font-family:sans-serif}table{border-collapse:collapse;margin:1em 0}"
        "td,th{border:1px solid #999;padding:2px 8px;text-align:right}"
        "th:first-child,td:first-child{text-align:left}</style></head><body>",
        f"<h1>{html.escape(title)}</h1>",
    ]
    for table in report.tables:
        parts.append(f"<h2>{html.escape(table.title)}</h2><table><tr>")
        parts.append(f"<th>{html.escape(table.corner)}</th>")
        parts += [f"<th>{html.escape(c)}</th>" for c in table.columns]
        parts.append("</tr>")
        for row in table.rows:
            fmt = formatter(row.kind)
            cells = "".join(f"<td>{fmt(v)}</td>" for v in row.values)
            parts.append(f"<tr><td>{html.escape(row.label)}</td>{cells}</tr>")
        parts.append("</table>")
    parts.append("</body></html>")
    return "\n".join(parts)


def parse_csv(text: str) -> dict[str, dict[str, list[float | None]]]:
    """Read :func:`to_csv` output back: ``{table: {row: [value per column]}}``."""
    reader = csv.reader(io.StringIO(text))
    header = next(reader)
    n = len(header) - 2
    out: dict[str, dict[str, list[float | None]]] = {}
    for rec in reader:
        if not rec:
            continue
        values = [None if c == "" else float(c) for c in rec[2 : 2 + n]]
        out.setdefault(rec[0], {})[rec[1]] = values
    return out


# --- files -------------------------------------------------------------------------------------


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file in the same folder and a rename, so
    ``path`` is either its old content or the whole new one, never a part (an interrupted
    write leaves no ``path``)."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        with tmp.open("x", encoding="utf-8") as f:  # the umask's permissions, as write_text
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


def write_family_results(
    reports: Mapping[str, Report], out: Path, combined: str | None = None
) -> list[Path]:
    """``<family>.md/.csv/.json`` per family (``reports``: family name -> its report), and
    ``<combined>.md/.json`` over all of them; returns the files written, in that order. Each
    file is written atomically (:func:`write_atomic`)."""
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    for name, report in reports.items():
        for suffix, text in (
            (".md", report.to_markdown()),
            (".csv", report.to_csv()),
            (".json", json.dumps({"family": name, **report.to_dict()}, indent=2) + "\n"),
        ):
            path = out / f"{name}{suffix}"
            write_atomic(path, text)
            written.append(path)
    if combined is not None:
        md = out / f"{combined}.md"
        write_atomic(md, "\n".join(r.to_markdown() for r in reports.values()))
        js = out / f"{combined}.json"
        data = {"family": combined, "families": {n: r.to_dict() for n, r in reports.items()}}
        write_atomic(js, json.dumps(data, indent=2) + "\n")
        written += [md, js]
    return written
