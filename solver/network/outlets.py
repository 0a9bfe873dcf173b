"""A tank's outlet as the internal model sees it: SWMM's orifice, weir and pump equations.

Side orifices (Astlingen's V1..V6) and bottom orifices (pystorms' theta) with a rectangular
opening (RECT_CLOSED or RECT_OPEN), free outflow (the downstream water level below the crest).
:meth:`Orifice.flow` is SWMM's ``orifice_getInflow`` for that case; :meth:`setting_for_flow`
inverts it at the present depth, which is how the MPC turns a planned flow into a setting.
:class:`Weir` and :class:`Pump` do the same for SWMM's rectangular weirs and pump curves
(types 1 to 4); :class:`FreeConduit` is the uncontrolled outlet of a tank drained by a conduit;
:class:`Chained` is a structure reached from the tank through a chain of conduits.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

G = 9.81  # m/s2, as in SWMM
SIDE, BOTTOM = "SIDE", "BOTTOM"


@dataclass(frozen=True)
class Orifice:
    """A rectangular orifice; crest ``offset`` above the tank bottom."""

    name: str
    height: float  # full opening, m
    width: float  # m
    cd: float  # discharge coefficient
    offset: float = 0.0  # crest above the tank bottom, m
    kind: str = SIDE  # SIDE (in a wall) or BOTTOM (in the floor)

    def flow(self, setting: float, depth: float) -> float:
        """Free outflow (m3/s) at ``setting`` (0..1) and tank ``depth`` (m), as SWMM computes it.

        Side orifice, fully submerged opening: Cd * a * w * sqrt(2 g (y - a/2)) with
        a = setting * height; partly submerged (y < a): SWMM's weir form, which no longer
        depends on the setting. Bottom orifice: Cd * a * w * sqrt(2 g y) above the critical
        head h_c = Cd / 0.414 * a w / (2 (a + w)), the weir form (y / h_c)^1.5 below it.
        """
        if self.kind == BOTTOM:
            return self._bottom(max(0.0, min(1.0, setting)) * self.height, depth - self.offset)
        y = depth - self.offset
        a = max(0.0, min(1.0, setting)) * self.height
        if y <= 0.0 or a <= 0.0:
            return 0.0
        if y < a:
            return self.cd * self.width * math.sqrt(G) * y**1.5
        return self.cd * a * self.width * math.sqrt(2.0 * G * (y - a / 2.0))

    @property
    def knee(self) -> float:
        """The depth above the tank bottom where the fully open outflow changes form (weir to
        orifice flow): the top of a side opening, the critical head above a bottom one."""
        if self.kind == BOTTOM:
            return self.offset + self._critical(self.height)
        return self.height + self.offset

    def setting_for_flow(self, flow: float, depth: float) -> float:
        """The setting (0..1) whose free outflow at ``depth`` is ``flow``; 1 if out of reach."""
        if self.kind == BOTTOM:
            return self._bottom_setting(flow, depth)
        y = depth - self.offset
        if flow <= 0.0 or y <= 0.0:
            return 0.0
        a_top = min(self.height, y)  # the flow stops growing once the opening is above water
        if flow >= self.flow(1.0, depth) or flow >= self._submerged(a_top, y):
            return 1.0
        # q(a) = K a sqrt(y - a/2) is increasing for a <= y: 40 halvings of [0, a_top]. The
        # closed-form root decides every halving but the few next to it (where the flow itself
        # is compared), so the result is the bisection's to the last bit, in a fifth of the time.
        root = self._opening(flow, y, a_top)
        below, above = root * (1.0 - 1e-9), root * (1.0 + 1e-9)
        lo, hi = 0.0, a_top
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            if mid < below or (mid <= above and self._submerged(mid, y) < flow):
                lo = mid
            else:
                hi = mid
        return min(1.0, 0.5 * (lo + hi) / self.height)

    def _opening(self, flow: float, y: float, a_top: float) -> float:
        """The opening a in (0, a_top) with ``_submerged(a, y) == flow`` (a_top <= y).

        q = K a sqrt(y - a/2) with K = Cd w sqrt(2g) is increasing for a <= y; in t = a / y
        it is the cubic t^2 (1 - t/2) = rho, rho = (q / K)^2 / y^3 in (0, 1/2], whose root in
        (0, 1] is t = 2/3 + 4/3 cos((arccos(1 - 27 rho / 8) - 2 pi) / 3); for small rho, where
        that formula cancels, t = sqrt(rho) (1 + sqrt(rho) / 4). Three Newton steps polish it
        to rounding; the bracket [0, a_top] keeps it there."""
        k = self.cd * self.width * math.sqrt(2.0 * G)
        rho = (flow / k) ** 2 / y**3
        if rho < 1e-3:
            t = math.sqrt(rho) * (1.0 + 0.25 * math.sqrt(rho))
        else:
            t = 2.0 / 3.0 + 4.0 / 3.0 * math.cos(
                (math.acos(max(-1.0, 1.0 - 3.375 * rho)) - 2.0 * math.pi) / 3.0
            )
        for _ in range(3):
            slope = t * (2.0 - 1.5 * t)
            if slope <= 0.0:
                break
            t -= (t * t * (1.0 - 0.5 * t) - rho) / slope
        return min(max(t * y, 0.0), a_top)

    def _submerged(self, a: float, y: float) -> float:
        return self.cd * a * self.width * math.sqrt(2.0 * G * max(y - a / 2.0, 0.0))

    def _critical(self, a: float) -> float:
        """SWMM's critical head of a bottom opening a high: (Cd / 0.414) * area / perimeter."""
        return self.cd / 0.414 * (a * self.width) / (2.0 * (a + self.width))

    def _bottom(self, a: float, y: float) -> float:
        if y <= 0.0 or a <= 0.0:
            return 0.0
        q_orifice = self.cd * a * self.width * math.sqrt(2.0 * G)
        hc = self._critical(a)
        if y < hc:
            return q_orifice * math.sqrt(hc) * (y / hc) ** 1.5
        return q_orifice * math.sqrt(y)

    def _bottom_setting(self, flow: float, depth: float) -> float:
        y = depth - self.offset
        if flow <= 0.0 or y <= 0.0:
            return 0.0
        if flow >= self.flow(1.0, depth):
            return 1.0
        # the flow increases with the opening in both forms (weir: 0.828 sqrt(2g) (a + w) y^1.5)
        return _invert(self.flow, flow, depth)


