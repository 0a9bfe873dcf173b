"""Storage curves of a tank: volume(depth) and depth(volume).

SWMM's three forms for a storage node (the area as a function of depth, integrated):

- constant area ``A``: ``V = A d``, ``d = V / A`` (computed exactly so, so that constant-area
  networks give bit-identical results to the time before curves were supported);
- FUNCTIONAL ``A(d) = a d^b + c``: ``V = a d^(b+1) / (b+1) + c d``;
- TABULAR (depth, area) points: the area interpolated linearly between the points (held
  constant beyond the last one, as SWMM extrapolates the last slope only for depth, not here:
  the tank's maximum depth ends the curve), the volume its exact integral, a piecewise
  quadratic.

``depth(volume)`` inverts the increasing ``volume(depth)``: closed form per segment for the
tabular curve, bisection for the functional one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["StorageCurve", "constant", "functional", "tabular"]


@dataclass(frozen=True)
class StorageCurve:
    """``kind``: "constant" (``params = (A,)``), "functional" (``(a, b, c)``) or "tabular"
    (``points = ((d0, A0), (d1, A1), ...)``, depths increasing, d0 = 0)."""

    kind: str
    params: tuple[float, ...] = ()
    points: tuple[tuple[float, float], ...] = ()

    @property
    def constant_area(self) -> float | None:
        """The area if it does not change with depth, else None."""
        if self.kind == "constant":
            return self.params[0]
        if self.kind == "functional" and (self.params[0] == 0.0 or self.params[1] == 0.0):
            return self.params[0] + self.params[2]
        if self.kind == "tabular" and len({a for _, a in self.points}) == 1:
            return self.points[0][1]
        return None

    def area(self, depth: float) -> float:
        d = max(depth, 0.0)
        if self.kind == "constant":
            return self.params[0]
        if self.kind == "functional":
            a, b, c = self.params
            return a * d**b + c
        pts = self.points
        for (d0, a0), (d1, a1) in zip(pts[:-1], pts[1:], strict=True):
            if d <= d1:
                return a0 + (a1 - a0) * (d - d0) / (d1 - d0)
        return pts[-1][1]

    def volume(self, depth: float) -> float:
        """Stored volume (m3) at ``depth`` (m)."""
        d = max(depth, 0.0)
        if self.kind == "constant":
            return self.params[0] * d
        if self.kind == "functional":
            a, b, c = self.params
            return a * d ** (b + 1.0) / (b + 1.0) + c * d
        v = 0.0
        for (d0, a0), (d1, _) in zip(self.points[:-1], self.points[1:], strict=True):
            top = min(d, d1)
            if top > d0:
                v += (top - d0) * (a0 + 0.5 * (self.area(top) - a0))
            if d <= d1:
                return v
        return v + (d - self.points[-1][0]) * self.points[-1][1]

    def depth(self, volume: float) -> float:
        """Depth (m) at which the tank holds ``volume`` (m3): the inverse of :meth:`volume`."""
        if self.kind == "constant":
            return volume / self.params[0]
        if volume <= 0.0:
            return 0.0
        if self.kind == "tabular":
            return self._tabular_depth(volume)
        lo, hi = 0.0, 1.0
        while self.volume(hi) < volume:
            hi *= 2.0
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if self.volume(mid) < volume else (lo, mid)
        return 0.5 * (lo + hi)

    def _tabular_depth(self, volume: float) -> float:
        v = 0.0
        for (d0, a0), (d1, a1) in zip(self.points[:-1], self.points[1:], strict=True):
            dv = 0.5 * (a0 + a1) * (d1 - d0)
            if v + dv >= volume:
                # (volume - v) = a0 x + k x^2 / 2 with k the slope of the area, x = depth - d0
                rest, k = volume - v, (a1 - a0) / (d1 - d0)
                if abs(k) < 1e-12:
                    return d0 + rest / a0
                return d0 + (-a0 + math.sqrt(a0 * a0 + 2.0 * k * rest)) / k
            v += dv
        return self.points[-1][0] + (volume - v) / self.points[-1][1]

    def slope(self, volume: float) -> float:
        """d depth / d volume at ``volume``: 1 / area (the local slope the MPC may linearise
        the depth with)."""
        return 1.0 / self.area(self.depth(volume))


def constant(area: float) -> StorageCurve:
    return StorageCurve("constant", (area,))


def functional(a: float, b: float, c: float) -> StorageCurve:
    return StorageCurve("functional", (a, b, c))


def tabular(points: list[tuple[float, float]] | tuple[tuple[float, float], ...]) -> StorageCurve:
    pts = tuple(sorted((float(d), float(a)) for d, a in points))
    if not pts or pts[0][0] > 0.0:
        pts = ((0.0, pts[0][1] if pts else 0.0), *pts)
    if len(pts) == 1:
        return constant(pts[0][1])
    if any(a <= 0.0 for _, a in pts[1:]) or pts[0][1] < 0.0:
        raise ValueError("a storage curve needs positive areas")
    return StorageCurve("tabular", points=pts)
