"""Key performance indicators of a closed-loop run, and reading SWMM's report file.

Pure: no pyswmm import. :func:`compute_kpis` turns the per-node flooding volumes and the volume
delivered to the treatment plant (both read from SWMM by ``solver.plant.simulation``) into
the numbers of the paper's tables; :func:`read_report` parses the summaries of a SWMM ``.rpt`` file.

All volumes are m3. SWMM's report prints volumes in 10^6 litres (CMS models) and converts them
from its internal cubic feet with a slightly different factor than the toolkit getters do; the
two differ by about 0.011 %, far below anything reported here.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from solver.evaluation.accounting import MassBalance, mass_balance, spills_of_traces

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
    # report label -> spill events under the 12/24 rule, and hours spilled
    # (solver/evaluation/accounting)
    spill_events: dict[str, float] = field(default_factory=dict)
    spill_hours: dict[str, float] = field(default_factory=dict)
    # the part of ``total`` spilled to structures that are outfalls (an overflow weir to a
    # river outfall): SWMM's continuity counts it as external outflow, not as flooding
    cso_to_outfalls: float = 0.0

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
        at the end (:func:`solver.evaluation.accounting.mass_balance`); ``None`` without
        continuity."""
        return mass_balance(
            self.continuity,
            self.wwtp,
            self.total,
            sum(self.other_flooding.values()),
            self.cso_to_outfalls,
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
            "cso_to_outfalls": float(self.cso_to_outfalls),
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
            cso_to_outfalls=float(d.get("cso_to_outfalls", 0.0)),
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
    outfalls: Collection[str] = (),
) -> KPIs:
    """KPIs from the flooding volume of every node (SWMM node name -> m3) and the WWTP volume.

    Nodes that are overflow structures go to ``cso`` (by report label); any other node with a
    flooding volume > 0 goes to ``other_flooding`` (by node name). ``outfalls``: the structures
    that are outfalls (their volume is what flowed into them; the balance takes it out of
    SWMM's external outflow, where continuity counts it).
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
        cso_to_outfalls=float(sum(cso[label] for node, label, _ in structures if node in outfalls)),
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
