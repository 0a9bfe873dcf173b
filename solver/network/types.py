"""What a network is: its tanks, inflows, CSO structures, weights and flow limits.

Built from a description and its SWMM model by :mod:`solver.network.build`; loaded by name or
path by :mod:`solver.network.load`.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property
from pathlib import Path

import numpy as np

from solver.network.curves import StorageCurve
from solver.network.description import MODEL_EVENT
from solver.network.outlets import Chained, FreeConduit, Outlet, Pump, Weir
from solver.swmm import Event


def outlet_text(o: Outlet) -> str:
    """``bottom orifice 1``, ``transverse weir W1 after conduits C1``, ``conduit C0``."""
    if isinstance(o, Chained):
        return f"{outlet_text(o.inner)} after conduits {', '.join(o.via)}"
    what = {Weir: "weir", Pump: "pump", FreeConduit: ""}.get(type(o), "orifice")
    return f"{o.kind.lower()} {what} {o.name}".replace("  ", " ").strip()


class NetworkError(ValueError):
    """A network description that does not match its SWMM model, or that is invalid."""


@dataclass(frozen=True)
class Tank:
    name: str
    area: float  # m2: the constant area, or the mean area (max volume / max depth) of a curve
    max_depth: float  # m
    orifice: Outlet  # the outlet (an orifice or a weir)
    controlled: bool
    receiving: str  # a receiving water of the network
    overflow_weight: float
    downstream: str  # a tank name, or "WWTP"
    delay: int  # steps from this outlet to the downstream tank
    curve: StorageCurve | None = None  # None: constant area ``area``
    # the internal model's volume-flow coefficient (1/s) where it is identified against SWMM
    # (solver/studies/identify.py) instead of taken from the orifice; None: max outflow / max volume
    model_beta: float | None = None
    # the internal model's one-step error (m3, standard deviation) identified against SWMM
    # (solver/studies/calibration.py); None: none identified
    model_error: float | None = None
    # the cost of this tank's chance-constraint slacks (c and s, per m3); None: the network's
    # ``[weights] slack``
    slack_weight: float | None = None

    @property
    def max_volume(self) -> float:
        if self.curve is None:
            return self.area * self.max_depth
        return self.curve.volume(self.max_depth)

    def depth(self, volume: float) -> float:
        """The depth (m) at ``volume`` (m3): ``volume / area``, or the storage curve's inverse."""
        if self.curve is None:
            return volume / self.area
        return self.curve.depth(volume)

    def volume(self, depth: float) -> float:
        """The volume (m3) at ``depth`` (m): ``area * depth``, or the storage curve."""
        if self.curve is None:
            return self.area * depth
        return self.curve.volume(depth)

    def area_at(self, depth: float) -> float:
        """The surface area (m2) at ``depth`` (m): the constant area, or the storage curve's."""
        return self.area if self.curve is None else self.curve.area(depth)

    @property
    def figures(self) -> str:
        """The numbers the internal model uses, as ``network init`` and ``network check``
        print them: the full volume, the area from empty to full, the full outflow."""
        a0, a1 = self.area_at(0.0), self.area_at(self.max_depth)
        area = f"{a0:.1f}" if abs(a1 - a0) < 0.05 else f"{a0:.1f}..{a1:.1f}"
        return (
            f"{self.max_volume:>10.1f} m3, depth {self.max_depth:.3f} m, area {area} m2,"
            f" max outflow {self.max_flow:.4f} m3/s"
        )

    @property
    def max_flow(self) -> float:
        """Outflow with the orifice fully open at full depth (m3/s)."""
        return self.orifice.flow(1.0, self.max_depth)

    @property
    def beta(self) -> float:
        """Volume-flow coefficient of the linear reservoir, max outflow / max volume (1/s), or
        the identified :attr:`model_beta` where one is given."""
        if self.model_beta is not None:
            return self.model_beta
        return self.max_flow / self.max_volume

    def outflow_segments(self, rel_tol: float = 0.05) -> tuple[tuple[float, float], ...]:
        """Lines ``(a, b)`` with ``min_j (a_j + b_j V)`` <= the fully open outflow at volume V.

        The piecewise-linear interpolation of the orifice curve at breakpoints chosen so that it
        stays within ``rel_tol`` below the curve, which is concave above the knee
        (:attr:`Orifice.knee`). The first line, the chord from empty to the knee, lies a little
        above SWMM's weir form (y^1.5) there: by at most 0.0006-0.0022 m3/s for V2, V3, V4, V6
        (measured on a 2001-point grid); it meets the next line with the same slope, so the
        bound is concave. The paper's linear bound ``beta V`` is the single chord from empty to
        full; it passes only half the real flow at a quarter of the depth, so MPC holds a
        standing dry-weather volume in every tank.
        """

        def f(v: float) -> float:
            return self.orifice.flow(1.0, self.depth(v))

        vmax = self.max_volume
        knee = min(self.orifice.knee, self.max_depth)
        v_open = knee * self.area if self.curve is None else self.curve.volume(knee)
        points = [0.0, v_open]
        grid = np.linspace(0.0, 1.0, 41)[1:]
        while points[-1] < vmax * (1 - 1e-12):
            v0 = points[-1]
            best = vmax
            for v1 in np.geomspace(v0 * 1.05 if v0 > 0 else vmax * 1e-3, vmax, 200):
                vs = v0 + grid * (v1 - v0)
                chord = f(v0) + (f(v1) - f(v0)) * grid
                true = np.array([f(v) for v in vs])
                if (true - chord > rel_tol * np.maximum(true, 1e-12)).any():
                    break
                best = v1
            points.append(max(best, v0 * 1.05))
            points[-1] = min(points[-1], vmax)
        lines = []
        for v0, v1 in zip(points[:-1], points[1:], strict=True):
            b = (f(v1) - f(v0)) / (v1 - v0)
            lines.append((f(v0) - b * v0, b))
        slopes = [b for _, b in lines]
        if any(s2 > s1 * (1 + 1e-9) for s1, s2 in zip(slopes, slopes[1:], strict=False)):
            raise NetworkError(f"tank {self.name}: outflow curve is not concave; cannot bound it")
        return tuple(lines)


