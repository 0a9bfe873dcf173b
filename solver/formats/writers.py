"""Forecast files written in the formats the readers accept (wide CSV, JSON; see FORMATS.md)."""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Sequence
from datetime import UTC, datetime, timedelta

import numpy as np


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
    """``{"reference_time", "dt", "inflows": {<w>: {"mean": [...], "std": [...]}}}``."""
    doc = {
        "reference_time": _iso(reference_time),
        "dt": dt,
        "inflows": {
            n: {"mean": mean[:, i].tolist(), "std": std[:, i].tolist()} for i, n in enumerate(names)
        },
    }
    return (json.dumps(doc) + "\n").encode("utf-8")
