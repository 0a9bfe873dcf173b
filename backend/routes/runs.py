"""Closed-loop runs, sweeps and the jobs behind them."""

from __future__ import annotations

import math
from datetime import datetime
from typing import Annotated, Any, Literal

import numpy as np
from fastapi import APIRouter, HTTPException, Query, Response, status
from fastapi.responses import PlainTextResponse
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from backend.deps import (
    MAX_ID,
    IdPath,
    NetworkDep,
    OffsetQuery,
    Reader,
    RunnerDep,
    SessionDep,
    Writer,
    field_error,
)
from backend.downsample import minmax_indices
from backend.schemas import (
    ErrorOut,
    JobOut,
    Page,
    RunOut,
    RunRequest,
    SweepOut,
    SweepRequest,
    TraceSeries,
    TracesOut,
)
from backend.worker import JobError, forecast_for_event
from solver.kpi import KPIs
from solver.network import Network
from solver.report import Scenario, build_report, to_csv, to_markdown
from solver.simulation import RunParams
from solver.sweep import describe, distinct, families, grid_family
from storage import repository as repo
from storage.models import Forecast, Run, Sweep, Trace

router = APIRouter(tags=["runs"])

JOB_KINDS = ("run", "runoff")


def result_url(run: Run) -> str:
    if run.kind == "run":
        return f"/api/v1/runs/{run.id}"
    if run.kind == "plan":
        return f"/api/v1/plans/{run.id}"
    fc = (run.result or {}).get("forecast_id")
    return f"/api/v1/forecasts/{fc}" if fc else f"/api/v1/forecasts/{run.forecast_id}"


def job_out(run: Run) -> JobOut:
    return JobOut(
        id=run.id,
        kind=run.kind,
        status=run.status,  # type: ignore[arg-type]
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


def trace_names(session: Session, run_ids: list[int]) -> dict[int, list[str]]:
    """The trace names of several runs in one query (a list page must not ask once per run)."""
    out: dict[int, list[str]] = {i: [] for i in run_ids}
    rows = session.execute(
        select(Trace.run_id, Trace.name).where(Trace.run_id.in_(run_ids)).order_by(Trace.name)
    )
    for run_id, name in rows:
        out[run_id].append(name)
    return out


def run_out(session: Session, run: Run, names: list[str] | None = None) -> RunOut:
    if names is None:
        names = trace_names(session, [run.id])[run.id]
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
        trace_names=names,
    )


def validated_params(network: Network, req: RunRequest, session: Session) -> RunParams:
    params = RunParams(**req.model_dump(exclude={"forecast_id"}), network=network.name)
    try:
        params.validate(network)
    except ValueError as exc:
        msg = str(exc)
        raise field_error(msg.split(":")[0].split(" ")[0], msg) from exc
    if req.forecast_id is not None:
        fc = session.get(Forecast, req.forecast_id)
        if fc is None:
            raise field_error("forecast_id", f"forecast {req.forecast_id} does not exist")
        if fc.kind != "inflow":
            raise field_error("forecast_id", f"forecast {fc.id} is a {fc.kind} forecast")
        if req.controller not in ("mpc", "ccmpc"):
            raise field_error("forecast_id", f"{req.controller} does not use a forecast")
        try:
            forecast_for_event(network, fc, req.event)
        except JobError as exc:
            raise field_error("forecast_id", str(exc)) from exc
    return params


@router.post("/runs", status_code=202, response_model=JobOut, tags=["runs"])
def create_run(
    req: RunRequest,
    response: Response,
    session: SessionDep,
    network: NetworkDep,
    runner: RunnerDep,
    _: Writer,
) -> JobOut:
    """Queue a closed-loop simulation; poll the job at the `Location` header."""
    params = validated_params(network, req, session)
    run = repo.create_run(
        session,
        kind="run",
        controller=params.controller,
        params=params.to_dict(),
        event=params.event,
        forecast_id=req.forecast_id,
    )
    session.commit()
    runner.notify()
    response.headers["Location"] = f"/api/v1/jobs/{run.id}"
    return job_out(run)


