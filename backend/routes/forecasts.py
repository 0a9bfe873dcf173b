"""Forecast uploads (inflow and rain), lists, data and the raw files."""

from __future__ import annotations

import re
from datetime import datetime, timedelta
from typing import Annotated, Any, Literal
from urllib.parse import quote

import numpy as np
from fastapi import APIRouter, HTTPException, Query, Request, Response, status
from sqlalchemy import func, select
from sqlalchemy.orm import Session
from starlette.concurrency import run_in_threadpool

from backend import uploads
from backend.deps import (
    IdPath,
    NetworkDep,
    OffsetQuery,
    Reader,
    RunnerDep,
    SessionDep,
    SettingsDep,
    Writer,
    problems_error,
)
from backend.schemas import ForecastCreated, ForecastData, ForecastOut, Page, SeriesBand
from solver.network import Network
from storage import repository as repo
from storage.arrays import from_bytes
from storage.models import Forecast, Run

router = APIRouter(prefix="/forecasts", tags=["forecasts"])

_BODY_DOC: dict[str, Any] = {
    "requestBody": {
        "description": (
            "The forecast file: `multipart/form-data` with a `file` field, or the file itself "
            "as the body (`text/csv` or `application/json`). Formats: see the README."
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


async def read_upload(request: Request, limit: int) -> tuple[bytes, str, str]:
    """The uploaded file: (bytes, media type, file name). 413 past ``limit`` bytes."""
    too_big = HTTPException(
        status.HTTP_413_CONTENT_TOO_LARGE,
        detail=f"the upload is larger than the limit of {limit:,} bytes",
    )
    length = request.headers.get("content-length")
    ctype = request.headers.get("content-type", "")
    overhead = 64 * 1024 if ctype.startswith("multipart/") else 0
    if length is not None and length.isdigit() and int(length) > limit + overhead:
        raise too_big
    if ctype.startswith("multipart/form-data"):
        try:
            form = await request.form(max_files=1, max_fields=10)
        except Exception as exc:
            raise HTTPException(422, detail=f"cannot read the multipart body: {exc}") from exc
        file = form.get("file")
        if file is None or isinstance(file, str):
            raise problems_error([{"msg": "a multipart upload needs a `file` field",
                                   "field": "file"}])
        data = await file.read(limit + 1)
        if len(data) > limit:
            raise too_big
        return data, file.content_type or "", file.filename or ""
    chunks: list[bytes] = []
    size = 0
    async for chunk in request.stream():
        size += len(chunk)
        if size > limit:
            raise too_big
        chunks.append(chunk)
    return b"".join(chunks), ctype.split(";")[0].strip(), ""


def _safe_name(name: str) -> str:
    """A file name without directories or control characters, at most 200 characters."""
    base = re.split(r"[\\/]", name)[-1]
    base = re.sub(r"[^\w.\- ]", "_", base).strip(" .")
    return base[:200]


def store_upload(
    session: Session,
    network: Network,
    *,
    data: bytes,
    media_type: str,
    filename: str,
    kind: str,
    source: str,
    name: str,
    min_steps: int,
) -> tuple[Forecast, bool, Run | None]:
    """Parse, validate and store one forecast (the caller commits). Raises UploadError."""
    fmt = uploads.detect_format(data, media_type, filename)
    if kind == "inflow":
        parsed = uploads.parse_inflow(
            data, inflows=[w.name for w in network.inflows], fmt=fmt, min_steps=min_steps
        )
        mean, std, names = parsed.mean, parsed.std, parsed.names
        reference_time = parsed.reference_time
        members = None
        meta: dict[str, Any] = {"layout": parsed.layout}
    else:
        rain = uploads.parse_rain(data, gauges=network.gauges, fmt=fmt, min_steps=min_steps)
        names = rain.gauges
        reference_time = rain.reference_time
        mean = rain.intensity.mean(axis=0)
        std = rain.std if rain.std is not None else np.zeros_like(mean)
        members = rain.intensity if rain.intensity.shape[0] > 1 else None
        meta = {
            "layout": rain.layout,
            "members": int(rain.intensity.shape[0]),
            "has_std": rain.std is not None,
            "unit": "mm/h",
        }
    fc, created = repo.add_forecast(
        session,
        raw=data,
        source=source,
        kind=kind,
        inflows=names,
        mean=mean,
        std=std,
        dt=float(uploads.DT),
        name=_safe_name(name or filename),
        # what the file was read as, not what the client called it (served back by /raw)
        media_type="application/json" if fmt == "json" else "text/csv",
        reference_time=reference_time,
        meta=meta,
        members=members,
    )
    job = None
    if kind == "rain":
        job = session.scalar(
            select(Run).where(Run.kind == "runoff", Run.forecast_id == fc.id).limit(1)
        )
        if job is None or job.status in ("failed", "cancelled"):
            job = repo.create_run(
                session,
                kind="runoff",
                controller="static",
                params={"network": network.name},
                forecast_id=fc.id,
            )
    return fc, created, job


def forecast_created(
    session: Session, fc: Forecast, created: bool, job: Run | None
) -> ForecastCreated:
    derived = session.scalar(
        select(Forecast.id).where(Forecast.parent_id == fc.id).order_by(Forecast.id).limit(1)
    )
    return ForecastCreated(
        **ForecastOut.model_validate(fc).model_dump(),
        duplicate=not created,
        job_id=job.id if job is not None else None,
        inflow_forecast_id=derived,
    )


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
    network: NetworkDep,
    runner: RunnerDep,
    _: Writer,
    kind: Annotated[Literal["inflow", "rain"], Query()] = "inflow",
    name: Annotated[str, Query(max_length=255)] = "",
    min_steps: Annotated[int, Query(ge=1, le=100_000)] = 24,
) -> ForecastCreated:
    """Upload an inflow or rain forecast. Nothing is stored from a rejected upload; an identical
    file uploaded again returns the stored forecast (200, `duplicate: true`). A rain forecast
    queues a run-off job that makes its inflow forecast (202)."""
    data, media_type, filename = await read_upload(request, settings.max_upload_bytes)

    def store() -> tuple[Forecast, bool, Run | None]:
        try:
            fc, created, job = store_upload(
                session,
                network,
                data=data,
                media_type=media_type,
                filename=filename,
                kind=kind,
                source="upload",
                name=name,
                min_steps=min_steps,
            )
            session.commit()
        except Exception:
            session.rollback()
            raise
        return fc, created, job

    # parsing (about a second for 5 MB) and the commit (up to the 5 s busy timeout while another
    # process holds the database) in a worker thread: the event loop keeps serving everyone else
    try:
        fc, created, job = await run_in_threadpool(store)
    except uploads.UploadError as exc:
        raise problems_error([p.to_dict() for p in exc.problems], "file") from exc
    if job is not None and job.status == "queued":
        runner.notify()
    out = await run_in_threadpool(forecast_created, session, fc, created, job)
    if kind == "rain" and job is not None and job.status in ("queued", "running"):
        response.status_code = 202
        response.headers["Location"] = f"/api/v1/jobs/{job.id}"
    elif not created:
        response.status_code = 200
    response.headers.setdefault("Content-Location", f"/api/v1/forecasts/{fc.id}")
    return out


@router.get("", response_model=Page[ForecastOut])
def list_forecasts(
    session: SessionDep,
    _: Reader,
    kind: Literal["inflow", "rain"] | None = None,
    source: str | None = None,
    created_after: datetime | None = None,
    created_before: datetime | None = None,
    limit: Annotated[int, Query(ge=1, le=500)] = 50,
    offset: OffsetQuery = 0,
) -> Page[ForecastOut]:
    stmt = select(Forecast)
    if kind is not None:
        stmt = stmt.where(Forecast.kind == kind)
    if source is not None:
        stmt = stmt.where(Forecast.source == source)
    if created_after is not None:
        stmt = stmt.where(Forecast.created_at >= created_after)  # UTCDateTime converts
    if created_before is not None:
        stmt = stmt.where(Forecast.created_at < created_before)
    total = session.scalar(select(func.count()).select_from(stmt.subquery())) or 0
    rows = session.scalars(stmt.order_by(Forecast.id.desc()).limit(limit).offset(offset))
    items = [ForecastOut.model_validate(r) for r in rows]
    return Page[ForecastOut](items=items, total=total, limit=limit, offset=offset)


def get_forecast(session: Session, forecast_id: int) -> Forecast:
    fc = session.get(Forecast, forecast_id)
    if fc is None:
        raise HTTPException(404, detail=f"forecast {forecast_id} does not exist")
    return fc


@router.get("/{forecast_id}", response_model=ForecastOut)
def read_forecast(forecast_id: IdPath, session: SessionDep, _: Reader) -> ForecastOut:
    return ForecastOut.model_validate(get_forecast(session, forecast_id))


@router.get("/{forecast_id}/data", response_model=ForecastData)
def forecast_data(forecast_id: IdPath, session: SessionDep, _: Reader) -> ForecastData:
    """Expectation and standard deviation per step and inflow point (m3/s) or gauge (mm/h)."""
    fc = get_forecast(session, forecast_id)
    mean, std = repo.forecast_arrays(fc)
    ref = fc.reference_time or datetime(1970, 1, 1)
    times = [ref + timedelta(seconds=k * fc.dt) for k in range(fc.steps)]
    series = {
        n: SeriesBand(mean=mean[:, i].tolist(), std=std[:, i].tolist())
        for i, n in enumerate(fc.inflows)
    }
    members = None
    if fc.members is not None:
        arr = from_bytes(fc.members)
        members = [{n: arr[m, :, i].tolist() for i, n in enumerate(fc.inflows)}
                   for m in range(arr.shape[0])]
    unit = "m3/s" if fc.kind == "inflow" else "mm/h"
    return ForecastData(
        id=fc.id, kind=fc.kind, reference_time=fc.reference_time, dt=fc.dt, times=times,
        unit=unit, series=series, members=members,
    )


@router.get(
    "/{forecast_id}/raw",
    response_class=Response,
    responses={200: {"content": {"text/csv": {}, "application/json": {}}}},
)
def forecast_raw(forecast_id: IdPath, session: SessionDep, _: Reader) -> Response:
    """The file exactly as it was uploaded or ingested."""
    fc = get_forecast(session, forecast_id)
    ext = "json" if "json" in fc.media_type else "csv"
    fname = _safe_name(fc.name) or f"forecast-{fc.id}.{ext}"
    # header values are Latin-1: an ASCII name, and the full one RFC 5987-encoded (RFC 6266)
    plain = fname.encode("ascii", "replace").decode("ascii").replace("?", "_")
    disposition = f'attachment; filename="{plain}"'
    if plain != fname:
        disposition += f"; filename*=UTF-8''{quote(fname, safe='')}"
    return Response(
        content=fc.raw or b"",
        media_type="application/json" if ext == "json" else "text/csv",
        headers={"Content-Disposition": disposition},
    )
