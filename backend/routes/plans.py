"""Operational plans: the settings to apply now, from the present state and a forecast.

A plan is one MPC or CC-MPC solve (a few milliseconds; no SWMM run), so it is answered
synchronously and stored as a ``runs`` row of kind ``plan`` with the plan as its result.
"""

from __future__ import annotations

import math
import re
from datetime import UTC, datetime, timedelta
from typing import Annotated, Any

import numpy as np
from fastapi import APIRouter, HTTPException, Query, Response
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from backend.config import Settings
from backend.deps import (
    IdPath,
    NetworkDep,
    OffsetQuery,
    Reader,
    SessionDep,
    SettingsDep,
    Writer,
    field_error,
)
from backend.schemas import ErrorOut, Page, PlanOut, PlanRequest
from solver.forecast import ForecastWindow
from solver.network import Network
from solver.plan import make_plan, volumes_from_depths
from storage import repository as repo
from storage.models import Forecast, Run, utcnow

router = APIRouter(prefix="/plans", tags=["plans"])


def _aware(t: datetime) -> datetime:
    return t.replace(tzinfo=UTC) if t.tzinfo is None else t.astimezone(UTC)


def plan_from_forecast(
    session: Session,
    network: Network,
    req: PlanRequest,
    settings: Settings,
) -> Run:
    """Solve and store one plan (the caller commits). Raises HTTPException 404/422."""
    if req.forecast_id is not None:
        fc = session.get(Forecast, req.forecast_id)
        if fc is None:
            raise HTTPException(404, detail=f"forecast {req.forecast_id} does not exist")
        if fc.kind != "inflow":
            derived = session.scalar(
                select(Forecast).where(Forecast.parent_id == fc.id).order_by(Forecast.id)
            )
            if derived is None:
                raise field_error(
                    "forecast_id",
                    f"forecast {fc.id} is a rain forecast whose inflow is not computed yet",
                )
            fc = derived
    else:
        fc = repo.newest_forecast(session, "inflow")
        if fc is None:
            raise field_error("forecast_id", "no inflow forecast is stored yet; upload one")
    if (req.volumes is None) == (req.depths is None):
        raise field_error("volumes", "give the present state as either volumes or depths")
    volumes = req.volumes if req.volumes is not None else volumes_from_depths(
        network, _known_depths(network, req.depths or {})
    )
    ref = _aware(fc.reference_time) if fc.reference_time is not None else None
    t = _aware(req.time) if req.time is not None else ref
    if ref is None or t is None:
        raise field_error("forecast_id", f"forecast {fc.id} has no reference time")
    lead = (t - ref).total_seconds() / fc.dt
    if lead < -1e-9:
        raise field_error("time", f"{t.isoformat()} is before the forecast starts ({ref})")
    k = int(math.floor(lead + 1e-9))
    if k >= fc.steps:
        end = ref + timedelta(seconds=fc.steps * fc.dt)
        raise field_error("time", f"the forecast ends at {end.isoformat()}; upload a newer one")
    mean, std = repo.forecast_arrays(fc)
    idx = np.clip(np.arange(k, k + req.horizon), 0, fc.steps - 1)
    window = ForecastWindow(mean[idx], std[idx])
    try:
        plan = make_plan(
            network,
            volumes,
            window,
            controller=req.controller,
            gamma=req.gamma,
            horizon=req.horizon,
            previous_settings=req.previous_settings,
        )
    except ValueError as exc:
        msg = str(exc)
        head = msg.split(":")[0]
        field = head if re.fullmatch(r"[a-z_]+(\.\w+)?", head) else "body"
        raise field_error(field, msg) from exc
    out = plan.to_dict()
    if k + req.horizon > fc.steps:
        out["warnings"].append(
            f"the forecast covers {fc.steps - k} of the {req.horizon} horizon steps; "
            "its last step is repeated"
        )
    age = (t - ref).total_seconds()
    if age > settings.stale_after_s:
        out["warnings"].append(f"the forecast was issued {age / 3600:.1f} h before this plan")
    out["forecast_mean"] = {n: mean[idx, i].tolist() for i, n in enumerate(fc.inflows)}
    out["forecast_std"] = {n: std[idx, i].tolist() for i, n in enumerate(fc.inflows)}
    out["time"] = t.isoformat()
    run = repo.create_run(
        session,
        kind="plan",
        controller=req.controller,
        params=req.model_dump(mode="json") | {"forecast_id": fc.id},
        forecast_id=fc.id,
    )
    run.status = "done"
    run.progress = 100.0
    run.started_at = run.finished_at = utcnow()
    run.result = out
    run.timings = {"solve_s": plan.solve_time}
    session.flush()
    return run


