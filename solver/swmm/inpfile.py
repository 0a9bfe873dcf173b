"""A SWMM 5 .inp read into typed objects, with the line of every row (for messages).

Every number is SI as read (:mod:`solver.swmm.units` converts the rows of a model in other
units). Only the sections a network description needs are interpreted: options, rain gauges,
subcatchments, nodes (junctions, outfalls, dividers, storage), links (conduits, orifices, weirs,
pumps, outlets), cross-sections, curves, time series, controls, dry-weather and direct inflows.
A row that a section cannot read raises :class:`InpParseError` naming the file, line and field.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import TypedDict

from solver.swmm.inp import InpText, inp_text
from solver.swmm.units import DEFAULT_FLOW_UNITS, US_UNITS, ModelUnits, model_units, si_section

_SECTION = re.compile(r"^\s*\[([^\]]+)\]")


class InpParseError(ValueError):
    """A row of a .inp that cannot be read; the message names the file and line."""

    def __init__(self, path: Path, line: int, message: str) -> None:
        self.path, self.line = path, line
        super().__init__(f"{path.name}:{line}: {message}")


@dataclass(frozen=True)
class Row:
    """One data row of a section: its tokens and its 1-based line in the file."""

    tokens: tuple[str, ...]
    line: int


class LinkKind(StrEnum):
    CONDUIT = "conduit"
    ORIFICE = "orifice"
    WEIR = "weir"
    PUMP = "pump"
    OUTLET = "outlet"


class NodeKind(StrEnum):
    JUNCTION = "junction"
    OUTFALL = "outfall"
    DIVIDER = "divider"
    STORAGE = "storage"


@dataclass(frozen=True)
class Node:
    name: str
    kind: NodeKind
    invert: float  # invert elevation
    max_depth: float
    line: int


@dataclass(frozen=True)
class Storage:
    """A storage node with its area curve: ``area(depth)`` and ``volume(depth)``."""

    name: str
    max_depth: float
    shape: str  # TABULAR | FUNCTIONAL | CYLINDRICAL | ...
    curve: str | None  # TABULAR: the curve's name
    params: tuple[float, ...]  # FUNCTIONAL: (a1, a2, a0), area = a0 + a1 * depth ** a2
    points: tuple[tuple[float, float], ...]  # TABULAR: (depth, area)
    line: int

    def area(self, depth: float) -> float:
        if self.shape == "FUNCTIONAL":
            a1, a2, a0 = self.params
            return a0 + a1 * depth**a2
        if self.shape == "TABULAR":
            return _interp(self.points, depth)
        raise ValueError(f"storage shape {self.shape} has no area curve here")

    def volume(self, depth: float | None = None) -> float:
        """Volume below ``depth`` (default: full), integrating the area curve."""
        y = self.max_depth if depth is None else depth
        if self.shape == "FUNCTIONAL":
            a1, a2, a0 = self.params
            return a0 * y + a1 / (a2 + 1.0) * y ** (a2 + 1.0)
        n = 200
        h = y / n
        return sum(0.5 * h * (self.area(i * h) + self.area((i + 1) * h)) for i in range(n))

    @property
    def constant_area(self) -> bool:
        if self.shape == "FUNCTIONAL":
            return self.params[0] == 0.0 or self.params[1] == 0.0
        return len({a for _, a in self.points}) == 1


def _interp(points: tuple[tuple[float, float], ...], x: float) -> float:
    """SWMM's table lookup: linear inside, extrapolated from the end segments outside."""
    if len(points) == 1:
        return points[0][1]
    for (x0, y0), (x1, y1) in zip(points[:-1], points[1:], strict=True):
        if x <= x1 or (x1, y1) == points[-1]:
            return y0 if x1 == x0 else y0 + (y1 - y0) * (x - x0) / (x1 - x0)
    return points[-1][1]


@dataclass(frozen=True)
class Link:
    name: str
    kind: LinkKind
    src: str
    dst: str
    line: int
    length: float = 0.0  # conduits
    roughness: float = 0.0  # conduits (Manning n)
    in_offset: float | None = None  # conduits; None when given as "*"
    out_offset: float | None = None
    max_flow: float = 0.0  # conduits: 0 = no limit
    subtype: str = ""  # orifice SIDE/BOTTOM, weir TRANSVERSE/..., pump curve, outlet curve type
    crest: float = 0.0  # orifice offset / weir crest height / outlet offset
    coefficient: float = 0.0  # orifice Cd / weir Cd
    extra: tuple[str, ...] = ()  # the remaining tokens of the row


