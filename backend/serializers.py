"""Rows and service results as API responses (no queries here: the route passes what a
response needs besides the row)."""

from __future__ import annotations

from datetime import datetime, timedelta
from typing import Any

from backend.schemas import (
    ForecastCreated,
    ForecastData,
    ForecastOut,
    JobOut,
    PlanOut,
    RunOut,
    SeriesBand,
    SweepOut,
    TraceSeries,
    TracesOut,
)
from backend.services.forecasts import Stored
from backend.services.plans import PlanStatus
from backend.services.sweeps import SweepStatus
from backend.services.traces import TraceWindow
from solver.network import Network
from storage import repository as repo
from storage.models import Forecast, ForecastKind, JobKind, Run


def result_url(run: Run) -> str:
    if run.kind == JobKind.RUN:
        return f"/api/v1/runs/{run.id}"
    if run.kind == JobKind.PLAN:
        return f"/api/v1/plans/{run.id}"
    fc = (run.result or {}).get("forecast_id")
    return f"/api/v1/forecasts/{fc}" if fc else f"/api/v1/forecasts/{run.forecast_id}"


def job_out(run: Run) -> JobOut:
    return JobOut(
        id=run.id,
        kind=run.kind,
        status=run.status,  # a RunStatus value (schemas.Status)
        progress=run.progress,
        sim_time=run.sim_time,
        error=run.error,
        attempts=run.attempts,
        cancel_requested=run.cancel_requested,
        created_at=run.created_at,
        started_at=run.started_at,
        finished_at=run.finished_at,
        result_url=result_url(run),
    )


def run_out(run: Run, trace_names: list[str]) -> RunOut:
    """``trace_names``: from :func:`storage.repository.trace_names` (one query per page)."""
    return RunOut(
        **job_out(run).model_dump(),
        event=run.event,
        controller=run.controller,
        params=run.params,
        forecast_id=run.forecast_id,
        sweep_id=run.sweep_id,
        label=run.label,
        kpis=run.kpis,
        timings=run.timings,
        warnings=list((run.result or {}).get("warnings", [])),
        trace_names=trace_names,
    )


def traces_out(w: TraceWindow) -> TracesOut:
    return TracesOut(
        run_id=w.run_id,
        dt=w.dt,
        start_time=w.start_time,
        steps=w.steps,
        window=w.window,
        downsampled=w.downsampled,
        series={n: TraceSeries(t=t, values=v) for n, (t, v) in w.series.items()},
    )


def sweep_out(status: SweepStatus) -> SweepOut:
    sweep = status.sweep
    return SweepOut(
        id=sweep.id,
        name=sweep.name,
        family=sweep.family,
        title=sweep.title,
        created_at=sweep.created_at,
        status=status.state,  # a RunStatus value (schemas.Status)
        progress=status.progress,
        counts=status.counts,
        members=[job_out(r) for r in status.members],
    )


def plan_out(run: Run, status: PlanStatus) -> PlanOut:
    """``status``: :func:`backend.services.plans.plan_statuses` (a list asks once)."""
    res: dict[str, Any] = dict(run.result or {})
    res["warnings"] = status.warnings
    return PlanOut(
        id=run.id,
        created_at=run.created_at,
        forecast_id=run.forecast_id or 0,
        time=datetime.fromisoformat(res.pop("time")),
        stale=status.stale,
        **res,
    )


def forecast_created(stored: Stored, derived: Forecast | None) -> ForecastCreated:
    """``derived``: the inflow forecast computed from it, if any."""
    return ForecastCreated(
        **ForecastOut.model_validate(stored.forecast).model_dump(),
        duplicate=not stored.created,
        job_id=stored.job.id if stored.job is not None else None,
        inflow_forecast_id=derived.id if derived is not None else None,
    )


def forecast_data(fc: Forecast) -> ForecastData:
    mean, std = repo.forecast_arrays(fc)
    ref = fc.reference_time or datetime(1970, 1, 1)
    times = [ref + timedelta(seconds=k * fc.dt) for k in range(fc.steps)]
    series = {
        n: SeriesBand(mean=mean[:, i].tolist(), std=std[:, i].tolist())
        for i, n in enumerate(fc.inflows)
    }
    members = None
    arr = repo.forecast_members(fc)
    if arr is not None:
        members = [
            {n: arr[m, :, i].tolist() for i, n in enumerate(fc.inflows)}
            for m in range(arr.shape[0])
        ]
    unit = "m3/s" if fc.kind == ForecastKind.INFLOW else "mm/h"
    return ForecastData(
        id=fc.id, kind=fc.kind, reference_time=fc.reference_time, dt=fc.dt, times=times,
        unit=unit, series=series, members=members,
    )


def network_out(network: Network) -> dict[str, Any]:
    return {
        "name": network.name,
        "dt": network.dt,
        "tanks": [
            {
                "name": t.name,
                "area": t.area,
                "max_depth": t.max_depth,
                "max_volume": t.max_volume,
                "controlled": t.controlled,
                "orifice": t.orifice.name,
                "receiving": t.receiving,
                "downstream": t.downstream,
            }
            for t in network.tanks
        ],
        "inflows": [w.name for w in network.inflows],
        "gauges": list(network.gauges),
        "structures": [
            {"node": node, "label": label, "receiving": recv}
            for node, label, recv in network.structures()
        ],
    }


def events_out(network: Network) -> list[dict[str, Any]]:
    return [
        {
            "name": e.name,
            "start": e.start.isoformat(),
            "end": e.end.isoformat(),
            "duration_s": e.duration_s,
            "steps": int(-(-e.duration_s // network.dt)),
        }
        for e in sorted(network.events.values(), key=lambda e: e.start)
    ]
