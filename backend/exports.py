"""Forecast files written in the formats the upload parser reads (wide CSV, JSON)."""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Sequence
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np

from solver.forecast import InflowForecast, synthetic
from solver.network import Network


def _iso(t: datetime) -> str:
    t = t.replace(tzinfo=UTC) if t.tzinfo is None else t.astimezone(UTC)
    return t.strftime("%Y-%m-%dT%H:%M:%SZ")


def inflow_csv(
    reference_time: datetime,
    dt: float,
    names: Sequence[str],
    mean: np.ndarray,
    std: np.ndarray,
) -> bytes:
    """Wide layout: ``time,<w>_mean,<w>_std,...``, one row per step (full precision)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["time"] + [f"{n}_{q}" for n in names for q in ("mean", "std")])
    for k in range(mean.shape[0]):
        t = reference_time + timedelta(seconds=k * dt)
        row = [_iso(t)]
        for i in range(len(names)):
            row += [repr(float(mean[k, i])), repr(float(std[k, i]))]
        w.writerow(row)
    return buf.getvalue().encode("utf-8")


def inflow_json(
    reference_time: datetime,
    dt: float,
    names: Sequence[str],
    mean: np.ndarray,
    std: np.ndarray,
) -> bytes:
    doc = {
        "reference_time": _iso(reference_time),
        "dt": dt,
        "inflows": {
            n: {"mean": mean[:, i].tolist(), "std": std[:, i].tolist()}
            for i, n in enumerate(names)
        },
    }
    return (json.dumps(doc) + "\n").encode("utf-8")


def event_forecast(
    network: Network,
    event: str,
    workdir: Path,
    *,
    scale: float = 1.0,
    offset: float = 0.0,
    bound: float = 0.5,
    seed: int | None = None,
) -> InflowForecast:
    """The paper's synthetic forecast of an event (from its perfect forecast: one uncontrolled
    SWMM run, so call this in a process that runs no other simulation)."""
    from solver.simulation import perfect_forecast

    actual = perfect_forecast(network, event, workdir)
    return synthetic(actual, scale=scale, offset=offset, bound=bound, seed=seed)


def event_forecast_file(
    network: Network,
    event: str,
    workdir: Path,
    fmt: str = "csv",
    **options: float | int | None,
) -> bytes:
    fc = event_forecast(network, event, workdir, **options)  # type: ignore[arg-type]
    start = network.event(event).start
    writer = inflow_csv if fmt == "csv" else inflow_json
    return writer(start, fc.dt, fc.names, fc.mean, fc.std)
