"""Forecast uploads (inflow and rain), lists, data and the raw files."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any
from urllib.parse import quote

from fastapi import APIRouter, Query, Request, Response
from starlette.concurrency import run_in_threadpool

from backend.api import serializers
from backend.api.deps import (
    Forecaster,
    IdPath,
    NetworkQuery,
    NetworksDep,
    OffsetQuery,
    Reader,
    RunnerDep,
    SessionDep,
    SettingsDep,
    read_upload,
)
from backend.api.schemas import ForecastCreated, ForecastData, ForecastOut, Page
from backend.services import forecasts as service
from backend.services.forecasts import Stored, get_forecast, safe_name
from backend.vocabulary import ForecastKindName
from storage import repository as repo
from storage.models import ForecastKind, RunStatus

router = APIRouter(prefix="/forecasts", tags=["forecasts"])

_BODY_DOC: dict[str, Any] = {
    "requestBody": {
        "description": (
            "The forecast file: `multipart/form-data` with a `file` field, or the file itself "
            "as the body (`text/csv` or `application/json`). Formats: see docs/api.md."
        ),
        "content": {
            "multipart/form-data": {
                "schema": {
                    "type": "object",
                    "properties": {"file": {"type": "string", "format": "binary"}},
                    "required": ["file"],
                }
            },
            "text/csv": {"schema": {"type": "string"}},
            "application/json": {"schema": {"type": "object"}},
        },
    }
}


@router.post(
    "",
    status_code=201,
    response_model=ForecastCreated,
    openapi_extra=_BODY_DOC,
    responses={
        200: {"model": ForecastCreated, "description": "an identical file was already stored"},
        202: {"model": ForecastCreated, "description": "rain: the run-off job was queued"},
        413: {"description": "the upload is larger than the configured limit"},
        422: {"description": "validation problems, each naming its row, column or field"},
    },
)
async def upload_forecast(
    request: Request,
    response: Response,
    session: SessionDep,
    settings: SettingsDep,
    networks: NetworksDep,
    runner: RunnerDep,
    _: Forecaster,
    network: NetworkQuery = None,
    kind: Annotated[ForecastKindName, Query()] = "inflow",
    name: Annotated[str, Query(max_length=255)] = "",
    min_steps: Annotated[int, Query(ge=1, le=100_000)] = 24,
) -> ForecastCreated:
    """Upload an inflow or rain forecast. Nothing is stored from a rejected upload; an identical
    file uploaded again returns the stored forecast (200, `duplicate: true`). A rain forecast
    queues a run-off job that makes its inflow forecast (202). The forecast belongs to
    `network` (default: the default network) and is checked against its inflow points (or rain
    gauges) and its step."""
    net = networks.get(network)
    data, media_type, filename = await read_upload(request, settings.max_upload_bytes)

    def store() -> Stored:
        try:
            stored = service.store_upload(
                session,
                net,
                data=data,
                media_type=media_type,
                filename=filename,
                kind=kind,
                source="upload",
                name=name,
                min_steps=min_steps,
                load_as=networks.source(net),
                mapping=settings.mapping.to_map(),
                runoff=settings.runoff_params(),  # the run-off's starting state
                limits=settings.limits.value(),
                isolation=settings.limits.isolation(),
            )
            session.commit()
        except Exception:
            session.rollback()
            raise
        return stored

    def created() -> ForecastCreated:
        derived = service.derived_inflow(session, stored.forecast)
        return serializers.forecast_created(stored, derived)

    # parsing (about a second for 5 MB) and the commit (up to the 5 s busy timeout while another
    # process holds the database) in a worker thread: the event loop keeps serving everyone else
    stored = await run_in_threadpool(store)  # services.errors.Invalid: 422 with the problems
    job = stored.job
    if job is not None and job.status == RunStatus.QUEUED:
        runner.notify()
    out = await run_in_threadpool(created)
    if (
        kind == ForecastKind.RAIN
        and job is not None
        and job.status
        in (
            RunStatus.QUEUED,
            RunStatus.RUNNING,
        )
    ):
        response.status_code = 202
        response.headers["Location"] = f"/api/v1/jobs/{job.id}"
    elif not stored.created:
        response.status_code = 200
    response.headers.setdefault("Content-Location", f"/api/v1/forecasts/{stored.forecast.id}")
    return out


@router.get("", response_model=Page[ForecastOut])
def list_forecasts(
    session: SessionDep,
    _: Reader,
    kind: ForecastKindName | None = None,
    source: str | None = None,
    created_after: datetime | None = None,
    created_before: datetime | None = None,
    network: NetworkQuery = None,
    limit: Annotated[int, Query(ge=1, le=500)] = 50,
    offset: OffsetQuery = 0,
) -> Page[ForecastOut]:
    stmt = repo.forecasts_query(
        kind=kind,
        source=source,
        created_after=created_after,
        created_before=created_before,
        network=network,
    )
    rows, total = repo.page(session, stmt, limit, offset)
    items = [ForecastOut.model_validate(r) for r in rows]
    return Page[ForecastOut](items=items, total=total, limit=limit, offset=offset)


@router.get("/{forecast_id}", response_model=ForecastOut)
def read_forecast(forecast_id: IdPath, session: SessionDep, _: Reader) -> ForecastOut:
    return ForecastOut.model_validate(get_forecast(session, forecast_id))


@router.get("/{forecast_id}/data", response_model=ForecastData)
def forecast_data(forecast_id: IdPath, session: SessionDep, _: Reader) -> ForecastData:
    """Expectation and standard deviation per step and inflow point (m3/s) or gauge (mm/h)."""
    return serializers.forecast_data(get_forecast(session, forecast_id))


@router.get(
    "/{forecast_id}/raw",
    response_class=Response,
    responses={200: {"content": {"text/csv": {}, "application/json": {}}}},
)
def forecast_raw(forecast_id: IdPath, session: SessionDep, _: Reader) -> Response:
    """The file exactly as it was uploaded or ingested."""
    fc = get_forecast(session, forecast_id)
    ext = "json" if "json" in fc.media_type else "csv"
    ext = "xml" if "xml" in fc.media_type else ext  # PI-XML
    fname = safe_name(fc.name) or f"forecast-{fc.id}.{ext}"
    # header values are Latin-1: an ASCII name, and the full one RFC 5987-encoded (RFC 6266)
    plain = fname.encode("ascii", "replace").decode("ascii").replace("?", "_")
    disposition = f'attachment; filename="{plain}"'
    if plain != fname:
        disposition += f"; filename*=UTF-8''{quote(fname, safe='')}"
    return Response(
        content=fc.raw or b"",
        media_type={"json": "application/json", "xml": "application/xml"}.get(ext, "text/csv"),
        headers={"Content-Disposition": disposition},
    )