@dataclass(frozen=True)
class XSection:
    link: str
    shape: str
    geom: tuple[float, ...]  # geom1..geom4 (zeros when absent or not numeric)
    barrels: int
    line: int


@dataclass(frozen=True)
class RainGauge:
    name: str
    source: str  # TIMESERIES | FILE
    series: str  # the time series name, or the file name
    line: int


@dataclass(frozen=True)
class Subcatchment:
    name: str
    gauge: str
    outlet: str  # a node or another subcatchment
    area: float
    line: int


@dataclass
class InpModel:
    """The parts of a SWMM model a network description is drafted from."""

    path: Path
    options: dict[str, str] = field(default_factory=dict)
    nodes: dict[str, Node] = field(default_factory=dict)
    storage: dict[str, Storage] = field(default_factory=dict)
    links: dict[str, Link] = field(default_factory=dict)
    xsections: dict[str, XSection] = field(default_factory=dict)
    gauges: dict[str, RainGauge] = field(default_factory=dict)
    subcatchments: dict[str, Subcatchment] = field(default_factory=dict)
    timeseries: dict[str, int] = field(default_factory=dict)  # name -> number of rows
    controlled_links: dict[str, int] = field(default_factory=dict)  # link -> line of its rule
    dwf_nodes: set[str] = field(default_factory=set)  # dry-weather or direct inflows
    curves: dict[str, list[tuple[float, float]]] = field(default_factory=dict)

    @property
    def flow_units(self) -> str:
        """FLOW_UNITS of [OPTIONS]; SWMM's own default, CFS, where the model gives none."""
        return self.options.get("FLOW_UNITS", DEFAULT_FLOW_UNITS).upper()

    @property
    def units(self) -> ModelUnits:
        """The model's units (its numbers here are SI already: these are what it was in)."""
        return ModelUnits(self.flow_units)

    @property
    def us_units(self) -> bool:
        """US customary units (ft, ft3, cfs): what SWMM assumes for CFS, GPM and MGD flows."""
        return self.flow_units in US_UNITS

    @property
    def outfalls(self) -> list[str]:
        return [n for n, node in self.nodes.items() if node.kind is NodeKind.OUTFALL]

    def links_from(self, node: str) -> list[Link]:
        return [lk for lk in self.links.values() if lk.src == node]

    def links_to(self, node: str) -> list[Link]:
        return [lk for lk in self.links.values() if lk.dst == node]


def _text(path: Path) -> InpText:
    try:
        text = inp_text(path)
    except OSError as exc:
        raise InpParseError(path, 0, f"cannot read the file ({exc.strerror})") from exc
    if text.orphan is not None:
        raise InpParseError(path, text.orphan, "data before the first [SECTION] header")
    if not text.sections:
        raise InpParseError(path, 1, "no [SECTION] headers: not a SWMM .inp file")
    return text


def _rows(text: InpText, section: str, units: ModelUnits | None = None) -> list[Row]:
    """The rows of ``section``; with ``units``, their numbers converted to SI."""
    rows = [(_split(body), line) for line, body in text.bodies(section)]
    if units is not None and not units.identity:
        si = si_section(section, [toks for toks, _ in rows], units)
        rows = [(toks, line) for toks, (_, line) in zip(si, rows, strict=True)]
    return [Row(tuple(toks), line) for toks, line in rows]


def read_rows(path: Path) -> dict[str, list[Row]]:
    """``{SECTION: [Row, ...]}`` with comments and blank lines removed, lines kept, numbers
    in SI."""
    text = _text(path)
    units = _units(path, text)
    return {section: _rows(text, section, units) for section in text.sections}


