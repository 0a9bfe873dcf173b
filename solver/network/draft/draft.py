"""Drafting a network description from any SWMM 5 model: what the .inp tells, and guesses.

Each inferred item keeps the reason it was chosen (``why``) and, when a person must decide or
fill something in, a ``todo``; :mod:`solver.network.draft.toml_out` writes both as TOML comments.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from solver.network.draft.hydraulics import FlowPath, follow, full_flow, travel_time, upstream_nodes
from solver.swmm import (
    InpModel,
    Link,
    LinkKind,
    NodeKind,
    Storage,
    read_inp,
    units_refusal,
)

if TYPE_CHECKING:
    from solver.network.types import Network

DEFAULT_DT = 300.0
CONTROL_KINDS = (LinkKind.ORIFICE, LinkKind.WEIR, LinkKind.PUMP, LinkKind.OUTLET)


@dataclass
class OverflowDraft:
    kind: str  # "flooding" | "weir" | "none"
    link: str | None  # the overflow weir (or other link) when kind == "weir"
    reaches: str | None  # the outfall (or tank) the overflow reaches
    path: list[str] = field(default_factory=list)


@dataclass
class TankDraft:
    name: str
    storage: Storage
    outlet: Link | None  # the link towards the plant (controlled or not)
    outlet_via: list[str]  # conduits between the tank and a downstream outlet structure
    controlled: bool
    control_why: str
    overflow: OverflowDraft
    downstream: str  # a tank name or an outfall name
    path: FlowPath | None  # outlet -> downstream stop
    travel_s: float | None
    delay: int | None
    receiving: str
    todo: list[str] = field(default_factory=list)

    @property
    def volume(self) -> float:
        return self.storage.volume()


@dataclass
class InflowDraft:
    name: str
    tank: str
    links: list[str]
    subcatchments: list[str]
    sources: list[str]  # subcatchments and dry-weather nodes behind it (for the comment)
    entry: str  # node where it joins the tank's flow path
    travel_s: float | None
    delay: int | None


@dataclass
class LimitDraft:
    link: str
    max_flow: float
    why: str
    todo: str | None = None
    refused: str | None = None  # why check refuses it (written as a comment, not a limit)


@dataclass
class Draft:
    """A drafted network description; :meth:`to_toml` writes it, :meth:`summary` explains it."""

    name: str
    inp: str  # as written in the TOML ("pystorms:<name>" or a path)
    model: InpModel
    dt: float
    tanks: list[TankDraft]
    inflows: list[InflowDraft]
    wwtp: str | None
    wwtp_why: str
    gauges: list[str]
    gauge_series: dict[str, str]
    event_series: str | None
    events: list[str]
    receiving_waters: dict[str, str]  # name -> why
    csos: list[tuple[str, str, str]]  # (node, label, receiving water)
    limits: list[LimitDraft]
    cannot: list[str]  # what the draft cannot handle, in words

    def to_toml(self, network: Network | None = None) -> str:
        from solver.network.draft.toml_out import draft_to_toml

        return draft_to_toml(self, network)

    def summary(self, network: Network) -> str:
        from solver.network.draft.toml_out import draft_summary

        return draft_summary(self, network)

    def finish(self) -> Finished:
        """The description as check accepts it, and the network built from it; or, when the
        model cannot be drafted so, every reason, each naming the model's element.

        The text is checked as ``network check`` checks it: a flow limit check refuses (on a
        link no controlled outflow crosses, or one an uncontrolled outflow crosses too) is
        written as a comment saying why; any other problem refuses the model."""
        from solver.network.load import check_text, network_from_text
        from solver.network.types import NetworkError

        if self.cannot:
            return Finished("", None, list(self.cannot))
        base, inp = self.model.path.parent, self.model.path
        while True:
            text = self.to_toml()
            problems = [p for p in check_text(text, base, inp) if p.severity.value == "error"]
            written = [lim for lim in self.limits if lim.refused is None and lim.max_flow > 0]
            at_limits = [(int(m.group(1)), p) for p in problems if (m := _LIMIT.match(p.path))]
            if not at_limits or len(at_limits) < len(problems):
                break
            if any(k >= len(written) for k, _ in at_limits):
                break
            for k, p in at_limits:
                written[k].refused = p.message
        if problems:
            return Finished(text, None, [self.element(p.path) + p.message for p in problems])
        try:
            network = network_from_text(text, base, inp, self.name)
        except NetworkError as exc:  # check accepted what the builder refuses: a bug of check
            return Finished(text, None, [f"the draft does not load: {exc}"])
        return Finished(self.to_toml(network), network, [])

    def element(self, path: str) -> str:
        """The model's element a problem of the drafted text is about, as a prefix."""
        m = re.match(r"(tanks|inflows)\[(\d+)\]", path)
        if m and m.group(1) == "tanks" and int(m.group(2)) < len(self.tanks):
            return f"tank {self.tanks[int(m.group(2))].name}: "
        if m and int(m.group(2)) < len(self.inflows):
            f = self.inflows[int(m.group(2))]
            return f"inflow of {f.tank} ({', '.join(f.links + f.subcatchments)}): "
        return f"{path}: " if path else ""


