"""How well the drafted delays predict: lagged correlation in an uncontrolled SWMM run.

For each tank, the flow leaving it (its outlet link) and the part of the flow arriving at the end
of its flow path that comes from it are recorded every ``sample_s`` seconds of the model's own
simulation period, with every setting left as the .inp has it. "The part that comes from it" is
the last link's flow minus the flows of the other links that join the path on the way (local
run-off and the other tanks' outflows): without this the shared rain dominates the correlation
at lag 0. The lag (in seconds) that maximizes the correlation of their changes (first
differences, which removes the slow common trend of an event) is the measured delay; it is
compared with the full-flow travel time of the draft. Only one SWMM simulation is open at a
time.
"""

from __future__ import annotations

import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from solver.network.draft.draft import Draft
from solver.swmm import ModelUnits


@dataclass(frozen=True)
class DelayFit:
    tank: str
    upstream: str  # the tank's outlet link
    downstream: str  # the last link of its flow path
    travel_s: float | None  # the draft's full-flow travel time
    predicted: int | None  # the draft's delay, steps of dt
    measured_s: float  # lag of the largest correlation, s
    measured: int  # the same in steps of dt (rounded)
    corr_best: float  # correlation at the measured lag
    corr_predicted: float | None  # correlation at the predicted delay (in steps of dt)

    @property
    def agrees(self) -> bool:
        return self.predicted == self.measured


def record_flows(
    inp_path: str | Path, links: list[str], sample_s: float, workdir: str | Path | None = None
) -> dict[str, np.ndarray]:
    """Flows of ``links`` every ``sample_s`` s over the model's period, settings untouched.

    The run uses a copy of the .inp in ``workdir`` (default: a temporary folder), so SWMM's
    report and output files never land next to the model.
    """
    from pyswmm import Links, Simulation

    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(workdir) if workdir else Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        copy = folder / Path(inp_path).name
        shutil.copyfile(inp_path, copy)
        rows: list[list[float]] = []
        with Simulation(str(copy)) as sim:
            objs = [Links(sim)[name] for name in links]
            units = ModelUnits(str(sim.flow_units).upper())
            sim.step_advance(int(sample_s))
            for _ in sim:
                rows.append([units.to_si(lk.flow, "flow") for lk in objs])
    data = np.array(rows, dtype=float).reshape(-1, len(links))
    return {name: data[:, i] for i, name in enumerate(links)}


def lagged_correlation(x: np.ndarray, y: np.ndarray, max_lag: int) -> np.ndarray:
    """Correlation of ``diff(x)[t]`` with ``diff(y)[t + lag]`` for lag = 0..max_lag."""
    dx, dy = np.diff(x), np.diff(y)
    out = np.full(max_lag + 1, np.nan)
    for lag in range(max_lag + 1):
        a, b = dx[: len(dx) - lag], dy[lag:]
        if len(a) > 2 and a.std() > 0 and b.std() > 0:
            out[lag] = float(np.corrcoef(a, b)[0, 1])
    return out


def side_links(draft: Draft, tank: str) -> list[str]:
    """Links that join ``tank``'s flow path from elsewhere before its end node."""
    t = next(t for t in draft.tanks if t.name == tank)
    if t.path is None:
        return []
    on_path = {lk.name for lk in t.path.links}
    nodes = [lk.dst for lk in t.path.links[:-1]]
    return sorted(
        {lk.name for n in nodes for lk in draft.model.links_to(n) if lk.name not in on_path}
    )


def measure_delays(
    draft: Draft,
    *,
    inp_path: str | Path | None = None,
    sample_s: float = 30.0,
    max_lag_s: float = 1800.0,
    workdir: str | Path | None = None,
) -> list[DelayFit]:
    """One :class:`DelayFit` per tank that has an outlet and a flow path (one SWMM run)."""
    pairs = [
        (t, t.path.links[0].name, t.path.links[-1].name, side_links(draft, t.name))
        for t in draft.tanks
        if t.outlet is not None and t.path is not None and len(t.path.links) > 1
    ]
    if not pairs:
        return []
    names = sorted({n for _, a, b, side in pairs for n in (a, b, *side)})
    flows = record_flows(inp_path or draft.model.path, names, sample_s, workdir)
    max_lag = int(max_lag_s // sample_s)
    fits = []
    for t, up, down, side in pairs:
        own = flows[down] - sum((flows[n] for n in side), np.zeros_like(flows[down]))
        corr = lagged_correlation(flows[up], own, max_lag)
        if np.all(np.isnan(corr)):
            continue
        best = int(np.nanargmax(corr))
        measured_s = best * sample_s
        pred_corr = None
        if t.delay is not None:
            lag = int(round(t.delay * draft.dt / sample_s))
            pred_corr = float(corr[lag]) if lag <= max_lag else None
        fits.append(
            DelayFit(
                tank=t.name,
                upstream=up,
                downstream=down,
                travel_s=t.travel_s,
                predicted=t.delay,
                measured_s=measured_s,
                measured=int(round(measured_s / draft.dt)),
                corr_best=float(corr[best]),
                corr_predicted=pred_corr,
            )
        )
    return fits


def delay_report(fits: list[DelayFit]) -> str:
    """A small table: travel time vs. measured lag, per tank link."""
    lines = ["tank  link -> link        travel s  measured s  delay  measured  corr"]
    for f in fits:
        travel = "-" if f.travel_s is None else f"{f.travel_s:.0f}"
        lines.append(
            f"{f.tank:<5} {f.upstream + ' -> ' + f.downstream:<18} {travel:>8}"
            f"  {f.measured_s:>10.0f}  {f.predicted!s:>5}  {f.measured:>8}  {f.corr_best:.2f}"
        )
    return "\n".join(lines)
