"""Spill counting as regulators count it, and the volume balance of a run.

Pure: numpy only, no SWMM. Two things the CSO table alone does not say:

- :func:`count_spills`: the number of spill events of one overflow structure under the 12/24
  rule of event duration monitoring (EDM) in England (Environment Agency, "Event Duration
  Monitoring - storm overflows", the counting method): the first spill starts a 12-hour block,
  which counts as one event whatever happens in it; spilling in each following 24-hour block
  counts as one more event; a following 24-hour block without spilling ends the sequence, and
  the next spill starts a new 12-hour block. A step counts as spilling when the structure's mean
  overflow rate over it exceeds :data:`SPILL_THRESHOLD` (m3/s). Beside the count: the hours
  spilled (the spilling steps' lengths summed).
- :func:`volume_over_limits`: what the controlled outlets crossing each flow limit of the
  description passed above its max_flow (the checks of a hard limit: do no harm, the skip rule).
- :func:`mass_balance`: SWMM's flow-routing inflows (and the water stored at the start) against
  what left or stayed: the WWTP, the overflow structures, the other flooded nodes, other
  outfalls, losses and the water stored at the end; the residual is what SWMM's own continuity
  error leaves open.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from solver.evaluation.traces import CSO, TraceNames

if TYPE_CHECKING:
    from solver.network import Network

#: Mean overflow rate over a control step above which the step counts as spilling, m3/s
#: (1 L/s: 0.3 m3 in a step of 300 s; SWMM leaves rates of 1e-6 m3/s and less after a spill).
SPILL_THRESHOLD = 1e-3

#: The 12/24 rule's first block and each further block, hours.
FIRST_BLOCK_H = 12.0
NEXT_BLOCK_H = 24.0


@dataclass(frozen=True)
class SpillCount:
    """One structure's spills: events (12/24 rule) and hours spilled."""

    events: int
    hours: float

    def to_dict(self) -> dict[str, float]:
        return {"events": float(self.events), "hours": float(self.hours)}


def spill_intervals(
    rate: Sequence[float] | np.ndarray, dt: float, threshold: float = SPILL_THRESHOLD
) -> list[tuple[float, float]]:
    """The spilling intervals ``[start, end)`` in hours from the start: runs of consecutive
    steps (length ``dt`` s) whose mean rate exceeds ``threshold``. NaN counts as dry."""
    r = np.nan_to_num(np.asarray(rate, dtype=float), nan=0.0)
    wet = r > threshold
    out: list[tuple[float, float]] = []
    k, n = 0, len(wet)
    while k < n:
        if not wet[k]:
            k += 1
            continue
        j = k
        while j < n and wet[j]:
            j += 1
        out.append((k * dt / 3600.0, j * dt / 3600.0))
        k = j
    return out


def count_events(intervals: Sequence[tuple[float, float]]) -> int:
    """Spill events of sorted, disjoint spilling intervals (hours) under the 12/24 rule.

    A block ``[b0, b1)`` holds spilling when an interval overlaps it by more than nothing
    (an interval ending exactly at ``b0`` does not reach it)."""
    events = 0
    i, n = 0, len(intervals)
    while i < n:
        block_end = intervals[i][0] + FIRST_BLOCK_H
        events += 1
        while True:
            # skip the intervals that end inside the block just counted
            while i < n and intervals[i][1] <= block_end:
                i += 1
            if i == n:
                return events
            # interval i ends after block_end: it spills in the next block if it starts in it
            if intervals[i][0] < block_end + NEXT_BLOCK_H:
                events += 1
                block_end += NEXT_BLOCK_H
            else:
                break  # a whole 24-hour block dry: the next spill starts a new sequence
    return events


def count_spills(
    rate: Sequence[float] | np.ndarray, dt: float, threshold: float = SPILL_THRESHOLD
) -> SpillCount:
    """Events (12/24 rule) and hours spilled of one structure's mean overflow rate per step."""
    iv = spill_intervals(rate, dt, threshold)
    return SpillCount(count_events(iv), float(sum(e - s for s, e in iv)))


def spill_counts(
    cso_rates: Mapping[str, Sequence[float] | np.ndarray],
    dt: float,
    threshold: float = SPILL_THRESHOLD,
) -> dict[str, dict[str, float]]:
    """``label -> {"events", "hours"}`` for each structure's rate series (m3/s per step)."""
    return {k: count_spills(v, dt, threshold).to_dict() for k, v in cso_rates.items()}