_LIMIT = re.compile(r"^limits\[(\d+)\]")


@dataclass
class Finished:
    """:meth:`Draft.finish`: the text and network, or the reasons the model is refused."""

    text: str
    network: Network | None
    refusals: list[str]


def natural_key(name: str) -> list[object]:
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", name)]


def draft_network(
    inp_path: str | Path,
    *,
    inp_spec: str | None = None,
    name: str | None = None,
    dt: float = DEFAULT_DT,
) -> Draft:
    """Draft a network description of the SWMM model at ``inp_path``.

    ``inp_spec`` is how the TOML names the model (default: the path as given); raises
    :class:`~solver.swmm.inpfile.InpParseError` (with the line) for a .inp it cannot read.
    """
    model = read_inp(inp_path)
    cannot: list[str] = []
    if (refusal := units_refusal(model.flow_units)) is not None:
        cannot.append(f"[OPTIONS] FLOW_UNITS: {refusal}")
    if not model.storage:
        cannot.append("no [STORAGE] nodes: the internal model needs at least one tank")
    tanks = [_draft_tank(model, s, dt) for s in model.storage.values()]
    _one_tank_per_outlet(tanks)
    wwtp, wwtp_why = _guess_wwtp(model, tanks)
    _order_tanks(tanks, wwtp)
    for t in tanks:
        if t.downstream == wwtp:
            t.downstream = "WWTP"
    inflows = _draft_inflows(model, tanks, dt)
    for t in tanks:
        if t.storage.shape not in ("TABULAR", "FUNCTIONAL"):
            cannot.append(f"tank {t.name}: storage shape {t.storage.shape} is not read")
        if t.outlet is None and not _drains_by_one_conduit(model, t.name):
            cannot.append(_no_outlet(model, t.name))
    gauges = sorted(model.gauges, key=natural_key)
    pattern, events = _event_pattern(model, gauges)
    receiving: dict[str, str] = {}
    for r in dict.fromkeys(t.receiving for t in tanks):
        receiving[r] = _receiving_why(r, [t for t in tanks if t.receiving == r])
    csos = _draft_csos(model) + _overflow_outfalls(model, tanks, wwtp)
    for _, _, r in csos:
        receiving.setdefault(r, "pipe CSO structure floods")
    return Draft(
        name=name or Path(inp_path).stem,
        inp=inp_spec or str(inp_path),
        model=model,
        dt=dt,
        tanks=tanks,
        inflows=inflows,
        wwtp=wwtp,
        wwtp_why=wwtp_why,
        gauges=gauges,
        gauge_series={g: model.gauges[g].series for g in gauges},
        event_series=pattern,
        events=events,
        receiving_waters=receiving,
        csos=csos,
        limits=_draft_limits(model, wwtp),
        cannot=cannot,
    )


def _find_outlet(model: InpModel, tank: str) -> tuple[Link | None, list[str], list[Link]]:
    """The outlet structure of ``tank`` (leaving it, or after a chain of conduits), the conduits
    before it, and the other structures leaving the tank or that node (overflow candidates).

    An orifice, pump or outlet leaving the tank comes first; then a structure after a chain of
    single conduits (as in pystorms' delta and epsilon); a weir leaving the tank last (weirs
    beside a conduit mostly overflow)."""
    leaving = model.links_from(tank)
    structures = [lk for lk in leaving if lk.kind in CONTROL_KINDS]
    # the through-flow outlet: an orifice, pump or outlet before a weir (weirs mostly overflow)
    rank = {LinkKind.ORIFICE: 0, LinkKind.PUMP: 1, LinkKind.OUTLET: 2, LinkKind.WEIR: 3}
    structures.sort(key=lambda lk: (lk.name not in model.controlled_links, rank[lk.kind]))
    if structures and structures[0].kind is not LinkKind.WEIR:
        return structures[0], [], structures[1:]
    chained, via, others = _chained_outlet(model, tank, rank)
    if chained is not None:
        return chained, via, structures + others
    if structures:
        return structures[0], [], structures[1:]
    return None, via, []