def _page(
    session: Session, stmt: Any, limit: int, offset: int, conv: Any
) -> dict[str, Any]:
    total = session.scalar(select(func.count()).select_from(stmt.subquery())) or 0
    rows = session.scalars(stmt.order_by(Run.id.desc()).limit(limit).offset(offset))
    return {"items": [conv(r) for r in rows], "total": total, "limit": limit, "offset": offset}


def _filters(
    stmt: Any,
    status_: str | None,
    created_after: datetime | None,
    created_before: datetime | None,
) -> Any:
    if status_ is not None:
        stmt = stmt.where(Run.status == status_)
    if created_after is not None:
        stmt = stmt.where(Run.created_at >= created_after)  # UTCDateTime converts
    if created_before is not None:
        stmt = stmt.where(Run.created_at < created_before)
    return stmt


StatusQ = Annotated[
    Literal["queued", "running", "done", "failed", "cancelled"] | None, Query(alias="status")
]
Limit = Annotated[int, Query(ge=1, le=500)]
Offset = OffsetQuery


@router.get("/runs", response_model=Page[RunOut])
def list_runs(
    session: SessionDep,
    _: Reader,
    status_: StatusQ = None,
    controller: str | None = None,
    event: str | None = None,
    sweep_id: Annotated[int | None, Query(ge=1, le=MAX_ID)] = None,
    created_after: datetime | None = None,
    created_before: datetime | None = None,
    limit: Limit = 50,
    offset: Offset = 0,
) -> Any:
    stmt = _filters(select(Run).where(Run.kind == "run"), status_, created_after, created_before)
    if controller is not None:
        stmt = stmt.where(Run.controller == controller)
    if event is not None:
        stmt = stmt.where(Run.event == event)
    if sweep_id is not None:
        stmt = stmt.where(Run.sweep_id == sweep_id)
    total = session.scalar(select(func.count()).select_from(stmt.subquery())) or 0
    rows = list(session.scalars(stmt.order_by(Run.id.desc()).limit(limit).offset(offset)))
    names = trace_names(session, [r.id for r in rows])
    items = [run_out(session, r, names[r.id]) for r in rows]
    return {"items": items, "total": total, "limit": limit, "offset": offset}


def get_run(session: Session, run_id: int, kinds: tuple[str, ...] = ("run",)) -> Run:
    run = session.get(Run, run_id)
    if run is None or run.kind not in kinds:
        what = "run" if kinds == ("run",) else "job"
        raise HTTPException(404, detail=f"{what} {run_id} does not exist")
    return run


@router.get("/runs/{run_id}", response_model=RunOut)
def read_run(run_id: IdPath, session: SessionDep, _: Reader) -> RunOut:
    return run_out(session, get_run(session, run_id))


