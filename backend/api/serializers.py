"""Rows and service results as API responses (no queries here: the route passes what a
response needs besides the row)."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta
from typing import Any, Literal

import numpy as np

from backend.api.schemas import (
    ForecastCreated,
    ForecastData,
    ForecastOut,
    IngestionOut,
    JobOut,
    KpiUnits,
    PlanOut,
    RunOut,
    SeriesBand,
    SweepOut,
    TraceSeries,
    TracesOut,
)
from backend.services import ingestions
from backend.services.forecasts import Stored
from backend.services.plans import PlanStatus
from backend.services.sweeps import SweepStatus
from backend.services.traces import TraceWindow
from solver.evaluation import TraceNames
from solver.network import Network
from solver.swmm import OBSERVATION_UNITS, SI_UNIT, UNITS, display_unit
from storage import repository as repo
from storage.models import Forecast, ForecastKind, Ingestion, JobKind, Run


def result_url(run: Run) -> str:
    if run.kind == JobKind.RUN:
        return f"/api/v1/runs/{run.id}"
    if run.kind == JobKind.PLAN:
        return f"/api/v1/plans/{run.id}"
    fc = (run.result or {}).get("forecast_id")
    return f"/api/v1/forecasts/{fc}" if fc else f"/api/v1/forecasts/{run.forecast_id}"


def ingestion_out(row: Ingestion) -> IngestionOut:
    """An ingestion outcome: its location redacted, its detail and problems bounded
    (``services.ingestions.shown``: also rows stored before those bounds)."""
    return IngestionOut(**ingestions.shown(row))


def job_out(run: Run) -> JobOut:
    return JobOut(
        id=run.id,
        network=run.network,
        kind=run.kind,
        status=run.status,  # a RunStatus value (vocabulary.Status)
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


#: The unit of each KPI of solver/evaluation/kpi.py (``KPIs.to_dict``): every volume is m3 (the
#: weighted cost and the overflow priority too: their weights are dimensionless). Entries of a
#: mapping take the mapping's unit, except continuity errors (``*_pct``), which are %. A KPI not
#: listed here gets no unit (rather than a guessed one).
KPI_UNITS: dict[str, str] = {
    "cso": "m3",
    "river": "m3",
    "creek": "m3",
    "by_receiving": "m3",  # CSO per receiving water
    "total": "m3",
    "wwtp": "m3",
    "other_flooding": "m3",
    "weighted_cost": "m3",
    "overflow_priority": "m3",
    "continuity": "m3",
    "spill_events": "events (12/24 rule)",  # per structure
    "spill_hours": "h",
    "cso_to_outfalls": "m3",  # the part of total spilled into outfall structures
    "accounting": "m3",  # the volume balance; residual_pct, continuity_error_pct in %
}
PERCENT_SUFFIX = "_pct"


def _unit(key: str, default: str | None) -> str | None:
    return "%" if key.endswith(PERCENT_SUFFIX) else default


def kpi_units(kpis: dict[str, Any] | None) -> KpiUnits | None:
    """The unit of each KPI in ``kpis``, keyed as it is: a string for a number or for a mapping
    whose entries share it, a mapping of units where they differ (``continuity``)."""
    if kpis is None:
        return None
    out: KpiUnits = {}
    for key, value in kpis.items():
        unit = _unit(key, KPI_UNITS.get(key))
        if isinstance(value, dict):
            units = {k: _unit(k, unit) for k in value}
            if any(u != unit for u in units.values()):
                out[key] = {k: u for k, u in units.items() if u is not None}
                continue
        if unit is not None:
            out[key] = unit
    return out


def run_out(run: Run, trace_names: list[str], catalogue: TraceNames | None = None) -> RunOut:
    """``trace_names``: from :func:`storage.repository.trace_names` (one query per page);
    ``catalogue``: the served network's trace names (the run detail lists the run's families
    from it)."""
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
        kpi_units=kpi_units(run.kpis),
        traces=None if catalogue is None else catalogue.catalogue(trace_names),
    )


def iso_times(start: datetime, ts: list[list[float]]) -> list[list[str]]:
    """``start + t`` as ISO 8601 UTC text (``2005-10-19T00:05:00Z``; to the millisecond where
    a ``t`` has a fraction), for each list of ``ts``. A window's series share their time
    points, so each distinct ``t`` is written once, in one numpy call."""
    if start.tzinfo is not None:
        start = start.astimezone(UTC).replace(tzinfo=None)
    distinct = np.array(sorted(set().union(*ts)), dtype=float)
    ms = np.round(distinct * 1000.0).astype("timedelta64[ms]")
    unit: Literal["s", "ms"] = "s" if np.all(distinct == np.round(distinct)) else "ms"
    text = np.datetime_as_string(np.datetime64(start, "ms") + ms, unit=unit, timezone="UTC")
    lookup = dict(zip(distinct.tolist(), text.tolist(), strict=True))
    return [list(map(lookup.__getitem__, t)) for t in ts]  # one str object per distinct t


def traces_out(w: TraceWindow) -> TracesOut:
    """Each series with its unit and the ISO time of every point (``start_time + t``): a
    downsampled series is not on a regular grid, so a start and a step alone would not place
    its points without ``t``; with the time per point a client plots them as they are."""
    start = w.start_time
    names = list(w.series)
    iso = (
        dict(zip(names, iso_times(start, [w.series[n][0] for n in names]), strict=True))
        if start is not None
        else {}
    )
    return TracesOut(
        run_id=w.run_id,
        dt=w.dt,
        start_time=start,
        steps=w.steps,
        window=w.window,
        downsampled=w.downsampled,
        series={
            n: TraceSeries(t=t, values=v, unit=w.units.get(n), times=iso.get(n))
            for n, (t, v) in w.series.items()
        },
    )


def sweep_out(status: SweepStatus) -> SweepOut:
    sweep = status.sweep
    return SweepOut(
        id=sweep.id,
        network=sweep.network,
        name=sweep.name,
        family=sweep.family,
        title=sweep.title,
        created_at=sweep.created_at,
        status=status.state,  # a RunStatus value (vocabulary.Status)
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
        network=run.network,
        created_at=run.created_at,
        forecast_id=run.forecast_id or 0,
        time=datetime.fromisoformat(res.pop("time")),
        stale=status.stale,
        stale_reasons=status.stale_reasons,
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
        id=fc.id,
        kind=fc.kind,
        reference_time=fc.reference_time,
        dt=fc.dt,
        times=times,
        unit=unit,
        series=series,
        members=members,
    )


def network_out(network: Network, default: bool = True) -> dict[str, Any]:
    """A network's description: tanks with maxima, outlets, inflow points, gauges, overflow
    structures, receiving waters, events, the trace catalogue, its ``topology`` and its
    ``safe_rule``."""
    return {
        "name": network.name,
        "default": default,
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
        "outlets": [
            {"name": t.orifice.name, "tank": t.name, "controlled": t.controlled}
            for t in network.tanks
        ],
        "receiving_waters": [
            {"name": name, "weight": weight} for name, weight in network.receiving_waters.items()
        ],
        "wwtp_outfall": network.wwtp_outfall,
        "default_event": network.default_event,
        "events": events_out(network),
        "topology": topology_out(network),
        "traces": TraceNames(network).catalogue(),
        # what a fallback applies: its rule by name, settings and flows per limit (full tanks)
        "safe_rule": network.safe_rule.to_dict(),
        **display_out(network),
    }


#: the dimensions a display converts, and the SI unit every value of the API is in
DISPLAYED = ("length", "area", "volume", "flow", "rain")


def display_out(network: Network) -> dict[str, Any]:
    """The units of the network's values (``units``: SI, what is stored and sent) and the units
    its description displays them in (``display_units``: ``si`` or ``us``; ``display``: per
    dimension the unit shown and ``per_unit``, the SI value of one of it: shown = value /
    per_unit); ``observation_units``: per quantity the units POST /observations accepts, the
    SI one first: what a gateway may send)."""
    system = network.display_units
    return {
        "units": {d: SI_UNIT[d] for d in DISPLAYED},
        "observation_units": {q: list(names) for q, (_, names) in OBSERVATION_UNITS.items()},
        "display_units": system,
        "display": {
            d: {"unit": display_unit(d, system), "per_unit": UNITS[display_unit(d, system)][1]}
            for d in DISPLAYED
        },
    }


def topology_out(network: Network) -> dict[str, Any]:
    """What a schematic draws: the nodes (tanks, the treatment plant's outfall, receiving
    waters) and the edges: each inflow point to its tank, each tank's outlet to the tank (or the
    plant) it drains to, each overflow structure to its receiving water."""
    nodes = [{"id": t.name, "kind": "tank"} for t in network.tanks]
    nodes.append({"id": network.wwtp_outfall, "kind": "outfall"})
    nodes += [{"id": r, "kind": "receiving_water"} for r in network.receiving_waters]
    tanks = {t.name for t in network.tanks}
    nodes += [{"id": c.name, "kind": "structure"} for c in network.csos if c.name not in tanks]
    edges: list[dict[str, Any]] = [
        {"from": w.name, "to": w.tank, "kind": "inflow", "delay": w.delay} for w in network.inflows
    ]
    for t in network.tanks:
        to_plant = t.downstream not in tanks
        edges.append(
            {
                "from": t.name,
                "to": network.wwtp_outfall if to_plant else t.downstream,
                "kind": "outlet",
                "via": t.orifice.name,
                "delay": 0 if to_plant else t.delay,
            }
        )
    edges += [
        {"from": node, "to": recv, "kind": "overflow"} for node, _, recv in network.structures()
    ]
    return {"nodes": nodes, "edges": edges}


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
