"""Building a :class:`~solver.network.Network` from a checked description and its .inp.

The description has passed :func:`solver.network.description.check` (names exist, outlets drain
their tanks); what is refused here is what the internal model cannot represent, each refusal naming
the key (and its line) that asks for it.
"""

from __future__ import annotations

from datetime import datetime
from pathlib import Path

from solver.network.curves import StorageCurve, constant, functional, tabular
from solver.network.description import MODEL_EVENT, NetworkDescription, resolve_inp
from solver.network.outlets import (
    BOTTOM,
    SIDE,
    SIDEFLOW,
    TRANSVERSE,
    Orifice,
    Outlet,
    Weir,
)
from solver.network.pumps import free_conduit, pump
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
    units_refusal,
)

Loc = tuple[str | int, ...]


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


class Builder:
    def __init__(
        self, d: NetworkDescription, base: Path, inp_path: Path | None, lines: dict[Loc, int]
    ) -> None:
        self.d, self.lines = d, lines
        self.inp = inp_path or resolve_inp(d.inp, base)
        if not self.inp.exists():
            raise NetworkError(f"SWMM model not found: {self.inp}")
        self.sec = read_sections(self.inp, skip=("TIMESERIES",))  # events: inp_events
        self.graph: dict[str, list[tuple[str, str]]] = {}  # node -> [(link, downstream node)]
        for s in ("CONDUITS", "ORIFICES", "WEIRS", "PUMPS", "OUTLETS"):
            for row in self.sec.get(s, []):
                self.graph.setdefault(row[1], []).append((row[0], row[2]))
        self.storage = {r[0]: r for r in self.sec.get("STORAGE", [])}
        self.outfalls = {r[0] for r in self.sec.get("OUTFALLS", [])}
        self.stops = set(self.storage) | self.outfalls
        self.paths: dict[str, tuple[str, ...]] = {}  # tank -> links from its outlet to a stop

    def fail(self, loc: Loc, message: str) -> NetworkError:
        where = ""
        for n in range(len(loc), 0, -1):
            if loc[:n] in self.lines:
                where = f"line {self.lines[loc[:n]]}: "
                break
        key = "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in loc).lstrip(".")
        return NetworkError(f"{self.d.name}: {where}{key}: {message}")

    def follow(self, start: str, loc: Loc) -> tuple[str, tuple[str, ...]]:
        """The first tank or outfall downstream of ``start``, and the links on the way."""
        node, seen, links = start, set(), []
        while node not in self.stops:
            nxt = self.graph.get(node, [])
            if len(nxt) != 1 or node in seen:
                names = [lk for lk, _ in nxt]
                raise self.fail(loc, f"cannot follow the flow downstream of {node!r} ({names})")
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
        tanks = tuple(self.tank(i) for i in range(len(d.tanks)))
        names = {t.name for t in tanks}
        for i, t in enumerate(tanks):
            if t.downstream != "WWTP" and t.downstream not in names:
                raise self.fail(("tanks", i), f"drains to {t.downstream}, which is not a tank")
        wwtp_tanks = tuple(t.name for t in tanks if t.downstream == "WWTP")
        if not wwtp_tanks:
            raise self.fail(("tanks",), "no tank drains to the treatment plant")
        # the events listed as time series of the gauges or, without them, the model's period
        if d.event_series:
            events = inp_events(self.inp, list(d.gauges), d.event_series)
        else:
            events = {MODEL_EVENT: model_event(self.sec)}
        if not events:
            raise self.fail(("event_series",), "no time series of the model match this pattern")
        default = d.default_event or min(events.values(), key=lambda e: e.start).name
        if default not in events:
            raise self.fail(("default_event",), f"{default!r} is not an event")
        bc, efd = self.rules()
        limits = self.limits(tanks)
        return Network(
            name=d.name,
            inp_path=self.inp,
            dt=float(d.dt),
            tanks=tanks,
            inflows=self.inflows(names),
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
        )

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
                return constant(a + c)
            if a + c <= 0.0 and b < 0.0:
                raise self.fail(loc, "a FUNCTIONAL storage curve needs a positive area")
            return functional(a, b, c)
        raise self.fail(loc, f"storage shape {shape} not supported")

    def outlet(self, i: int, curve: StorageCurve) -> tuple[Outlet, str]:
        """The tank's outlet (an orifice, a weir or a pump) and the node it discharges to."""
        td = self.d.tanks[i]
        loc: Loc = ("tanks", i, "orifice")
        if td.orifice is None:  # no structure: the conduit draining the tank, uncontrolled
            return free_conduit(self, i, loc)
        prow = next((r for r in self.sec.get("PUMPS", []) if r[0] == str(td.orifice)), None)
        if prow is not None and prow[1] == td.name:
            return pump(self, prow, curve, loc), prow[2]
        orifices = {r[0]: r for r in self.sec.get("ORIFICES", [])}
        weirs = {r[0]: r for r in self.sec.get("WEIRS", [])}
        xsections = {r[0]: r for r in self.sec.get("XSECTIONS", [])}
        if (wrow := weirs.get(str(td.orifice))) is not None and wrow[1] == td.name:
            kind = wrow[3].upper()
            contractions = float(wrow[7]) if len(wrow) > 7 and _is_number(wrow[7]) else 0.0
            xrow = xsections[wrow[0]]
            if kind not in (TRANSVERSE, SIDEFLOW) or xrow[1].upper() != "RECT_OPEN":
                raise self.fail(
                    loc,
                    f"weir {wrow[0]}: only rectangular transverse or side-flow "
                    "weirs (RECT_OPEN) are supported",
                )
            if contractions != 0.0:
                raise self.fail(loc, f"weir {wrow[0]}: end contractions are not supported")
            weir = Weir(
                wrow[0], float(xrow[2]), float(xrow[3]), float(wrow[5]), float(wrow[4]), kind
            )
            return weir, wrow[2]
        orow = orifices.get(str(td.orifice))
        if orow is None or orow[1] != td.name:
            raise self.fail(
                loc,
                f"{td.orifice!r}: only an orifice, a weir or a pump leaving the tank is supported",
            )
        xrow = xsections[orow[0]]
        kind = orow[3].upper()
        if kind not in (SIDE, BOTTOM) or xrow[1].upper() not in ("RECT_CLOSED", "RECT_OPEN"):
            raise self.fail(loc, f"orifice {orow[0]}: only rectangular orifices are supported")
        orifice = Orifice(
            name=orow[0],
            height=float(xrow[2]),
            width=float(xrow[3]),
            cd=float(orow[5]),
            offset=float(orow[4]),
            kind=kind,
        )
        return orifice, orow[2]

    def tank(self, i: int) -> Tank:
        td = self.d.tanks[i]
        row = self.storage[td.name]
        loc: Loc = ("tanks", i, "orifice")
        curve = self.curve(i, row)
        outlet, to = self.outlet(i, curve)
        down, path = self.follow(to, loc)
        self.paths[td.name] = (outlet.name, *path)
        # the internal model's full tank: the storage's maximum depth, or the crest of an
        # overflow weir leaving the tank (other than its outlet) if that is lower: above it the
        # tank spills
        crests = [
            float(w[4])
            for w in self.sec.get("WEIRS", [])
            if w[1] == td.name and w[0] != outlet.name and _is_number(w[4])
        ]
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

    def inflows(self, names: set[str]) -> tuple[Inflow, ...]:
        conduits = {r[0]: r for r in self.sec.get("CONDUITS", [])}
        outlets = {r[0]: r[2] for r in self.sec.get("SUBCATCHMENTS", []) if len(r) >= 3}
        out = []
        for i, fd in enumerate(self.d.inflows):
            targets = set()
            for j, link in enumerate(fd.links):
                if link not in conduits:
                    raise self.fail(("inflows", i, "links", j), f"{link!r} is not a conduit")
                loc: Loc = ("inflows", i, "links", j)
                targets.add(self.follow(conduits[link][2], loc)[0])
            for j, sc in enumerate(fd.subcatchments):
                node, seen = outlets.get(sc, ""), {sc}
                while node in outlets and node not in seen:  # run-off routed onto another one
                    seen.add(node)
                    node = outlets[node]
                targets.add(self.follow(node, ("inflows", i, "subcatchments", j))[0])
            if len(targets) != 1 or (tank := targets.pop()) not in names:
                raise self.fail(("inflows", i), "links must all drain to one tank")
            out.append(Inflow(fd.name, tuple(fd.links), tank, fd.delay, tuple(fd.subcatchments)))
        return tuple(out)

    def limits(self, tanks: tuple[Tank, ...]) -> tuple[FlowLimit, ...]:
        out = []
        by_name = {t.name: t for t in tanks}
        for i, lim in enumerate(self.d.limits):
            through = tuple(n for n, path in self.paths.items() if lim.link in path)
            loc: Loc = ("limits", i, "link")
            if not through:
                raise self.fail(loc, f"{lim.link!r} carries no tank's outflow")
            passive = [n for n in through if not by_name[n].controlled]
            if passive:
                raise self.fail(
                    loc,
                    f"{lim.link!r} carries the outflow of {', '.join(passive)}, which is not "
                    "controlled: the internal model limits controlled outflows only",
                )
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
