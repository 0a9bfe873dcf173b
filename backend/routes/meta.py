"""Health, the network description, the shipped events and ingestion outcomes."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from fastapi import APIRouter, HTTPException, Query, Request, Response
from sqlalchemy import func, select, text

from backend.deps import NetworkDep, OffsetQuery, Reader, SessionDep, Writer
from backend.schemas import HealthOut, IngestionOut, Page, WhoAmI
from storage.models import Ingestion

router = APIRouter()
VERSION = "0.1.0"


def _health(request: Request) -> HealthOut:
    db_ok = True
    try:
        with request.app.state.sessions() as s:
            s.execute(text("SELECT 1"))
    except Exception:
        db_ok = False
    runner = request.app.state.runner
    workers = {
        "configured": runner.workers,
        "alive": runner.alive,
        "running": runner.running,
        "last_error": runner.last_error,
    }
    ok = db_ok and runner.alive
    return HealthOut(
        status="ok" if ok else "degraded", database=db_ok, workers=workers, version=VERSION
    )


@router.get("/health", response_model=HealthOut, tags=["health"])
def health(request: Request) -> HealthOut:
    """Liveness and readiness together (no token needed)."""
    return _health(request)


@router.get("/health/live", tags=["health"])
def live() -> dict[str, str]:
    return {"status": "alive"}


@router.get(
    "/health/ready",
    response_model=HealthOut,
    tags=["health"],
    responses={503: {"model": HealthOut, "description": "database or workers not ready"}},
)
def ready(request: Request, response: Response) -> HealthOut:
    out = _health(request)
    if out.status != "ok":
        response.status_code = 503
        response.headers["Retry-After"] = "5"
    return out


@router.get("/auth/me", response_model=WhoAmI, tags=["auth"])
def whoami(principal: Reader, request: Request) -> WhoAmI:
    """Who the caller's token is and what it may do (the dashboard hides writes for reads)."""
    return WhoAmI(
        name=principal.name,
        scope=principal.scope,  # type: ignore[arg-type]
        token_id=principal.token_id,
        reads_open=bool(request.app.state.settings.reads_open),
    )


@router.get("/network", tags=["network"])
def network_description(network: NetworkDep, _: Reader) -> dict[str, Any]:
    """Tanks (maximum volumes, orifices), inflow points, rain gauges, CSO structures."""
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


@router.get("/events", tags=["network"])
def list_events(network: NetworkDep, _: Reader) -> list[dict[str, Any]]:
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


@router.get("/ingestions", response_model=Page[IngestionOut], tags=["ingestion"])
def list_ingestions(
    session: SessionDep,
    _: Reader,
    source: str | None = None,
    status: Literal["ok", "unchanged", "rejected", "error"] | None = None,
    limit: Annotated[int, Query(ge=1, le=500)] = 50,
    offset: OffsetQuery = 0,
) -> Any:
    stmt = select(Ingestion)
    if source is not None:
        stmt = stmt.where(Ingestion.source == source)
    if status is not None:
        stmt = stmt.where(Ingestion.status == status)
    total = session.scalar(select(func.count()).select_from(stmt.subquery())) or 0
    rows = session.scalars(stmt.order_by(Ingestion.id.desc()).limit(limit).offset(offset))
    return {
        "items": [IngestionOut.model_validate(r) for r in rows],
        "total": total,
        "limit": limit,
        "offset": offset,
    }


@router.post("/ingestions/{source}/run", response_model=list[IngestionOut], tags=["ingestion"])
def run_ingestion(source: str, request: Request, _: Writer) -> list[IngestionOut]:
    """One pass over a configured source now (as the schedule would)."""
    ingestor = request.app.state.ingestor
    if source not in ingestor.sources:
        known = sorted(ingestor.sources)
        raise HTTPException(404, detail=f"no ingest source {source!r}; configured: {known}")
    return [IngestionOut.model_validate(r) for r in ingestor.run_source(source)]
