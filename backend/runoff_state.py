"""Where a run-off job starts SWMM: the network's state at the rain forecast's issue time.

In order: a hot start file named in the job's params (``"hotstart": path``); else a warm-up of
the ``warmup_s`` seconds (default :data:`WARMUP_S`, 24 h) before the issue time with the rain
observed at each gauge (observations, quantity ``rain``, sensor = gauge name); else, when no
gauge has an observation in that window, the rain of the earlier stored rain forecasts of the
network (each step from the newest forecast issued at or before it that covers it: their first
steps); else the model's initial state ("empty"). Steps without a value count as dry (0 mm/h);
how many steps had one is stated (``coverage``).
"""

from __future__ import annotations

from collections.abc import Sequence
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import numpy as np
from sqlalchemy.orm import Session

from solver.runoff import InitialState
from storage import repository as repo
from storage.models import Forecast
from storage.repository import warmup as warmup_repo

WARMUP_S = 86400.0
#: earlier rain forecasts issued more than this before the warm-up are not looked at
LOOKBACK = timedelta(days=7)


def initial_state(
    session: Session,
    network: str,
    gauges: Sequence[str],
    issue: datetime | None,
    dt: float,
    params: dict[str, Any],
) -> tuple[InitialState, dict[str, Any]]:
    """The initial state of a run-off job and what the stored forecast's meta says of it."""
    hot = params.get("hotstart")
    if hot:
        path = Path(str(hot))
        if not path.is_file():
            raise ValueError(f"hot start file {path.name} does not exist")
        return InitialState(hotstart=path, label=f"hotstart {path.name}"), {}
    warmup_s = float(params.get("warmup_s", WARMUP_S))
    steps = int(warmup_s // dt)
    if issue is None or steps <= 0:
        return InitialState(), {}
    issue = issue.astimezone(UTC)
    start = issue - timedelta(seconds=steps * dt)
    hours = f"{warmup_s / 3600:g} h"
    for what, rain in (
        ("observed rain", _observed(session, network, gauges, start, steps, dt)),
        ("earlier rain forecasts", _forecast(session, network, gauges, start, steps, dt)),
    ):
        value, seen = rain
        if seen.any():
            detail = {
                "warmup": {
                    "source": what,
                    "start": start.isoformat(),
                    "steps": steps,
                    "coverage": {g: float(seen[:, j].mean()) for j, g in enumerate(gauges)},
                    "depth_mm": {
                        g: float(value[:, j].sum() * dt / 3600) for j, g in enumerate(gauges)
                    },
                }
            }
            return InitialState(value, label=f"warm-up from {what} {hours}"), detail
    return InitialState(), {"warmup": f"no rain observed or forecast in the {hours} before"}


def _observed(
    session: Session, network: str, gauges: Sequence[str], start: datetime, steps: int, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """Mean observed intensity per step and gauge, and which (step, gauge) had an observation."""
    total = np.zeros((steps, len(gauges)))
    count = np.zeros((steps, len(gauges)))
    end = start + timedelta(seconds=steps * dt)
    col = {g: j for j, g in enumerate(gauges)}
    for ob in warmup_repo.rain_observations(session, network, gauges, start, end):
        j = col.get(ob.sensor)
        if j is None:
            continue
        k = int((ob.time.astimezone(UTC) - start).total_seconds() // dt)
        if 0 <= k < steps:
            total[k, j] += float(ob.value)
            count[k, j] += 1
    seen = count > 0
    return np.where(seen, total / np.maximum(count, 1), 0.0), seen


def _ends_after(ref: datetime, steps: int, dt: float, t: datetime) -> bool:
    return ref.astimezone(UTC) + timedelta(seconds=steps * dt) > t


def _forecast(
    session: Session, network: str, gauges: Sequence[str], start: datetime, steps: int, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """Per step, the row of the newest rain forecast issued at or before it that covers it."""
    value = np.zeros((steps, len(gauges)))
    seen = np.zeros((steps, len(gauges)), dtype=bool)
    end = start + timedelta(seconds=steps * dt)
    covering = [
        i
        for i, ref, n, step in warmup_repo.rain_forecasts_issued(
            session, network, start - LOOKBACK, end
        )
        if step == dt and ref is not None and _ends_after(ref, n, dt, start)
    ]
    for fc_id in covering:  # oldest issue first: newer forecasts overwrite
        fc = session.get(Forecast, fc_id)
        if fc is None or fc.reference_time is None:
            continue
        mean, _ = repo.forecast_arrays(fc)
        cols = [list(fc.inflows).index(g) if g in fc.inflows else -1 for g in gauges]
        k0 = int(round((fc.reference_time.astimezone(UTC) - start).total_seconds() / dt))
        for r in range(mean.shape[0]):
            k = k0 + r
            if 0 <= k < steps:
                for j, c in enumerate(cols):
                    if c >= 0:
                        value[k, j], seen[k, j] = float(mean[r, c]), True
    return value, seen