@dataclass(frozen=True)
class Inflow:
    name: str
    links: tuple[str, ...]
    tank: str
    delay: int
    subcatchments: tuple[str, ...] = ()  # run-off measured at the subcatchment (no link)


@dataclass(frozen=True)
class CSOStructure:
    name: str  # SWMM node
    label: str  # name in the paper's tables
    receiving: str


@dataclass(frozen=True)
class Weights:
    river_creek_flow: float  # per m3/s of overflow, times the receiving water's weight
    wwtp_flow: float
    roughness: float
    slack: float


@dataclass(frozen=True)
class FlowLimit:
    """``sum of the outflows of tanks`` <= ``max_flow`` (m3/s): a capacity of ``link``."""

    link: str
    max_flow: float
    tanks: tuple[str, ...]  # the controlled tanks whose outlet path crosses the link


@dataclass(frozen=True)
class LimitFlow:
    """The flow (m3/s) some settings pass through a limit's link with every tank full."""

    link: str
    max_flow: float
    flow: float

    @property
    def holds(self) -> bool:
        return self.flow <= self.max_flow * (1 + 1e-9)


#: how messages name each kind of safe rule
SAFE_RULE_LABELS = {
    "computed": "computed within the limits",
    "settings": "fixed settings",
    "static": "fully open",
    "bc": "base case",
}


@dataclass(frozen=True)
class SafeRule:
    """The settings in force when no valid plan is (:mod:`solver.network.safe_rule`)."""

    kind: str  # "computed", "settings", "static" (fully open) or "bc" (the base case)
    settings: dict[str, float]  # one per controlled outlet
    chosen: bool  # named by [safe_rule]; False: the default
    flows: tuple[LimitFlow, ...] = ()  # per limit, under this rule, every tank full
    all_open: tuple[LimitFlow, ...] = ()  # per limit, fully open, every tank full
    note: str = ""  # why the default is not the base case (empty: it is, or there is none)

    @property
    def label(self) -> str:
        return SAFE_RULE_LABELS[self.kind]

    @property
    def title(self) -> str:
        """The rule's name with its settings, as the warnings name it:
        ``computed within the limits: 1 = 0.0399, 2 = 0.0399``."""
        values = ", ".join(f"{o} = {s:.4g}" for o, s in self.settings.items())
        return f"{self.label}: {values}" if values else self.label

    @property
    def breaks(self) -> tuple[LimitFlow, ...]:
        return tuple(f for f in self.flows if not f.holds)

    def to_dict(self) -> dict[str, object]:
        return {
            "rule": self.kind,
            "label": self.label,
            "title": self.title,
            "settings": dict(self.settings),
            "chosen": self.chosen,
            "limits": [
                {"link": f.link, "max_flow": f.max_flow, "flow": f.flow, "all_open": a.flow}
                for f, a in zip(self.flows, self.all_open, strict=True)
            ],
        }


@dataclass(frozen=True)
class EFDParams:
    """Equal filling degree: base settings, the emptiest tank's throttle, the trigger (m)."""

    base: dict[str, float]
    throttle: dict[str, float]
    trigger_depth: float