def _chained_outlet(
    model: InpModel, tank: str, rank: dict[LinkKind, int]
) -> tuple[Link | None, list[str], list[Link]]:
    """The first structure after a chain of single conduits from ``tank``."""
    via: list[str] = []
    node = tank
    seen = {tank}
    while True:
        out = model.links_from(node)
        conduits = [lk for lk in out if lk.kind is LinkKind.CONDUIT]
        structs = sorted(
            (lk for lk in out if lk.kind in CONTROL_KINDS), key=lambda lk: rank[lk.kind]
        )
        if structs and node != tank:
            return structs[0], via, structs[1:]
        if len(conduits) != 1:
            return None, via, []
        via.append(conduits[0].name)
        node = conduits[0].dst
        if node in seen or model.nodes[node].kind in (NodeKind.STORAGE, NodeKind.OUTFALL):
            return None, via, []
        seen.add(node)


def _draft_tank(model: InpModel, storage: Storage, dt: float) -> TankDraft:
    name = storage.name
    stops = set(model.storage)
    outlet, via, others = _find_outlet(model, name)
    todo: list[str] = []
    if outlet is None:
        controlled, why = False, "no orifice, weir, pump or outlet downstream of the tank"
        path = follow(model, name, stops - {name})
        todo.append(
            "no outlet structure: the tank drains through conduits only (the internal model"
            " takes the Manning flow of the one conduit leaving it, uncontrolled)"
        )
    else:
        path = follow(model, outlet.dst, stops)
        path = FlowPath((outlet, *path.links), path.end, path.ambiguous)
        if outlet.name in model.controlled_links:
            controlled = True
            why = f"a control rule sets it (line {model.controlled_links[outlet.name]})"
        elif model.controlled_links:
            controlled, why = False, "the model's control rules do not set it"
        else:
            controlled = True
            why = f"{outlet.kind.value} leaves the tank; the model has no control rules"
    overflow = _draft_overflow(model, name, others, stops)
    travel = travel_time(model, path.links) if path else None
    delay = None if travel is None else int(round(travel / dt))
    if path and path.ambiguous:
        todo.append(f"the flow branches at {', '.join(path.ambiguous)}: check the path")
    receiving = overflow.reaches if overflow.kind == "weir" and overflow.reaches else "flooding"
    return TankDraft(
        name,
        storage,
        outlet,
        via,
        controlled,
        why,
        overflow,
        path.end,
        path,
        travel,
        delay,
        receiving,
        todo,
    )


def _one_tank_per_outlet(tanks: list[TankDraft]) -> None:
    """An outlet reached from several tanks (through conduits) belongs to the nearest one."""
    claims: dict[str, list[TankDraft]] = {}
    for t in tanks:
        if t.outlet is not None:
            claims.setdefault(t.outlet.name, []).append(t)
    for name, ts in claims.items():
        for t in sorted(ts, key=lambda t: len(t.outlet_via))[1:]:
            t.todo.append(f"outlet {name} is nearer another tank: this tank has none of its own")
            t.outlet, t.controlled = None, False
            t.control_why = f"{name} drains a tank nearer to it"


def _draft_overflow(
    model: InpModel, tank: str, others: list[Link], stops: set[str]
) -> OverflowDraft:
    weirs = [lk for lk in others if lk.kind is LinkKind.WEIR] or others
    if weirs:
        w = weirs[0]
        p = follow(model, w.dst, stops)
        return OverflowDraft("weir", w.name, p.end, [w.name, *p.names])
    return OverflowDraft("flooding", None, None)


