"""A finished run's traces in a time window, downsampled keeping peaks."""

from __future__ import annotations

import math
from dataclasses import dataclass
from datetime import datetime

import numpy as np
from sqlalchemy.orm import Session

from backend.services.downsample import minmax_indices
from backend.services.errors import Invalid
from solver.evaluation import TraceNames
from solver.network import Network
from storage import repository as repo
from storage.models import Run


@dataclass(frozen=True)
class TraceWindow:
    run_id: int
    dt: float
    start_time: datetime | None  # the simulation start (model time); None: not a shipped event
    steps: int  # steps in the whole run
    window: tuple[float, float]  # seconds after the start
    downsampled: bool
    series: dict[str, tuple[list[float], list[float | None]]]  # name -> (t, values)
    # name -> unit (solver/evaluation/traces.py); None: no catalogue name
    units: dict[str, str | None]


def trace_window(
    session: Session,
    network: Network,
    run: Run,
    names: list[str] | None,
    start: float | None,
    end: float | None,
    max_points: int,
) -> TraceWindow:
    """``names`` (None: all) between ``start`` and ``end`` seconds after the simulation start,
    at most ``max_points`` per series (min-max downsampling). Raises Invalid."""
    available = repo.trace_names(session, [run.id])[run.id]
    if names is not None:
        missing = sorted(set(names) - set(available))
        if missing:
            raise Invalid("names", f"unknown trace(s) {missing} for run {run.id}")
    if start is not None and end is not None and end <= start:
        raise Invalid("end", "end must be after start")
    dt = float(network.dt)
    steps = int((run.timings or {}).get("steps", 0))
    lo = start if start is not None else 0.0
    series: dict[str, tuple[list[float], list[float | None]]] = {}
    down = False
    # one series at a time: a year-long run's traces are never all in memory together
    for name in names if names is not None else available:
        values = np.asarray(repo.load_traces(session, run.id, [name])[name], dtype=float)
        steps = max(steps, len(values))
        hi = end if end is not None else steps * dt
        k0 = max(0, int(math.ceil(lo / dt - 1e-9)))
        k1 = min(len(values), int(math.floor(hi / dt + 1e-9)) + 1)
        v = values[k0:k1]
        idx = minmax_indices(v, max_points) if len(v) else np.arange(0)
        down = down or len(idx) < len(v)
        series[name] = (
            ((k0 + idx) * dt).tolist(),
            [None if not math.isfinite(x) else x for x in v[idx].tolist()],
        )
        del values, v
    hi = end if end is not None else steps * dt
    start_time = network.event(run.event).start if run.event in network.events else None
    catalogue = TraceNames(network)
    units = {name: catalogue.unit(name) for name in series}
    return TraceWindow(run.id, dt, start_time, steps, (lo, hi), down, series, units)
