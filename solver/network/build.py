"""Building a :class:`~solver.network.Network` from a checked description and its .inp.

The description has passed :func:`solver.network.description.check` (names exist, outlets drain
their tanks); what is refused here is what the internal model cannot represent, each refusal naming
the key (and its line) that asks for it. Every item (tank, inflow, limit) is built on its own and
every refusal is collected: :func:`model_problems` gives them all as problems (``network check``
lists them with the others), :meth:`Builder.network` raises with all of them.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

from solver.network.curves import StorageCurve, constant, functional, tabular
from solver.network.description import (
    MODEL_EVENT,
    NetworkDescription,
    Problem,
    resolve_inp,
)
from solver.network.description.schema import (
    InflowSpec,
    LimitSpec,
    TankSpec,
    line_of,
    path_text,
)
from solver.network.outlets import (
    BOTTOM,
    SIDE,
    SIDEFLOW,
    TRANSVERSE,
    Chained,
    Orifice,
    Outlet,
    Pump,
    Weir,
)
from solver.network.pumps import conduit_outlet, free_conduit, full_capacity, node_invert, pump
from solver.network.safe_rule import safe_rule
from solver.network.types import (
    CSOStructure,
    EFDParams,
    FlowLimit,
    Inflow,
    Network,
    NetworkError,
    Tank,
    Weights,
)
from solver.swmm import (
    Event,
    flow_units_of,
    inp_events,
    read_sections,
    si_sections,
    units_refusal,
)

if TYPE_CHECKING:
    pass

Loc = tuple[str | int, ...]
T = TypeVar("T")


def _is_number(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


def model_event(sections: dict[str, list[list[str]]]) -> Event:
    """The model's own simulation period (START/END in [OPTIONS]) as an event: the gauges read
    what the model gives them."""
    opts = {r[0].upper(): r[1] for r in sections.get("OPTIONS", []) if len(r) >= 2}

    def at(date: str, time: str) -> datetime:
        d, t = opts.get(date), opts.get(time, "00:00:00")
        if d is None:
            raise NetworkError(f"[OPTIONS] of the model has no {date}")
        t = t if t.count(":") == 2 else f"{t}:00"
        return datetime.strptime(f"{d} {t}", "%m/%d/%Y %H:%M:%S")

    return Event(MODEL_EVENT, at("START_DATE", "START_TIME"), at("END_DATE", "END_TIME"), {})


class BuildError(NetworkError):
    """One refusal of the builder: the problem (key path, line, message) and its text."""

    def __init__(self, problem: Problem, text: str) -> None:
        super().__init__(text)
        self.problem = problem


class Builder:
    def __init__(
        self, d: NetworkDescription, base: Path, inp_path: Path | None, lines: dict[Loc, int]
    ) -> None:
        self.d, self.lines = d, lines
        self.inp = inp_path or resolve_inp(d.inp, base)
        if not self.inp.exists():
            raise NetworkError(f"SWMM model not found: {self.inp}")
        # every number in SI (solver.swmm.units); the events: inp_events
        self.sec = si_sections(read_sections(self.inp, skip=("TIMESERIES",)))
        self.graph: dict[str, list[tuple[str, str]]] = {}  # node -> [(link, downstream node)]
        self.link_kind: dict[str, str] = {}  # link -> its section (CONDUITS, ORIFICES, ...)
        self.link_ends: dict[str, tuple[str, str]] = {}  # link -> (upstream, downstream node)
        for s in ("CONDUITS", "ORIFICES", "WEIRS", "PUMPS", "OUTLETS"):
            for row in self.sec.get(s, []):
                self.graph.setdefault(row[1], []).append((row[0], row[2]))
                self.link_kind[row[0]] = s
                self.link_ends[row[0]] = (row[1], row[2])
        self.storage = {r[0]: r for r in self.sec.get("STORAGE", [])}
        self.outfalls = {r[0] for r in self.sec.get("OUTFALLS", [])}
        self.stops = set(self.storage) | self.outfalls
        self.paths: dict[str, tuple[str, ...]] = {}  # tank -> links from the tank to a stop
        self.problems: list[BuildError] = []
        opts = {r[0].upper(): r[1].upper() for r in self.sec.get("OPTIONS", []) if len(r) >= 2}
        self.elevation_offsets = opts.get("LINK_OFFSETS", "DEPTH") == "ELEVATION"

    def fail(self, loc: Loc, message: str) -> BuildError:
        where = line_of(self.lines, loc)
        key = path_text(loc)
        text = f"{self.d.name}: {f'line {where}: ' if where else ''}{key}: {message}"
        return BuildError(Problem(key, where, message), text)

    def offset(self, value: str, node: str) -> float:
        """A structure's offset above ``node``'s invert ([OPTIONS] LINK_OFFSETS: DEPTH or
        ELEVATION)."""
        z = float(value)
        return z - node_invert(self, node) if self.elevation_offsets else z

    def follow(self, start: str, loc: Loc) -> tuple[str, tuple[str, ...]]:
        """The first tank or outfall downstream of ``start``, and the links on the way."""
        node, seen, links = start, set(), []
        while node not in self.stops:
            nxt = self.graph.get(node, [])
            if len(nxt) != 1 or node in seen:
                names = [lk for lk, _ in nxt]
                what = "nothing leaves it" if not nxt else f"the flow splits into {names}"
                raise self.fail(
                    loc,
                    f"cannot follow the flow downstream of {node!r} ({what}): the internal "
                    "model needs one path to a tank or an outfall",
                )
            seen.add(node)
            links.append(nxt[0][0])
            node = nxt[0][1]
        return node, tuple(links)

    def network(self) -> Network:
        d = self.d
        if (refusal := units_refusal(flow_units_of(self.sec))) is not None:
            raise self.fail(("inp",), refusal)
        if d.wwtp_outfall not in self.outfalls:
            raise self.fail(("wwtp_outfall",), f"outfall {d.wwtp_outfall!r} not in {self.inp}")
        built = self.tanks(list(enumerate(d.tanks)), {t.name for t in d.tanks})
        tanks = tuple(built.values())
        wwtp_tanks = tuple(t.name for t in tanks if t.downstream == "WWTP")
        inflows = self.inflows(list(enumerate(d.inflows)), {t.name for t in d.tanks})
        limits = self.limits(list(enumerate(d.limits)), built, complete=True)
        events, default = self.events()
        if self.problems:
            if len(self.problems) == 1:
                raise self.problems[0]
            listing = "".join(f"\n  {p}" for p in self.problems)
            raise NetworkError(f"{d.name}: {len(self.problems)} problem(s):{listing}")
        bc, efd = self.rules()
        return Network(
            name=d.name,
            inp_path=self.inp,
            dt=float(d.dt),
            tanks=tanks,
            inflows=inflows,
            csos=tuple(CSOStructure(c.name, c.label or c.name, c.receiving) for c in d.csos),
            weights=Weights(**d.weights.model_dump()),
            wwtp_outfall=d.wwtp_outfall,
            wwtp_tanks=wwtp_tanks,
            events=events,
            gauges=tuple(d.gauges),
            receiving_waters=d.receiving(),
            limits=limits,
            bc_settings=bc,
            efd=efd,
            safe=safe_rule(d.safe_rule, tanks, limits, bc),
            figure_tanks=tuple(d.figures.tanks) if d.figures else (),
            figure_windows={e: (w[0], w[1]) for e, w in d.figures.windows.items()}
            if d.figures
            else {},
            default_event=default,
            display_units=d.display_units,
        )

    def collect(self, loc: Loc, build: Callable[..., T], *args: Any) -> T | None:
        """``build(*args)``, or None with its refusal kept in :attr:`problems`."""
        try:
            return build(*args)
        except BuildError as exc:
            self.problems.append(exc)
            return None
        except (KeyError, IndexError, ValueError) as exc:  # a row too short, a bad number
            self.problems.append(self.fail(loc, f"cannot read the model here: {exc}"))
            return None

    def tanks(
        self, items: list[tuple[int, TankSpec]], names: set[str], ends: bool = True
    ) -> dict[int, Tank]:
        """The tanks that build, by index; each refusal in :attr:`problems`. With ``ends``, a
        tank draining to something that is not one of ``names`` (or the plant) is refused, and
        so are tanks none of which drains to the plant."""
        built: dict[int, Tank] = {}
        for i, td in items:
            tank = self.collect(("tanks", i), self.tank, i, td)
            if tank is not None:
                built[i] = tank
        if not ends:
            return built
        for i, t in built.items():
            if t.downstream != "WWTP" and t.downstream not in names:
                kind = "outfall" if t.downstream in self.outfalls else "storage node"
                extra = (
                    f", not the treatment plant {self.d.wwtp_outfall!r}"
                    if kind == "outfall"
                    else ", which is not one of the tanks (list that tank too)"
                )
                self.problems.append(
                    self.fail(("tanks", i, "orifice"), f"drains to {kind} {t.downstream!r}{extra}")
                )
        if (
            len(built) == len(items)
            and items
            and not any(t.downstream == "WWTP" for t in built.values())
        ):
            self.problems.append(self.fail(("tanks",), "no tank drains to the treatment plant"))
        return built

    def events(self) -> tuple[dict[str, Event], str]:
        """The events listed as time series of the gauges or, without them, the model's
        period, and the default event."""
        d = self.d
        events: dict[str, Event] = {}
        try:
            if d.event_series:
                events = inp_events(self.inp, list(d.gauges), d.event_series)
            else:
                events = {MODEL_EVENT: model_event(self.sec)}
        except NetworkError as exc:
            self.problems.append(self.fail(("inp",), str(exc)))
            return events, MODEL_EVENT
        if not events:
            self.problems.append(
                self.fail(("event_series",), "no time series of the model match this pattern")
            )
            return events, MODEL_EVENT
        default = d.default_event or min(events.values(), key=lambda e: e.start).name
        if default not in events:
            self.problems.append(self.fail(("default_event",), f"{default!r} is not an event"))
        return events, default

    def curve(self, i: int, row: list[str]) -> StorageCurve:
        """The tank's storage curve; a constant area comes back as :func:`constant`."""
        shape = row[4].upper()
        loc: Loc = ("tanks", i, "name")
        if shape == "TABULAR":
            pts: list[tuple[float, float]] = []
            for crow in self.sec.get("CURVES", []):
                if crow[0] == row[5]:
                    vals = crow[2:] if len(crow) >= 4 and not _is_number(crow[1]) else crow[1:]
                    pts.append((float(vals[0]), float(vals[1])))
            if not pts:
                raise self.fail(loc, f"storage curve {row[5]!r} not in [CURVES]")
            if len({a for _, a in pts}) == 1:
                return constant(pts[0][1])
            try:
                return tabular(pts)
            except ValueError as exc:
                raise self.fail(loc, f"storage curve {row[5]!r}: {exc}") from None
        if shape == "FUNCTIONAL":
            a, b, c = (float(x) for x in row[5:8])
            if b == 0.0 or a == 0.0:
                if a + c <= 0.0:
                    raise self.fail(loc, "a FUNCTIONAL storage curve needs a positive area")
                return constant(a + c)
            if a + c <= 0.0 and b < 0.0:
                raise self.fail(loc, "a FUNCTIONAL storage curve needs a positive area")
            return functional(a, b, c)
        raise self.fail(loc, f"storage shape {shape} not supported")

    def chain(self, i: int, td: TankSpec, start: str, loc: Loc) -> list[str]:
        """The conduits from the tank to ``start`` (the node its outlet leaves): none when the
        outlet leaves the tank, else one conduit leaving each node on the way."""
        node, seen, via = td.name, {td.name}, []
        while node != start:
            nxt = [lk for lk, _ in self.graph.get(node, []) if self.link_kind[lk] == "CONDUITS"]
            if len(nxt) != 1 or self.link_ends[nxt[0]][1] in seen:
                leaving = [lk for lk, _ in self.graph.get(td.name, [])]
                raise self.fail(
                    loc,
                    f"{td.orifice!r} does not drain tank {td.name} (neither leaving it nor "
                    f"after a chain of single conduits; links leaving it: {leaving or 'none'})",
                )
            via.append(nxt[0])
            node = self.link_ends[nxt[0]][1]
            seen.add(node)
        return via

    def structure(
        self, td: TankSpec, curve: StorageCurve, loc: Loc, chained: bool
    ) -> Orifice | Weir | Pump:
        """The orifice, weir or pump ``td.orifice`` (its own node's frame: depth and offset
        above the invert of the node it leaves)."""
        name = str(td.orifice)
        kind = self.link_kind.get(name)
        xsections = {r[0]: r for r in self.sec.get("XSECTIONS", [])}
        if kind == "PUMPS":
            prow = next(r for r in self.sec["PUMPS"] if r[0] == name)
            p = pump(self, prow, curve, loc)
            if chained and p.curve_type == "TYPE1":
                raise self.fail(
                    loc,
                    f"pump {name}: a PUMP1 curve reads its wet well's volume; reached through "
                    f"conduits from tank {td.name}, its wet well is not the tank",
                )
            return p
        if kind == "WEIRS":
            wrow = next(r for r in self.sec["WEIRS"] if r[0] == name)
            wkind = wrow[3].upper()
            contractions = float(wrow[7]) if len(wrow) > 7 and _is_number(wrow[7]) else 0.0
            xrow = xsections[wrow[0]]
            if wkind not in (TRANSVERSE, SIDEFLOW) or xrow[1].upper() != "RECT_OPEN":
                raise self.fail(
                    loc,
                    f"weir {wrow[0]}: only rectangular transverse or side-flow "
                    "weirs (RECT_OPEN) are supported",
                )
            if contractions != 0.0:
                raise self.fail(loc, f"weir {wrow[0]}: end contractions are not supported")
            return Weir(
                wrow[0],
                float(xrow[2]),
                float(xrow[3]),
                float(wrow[5]),
                self.offset(wrow[4], wrow[1]),
                wkind,
            )
        if kind != "ORIFICES":
            raise self.fail(
                loc,
                f"{name!r}: only an orifice, a weir or a pump (leaving the tank or after a chain "
                "of conduits) is supported",
            )
        orow = next(r for r in self.sec["ORIFICES"] if r[0] == name)
        xrow = xsections[orow[0]]
        okind = orow[3].upper()
        if okind not in (SIDE, BOTTOM) or xrow[1].upper() not in ("RECT_CLOSED", "RECT_OPEN"):
            raise self.fail(loc, f"orifice {orow[0]}: only rectangular orifices are supported")
        return Orifice(
            name=orow[0],
            height=float(xrow[2]),
            width=float(xrow[3]),
            cd=float(orow[5]),
            offset=self.offset(orow[4], orow[1]),
            kind=okind,
        )

    def outlet(self, i: int, td: TankSpec, curve: StorageCurve) -> tuple[Outlet, str, list[str]]:
        """The tank's outlet (an orifice, a weir or a pump, leaving the tank or reached through
        a chain of conduits; or the one conduit draining it), the node it discharges to and the
        conduits before it."""
        loc: Loc = ("tanks", i, "orifice")
        if td.orifice is None:  # no structure: the conduit draining the tank, uncontrolled
            outlet, to = free_conduit(self, i, td, loc)
            return outlet, to, []
        if td.orifice not in self.link_kind:
            raise self.fail(loc, f"{td.orifice!r} is not a link of the model")
        src, dst = self.link_ends[td.orifice]
        via = self.chain(i, td, src, loc)
        inner = self.structure(td, curve, loc, bool(via))
        if not via:
            return inner, dst, []
        first = conduit_outlet(self, ("tanks", i, "orifice"), via[0], td.name)
        caps = [full_capacity(self, c) for c in via[1:]]
        shift = node_invert(self, td.name) - node_invert(self, src)
        return Chained(inner, shift, first, min(caps, default=math.inf), tuple(via)), dst, via

    def overflow_crests(self, td: TankSpec, outlet: Outlet, via: list[str]) -> list[float]:
        """The crests (above the tank's bottom) of the overflow weirs: the weirs leaving the
        tank, or the node its outlet leaves, other than the outlet."""
        node = self.link_ends[via[-1]][1] if via else td.name
        shift = node_invert(self, node) - node_invert(self, td.name) if via else 0.0
        return [
            self.offset(w[4], w[1]) + (shift if w[1] != td.name else 0.0)
            for w in self.sec.get("WEIRS", [])
            if w[1] in (td.name, node) and w[0] != outlet.name and _is_number(w[4])
        ]

    def tank(self, i: int, td: TankSpec) -> Tank:
        if td.name not in self.storage:
            raise self.fail(("tanks", i, "name"), f"{td.name!r} is not a storage node")
        row = self.storage[td.name]
        loc: Loc = ("tanks", i, "orifice")
        curve = self.curve(i, row)
        outlet, to, via = self.outlet(i, td, curve)
        down, path = self.follow(to, loc)
        self.paths[td.name] = (*via, outlet.name, *path)
        # the internal model's full tank: the storage's maximum depth, or the crest of an
        # overflow weir (other than its outlet) if that is lower: above it the tank spills
        crests = self.overflow_crests(td, outlet, via)
        max_depth = min([float(row[2]), *[c for c in crests if c > 0.0]])
        area = curve.constant_area
        return Tank(
            name=td.name,
            area=area if area is not None else curve.volume(max_depth) / max_depth,
            max_depth=max_depth,
            orifice=outlet,
            controlled=td.controlled,
            receiving=td.receiving,
            overflow_weight=float(td.overflow_weight),
            downstream="WWTP" if down == self.d.wwtp_outfall else down,
            delay=td.delay,
            curve=None if area is not None else curve,
            model_beta=td.model_beta,
            model_error=td.model_error,
            slack_weight=td.slack_weight,
        )

    def inflows(self, items: list[tuple[int, InflowSpec]], names: set[str]) -> tuple[Inflow, ...]:
        out = []
        for i, fd in items:
            inflow = self.collect(("inflows", i), self.inflow, i, fd, names)
            if inflow is not None:
                out.append(inflow)
        return tuple(out)

    def inflow(self, i: int, fd: InflowSpec, names: set[str]) -> Inflow:
        outlets = {r[0]: r[2] for r in self.sec.get("SUBCATCHMENTS", []) if len(r) >= 3}
        targets: dict[str, str] = {}  # tank -> the first link or subcatchment reaching it
        for j, link in enumerate(fd.links):
            loc: Loc = ("inflows", i, "links", j)
            if link not in self.link_ends:
                raise self.fail(loc, f"{link!r} is not a link of the model")
            targets.setdefault(self.follow(self.link_ends[link][1], loc)[0], link)
        for j, sc in enumerate(fd.subcatchments):
            node, seen = outlets.get(sc, ""), {sc}
            while node in outlets and node not in seen:  # run-off routed onto another one
                seen.add(node)
                node = outlets[node]
            loc = ("inflows", i, "subcatchments", j)
            targets.setdefault(self.follow(node, loc)[0], sc)
        if len(targets) != 1 or next(iter(targets)) not in names:
            reach = ", ".join(f"{what} -> {end}" for end, what in targets.items())
            raise self.fail(("inflows", i), f"links must all drain to one tank ({reach})")
        tank = next(iter(targets))
        return Inflow(fd.name, tuple(fd.links), tank, fd.delay, tuple(fd.subcatchments))

    def limits(
        self, items: list[tuple[int, LimitSpec]], tanks: dict[int, Tank], complete: bool
    ) -> tuple[FlowLimit, ...]:
        """The flow limits; ``complete``: every tank was built (else a limit that carries no
        built tank's outflow is not refused: it may carry a tank that did not build)."""
        out = []
        by_name = {t.name: t for t in tanks.values()}
        for i, lim in items:
            through = tuple(n for n, path in self.paths.items() if lim.link in path)
            loc: Loc = ("limits", i, "link")
            if not through:
                if complete:
                    self.problems.append(self.fail(loc, f"{lim.link!r} carries no tank's outflow"))
                continue
            passive = [n for n in through if not by_name[n].controlled]
            if passive:
                self.problems.append(
                    self.fail(
                        loc,
                        f"{lim.link!r} carries the outflow of {', '.join(passive)}, which is not "
                        "controlled: the internal model limits controlled outflows only",
                    )
                )
                continue
            out.append(FlowLimit(lim.link, float(lim.max_flow), through))
        return tuple(out)

    def rules(self) -> tuple[dict[str, float] | None, EFDParams | None]:
        c = self.d.controllers
        bc = None if isinstance(c.bc, str) else dict(c.bc.settings)
        efd = None
        if not isinstance(c.efd, str):
            base = dict(c.efd.base) if c.efd.base is not None else dict(bc or {})
            efd = EFDParams(base, dict(c.efd.throttle), float(c.efd.trigger_depth))
        return bc, efd