TRANSVERSE, SIDEFLOW = "TRANSVERSE", "SIDEFLOW"


@dataclass(frozen=True)
class Weir:
    """A rectangular weir (TRANSVERSE or SIDEFLOW) as a tank's controlled outlet.

    As SWMM's ``weir_getInflow``: the setting lowers the opening from the crown, the effective
    crest is ``offset + (1 - setting) * height``; below the crown the flow is the weir equation
    on the head above the effective crest (transverse ``Cw L h^1.5``, side flow
    ``Cw L h^(5/3)``); above the crown (a surcharged weir) it is an orifice through the opening,
    ``q_crown * sqrt((h - a/2) / (a/2))`` with ``a = setting * height`` and ``q_crown`` the weir
    flow with the water at the crown, continuous there. ``cd`` is the weir coefficient in the
    model's units (SI: m^0.5/s). End contractions are not modelled (refused at load).
    """

    name: str
    height: float  # opening, crest to crown, m
    width: float  # crest length, m
    cd: float  # weir coefficient (SI)
    offset: float = 0.0  # crest above the tank bottom, m
    kind: str = TRANSVERSE

    def _weir(self, head: float) -> float:
        if head <= 0.0:
            return 0.0
        exp = 5.0 / 3.0 if self.kind == SIDEFLOW else 1.5
        return self.cd * self.width * head**exp

    def flow(self, setting: float, depth: float) -> float:
        """Free outflow (m3/s) at ``setting`` (0..1) and tank ``depth`` (m)."""
        a = max(0.0, min(1.0, setting)) * self.height
        if a <= 0.0:
            return 0.0
        crest = self.offset + self.height - a
        head = depth - crest
        if head <= a:
            return self._weir(head)
        return self._weir(a) * math.sqrt((head - a / 2.0) / (a / 2.0))

    @property
    def knee(self) -> float:
        """The crown: weir flow below, orifice flow above."""
        return self.offset + self.height

    def setting_for_flow(self, flow: float, depth: float) -> float:
        """The setting (0..1) whose free outflow at ``depth`` is ``flow``; 1 if out of reach.

        The flow increases with the setting (the crest drops, the opening grows)."""
        if flow <= 0.0 or depth <= self.offset:
            return 0.0
        if flow >= self.flow(1.0, depth):
            return 1.0
        return _invert(self.flow, flow, depth)


