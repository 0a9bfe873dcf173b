"""Where a run-off job starts SWMM: the network's state at the rain forecast's issue time.

In order: a hot start file named in the job's params (``"hotstart": path``); else the newest
saved state at or before the issue time (at most ``state_max_age_s`` older) from the chain of
earlier conversions or a folder of states (``"hotstart": folder``; :mod:`backend.runoff.chain`),
with a warm-up from the state's time to the issue time (observed rain, else earlier rain
forecasts, else dry); else a warm-up of the ``warmup_s`` seconds (default :data:`WARMUP_S`,
24 h) before the issue time with the rain observed at each gauge (observations, quantity
``rain``, sensor = gauge name); else, when no gauge has an observation in that window, the rain
of the earlier stored rain forecasts of the network (each step from the newest forecast issued
at or before it that covers it: their first steps); else the model's initial state ("empty").
Steps without a value count as dry (0 mm/h); how many steps had one is stated (``coverage``).
The job params come from the settings' ``[runoff]`` (backend/config/runoff.py).
"""

from __future__ import annotations

from collections.abc import Sequence
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import numpy as np
from sqlalchemy.orm import Session

from backend.runoff import chain as runoff_chain
from solver.plant import InitialState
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
    if hot and not Path(str(hot)).is_dir():
        path = Path(str(hot))
        if not path.is_file():
            raise ValueError(f"hot start file {path.name} does not exist")
        return InitialState(hotstart=path, label=f"hotstart {path.name}"), {}
    warmup_s = float(params.get("warmup_s", WARMUP_S))
    if issue is None:
        return InitialState(), {}
    issue = issue.astimezone(UTC)
    saved = runoff_chain.newest(params, network, issue)
    if saved is not None:
        return _from_saved(session, network, gauges, issue, dt, saved)
    steps = int(warmup_s // dt)
    if steps <= 0:
        return InitialState(), {}
    start = issue - timedelta(seconds=steps * dt)
    hours = f"{warmup_s / 3600:g} h"
    found = _rain_before(session, network, gauges, start, steps, dt)
    if found is not None:
        what, value, detail = found
        return InitialState(value, label=f"warm-up from {what} {hours}"), {"warmup": detail}
    return InitialState(), {"warmup": f"no rain observed or forecast in the {hours} before"}


def _rain_before(
    session: Session, network: str, gauges: Sequence[str], start: datetime, steps: int, dt: float
) -> tuple[str, np.ndarray, dict[str, Any]] | None:
    """The rain of ``steps`` steps from ``start``: observed, else earlier forecasts (None:
    neither has a value); what it is, the rain and the meta's ``warmup``."""
    for what, rain in (
        ("observed rain", _observed(session, network, gauges, start, steps, dt)),
        ("earlier rain forecasts", _forecast(session, network, gauges, start, steps, dt)),
    ):
        value, seen = rain
        if seen.any():
            return (
                what,
                value,
                {
                    "source": what,
                    "start": start.isoformat(),
                    "steps": steps,
                    "coverage": {g: float(seen[:, j].mean()) for j, g in enumerate(gauges)},
                    "depth_mm": {
                        g: float(value[:, j].sum() * dt / 3600) for j, g in enumerate(gauges)
                    },
                },
            )
    return None


def _from_saved(
    session: Session,
    network: str,
    gauges: Sequence[str],
    issue: datetime,
    dt: float,
    saved: runoff_chain.SavedState,
) -> tuple[InitialState, dict[str, Any]]:
    """SWMM from a saved state, warmed up from the state's time (on the step grid before the
    issue time) to the issue time."""
    steps = int((issue - saved.time).total_seconds() // dt)
    meta: dict[str, Any] = {"hotstart": saved.to_meta()}
    if steps <= 0:
        meta["warmup"] = "none: the state is at the issue time"
        return InitialState(hotstart=saved.path, label=saved.describe()), meta
    start = issue - timedelta(seconds=steps * dt)
    span = f"{steps * dt / 3600:g} h"
    found = _rain_before(session, network, gauges, start, steps, dt)
    if found is None:
        value = np.zeros((steps, len(gauges)))
        what = "no rain (none observed or forecast)"
        meta["warmup"] = {"source": "dry", "start": start.isoformat(), "steps": steps}
    else:
        what, value, meta["warmup"] = found
    label = f"{saved.describe()} + warm-up from {what} {span}"
    return InitialState(value, hotstart=saved.path, label=label), meta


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
