"""Closed-loop runs: queue one, list them, read one (:mod:`backend.services.runs`)."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated

from fastapi import APIRouter, Query, Response

from backend.api.deps import (
    MAX_ID,
    IdPath,
    Limit,
    NetworkQuery,
    NetworksDep,
    Offset,
    Reader,
    RunnerDep,
    SessionDep,
    StatusQuery,
    Writer,
)
from backend.api.schemas import JobOut, Page, RunOut, RunRequest
from backend.api.serializers import job_out, run_out
from backend.services import runs as service
from solver.evaluation import TraceNames
from solver.plant import RunParams
from storage import repository as repo
from storage.models import JobKind

router = APIRouter(tags=["runs"])


@router.post("/runs", status_code=202, response_model=JobOut, tags=["runs"])
def create_run(
    req: RunRequest,
    response: Response,
    session: SessionDep,
    networks: NetworksDep,
    runner: RunnerDep,
    _: Writer,
) -> JobOut:
    """Queue a closed-loop simulation on `network` (default: the default network); poll the
    job at the `Location` header."""
    network = networks.get(req.network)
    params = RunParams(
        **req.model_dump(exclude={"forecast_id", "network"}), network=networks.source(network)
    )
    run = service.create_run(session, network, params, req.forecast_id)
    session.commit()
    runner.notify()
    response.headers["Location"] = f"/api/v1/jobs/{run.id}"
    return job_out(run)


@router.get("/runs", response_model=Page[RunOut])
def list_runs(
    session: SessionDep,
    _: Reader,
    status_: StatusQuery = None,
    controller: str | None = None,
    event: str | None = None,
    sweep_id: Annotated[int | None, Query(ge=1, le=MAX_ID)] = None,
    created_after: datetime | None = None,
    created_before: datetime | None = None,
    network: NetworkQuery = None,
    limit: Limit = 50,
    offset: Offset = 0,
) -> Page[RunOut]:
    stmt = repo.runs_query(
        kinds=[JobKind.RUN],
        status=status_,
        controller=controller,
        event=event,
        sweep_id=sweep_id,
        created_after=created_after,
        created_before=created_before,
        network=network,
    )
    rows, total = repo.page(session, stmt, limit, offset)
    names = repo.trace_names(session, [r.id for r in rows])
    items = [run_out(r, names[r.id]) for r in rows]
    return Page[RunOut](items=items, total=total, limit=limit, offset=offset)


@router.get("/runs/{run_id}", response_model=RunOut)
def read_run(run_id: IdPath, session: SessionDep, networks: NetworksDep, _: Reader) -> RunOut:
    """A run with its KPIs (and their units) and the trace families it has (`traces`)."""
    run = service.get_run(session, run_id)
    names = repo.trace_names(session, [run.id])[run.id]
    # a run of a network no longer served is still read, without its trace catalogue
    catalogue = TraceNames(networks.of_row(run.network)) if run.network in networks else None
    return run_out(run, names, catalogue)