def _units(path: Path, text: InpText) -> ModelUnits:
    """The model's units; an unknown FLOW_UNITS is an :class:`InpParseError` at its line."""
    options = _rows(text, "OPTIONS")
    try:
        return model_units({"OPTIONS": [list(r.tokens) for r in options]})
    except ValueError as exc:
        line = next((r.line for r in options if r.tokens[0].upper() == "FLOW_UNITS"), 0)
        raise InpParseError(path, line, f"[OPTIONS] FLOW_UNITS: {exc}") from None


class _Rows(Mapping[str, list[Row]]):
    """The rows of a section, split when it is first asked for (most of a .inp is time series,
    which :func:`read_inp` only counts)."""

    def __init__(self, text: InpText, units: ModelUnits | None = None) -> None:
        self.text, self.units = text, units
        self._done: dict[str, list[Row]] = {}

    def __getitem__(self, section: str) -> list[Row]:
        if section not in self.text.sections:
            raise KeyError(section)
        if section not in self._done:
            self._done[section] = _rows(self.text, section, self.units)
        return self._done[section]

    def __iter__(self) -> Iterator[str]:
        return iter(self.text.sections)

    def __len__(self) -> int:
        return len(self.text.sections)


def _split(body: str) -> list[str]:
    """Tokens, with double-quoted strings (SWMM allows them, e.g. "" patterns) kept whole."""
    if '"' not in body:
        return body.split()
    return [t.strip('"') if t.startswith('"') else t for t in re.findall(r'"[^"]*"|\S+', body)]


class _RowReader:
    """Reads typed fields of one row, raising :class:`InpParseError` with the row's line."""

    def __init__(self, path: Path, section: str, row: Row) -> None:
        self.path, self.section, self.row = path, section, row

    def need(self, n: int, what: str) -> None:
        if len(self.row.tokens) < n:
            raise InpParseError(
                self.path,
                self.row.line,
                f"[{self.section}] needs {n} fields ({what}), found {len(self.row.tokens)}",
            )

    def num(self, i: int, what: str, default: float | None = None) -> float:
        if i >= len(self.row.tokens):
            if default is None:
                self.need(i + 1, what)
            return float(default or 0.0)
        try:
            return float(self.row.tokens[i])
        except ValueError:
            raise InpParseError(
                self.path,
                self.row.line,
                f"[{self.section}] {what} must be a number, not {self.row.tokens[i]!r}",
            ) from None

    def opt_num(self, i: int) -> float | None:
        tok = self.row.tokens[i] if i < len(self.row.tokens) else "0"
        if tok == "*":
            return None
        return self.num(i, f"field {i + 1}")


def read_inp(path: str | Path) -> InpModel:
    """Read ``path`` into an :class:`InpModel`; raises :class:`InpParseError` with the line."""
    path = Path(path)
    text = _text(path)
    model = InpModel(path=path)
    for row in _Rows(text).get("OPTIONS", []):
        if len(row.tokens) >= 2:
            model.options[row.tokens[0].upper()] = row.tokens[1]
    units = _units(path, text)
    sections = _Rows(text, units)  # every number SI from here on
    _read_curves(path, sections, model)
    _count_series(text, model.timeseries)
    _read_nodes(path, sections, model)
    _read_links(path, sections, model)
    _read_rest(path, sections, model)
    _check_references(model)
    return model


def _count_series(text: InpText, counts: dict[str, int]) -> None:
    """The rows of each time series (its name is a row's first token), by runs of rows."""
    bodies = text.bodies("TIMESERIES")
    for name, start, stop in text.runs("TIMESERIES"):
        if text.quoted and any('"' in b for _, b in bodies[start:stop]):  # quotes: row by row
            for _, body in bodies[start:stop]:
                first = _split(body)[0]
                counts[first] = counts.get(first, 0) + 1
        else:
            counts[name] = counts.get(name, 0) + stop - start


def _read_curves(path: Path, sections: Mapping[str, list[Row]], model: InpModel) -> None:
    for row in sections.get("CURVES", []):
        r = _RowReader(path, "CURVES", row)
        r.need(3, "name, x, y")
        toks = row.tokens[1:]
        if toks and not _is_number(toks[0]):
            toks = toks[1:]  # the curve type, on a curve's first row
        if len(toks) % 2:
            raise InpParseError(path, row.line, "[CURVES] x and y values must come in pairs")
        pairs = _RowReader(path, "CURVES", Row(tuple(toks), row.line))
        pts = model.curves.setdefault(row.tokens[0], [])
        for i in range(0, len(toks), 2):
            pts.append((pairs.num(i, "x value"), pairs.num(i + 1, "y value")))


