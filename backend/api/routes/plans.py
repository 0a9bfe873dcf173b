"""Operational plans: the settings to apply now, from the present state and a forecast.

A plan is one MPC or CC-MPC solve (a few milliseconds; no SWMM run), so it is answered
synchronously and stored as a ``runs`` row of kind ``plan`` with the plan as its result
(:mod:`backend.services.plans`).
"""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Query, Response

from backend.api.deps import (
    IdPath,
    NetworkQuery,
    NetworksDep,
    OffsetQuery,
    Reader,
    SessionDep,
    SettingsDep,
    Writer,
)
from backend.api.schemas import ErrorOut, Page, PlanOut, PlanRequest
from backend.api.serializers import plan_out
from backend.config import Settings
from backend.operations.clock import Clock, ClockDep, now_or_none
from backend.services import plans as service
from storage import repository as repo
from storage.models import JobKind

router = APIRouter(prefix="/plans", tags=["plans"])


def _ages(settings: Settings, clock: Clock) -> dict[str, Any]:
    """How a plan's staleness is judged: now on the service clock, the configured ages."""
    return {
        "now": now_or_none(clock),
        "observation_max_age_s": settings.operations.observation_max_age_s,
    }


@router.post(
    "",
    status_code=201,
    response_model=PlanOut,
    responses={404: {"model": ErrorOut, "description": "the forecast does not exist"}},
)
def create_plan(
    req: PlanRequest,
    response: Response,
    session: SessionDep,
    networks: NetworksDep,
    settings: SettingsDep,
    clock: ClockDep,
    _: Writer,
) -> PlanOut:
    """One solve from the present state on `network` (default: the default network), with a
    forecast of that network; returns the settings of its controlled outlets now and the
    planned trajectory over the horizon."""
    network = networks.get(req.network)
    spec = service.PlanInput(**req.model_dump(exclude={"network"}))
    run = service.plan_from_forecast(
        session, network, spec, stale_after_s=settings.stale_after_s, now=now_or_none(clock)
    )
    session.commit()
    response.headers["Location"] = f"/api/v1/plans/{run.id}"
    return plan_out(
        run, service.plan_status(session, run, settings.stale_after_s, **_ages(settings, clock))
    )


@router.get("", response_model=Page[PlanOut])
def list_plans(
    session: SessionDep,
    settings: SettingsDep,
    clock: ClockDep,
    _: Reader,
    controller: str | None = None,
    network: NetworkQuery = None,
    limit: Annotated[int, Query(ge=1, le=200)] = 20,
    offset: OffsetQuery = 0,
) -> Page[PlanOut]:
    stmt = repo.runs_query(kinds=[JobKind.PLAN], controller=controller, network=network)
    rows, total = repo.page(session, stmt, limit, offset)
    statuses = service.plan_statuses(
        session, rows, settings.stale_after_s, **_ages(settings, clock)
    )
    items = [plan_out(r, st) for r, st in zip(rows, statuses, strict=True)]
    return Page[PlanOut](items=items, total=total, limit=limit, offset=offset)


@router.get(
    "/latest",
    response_model=PlanOut | None,
    responses={200: {"description": "the newest plan, or `null` when none has been made yet"}},
)
def latest_plan(
    session: SessionDep,
    settings: SettingsDep,
    networks: NetworksDep,
    clock: ClockDep,
    _: Reader,
    network: NetworkQuery = None,
) -> PlanOut | None:
    """The plan made last for `network` (default: the default network); `null` (200) when no
    plan has been made for it yet, so a first visit needs no second request and logs no 404."""
    run = repo.newest_plan(session, networks.get(network).name)
    if run is None:
        return None
    return plan_out(
        run, service.plan_status(session, run, settings.stale_after_s, **_ages(settings, clock))
    )


@router.get("/{plan_id}", response_model=PlanOut)
def read_plan(
    plan_id: IdPath, session: SessionDep, settings: SettingsDep, clock: ClockDep, _: Reader
) -> PlanOut:
    run = service.get_plan(session, plan_id)
    return plan_out(
        run, service.plan_status(session, run, settings.stale_after_s, **_ages(settings, clock))
    )
