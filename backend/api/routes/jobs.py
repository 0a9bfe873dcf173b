"""The jobs behind runs and run-off computations: list, read, cancel."""

from __future__ import annotations

from datetime import datetime

from fastapi import APIRouter

from backend.api.deps import (
    IdPath,
    Limit,
    Offset,
    Reader,
    RunnerDep,
    SessionDep,
    StatusQuery,
    Writer,
)
from backend.api.schemas import JobOut, Page
from backend.api.serializers import job_out
from backend.services import runs as service
from backend.vocabulary import RunnerKindName
from storage import repository as repo
from storage.models import RUNNER_KINDS

router = APIRouter(tags=["runs"])


@router.get("/jobs", response_model=Page[JobOut], tags=["jobs"])
def list_jobs(
    session: SessionDep,
    _: Reader,
    status_: StatusQuery = None,
    kind: RunnerKindName | None = None,
    created_after: datetime | None = None,
    created_before: datetime | None = None,
    limit: Limit = 50,
    offset: Offset = 0,
) -> Page[JobOut]:
    stmt = repo.runs_query(
        kinds=[kind] if kind else RUNNER_KINDS,
        status=status_,
        created_after=created_after,
        created_before=created_before,
    )
    rows, total = repo.page(session, stmt, limit, offset)
    return Page[JobOut](items=[job_out(r) for r in rows], total=total, limit=limit, offset=offset)


@router.get("/jobs/{job_id}", response_model=JobOut, tags=["jobs"])
def read_job(job_id: IdPath, session: SessionDep, _: Reader) -> JobOut:
    return job_out(service.get_job(session, job_id))


@router.post(
    "/jobs/{job_id}/cancel",
    response_model=JobOut,
    tags=["jobs"],
    responses={409: {"description": "the job has already finished"}},
)
def cancel_job(job_id: IdPath, session: SessionDep, runner: RunnerDep, _: Writer) -> JobOut:
    run = service.cancel_job(session, service.get_job(session, job_id))
    session.commit()
    runner.notify()
    return job_out(run)
