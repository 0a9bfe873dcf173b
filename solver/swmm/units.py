"""The one unit boundary between SWMM and the project: one table of factors, and every
conversion of a number read from or written to SWMM.

SWMM reads a model, and its engine answers, in the units the model's FLOW_UNITS implies (SWMM 5
user's manual, "Units of measurement"): a CFS, GPM or MGD model has its lengths in ft, areas in
ft2, volumes in ft3, catchment areas in acres and rain in in/h; a CMS, LPS or MLD model m, m2,
m3, ha and mm/h; flows are in the flow unit itself. A weir's discharge coefficient is for ft and
cfs in a US model and for m and m3/s in an SI one, whatever the flow unit; its factor is the
square root of the length's (every weir equation of SWMM is ``q = Cw L^a h^b`` with
``a + b = 2.5``). An orifice's discharge coefficient and every setting (an orifice's or a
weir's opening, a pump's speed) have no unit.

Inside, the project is SI: m, m2, m3, m3/s, mm/h, ha (catchment areas). Everything crossing the
boundary is converted here, by the factors of :data:`UNITS`; nothing else does unit arithmetic.
The .inp's sections are converted as they are read (:func:`si_sections`, used by the network
builder and by :func:`~solver.swmm.read_inp`), the engine's values as they are read
(:class:`~solver.swmm.Swmm` takes its :class:`ModelUnits`), rain written into a model by
:meth:`ModelUnits.from_si`. A CMS model's numbers pass unchanged (every factor is exactly 1 and
its tokens are not rewritten).

The same table gives the units that uploads (observations, forecasts) and the display accept:
:func:`accepted` and :func:`factor`.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import TypeVar

import numpy as np
import numpy.typing as npt

#: a number or an array of numbers
Num = TypeVar("Num", float, npt.NDArray[np.float64])

#: m per ft and per inch (exact, by definition)
_FT = 0.3048
_IN = 0.0254
_GAL = 3.785411784e-3  # m3 per US gallon (exact)

#: the project's unit of each dimension (what is stored and computed with)
SI_UNIT: dict[str, str] = {
    "length": "m",
    "area": "m2",
    "volume": "m3",
    "flow": "m3/s",
    "rain": "mm/h",
    "catchment_area": "ha",
    "weir_coefficient": "m^0.5/s",
}

#: unit -> (dimension, value of one unit in the project's unit of its dimension). Spellings
#: are matched case-insensitively where a user sends them (:func:`factor`), but for the few
#: that differ only by case (MGD and mgd are the same; Mgal, ML)
UNITS: dict[str, tuple[str, float]] = {
    # length
    "m": ("length", 1.0),
    "cm": ("length", 0.01),
    "mm": ("length", 0.001),
    "ft": ("length", _FT),
    "in": ("length", _IN),
    # area
    "m2": ("area", 1.0),
    "ft2": ("area", _FT**2),
    # catchment area (SWMM's subcatchment areas)
    "ha": ("catchment_area", 1.0),
    "acre": ("catchment_area", 4046.8564224 / 1e4),
    # volume
    "m3": ("volume", 1.0),
    "m^3": ("volume", 1.0),
    "m³": ("volume", 1.0),
    "l": ("volume", 0.001),
    "ft3": ("volume", _FT**3),
    "gal": ("volume", _GAL),
    "Mgal": ("volume", _GAL * 1e6),
    "10^6 ltr": ("volume", 1000.0),  # SWMM's report, SI models
    "10^6 gal": ("volume", _GAL * 1e6),  # SWMM's report, US models
    # flow
    "m3/s": ("flow", 1.0),
    "m^3/s": ("flow", 1.0),
    "m³/s": ("flow", 1.0),
    "l/s": ("flow", 0.001),
    "m3/h": ("flow", 1.0 / 3600.0),
    "cfs": ("flow", _FT**3),
    "gpm": ("flow", _GAL / 60.0),
    "MGD": ("flow", _GAL * 1e6 / 86400.0),
    "MLD": ("flow", 1e3 / 86400.0),
    "m3 s-1": ("flow", 1.0),  # CF spellings (NetCDF)
    "m3s-1": ("flow", 1.0),
    "l s-1": ("flow", 0.001),
    "ft3 s-1": ("flow", _FT**3),
    # rain intensity
    "mm/h": ("rain", 1.0),
    "mm/hr": ("rain", 1.0),
    "mm h-1": ("rain", 1.0),  # CF spellings (NetCDF)
    "mm hr-1": ("rain", 1.0),
    "kg m-2 s-1": ("rain", 3600.0),
    "kg m-2 h-1": ("rain", 1.0),
    "mm s-1": ("rain", 3600.0),
    "mm/s": ("rain", 3600.0),
    "m s-1": ("rain", 3.6e6),
    "in h-1": ("rain", 25.4),
    "mm/min": ("rain", 60.0),
    "mm/d": ("rain", 1.0 / 24.0),
    "in/h": ("rain", 25.4),
    "in/hr": ("rain", 25.4),
    # a weir's discharge coefficient (q = Cw L^a h^b, a + b = 2.5)
    "m^0.5/s": ("weir_coefficient", 1.0),
    "ft^0.5/s": ("weir_coefficient", math.sqrt(_FT)),
}

#: per quantity of an observation: its dimension and the units it accepts, its SI unit first
#: (the service's uploads, solver.formats, and the gateway's map, backend.gateway.config)
OBSERVATION_UNITS: dict[str, tuple[str, tuple[str, ...]]] = {
    "depth": ("length", ("m", "cm", "mm", "ft", "in")),
    "volume": ("volume", ("m3", "m^3", "m³", "l", "ft3", "gal", "Mgal")),
    "flow": ("flow", ("m3/s", "m^3/s", "m³/s", "l/s", "cfs", "gpm", "MGD")),
    "rain": ("rain", ("mm/h", "mm/hr", "in/h", "in/hr")),
}

#: rain given as an amount per time step of its series (mm per unit; divided by the step in
#: hours to mm/h)
RAIN_AMOUNTS: dict[str, float] = {"mm": 1.0, "in": 25.4, "kg m-2": 1.0, "m": 1000.0}

#: the flow units SWMM knows, each with its unit in :data:`UNITS` and its unit system
FLOW_UNITS: dict[str, tuple[str, str]] = {
    "CFS": ("cfs", "US"),
    "GPM": ("gpm", "US"),
    "MGD": ("MGD", "US"),
    "CMS": ("m3/s", "SI"),
    "LPS": ("l/s", "SI"),
    "MLD": ("MLD", "SI"),
}

#: flow units in which SWMM reads every length in ft, area in ft2 and volume in ft3
US_UNITS = frozenset(u for u, (_, system) in FLOW_UNITS.items() if system == "US")
#: SWMM 5 reads a model without FLOW_UNITS in cfs
DEFAULT_FLOW_UNITS = "CFS"

#: the unit of each dimension in a model of either unit system (flows: the flow unit)
_SYSTEM: dict[str, dict[str, str]] = {
    "US": {
        "length": "ft",
        "area": "ft2",
        "volume": "ft3",
        "rain": "in/h",
        "catchment_area": "acre",
        "weir_coefficient": "ft^0.5/s",
    },
    "SI": {
        "length": "m",
        "area": "m2",
        "volume": "m3",
        "rain": "mm/h",
        "catchment_area": "ha",
        "weir_coefficient": "m^0.5/s",
    },
}

#: the units a display in US customary units shows, per dimension (SI: :data:`SI_UNIT`)
DISPLAY: dict[str, dict[str, str]] = {
    "si": {"length": "m", "area": "m2", "volume": "m3", "flow": "m3/s", "rain": "mm/h"},
    "us": {"length": "ft", "area": "ft2", "volume": "ft3", "flow": "cfs", "rain": "in/h"},
}


def factor(unit: str, dimension: str | None = None) -> float | None:
    """The value of one ``unit`` in the project's unit of its dimension; None when ``unit`` is
    not in :data:`UNITS` (or not of ``dimension``). Matched exactly, else case-insensitively."""
    entry = UNITS.get(unit)
    if entry is None:
        folded = unit.strip().casefold()
        entry = next((v for k, v in UNITS.items() if k.casefold() == folded), None)
    if entry is None or (dimension is not None and entry[0] != dimension):
        return None
    return entry[1]


def accepted(dimension: str, exclude: Iterable[str] = ()) -> dict[str, float]:
    """Every unit of ``dimension`` with its factor to the project's unit (its unit first)."""
    skip = set(exclude)
    first = SI_UNIT[dimension]
    out = {first: UNITS[first][1]}
    out.update({u: f for u, (d, f) in UNITS.items() if d == dimension and u not in skip})
    return out