def _guess_wwtp(model: InpModel, tanks: list[TankDraft]) -> tuple[str | None, str]:
    """The outfall the tanks' outlets drain to in the end (through any downstream tanks)."""
    outfalls = model.outfalls
    if not outfalls:
        return None, "the model has no outfall"
    by_name = {t.name: t for t in tanks}
    reached: dict[str, list[str]] = {}
    for t in tanks:
        end, seen = t.downstream, {t.name}
        while end in by_name and end not in seen:
            seen.add(end)
            end = by_name[end].downstream
        if end in outfalls and t.outlet is not None:
            reached.setdefault(end, []).append(t.name)
    overflow_ends = {t.overflow.reaches for t in tanks if t.overflow.kind == "weir"}
    if reached:
        best = max(reached, key=lambda o: (len(reached[o]), o not in overflow_ends))
        return best, f"the outlets of {', '.join(sorted(reached[best], key=natural_key))} end here"
    if len(outfalls) == 1:
        return outfalls[0], "the model's only outfall"
    return outfalls[0], "no tank outlet reaches an outfall; first outfall taken"


def _order_tanks(tanks: list[TankDraft], wwtp: str | None) -> None:
    """Downstream first (the tank feeding the plant), then by name, as the Astlingen file."""
    by_name = {t.name: t for t in tanks}

    def depth(t: TankDraft) -> int:
        n, seen = 0, {t.name}
        while t.downstream in by_name and t.downstream not in seen:
            seen.add(t.downstream)
            t = by_name[t.downstream]
            n += 1
        return n

    tanks.sort(key=lambda t: (min(depth(t), 1), natural_key(t.name)))


def _draft_inflows(model: InpModel, tanks: list[TankDraft], dt: float) -> list[InflowDraft]:
    """Where run-off and pipe flow join each tank's flow path from outside it.

    The flow path of a tank: the tank and the nodes on the paths from the upstream tanks'
    outlets to it. Each link that enters it from elsewhere carries local run-off (measured at
    that link); subcatchments draining straight onto the path are measured as run-off.
    """
    stops = set(model.storage)
    on_path: dict[str, set[str]] = {t.name: {t.name} for t in tanks}
    for t in tanks:
        if t.downstream in on_path and t.path is not None:
            on_path[t.downstream].update(lk.dst for lk in t.path.links)
    out: list[InflowDraft] = []
    sc_to_node = _subcatchment_nodes(model)
    for t in tanks:
        path_nodes = on_path[t.name]
        links: list[str] = []
        subs: list[str] = []
        sources: list[str] = []
        entry = t.name
        for node in sorted(path_nodes, key=natural_key):
            direct = sorted((s for s, n in sc_to_node.items() if n == node), key=natural_key)
            subs += direct
            sources += direct + ([f"{node} (dry weather)"] if node in model.dwf_nodes else [])
            for lk in model.links_to(node):
                if lk.src in path_nodes or lk.src in stops:
                    continue
                ups = upstream_nodes(model, lk.src, stops)
                src = sorted((s for s, n in sc_to_node.items() if n in ups), key=natural_key)
                src += [
                    f"{n} (dry weather)" for n in sorted(ups & model.dwf_nodes, key=natural_key)
                ]
                if src:
                    links.append(lk.name)
                    sources += src
                    entry = node
        if not links and not subs:
            continue
        chain = follow(model, entry, stops) if entry != t.name else None
        travel = travel_time(model, chain.links) if chain else 0.0
        delay = None if travel is None else int(round(travel / dt))
        out.append(
            InflowDraft(f"w{len(out) + 1}", t.name, links, subs, sources, entry, travel, delay)
        )
    return out


def _subcatchment_nodes(model: InpModel) -> dict[str, str]:
    """Each subcatchment's final outlet node (following subcatchment-to-subcatchment routing)."""
    res: dict[str, str] = {}
    for name, sc in model.subcatchments.items():
        out, seen = sc.outlet, {name}
        while out in model.subcatchments and out not in seen:
            seen.add(out)
            out = model.subcatchments[out].outlet
        if out in model.nodes:
            res[name] = out
    return res


