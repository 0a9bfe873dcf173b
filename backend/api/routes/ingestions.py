"""Ingestion outcomes, and one pass over a configured source on demand."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query

from backend.api.deps import IngestorDep, OffsetQuery, Reader, SessionDep, Writer
from backend.api.schemas import IngestionOut, Page
from backend.api.serializers import ingestion_out
from backend.services.errors import NotFound
from backend.vocabulary import IngestionStatusName
from storage import repository as repo

router = APIRouter()


@router.get("/ingestions", response_model=Page[IngestionOut], tags=["ingestion"])
def list_ingestions(
    session: SessionDep,
    _: Reader,
    source: str | None = None,
    status: IngestionStatusName | None = None,
    limit: Annotated[int, Query(ge=1, le=500)] = 50,
    offset: OffsetQuery = 0,
) -> Page[IngestionOut]:
    rows, total = repo.page(
        session, repo.ingestions_query(source=source, status=status), limit, offset
    )
    items = [ingestion_out(r) for r in rows]
    return Page[IngestionOut](items=items, total=total, limit=limit, offset=offset)


@router.post("/ingestions/{source}/run", response_model=list[IngestionOut], tags=["ingestion"])
def run_ingestion(source: str, ingestor: IngestorDep, _: Writer) -> list[IngestionOut]:
    """One pass over a configured source now (as the schedule would)."""
    if source not in ingestor.sources:
        known = sorted(ingestor.sources)
        raise NotFound(f"no ingest source {source!r}; configured: {known}")
    return [ingestion_out(r) for r in ingestor.run_source(source)]