def display_unit(dimension: str, system: str = "si") -> str:
    """The unit a display in ``system`` (``si`` or ``us``) shows ``dimension`` in."""
    return DISPLAY[system][dimension]


def to_display(value: float, dimension: str, system: str = "si") -> float:
    """``value`` (in the project's unit of ``dimension``) in the unit a display in ``system``
    shows it in."""
    f = UNITS[DISPLAY[system][dimension]][1]
    return value if f == 1.0 else value / f


@dataclass(frozen=True)
class ModelUnits:
    """The units of one SWMM model (its FLOW_UNITS): factors from its numbers to SI."""

    flow_units: str  # CFS | GPM | MGD | CMS | LPS | MLD

    def __post_init__(self) -> None:
        if self.flow_units not in FLOW_UNITS:
            raise ValueError(
                f"unknown FLOW_UNITS {self.flow_units!r} (SWMM knows {', '.join(FLOW_UNITS)})"
            )

    @property
    def system(self) -> str:
        """``US`` (ft, ft3, acres, in/h) or ``SI`` (m, m3, ha, mm/h)."""
        return FLOW_UNITS[self.flow_units][1]

    @property
    def us(self) -> bool:
        return self.system == "US"

    def unit(self, dimension: str) -> str:
        """The model's unit of ``dimension``."""
        if dimension == "flow":
            return FLOW_UNITS[self.flow_units][0]
        return _SYSTEM[self.system][dimension]

    def factor(self, dimension: str) -> float:
        """SI per model unit of ``dimension`` (1.0 exactly for a CMS model)."""
        return UNITS[self.unit(dimension)][1]

    def to_si(self, value: Num, dimension: str) -> Num:
        """``value`` (in the model's unit of ``dimension``) in SI."""
        f = self.factor(dimension)
        return value if f == 1.0 else value * f

    def from_si(self, value: Num, dimension: str) -> Num:
        """``value`` (SI) in the model's unit of ``dimension``."""
        f = self.factor(dimension)
        return value if f == 1.0 else value / f

    @property
    def identity(self) -> bool:
        """Every number of the model is already SI (a CMS model)."""
        return self.flow_units == "CMS"

    def describe(self) -> str:
        dims = ("length", "area", "volume", "flow")
        return ", ".join(f"{d}s in {self.unit(d)}" for d in dims)


