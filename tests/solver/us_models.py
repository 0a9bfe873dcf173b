"""US customary twins of the SI test models: the same network, every number in ft, ft2, ft3,
cfs, acres, inches and in/h (FLOW_UNITS CFS, GPM or MGD), written with this file's own
constants (not the project's unit table) so that a wrong factor there shows as a difference.

Only the sections and fields the test models use are converted (weirtank, pumptank).
"""

from __future__ import annotations

import re
from pathlib import Path

FT = 0.3048  # m
IN = 25.4  # mm
ACRE = 0.40468564224  # ha
#: m3/s per unit of each US flow unit
FLOW = {"CFS": FT**3, "GPM": 3.785411784e-3 / 60.0, "MGD": 3785.411784 / 86400.0}

_L, _A, _Q = "L", "A", "Q"
#: section -> {token index: what it is}, for the fields of the test models
FIELDS: dict[str, dict[int, str]] = {
    "SUBCATCHMENTS": {3: "ha", 5: _L, 7: _L},  # area, (% impervious), width, (slope), curb
    "SUBAREAS": {3: "mm", 4: "mm"},
    "INFILTRATION": {1: "mm", 2: "mm", 5: "mm"},  # HORTON: max and min rate (/h), max volume
    "JUNCTIONS": {1: _L, 2: _L, 3: _L, 4: _L, 5: _A},
    "OUTFALLS": {1: _L},
    "STORAGE": {1: _L, 2: _L, 3: _L},
    "CONDUITS": {3: _L, 5: _L, 6: _L, 7: _Q, 8: _Q},
    "ORIFICES": {4: _L},
    "WEIRS": {4: _L, 5: "Cw"},
    "PUMPS": {5: _L, 6: _L},
    "XSECTIONS": {2: _L, 3: _L},
}
CURVES = {"STORAGE": (_L, _A), "PUMP4": (_L, _Q), "PUMP2": (_L, _Q), "PUMP3": (_L, _Q)}
OPTIONS = {"MIN_SURFAREA": _A, "HEAD_TOLERANCE": _L}


def _per_unit(what: str, flow_units: str) -> float:
    """SI per US unit of ``what``."""
    return {
        _L: FT,
        _A: FT**2,
        _Q: FLOW[flow_units],
        "ha": ACRE,
        "mm": IN,
        "Cw": FT**0.5,  # q = Cw L h^1.5: (ft3/s) / ft^2.5
    }[what]


def _num(tok: str) -> float | None:
    try:
        return float(tok)
    except ValueError:
        return None


def _conv(tok: str, what: str, flow_units: str) -> str:
    x = _num(tok)
    return tok if x is None else f"{x / _per_unit(what, flow_units):.10g}"


def us_twin(src: Path, dst: Path, flow_units: str = "CFS") -> Path:
    """Write the US customary twin of the SI model ``src`` to ``dst``."""
    section, kinds, rain_series = "", {}, set()
    text = src.read_text()
    for m in re.finditer(r"^\s*(\S+)\s+INTENSITY\s+\S+\s+\S+\s+TIMESERIES\s+(\S+)", text, re.M):
        rain_series.add(m.group(2))
    out = []
    for raw in text.splitlines():
        body = raw.split(";", 1)[0]
        toks = body.split()
        if m := re.match(r"^\s*\[([^\]]+)\]", raw):
            section = m.group(1).upper()
            out.append(raw)
            continue
        if not toks:
            out.append(raw)
            continue
        if section == "OPTIONS":
            key = toks[0].upper()
            if key == "FLOW_UNITS":
                toks[1] = flow_units
            elif key in OPTIONS:
                toks[1] = _conv(toks[1], OPTIONS[key], flow_units)
        elif section == "STORAGE" and toks[4].upper() == "FUNCTIONAL":
            for i, what in FIELDS["STORAGE"].items():
                toks[i] = _conv(toks[i], what, flow_units)
            a, b, c = (float(t) for t in toks[5:8])
            toks[5] = f"{a / (FT**2 / FT**b):.10g}"  # A = a d^b + c in ft2 of ft
            toks[7] = f"{c / FT**2:.10g}"
        elif section in FIELDS:
            for i, what in FIELDS[section].items():
                if i < len(toks):
                    toks[i] = _conv(toks[i], what, flow_units)
        elif section == "CURVES":
            start = 1
            if _num(toks[1]) is None:
                kinds[toks[0]] = toks[1].upper()
                start = 2
            xw, yw = CURVES[kinds[toks[0]]]
            for i in range(start, len(toks)):
                toks[i] = _conv(toks[i], xw if (i - start) % 2 == 0 else yw, flow_units)
        elif section == "TIMESERIES" and toks[0] in rain_series:
            toks[-1] = _conv(toks[-1], "mm", flow_units)  # mm/h -> in/h
        out.append("  ".join(toks))
    dst.write_text("\n".join(out) + "\n")
    return dst