def _read_nodes(path: Path, sections: Mapping[str, list[Row]], model: InpModel) -> None:
    kinds = {
        "JUNCTIONS": NodeKind.JUNCTION,
        "OUTFALLS": NodeKind.OUTFALL,
        "DIVIDERS": NodeKind.DIVIDER,
        "STORAGE": NodeKind.STORAGE,
    }
    for sec, kind in kinds.items():
        for row in sections.get(sec, []):
            r = _RowReader(path, sec, row)
            r.need(2, "name, invert elevation")
            name = row.tokens[0]
            if name in model.nodes:
                raise InpParseError(path, row.line, f"node {name!r} defined twice")
            depth = r.num(2, "max depth", 0.0) if kind is not NodeKind.OUTFALL else 0.0
            if kind is NodeKind.DIVIDER:
                depth = 0.0
            model.nodes[name] = Node(name, kind, r.num(1, "invert elevation"), depth, row.line)
            if kind is NodeKind.STORAGE:
                model.storage[name] = _read_storage(path, row, model.curves)


def _read_storage(path: Path, row: Row, curves: dict[str, list[tuple[float, float]]]) -> Storage:
    r = _RowReader(path, "STORAGE", row)
    r.need(5, "name, elevation, max depth, initial depth, shape")
    name, shape = row.tokens[0], row.tokens[4].upper()
    max_depth = r.num(2, "max depth")
    if shape == "TABULAR":
        r.need(6, "the storage curve's name")
        curve = row.tokens[5]
        if curve not in curves:
            raise InpParseError(path, row.line, f"storage curve {curve!r} not in [CURVES]")
        pts = tuple(sorted(curves[curve]))
        return Storage(name, max_depth, shape, curve, (), pts, row.line)
    if shape == "FUNCTIONAL":
        params = (r.num(5, "A1"), r.num(6, "A2"), r.num(7, "A0"))
        return Storage(name, max_depth, shape, None, params, (), row.line)
    # SWMM 5.2 shapes (CYLINDRICAL, CONICAL, PARABOLOID, PYRAMIDAL): kept, not interpreted
    other = tuple(r.num(i, f"shape parameter {i - 4}", 0.0) for i in range(5, 8))
    return Storage(name, max_depth, shape, None, other, (), row.line)


def _read_links(path: Path, sections: Mapping[str, list[Row]], model: InpModel) -> None:
    readers: dict[str, tuple[LinkKind, Callable[[_RowReader, Row], _LinkFields]]] = {
        "CONDUITS": (LinkKind.CONDUIT, _conduit_fields),
        "ORIFICES": (LinkKind.ORIFICE, _orifice_fields),
        "WEIRS": (LinkKind.WEIR, _weir_fields),
        "PUMPS": (LinkKind.PUMP, _pump_fields),
        "OUTLETS": (LinkKind.OUTLET, _outlet_fields),
    }
    for sec, (kind, fields) in readers.items():
        for row in sections.get(sec, []):
            r = _RowReader(path, sec, row)
            r.need(3, "name, from node, to node")
            name = row.tokens[0]
            if name in model.links:
                raise InpParseError(path, row.line, f"link {name!r} defined twice")
            model.links[name] = Link(
                name, kind, row.tokens[1], row.tokens[2], row.line, **fields(r, row)
            )
    for row in sections.get("XSECTIONS", []):
        r = _RowReader(path, "XSECTIONS", row)
        r.need(2, "link, shape")
        shape = row.tokens[1].upper()
        geom = tuple(
            float(t) if _is_number(t) else 0.0 for t in (list(row.tokens[2:6]) + ["0"] * 4)[:4]
        )
        barrels = int(r.num(6, "barrels", 1.0)) if shape not in ("IRREGULAR", "STREET") else 1
        model.xsections[row.tokens[0]] = XSection(row.tokens[0], shape, geom, barrels, row.line)