@router.get("/runs/{run_id}/traces", response_model=TracesOut)
def read_traces(
    run_id: IdPath,
    session: SessionDep,
    network: NetworkDep,
    _: Reader,
    names: Annotated[
        str | None, Query(description="comma-separated trace names; default: all")
    ] = None,
    start: Annotated[float | None, Query(ge=0, description="seconds after the start")] = None,
    end: Annotated[float | None, Query(ge=0, description="seconds after the start")] = None,
    max_points: Annotated[
        int, Query(ge=4, le=100_000, description="per series; min-max downsampling above")
    ] = 2000,
) -> TracesOut:
    """Traces of a finished run in a time window, downsampled keeping peaks."""
    run = get_run(session, run_id)
    wanted = [n.strip() for n in names.split(",") if n.strip()] if names else None
    available = list(
        session.scalars(select(Trace.name).where(Trace.run_id == run.id).order_by(Trace.name))
    )
    if wanted is not None:
        missing = sorted(set(wanted) - set(available))
        if missing:
            raise field_error("names", f"unknown trace(s) {missing} for run {run.id}")
    if start is not None and end is not None and end <= start:
        raise field_error("end", "end must be after start")
    dt = float(network.dt)
    steps = int((run.timings or {}).get("steps", 0))
    lo = start if start is not None else 0.0
    series: dict[str, TraceSeries] = {}
    down = False
    # one series at a time: a year-long run's traces are never all in memory together
    for name in wanted if wanted is not None else available:
        values = np.asarray(repo.load_traces(session, run.id, [name])[name], dtype=float)
        steps = max(steps, len(values))
        hi = end if end is not None else steps * dt
        k0 = max(0, int(math.ceil(lo / dt - 1e-9)))
        k1 = min(len(values), int(math.floor(hi / dt + 1e-9)) + 1)
        v = values[k0:k1]
        idx = minmax_indices(v, max_points) if len(v) else np.arange(0)
        down = down or len(idx) < len(v)
        series[name] = TraceSeries(
            t=((k0 + idx) * dt).tolist(),
            values=[None if not math.isfinite(x) else x for x in v[idx].tolist()],
        )
        del values, v
    hi = end if end is not None else steps * dt
    start_time = network.event(run.event).start if run.event in network.events else None
    return TracesOut(
        run_id=run.id,
        dt=dt,
        start_time=start_time,
        steps=steps,
        window=(lo, hi),
        downsampled=down,
        series=series,
    )


# --- jobs ----------------------------------------------------------------------------------------


@router.get("/jobs", response_model=Page[JobOut], tags=["jobs"])
def list_jobs(
    session: SessionDep,
    _: Reader,
    status_: StatusQ = None,
    kind: Literal["run", "runoff"] | None = None,
    created_after: datetime | None = None,
    created_before: datetime | None = None,
    limit: Limit = 50,
    offset: Offset = 0,
) -> Any:
    stmt = select(Run).where(Run.kind.in_([kind] if kind else list(JOB_KINDS)))
    stmt = _filters(stmt, status_, created_after, created_before)
    return _page(session, stmt, limit, offset, job_out)


@router.get("/jobs/{job_id}", response_model=JobOut, tags=["jobs"])
def read_job(job_id: IdPath, session: SessionDep, _: Reader) -> JobOut:
    return job_out(get_run(session, job_id, JOB_KINDS))


def cancel(session: Session, run: Run) -> bool:
    """Cancel a queued job now, or ask the runner to stop a running one; False if finished."""
    if run.status == "queued":
        repo.set_status(session, run, "cancelled", error="cancelled before it ran")
        return True
    if run.status == "running":
        run.cancel_requested = True
        return True
    return False


@router.post(
    "/jobs/{job_id}/cancel",
    response_model=JobOut,
    tags=["jobs"],
    responses={409: {"description": "the job has already finished"}},
)
def cancel_job(job_id: IdPath, session: SessionDep, runner: RunnerDep, _: Writer) -> JobOut:
    run = get_run(session, job_id, JOB_KINDS)
    if not cancel(session, run):
        raise HTTPException(status.HTTP_409_CONFLICT, detail=f"job {job_id} is {run.status}")
    session.commit()
    runner.notify()
    return job_out(run)


# --- sweeps --------------------------------------------------------------------------------------


def _sweep_families(network: Network, req: SweepRequest) -> list[dict[str, Any]]:
    base_req = req.base or RunRequest(event=req.event)
    base = RunParams(
        **base_req.model_dump(exclude={"forecast_id"})
        | {"event": req.event, "horizon": req.horizon, "outflow_limit": req.outflow_limit},
        network=network.name,
    )
    if req.family == "grid":
        if not req.axes:
            raise field_error("axes", "a grid sweep needs at least one axis")
        try:
            fams = [grid_family(base, req.name or "grid", **req.axes)]
        except (ValueError, TypeError) as exc:
            raise field_error("axes", str(exc)) from exc
    else:
        if req.axes:
            raise field_error("axes", "axes are only for family 'grid'")
        fams = families(req.family, base)
    out = []
    for fam in fams:
        for m in fam.members:
            try:
                m.params.validate(network)
            except ValueError as exc:
                raise field_error(f"axes ({m.label})", str(exc)) from exc
        out.append(
            {
                "name": fam.name,
                "title": fam.title,
                "members": [{"label": m.label, "params": m.params.to_dict()} for m in fam.members],
            }
        )
    return out


