"""Health (liveness and readiness); who the caller is: routes/auth.py."""

from __future__ import annotations

from fastapi import APIRouter, Response

from backend.api.deps import RunnerDep, SessionMakerDep
from backend.api.schemas import HealthOut
from backend.services.health import database_ok

router = APIRouter()
VERSION = "0.1.0"


def _health(sessions: SessionMakerDep, runner: RunnerDep) -> HealthOut:
    db_ok = database_ok(sessions)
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
def health(sessions: SessionMakerDep, runner: RunnerDep) -> HealthOut:
    """Liveness and readiness together (no token needed)."""
    return _health(sessions, runner)


@router.get("/health/live", tags=["health"])
def live() -> dict[str, str]:
    return {"status": "alive"}


@router.get(
    "/health/ready",
    response_model=HealthOut,
    tags=["health"],
    responses={503: {"model": HealthOut, "description": "database or workers not ready"}},
)
def ready(sessions: SessionMakerDep, runner: RunnerDep, response: Response) -> HealthOut:
    out = _health(sessions, runner)
    if out.status != "ok":
        response.status_code = 503
        response.headers["Retry-After"] = "5"
    return out