class _LinkFields(TypedDict, total=False):
    length: float
    roughness: float
    in_offset: float | None
    out_offset: float | None
    max_flow: float
    subtype: str
    crest: float
    coefficient: float
    extra: tuple[str, ...]


def _conduit_fields(r: _RowReader, row: Row) -> _LinkFields:
    r.need(7, "name, from, to, length, roughness, in offset, out offset")
    return {
        "length": r.num(3, "length"),
        "roughness": r.num(4, "roughness"),
        "in_offset": r.opt_num(5),
        "out_offset": r.opt_num(6),
        "max_flow": r.num(8, "max flow", 0.0),
    }


def _orifice_fields(r: _RowReader, row: Row) -> _LinkFields:
    r.need(6, "name, from, to, type, offset, discharge coefficient")
    return {
        "subtype": row.tokens[3].upper(),
        "crest": r.opt_num(4) or 0.0,
        "coefficient": r.num(5, "discharge coefficient"),
        "extra": row.tokens[6:],
    }


def _weir_fields(r: _RowReader, row: Row) -> _LinkFields:
    r.need(6, "name, from, to, type, crest height, discharge coefficient")
    return {
        "subtype": row.tokens[3].upper(),
        "crest": r.opt_num(4) or 0.0,
        "coefficient": r.num(5, "discharge coefficient"),
        "extra": row.tokens[6:],
    }


def _pump_fields(r: _RowReader, row: Row) -> _LinkFields:
    r.need(4, "name, from, to, pump curve")
    return {"subtype": row.tokens[3], "extra": row.tokens[4:]}


def _outlet_fields(r: _RowReader, row: Row) -> _LinkFields:
    r.need(5, "name, from, to, offset, rating type")
    return {"crest": r.opt_num(3) or 0.0, "subtype": row.tokens[4].upper(), "extra": row.tokens[5:]}


_ACTION = re.compile(r"^(PUMP|ORIFICE|WEIR|OUTLET)$", re.IGNORECASE)


def _read_rest(path: Path, sections: Mapping[str, list[Row]], model: InpModel) -> None:
    for row in sections.get("RAINGAGES", []):
        r = _RowReader(path, "RAINGAGES", row)
        r.need(6, "name, format, interval, SCF, source, series or file")
        model.gauges[row.tokens[0]] = RainGauge(
            row.tokens[0], row.tokens[4].upper(), row.tokens[5], row.line
        )
    for row in sections.get("SUBCATCHMENTS", []):
        r = _RowReader(path, "SUBCATCHMENTS", row)
        r.need(4, "name, rain gauge, outlet, area")
        model.subcatchments[row.tokens[0]] = Subcatchment(
            row.tokens[0], row.tokens[1], row.tokens[2], r.num(3, "area"), row.line
        )
    # A control rule's actions (THEN/ELSE/AND after THEN): "ORIFICE V1 SETTING = 0.5"
    in_action = False
    for row in sections.get("CONTROLS", []):
        head = row.tokens[0].upper()
        if head in ("THEN", "ELSE"):
            in_action = True
        elif head in ("RULE", "IF", "PRIORITY"):
            in_action = False
        toks = row.tokens[1:] if head in ("THEN", "ELSE", "AND") else ()
        if in_action and len(toks) >= 2 and _ACTION.match(toks[0]):
            model.controlled_links.setdefault(toks[1], row.line)
    for sec in ("DWF", "INFLOWS"):
        model.dwf_nodes.update(row.tokens[0] for row in sections.get(sec, []))


def _check_references(model: InpModel) -> None:
    for link in model.links.values():
        for node in (link.src, link.dst):
            if node not in model.nodes:
                raise InpParseError(
                    model.path, link.line, f"link {link.name!r} names unknown node {node!r}"
                )
    for sc in model.subcatchments.values():
        if sc.outlet not in model.nodes and sc.outlet not in model.subcatchments:
            raise InpParseError(
                model.path, sc.line, f"subcatchment {sc.name!r} drains to unknown {sc.outlet!r}"
            )
        if sc.gauge not in model.gauges:
            raise InpParseError(
                model.path, sc.line, f"subcatchment {sc.name!r} names unknown gauge {sc.gauge!r}"
            )


def _is_number(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True
