"""Following the flow through a SWMM model, and the conduits' full-flow travel times."""

from __future__ import annotations

import math
from dataclasses import dataclass

from solver.swmm import InpModel, Link, LinkKind, NodeKind

MIN_SLOPE = 1e-3  # slope assumed for flat or adverse conduits (dynamic wave drives them by head)


@dataclass(frozen=True)
class FlowPath:
    """Links followed downstream from a node to the first stop (a storage node or an outfall)."""

    links: tuple[Link, ...]
    end: str  # the node where it stopped
    ambiguous: tuple[str, ...] = ()  # nodes where several links left and one was chosen

    @property
    def names(self) -> list[str]:
        return [lk.name for lk in self.links]


def _preferred(links: list[Link]) -> Link:
    """At a branch, follow the through-flow: a conduit, orifice, pump or outlet before a weir."""
    order = {LinkKind.CONDUIT: 0, LinkKind.ORIFICE: 1, LinkKind.PUMP: 1, LinkKind.OUTLET: 1}
    return min(links, key=lambda lk: order.get(lk.kind, 2))


def follow(model: InpModel, start: str, stops: set[str]) -> FlowPath:
    """Follow links downstream of ``start`` until a node in ``stops``, an outfall or a dead end."""
    if start in stops:
        return FlowPath((), start)
    node, seen = start, {start}
    path: list[Link] = []
    ambiguous: list[str] = []
    while True:
        out = model.links_from(node)
        if not out:
            return FlowPath(tuple(path), node, tuple(ambiguous))
        if len(out) > 1:
            ambiguous.append(node)
        link = _preferred(out)
        path.append(link)
        node = link.dst
        if node in stops or model.nodes[node].kind is NodeKind.OUTFALL or node in seen:
            return FlowPath(tuple(path), node, tuple(ambiguous))
        seen.add(node)


def upstream_nodes(model: InpModel, node: str, stops: set[str]) -> set[str]:
    """Nodes that drain to ``node`` without passing a node in ``stops`` (``node`` included)."""
    found, todo = {node}, [node]
    while todo:
        n = todo.pop()
        for link in model.links_to(n):
            if link.src not in found and link.src not in stops:
                found.add(link.src)
                todo.append(link.src)
    return found


def full_flow_area_radius(model: InpModel, link: Link) -> tuple[float, float] | None:
    """Flow area and hydraulic radius of a conduit flowing full; None for unknown shapes."""
    xs = model.xsections.get(link.name)
    if xs is None:
        return None
    g1, g2, g3, g4 = xs.geom
    shape = xs.shape
    if g1 <= 0.0:
        return None
    if shape in (
        "CIRCULAR",
        "FORCE_MAIN",
        "FILLED_CIRCULAR",
        "EGG",
        "HORSESHOE",
        "CATENARY",
        "SEMIELLIPTICAL",
        "BASKETHANDLE",
        "SEMICIRCULAR",
        "GOTHIC",
        "MODBASKETHANDLE",
    ):
        # non-circular closed shapes: approximated by the circle of the same height
        return math.pi * g1**2 / 4.0, g1 / 4.0
    if shape == "RECT_CLOSED" and g2 > 0:
        return g1 * g2, g1 * g2 / (2.0 * (g1 + g2))
    if shape in ("RECT_OPEN", "RECT_TRIANGULAR", "RECT_ROUND") and g2 > 0:
        return g1 * g2, g1 * g2 / (g2 + 2.0 * g1)
    if shape == "TRAPEZOIDAL":
        area = g1 * (g2 + 0.5 * g1 * (g3 + g4))
        perim = g2 + g1 * (math.hypot(1.0, g3) + math.hypot(1.0, g4))
        return area, area / perim
    if shape == "TRIANGULAR" and g2 > 0:
        return 0.5 * g1 * g2, 0.5 * g1 * g2 / (2.0 * math.hypot(g1, g2 / 2.0))
    if shape in ("PARABOLIC", "POWER") and g2 > 0:
        area = 2.0 / 3.0 * g1 * g2
        perim = g2 + 8.0 * g1**2 / (3.0 * g2)
        return area, area / perim
    return None  # IRREGULAR, CUSTOM, STREET, ...: needs the transect


def conduit_slope(model: InpModel, link: Link) -> float:
    """Invert slope of a conduit from its end nodes' inverts and offsets (DEPTH or ELEVATION)."""
    by_elevation = model.options.get("LINK_OFFSETS", "DEPTH").upper() == "ELEVATION"
    ends = []
    for node, offset in ((link.src, link.in_offset), (link.dst, link.out_offset)):
        invert = model.nodes[node].invert
        if offset is None:
            ends.append(invert)
        else:
            ends.append(offset if by_elevation else invert + offset)
    drop = ends[0] - ends[1]
    return max(drop / link.length, MIN_SLOPE) if link.length > 0 else MIN_SLOPE


def full_flow(model: InpModel, link: Link) -> tuple[float, float] | None:
    """(velocity, flow) of a conduit flowing full by Manning; None when the shape is unknown."""
    ar = full_flow_area_radius(model, link)
    if ar is None or link.roughness <= 0.0:
        return None
    area, radius = ar
    v = 1.0 / link.roughness * radius ** (2.0 / 3.0) * math.sqrt(conduit_slope(model, link))
    barrels = model.xsections[link.name].barrels or 1
    return v, v * area * barrels


def travel_time(model: InpModel, links: tuple[Link, ...] | list[Link]) -> float | None:
    """Seconds for water to pass ``links``: sum of conduit length / full-flow velocity.

    Orifices, weirs, pumps and outlets count as instantaneous. None if a conduit's shape is
    unknown (irregular, custom).
    """
    total = 0.0
    for link in links:
        if link.kind is not LinkKind.CONDUIT:
            continue
        vq = full_flow(model, link)
        if vq is None:
            return None
        total += link.length / vq[0]
    return total
