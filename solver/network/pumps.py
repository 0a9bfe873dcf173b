"""Reading a tank's pump, or the conduit draining a tank without a structure, from the .inp.

The two outlets :mod:`solver.network.build` adds to orifices and weirs; each refusal names the
description's key (and its line) through the builder's :meth:`~Builder.fail`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from solver.network.curves import StorageCurve
from solver.network.draft.hydraulics import MIN_SLOPE
from solver.network.outlets import PUMP_TYPES, FreeConduit, Pump

if TYPE_CHECKING:
    from solver.network.build import Builder, Loc
    from solver.network.description.schema import TankSpec


def _number(s: str) -> float | None:
    try:
        return float(s)
    except ValueError:
        return None


def node_invert(b: Builder, node: str) -> float:
    """The invert elevation of ``node`` (0 if the model gives none)."""
    for sec in ("JUNCTIONS", "OUTFALLS", "STORAGE", "DIVIDERS"):
        for r in b.sec.get(sec, []):
            if r[0] == node and len(r) > 1 and (z := _number(r[1])) is not None:
                return z
    return 0.0


def pump(b: Builder, row: list[str], curve: StorageCurve, loc: Loc) -> Pump:
    """The pump of ``row`` ([PUMPS]: name, from, to, curve, status, startup, shutoff)."""
    name = row[0]
    if len(row) < 4 or row[3] == "*":
        raise b.fail(loc, f"pump {name}: an IDEAL pump (no curve) pumps its inflow; not supported")
    startup = _number(row[5]) if len(row) > 5 else 0.0
    shutoff = _number(row[6]) if len(row) > 6 else 0.0
    if startup or shutoff:
        raise b.fail(
            loc,
            f"pump {name}: startup/shutoff depths ({row[5]}, {row[6]}) switch the pump "
            "themselves; set both to 0 in the model, the controller sets its speed",
        )
    ctype, points = "", []
    for crow in b.sec.get("CURVES", []):
        if crow[0] != row[3]:
            continue
        vals = crow[1:]
        if len(crow) >= 4 and _number(crow[1]) is None:
            ctype, vals = crow[1].upper(), crow[2:]
        x, q = _number(vals[0]), _number(vals[1]) if len(vals) > 1 else None
        if x is None or q is None:
            raise b.fail(loc, f"pump {name}: curve {row[3]!r} has a row that is not numbers")
        points.append((x, q))  # SI: the builder's sections are converted
    if not points:
        raise b.fail(loc, f"pump {name}: curve {row[3]!r} not in [CURVES]")
    kind = ctype.replace("PUMP", "TYPE")
    if kind not in PUMP_TYPES:
        raise b.fail(
            loc,
            f"pump {name}: curve {row[3]!r} is of type {ctype or '?'}; supported: PUMP1 "
            "(volume), PUMP2 (depth, steps), PUMP3 (head), PUMP4 (depth); not PUMP5 "
            "(variable speed) or IDEAL",
        )
    if any(x1 < x0 for (x0, _), (x1, _) in zip(points[:-1], points[1:], strict=False)):
        raise b.fail(loc, f"pump {name}: the x values of curve {row[3]!r} must increase")
    lift = node_invert(b, row[2]) - node_invert(b, row[1])
    return Pump(name, kind, tuple(points), lift, curve.volume if kind == "TYPE1" else None)


def free_conduit(b: Builder, i: int, td: TankSpec, loc: Loc) -> tuple[FreeConduit, str]:
    """The one conduit leaving tank ``i``, which has no outlet structure, and its end node."""
    conduits = [r for r in b.sec.get("CONDUITS", []) if r[1] == td.name]
    if len(conduits) != 1:
        others = [lk for lk, _ in b.graph.get(td.name, [])]
        raise b.fail(
            ("tanks", i),
            f"tank {td.name} has no outlet structure and {len(conduits)} conduits leaving it "
            f"(links leaving it: {others or 'none'}): an uncontrolled tank needs one conduit "
            "draining it (or name its outlet in `orifice`)",
        )
    return conduit_outlet(b, ("tanks", i), conduits[0][0], td.name), conduits[0][2]


def conduit_outlet(b: Builder, loc: Loc, name: str, tank: str) -> FreeConduit:
    """Conduit ``name`` leaving ``tank`` as an outlet: Manning's flow at the tank's depth."""
    row = next(r for r in b.sec.get("CONDUITS", []) if r[0] == name)
    xs = next((r for r in b.sec.get("XSECTIONS", []) if r[0] == row[0]), None)
    shape = xs[1].upper() if xs else "?"
    if xs is None or shape not in ("CIRCULAR", "RECT_CLOSED", "RECT_OPEN"):
        raise b.fail(
            loc,
            f"conduit {row[0]} draining tank {tank}: shape {shape} is not supported "
            "(CIRCULAR, RECT_CLOSED, RECT_OPEN)",
        )
    length, n = float(row[3]), float(row[4])
    in_off = _number(row[5]) if len(row) > 5 else 0.0
    out_off = _number(row[6]) if len(row) > 6 else 0.0
    z1, z2 = node_invert(b, row[1]), node_invert(b, row[2])
    if b.elevation_offsets:
        top, bottom = in_off if in_off is not None else z1, out_off if out_off is not None else z2
    else:
        top, bottom = z1 + (in_off or 0.0), z2 + (out_off or 0.0)
    slope = max((top - bottom) / length, MIN_SLOPE) if length > 0 else MIN_SLOPE
    barrels = int(float(xs[6])) if len(xs) > 6 and _number(xs[6]) else 1
    return FreeConduit(
        row[0], shape, float(xs[2]), float(xs[3]), n, slope, top - z1, max(barrels, 1)
    )


def full_capacity(b: Builder, name: str) -> float:
    """Manning's flow of conduit ``name`` flowing full (m3/s)."""
    row = next(r for r in b.sec.get("CONDUITS", []) if r[0] == name)
    c = conduit_outlet(b, ("inp",), name, row[1])
    return c.flow(1.0, c.offset + c.height)
