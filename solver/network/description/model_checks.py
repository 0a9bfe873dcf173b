"""The checks of a description against its SWMM model: every name that must exist in the .inp
(storage nodes, outlets, outfalls, gauges, links, subcatchments, junctions) does, each outlet
leaves its tank or follows a chain of conduits from it, the default event and the event pattern
exist (used by :mod:`.checks`). Where the flow goes from there, and what the internal model cannot
represent, is the builder's check (:func:`solver.network.refusals.model_problems`)."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import TYPE_CHECKING

from solver.network.description.schema import (
    MODEL_EVENT,
    InflowSpec,
    Loc,
    Problem,
    Severity,
    TankSpec,
    line_of,
    path_text,
)
from solver.swmm import InpModel, LinkKind, NodeKind, units_refusal

OUTLET_KINDS = (LinkKind.ORIFICE, LinkKind.WEIR, LinkKind.PUMP, LinkKind.OUTLET)

if TYPE_CHECKING:  # checks.py imports this module; Parts is only a type here
    from solver.network.description.checks import Parts


def resolve_inp(spec: str, base: Path) -> Path:
    """``"pystorms:<name>"`` or a path (relative to the description's folder)."""
    if spec.startswith("pystorms:"):
        # pystorms ships its networks as pystorms/networks/<name>.inp; find the package without
        # importing it (its __init__ imports pyswmm and all its scenarios, a second of start-up)
        found = importlib.util.find_spec("pystorms")
        folders = list(found.submodule_search_locations or []) if found is not None else []
        name = spec.split(":", 1)[1]
        for folder in folders:
            if (path := Path(folder) / "networks" / f"{name}.inp").is_file():
                return path
        from pystorms.networks import load_network as pystorms_network  # its own error

        return Path(pystorms_network(name))
    path = Path(spec)
    return path if path.is_absolute() else base / path


def _some(names: list[str], n: int = 12) -> str:
    shown = ", ".join(names[:n])
    return shown + (f", ... ({len(names)} in all)" if len(names) > n else "") if names else "none"


class ModelChecker:
    def __init__(self, d: Parts, m: InpModel, lines: dict[Loc, int]) -> None:
        self.d, self.m, self.lines = d, m, lines
        self.out: list[Problem] = []

    def add(self, loc: Loc, msg: str, allowed: str = "", sev: Severity = Severity.ERROR) -> None:
        self.out.append(Problem(path_text(loc), line_of(self.lines, loc), msg, allowed, sev))

    def run(self) -> list[Problem]:
        d, m = self.d, self.m
        if (refusal := units_refusal(m.flow_units)) is not None:
            self.add(("inp",), refusal, "FLOW_UNITS CFS, GPM, MGD, CMS, LPS or MLD")
        if d.wwtp_outfall is not None and d.wwtp_outfall not in m.outfalls:
            self.add(
                ("wwtp_outfall",),
                f"{d.wwtp_outfall!r} is not an outfall of the model",
                _some(m.outfalls),
            )
        for i, g in enumerate(d.gauges):
            if g is not None and g not in m.gauges:
                self.add(("gauges", i), f"{g!r} is not a rain gauge", _some(list(m.gauges)))
        for i, t in enumerate(d.tanks):
            if t is not None:
                self.tank(i, t)
        for i, f in enumerate(d.inflows):
            if f is not None:
                self.inflow(i, f)
        # a CSO structure floods (a junction) or receives an overflow weir's spill (an outfall)
        kinds = (NodeKind.JUNCTION, NodeKind.OUTFALL)
        junctions = [n for n, v in m.nodes.items() if v.kind in kinds]
        for i, c in enumerate(d.csos):
            if c is None:
                continue
            if c.name not in m.nodes or m.nodes[c.name].kind not in kinds:
                self.add(
                    ("csos", i, "name"),
                    f"{c.name!r} is not a junction or an outfall",
                    _some(junctions),
                )
            elif c.name == d.wwtp_outfall:
                self.add(("csos", i, "name"), "the treatment plant is not an overflow structure")
        for i, lim in enumerate(d.limits):
            if lim is not None and lim.link not in m.links:
                self.add(
                    ("limits", i, "link"),
                    f"{lim.link!r} is not a link of the model",
                    _some(list(m.links)),
                )
        if d.event_series is not None:
            self.events()
        elif d.default_event not in (None, MODEL_EVENT):
            self.add(
                ("default_event",),
                f"{d.default_event!r} is not an event: without event_series the model's own"
                " period is the only one",
                repr(MODEL_EVENT),
            )
        return self.out

    def tank(self, i: int, t: TankSpec) -> None:
        m = self.m
        if t.name not in m.storage:
            self.add(
                ("tanks", i, "name"), f"{t.name!r} is not a storage node", _some(list(m.storage))
            )
            return
        if t.orifice is None:
            return
        link = m.links.get(t.orifice)
        structures = [n for n, lk in m.links.items() if lk.kind in OUTLET_KINDS]
        if link is None or link.kind not in OUTLET_KINDS:
            self.add(
                ("tanks", i, "orifice"),
                f"{t.orifice!r} is not an orifice, weir, pump or outlet of the model",
                _some(structures),
            )
            return
        node, seen = t.name, {t.name}
        while link.src != node:  # the outlet leaves the tank, or follows a chain of conduits
            nxt = [lk for lk in m.links_from(node) if lk.kind is LinkKind.CONDUIT]
            if len(nxt) != 1 or nxt[0].dst in seen:
                leaving = [lk.name for lk in m.links_from(t.name) if lk.kind in OUTLET_KINDS]
                self.add(
                    ("tanks", i, "orifice"),
                    f"{t.orifice!r} does not drain tank {t.name}",
                    _some(leaving),
                )
                return
            node = nxt[0].dst
            seen.add(node)
        # where it drains to (one path, to a tank or the plant): the builder's check

    def inflow(self, i: int, f: InflowSpec) -> None:
        m = self.m
        for j, name in enumerate(f.links):  # where they drain to: the builder's check
            if name not in m.links:
                self.add(
                    ("inflows", i, "links", j),
                    f"{name!r} is not a link of the model",
                    _some([n for n, lk in m.links.items() if lk.kind is LinkKind.CONDUIT]),
                )
        for j, name in enumerate(f.subcatchments):
            if name not in m.subcatchments:
                self.add(
                    ("inflows", i, "subcatchments", j),
                    f"{name!r} is not a subcatchment",
                    _some(list(m.subcatchments)),
                )

    def events(self) -> None:
        from solver.swmm import inp_events

        assert self.d.event_series is not None
        gauges = [g for g in self.d.gauges if g and g in self.m.gauges]  # others: reported
        found = inp_events(self.m.path, gauges, self.d.event_series)
        default = self.d.default_event
        if default is not None and default not in found and found:
            self.add(
                ("default_event",),
                f"{default!r} is not one of the events named by event_series",
                ", ".join(sorted(found)),
            )
        if not found:
            self.add(
                ("event_series",),
                "no time series of the model match this pattern",
                'e.g. "{event}raingage{index}" for series oct2005raingage1 read by RG1',
            )