@dataclass(frozen=True)
class Network:
    name: str
    inp_path: Path
    dt: float
    tanks: tuple[Tank, ...]
    inflows: tuple[Inflow, ...]
    csos: tuple[CSOStructure, ...]
    weights: Weights
    wwtp_outfall: str
    wwtp_tanks: tuple[str, ...]  # the tanks whose outlets drain to the treatment plant
    events: dict[str, Event] = field(repr=False)
    gauges: tuple[str, ...] = ()  # rain gauges, in the description's order
    receiving_waters: dict[str, float] = field(default_factory=dict)  # name -> weight
    limits: tuple[FlowLimit, ...] = ()
    bc_settings: dict[str, float] | None = None  # None: no base case for this network
    efd: EFDParams | None = None  # None: no equal-filling-degree rule for this network
    # the settings in force when no valid plan is; None: fully open (a Network built by hand)
    safe: SafeRule | None = None
    figure_tanks: tuple[str, ...] = ()  # the tanks of the volume figures
    figure_windows: dict[str, tuple[float, float]] = field(default_factory=dict)  # event -> days
    default_event: str = MODEL_EVENT
    display_units: str = "si"  # "si" or "us": what reports and the dashboard show (SI inside)

    @cached_property
    def tank_index(self) -> dict[str, int]:
        return {t.name: i for i, t in enumerate(self.tanks)}

    @cached_property
    def controlled(self) -> tuple[Tank, ...]:
        """The tanks with a controlled outlet, in the tanks' order (built once: the
        controller reads it at every step)."""
        return tuple(t for t in self.tanks if t.controlled)

    def slack_weights(self, own: bool = True) -> np.ndarray:
        """Each tank's chance-constraint slack weight (per m3): its own ``slack_weight`` where
        it has one (``own``), else ``weights.slack``."""
        w = self.weights.slack
        return np.array(
            [w if t.slack_weight is None or not own else t.slack_weight for t in self.tanks]
        )

    @property
    def safe_rule(self) -> SafeRule:
        """The safe rule (:mod:`solver.network.safe_rule`); fully open where none was built."""
        if self.safe is not None:
            return self.safe
        return SafeRule("static", {t.orifice.name: 1.0 for t in self.controlled}, False)

    @property
    def passive(self) -> tuple[Tank, ...]:
        return tuple(t for t in self.tanks if not t.controlled)

    @property
    def wwtp_tank(self) -> str:
        """The one tank draining to the treatment plant (the paper's T1)."""
        if len(self.wwtp_tanks) != 1:
            raise NetworkError(
                f"{self.name}: {len(self.wwtp_tanks)} tanks drain to the treatment plant "
                f"({', '.join(self.wwtp_tanks)}), not one"
            )
        return self.wwtp_tanks[0]

    def with_orifice_betas(self) -> Network:
        """This network with every tank's identified ``model_beta`` dropped: the passive tanks
        drain by the orifice's line, as in the paper (itself when none is given)."""
        if all(t.model_beta is None for t in self.tanks):
            return self
        return replace(self, tanks=tuple(replace(t, model_beta=None) for t in self.tanks))

    def tank(self, name: str) -> Tank:
        return self.tanks[self.tank_index[name]]

    def event(self, name: str | None = None) -> Event:
        """The event ``name``; None: the network's default event."""
        if name is None:
            name = self.default_event
        try:
            return self.events[name]
        except KeyError:
            known = ", ".join(sorted(self.events))
            raise NetworkError(f"unknown event {name!r}; this network has: {known}") from None

    def structures(self) -> list[tuple[str, str, str]]:
        """All overflow structures as (swmm node, report label, receiving water)."""
        return [(t.name, t.name, t.receiving) for t in self.tanks] + [
            (c.name, c.label, c.receiving) for c in self.csos
        ]

    def summary(self) -> str:
        """A few lines a person can check: tanks, volumes, outlets, receiving waters."""
        out = [f"{self.name}: {len(self.tanks)} tanks, dt {self.dt:g} s, {self.inp_path.name}"]
        for t in self.tanks:
            ctrl = " (controlled)" if t.controlled else ""
            delay = f", delay {t.delay}" if t.downstream != "WWTP" else ""
            out.append(
                f"  {t.name:<10} {t.figures}\n  {'':<10} {outlet_text(t.orifice)}{ctrl}"
                f" -> {t.downstream}{delay}; overflow to {t.receiving}"
            )
        controlled = ", ".join(t.orifice.name for t in self.controlled)
        out.append(f"  controlled outlets: {controlled or 'none'}")
        waters = ", ".join(f"{r} (weight {w:g})" for r, w in self.receiving_waters.items())
        out.append(f"  receiving waters: {waters}")
        out.append(f"  treatment plant: {self.wwtp_outfall} (from {', '.join(self.wwtp_tanks)})")
        for lim in self.limits:
            tanks = ", ".join(lim.tanks)
            out.append(f"  limit: link {lim.link} <= {lim.max_flow:g} m3/s ({tanks})")
        rules = [n for n, v in (("bc", self.bc_settings), ("efd", self.efd)) if v is not None]
        out.append(f"  rule-based controllers: {', '.join(rules) or 'none'}")
        rule = self.safe_rule
        why = "[safe_rule]" if rule.chosen else "the default"
        out.append(f"  safe rule: {rule.title} ({why})")
        for f, a in zip(rule.flows, rule.all_open, strict=True):
            verdict = "holds" if f.holds else "BREAKS the limit"
            out.append(
                f"    link {f.link}: {f.flow:.3f} m3/s with every tank full, limit "
                f"{f.max_flow:g} m3/s ({verdict}; fully open: {a.flow:.3f} m3/s)"
            )
        out.append(f"  events: {', '.join(sorted(self.events))} (default {self.default_event})")
        return "\n".join(out)