def _invert(flow_of: Callable[[float, float], float], flow: float, depth: float) -> float:
    """The setting in (0, 1) where ``flow_of(setting, depth)``, increasing in the setting,
    equals ``flow`` (0 < flow < flow_of(1, depth)); Brent's method."""
    from scipy.optimize import brentq  # here: scipy.optimize is slow to import

    return float(brentq(lambda s: flow_of(s, depth) - flow, 0.0, 1.0, xtol=1e-12))


PUMP_TYPES = ("TYPE1", "TYPE2", "TYPE3", "TYPE4")


@dataclass(frozen=True)
class Pump:
    """A pump as a tank's controlled outlet: SWMM's ``pump_getInflow`` for curves of type 1 to 4.

    The setting is SWMM's speed setting: it scales the curve's flow (``flow = setting *
    curve(x)``). ``x`` is the tank's volume (TYPE1, a step function), its depth (TYPE2 steps,
    TYPE4 linear between points) or the head the pump lifts against (TYPE3, linear between
    points): with free outflow (the downstream node dry) that is ``lift - depth``, ``lift`` the
    downstream node's invert above the tank's. Linear curves are held at their end values
    outside the points (SWMM's ``table_lookup``); step curves take the flow of the first point
    whose x exceeds the value, the last one beyond (``table_intervalLookup``). ``points`` are
    (x, flow) in SI (m3 or m, m3/s). An empty tank pumps nothing.
    """

    name: str
    curve_type: str  # TYPE1 .. TYPE4
    points: tuple[tuple[float, float], ...]
    lift: float = 0.0  # TYPE3: downstream invert minus the tank's invert, m
    volume_of: Callable[[float], float] | None = field(default=None, compare=False, repr=False)

    @property
    def kind(self) -> str:
        return self.curve_type

    def curve_flow(self, depth: float) -> float:
        """The pump curve's flow (m3/s) at tank ``depth``, at full speed."""
        if depth <= 0.0:
            return 0.0
        if self.curve_type == "TYPE1":
            x = self.volume_of(depth) if self.volume_of is not None else depth
        elif self.curve_type == "TYPE3":
            x = max(self.lift - depth, 0.0)
        else:
            x = depth
        if self.curve_type in ("TYPE1", "TYPE2"):
            return max(0.0, next((q for xi, q in self.points if x < xi), self.points[-1][1]))
        return max(0.0, _lookup(self.points, x))

    def flow(self, setting: float, depth: float) -> float:
        """Outflow (m3/s) at ``setting`` (0..1, the speed) and tank ``depth`` (m)."""
        return max(0.0, min(1.0, setting)) * self.curve_flow(depth)

    @property
    def knee(self) -> float:
        """The first depth (above 0) where the fully open flow's form changes: a breakpoint of
        the curve in depth terms (the first chord of the outflow bound ends there)."""
        if self.curve_type == "TYPE3":
            depths = [self.lift - x for x, _ in self.points]
        elif self.curve_type == "TYPE1" and self.volume_of is not None:
            depths = [_depth_at(self.volume_of, x) for x, _ in self.points]
        else:
            depths = [x for x, _ in self.points]
        positive = [d for d in depths if d > 1e-9]
        return min(positive) if positive else 1e-3

    def setting_for_flow(self, flow: float, depth: float) -> float:
        """The speed (0..1) pumping ``flow`` at ``depth``: ``flow / curve(depth)``; 1 if out of
        reach, 0 if the curve gives nothing there."""
        full = self.curve_flow(depth)
        if flow <= 0.0 or full <= 0.0:
            return 0.0
        return min(1.0, flow / full)


def _lookup(points: tuple[tuple[float, float], ...], x: float) -> float:
    """SWMM's ``table_lookup``: linear between points, the end values outside them."""
    if x <= points[0][0]:
        return points[0][1]
    for (x0, y0), (x1, y1) in zip(points[:-1], points[1:], strict=True):
        if x <= x1:
            return y0 if x1 == x0 else y0 + (y1 - y0) * (x - x0) / (x1 - x0)
    return points[-1][1]