def _event_pattern(model: InpModel, gauges: list[str]) -> tuple[str | None, list[str]]:
    """``"{event}<stem>{index}"`` when every gauge reads ``<event><stem><its digits>``."""
    from solver.swmm import find_events, read_sections

    stems = set()
    for g in gauges:
        digits = re.sub(r"\D", "", g)
        series = model.gauges[g].series
        if not digits or not series.endswith(digits) or model.gauges[g].source != "TIMESERIES":
            return None, []
        stems.add(series[: -len(digits)])
    if len(stems) != 1:
        return None, []
    stem = stems.pop()
    m = re.search(r"[A-Za-z_]+$", stem)
    if not m or m.start() == 0:
        return None, []
    pattern = "{event}" + m.group(0) + "{index}"
    events = find_events(read_sections(model.path), gauges, pattern)
    return (pattern, sorted(events)) if events else (None, [])


def _receiving_why(name: str, tanks: list[TankDraft]) -> str:
    names = ", ".join(t.name for t in tanks)
    if name == "flooding":
        return f"{names} overflow by node flooding"
    return f"the overflow weirs of {names} reach outfall {name}"


def _no_outlet(model: InpModel, tank: str) -> str:
    """Why ``tank`` has no outlet the internal model can take, naming the links at it."""
    leaving = model.links_from(tank)
    filled = ", ".join(f"{lk.kind.value} {lk.name}" for lk in model.links_to(tank))
    if not leaving:
        by = f" (filled by {filled})" if filled else ""
        return (
            f"tank {tank}: no link leaves it{by}: nothing drains it, and the internal model"
            " needs an outlet for every tank"
        )
    names = ", ".join(f"{lk.kind.value} {lk.name}" for lk in leaving)
    return (
        f"tank {tank}: no orifice, weir or pump leaves it or follows a chain of single conduits"
        f" from it, and it is not drained by one conduit alone (leaving it: {names})"
    )


def _drains_by_one_conduit(model: InpModel, tank: str) -> bool:
    """The tank has no outlet structure and one conduit leaving it (an uncontrolled outlet)."""
    return [lk.kind for lk in model.links_from(tank)] == [LinkKind.CONDUIT]


def _overflow_outfalls(
    model: InpModel, tanks: list[TankDraft], wwtp: str | None
) -> list[tuple[str, str, str]]:
    """The outfalls the tanks' overflow weirs spill to: each an overflow structure (an outfall
    counts the volume it received), labelled by its weir, its receiving water the outfall's."""
    found: list[tuple[str, str, str]] = []
    for t in tanks:
        o = t.overflow
        if o.kind != "weir" or not o.reaches or o.link is None:
            continue
        outfall = model.nodes[o.reaches].kind is NodeKind.OUTFALL and o.reaches != wwtp
        if outfall and all(node != o.reaches for node, _, _ in found):
            found.append((o.reaches, o.link, o.reaches))
    return found


def _draft_csos(model: InpModel) -> list[tuple[str, str, str]]:
    """Junctions with a weir to an outfall, and junctions named like a CSO (flooding)."""
    found: list[tuple[str, str, str]] = []
    stops = set(model.storage)
    for node in sorted(model.nodes.values(), key=lambda n: natural_key(n.name)):
        if node.kind is not NodeKind.JUNCTION:
            continue
        weirs = [lk for lk in model.links_from(node.name) if lk.kind is LinkKind.WEIR]
        ends = [follow(model, w.dst, stops).end for w in weirs]
        to_outfall = [e for e in ends if model.nodes[e].kind is NodeKind.OUTFALL]
        if to_outfall:
            found.append((node.name, node.name, to_outfall[0]))
        elif re.search(r"cso", node.name, re.IGNORECASE):
            found.append((node.name, node.name, "flooding"))
    return found


def _draft_limits(model: InpModel, wwtp: str | None) -> list[LimitDraft]:
    limits = [
        LimitDraft(lk.name, lk.max_flow, "MaxFlow of the conduit in the .inp")
        for lk in model.links.values()
        if lk.kind is LinkKind.CONDUIT and lk.max_flow > 0
    ]
    if wwtp is not None:
        for lk in model.links_to(wwtp):
            if any(lim.link == lk.name for lim in limits):
                continue
            vq = full_flow(model, lk) if lk.kind is LinkKind.CONDUIT else None
            cap = round(vq[1], 3) if vq else 0.0
            limits.append(
                LimitDraft(
                    lk.name,
                    cap,
                    f"the link into the treatment-plant outfall {wwtp}",
                    "the treatment plant's capacity; the value is the pipe's full-flow capacity",
                )
            )
    return limits
