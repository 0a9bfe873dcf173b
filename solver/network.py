"""The network description: SWMM model + a small TOML file -> everything the controllers need.

Physical parameters are read from the .inp (storage curves, orifice geometry, topology); the TOML
file adds receiving waters, weights, delays and inflow measurement points. A second network is a
second TOML file, not new code.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from functools import cached_property
from importlib import resources
from pathlib import Path

import numpy as np

from solver.inp import Event, InpError, find_events, read_sections

G = 9.81  # m/s2, as in SWMM


class NetworkError(ValueError):
    """A network description that does not match its SWMM model."""


@dataclass(frozen=True)
class Orifice:
    """A side orifice with a rectangular opening (SWMM RECT_CLOSED), crest at the tank bottom."""

    name: str
    height: float  # full opening, m
    width: float  # m
    cd: float  # discharge coefficient
    offset: float = 0.0  # crest above the tank bottom, m

    def flow(self, setting: float, depth: float) -> float:
        """Free outflow (m3/s) at ``setting`` (0..1) and tank ``depth`` (m), as SWMM computes it.

        Fully submerged opening: Cd * a * w * sqrt(2 g (y - a/2)) with a = setting * height.
        Partly submerged (y < a): SWMM's weir form, which no longer depends on the setting.
        """
        y = depth - self.offset
        a = max(0.0, min(1.0, setting)) * self.height
        if y <= 0.0 or a <= 0.0:
            return 0.0
        if y < a:
            return self.cd * self.width * math.sqrt(G) * y**1.5
        return self.cd * a * self.width * math.sqrt(2.0 * G * (y - a / 2.0))

    def setting_for_flow(self, flow: float, depth: float) -> float:
        """The setting (0..1) whose free outflow at ``depth`` is ``flow``; 1 if out of reach."""
        y = depth - self.offset
        if flow <= 0.0 or y <= 0.0:
            return 0.0
        a_top = min(self.height, y)  # the flow stops growing once the opening is above water
        if flow >= self.flow(1.0, depth) or flow >= self._submerged(a_top, y):
            return 1.0
        # q(a) = K a sqrt(y - a/2) is increasing for a <= y: bisection is exact enough and safe.
        lo, hi = 0.0, a_top
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            if self._submerged(mid, y) < flow:
                lo = mid
            else:
                hi = mid
        return min(1.0, 0.5 * (lo + hi) / self.height)

    def _submerged(self, a: float, y: float) -> float:
        return self.cd * a * self.width * math.sqrt(2.0 * G * max(y - a / 2.0, 0.0))


@dataclass(frozen=True)
class Tank:
    name: str
    area: float  # m2 (constant-area storage curve)
    max_depth: float  # m
    orifice: Orifice
    controlled: bool
    receiving: str  # "river" | "creek"
    overflow_weight: float
    downstream: str  # a tank name, or "WWTP"
    delay: int  # steps from this outlet to the downstream tank

    @property
    def max_volume(self) -> float:
        return self.area * self.max_depth

    @property
    def max_flow(self) -> float:
        """Outflow with the orifice fully open at full depth (m3/s)."""
        return self.orifice.flow(1.0, self.max_depth)

    @property
    def beta(self) -> float:
        """Volume-flow coefficient of the linear reservoir, max outflow / max volume (1/s)."""
        return self.max_flow / self.max_volume

    def outflow_segments(self, rel_tol: float = 0.05) -> tuple[tuple[float, float], ...]:
        """Lines ``(a, b)`` with ``min_j (a_j + b_j V)`` <= the fully open outflow at volume V.

        The piecewise-linear interpolation of the orifice curve at breakpoints chosen so that it
        stays within ``rel_tol`` below the curve, which is concave above the opening height. The
        first line, the chord from empty to the opening height, lies a little above SWMM's weir
        form (y^1.5) there: by at most 0.0006-0.0022 m3/s for V2, V3, V4, V6 (measured on a
        2001-point grid); it meets the next line with the same slope, so the bound is concave.
        The paper's linear bound ``beta V`` is the single chord from empty to full; it passes
        only half the real flow at a quarter of the depth, so MPC holds a standing dry-weather
        volume in every tank.
        """

        def f(v: float) -> float:
            return self.orifice.flow(1.0, v / self.area)

        vmax = self.max_volume
        v_open = min(self.orifice.height + self.orifice.offset, self.max_depth) * self.area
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


@dataclass(frozen=True)
class CSOStructure:
    name: str  # SWMM node
    label: str  # name in the paper's tables
    receiving: str


@dataclass(frozen=True)
class Weights:
    river_creek_flow: float
    wwtp_flow: float
    roughness: float
    slack: float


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
    wwtp_tank: str
    events: dict[str, Event] = field(repr=False)
    gauges: tuple[str, ...] = ()  # rain gauges, in the description's order

    @cached_property
    def tank_index(self) -> dict[str, int]:
        return {t.name: i for i, t in enumerate(self.tanks)}

    @property
    def controlled(self) -> tuple[Tank, ...]:
        return tuple(t for t in self.tanks if t.controlled)

    @property
    def passive(self) -> tuple[Tank, ...]:
        return tuple(t for t in self.tanks if not t.controlled)

    def tank(self, name: str) -> Tank:
        return self.tanks[self.tank_index[name]]

    def event(self, name: str) -> Event:
        try:
            return self.events[name]
        except KeyError:
            known = ", ".join(sorted(self.events))
            raise NetworkError(f"unknown event {name!r}; this network has: {known}") from None

    def summary(self) -> str:
        """A few lines a person can check: tanks, volumes, outlets, receiving waters."""
        out = [f"{self.name}: {len(self.tanks)} tanks, dt {self.dt:g} s, {self.inp_path.name}"]
        for t in self.tanks:
            ctrl = " (controlled)" if t.controlled else ""
            delay = f", delay {t.delay}" if t.downstream != "WWTP" else ""
            out.append(
                f"  {t.name:<10} {t.max_volume:>10.1f} m3  outlet {t.orifice.name}{ctrl}"
                f" -> {t.downstream}{delay}; overflow to {t.receiving}"
            )
        out.append(f"  controlled outlets: {', '.join(t.orifice.name for t in self.controlled)}")
        waters = dict.fromkeys(r for _, _, r in self.structures())
        out.append(f"  receiving waters: {', '.join(waters)}")
        out.append(f"  treatment plant: {self.wwtp_outfall}")
        out.append(f"  events: {', '.join(sorted(self.events))}")
        return "\n".join(out)

    def structures(self) -> list[tuple[str, str, str]]:
        """All overflow structures as (swmm node, report label, receiving water)."""
        return [(t.name, t.name, t.receiving) for t in self.tanks] + [
            (c.name, c.label, c.receiving) for c in self.csos
        ]


def _resolve_inp(spec: str, base: Path) -> Path:
    if spec.startswith("pystorms:"):
        from pystorms.networks import load_network as _pystorms_network

        return Path(_pystorms_network(spec.split(":", 1)[1]))
    path = Path(spec)
    return path if path.is_absolute() else base / path


def _downstream_map(sections: dict[str, list[list[str]]]) -> dict[str, list[str]]:
    graph: dict[str, list[str]] = {}
    for sec in ("CONDUITS", "ORIFICES", "WEIRS", "PUMPS", "OUTLETS"):
        for row in sections.get(sec, []):
            graph.setdefault(row[1], []).append(row[2])
    return graph


def _follow(start: str, graph: dict[str, list[str]], stops: set[str]) -> str:
    """Follow links downstream from ``start`` to the first node in ``stops``."""
    node, seen = start, set()
    while node not in stops:
        nxt = graph.get(node, [])
        if len(nxt) != 1 or node in seen:
            raise NetworkError(f"cannot follow the flow downstream of {node!r} (links: {nxt})")
        seen.add(node)
        node = nxt[0]
    return node


def build_network(description: dict, base: Path, inp_path: Path | None = None) -> Network:
    """Build a :class:`Network` from a parsed description and its SWMM model."""
    inp = inp_path or _resolve_inp(description["inp"], base)
    if not inp.exists():
        raise NetworkError(f"SWMM model not found: {inp}")
    sec = read_sections(inp)
    storage = {r[0]: r for r in sec.get("STORAGE", [])}
    curves: dict[str, list[tuple[float, float]]] = {}
    for row in sec.get("CURVES", []):
        vals = row[2:] if len(row) >= 4 and not _is_number(row[1]) else row[1:]
        curves.setdefault(row[0], []).append((float(vals[0]), float(vals[1])))
    orifices = {r[0]: r for r in sec.get("ORIFICES", [])}
    xsections = {r[0]: r for r in sec.get("XSECTIONS", [])}
    outfalls = {r[0] for r in sec.get("OUTFALLS", [])}
    graph = _downstream_map(sec)
    wwtp = description["wwtp_outfall"]
    if wwtp not in outfalls:
        raise NetworkError(f"outfall {wwtp!r} not in {inp}")
    stops = set(storage) | outfalls

    tanks: list[Tank] = []
    for td in description["tanks"]:
        name = td["name"]
        if name not in storage:
            raise NetworkError(f"tank {name!r} is not a storage node of {inp}")
        row = storage[name]
        max_depth = float(row[2])
        shape = row[4].upper()
        if shape == "TABULAR":
            pts = curves[row[5]]
            areas = {a for _, a in pts}
            if len(areas) != 1:
                raise NetworkError(f"tank {name}: only constant-area storage curves are supported")
            area = areas.pop()
        elif shape == "FUNCTIONAL":
            a, b, c = (float(x) for x in row[5:8])
            if b != 0.0:
                raise NetworkError(f"tank {name}: only constant-area storage curves are supported")
            area = a + c
        else:
            raise NetworkError(f"tank {name}: storage shape {shape} not supported")
        oname = td["orifice"]
        if oname not in orifices or orifices[oname][1] != name:
            raise NetworkError(f"orifice {oname!r} does not leave tank {name}")
        orow, xrow = orifices[oname], xsections[oname]
        if orow[3].upper() != "SIDE" or xrow[1].upper() not in ("RECT_CLOSED", "RECT_OPEN"):
            raise NetworkError(f"orifice {oname}: only rectangular side orifices are supported")
        orifice = Orifice(
            name=oname,
            height=float(xrow[2]),
            width=float(xrow[3]),
            cd=float(orow[5]),
            offset=float(orow[4]),
        )
        down = _follow(orow[2], graph, stops)
        downstream = "WWTP" if down == wwtp else down
        tanks.append(
            Tank(
                name=name,
                area=area,
                max_depth=max_depth,
                orifice=orifice,
                controlled=bool(td["controlled"]),
                receiving=td["receiving"],
                overflow_weight=float(td["overflow_weight"]),
                downstream=downstream,
                delay=int(td.get("delay", 0)),
            )
        )
    names = {t.name for t in tanks}
    for t in tanks:
        if t.downstream != "WWTP" and t.downstream not in names:
            raise NetworkError(f"tank {t.name} drains to {t.downstream}, which is not a tank")
    wwtp_tanks = [t.name for t in tanks if t.downstream == "WWTP"]
    if len(wwtp_tanks) != 1:
        raise NetworkError(f"exactly one tank must drain to the WWTP, found {wwtp_tanks}")

    conduits = {r[0]: r for r in sec.get("CONDUITS", [])}
    inflows: list[Inflow] = []
    for fd in description["inflows"]:
        targets = set()
        for link in fd["links"]:
            if link not in conduits:
                raise NetworkError(f"inflow {fd['name']}: link {link!r} is not a conduit")
            targets.add(_follow(conduits[link][2], graph, stops))
        if len(targets) != 1 or (tank := targets.pop()) not in names:
            raise NetworkError(f"inflow {fd['name']}: links must all drain to one tank")
        inflows.append(Inflow(fd["name"], tuple(fd["links"]), tank, int(fd.get("delay", 0))))

    junctions = {r[0] for r in sec.get("JUNCTIONS", [])}
    csos = []
    for cd in description.get("csos", []):
        if cd["name"] not in junctions:
            raise NetworkError(f"CSO structure {cd['name']!r} is not a junction of {inp}")
        csos.append(CSOStructure(cd["name"], cd.get("label", cd["name"]), cd["receiving"]))
    for r in [t.receiving for t in tanks] + [c.receiving for c in csos]:
        if r not in ("river", "creek"):
            raise NetworkError(f"receiving water must be 'river' or 'creek', not {r!r}")

    events = find_events(sec, list(description["gauges"]), description["event_series"])
    return Network(
        name=description["name"],
        inp_path=inp,
        dt=float(description["dt"]),
        tanks=tuple(tanks),
        inflows=tuple(inflows),
        csos=tuple(csos),
        weights=Weights(**description["weights"]),
        wwtp_outfall=wwtp,
        wwtp_tank=wwtp_tanks[0],
        events=events,
        gauges=tuple(description["gauges"]),
    )


def _is_number(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


def available_networks() -> list[str]:
    return sorted(
        p.name.removesuffix(".toml")
        for p in resources.files("solver.networks").iterdir()
        if p.name.endswith(".toml")
    )


def load_network(name_or_path: str = "astlingen", inp_path: str | Path | None = None) -> Network:
    """Load a shipped description by name, or a description file by path."""
    path = Path(name_or_path)
    if path.suffix == ".toml" and path.exists():
        base = path.parent
        text = path.read_text(encoding="utf-8")
    else:
        res = resources.files("solver.networks") / f"{name_or_path}.toml"
        if not res.is_file():
            raise NetworkError(
                f"unknown network {name_or_path!r}; shipped: {', '.join(available_networks())}"
            )
        base = Path(str(res)).parent
        text = res.read_text(encoding="utf-8")
    try:
        desc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise NetworkError(f"{name_or_path}: {exc}") from exc
    try:
        return build_network(desc, base, Path(inp_path) if inp_path else None)
    except (KeyError, IndexError, InpError) as exc:
        raise NetworkError(f"{name_or_path}: incomplete description or model ({exc})") from exc