def flow_units_of(sections: Mapping[str, list[list[str]]]) -> str:
    """FLOW_UNITS of the model's [OPTIONS] (upper case), SWMM's default where it gives none."""
    for row in sections.get("OPTIONS", []):
        if len(row) >= 2 and row[0].upper() == "FLOW_UNITS":
            return row[1].upper()
    return DEFAULT_FLOW_UNITS


def units_refusal(units: str) -> str | None:
    """Why a model in ``units`` is refused: only flow units SWMM does not know (None: every
    one it knows is converted at this boundary)."""
    if units in FLOW_UNITS:
        return None
    return f"the model's flow units {units!r} are not SWMM's (it knows {', '.join(FLOW_UNITS)})"


def model_units(sections: Mapping[str, list[list[str]]]) -> ModelUnits:
    """The units of a model whose [OPTIONS] rows are in ``sections`` (SWMM's default, CFS,
    where it gives no FLOW_UNITS); ValueError for flow units SWMM does not know."""
    return ModelUnits(flow_units_of(sections))


# --------------------------------------------------------------------------------------------
# The .inp's numbers, section by section

L, A, V, Q, W = "length", "area", "volume", "flow", "weir_coefficient"

#: the fields (token positions) of each section that carry a unit; the rest have none, are
#: names or keywords, or are not read by the project (left as they are)
_FIELDS: dict[str, dict[int, str]] = {
    "JUNCTIONS": {1: L, 2: L, 3: L, 4: L, 5: A},  # elev, max depth, init, surcharge, ponded
    "OUTFALLS": {1: L},
    "DIVIDERS": {1: L},
    "STORAGE": {1: L, 2: L, 3: L},  # elev, max depth, init depth (the shape: _storage)
    "CONDUITS": {3: L, 5: L, 6: L, 7: Q, 8: Q},  # length, offsets, init flow, max flow
    "ORIFICES": {4: L},  # offset (the discharge coefficient has no unit)
    "WEIRS": {4: L, 5: W, 8: W},  # crest height, coefficient, end coefficient (trapezoidal)
    "PUMPS": {5: L, 6: L},  # startup and shutoff depths
    "OUTLETS": {3: L},
    "SUBCATCHMENTS": {3: "catchment_area", 5: L, 7: L},  # area, width, curb length
}

