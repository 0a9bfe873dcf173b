"""Where a SWMM model's rain falls: each rain gauge's subcatchments, their areas and outlines,
and the area weights that reduce a rain grid (radar nowcast) to the gauges.

Read from the model's [SUBCATCHMENTS] (name, rain gauge, area), [POLYGONS] (outline vertices)
and [SYMBOLS] (the gauges' map positions). A subcatchment without an outline takes the rain of
the grid cell nearest its gauge's symbol (and :func:`gauge_weights` says so in its notes).
Coordinates are the model's map coordinates: a grid must be given in the same system.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from solver.swmm import read_sections, si_sections

Point = tuple[float, float]


@dataclass(frozen=True)
class Subcatchment:
    name: str
    gauge: str
    area: float  # ha
    outline: tuple[Point, ...] = ()  # [POLYGONS] vertices; empty: none in the model


@dataclass(frozen=True)
class Catchments:
    subcatchments: tuple[Subcatchment, ...]
    gauge_xy: dict[str, Point] = field(default_factory=dict)  # [SYMBOLS]

    def of(self, gauge: str) -> list[Subcatchment]:
        return [s for s in self.subcatchments if s.gauge == gauge]


def read_catchments(inp_path: str | Path) -> Catchments:
    """The subcatchments (with their gauges, areas and outlines) and gauge positions of a .inp."""
    sections = si_sections(read_sections(inp_path))  # areas in ha
    outlines: dict[str, list[Point]] = {}
    for row in sections.get("POLYGONS", []):
        if len(row) >= 3:
            outlines.setdefault(row[0], []).append((float(row[1]), float(row[2])))
    subs = tuple(
        Subcatchment(row[0], row[1], float(row[3]), tuple(outlines.get(row[0], ())))
        for row in sections.get("SUBCATCHMENTS", [])
        if len(row) >= 4
    )
    symbols = sections.get("SYMBOLS", [])
    gauges = {row[0]: (float(row[1]), float(row[2])) for row in symbols if len(row) >= 3}
    return Catchments(subs, gauges)


def polygon_area(poly: Sequence[Point]) -> float:
    """The (unsigned) area of a simple polygon (shoelace formula)."""
    if len(poly) < 3:
        return 0.0
    xs = np.array([p[0] for p in poly])
    ys = np.array([p[1] for p in poly])
    return float(abs(np.dot(xs, np.roll(ys, -1)) - np.dot(ys, np.roll(xs, -1))) / 2.0)


def clip_to_box(poly: Sequence[Point], x0: float, x1: float, y0: float, y1: float) -> list[Point]:
    """The part of ``poly`` inside the box [x0, x1] x [y0, y1] (Sutherland-Hodgman)."""
    out = list(poly)
    for axis, bound, keep_above in ((0, x0, True), (0, x1, False), (1, y0, True), (1, y1, False)):
        if not out:
            break
        src, out = out, []
        for i, cur in enumerate(src):
            prev = src[i - 1]
            cur_in = cur[axis] >= bound if keep_above else cur[axis] <= bound
            prev_in = prev[axis] >= bound if keep_above else prev[axis] <= bound
            if cur_in != prev_in:
                t = (bound - prev[axis]) / (cur[axis] - prev[axis])
                cross = (prev[0] + t * (cur[0] - prev[0]), prev[1] + t * (cur[1] - prev[1]))
                out.append(cross)
            if cur_in:
                out.append(cur)
    return out


def cell_edges(centres: np.ndarray) -> np.ndarray:
    """Cell edges (n + 1) of a grid axis given by its cell centres (midpoints between centres,
    the outer cells as wide as their neighbours); the centres may be ascending or descending."""
    c = np.asarray(centres, dtype=float)
    if c.size == 1:
        raise ValueError("a grid axis needs at least two cells to know the cell size")
    mid = (c[:-1] + c[1:]) / 2.0
    return np.concatenate([[c[0] - (mid[0] - c[0])], mid, [c[-1] + (c[-1] - mid[-1])]])


@dataclass
class GaugeWeights:
    weights: dict[str, np.ndarray]  # gauge -> (ny, nx) weights summing to 1
    coverage: dict[str, float]  # gauge -> the fraction of its subcatchment area on the grid
    notes: list[str]


def gauge_weights(
    catchments: Catchments, gauges: Sequence[str], x: np.ndarray, y: np.ndarray
) -> GaugeWeights:
    """Area weights of the grid cells (centres ``x``, ``y``) for each gauge.

    A gauge's rain is the area-weighted mean over its subcatchments of each subcatchment's mean
    rain, that being the mean of the cells weighted by the part of the outline in each cell.
    Subcatchment area ([SUBCATCHMENTS]) is the weight, the outline says where it lies. The
    weights are normalised over the part on the grid (``coverage`` says how much that is). A
    subcatchment without an outline takes the cell nearest its gauge's [SYMBOLS] position.
    Raises ValueError when a gauge has no subcatchment, or none of them lies on the grid.
    """
    xe, ye = cell_edges(x), cell_edges(y)
    notes: list[str] = []
    out: dict[str, np.ndarray] = {}
    coverage: dict[str, float] = {}
    for g in gauges:
        subs = catchments.of(g)
        if not subs:
            raise ValueError(f"gauge {g} has no subcatchment in the model")
        w = np.zeros((len(y), len(x)))
        total = sum(s.area for s in subs)
        placed = 0.0
        for s in subs:
            if len(s.outline) >= 3 and polygon_area(s.outline) > 0:
                placed += s.area * _add_outline(w, s, xe, ye)
            elif g in catchments.gauge_xy:
                gx, gy = catchments.gauge_xy[g]
                i, j = _nearest(x, xe, gx), _nearest(y, ye, gy)
                if i is not None and j is not None:
                    w[j, i] += s.area
                    placed += s.area
                notes.append(
                    f"subcatchment {s.name} has no outline in [POLYGONS]: it takes the cell "
                    f"nearest gauge {g} at ({gx:g}, {gy:g})"
                )
            else:
                notes.append(f"subcatchment {s.name} has no outline and gauge {g} no position")
        if w.sum() <= 0:
            raise ValueError(f"none of the subcatchments of gauge {g} lies on the grid")
        out[g] = w / w.sum()
        coverage[g] = placed / total if total > 0 else 0.0
        if coverage[g] < 1.0 - 1e-9:
            notes.append(f"gauge {g}: {100 * coverage[g]:.1f} % of its area lies on the grid")
    return GaugeWeights(out, coverage, notes)


def _add_outline(w: np.ndarray, s: Subcatchment, xe: np.ndarray, ye: np.ndarray) -> float:
    """Add the subcatchment's area by cell to ``w``; the fraction of its outline on the grid."""
    full = polygon_area(s.outline)
    xs = [p[0] for p in s.outline]
    ys = [p[1] for p in s.outline]
    on = 0.0
    for j in range(len(ye) - 1):
        y0, y1 = sorted((ye[j], ye[j + 1]))
        if y1 < min(ys) or y0 > max(ys):
            continue
        for i in range(len(xe) - 1):
            x0, x1 = sorted((xe[i], xe[i + 1]))
            if x1 < min(xs) or x0 > max(xs):
                continue
            part = polygon_area(clip_to_box(s.outline, x0, x1, y0, y1)) / full
            w[j, i] += s.area * part
            on += part
    return on


def _nearest(c: np.ndarray, edges: np.ndarray, v: float) -> int | None:
    lo, hi = min(edges[0], edges[-1]), max(edges[0], edges[-1])
    if not lo <= v <= hi:
        return None
    return int(np.argmin(np.abs(np.asarray(c, dtype=float) - v)))