def _known_depths(network: Network, depths: dict[str, float]) -> dict[str, float]:
    known = {t.name for t in network.tanks}
    for name in depths:
        if name not in known:
            raise field_error(f"depths.{name}", f"unknown tank {name!r}; known: {sorted(known)}")
    return depths


def newest_inflow_id(session: Session) -> int:
    return int(session.scalar(select(func.max(Forecast.id)).where(Forecast.kind == "inflow")) or 0)


def plan_out(
    session: Session, run: Run, settings: Settings, newest: int | None = None
) -> PlanOut:
    """``newest``: the newest inflow forecast id, when the caller has it (a list asks once)."""
    res: dict[str, Any] = dict(run.result or {})
    newest = newest_inflow_id(session) if newest is None else newest
    newer = newest > (run.forecast_id or 0)
    old = (datetime.now(UTC) - run.created_at).total_seconds() > settings.stale_after_s
    return PlanOut(
        id=run.id,
        created_at=run.created_at,
        forecast_id=run.forecast_id or 0,
        time=datetime.fromisoformat(res.pop("time")),
        stale=newer or old,
        **res,
    )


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
    network: NetworkDep,
    settings: SettingsDep,
    _: Writer,
) -> PlanOut:
    """One solve from the present state; returns the settings for V2, V3, V4, V6 now and the
    planned trajectory over the horizon."""
    run = plan_from_forecast(session, network, req, settings)
    session.commit()
    response.headers["Location"] = f"/api/v1/plans/{run.id}"
    return plan_out(session, run, settings)


@router.get("", response_model=Page[PlanOut])
def list_plans(
    session: SessionDep,
    settings: SettingsDep,
    _: Reader,
    controller: str | None = None,
    limit: Annotated[int, Query(ge=1, le=200)] = 20,
    offset: OffsetQuery = 0,
) -> Page[PlanOut]:
    stmt = select(Run).where(Run.kind == "plan")
    if controller is not None:
        stmt = stmt.where(Run.controller == controller)
    total = session.scalar(select(func.count()).select_from(stmt.subquery())) or 0
    rows = session.scalars(stmt.order_by(Run.id.desc()).limit(limit).offset(offset))
    newest = newest_inflow_id(session)
    items = [plan_out(session, r, settings, newest) for r in rows]
    return Page[PlanOut](items=items, total=total, limit=limit, offset=offset)


@router.get(
    "/latest",
    response_model=PlanOut,
    responses={404: {"model": ErrorOut, "description": "no plan has been made yet"}},
)
def latest_plan(session: SessionDep, settings: SettingsDep, _: Reader) -> PlanOut:
    run = session.scalar(select(Run).where(Run.kind == "plan").order_by(Run.id.desc()).limit(1))
    if run is None:
        raise HTTPException(404, detail="no plan has been made yet")
    return plan_out(session, run, settings)


@router.get("/{plan_id}", response_model=PlanOut)
def read_plan(plan_id: IdPath, session: SessionDep, settings: SettingsDep, _: Reader) -> PlanOut:
    run = session.get(Run, plan_id)
    if run is None or run.kind != "plan":
        raise HTTPException(404, detail=f"plan {plan_id} does not exist")
    return plan_out(session, run, settings)