#: curve type -> units of its x and y values
_CURVES: dict[str, tuple[str | None, str | None]] = {
    "STORAGE": (L, A),
    "PUMP1": (V, Q),
    "PUMP2": (L, Q),
    "PUMP3": (L, Q),
    "PUMP4": (L, Q),
    "PUMP5": (L, Q),
    "RATING": (L, Q),
    "DIVERSION": (Q, Q),
    "TIDAL": (None, L),
    "CONTROL": (None, None),
    "SHAPE": (None, None),
    "WEIR": (L, W),
}

#: cross-section shapes whose second geometry is not a length (roughness, a curve, a transect)
_GEOM1_ONLY = frozenset({"CUSTOM", "FORCE_MAIN"})
_NO_GEOM = frozenset({"IRREGULAR", "STREET"})


def _num(tok: str) -> float | None:
    try:
        return float(tok)
    except ValueError:
        return None


def _convert(tok: str, f: float) -> str:
    x = _num(tok)
    return tok if x is None or f == 1.0 else repr(x * f)


def _storage(row: list[str], units: ModelUnits) -> None:
    """A [STORAGE] row's shape parameters: FUNCTIONAL ``A = a d^b + c`` (a in area per
    length^b, c an area); the other shapes' parameters are lengths or slopes, not read."""
    if len(row) >= 8 and row[4].upper() == "FUNCTIONAL":
        b = _num(row[6])
        fl, fa = units.factor(L), units.factor(A)
        if b is not None:
            row[5] = _convert(row[5], fa / fl**b)
        row[7] = _convert(row[7], fa)


def _xsection(row: list[str], fl: float) -> None:
    shape = row[1].upper() if len(row) > 1 else ""
    if shape in _NO_GEOM:
        return
    for i in (2,) if shape in _GEOM1_ONLY else (2, 3):
        if i < len(row):
            row[i] = _convert(row[i], fl)


def _curves(rows: list[list[str]], units: ModelUnits) -> list[list[str]]:
    kinds: dict[str, str] = {}
    out = []
    for row in rows:
        row = list(row)
        start = 1
        if len(row) >= 2 and _num(row[1]) is None:
            kinds[row[0]] = row[1].upper()
            start = 2
        fx, fy = _CURVES.get(kinds.get(row[0], ""), (None, None))
        fxs = units.factor(fx) if fx else 1.0
        fys = units.factor(fy) if fy else 1.0
        for i in range(start, len(row)):
            row[i] = _convert(row[i], fxs if (i - start) % 2 == 0 else fys)
        out.append(row)
    return out


def si_section(name: str, rows: list[list[str]], units: ModelUnits) -> list[list[str]]:
    """The rows of section ``name`` with every number that carries a unit in SI (new lists;
    a CMS model's rows come back as they are)."""
    if units.identity:
        return rows
    if name == "CURVES":
        return _curves(rows, units)
    fields = _FIELDS.get(name)
    if fields is None and name != "XSECTIONS":
        return rows
    out = []
    for row in rows:
        row = list(row)
        for i, dim in (fields or {}).items():
            if i < len(row):
                row[i] = _convert(row[i], units.factor(dim))
        if name == "STORAGE":
            _storage(row, units)
        elif name == "XSECTIONS":
            _xsection(row, units.factor(L))
        out.append(row)
    return out


def si_sections(sections: dict[str, list[list[str]]]) -> dict[str, list[list[str]]]:
    """``sections`` (a .inp's token rows) with every number that carries a unit in SI."""
    units = model_units(sections)
    if units.identity:
        return sections
    return {name: si_section(name, rows, units) for name, rows in sections.items()}