def spills_of_traces(
    labels: Sequence[str], traces: Mapping[str, np.ndarray], dt: float
) -> dict[str, dict[str, float]]:
    """:func:`spill_counts` of the ``cso_<label>`` traces of a run (labels without a trace
    are left out)."""
    rates = {lb: traces[name] for lb in labels if (name := CSO.name(lb)) in traces}
    return spill_counts(rates, dt)


# --- the volume balance --------------------------------------------------------------------------

_INFLOWS = (
    "dry_weather_inflow",
    "wet_weather_inflow",
    "groundwater_inflow",
    "rdii_inflow",
    "external_inflow",
    "initial_stored_volume",
)
_LOSSES = ("evaporation_loss", "exfiltration_loss")


@dataclass(frozen=True)
class MassBalance:
    """Volumes of a run in m3: what came in against where it went."""

    inflow: float  # SWMM's routing inflows plus the volume stored at the start
    wwtp: float
    cso: float  # the overflow structures
    other_flooding: float  # every other node that flooded (Astlingen: J15, J1)
    other_outflow: float  # outfalls other than the plant and the structures
    losses: float  # evaporation and exfiltration
    stored_end: float
    continuity_error_pct: float  # SWMM's own flow-routing continuity error

    @property
    def outflow(self) -> float:
        return (
            self.wwtp
            + self.cso
            + self.other_flooding
            + self.other_outflow
            + self.losses
            + self.stored_end
        )

    @property
    def residual(self) -> float:
        """``inflow - outflow``, m3."""
        return self.inflow - self.outflow

    @property
    def residual_pct(self) -> float:
        return 100.0 * self.residual / self.inflow if self.inflow else math.nan

    @property
    def total_spill(self) -> float:
        """Every spill: the structures and the other flooded nodes."""
        return self.cso + self.other_flooding

    def to_dict(self) -> dict[str, float]:
        return {
            "inflow": self.inflow,
            "wwtp": self.wwtp,
            "cso": self.cso,
            "other_flooding": self.other_flooding,
            "other_outflow": self.other_outflow,
            "losses": self.losses,
            "stored_end": self.stored_end,
            "total_spill": self.total_spill,
            "residual": self.residual,
            "residual_pct": self.residual_pct,
            "continuity_error_pct": self.continuity_error_pct,
        }


def mass_balance(
    continuity: Mapping[str, float],
    wwtp: float,
    cso: float,
    other_flooding: float,
    cso_to_outfalls: float = 0.0,
) -> MassBalance | None:
    """The balance of a run from SWMM's flow-routing continuity (``KPIs.continuity``); ``None``
    when the run has none (KPIs made by hand, or stored before continuity was kept).

    ``cso_to_outfalls``: the part of ``cso`` that SWMM counts as external outflow (structures
    that are outfalls, e.g. a weir to a river outfall) rather than as flooding."""
    if "final_stored_volume" not in continuity or "external_outflow" not in continuity:
        return None
    inflow = sum(float(continuity.get(k, 0.0)) for k in _INFLOWS)
    other_out = float(continuity["external_outflow"]) - wwtp - cso_to_outfalls
    return MassBalance(
        inflow=inflow,
        wwtp=wwtp,
        cso=cso,
        other_flooding=other_flooding,
        other_outflow=other_out,
        losses=sum(float(continuity.get(k, 0.0)) for k in _LOSSES),
        stored_end=float(continuity["final_stored_volume"]),
        continuity_error_pct=float(continuity.get("continuity_error_pct", math.nan)),
    )


def volume_over_limits(network: Network, traces: Mapping[str, Sequence[float]]) -> float:
    """m3 the controlled outlets crossing each flow limit of ``network`` passed above its
    max_flow in a run's ``traces``: their realized mean flows of each step summed per limit,
    what exceeds max_flow times the step, summed over the steps and the limits (NaN steps, the
    run's first, count as 0)."""
    names = TraceNames(network)
    by_tank = {t.name: t for t in network.controlled}
    total = 0.0
    for lim in network.limits:
        flows = [
            np.nan_to_num(np.asarray(traces[names.realized_mean(by_tank[n].orifice.name)]))
            for n in lim.tanks
            if n in by_tank
        ]
        if flows:
            total += float(np.maximum(sum(flows) - lim.max_flow, 0.0).sum() * network.dt)
    return total
