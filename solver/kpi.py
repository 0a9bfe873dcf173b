"""Key performance indicators of a closed-loop run, and reading SWMM's report file.

Pure: no pyswmm import. :func:`compute_kpis` turns the per-node flooding volumes and the volume
delivered to the treatment plant (both read from SWMM by ``solver.simulation``) into the numbers
of the paper's tables; :func:`read_report` parses the summaries of a SWMM ``.rpt`` file.

All volumes are m3. SWMM's report prints volumes in 10^6 litres (CMS models) and converts them
from its internal cubic feet with a slightly different factor than the toolkit getters do; the
two differ by about 0.011 %, far below anything reported here.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from solver.accounting import MassBalance, mass_balance, spills_of_traces

if TYPE_CHECKING:
    from solver.network import Network


@dataclass
class KPIs:
    """Closed-loop results of one run, in m3."""

    cso: dict[str, float]  # report label -> overflow volume, in network.structures() order
    river: float  # sum of ``cso`` over structures draining to a water named "river" (else 0)
    creek: float  # sum of ``cso`` over structures draining to a water named "creek" (else 0)
    total: float  # sum of ``cso`` over all structures (Astlingen: river + creek)
    wwtp: float  # volume delivered to network.wwtp_outfall
    other_flooding: dict[str, float] = field(default_factory=dict)  # non-CSO nodes that flooded
    weighted_cost: float = 0.0  # see weighted_cost()
    continuity: dict[str, float] = field(default_factory=dict)  # SWMM flow-routing continuity
    overflow_priority: float = 0.0  # see overflow_priority()
    # receiving water -> sum of ``cso`` over its structures, in network.receiving_waters order
    by_receiving: dict[str, float] = field(default_factory=dict)
    # report label -> spill events under the 12/24 rule, and hours spilled (solver/accounting)
    spill_events: dict[str, float] = field(default_factory=dict)
    spill_hours: dict[str, float] = field(default_factory=dict)

    @property
    def flooding(self) -> float:
        """All flooding: the overflow structures plus every other node that flooded."""
        return self.total + sum(self.other_flooding.values())

    @property
    def total_spill(self) -> float:
        """Every spill of the run: the overflow structures and the other flooded nodes."""
        return self.flooding

    @property
    def stored_end(self) -> float | None:
        """Water still stored in the network at the end (SWMM's final stored volume), m3."""
        v = self.continuity.get("final_stored_volume")
        return None if v is None else float(v)

    def mass_balance(self) -> MassBalance | None:
        """Inflow against WWTP, CSO, other flooding, other outflow, losses and the water stored
        at the end (:func:`solver.accounting.mass_balance`); ``None`` without continuity."""
        return mass_balance(
            self.continuity, self.wwtp, self.total, sum(self.other_flooding.values())
        )

    def accounting(self) -> dict[str, float]:
        """The mass balance as a mapping (empty without continuity)."""
        mb = self.mass_balance()
        return {} if mb is None else mb.to_dict()

    def to_dict(self) -> dict[str, Any]:
        return {
            "cso": {k: float(v) for k, v in self.cso.items()},
            "river": float(self.river),
            "creek": float(self.creek),
            "total": float(self.total),
            "wwtp": float(self.wwtp),
            "other_flooding": {k: float(v) for k, v in self.other_flooding.items()},
            "weighted_cost": float(self.weighted_cost),
            "continuity": {k: float(v) for k, v in self.continuity.items()},
            "overflow_priority": float(self.overflow_priority),
            "by_receiving": {k: float(v) for k, v in self.by_receiving.items()},
            "spill_events": {k: float(v) for k, v in self.spill_events.items()},
            "spill_hours": {k: float(v) for k, v in self.spill_hours.items()},
            "accounting": self.accounting(),  # derived: not read back
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> KPIs:
        return cls(
            cso={k: float(v) for k, v in d["cso"].items()},
            river=float(d["river"]),
            creek=float(d["creek"]),
            total=float(d["total"]),
            wwtp=float(d["wwtp"]),
            other_flooding={k: float(v) for k, v in d.get("other_flooding", {}).items()},
            weighted_cost=float(d.get("weighted_cost", 0.0)),
            continuity={k: float(v) for k, v in d.get("continuity", {}).items()},
            overflow_priority=float(d.get("overflow_priority", 0.0)),
            # stored before receiving waters were a mapping: Astlingen's two
            by_receiving={
                k: float(v) for k, v in d.get("by_receiving", _astlingen_waters(d)).items()
            },
            spill_events={k: float(v) for k, v in (d.get("spill_events") or {}).items()},
            spill_hours={k: float(v) for k, v in (d.get("spill_hours") or {}).items()},
        )

    def with_spills(self, traces: Mapping[str, np.ndarray], dt: float) -> KPIs:
        """These KPIs with each structure's spill events and hours from a run's ``cso_<label>``
        traces (mean overflow rate per step of ``dt`` s)."""
        counts = spills_of_traces(list(self.cso), traces, dt)
        self.spill_events = {k: v["events"] for k, v in counts.items()}
        self.spill_hours = {k: v["hours"] for k, v in counts.items()}
        return self


def _astlingen_waters(d: dict[str, Any]) -> dict[str, float]:
    """The mapping of a run stored before KPIs had one: Astlingen's two waters."""
    return {"river": float(d["river"]), "creek": float(d["creek"])}


def _check(network: Network, cso: dict[str, float]) -> dict[str, str]:
    labels = {node: label for node, label, _ in network.structures()}
    missing = set(labels.values()) - set(cso)
    if missing:
        raise ValueError(f"cso volumes missing for {sorted(missing)}")
    return labels


def weighted_cost(network: Network, cso: dict[str, float], wwtp: float) -> float:
    """The operational objectives of the MPC (the ``Q' z`` term of eq. 43) over a whole run.

    ``w_river_creek * (total CSO of all structures) + w_wwtp * wwtp`` in m3, with the weights of
    ``network.weights`` (2 and -1: overflow to river or creek costs twice what water sent to the
    plant gains), each structure's overflow times the weight of its receiving water (Astlingen:
    1 for both). Summed over a run, the step-wise flow terms become these volumes.

    The paper's other term, the accumulated overflow volume weighted per tank (Table 2: 1000 for
    T1 up to 10000 for T6), is a penalty device that ranks where an unavoidable overflow should
    happen inside the horizon; it is reported separately as :func:`overflow_priority`.
    """
    labels = _check(network, cso)
    weight = _receiving_weights(network)
    if all(v == 1.0 for v in weight.values()):  # as before receiving waters had weights
        total = sum(cso[label] for label in labels.values())
    else:
        total = sum(weight[rw] * cso[label] for _, label, rw in network.structures())
    w = network.weights
    return float(w.river_creek_flow * total + w.wwtp_flow * wwtp)


def _receiving_weights(network: Network) -> dict[str, float]:
    weights = dict(network.receiving_waters)
    for _, _, rw in network.structures():
        weights.setdefault(rw, 1.0)
    return weights


def overflow_priority(network: Network, cso: dict[str, float]) -> float:
    """``sum_tanks W_tank * CSO_tank`` (m3 weighted by Table 2 of the paper)."""
    labels = _check(network, cso)
    return float(sum(t.overflow_weight * cso[labels[t.name]] for t in network.tanks))


def compute_kpis(
    network: Network,
    flooding: dict[str, float],
    wwtp: float,
    continuity: dict[str, float] | None = None,
) -> KPIs:
    """KPIs from the flooding volume of every node (SWMM node name -> m3) and the WWTP volume.

    Nodes that are overflow structures go to ``cso`` (by report label); any other node with a
    flooding volume > 0 goes to ``other_flooding`` (by node name).
    """
    structures = network.structures()
    cso = {label: float(flooding.get(node, 0.0)) for node, label, _ in structures}
    by_receiving = {
        r: float(sum(cso[label] for _, label, rw in structures if rw == r))
        for r in _receiving_weights(network)
    }
    river = by_receiving.get("river", 0.0)
    creek = by_receiving.get("creek", 0.0)
    others = sum(v for r, v in by_receiving.items() if r not in ("river", "creek"))
    nodes = {node for node, _, _ in structures}
    other = {n: float(v) for n, v in flooding.items() if n not in nodes and v > 0.0}
    return KPIs(
        cso=cso,
        river=float(river),
        creek=float(creek),
        total=float(river + creek) + others,
        wwtp=float(wwtp),
        other_flooding=other,
        weighted_cost=weighted_cost(network, cso, wwtp),
        continuity=dict(continuity or {}),
        overflow_priority=overflow_priority(network, cso),
        by_receiving=by_receiving,
    )


def cso_percent_change(value: float, reference: float) -> float:
    """Change of an overflow volume against the reference, paper's sign: positive = less overflow.

    ``(reference - value) / reference * 100``; 0 when both are 0, NaN when only the reference is.
    """
    return _change(reference - value, reference)


def wwtp_percent_change(value: float, reference: float) -> float:
    """Change of the WWTP volume against the reference: positive = more water to the plant.

    ``(value - reference) / reference * 100``; 0 when both are 0, NaN when only the reference is.
    """
    return _change(value - reference, reference)


#: The paper's convention for CSO tables (positive = less overflow than the reference).
percent_change = cso_percent_change


def _change(diff: float, reference: float) -> float:
    if reference == 0.0:
        return 0.0 if diff == 0.0 else math.nan
    return float(diff / reference * 100.0)


# --------------------------------------------------------------------------------------------
# The .rpt file

#: m3 per report volume unit (the second volume column of SWMM's continuity tables).
_VOLUME_UNITS = {"10^6 ltr": 1000.0, "10^6 gal": 3785.411784}

_RULE = re.compile(r"^\s*\*{5,}")  # banner rows (continuity banners also carry units)
_DOTS = re.compile(r"^\s*(?P<label>[A-Za-z][A-Za-z ()%]*?)\s*\.{2,}\s*(?P<values>.*)$")


class ReportError(ValueError):
    """A SWMM report that lacks a summary the code needs."""


@dataclass
class Report:
    """What the code reads from a SWMM .rpt: continuity, flooding and outfall volumes in m3."""

    continuity: dict[str, float]  # snake_case label -> m3; continuity_error_pct in %
    runoff_continuity_error_pct: float | None
    flooding: dict[str, float]  # node -> m3 (Node Flooding Summary)
    outfalls: dict[str, float]  # outfall -> m3 (Outfall Loading Summary, Total Volume)
    errors: list[str]
    warnings: list[str]


def _key(label: str) -> str:
    label = label.replace("(%)", "pct")
    return re.sub(r"[^a-z0-9]+", "_", label.lower()).strip("_")


def _block(lines: list[str], title: str) -> tuple[str, list[str]]:
    """The line that starts with ``title`` and the lines after it, up to the next banner."""
    for i, line in enumerate(lines):
        if line.strip().startswith(title):
            out: list[str] = []
            start = i + 1
            if start < len(lines) and _RULE.match(lines[start]):
                start += 1  # the banner row under the title
            for nxt in lines[start:]:
                if _RULE.match(nxt):
                    break
                out.append(nxt)
            return line, out
    raise ReportError(f"report has no {title!r} section")


def _unit(text: str) -> float:
    for unit, factor in _VOLUME_UNITS.items():
        if unit in text:
            return factor
    raise ReportError(f"unknown volume units in {text.strip()[:80]!r}")


def _continuity(
    lines: list[str], title: str, volumes: bool = True
) -> tuple[dict[str, float], float | None]:
    """A continuity table: volumes (second column, converted to m3) and the error in %.

    The title row carries the column units, e.g. ``Flow Routing Continuity  hectare-m  10^6 ltr``.
    With ``volumes=False`` only the continuity error is read.
    """
    header, block = _block(lines, title)
    values: dict[str, float] = {}
    error = None
    factor: float | None = None
    for line in block:
        m = _DOTS.match(line)
        if not m:
            continue
        key = _key(m.group("label"))
        nums = [float(x) for x in m.group("values").split()]
        if not nums:
            continue
        if key.startswith("continuity_error"):
            error = nums[0] if error is None else error
        elif volumes and len(nums) >= 2:
            factor = factor if factor is not None else _unit(header)
            values[key] = nums[1] * factor
    return values, error


def _table(lines: list[str], title: str) -> tuple[float, list[list[str]]]:
    """Volume unit (m3 per report unit) and rows of a summary table; (1, []) when absent."""
    try:
        _, block = _block(lines, title)
    except ReportError:
        return 1.0, []
    rows: list[list[str]] = []
    header: list[str] = []
    dashes = 0
    for line in block:
        if line.strip().startswith("---"):
            dashes += 1
        elif dashes == 1:
            header.append(line)
        elif dashes >= 2 and line.strip():
            rows.append(line.split())
    if not rows:
        return 1.0, []
    return _unit("\n".join(header)), rows


def parse_report(text: str) -> Report:
    """Parse the text of a SWMM .rpt (only the summaries this project uses)."""
    lines = text.splitlines()
    errors = [ln.strip() for ln in lines if ln.strip().startswith("ERROR")]
    warnings = [ln.strip() for ln in lines if ln.strip().startswith("WARNING")]
    if errors:
        return Report({}, None, {}, {}, errors, warnings)
    continuity, err = _continuity(lines, "Flow Routing Continuity")
    continuity["continuity_error_pct"] = err if err is not None else math.nan
    try:
        _, runoff_err = _continuity(lines, "Runoff Quantity Continuity", volumes=False)
    except ReportError:
        runoff_err = None
    # Node Flooding Summary: node, hours, max rate, days, hr:min, total volume, max ponded depth
    f_flood, rows = _table(lines, "Node Flooding Summary")
    flooding = {r[0]: float(r[5]) * f_flood for r in rows if len(r) >= 6}
    # Outfall Loading Summary: outfall, flow freq, avg flow, max flow, total volume, loads...
    f_out, rows = _table(lines, "Outfall Loading Summary")
    outfalls = {r[0]: float(r[4]) * f_out for r in rows if len(r) >= 5 and r[0] != "System"}
    return Report(continuity, runoff_err, flooding, outfalls, errors, warnings)


def read_report(path: str | Path) -> Report:
    """Parse a SWMM .rpt file (CMS or CFS flow units)."""
    return parse_report(Path(path).read_text(encoding="utf-8", errors="replace"))