def sweep_out(session: Session, sweep: Sweep) -> SweepOut:
    members = list(session.scalars(select(Run).where(Run.sweep_id == sweep.id).order_by(Run.id)))
    counts = {s: 0 for s in ("queued", "running", "done", "failed", "cancelled")}
    for r in members:
        counts[r.status] += 1
    if counts["running"] or (counts["queued"] and counts["queued"] < len(members)):
        state = "running"
    elif counts["queued"]:
        state = "queued"
    elif counts["failed"]:
        state = "failed"
    elif counts["cancelled"]:
        state = "cancelled"
    else:
        state = "done"
    progress = float(np.mean([r.progress for r in members])) if members else 0.0
    return SweepOut(
        id=sweep.id,
        name=sweep.name,
        family=sweep.family,
        title=sweep.title,
        created_at=sweep.created_at,
        status=state,  # type: ignore[arg-type]
        progress=progress,
        counts=counts,
        members=[job_out(r) for r in members],
    )


@router.post("/sweeps", status_code=202, response_model=SweepOut, tags=["sweeps"])
def create_sweep(
    req: SweepRequest,
    response: Response,
    session: SessionDep,
    network: NetworkDep,
    runner: RunnerDep,
    _: Writer,
) -> SweepOut:
    """A paper family (or all four, ``paper``) or a grid; one job per distinct member."""
    if req.event not in network.events:
        raise field_error("event", f"unknown event {req.event!r}; known: {sorted(network.events)}")
    fams = _sweep_families(network, req)
    name = req.name or f"{req.family} on {req.event}"
    sweep = Sweep(
        name=name,
        family=req.family,
        title=fams[0]["title"] if len(fams) == 1 else "The paper's four experiment families",
        params={"event": req.event, "families": fams},
    )
    session.add(sweep)
    session.flush()
    all_params = [RunParams.from_dict(m["params"]) for f in fams for m in f["members"]]
    labels: dict[str, str] = {}
    for f in fams:
        for m in f["members"]:
            labels.setdefault(_key(m["params"]), m["label"])
    for p in distinct(all_params):
        repo.create_run(
            session,
            kind="run",
            controller=p.controller,
            params=p.to_dict(),
            event=p.event,
            sweep_id=sweep.id,
        ).label = labels.get(_key(p.to_dict()), describe(p))
    session.commit()
    runner.notify()
    response.headers["Location"] = f"/api/v1/sweeps/{sweep.id}"
    return sweep_out(session, sweep)


def _key(params: dict[str, Any]) -> str:
    return repr(sorted(RunParams.from_dict(params).to_dict().items()))


@router.get("/sweeps", response_model=Page[SweepOut], tags=["sweeps"])
def list_sweeps(session: SessionDep, _: Reader, limit: Limit = 20, offset: Offset = 0) -> Any:
    stmt = select(Sweep)
    total = session.scalar(select(func.count()).select_from(Sweep)) or 0
    rows = session.scalars(stmt.order_by(Sweep.id.desc()).limit(limit).offset(offset))
    items = [sweep_out(session, s) for s in rows]
    return {"items": items, "total": total, "limit": limit, "offset": offset}


def get_sweep(session: Session, sweep_id: int) -> Sweep:
    sweep = session.get(Sweep, sweep_id)
    if sweep is None:
        raise HTTPException(404, detail=f"sweep {sweep_id} does not exist")
    return sweep


@router.get("/sweeps/{sweep_id}", response_model=SweepOut, tags=["sweeps"])
def read_sweep(sweep_id: IdPath, session: SessionDep, _: Reader) -> SweepOut:
    return sweep_out(session, get_sweep(session, sweep_id))