def _depth_at(volume_of: Callable[[float], float], volume: float) -> float:
    """The depth whose volume is ``volume`` (bisection on the increasing ``volume_of``)."""
    from scipy.optimize import brentq

    if volume <= 0.0:
        return 0.0
    hi = 1.0
    while volume_of(hi) < volume and hi < 1e4:
        hi *= 2.0
    return float(brentq(lambda d: volume_of(d) - volume, 0.0, hi, xtol=1e-9))


@dataclass(frozen=True)
class FreeConduit:
    """The uncontrolled outlet of a tank drained by a conduit (no orifice, weir or pump).

    Its flow is Manning's normal flow of the conduit at the flow depth ``depth - offset``
    (capped at the conduit's height), for circular and rectangular sections; the setting does
    not change it (:meth:`setting_for_flow` is always 1). A passive tank of the internal model
    uses only its flow at full depth (the linear reservoir's ``beta``).
    """

    name: str
    shape: str  # CIRCULAR, RECT_CLOSED or RECT_OPEN
    height: float  # m (the diameter of a circular conduit)
    width: float  # m (rectangular sections)
    roughness: float  # Manning n
    slope: float  # invert slope
    offset: float = 0.0  # the conduit's inlet above the tank bottom, m
    barrels: int = 1

    @property
    def kind(self) -> str:
        return "conduit"

    def _area_radius(self, y: float) -> tuple[float, float]:
        if self.shape == "CIRCULAR":
            r = self.height / 2.0
            theta = 2.0 * math.acos(max(-1.0, min(1.0, 1.0 - y / r)))
            area = r * r * (theta - math.sin(theta)) / 2.0
            perimeter = r * theta
        else:
            area = self.width * y
            closed = self.shape == "RECT_CLOSED" and y >= self.height
            perimeter = self.width + 2.0 * y + (self.width if closed else 0.0)
        return area, area / perimeter if perimeter > 0.0 else 0.0

    def flow(self, setting: float, depth: float) -> float:
        """Manning's flow (m3/s) at tank ``depth``; ``setting`` is ignored."""
        y = min(depth - self.offset, self.height)
        if y <= 0.0:
            return 0.0
        area, radius = self._area_radius(y)
        v = radius ** (2.0 / 3.0) * math.sqrt(self.slope) / self.roughness
        return self.barrels * area * v

    @property
    def knee(self) -> float:
        return self.offset + self.height

    def setting_for_flow(self, flow: float, depth: float) -> float:
        return 1.0


@dataclass(frozen=True)
class Chained:
    """An orifice, weir or pump reached from the tank through a chain of conduits.

    The structure sees the tank's water level (the conduits hold no head loss: the structure
    backs the water up to the tank): its depth is the tank's depth plus ``shift``, the tank's
    invert above the invert of the node the structure leaves. The conduits pass at most their
    own flow: the first one Manning's flow at the tank's depth (as :class:`FreeConduit`), the
    further ones their full-flow ``capacity``. The outflow is the least of the three; the
    setting acts on the structure (named by it, as SWMM's control rules).
    """

    inner: Orifice | Weir | Pump
    shift: float  # m: the tank's invert minus the invert of the structure's upstream node
    conduit: FreeConduit  # the conduit leaving the tank
    capacity: float = math.inf  # m3/s: the least full flow of the further conduits
    via: tuple[str, ...] = ()  # the conduits, from the tank on

    @property
    def name(self) -> str:
        return self.inner.name

    @property
    def kind(self) -> str:
        return self.inner.kind

    def _cap(self, depth: float) -> float:
        return min(self.conduit.flow(1.0, depth), self.capacity)

    def flow(self, setting: float, depth: float) -> float:
        """Outflow (m3/s) at ``setting`` and the tank's ``depth`` (m)."""
        if depth <= 0.0:
            return 0.0
        return min(self.inner.flow(setting, depth + self.shift), self._cap(depth))

    @property
    def knee(self) -> float:
        """The first change of form above the tank's bottom: the structure's knee or the
        conduit's crown, whichever is lower."""
        knees = [k for k in (self.inner.knee - self.shift, self.conduit.knee) if k > 1e-9]
        return min(knees) if knees else 1e-3

    def setting_for_flow(self, flow: float, depth: float) -> float:
        """The structure's setting passing ``flow``; 1 when the conduits pass no more."""
        if flow >= self._cap(depth):
            return 1.0
        return self.inner.setting_for_flow(flow, depth + self.shift)


Outlet = Orifice | Weir | Pump | FreeConduit | Chained
