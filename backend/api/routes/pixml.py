"""PI-XML exports: forecasts, plans, the settings in force and alarms as Delft-FEWS
PI time series (``application/xml``), for a FEWS import. See FORMATS.md "Export"."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any

from fastapi import APIRouter, Query, Response

from backend.api.deps import IdPath, NetworkQuery, NetworksDep, Reader, SessionDep, SettingsDep
from backend.api.serializers import plan_out
from backend.services import forecasts as forecast_service
from backend.services import plans as plan_service
from backend.services.errors import Invalid
from backend.services.exports_pixml import alarms_pixml, plan_pixml, steps_pixml
from solver.formats import inflow_pixml, rain_pixml
from storage import repository as repo
from storage.models import ForecastKind, OperationStep
from storage.repository import alarms as alarm_repo
from storage.repository import operations as ops_repo

router = APIRouter(prefix="/export/pi-xml", tags=["export"])
XML = "application/xml"
TimeZone = Annotated[float, Query(ge=-12, le=14, description="hours east of GMT")]
_DOC: dict[int | str, dict[str, Any]] = {
    200: {"content": {XML: {}}, "description": "a PI-XML TimeSeries document"}
}


def _xml(data: bytes, name: str) -> Response:
    return Response(
        data, media_type=XML, headers={"Content-Disposition": f'attachment; filename="{name}"'}
    )


@router.get("/forecasts/{forecast_id}", response_class=Response, responses=_DOC)
def export_forecast(
    forecast_id: IdPath, session: SessionDep, _: Reader, time_zone: TimeZone = 0.0
) -> Response:
    """A stored forecast (inflow: mean and std; rain: members or mean) as PI-XML."""
    fc = forecast_service.get_forecast(session, forecast_id)
    mean, std = repo.forecast_arrays(fc)
    ref = fc.reference_time
    if ref is None:
        raise Invalid("forecast_id", f"forecast {fc.id} has no reference time")
    if fc.kind == ForecastKind.RAIN:
        members = repo.forecast_members(fc)
        data = rain_pixml(
            ref,
            fc.dt,
            fc.inflows,
            members if members is not None else mean[None],
            time_zone=time_zone,
        )
    else:
        data = inflow_pixml(ref, fc.dt, fc.inflows, mean, std, time_zone=time_zone)
    return _xml(data, f"forecast-{fc.id}.xml")


@router.get("/plans/{plan_id}", response_class=Response, responses=_DOC)
def export_plan(
    plan_id: IdPath,
    session: SessionDep,
    settings: SettingsDep,
    _: Reader,
    time_zone: TimeZone = 0.0,
) -> Response:
    """A plan: planned volumes (and their gamma-quantile) per tank, planned flows and the
    settings to apply per outlet."""
    run = plan_service.get_plan(session, plan_id)
    status = plan_service.plan_status(session, run, settings.stale_after_s)
    plan = plan_out(run, status).model_dump()
    return _xml(plan_pixml(plan, time_zone), f"plan-{run.id}.xml")


@router.get("/operations", response_class=Response, responses=_DOC)
def export_operations(
    session: SessionDep,
    networks: NetworksDep,
    _: Reader,
    network: NetworkQuery = None,
    since: datetime | None = None,
    until: datetime | None = None,
    limit: Annotated[int, Query(ge=1, le=10_000)] = 288,
    time_zone: TimeZone = 0.0,
) -> Response:
    """The settings in force: the newest `limit` operation steps (in `since`..`until`)."""
    net = networks.get(network).name
    stmt = ops_repo.steps_query(net)  # newest first
    if since is not None:
        stmt = stmt.where(OperationStep.time >= since)
    if until is not None:
        stmt = stmt.where(OperationStep.time <= until)
    rows = list(session.scalars(stmt.limit(limit)))
    return _xml(steps_pixml(rows, time_zone), f"operations-{net}.xml")


@router.get("/alarms", response_class=Response, responses=_DOC)
def export_alarms(
    session: SessionDep,
    networks: NetworksDep,
    _: Reader,
    network: NetworkQuery = None,
    state: str | None = None,
    limit: Annotated[int, Query(ge=1, le=10_000)] = 1000,
    time_zone: TimeZone = 0.0,
) -> Response:
    """Alarms (newest `limit`, optionally of one `state`) as PI-XML."""
    net = networks.get(network).name
    stmt = alarm_repo.alarms_query(state=state, network=net)  # newest first
    rows = list(session.scalars(stmt.limit(limit)))
    return _xml(alarms_pixml(rows, time_zone), f"alarms-{net}.xml")