@router.post("/sweeps/{sweep_id}/cancel", response_model=SweepOut, tags=["sweeps"])
def cancel_sweep(sweep_id: IdPath, session: SessionDep, runner: RunnerDep, _: Writer) -> SweepOut:
    sweep = get_sweep(session, sweep_id)
    for r in session.scalars(select(Run).where(Run.sweep_id == sweep.id)):
        cancel(session, r)
    session.commit()
    runner.notify()
    return sweep_out(session, sweep)


def scenario(run: Run | None, label: str) -> Scenario:
    if run is None:
        return Scenario(label, "?", None, error="member missing")
    kpis = KPIs.from_dict(run.kpis) if run.status == "done" and run.kpis else None
    error = None if kpis is not None else (run.error or run.status)
    return Scenario(label, run.controller, kpis, params=dict(run.params), error=error)


@router.get(
    "/sweeps/{sweep_id}/table",
    tags=["sweeps"],
    responses={200: {"content": {"application/json": {}, "text/markdown": {}, "text/csv": {}}}},
)
def sweep_table(
    sweep_id: IdPath,
    session: SessionDep,
    _: Reader,
    format: Literal["json", "md", "csv"] = "json",
) -> Any:
    """The paper-style CSO and WWTP tables across the sweep's members, one per family; members
    not done yet are empty columns."""
    sweep = get_sweep(session, sweep_id)
    runs = {
        _key(r.params): r for r in session.scalars(select(Run).where(Run.sweep_id == sweep.id))
    }
    reports = []
    run_ids: dict[str, dict[str, int | None]] = {}
    for fam in sweep.params.get("families", []):
        cols = [scenario(runs.get(_key(m["params"])), m["label"]) for m in fam["members"]]
        reports.append((fam["name"], build_report(cols, title=fam["title"])))
        run_ids[fam["name"]] = {
            m["label"]: (r.id if (r := runs.get(_key(m["params"]))) is not None else None)
            for m in fam["members"]
        }
    if format == "md":
        text = "\n\n".join(to_markdown(r) for _, r in reports)
        return PlainTextResponse(text, media_type="text/markdown")
    if format == "csv":
        text = "\n".join(f"# {name}\n{to_csv(r)}" for name, r in reports)
        return PlainTextResponse(text, media_type="text/csv")
    return {
        "sweep_id": sweep.id,
        "families": {name: r.to_dict() for name, r in reports},
        "run_ids": run_ids,  # family -> column label -> the run behind it
    }


@router.get(
    "/compare",
    tags=["runs"],
    responses={404: {"model": ErrorOut, "description": "a run does not exist"}},
)
def compare_runs(
    session: SessionDep,
    _: Reader,
    runs: Annotated[str, Query(description="comma-separated run ids; the first is the reference")],
    format: Literal["json", "md", "csv"] = "json",
) -> Any:
    """The paper-style tables across any finished runs."""
    try:
        ids = [int(x) for x in runs.split(",") if x.strip()]
    except ValueError as exc:
        raise field_error("runs", "run ids must be integers, comma-separated") from exc
    if not ids:
        raise field_error("runs", "give at least one run id")
    if not all(1 <= i <= MAX_ID for i in ids):
        raise field_error("runs", f"run ids are integers from 1 to {MAX_ID}")
    cols = []
    seen: set[str] = set()
    for rid in ids:
        run = get_run(session, rid)
        label = run.label or f"#{run.id} {run.controller}"
        if label in seen:
            label = f"{label} (#{run.id})"
        seen.add(label)
        cols.append(scenario(run, label))
    report = build_report(cols, title="Comparison")
    if format == "md":
        return PlainTextResponse(to_markdown(report), media_type="text/markdown")
    if format == "csv":
        return PlainTextResponse(to_csv(report), media_type="text/csv")
    return report.to_dict() | {"run_ids": ids}
